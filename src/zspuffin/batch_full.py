"""Batched full model: sectional wings, servos, rotors and any controller, batch last.

:func:`derivative_full_soa` is ``dynamics.derivative_held`` in its per-strip formulation
(``strip_loads``: every wing model, ideal or dynamic servos, free or fixed mount) for a batch
laid out as the passive kernel of :mod:`zspuffin.batch` lays it out: per-vehicle vectors as
tuples of rows (B,), per-strip quantities as (S, B) arrays, the vehicle's constants broadcast
along the batch as (S, 1). The wing geometry is per vehicle (the wing angles are states with
dynamic servos, commands with ideal ones), so the strips' sums are reductions over their leading
axis and the constant sums (lifting line, pitch added inertia, the hinges' shares) small matrix
products of constant matrices with (S, B) arrays.

:func:`soa_rollout` runs ``sim.rollout``'s loop on that layout for a batch: the controller is
called for all vehicles at once (``jax.vmap``) at each control step, its commands are held
while RK4 integrates the batch, and health is per vehicle. ``batch.rollout_batch`` uses it
(``method="soa"``, its default where it applies). :func:`step_one` is ``sim.physics_step``
for one vehicle through the same kernel (a batch of one), which ``sim`` uses for the full
model: on XLA:CPU this layout is faster than ``derivative_held``'s even for one vehicle
(docs/speed.md). ``tests/test_speed_paths.py`` checks the derivative against
``derivative_held`` and the rollout against ``jax.vmap(rollout)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import environment as envm
from .components.rotor import rotor_speed_derivative
from .components.servo import servo_torque
from .components.wing import lag_circulation, paper_averaged_thrust, section_loads
from .dynamics import (
    body_fluid_wrench,
    full_volume,
    rigid_body_mass_matrix,
    solve_mass_blocks,
    solve_spd_ldl,
)
from .sim import (
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_OUT_OF_BOUNDS,
    Trajectory,
    _pack,
    _unpack,
    check_ctrl_state,
    rk4_step,
)
from .types import Environment, State, VehicleParams, pytree

TRIL = [(i, j) for i in range(6) for j in range(i + 1)]  # the 6x6 lower triangle, row by row
TRIL_FLAT = np.array([6 * i + j for i, j in TRIL])
PITCH_TRIL = [(i, j) for i in range(3, 6) for j in range(3, i + 1)]  # entries of the moment block


# --------------------------------------------------------------------------- rows (SoA) primitives
def dot_rows(a, b):
    """a . b of vectors given as their three components (rows)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross_rows(a, b):
    """Cross product of vectors given as sequences of their three components (rows)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def rotation_rows(q):
    """Rotation matrix entries R[i][j] (body -> inertial) of quaternions (4, ...), as frames.R_from_quat."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def body_rows(R, v_e):
    """R^T v_e for a constant inertial vector (3,): its components in body axes, as rows."""
    return tuple(R[0][j] * v_e[0] + R[1][j] * v_e[1] + R[2][j] * v_e[2] for j in range(3))


def sum_ordered(terms):
    """terms[0] + terms[1] + ... in this order (the same round-off as the reference sums)."""
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


REDUCE_ROWS = 32  # XLA:CPU rewrites a reduction of more elements into a slow windowed one


def lead_sum(x):
    """Sum over the leading axis, in pieces of at most REDUCE_ROWS rows (one reduction each:
    XLA:CPU turns a longer one into a reduce-window, which also keeps the loop off the
    single-function path, docs/speed.md)."""
    n = x.shape[0]
    return sum_ordered([jnp.sum(x[i:i + REDUCE_ROWS], 0) for i in range(0, max(n, 1), REDUCE_ROWS)])


def matrows(a, rows):
    """A constant matrix a (m, K) times a vector given as K rows (...): (m, ...), as a broadcast
    sum (no array of the rows is built)."""
    ex = (1,) * jnp.ndim(rows[0])
    return sum_ordered([a[:, j].reshape((-1,) + ex) * rows[j] for j in range(len(rows))])


def box_fraction(p: VehicleParams, z, eta, w0, w1, w2):
    """Wetted share of box elements and its derivative in the surface height (dynamics._box_fraction)."""
    if p.cell_model == "linear":
        extent = w0 + w1 + w2
        f = envm.wetted_fraction(z, eta, extent)
        return f, jnp.where((f > 0) & (f < 1), 1.0 / extent, 0.0)
    return envm.box_wetted_fraction_fast(z, eta, w0, w1, w2)


def surface_rows(env: Environment, pos, R, c, z, t):
    """Surface elevation over body points c (rows, any shape) whose heights z are known."""
    if env.waves.amplitude.shape[0] == 0:  # static: calm water
        return jnp.zeros_like(z)
    return envm.surface_elevation(env, pos[0] + dot_rows(c, R[0]), pos[1] + dot_rows(c, R[1]), t)


def ellipsoid_rows(env: Environment, ell_c, ell_semi, pos, R, t):
    """Exact wetted fractions, centroids (3, E, ...) and d(fraction)/d(eta) of the hull's ellipsoids
    (dynamics.ellipsoid_slice) for constant centres and semi-axes (3, E, 1...)."""
    ez = tuple(c[None] for c in R[2])
    z_e = pos[2] + dot_rows(ell_c, ez)
    eta_e = surface_rows(env, pos, tuple(tuple(c[None] for c in row) for row in R), ell_c, z_e, t)
    ge = ell_semi * jnp.stack(ez)
    ell = jnp.sqrt(ge[0] * ge[0] + ge[1] * ge[1] + ge[2] * ge[2])
    f_e, depth, dfrac = envm.ball_cap((eta_e - z_e) / ell)
    return f_e, ell_c - ell_semi * (ge / ell[None]) * depth[None], dfrac / ell


