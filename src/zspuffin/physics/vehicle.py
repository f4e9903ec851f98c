"""The physics of one vehicle in the ``State`` pytree: the quantities of one state, computed by
the same stages as the derivative (constants without a batch axis, rows of scalars). For
analysis, metrics and the physics tests; all of them jit and vmap."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ..core.frames import R_from_quat, matvec
from ..core.rows import TRIL, body_rows, dot_rows, rotation_rows, symmetric_rows
from ..core.types import Controls, Environment, State, VehicleParams, complete_state
from . import added_mass as am
from . import environment_flow
from .constants import vehicle_constants
from .geometry import geometry, rotor_wing_rate, strip_wing_rate
from .immersion import Immersion, immersion
from .moving_masses import cg_shift, moving_mass_blocks
from .trapped_water import trapped_water_blocks
from .rigid_body import rigid_body_mass_matrix
from .rotors import RotorOutputs, rotor_loads
from .strips import section_loads_of, strip_flow, strip_wrench
from .water_entry import water_entry


def _stages(p, state: State, wing_angle=None):
    k = vehicle_constants(p, nb=0)
    g = geometry(k, state.wing_angle if wing_angle is None else wing_angle)
    return k, g, rotation_rows(state.quat_be)


def geometry_of(p: VehicleParams, wing_angle):
    """Strip and rotor geometry of one vehicle at the wing angles (3,) rad (``Geometry`` of rows
    (S,) and (R,); ``jnp.stack(g.hub, -1)`` gives the hubs as (R, 3))."""
    return geometry(vehicle_constants(p, nb=0), wing_angle)


def immersion_of(p: VehicleParams, env: Environment, state: State, t=0.0) -> Immersion:
    """Wetted shares, submerged volume and its moment with the wings at the state's angles."""
    state = complete_state(p, state)
    k, g, R = _stages(p, state)
    return immersion(p, env, k, g, state.position_e, R, t)


def flooded_state(p: VehicleParams, env: Environment, state: State, t=0.0) -> State:
    """The state with each strip's flooded part holding the water it settles to at the state's
    immersion (``trapped_water``): for a vehicle that has been in the water a while."""
    state = complete_state(p, state)
    im = immersion_of(p, env, state, t)
    return dataclasses.replace(state, trapped_water=env.rho_water * p.wings.flooded_volume * im.strip_fraction)


def added_mass_of(p: VehicleParams, env: Environment, state: State, t=0.0):
    """6x6 added mass about the CG (kg, kg m, kg m^2) of the wetted hull and strips (wings held at
    the state's angles)."""
    state = complete_state(p, state)
    k, g, R = _stages(p, state)
    im = immersion(p, env, k, g, state.position_e, R, t)
    m_n, _ = am.strip_added_masses(k, env, im.strip_mass_share)
    g6, _ = am.strip_rows(g)
    body, _, _ = am.strip_mass_blocks(k, env, m_n, im.strip_mass_share, g6)
    hull = am.hull_added_mass(k, env, im.ellipsoid_fraction)
    M = symmetric_rows({ij: body[ij] + hull[ij[0]][ij[1]] for ij in TRIL})
    return jnp.stack([jnp.stack(row) for row in M])


def body_mass_matrix(p: VehicleParams, wing_angle, trapped_water=None):
    """6x6 rigid-body mass matrix about the body origin (the CG at zero wing angles) with the wings
    at ``wing_angle`` (3,) rad: the masses riding on them moved (``moving_masses``), and the water
    ``trapped_water`` (S,) kg in the wings' flooded parts (``trapped_water``)."""
    k = vehicle_constants(p, nb=0)
    g = geometry(k, wing_angle)
    delta, _, _ = moving_mass_blocks(k, g, hinges=False)
    water = {} if trapped_water is None else trapped_water_blocks(k, g, trapped_water, hinges=False)[0]
    full = {ij: delta.get(ij, 0.0) + water.get(ij, 0.0) for ij in TRIL}
    return rigid_body_mass_matrix(p) + jnp.stack([jnp.stack(row) for row in symmetric_rows(full)])


def center_of_mass_b(p: VehicleParams, wing_angle, trapped_water=None):
    """The CG (3,) m in body axes relative to the body origin (the CG at zero wing angles), of the
    vehicle and, if given, the water trapped in its wings (S,) kg."""
    k = vehicle_constants(p, nb=0)
    g = geometry(k, wing_angle)
    first = jnp.stack(cg_shift(k, g, 1.0))
    if trapped_water is None:
        return first / p.mass
    water = jnp.stack([jnp.sum(trapped_water * g.center[i]) for i in range(3)])
    return (first + water) / (p.mass + jnp.sum(trapped_water))


def energy(p: VehicleParams, env: Environment, state: State, t=0.0):
    """Kinetic energy 1/2 nu^T (M_RB + M_A) nu (still water, the wings held; the trapped water in
    M_RB) plus gravity potential of vehicle and trapped water."""
    state = complete_state(p, state)
    M = body_mass_matrix(p, state.wing_angle, state.trapped_water) + added_mass_of(p, env, state, t)
    nu = jnp.concatenate([state.velocity_b, state.omega_b])
    cg = center_of_mass_b(p, state.wing_angle, state.trapped_water)
    z_cg = state.position_e[2] + matvec(R_from_quat(state.quat_be), cg)[2]
    return 0.5 * nu @ M @ nu + (p.mass + jnp.sum(state.trapped_water)) * env.gravity * z_cg


