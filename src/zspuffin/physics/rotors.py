"""The rotors on the body: thrust along each (tilting) axis, motor reaction, gyroscopic moment.

Medium at each hub: the share of the propeller's sphere (radius D/2) under water. The axial
inflow is the hub's velocity relative to the blended fluid velocity, along the axis. Body moment:
r_hub x T a - s K_t (I - I_0) a (reaction to the motor torque) - omega_r x h_rotor, with omega_r
the carrying wing's angular velocity. The motor, ESC, battery and propeller laws are in
``components.rotor``.
"""

from __future__ import annotations

import jax

from .. import environment as envm
from ..components.rotor import rotor_speed_derivative
from ..core.rows import cross_rows, dot_rows
from ..core.types import pytree
from .immersion import surface_over
from .wetted_share import sphere_wetted_fraction


@pytree
class RotorOutputs:
    thrust: object  # (R, B) N, along each rotor axis
    motor_torque: object  # (R, B) N m, on each rotor (the body gets the reaction)
    current: object  # (R, B) A, motor currents after the ESC limit
    battery_voltage: object  # (B,) V
    hub_fraction: object  # (R, B) share of each propeller's sphere under water


def rotor_loads(p, env, k, g, throttle, rotor_speed, pos, R, v, om, cur, wnd, t, wing_rate=None):
    """Body wrench (6 rows), rotor accelerations (R, B), each rotor's moment about its hinge
    (R, B; None without ``wing_rate``, the rotors' wing rates (R, B)) and the RotorOutputs."""
    col = lambda a: a.reshape(a.shape + (1,) * (v[0].ndim))
    rotors = jax.tree.map(col, p.rotors)  # constants along the batch
    hub, axis = g.hub, g.rotor_axis
    z_hub = pos[2] + dot_rows(hub, R[2])
    f_hub = sphere_wetted_fraction(z_hub, surface_over(env, pos, R, hub, z_hub, t), rotors.diameter / 2)
    wx = tuple(c[None] for c in om)
    spin_hub = cross_rows(wx, hub)
    v_hub = [v[i][None] + spin_hub[i] - (wnd[i][None] + f_hub * (cur[i] - wnd[i])[None]) for i in range(3)]
    if wing_rate is not None:
        v_hub = [v_hub[i] + wing_rate * g.rotor_arm[i] for i in range(3)]
    rho_hub, v_ax = envm.blend_density(env, f_hub), dot_rows(v_hub, axis)
    accel, (thrust, tau_m, current, v_bat) = rotor_speed_derivative(rotors, p.battery, throttle, rotor_speed, rho_hub,
                                                                    v_ax)
    f_rot = [thrust * axis[i] for i in range(3)]
    spin_axis = [rotors.spin * axis[i] for i in range(3)]
    h_rot = [(rotors.inertia * rotor_speed) * spin_axis[i] for i in range(3)]
    om_r = wx if wing_rate is None else tuple(wx[i] + wing_rate * k.rotor_hinge_axis[i] for i in range(3))
    gyro = cross_rows(om_r, h_rot)
    hub_m = cross_rows(hub, f_rot)
    m_each = [-tau_m * spin_axis[i] - gyro[i] for i in range(3)]
    wrench = [f_rot[i].sum(0) for i in range(3)] + [hub_m[i].sum(0) + m_each[i].sum(0) for i in range(3)]
    outputs = RotorOutputs(thrust, tau_m, current, v_bat, f_hub)
    if wing_rate is None:
        return wrench, accel, None, outputs
    return wrench, accel, dot_rows(g.rotor_arm, f_rot) + dot_rows(k.rotor_hinge_axis, m_each), outputs


def rotor_hinge_moments(k, per_rotor):
    """The rotors' moments about their hinges summed per wing (3 rows)."""
    return [(k.rotor_onehot[j] * per_rotor).sum(0) for j in range(3)]