def body_terms(p: VehicleParams, env: Environment, R, vr, wr, vol, arm, fbar, M):
    """The body-level generalised forces (6 rows): gravity, buoyancy, fuselage coefficients, hull
    damping, minus the rigid body's and the added mass M's (M[i][j], 6x6 rows) Kirchhoff terms
    (Coriolis, Munk moment, current), as in dynamics.derivative_held. Also returns nu_r (the
    twist relative to the current), the current and the wind in body axes (rows)."""
    g = env.gravity
    ezr = R[2]
    cur, wnd = body_rows(R, env.current_e), body_rows(R, env.wind_e)
    rel = tuple(vr[i] - (wnd[i] + fbar * (cur[i] - wnd[i])) for i in range(3))
    rho_cg = envm.blend_density(env, fbar)
    grav, buoy = -p.mass * g, env.rho_water * g * vol
    f_gb = tuple(grav * ezr[i] + buoy * ezr[i] for i in range(3))
    m_buoy = tuple(env.rho_water * g * c for c in cross_rows(arm, ezr))
    f_body, m_body = body_fluid_wrench(p, rho_cg, rel, wr, rows=True)
    nu_r = tuple(vr[i] - cur[i] for i in range(3)) + tuple(wr)
    lin, quad = p.damping.linear, p.damping.quadratic
    damp = tuple(-fbar * (lin[i] + quad[i] * jnp.abs(nu_r[i])) * nu_r[i] for i in range(6))
    oc = cross_rows(wr, cur)
    pa = [sum_ordered([M[i][j] * nu_r[j] for j in range(6)]) for i in range(6)]
    dcur = [sum_ordered([M[i][j] * oc[j] for j in range(3)]) for i in range(6)]
    c_a = cross_rows(wr, pa[:3]) + tuple(a + b for a, b in zip(cross_rows(wr, pa[3:]), cross_rows(nu_r[:3], pa[:3]),
                                                                 strict=True))
    I = p.inertia_b
    Iom = tuple(I[i, 0] * wr[0] + I[i, 1] * wr[1] + I[i, 2] * wr[2] for i in range(3))
    c_rb = cross_rows(wr, tuple(p.mass * c for c in vr)) + cross_rows(wr, Iom)
    fm = tuple(f_gb[i] + f_body[i] for i in range(3)) + tuple(m_buoy[i] + m_body[i] for i in range(3))
    return [fm[i] + damp[i] - c_rb[i] - c_a[i] - dcur[i] for i in range(6)], nu_r, cur, wnd


def rotor_rows(p: VehicleParams, env: Environment, rotors, throttle, w_rot, pos, R, vr, wr, cur, wnd, hub, axis, t,
               rate=None, arm=None, hinge_axis=None):
    """Body wrench (6 rows), rotor accelerations (R, ...) and, given the carrying wings' rates
    ``rate`` (R, ...), each rotor's moment about its hinge (dynamics.rotor_wrench). ``hub`` and
    ``axis`` are rows (R, ...) or (R, 1...); ``rotors`` the parameters shaped to broadcast."""
    z_hub = pos[2] + dot_rows(hub, R[2])
    eta_h = surface_rows(env, pos, R, hub, z_hub, t)
    f_hub = envm.sphere_wetted_fraction(z_hub, eta_h, rotors.diameter / 2)
    wx = tuple(c[None] for c in wr)
    spin_hub = cross_rows(wx, hub)
    v_hub = [vr[i][None] + spin_hub[i] - (wnd[i][None] + f_hub * (cur[i] - wnd[i])[None]) for i in range(3)]
    if rate is not None:
        v_hub = [v_hub[i] + rate * arm[i] for i in range(3)]
    rho_hub, v_ax = envm.blend_density(env, f_hub), dot_rows(v_hub, axis)
    accel, (thrust, tau_m, _, _) = rotor_speed_derivative(rotors, p.battery, throttle, w_rot, rho_hub, v_ax)
    f_rot = [thrust * axis[i] for i in range(3)]
    spin_axis = [rotors.spin * axis[i] for i in range(3)]
    h_rot = [(rotors.inertia * w_rot) * spin_axis[i] for i in range(3)]
    om_r = wx if rate is None else tuple(wx[i] + rate * hinge_axis[i] for i in range(3))
    gyro = cross_rows(om_r, h_rot)
    hub_m = cross_rows(hub, f_rot)
    m_each = [-tau_m * spin_axis[i] - gyro[i] for i in range(3)]
    wrench = ([jnp.sum(f_rot[i], 0) for i in range(3)] + [jnp.sum(hub_m[i], 0) + jnp.sum(m_each[i], 0) for i in range(3)])
    if rate is None:
        return wrench, accel, None
    return wrench, accel, dot_rows(arm, f_rot) + dot_rows(hinge_axis, m_each)