def momentum_e(p: VehicleParams, env: Environment, state: State, t=0.0):
    """Linear and angular impulse (body + fluid) in the inertial frame, about the origin."""
    state = complete_state(p, state)
    M = body_mass_matrix(p, state.wing_angle, state.trapped_water) + added_mass_of(p, env, state, t)
    h = M @ jnp.concatenate([state.velocity_b, state.omega_b])
    R = R_from_quat(state.quat_be)
    lin_e = matvec(R, h[:3])
    return lin_e, matvec(R, h[3:]) + jnp.cross(state.position_e, lin_e)


def rotor_outputs(p: VehicleParams, env: Environment, state: State, controls: Controls, t=0.0):
    """The rotors' body wrench (6,), accelerations (R,) and RotorOutputs for one state, the
    wings at the state's angles and moving at its wing rates."""
    state = complete_state(p, state)
    k, g, R = _stages(p, state)
    v, om = tuple(state.velocity_b), tuple(state.omega_b)
    cur, wnd = body_rows(R, env.current_e), environment_flow.wind_rows(env, R, state.position_e, t)
    wrench, accel, _, out = rotor_loads(p, env, k, g, controls.throttle, state.rotor_speed, state.position_e, R, v, om,
                                        cur, wnd, t, rotor_wing_rate(k, state.wing_rate))
    return jnp.stack(wrench), accel, out


def entry_wrench_of(p: VehicleParams, env: Environment, state: State, t=0.0):
    """The water-entry body wrench (6,) of one state (wings held at its angles)."""
    state = complete_state(p, state)
    k, g, R = _stages(p, state)
    v, om = tuple(state.velocity_b), tuple(state.omega_b)
    cur = body_rows(R, env.current_e)
    im = immersion(p, env, k, g, state.position_e, R, t)
    nu_r = tuple(v[i] - cur[i] for i in range(3)) + om
    g6, _ = am.strip_rows(g)
    body, _ = water_entry(p, env, k, g, im, state.position_e, R, v, om, nu_r, t, g6)
    return jnp.stack(body)


def wing_loads(p: VehicleParams, env: Environment, state: State, nu_dot, t=0.0):
    """Total fluid load on the wing strips for prescribed accelerations ``nu_dot`` (9,: body twist
    rate, then the W1-W3 angular accelerations), the wings at the state's angles and rates.

    Returns the generalised force (9,: force and moment on the body about the CG, moments about
    the W1-W3 hinges) including the strips' added-mass reaction -M_A nu_dot, and the Wagner-state
    rates (S, 2). For prescribed-motion checks (Theodorsen, Garrick, the UVLM cross-check)."""
    state = complete_state(p, state)
    k, g, R = _stages(p, state)
    v, om = tuple(state.velocity_b), tuple(state.omega_b)
    cur, wnd = body_rows(R, env.current_e), environment_flow.wind_rows(env, R, state.position_e, t)
    im = immersion(p, env, k, g, state.position_e, R, t)
    th = strip_wing_rate(k, state.wing_rate)
    flow = strip_flow(env, k, g, im, state.position_e, R, v, om, cur, wnd, t, th)
    m_n, i_p = am.strip_added_masses(k, env, im.strip_mass_share)
    F_k, M_k = am.strip_kirchhoff_loads(k, g, flow, m_n, i_p, om, cur)
    f_n, f_c, m_p, z_dot = section_loads_of(p, env, k, g, flow, im.strip_fraction, state.wagner.T, m_n)
    F = [F_k[i] + f_n * g.normal[i] + f_c * g.chord_dir[i] for i in range(3)]
    M = [M_k[i] + m_p * k.pitch[i] for i in range(3)]
    body, hinge = strip_wrench(k, g, F, M, dynamic=True)
    # the added-mass reaction -sum m_n g9 (g9 . nu_dot) - I_p e9 (e9 . nu_dot)
    g6, gh = am.strip_rows(g)
    hinge_acc = strip_wing_rate(k, nu_dot[6:])
    a = m_n * (sum(g6[i] * nu_dot[i] for i in range(6)) + gh * hinge_acc)
    b = i_p * (dot_rows(k.pitch, nu_dot[3:6]) + k.eh * hinge_acc)
    react = [jnp.sum(a * g6[i]) for i in range(3)] + [jnp.sum(a * g6[i] + b * k.pitch[i - 3]) for i in range(3, 6)]
    react_h = k.onehot @ (a * gh + b * k.eh)
    gen = jnp.stack([body[i] - react[i] for i in range(6)] + [hinge[j] - react_h[j] for j in range(3)])
    return gen, z_dot.T


__all__ = ["Immersion", "RotorOutputs", "added_mass_of", "body_mass_matrix", "center_of_mass_b", "energy", "entry_wrench_of", "flooded_state", "geometry_of", "immersion_of", "momentum_e", "rigid_body_mass_matrix",
           "rotor_outputs", "wing_loads"]
