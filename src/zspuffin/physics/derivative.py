"""The vehicle's derivative: the equations of motion of docs/model.md, one term per effect.

    (M_RB + M_W + M_T + M_A) nu_dot = tau_hydrostatic + tau_fuselage + tau_damping + tau_seabed + tau_moving
                          + tau_water + tau_strips + tau_rotors + tau_entry + tau_servo - C_RB(nu) nu - C_A(nu_r) nu_r
                          - M_A [omega x v_c; 0]

with nu = [v_b; omega_b] about the CG at zero wing angles (M_W, tau_moving: the change the masses
riding on the wings make as they turn, ``moving_masses``; M_T, tau_water: the water trapped in the
wings' flooded parts, ``trapped_water``) and, with dynamic servos, the three wing rates (a 9x9 mass
matrix; the hinge rates are eliminated first, ``core.linalg.solve_mass_blocks``). The state is
laid out batch last (``State`` fields as (components, B) arrays; the Wagner states (2, S, B)):

    x = (position_e, quat_be, velocity_b, omega_b, rotor_speed, wing_angle, wing_rate, wagner, trapped_water)
    u = (throttle (R, B), wing-angle commands (3, B))

The two variants are properties of the vehicle, chosen here: the servo model (``dynamic``: the
geometry follows the integrated wing angles; ``ideal``: it is held at the commands, built once
per control step by ``hold``) and the wings' section model (``strips.SECTION_MODELS``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.linalg import solve_mass_blocks, solve_spd_ldl
from ..core.rows import body_rows, rotation_rows
from ..core.types import Environment, State, VehicleParams, complete_state, pytree
from . import added_mass as am
from . import environment_flow
from .constants import VehicleConstants, vehicle_constants
from .fuselage import fuselage_wrench
from .geometry import Geometry, geometry, mass_wing_rate, rotor_wing_rate, shared_by_batch, strip_wing_rate
from .hull_damping import hull_damping
from .hydrostatics import buoyancy_hinge_moments, gravity_and_buoyancy
from .immersion import immersion
from .moving_masses import moving_mass_blocks, moving_mass_loads
from .trapped_water import trapped_water_blocks, trapped_water_loads, trapped_water_rate
from .rigid_body import kinematics, rigid_body_coriolis
from .rotors import rotor_hinge_moments, rotor_loads
from .seabed_contact import seabed_contact
from .servos import servo_hinge_torque
from .strips import held_strip_wrench, section_loads_of, strip_flow, strip_wrench
from .water_entry import water_entry

HELD_SERVO_MODELS = ("ideal",)  # servo models whose wings follow the commands (geometry held)


@pytree
class Held:
    """What is held over a control step: the commands and, with ideal servos, the geometry at them."""

    throttle: jax.Array  # (R, B) ESC duties
    command: jax.Array  # (3, B) rad, wing-angle commands
    geometry: Geometry | None  # at the commands (ideal servos); None: at the state's angles (dynamic)
    strip_rows: tuple | None  # the strips' rows g6 = [n, r x n] at that geometry (6 rows)
    chord_rows: tuple | None  # and along their chords, gc = [c, r x c] (6 rows)
    strip_mass: jax.Array | None  # (21, S, B) their fully wetted body-block added mass (added_mass.held_strip_mass)


def hold(p: VehicleParams, k: VehicleConstants, u) -> Held:
    """The held commands u = (throttle, wing-angle commands) of a control step; with ideal servos
    also the geometry at the commands and what follows from it alone (built once per control step)."""
    throttle, command = u
    if p.servo_model not in HELD_SERVO_MODELS:
        return Held(throttle, command, None, None, None, None)
    g = geometry(k, command)
    g6, _ = am.strip_rows(g)
    return Held(throttle, command, g, g6, am.chord_rows(g), am.held_strip_mass(k, g6))


def derivative(p: VehicleParams, env: Environment, k: VehicleConstants, x, held: Held, t):
    """d/dt of the batch-last state x (see the module) with the commands ``held``. With ideal
    servos the wing angles of x must be the commands; their derivatives are then zero."""
    pos, q, v, om, w_rot, ang, rate, wag, water = x
    dynamic = held.geometry is None
    R = rotation_rows(q)
    vr, wr = (v[0], v[1], v[2]), (om[0], om[1], om[2])
    g = geometry(k, ang) if dynamic else held.geometry
    th = strip_wing_rate(k, rate) if dynamic else None

    im = immersion(p, env, k, g, pos, R, t)
    cur, wnd = body_rows(R, env.current_e), environment_flow.wind_rows(env, R, pos, t)
    v_rel_cg, rho_cg = environment_flow.at_cg(env, vr, cur, wnd, im.hull_fraction)
    nu_r = tuple(vr[i] - cur[i] for i in range(3)) + wr  # relative to the current

    # ---- body-level terms: gravity and buoyancy, fuselage, hull damping, the rigid body's Coriolis
    f_fus, m_fus = fuselage_wrench(p, rho_cg, v_rel_cg, wr)
    tau = [a + b for a, b in zip(gravity_and_buoyancy(p, env, R, im), f_fus + m_fus, strict=True)]
    tau = [a + b - c for a, b, c in zip(tau, hull_damping(p, im.hull_fraction, im.cg_depth, nu_r), rigid_body_coriolis(p, vr, wr),
                                        strict=True)]

    # ---- added mass: of the hull and the strips, its Kirchhoff terms at body level for what moves with
    # the body (the hull; with ideal servos the strips too), per strip where the wings turn
    M_hull = am.hull_added_mass(k, env, im.ellipsoid_fraction)
    m_n, i_p = am.strip_added_masses(k, env, im.strip_mass_share)
    g6, gh = am.strip_rows(g) if dynamic else (held.strip_rows, None)
    body, coupling, hinge = am.strip_mass_blocks(k, env, m_n, im.strip_mass_share, g6, gh, held.strip_mass)
    M_rigid = M_hull if dynamic else [[M_hull[i][j] + body[(i, j) if i >= j else (j, i)] for j in range(6)]
                                      for i in range(6)]
    tau = [a - b for a, b in zip(tau, am.added_mass_coriolis(M_rigid, nu_r, wr, cur), strict=True)]
    tau = [a + b for a, b in zip(tau, seabed_contact(p, env, k, pos, R, vr, wr), strict=True)]

    # ---- masses riding on the wings (motors, propellers, ESCs, wing shells): what their turning changes
    mm_body, mm_coupling, mm_hinge = moving_mass_blocks(k, g, dynamic)
    mm_tau, mm_tau3 = moving_mass_loads(k, g, env, R, vr, wr, mass_wing_rate(k, rate) if dynamic else None)
    tau = [tau[i] + mm_tau[i] for i in range(6)]

    # ---- water trapped in the flooded parts of the wings: fills, rides along, drains
    water_dot = trapped_water_rate(p, k, env, im, water)
    tw_body, tw_coupling, tw_hinge = trapped_water_blocks(k, g, water, dynamic)
    tw_tau, tw_tau3 = trapped_water_loads(k, g, env, R, im, water, jnp.maximum(water_dot, 0.0), vr, wr, cur, th)
    tau = [tau[i] + tw_tau[i] for i in range(6)]

    # ---- wing strips: the section model's loads (and the strips' own Kirchhoff terms with dynamic servos)
    flow = strip_flow(env, k, g, im, pos, R, vr, wr, cur, wnd, t, th)
    f_n, f_c, m_p, z_dot = section_loads_of(p, env, k, g, flow, im.strip_fraction, wag, m_n)
    if dynamic:
        F_k, M_k = am.strip_kirchhoff_loads(k, g, flow, m_n, i_p, wr, cur)
        F = [F_k[i] + f_n * g.normal[i] + f_c * g.chord_dir[i] for i in range(3)]
        M = [M_k[i] + m_p * k.pitch[i] for i in range(3)]
        strips, strips_hinge = strip_wrench(k, g, F, M, dynamic)
    else:
        strips = held_strip_wrench(k, held.strip_rows, held.chord_rows, f_n, f_c, m_p, shared_by_batch(g, vr[0]))

    # ---- rotors (they ride on the wings and tilt with them)
    rot, rotor_accel, rot_hinge, _ = rotor_loads(p, env, k, g, held.throttle, w_rot, pos, R, vr, wr, cur, wnd, t,
                                                 rotor_wing_rate(k, rate) if dynamic else None)
    tau = [tau[i] + strips[i] + rot[i] for i in range(6)]
    if dynamic:
        tau3 = [a + b + c + d + e for a, b, c, d, e in zip(strips_hinge, rotor_hinge_moments(k, rot_hinge), mm_tau3,
                                                            tw_tau3, buoyancy_hinge_moments(k, env, g, R, im), strict=True)]

    # ---- water entry
    if p.water_entry:  # static
        ent, ent_h = water_entry(p, env, k, g, im, pos, R, vr, wr, nu_r, t, g6, gh if dynamic else None, th)
        tau = [tau[i] + ent[i] for i in range(6)]
        if dynamic:
            tau3 = [tau3[j] + ent_h[j] for j in range(3)]

    # ---- mass matrix: rigid body, added mass of hull and strips (and servo rotors); solve
    A = [[k.rigid[i, j] + body[(i, j)] + M_hull[i][j] + mm_body.get((i, j), 0.0) + tw_body[(i, j)] if j <= i else None
          for j in range(6)] for i in range(6)]
    zeros = jnp.zeros_like(ang)
    if dynamic:
        torque, inertia = servo_hinge_torque(p, ang, rate, held.command)
        tau3 = [tau3[j] + torque[j] for j in range(3)]
        d_h = [inertia[j] + hinge[j] + mm_hinge[j] + tw_hinge[j] for j in range(3)]
        coupling = [[coupling[i][j] + mm_coupling[i][j] + tw_coupling[i][j] for j in range(3)] for i in range(6)]
        if p.mount == "fixed":  # the stand holds the body: only the wings accelerate
            nu6, nu3 = [jnp.zeros_like(c) for c in tau], [tau3[j] / d_h[j] for j in range(3)]
        else:
            nu = solve_mass_blocks(A, coupling, d_h, tau, tau3, rows=True)
            nu6, nu3 = nu[:6], nu[6:]
        ang_dot, rate_dot = rate, jnp.stack(nu3)
    else:
        nu6 = [jnp.zeros_like(c) for c in tau] if p.mount == "fixed" else solve_spd_ldl(A, tau, rows=True)
        ang_dot = rate_dot = zeros
    pos_dot, qd = kinematics(R, q, v, om)
    return (pos_dot, qd, jnp.stack(nu6[:3]), jnp.stack(nu6[3:]), rotor_accel, ang_dot, rate_dot, z_dot, water_dot)


# --------------------------------------------------------------------------- the State layout
def to_rows(s: State):
    """A batch of complete states (batch in front) in the derivative's layout (batch last)."""
    return (s.position_e.T, s.quat_be.T, s.velocity_b.T, s.omega_b.T, s.rotor_speed.T, s.wing_angle.T, s.wing_rate.T,
            jnp.transpose(s.wagner, (2, 1, 0)), s.trapped_water.T)


def from_rows(x) -> State:
    """Inverse of ``to_rows``."""
    return State(x[0].T, x[1].T, x[2].T, x[3].T, x[4].T, x[5].T, x[6].T, jnp.transpose(x[7], (2, 1, 0)), x[8].T)


def state_derivative(p: VehicleParams, env: Environment, states: State, controls, t=0.0, k=None) -> State:
    """d(state)/dt of complete states (batch in front, or one state) with their controls
    (``Controls``, the same leading axes). With ideal servos the wing angles are taken as the
    commands, as the rollout does."""
    states = complete_state(p, states)
    single = states.velocity_b.ndim == 1
    if single:
        states, controls = jax.tree.map(lambda a: a[None], (states, controls))
    k = vehicle_constants(p) if k is None else k
    x = to_rows(states)
    u = (controls.throttle.T, controls.wing_angle_rad.T)
    if p.servo_model in HELD_SERVO_MODELS:
        x = x[:5] + (u[1], jnp.zeros_like(u[1])) + x[7:]
    d = from_rows(derivative(p, env, k, x, hold(p, k, u), t))
    return jax.tree.map(lambda a: a[0], d) if single else d