def kinematics_rows(R, q, v, om):
    """Position rate R v (inertial, (3, ...)) and quaternion rate (4, ...) (frames.quat_derivative)."""
    qd = 0.5 * jnp.stack([-q[1] * om[0] - q[2] * om[1] - q[3] * om[2],
                          q[0] * om[0] + q[2] * om[2] - q[3] * om[1],
                          q[0] * om[1] - q[1] * om[2] + q[3] * om[0],
                          q[0] * om[2] + q[1] * om[1] - q[2] * om[0]])
    return jnp.stack([R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3)]), qd


# --------------------------------------------------------------------------- constants
def _turning(v0, axis):
    """A body vector v0 turned about ``axis`` by a wing angle is d + e cos + f sin, with
    d = axis (axis . v0), e = v0 - d, f = axis x v0 (Rodrigues): (3 [d, e, f], 3, n)."""
    d = axis * jnp.sum(axis * v0, -1, keepdims=True)
    return jnp.stack([d, v0 - d, jnp.cross(axis, v0)]).transpose(0, 2, 1)


def _on_wing(point0, hinge, axis, part):
    """A point riding on a wing (mid-chord, propeller hub): its position turning about the hinge
    (``_turning`` with the hinge point added to d) and its velocity per unit wing rate, axis x
    lever = arm[0] cos + arm[1] sin (2, 3, n), zero for the fixed part."""
    lever = _turning(point0 - hinge, axis)
    moving = (part < 3).astype(point0.dtype)[:, None]
    arm = jnp.stack([jnp.cross(axis, lever[1].T), jnp.cross(axis, lever[2].T)]) * moving
    return lever.at[0].add(hinge.T), arm.transpose(0, 2, 1)


@pytree
class FullKernel:
    """The vehicle's constants in the batched layout (trailing batch axis of size 1).

    The fields noted with leading axes (3, 3, ...), (2, 3, ...) or (3, ...), except ``ell_c`` and
    ``ell_semi``, are nested tuples of arrays along those axes (``_split``): slices of one stacked
    constant were copied out in every derivative."""

    part: jax.Array  # (S, 1) int, each strip's wing [W1, W2, W3, fixed]
    center: jax.Array  # (3, 3, S, 1) mid-chords turning with their wings (``_turning``, hinge point added)
    chord_dir: jax.Array  # (3, 3, S, 1) unit chords
    normal: jax.Array  # (3, 3, S, 1) unit normals
    arm: jax.Array  # (2, 3, S, 1) hinge axis x lever = arm[0] cos + arm[1] sin (zero for the fixed wings)
    axis: jax.Array  # (3, S, 1) hinge axes
    pitch: jax.Array  # (3, S, 1) nose-up pitch axes
    span_ax: jax.Array  # (3, S, 1)
    chord: jax.Array  # (S, 1) m
    span: jax.Array
    thick: jax.Array
    strip_vol: jax.Array
    m_n: jax.Array  # (S, 1) kg, fully wetted normal added mass
    i_p: jax.Array  # (S, 1) kg m^2, fully wetted pitch added inertia
    eh: jax.Array  # (S, 1) hinge axis . pitch axis (zero for the fixed wings)
    induced: jax.Array  # (S, S) 1/m, lifting line
    onehot: jax.Array  # (3, S) strip s rides on wing k
    pitch_mass: jax.Array  # (18, S) per unit wetted share and water density 1000: the pitch added inertia's
    # moment-block entries (PITCH_TRIL), its hinge coupling (3 x 3, moment axis by wing) and its hinge diagonal
    ell_c: jax.Array  # (3, E, 1)
    ell_semi: jax.Array
    ell_vol: jax.Array  # (E, 1)
    ell_am: jax.Array  # (21, E) lower triangle (TRIL) of the ellipsoids' added mass
    ell_am6: jax.Array  # (6 E, 6)
    cell_c: jax.Array  # (3, N, 1) hull box cells
    cell_size: jax.Array  # (3, N, 1)
    cell_vol: jax.Array  # (N, 1)
    hub: jax.Array  # (3, 3, R, 1) propeller hubs turning with their wings
    rotor_axis: jax.Array  # (3, 3, R, 1) thrust axes
    rotor_arm: jax.Array  # (2, 3, R, 1)
    rotor_hinge_axis: jax.Array  # (3, R, 1)
    rotor_part: jax.Array  # (R, 1) int
    rotor_onehot: jax.Array  # (3, R, 1)
    rigid: jax.Array  # (6, 6) rigid-body mass matrix
    full_volume: jax.Array


def _split(a, depth):
    """The leading ``depth`` axes of a as nested tuples of arrays (no slicing of a stacked
    constant inside the compiled loop, where XLA:CPU copied the slices out at each derivative)."""
    if depth == 0:
        return a
    return tuple(_split(a[i], depth - 1) for i in range(a.shape[0]))


def make_full_kernel(p: VehicleParams, nb: int = 1) -> FullKernel:
    """The constants of ``derivative_full_soa`` for ``nb`` trailing batch axes (1, or 0: one
    vehicle without a batch axis)."""
    w, el, r = p.wings, p.ellipsoids, p.rotors
    col = lambda a: a.reshape(a.shape + (1,) * nb)  # (..., n) -> (..., n, 1)
    vec = lambda a: col(a.T)  # (n, 3) -> (3, n, 1)
    moving = (w.part < 3).astype(w.chord.dtype)[:, None]
    center, arm = _on_wing(w.center0_b, w.hinge_b, w.hinge_axis_b, w.part)
    hub, r_arm = _on_wing(r.hub0_b, r.hinge_b, r.hinge_axis_b, r.part)
    onehot = (w.part[None, :] == jnp.arange(3, dtype=w.part.dtype)[:, None]).astype(w.chord.dtype)
    eh = jnp.sum(w.hinge_axis_b * w.pitch_axis_b, -1) * moving[:, 0]
    pa = w.pitch_axis_b
    pm_body = jnp.stack([w.added_inertia_pitch * pa[:, i - 3] * pa[:, j - 3] for i, j in PITCH_TRIL])
    pm_coupling = jnp.stack([w.added_inertia_pitch * pa[:, i] * eh * onehot[k] for i in range(3) for k in range(3)])
    pm_hinge = w.added_inertia_pitch * eh * eh * onehot
    r_moving = (r.part < 3).astype(r.diameter.dtype)
    r_onehot = (jnp.minimum(r.part, 2)[None, :] == jnp.arange(3, dtype=r.part.dtype)[:, None]).astype(r.diameter.dtype) * r_moving
    return FullKernel(
        part=col(w.part), center=_split(col(center), 2),
        chord_dir=_split(col(_turning(w.chord_axis0_b, w.hinge_axis_b)), 2), normal=_split(col(_turning(w.normal_axis0_b, w.hinge_axis_b)), 2),
        arm=_split(col(arm), 2), axis=_split(vec(w.hinge_axis_b), 1), pitch=_split(vec(pa), 1), span_ax=_split(vec(w.span_axis_b), 1),
        chord=col(w.chord), span=col(w.span), thick=col(w.thickness_eq), strip_vol=col(w.volume),
        m_n=col(w.added_mass_normal), i_p=col(w.added_inertia_pitch), eh=col(eh), induced=w.induced, onehot=onehot,
        pitch_mass=jnp.concatenate([pm_body, pm_coupling, pm_hinge]),
        ell_c=vec(el.center_b), ell_semi=vec(el.semi_axes), ell_vol=col(el.volume),
        ell_am=el.added_mass.reshape(-1, 36)[:, TRIL_FLAT].T, ell_am6=el.added_mass.reshape(-1, 6),
        cell_c=_split(vec(p.hull.center_b), 1), cell_size=_split(vec(p.hull.size), 1), cell_vol=col(p.hull.volume),
        hub=_split(col(hub), 2), rotor_axis=_split(col(_turning(r.axis0_b, r.hinge_axis_b)), 2),
        rotor_arm=_split(col(r_arm), 2), rotor_hinge_axis=_split(vec(r.hinge_axis_b), 1), rotor_part=col(r.part),
        rotor_onehot=_split(col(r_onehot), 1), rigid=rigid_body_mass_matrix(p), full_volume=full_volume(p),
    )


def _pick(part, values, fixed):
    """values[part] per element (part (n, 1): 0-2 pick rows of ``values`` (3, B), 3 gets ``fixed``),
    as a select chain."""
    return jnp.where(part == 0, values[0], jnp.where(part == 1, values[1], jnp.where(part == 2, values[2], fixed)))


def _turned(t, cs, ss):
    return tuple(t[0][i] + t[1][i] * cs + t[2][i] * ss for i in range(3))


# --------------------------------------------------------------------------- the derivative
def derivative_full_soa(p: VehicleParams, env: Environment, k: FullKernel, x, u, t):
    """d/dt of a batch in the SoA layout: x = (position (3, B), quaternion (4, B), velocity (3, B),
    omega (3, B), rotor speeds (R, B), wing angles (3, B), wing rates (3, B), Wagner states
    (2, S, B)), u = (throttle (R, B), wing-angle commands (3, B)). ``dynamics.derivative_held``
    term by term (its per-strip formulation). With ideal servos the wing angles of x must be the
    commands (as ``sim.physics_step`` sets them); their derivatives are then zero."""
    pos, q, v, om, w_rot, ang, rate, wag = x
    throttle, command = u
    dynamic = p.servo_model == "dynamic"
    waves = env.waves.amplitude.shape[0] > 0
    scale = env.rho_water / 1000.0
    R = rotation_rows(q)
    ezr = R[2]
    vr, wr = (v[0], v[1], v[2]), (om[0], om[1], om[2])
    per_vehicle = lambda a: a.reshape(a.shape + (1,) * (v.ndim - 1))  # constants along the batch

    # ---- geometry at each vehicle's wing angles
    c3, s3 = jnp.cos(ang), jnp.sin(ang)
    cs, ss = _pick(k.part, c3, 1.0), _pick(k.part, s3, 0.0)
    r, ch, n = _turned(k.center, cs, ss), _turned(k.chord_dir, cs, ss), _turned(k.normal, cs, ss)
    arm = tuple(k.arm[0][i] * cs + k.arm[1][i] * ss for i in range(3))

    # ---- immersion: strips (boxes), ellipsoids (exact caps), hull cells (boxes)
    z_s = pos[2] + dot_rows(r, ezr)
    f_s, d_s = box_fraction(p, z_s, surface_rows(env, pos, R, r, z_s, t), k.chord * jnp.abs(dot_rows(ch, ezr)),
                            k.span * jnp.abs(dot_rows(k.span_ax, ezr)), k.thick * jnp.abs(dot_rows(n, ezr)))
    f_e, c_e, d_e = ellipsoid_rows(env, k.ell_c, k.ell_semi, pos, R, t)
    v_strip, v_ell = f_s * k.strip_vol, f_e * k.ell_vol
    vol = lead_sum(v_strip) + lead_sum(v_ell)
    arm_b = [lead_sum(v_strip * r[i]) + lead_sum(v_ell * c_e[i]) for i in range(3)]
    if k.cell_vol.shape[0] > 0:  # static
        ezc = tuple(c[None] for c in ezr)
        zc = pos[2] + dot_rows(k.cell_c, ezc)
        f_c, _ = box_fraction(p, zc, surface_rows(env, pos, R, k.cell_c, zc, t), k.cell_size[0] * jnp.abs(ezc[0]),
                              k.cell_size[1] * jnp.abs(ezc[1]), k.cell_size[2] * jnp.abs(ezc[2]))
        v_cell = f_c * k.cell_vol
        vol = vol + lead_sum(v_cell)
        arm_b = [arm_b[i] + lead_sum(v_cell * k.cell_c[i]) for i in range(3)]
    fbar = vol / k.full_volume

    # ---- the ellipsoids' added mass and the body-level terms
    m_ell = k.ell_am @ (scale * f_e)
    entry = {ij: m_ell[i] for i, ij in enumerate(TRIL)}
    M_ell = [[entry[(i, j) if i >= j else (j, i)] for j in range(6)] for i in range(6)]
    base, nu_r, cur, wnd = body_terms(p, env, R, vr, wr, vol, arm_b, fbar, M_ell)

    # ---- strip loads (dynamics.strip_loads)
    th = _pick(k.part, rate, 0.0) if dynamic else None  # each strip's wing rate
    v_f = tuple(wnd[i] + f_s * (cur[i] - wnd[i]) for i in range(3))
    if waves:  # static: wave orbital velocity at each strip
        orb = envm.orbital_velocity(env, jnp.stack([pos[i] + dot_rows(r, R[i]) for i in range(3)], -1), t)
        v_f = tuple(v_f[j] + f_s * (orb[..., 0] * R[0][j] + orb[..., 1] * R[1][j] + orb[..., 2] * R[2][j])
                    for j in range(3))
    om_r = cross_rows(wr, r)
    u_body = tuple(vr[i] + om_r[i] for i in range(3))
    if th is not None:
        u_body = tuple(u_body[i] + th * arm[i] for i in range(3))
    u_rel = tuple(u_body[i] - v_f[i] for i in range(3))
    u_w = tuple(u_body[i] - cur[i] for i in range(3))
    om_s = wr if th is None else tuple(wr[i] + th * k.axis[i] for i in range(3))
    wn, uc, adot = dot_rows(u_rel, n), dot_rows(u_rel, ch), dot_rows(om_s, k.pitch)
    m_n, i_p = scale * f_s * k.m_n, scale * f_s * k.i_p
    wn_w = dot_rows(u_w, n)
    kappa = dot_rows(n, cross_rows(wr, cur))
    if th is not None:
        kappa = th * (dot_rows(cross_rows(k.axis, n), u_w) + dot_rows(n, cross_rows(om_s, arm))) + kappa
    on = cross_rows(om_s, n)
    f_t = tuple(-(m_n * wn_w) * on[i] for i in range(3))
    F = [-(m_n * kappa) * n[i] + f_t[i] for i in range(3)]
    un, op = cross_rows(u_w, n), cross_rows(om_s, k.pitch)
    M = [-(m_n * wn_w) * un[i] - (i_p * adot) * op[i] for i in range(3)]
    model = p.wing_model
    w_ = p.wings
    z_dot = jnp.zeros_like(wag)
    if model in ("unsteady", "quasi-steady"):
        ftc = dot_rows(f_t, ch)
        F = [F[i] - ftc * ch[i] for i in range(3)]
        rho = envm.blend_density(env, f_s)
        mu = env.mu_air + f_s * (env.mu_water - env.mu_air)
        z = tuple(wag)
        gam = lag_circulation(p.wing_aero, uc, 0.25 * k.chord * adot - wn, z, rho, mu, k.chord)
        f_n, f_c, m_p, zd = section_loads(p.wing_aero, model, uc, wn, adot, k.induced @ gam, z, rho, mu, k.chord, k.span)
        F = [F[i] + f_n * n[i] + f_c * ch[i] for i in range(3)]
        M = [M[i] + m_p * k.pitch[i] for i in range(3)]
        z_dot = jnp.stack(zd)
    else:
        rho_d = env.rho_water * f_s if model == "paper-averaged" else envm.blend_density(env, f_s)
        area = k.chord * k.span
        dn = per_vehicle(w_.cd_normal) * wn * jnp.abs(wn)
        dc = per_vehicle(w_.cf_chord) * uc * jnp.abs(uc)
        F = [F[i] - 0.5 * (rho_d * area) * (dn * n[i] + dc * ch[i]) for i in range(3)]
        if model == "paper-averaged":
            rho_a = env.rho_air * (1.0 - f_s)
            zero = jnp.zeros_like(wn)
            f_n, f_c, m_p, _ = section_loads(p.wing_aero, "quasi-steady", uc, wn, adot, zero, (zero, zero), rho_a,
                                             env.mu_air + zero, k.chord, k.span)
            thrust = paper_averaged_thrust(p.wing_aero, env.rho_water, f_s, per_vehicle(w_.te_arm),
                                           zero if th is None else th, k.chord, k.span)
            F = [F[i] + f_n * n[i] + (f_c + thrust) * ch[i] for i in range(3)]
            M = [M[i] + m_p * k.pitch[i] for i in range(3)]
    rF = cross_rows(r, F)
    strips = [lead_sum(F[i]) for i in range(3)] + [lead_sum(rF[i] + M[i]) for i in range(3)]

    # ---- the strips' added mass: blocks of sum m_n g9 g9^T + i_p e9 e9^T (dynamics.strip_mass_blocks),
    # g9 = [n, r x n, gh onehot], e9 = [0, pitch, eh onehot]
    g6 = tuple(n) + cross_rows(r, n)
    mg = [m_n * g6[i] for i in range(6)]
    pm = (scale * k.pitch_mass) @ f_s  # (18, B)
    body = {ij: lead_sum(mg[ij[0]] * g6[ij[1]]) for ij in TRIL}
    for e, ij in enumerate(PITCH_TRIL):
        body[ij] = body[ij] + pm[e]
    A = [[k.rigid[i, j] + body[(i, j)] + M_ell[i][j] if j <= i else None for j in range(6)] for i in range(6)]

    # ---- rotors (they ride on the wings and tilt with them)
    rotors = jax.tree.map(per_vehicle, p.rotors)
    cr, sr = _pick(k.rotor_part, c3, 1.0), _pick(k.rotor_part, s3, 0.0)
    hub, axis = _turned(k.hub, cr, sr), _turned(k.rotor_axis, cr, sr)
    if dynamic:
        r_arm = tuple(k.rotor_arm[0][i] * cr + k.rotor_arm[1][i] * sr for i in range(3))
        rot, accel, per = rotor_rows(p, env, rotors, throttle, w_rot, pos, R, vr, wr, cur, wnd, hub, axis, t,
                                     _pick(k.rotor_part, rate, 0.0), r_arm, k.rotor_hinge_axis)
    else:
        rot, accel, _ = rotor_rows(p, env, rotors, throttle, w_rot, pos, R, vr, wr, cur, wnd, hub, axis, t)
    tau = [base[i] + strips[i] + rot[i] for i in range(6)]
    if dynamic:
        gh = dot_rows(arm, n)
        hinge_load = k.onehot @ (dot_rows(arm, F) + dot_rows(k.axis, M))
        tau3 = [hinge_load[j] + jnp.sum(k.rotor_onehot[j] * per, 0) for j in range(3)]

    # ---- water entry: entering elements take their added-mass momentum from the body
    if p.water_entry:  # static
        v_up, spin_up = dot_rows(vr, ezr), cross_rows(ezr, wr)
        zd_s = v_up + dot_rows(r, spin_up)
        zd_e = v_up + dot_rows(k.ell_c, tuple(c[None] for c in spin_up))
        if waves:  # static
            zd_s = zd_s - envm.surface_elevation_rate(env, pos[0] + dot_rows(r, R[0]), pos[1] + dot_rows(r, R[1]), t)
            ec = tuple(tuple(c[None] for c in row) for row in R)
            zd_e = zd_e - envm.surface_elevation_rate(env, pos[0] + dot_rows(k.ell_c, ec[0]),
                                                      pos[1] + dot_rows(k.ell_c, ec[1]), t)
        r_s, r_e = jnp.maximum(-d_s * zd_s, 0.0), jnp.maximum(-d_e * zd_e, 0.0)
        gnu = dot_rows(n, nu_r[:3]) + dot_rows(g6[3:], nu_r[3:])
        enu = dot_rows(k.pitch, nu_r[3:])
        if dynamic:
            gnu, enu = gnu + gh * th, enu + k.eh * th
        a = scale * r_s * k.m_n * gnu
        b = scale * r_s * k.i_p * enu
        ell_m = lead_sum(matrows(k.ell_am6, nu_r).reshape((-1, 6) + a.shape[1:]) * (scale * r_e)[:, None])
        ent = [lead_sum(a * g6[i]) + (lead_sum(b * k.pitch[i - 3]) if i >= 3 else 0.0) + ell_m[i] for i in range(6)]
        tau = [tau[i] - p.entry_momentum * ent[i] for i in range(6)]
        if dynamic:
            ent_h = k.onehot @ (a * gh + b * k.eh)
            tau3 = [tau3[j] - p.entry_momentum * ent_h[j] for j in range(3)]

    # ---- mass matrix solve
    zeros = jnp.zeros_like(ang)
    if dynamic:
        servos = jax.tree.map(per_vehicle, p.servos)
        torque = servo_torque(servos, ang, rate, command)
        tau3 = [tau3[j] + torque[j] for j in range(3)]
        mgh = m_n * gh
        h_mass = k.onehot @ (mgh * gh)
        d_h = [servos.inertia[j] + h_mass[j] + pm[15 + j] for j in range(3)]
        if p.mount == "fixed":
            nu6 = [jnp.zeros_like(c) for c in tau]
            nu3 = [tau3[j] / d_h[j] for j in range(3)]
        else:
            cpl = [k.onehot @ (mgh * g6[i]) for i in range(6)]
            B = [[cpl[i][j] + (pm[6 + 3 * (i - 3) + j] if i >= 3 else 0.0) for j in range(3)] for i in range(6)]
            nu = solve_mass_blocks(A, B, d_h, tau, tau3, rows=True)
            nu6, nu3 = nu[:6], nu[6:]
        ang_dot, rate_dot = rate, jnp.stack(nu3)
    else:
        nu6 = [jnp.zeros_like(c) for c in tau] if p.mount == "fixed" else solve_spd_ldl(A, tau, rows=True)
        ang_dot = rate_dot = zeros
    pos_dot, qd = kinematics_rows(R, q, v, om)
    return (pos_dot, qd, jnp.stack(nu6[:3]), jnp.stack(nu6[3:]), accel, ang_dot, rate_dot, z_dot)


# --------------------------------------------------------------------------- layout
def to_soa(s: State):
    """A batch of complete states (batch in front) in the kernel's layout (batch last)."""
    return (s.position_e.T, s.quat_be.T, s.velocity_b.T, s.omega_b.T, s.rotor_speed.T, s.wing_angle.T, s.wing_rate.T,
            jnp.transpose(s.wagner, (2, 1, 0)))


def from_soa(x) -> State:
    """Inverse of ``to_soa``."""
    return State(x[0].T, x[1].T, x[2].T, x[3].T, x[4].T, x[5].T, x[6].T, jnp.transpose(x[7], (2, 1, 0)))


def full_derivative(p: VehicleParams, env: Environment, states: State, controls, t=0.0) -> State:
    """d(state)/dt of a batch of complete states (batch in front) with per-vehicle controls
    (``Controls`` with a leading batch axis) through the batched kernel; for checks. With ideal
    servos the wing angles are taken as the commands, as ``sim.physics_step`` does."""
    x = to_soa(states)
    u = (controls.throttle.T, controls.wing_angle_rad.T)
    if p.servo_model != "dynamic":
        x = x[:5] + (u[1], jnp.zeros_like(u[1]), x[7])
    return from_soa(derivative_full_soa(p, env, make_full_kernel(p), x, u, t))


# --------------------------------------------------------------------------- rollout
def rk4_rows(f, x, t, dt):
    """sim.physics_step on a SoA state x = (position, quaternion, ...) with derivative f(x, t):
    one RK4 step, then unit quaternions."""
    new = rk4_step(f, x, t, dt)
    qn = new[1] / jnp.sqrt(jnp.sum(new[1] * new[1], axis=0, keepdims=True))
    return (new[0], qn) + new[2:]


def _rk4(p, env, k, x, u, t, dt):
    return rk4_rows(lambda xx, tt: derivative_full_soa(p, env, k, xx, u, tt), x, t, dt)


def step_one(p: VehicleParams, env: Environment, state: State, controls, t, dt, k: FullKernel | None = None) -> State:
    """``sim.physics_step`` of one complete state through this kernel (a batch of one): with
    ideal servos the state's wing angles must be the commands (physics_step sets them)."""
    k = make_full_kernel(p) if k is None else k
    x = to_soa(jax.tree.map(lambda a: a[None], state))
    new = _rk4(p, env, k, x, (controls.throttle[:, None], controls.wing_angle_rad[:, None]), t, dt)
    return jax.tree.map(lambda a: a[0], from_soa(new))


def healthy_rows(x, env):
    """Per vehicle (batch last): every state entry finite, and the CG inside the world bounds
    (sim._healthy); x a tuple of arrays (..., B)."""
    rows = [jnp.isfinite(a.reshape(-1, a.shape[-1])) for a in x]
    finite = jnp.all(jnp.stack([jnp.all(r[i:i + REDUCE_ROWS], axis=0) for r in rows
                                for i in range(0, r.shape[0], REDUCE_ROWS)]), axis=0)
    pos = x[0]
    inside = ((jnp.abs(pos[0]) <= env.bounds_xy) & (jnp.abs(pos[1]) <= env.bounds_xy)
              & (pos[2] >= env.bounds_z[0]) & (pos[2] <= env.bounds_z[1]))
    return finite, inside


def _where_batch(good, a, b):
    """Per vehicle a where ``good`` else b, for arrays with the batch in front."""
    return jnp.where(good.reshape(good.shape + (1,) * (a.ndim - 1)), a, b)


def soa_rollout(p: VehicleParams, env: Environment, states: State, controller, inputs, n_ctrl: int, sub: int,
                sim_dt: float, ctrl_dt: float, t0, batched_inputs: bool = False, record: bool = True,
                unroll: int = 1, ctrl_state0=None) -> Trajectory:
    """``jax.vmap(sim.rollout)`` of a batch of complete states (batch in front) in the SoA layout.

    The same loop as ``sim.rollout`` (n_ctrl + 1 control steps, the last only asks the controller
    for its next command; zero-order hold; RK4; health per vehicle), with the controller called
    for the whole batch (``jax.vmap``). ``ctrl_state0``: the controllers' initial states, batch
    in front (default: ``controller.init`` of each vehicle). Returns a Trajectory with the batch
    in front; with ``record=False`` its time, state, controls and controller states are None.
    """
    k = make_full_kernel(p)
    dynamic = p.servo_model == "dynamic"
    dtype = states.position_e.dtype
    in_u = 0 if batched_inputs else None
    cs0 = jax.vmap(controller.init, in_axes=(in_u, 0))(inputs, states)  # (unused if ctrl_state0 is given)
    if ctrl_state0 is not None:
        ref = jax.tree.map(lambda a: a[0], cs0)
        check_ctrl_state(controller, ctrl_state0, ref, states.position_e.shape[0])
        cs0 = ctrl_state0
    call = jax.vmap(controller, in_axes=(in_u, 0, None, 0))
    x0 = to_soa(states)
    layout = []

    def control_step(carry, j):
        x, cs, status, t_fail = carry
        t = t0 + j * ctrl_dt
        cs_new, u = call(inputs, cs, t, from_soa(x))
        cu = (u.throttle.T, u.wing_angle_rad.T)
        start = x if dynamic else x[:5] + (cu[1], jnp.zeros_like(x[6]), x[7])  # ideal: the angles follow
        new, _ = jax.lax.scan(lambda s, i: (_rk4(p, env, k, s, cu, t + i * sim_dt, sim_dt), None), start,
                              jnp.arange(sub, dtype=dtype), unroll=unroll)
        finite, inside = healthy_rows(new, env)
        active = j < n_ctrl
        new_status = jnp.where((status != STATUS_OK) | ~active, status,
                               jnp.where(~finite, STATUS_NONFINITE, jnp.where(~inside, STATUS_OUT_OF_BOUNDS, STATUS_OK)))
        good = (new_status == STATUS_OK) & active
        x_out = tuple(jnp.where(good, a, b) for a, b in zip(new, x, strict=True))
        cs_out = jax.tree.map(lambda a, b: _where_batch(good, a, b), cs_new, cs)
        t_fail = jnp.where((status == STATUS_OK) & (new_status != STATUS_OK), t + ctrl_dt, t_fail)
        if not record:
            return (x_out, cs_out, new_status, t_fail), None
        rec = jax.tree.map(jnp.asarray, (from_soa(x_out), u, cs_out))
        layout.append(jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), rec))  # at trace time
        return (x_out, cs_out, new_status, t_fail), _pack(rec, dtype, batched=True)

    batch = states.position_e.shape[0]
    finite0, inside0 = healthy_rows(x0, env)
    status0 = jnp.where(~finite0, STATUS_NONFINITE, jnp.where(~inside0, STATUS_OUT_OF_BOUNDS, STATUS_OK)).astype(jnp.int32)
    fail0 = jnp.where(status0 != STATUS_OK, t0, jnp.full((batch,), jnp.nan, dtype))
    (x, cs_final, status, t_fail), packed = jax.lax.scan(control_step, (x0, cs0, status0, fail0),
                                                         jnp.arange(n_ctrl + 1, dtype=dtype))
    final = from_soa(x)
    if not record:
        return Trajectory(None, None, None, None, status, t_fail, final, cs_final)
    st, us, css = _unpack(packed, layout[-1], dtype, batched=True)
    cat = lambda a, b: jnp.concatenate([a[:, None], b[:, :n_ctrl]], 1)
    times = jnp.concatenate([t0[None], (t0 + jnp.arange(n_ctrl, dtype=dtype) * ctrl_dt) + ctrl_dt])
    return Trajectory(jnp.broadcast_to(times, (batch, n_ctrl + 1)), jax.tree.map(cat, states, st), us,
                      jax.tree.map(cat, cs0, css), status, t_fail, final, cs_final)


def soa_rollout_batch(params: VehicleParams, env: Environment, states: State, controller, inputs, n_ctrl: int,
                      sub: int, sim_dt: float, ctrl_dt: float, t0, batched_inputs: bool, record: bool, unroll: int,
                      devices: int | None, chunk: int, over_devices, ctrl_state0=None) -> Trajectory:
    """``soa_rollout`` with the batch split over the CPU devices (``over_devices``, batch.py's
    ``_over_devices``) and each device's share run in chunks of ``chunk`` vehicles one after the
    other. A batch larger than a chunk is padded (with copies of its last vehicle, dropped from
    the result) to a whole number of chunks on every device: a chunk larger than ``chunk`` would
    leave XLA:CPU's single-function path and run at half the speed or less."""
    from jax.sharding import PartitionSpec as P

    batch = states.position_e.shape[0]
    n_dev = max(1, min(len(jax.devices("cpu")), devices or len(jax.devices("cpu"))))
    padded = batch if batch <= chunk else -(-batch // (n_dev * chunk)) * n_dev * chunk
    own_cs = ctrl_state0 is not None
    if padded > batch:
        pad = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], padded - batch, 0)])
        states = jax.tree.map(pad, states)
        inputs = jax.tree.map(pad, inputs) if batched_inputs else inputs
        ctrl_state0 = jax.tree.map(pad, ctrl_state0) if own_cs else None

    def local(p, e, u, s, c):
        b = s.position_e.shape[0]
        run = lambda uu, ss, cc: soa_rollout(p, e, ss, controller, uu, n_ctrl, sub, sim_dt, ctrl_dt, t0,
                                             batched_inputs, record, unroll, cc if own_cs else None)
        if chunk <= 0 or chunk >= b or b % chunk:
            return run(u, s, c)
        n = b // chunk
        split = lambda a: a.reshape((n, chunk) + a.shape[1:])
        own = jax.tree.map(split, u) if batched_inputs else None
        out = jax.lax.map(lambda a: run(u if a[0] is None else a[0], a[1], a[2]),
                          (own, jax.tree.map(split, s), jax.tree.map(split, c)))
        return jax.tree.map(lambda a: a.reshape((b,) + a.shape[2:]), out)

    lead = P("batch")
    run = over_devices(local, padded, devices, in_specs=(P(), P(), lead if batched_inputs else P(), lead, lead),
                       out_specs=lead)
    out = run(params, env, inputs, states, ctrl_state0 if own_cs else ())
    return jax.tree.map(lambda a: a[:batch], out) if padded > batch else out


__all__ = ["FullKernel", "derivative_full_soa", "from_soa", "full_derivative", "make_full_kernel", "soa_rollout",
           "soa_rollout_batch", "step_one", "to_soa"]
