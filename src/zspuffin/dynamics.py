"""The vehicle derivative: rigid body with added mass, summed wrenches, kinematics.

Equations of motion (Fossen 2011, eqs. 6.2, 6.43, 10.1, with NOTES.md item 1 resolved):

    (M_RB + M_A) nu_dot = tau - C_RB(nu) nu - C_A(nu_r) nu_r - M_A [omega x v_c ; 0]

with nu = [v_b; omega_b] about the CG, nu_r = nu - [v_c; 0] relative to a uniform current,
M_A the added-mass matrix of the wetted parts (each element scaled by its wetted fraction),
C_RB nu = [omega x m v; omega x J omega] and C_A(nu_r) nu_r = [omega x p1; omega x p2 + v_r x p1]
with [p1; p2] = M_A nu_r (this contains the Munk moment v_r x p1). tau sums one wrench per
physical effect: gravity, buoyancy, fuselage fluid force, hull damping, wing-strip drag, rotors.
The rotor speeds are states too (components/rotor.py).

The mass matrix (symmetric positive definite) is solved each evaluation: the 9x9 one of
dynamic servos by eliminating the wing hinges (their block is diagonal) and LDL^T of the 6x6
rest (``solve_mass_blocks``), the 6x6 one of the passive model by LDL^T (``solve_spd_ldl``).
Entering elements take their added-mass momentum from the body (von Karman water entry,
added_mass.entry_momentum); see docs/model.md.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import environment as envm
from .components.rotor import rotor_speed_derivative
from .components.servo import servo_torque
from .components.wing import lag_circulation, paper_averaged_thrust, section_loads
from .frames import (
    R_from_quat,
    cross,
    matTvec,
    matvec,
    quat_derivative,
    rotate_cos_sin,
)
from .types import (
    Controls,
    Environment,
    State,
    VehicleParams,
    complete_state,
    pytree,
    replace,
)

EPS_SPEED = 1e-6  # m/s, regularises directions of zero relative velocity



@pytree
class Held:
    """Wing and rotor geometry at given wing angles, with the held commands.

    ``jac_normal`` and ``jac_chord`` map the body twist [v; omega] to each strip's velocity
    along its normal and along its chord; their transposes map strip forces along those
    directions back to a body wrench about the CG. (Two arrays, not one of 2S rows sliced in
    two: XLA:CPU copies such slices of a loop's invariant at every derivative.) With dynamic
    servos the geometry follows the integrated wing angles (recomputed each evaluation); with
    ideal servos it follows the commands (computed once per control step).
    """

    center_b: jnp.ndarray  # (S, 3) m, strip mid-chord relative to the CG
    chord_b: jnp.ndarray  # (S, 3) unit chord direction (towards the leading edge)
    normal_b: jnp.ndarray  # (S, 3) unit strip normal
    arm_b: jnp.ndarray  # (S, 3) m/rad, velocity of the mid-chord per unit wing rate (hinge axis x lever)
    jac_normal: jnp.ndarray  # (S, 6) [n, r x n]
    jac_chord: jnp.ndarray  # (S, 6) [c, r x c]
    jacobian_ext: jnp.ndarray  # (2S, 2, 9): row 0 = [J, 0], row 1 = [0, dir]; one product gives
    # the strip velocities of the body twist and of the (water - wind) difference
    projections: jnp.ndarray  # (4S, 3) [center_b; chord_b; span_axis_b; normal_b], dotted with e_z
    added_mass_b: jnp.ndarray  # (S, 36) kg.., fully wetted 6x6 added mass of each strip, flattened
    rotor_hub_b: jnp.ndarray  # (R, 3) m, propeller hubs (they tilt with their wings)
    rotor_axis_b: jnp.ndarray  # (R, 3) unit thrust directions
    throttle: jnp.ndarray  # (R,) ESC duties
    command: jnp.ndarray  # (3,) rad, wing-angle commands of the servos


def hold_controls(p: VehicleParams, controls: Controls) -> Held:
    """Geometry at the commanded wing angles, and the commands themselves."""
    return wing_geometry(p, controls.wing_angle_rad, controls.throttle, controls.wing_angle_rad)


def _pick_angle(wing_angle, part, fixed=None):
    """wing_angle[part] for parts 0-2 and ``fixed`` (default 0) for part 3, without a gather."""
    other = jnp.zeros(part.shape, wing_angle.dtype) if fixed is None else jnp.broadcast_to(fixed, part.shape)
    return jnp.where(part == 0, wing_angle[0], jnp.where(part == 1, wing_angle[1], jnp.where(part == 2, wing_angle[2], other)))


def _pick_cos_sin(wing_angle, part):
    """(cos, sin) of each element's wing angle (``_pick_angle``), (..., 1) each: three cosines and
    sines picked by a select chain instead of one per strip (the same values: cos 0 = 1, sin 0 = 0)."""
    one = jnp.ones(wing_angle.shape[:-1] + (1,), wing_angle.dtype)
    c = jnp.concatenate([jnp.cos(wing_angle), one], -1)
    s = jnp.concatenate([jnp.sin(wing_angle), 0.0 * one], -1)
    return _pick_angle(c, part, c[3])[..., None], _pick_angle(s, part, s[3])[..., None]


def wing_geometry(p: VehicleParams, wing_angle, throttle, command) -> Held:
    """Strip and rotor geometry with the wings at ``wing_angle`` (W1, W2, W3; rad)."""
    w = p.wings
    # wing angles by part index [W1, W2, W3, fixed = 0]; strips and rotors pick the cosine and sine
    # of theirs (a select chain, not a gather; three cosines, not one per strip: with dynamic
    # servos this runs in every derivative)
    cos_a, sin_a = _pick_cos_sin(wing_angle, w.part)
    lever = rotate_cos_sin(w.center0_b - w.hinge_b, w.hinge_axis_b, cos_a, sin_a)
    center = w.hinge_b + lever
    chord = rotate_cos_sin(w.chord_axis0_b, w.hinge_axis_b, cos_a, sin_a)
    normal = rotate_cos_sin(w.normal_axis0_b, w.hinge_axis_b, cos_a, sin_a)
    moving = (w.part < 3).astype(lever.dtype)[:, None]
    arm = moving * cross(w.hinge_axis_b, lever)
    # flat plate: m_n along the normal at mid-chord, I_p about the spanwise axis through it
    g = jnp.concatenate([normal, cross(center, normal)], -1)  # (S, 6)
    e = jnp.concatenate([jnp.zeros_like(w.span_axis_b), w.span_axis_b], -1)
    am = (w.added_mass_normal[:, None, None] * g[:, :, None] * g[:, None, :]
          + w.added_inertia_pitch[:, None, None] * e[:, :, None] * e[:, None, :])
    g_c = jnp.concatenate([chord, cross(center, chord)], -1)
    jac = jnp.concatenate([g, g_c], 0)
    dirs = jnp.concatenate([normal, chord], 0)
    z6, z3 = jnp.zeros_like(jac), jnp.zeros_like(dirs)
    ext = jnp.stack([jnp.concatenate([jac, z3], -1), jnp.concatenate([z6, dirs], -1)], 1)
    r = p.rotors
    cos_t, sin_t = _pick_cos_sin(wing_angle, r.part)
    hub = r.hinge_b + rotate_cos_sin(r.hub0_b - r.hinge_b, r.hinge_axis_b, cos_t, sin_t)
    axis = rotate_cos_sin(r.axis0_b, r.hinge_axis_b, cos_t, sin_t)
    return Held(center, chord, normal, arm, g, g_c, ext, jnp.concatenate([center, chord, w.span_axis_b, normal], 0),
                am.reshape(am.shape[0], 36), hub, axis, throttle, command)


@pytree
class Immersion:
    """Where the hull and the wing strips are relative to the surface."""

    cell_fraction: jnp.ndarray  # (N,) wetted fraction of each box cell
    ellipsoid_fraction: jnp.ndarray  # (E,) wetted (volume) fraction of each ellipsoid
    strip_fraction: jnp.ndarray  # (S,) wetted fraction of each wing strip
    submerged_volume: jnp.ndarray  # m^3
    buoyancy_moment_arm_b: jnp.ndarray  # (3,) m^4: sum of submerged volume x position (body)
    hull_fraction: jnp.ndarray  # volume-weighted wetted fraction of the whole vehicle
    strip_density: jnp.ndarray  # (S,) 1/m, d(strip_fraction)/d(surface height over the strip)
    ellipsoid_density: jnp.ndarray  # (E,) 1/m, the same for the ellipsoids


def _surface(env, pos, R, center_b, z, t):
    """Surface elevation over body points whose inertial height z is known."""
    if env.waves.amplitude.shape[0] == 0:  # static: calm water, eta = 0
        return jnp.zeros_like(z)
    x = pos[0] + center_b @ R[0]
    y = pos[1] + center_b @ R[1]
    return envm.surface_elevation(env, x, y, t)


def _box_fraction(p, z, eta, widths):
    """Wetted fraction of box elements with projected vertical edge lengths ``widths`` (n, 3),
    and its derivative with respect to the surface height (1/m), by
    ``environment.box_wetted_fraction_fast`` (equal to ``box_wetted_fraction`` to round-off)."""
    if p.cell_model == "linear":
        extent = jnp.sum(widths, -1)
        f = envm.wetted_fraction(z, eta, extent)
        return f, jnp.where((f > 0) & (f < 1), 1.0 / extent, 0.0)
    return envm.box_wetted_fraction_fast(z, eta, widths[..., 0], widths[..., 1], widths[..., 2])


def immersion(p: VehicleParams, env: Environment, state: State, wg: Held, t, R=None, elementwise=False) -> Immersion:
    """Wetted fractions, submerged volume and its moment. ``elementwise`` writes the small matrix
    products as broadcast sums (the passive model's form: no dot kernels; equal to round-off)."""
    R = R_from_quat(state.quat_be) if R is None else R
    mv = (lambda m, x: jnp.sum(m * x, -1)) if elementwise else (lambda m, x: m @ x)
    vm = (lambda x, m: jnp.sum(x[:, None] * m, 0)) if elementwise else (lambda x, m: x @ m)
    ez_b = R[2]  # inertial up, seen in body axes
    pos = state.position_e
    hull, w = p.hull, p.wings
    # box cells
    if hull.volume.shape[0] > 0:  # static: box cells
        z_c = pos[2] + mv(hull.center_b, ez_b)
        f_cell, _ = _box_fraction(p, z_c, _surface(env, pos, R, hull.center_b, z_c, t), hull.size * jnp.abs(ez_b))
    else:
        f_cell = jnp.zeros_like(hull.volume)
    # wing strips: heights and the vertical projections of the edges, four products (XLA
    # recomputes a fused product whole in each user of one of its slices)
    n = w.chord.shape[0]
    proj = [mv(wg.projections[i * n:(i + 1) * n], ez_b) for i in range(4)]
    z_s = pos[2] + proj[0]
    widths = jnp.stack([w.chord * jnp.abs(proj[1]), w.span * jnp.abs(proj[2]), w.thickness_eq * jnp.abs(proj[3])], -1)
    f_strip, d_strip = _box_fraction(p, z_s, _surface(env, pos, R, wg.center_b, z_s, t), widths)
    f_ell, c_ell, d_ell = ellipsoid_slice(p.ellipsoids, env, pos, R, t)
    v_cell = f_cell * hull.volume
    v_strip = f_strip * w.volume
    v_ell = f_ell * p.ellipsoids.volume
    vol = jnp.sum(v_cell) + jnp.sum(v_strip) + jnp.sum(v_ell)
    arm = vm(v_strip, wg.center_b) + jnp.sum(v_ell[:, None] * c_ell, 0)
    if hull.volume.shape[0] > 0:
        arm = arm + vm(v_cell, hull.center_b)
    return Immersion(f_cell, f_ell, f_strip, vol, arm, vol / full_volume(p), d_strip, d_ell)


def full_volume(p: VehicleParams):
    """Displacing volume of the whole vehicle when fully submerged (m^3)."""
    return jnp.sum(p.hull.volume) + jnp.sum(p.ellipsoids.volume) + jnp.sum(p.wings.volume)


def ellipsoid_slice(el, env, pos, R, t):
    """Exact submerged fraction and centroid (body axes) of ellipsoids under a flat surface.

    The ellipsoid x = c + diag(semi) u, |u| <= 1, maps the surface z = eta onto the plane
    u . g_hat = s with g = semi * e_z (body), s = (eta - z_c) / |g|: the wet part is a cap of
    the unit ball of height h = 1 + s, volume fraction h^2 (3 - h) / 4, centroid at
    -g_hat 3 (2 - h)^2 / (4 (3 - h)). Under waves the surface is taken flat at the local
    elevation over each centre (a documented shortcut for bodies short against the waves).
    """
    z = pos[2] + el.center_b @ R[2]
    eta = _surface(env, pos, R, el.center_b, z, t)
    g = el.semi_axes * R[2]
    ell = jnp.sqrt(jnp.sum(g * g, -1))
    frac, depth, dfrac_ds = envm.ball_cap((eta - z) / ell)
    density = dfrac_ds / ell  # d(frac)/d(eta)
    centroid = el.center_b - el.semi_axes * (g / ell[:, None]) * depth[:, None]
    return frac, centroid, density


def added_mass_matrix(p: VehicleParams, env: Environment, wg: Held, im: Immersion, elementwise=False):
    """6x6 added mass about the CG (kg, kg m, kg m^2) of the wetted parts.

    The fractions may carry a leading axis (several sets at once): the result is then (..., 6, 6).
    ``elementwise``: the sums over the elements as broadcast sums (see ``immersion``).
    """
    scale = env.rho_water / 1000.0  # stored coefficients are per 1000 kg/m^3
    ell_am = p.ellipsoids.added_mass.reshape(-1, 36)
    if elementwise:
        flat = (jnp.sum(im.strip_fraction[..., :, None] * wg.added_mass_b, -2)
                + jnp.sum(im.ellipsoid_fraction[..., :, None] * ell_am, -2))
    else:
        flat = im.strip_fraction @ wg.added_mass_b + im.ellipsoid_fraction @ ell_am
    return scale * flat.reshape(flat.shape[:-1] + (6, 6))


def rigid_body_mass_matrix(p: VehicleParams):
    z = jnp.zeros((3, 3), p.inertia_b.dtype)
    return jnp.block([[p.mass * jnp.eye(3, dtype=p.inertia_b.dtype), z], [z, p.inertia_b]])


def _pad_to(m, n):
    """The square matrix m as the upper left block of an n x n one (zeros elsewhere), without a
    dynamic-update-slice."""
    k = m.shape[0]
    return jnp.pad(m, ((0, n - k), (0, n - k)))


def solve_spd(M, b):
    """Solve M x = b for a small symmetric positive definite M.

    Gauss-Jordan without pivoting (none is needed for an SPD matrix), unrolled: step k divides
    the pivot row by M_kk and subtracts M_ik times it from every other row, in one XLA fusion
    per step. After the last step the matrix is the identity and the right column is x.
    """
    A = jnp.concatenate([M, b[:, None]], axis=1)
    n = M.shape[0]
    keep = jnp.eye(n, dtype=bool)[:, :, None]
    for k in range(n):
        row = A[k] / A[k, k]
        A = jnp.where(keep[k], row[None, :], A - A[:, k:k + 1] * row[None, :])
    return A[:, n]


def solve_spd_ldl(M, b, rows: bool = False):
    """Solve M x = b for a small SPD M (n, n, ...) and b (n, ...), element by element: LDL^T of
    the lower triangle (M is symmetric, only M[i][j] with i >= j is read), one reciprocal per
    pivot. Trailing axes are a batch (zspuffin.batch solves all its vehicles at once); M may
    also be rows of separate arrays (M[i][j]), and b a tuple of rows (with ``rows`` the solution
    is returned as a list of them). The same solution as ``solve_spd`` to round-off, in a tenth
    of its operations."""
    n = len(M)
    L = [[None] * n for _ in range(n)]
    d_inv = [None] * n
    dd = [None] * n
    for j in range(n):
        dj = M[j][j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * dd[k]
        dd[j] = dj
        d_inv[j] = 1.0 / dj
        for i in range(j + 1, n):
            a = M[i][j]
            for k in range(j):
                a = a - L[i][k] * L[j][k] * dd[k]
            L[i][j] = a * d_inv[j]
    y = [None] * n
    for i in range(n):
        yi = b[i]
        for k in range(i):
            yi = yi - L[i][k] * y[k]
        y[i] = yi
    x = [None] * n
    for i in reversed(range(n)):
        xi = y[i] * d_inv[i]
        for k in range(i + 1, n):
            xi = xi - L[k][i] * x[k]
        x[i] = xi
    return x if rows else jnp.stack(x)


def solve_mass_blocks(A, B, d, t6, t3, rows: bool = False):
    """Solve [[A, B], [B^T, diag(d)]] [x6; x3] = [t6; t3] for the 9x9 mass matrix of the body
    (A, 6x6) and the three wing hinges, whose block is diagonal (d, (3,)): every strip and rotor
    rides on one wing, so no term couples two hinges. The hinge rates are eliminated first
    (Schur complement A - B diag(1/d) B^T, SPD like the whole matrix), then the 6x6 system is
    solved by ``solve_spd_ldl``. The same solution as ``solve_spd`` of the assembled matrix to
    round-off, in a fraction of its operations (tests/test_speed_paths.py). Written entry by
    entry, so that A[i][j], B[i][k], d[k], t6[i], t3[k] may also be separate arrays of a batch
    (``rows``: the solution is then a list of its nine entries)."""
    Bd = [[B[i][k] / d[k] for k in range(3)] for i in range(6)]
    # the lower triangle entry by entry (XLA would recompute a whole (6, 6) result in each of
    # the factorisation's users of one entry)
    schur = [[A[i][j] - (Bd[i][0] * B[j][0] + Bd[i][1] * B[j][1] + Bd[i][2] * B[j][2]) if j <= i else None
              for j in range(6)] for i in range(6)]
    rhs = [t6[i] - (Bd[i][0] * t3[0] + Bd[i][1] * t3[1] + Bd[i][2] * t3[2]) for i in range(6)]
    x6 = solve_spd_ldl(schur, rhs, rows=True)
    x3 = [(t3[k] - sum(B[i][k] * x6[i] for i in range(6))) / d[k] for k in range(3)]
    return x6 + x3 if rows else jnp.stack(x6 + x3)


@pytree
class MassBlocks:
    """The blocks of the 9x9 added mass that the solves read."""

    body: jnp.ndarray  # (6, 6) body-body block (strips and the hull's ellipsoids)
    coupling: jnp.ndarray  # (6, 3) body-hinge block
    hinge: jnp.ndarray  # (3,) diagonal of the hinge block (each strip turns about one hinge)


def strip_mass_blocks(m_n, i_p, g9, e9, M_body) -> MassBlocks:
    """Blocks of sum_s m_n g9 g9^T + i_p e9 e9^T + M_body (padded to 9x9), from the strips' rows.

    The rows are g9 = [n, r x n, h_g] and e9 = [0, p, h_e] with one non-zero hinge entry per
    strip (``strip_loads``), so the hinge block is diagonal: four products of at most
    (6, S) x (S, 6) and two of (S,) x (S, 3) replace two of (9, S) x (S, 9).
    """
    g6, gh, e6, eh = g9[:, :6], g9[:, 6:], e9[:, :6], e9[:, 6:]
    mg = m_n[:, None] * g6
    ie = i_p[:, None] * e6
    # (e9's body part is [0, p]: its 3x3 block alone, padded, is cheaper still, but XLA took
    # minutes to compile that form under vmap over parameters)
    body = mg.T @ g6 + ie.T @ e6 + M_body
    coupling = mg.T @ gh + ie.T @ eh
    hinge = m_n @ (gh * gh) + i_p @ (eh * eh)
    return MassBlocks(body, coupling, hinge)


def body_fluid_wrench(p: VehicleParams, rho, v_r, omega, rows: bool = False):
    """Fuselage force and moment (paper Eq. F_f, M_f) from aircraft-convention coefficients.

    The coefficients follow Etkin's convention (y right, z down, C_m positive nose-up); here
    y is left and z up, so the pitching and yawing moments and side force change sign. Drag
    is along -v_r and lift along (v_r x y_b), perpendicular to v_r, for every alpha and beta.
    ``v_r`` and ``omega`` may be tuples of components; with ``rows`` the force and moment are
    returned as tuples of components too (the batched kernel's form), otherwise stacked.
    """
    a = p.aero
    u, v, w = v_r[0], v_r[1], v_r[2]
    V2 = u * u + v * v + w * w
    V = jnp.sqrt(V2 + EPS_SPEED**2)
    half_rho_s = 0.5 * rho * a.s_ref
    # drag: cd0 plus cross-flow drag, growing with sin^2 of the total incidence
    cd_v = a.cd0 * V + a.cd_cross * (v * v + w * w) / V
    k_drag = -half_rho_s * cd_v
    # lift: C_L = cl_alpha sin(a) cos(a) cos^2(b) -> |L| = q S cl_alpha (-w u) / V^2
    xz = jnp.sqrt(u * u + w * w + EPS_SPEED**2)
    k_lift = half_rho_s * a.cl_alpha * (-w * u) / xz
    force = (k_drag * u + k_lift * -w, k_drag * v + half_rho_s * a.cy_beta * V * v, k_drag * w + k_lift * u)
    c = a.c_ref
    k_s, k_r = half_rho_s * c, 0.5 * half_rho_s * c * c * V
    moment = (k_s * (-a.cl_beta * V * v) + k_r * (a.cl_p * omega[0]), k_s * (a.cm_alpha * w * u) + k_r * (a.cm_q * omega[1]),
              k_s * (a.cn_beta * V * v) + k_r * (a.cn_r * omega[2]))
    return (force, moment) if rows else (jnp.stack(force), jnp.stack(moment))


@pytree
class RotorOutputs:
    thrust: jnp.ndarray  # (R,) N, along each rotor axis
    motor_torque: jnp.ndarray  # (R,) N m, on each rotor (the body gets the reaction)
    current: jnp.ndarray  # (R,) A, motor currents after the ESC limit
    battery_voltage: jnp.ndarray  # V
    hub_fraction: jnp.ndarray  # (R,) share of each propeller's sphere under water


def rotor_wrench(p: VehicleParams, env: Environment, state: State, wg: Held, t, R=None, wind_b=None,
                 current_b=None, details=False, wing_rate=None):
    """Wrench of the rotors on the body (6,), the rotor accelerations (R,) [and RotorOutputs].

    Medium at each hub: the share of the propeller's sphere (radius D/2) under water. The
    axial inflow is the hub's velocity relative to the blended fluid velocity, along the axis.
    Body moment: r_hub x T a - s K_t (I - I_0) a (reaction to the motor torque) - omega_r x h_rotor,
    with omega_r the carrying wing's angular velocity. Given the wing rates (3,), the wrench is
    the generalised force (9,): body wrench, then the moments about the W1, W2, W3 hinges.
    """
    R = R_from_quat(state.quat_be) if R is None else R
    wind_b = matTvec(R, env.wind_e) if wind_b is None else wind_b
    current_b = matTvec(R, env.current_e) if current_b is None else current_b
    rot, om = p.rotors, state.omega_b
    z_hub = state.position_e[2] + jnp.sum(wg.rotor_hub_b * R[2], -1)
    eta = _surface(env, state.position_e, R, wg.rotor_hub_b, z_hub, t)
    f_hub = envm.sphere_wetted_fraction(z_hub, eta, rot.diameter / 2)
    moving = (rot.part < 3).astype(om.dtype)
    if wing_rate is None:
        om_r = jnp.broadcast_to(om, wg.rotor_hub_b.shape)
        arm = jnp.zeros_like(wg.rotor_hub_b)
    else:
        rate = _pick_angle(wing_rate, rot.part)
        om_r = om + rate[:, None] * rot.hinge_axis_b
        arm = moving[:, None] * cross(rot.hinge_axis_b, wg.rotor_hub_b - rot.hinge_b)
    v_hub = (state.velocity_b + cross(om, wg.rotor_hub_b) - (wind_b + f_hub[:, None] * (current_b - wind_b))
             + (0.0 if wing_rate is None else rate[:, None] * arm))
    accel, (thrust, tau_m, current, v_bat) = rotor_speed_derivative(
        rot, p.battery, wg.throttle, state.rotor_speed, envm.blend_density(env, f_hub),
        jnp.sum(v_hub * wg.rotor_axis_b, -1))
    f_rot = thrust[:, None] * wg.rotor_axis_b
    spin_axis = rot.spin[:, None] * wg.rotor_axis_b
    h_rot = (rot.inertia * state.rotor_speed)[:, None] * spin_axis
    m_each = -tau_m[:, None] * spin_axis - cross(om_r, h_rot)
    m_rot = jnp.sum(cross(wg.rotor_hub_b, f_rot), 0) + jnp.sum(m_each, 0)
    wrench = jnp.concatenate([jnp.sum(f_rot, 0), m_rot])
    if wing_rate is not None:
        per = moving * (jnp.sum(arm * f_rot, -1) + jnp.sum(rot.hinge_axis_b * m_each, -1))
        onehot = (jnp.minimum(rot.part, 2)[:, None] == jnp.arange(3, dtype=rot.part.dtype)[None, :]).astype(per.dtype)
        hinge = jnp.sum(onehot * per[:, None], 0)  # (the scatter-add of per, written without a scatter)
        wrench = jnp.concatenate([wrench, hinge])
    if details:
        return wrench, accel, RotorOutputs(thrust, tau_m, current, v_bat, f_hub)
    return wrench, accel


def entering_rates(p: VehicleParams, env: Environment, state: State, wg: Held, im: Immersion, R, t) -> Immersion:
    """Rates at which strips and ellipsoids are entering the water (1/s; leaving counts 0).

    d(fraction)/dt = d(fraction)/d(eta) * (eta' - z'), with z' the vertical speed of the
    element's centre (body motion incl. rotation) and eta' the local surface rise. The change
    of an element's vertical extent as it rotates is left out. Returned as an Immersion whose
    fractions are these rates, so that ``added_mass_matrix`` turns them into d(M_A)/dt.
    """
    ez_b = R[2]
    v, om = state.velocity_b, state.omega_b
    # vertical speed of a body point r: (v + omega x r) . e_z = v . e_z + r . (e_z x omega)
    v_up, spin_up = jnp.sum(v * ez_b), cross(ez_b, om)

    def rate(center_b, density):
        z_dot = v_up + jnp.sum(center_b * spin_up, -1)
        if env.waves.amplitude.shape[0] > 0:  # static
            x = state.position_e[0] + center_b @ R[0]
            y = state.position_e[1] + center_b @ R[1]
            z_dot = z_dot - envm.surface_elevation_rate(env, x, y, t)
        return jnp.maximum(-density * z_dot, 0.0)

    return replace(im, strip_fraction=rate(wg.center_b, im.strip_density),
                   ellipsoid_fraction=rate(p.ellipsoids.center_b, im.ellipsoid_density))


def entry_wrench(p: VehicleParams, env: Environment, wg: Held, rates: Immersion, nu_r, g9=None, e9=None):
    """-entry_momentum * dM_A/dt nu_r for the entering rates (von Karman water entry).

    Equal to ``-k added_mass_matrix(p, env, wg, rates) @ nu_r``, written per strip as
    m g (g . nu_r) + I e (e . nu_r) (g = [n; r x n], e = [0; span]) to skip the 6x6 assembly.
    With the strips' generalised rows ``g9``, ``e9`` (S, 9) and a 9-vector nu_r (body twist and
    wing rates) the result is the generalised force (9,).
    """
    scale = env.rho_water / 1000.0
    if g9 is None:
        g9 = wg.jac_normal  # [normal, r x normal] of each strip
        e9 = jnp.concatenate([jnp.zeros_like(p.wings.span_axis_b), p.wings.span_axis_b], -1)
    a = scale * rates.strip_fraction * p.wings.added_mass_normal * (g9 @ nu_r)
    b = scale * rates.strip_fraction * p.wings.added_inertia_pitch * (e9 @ nu_r)
    ell = jnp.sum((scale * rates.ellipsoid_fraction)[:, None, None] * p.ellipsoids.added_mass, 0) @ nu_r[:6]
    ell = jnp.concatenate([ell, jnp.zeros((nu_r.shape[0] - 6,), ell.dtype)])
    return -p.entry_momentum * (a @ g9 + b @ e9 + ell)


def derivative(p: VehicleParams, env: Environment, state: State, controls: Controls, t) -> State:
    """d(state)/dt: a pure function of (params, environment, state, controls, time)."""
    return derivative_held(p, env, complete_state(p, state), hold_controls(p, controls), t)


def strip_loads(p: VehicleParams, env: Environment, state: State, wg: Held, im: Immersion, R, wind_b, current_b,
                 wing_rate, t):
    """Fluid loads on the wing strips except their added-mass inertia (which is in the mass matrix).

    Returns (generalised force (9,), the strips' rows g9, e9 (S, 9), their added masses m_n, I_p
    as wetted (S,), and the Wagner-state rates (S, 2)). Per strip (a rigid flat plate with
    fluid impulse P = m_n w n, H = I_p alpha_dot p), Kirchhoff's equations in the strip's
    frame give the added-mass loads F = -m_n (w' n + w omega_s x n), M = -m_n w (u x n) -
    omega_s x H; the m_n g . nu' part of w' is the mass matrix, the rest (kappa) is here.
    """
    w = p.wings
    f = im.strip_fraction
    dt = f.dtype
    v, om = state.velocity_b, state.omega_b
    scale = env.rho_water / 1000.0
    th_dot = _pick_angle(wing_rate, w.part)  # the fixed part's strips (3) get 0
    onehot = (w.part[:, None] == jnp.arange(3, dtype=w.part.dtype)[None, :]).astype(dt)
    ax, n, ch, pa, r = w.hinge_axis_b, wg.normal_b, wg.chord_b, w.pitch_axis_b, wg.center_b
    v_f = wind_b + f[:, None] * (current_b - wind_b)
    if env.waves.amplitude.shape[0] > 0:  # static: wave orbital velocity at each strip
        v_f = v_f + f[:, None] * matTvec(R, envm.orbital_velocity(env, state.position_e + matvec(R, r), t))
    u_body = v + cross(om, r) + th_dot[:, None] * wg.arm_b
    u = u_body - v_f  # relative to the strip's local (blended) fluid: section loads
    u_w = u_body - current_b  # relative to the water (its uniform current): added mass
    om_s = om + th_dot[:, None] * ax
    wn = jnp.sum(u * n, -1)
    uc = jnp.sum(u * ch, -1)
    adot = jnp.sum(om_s * pa, -1)
    m_n = scale * f * w.added_mass_normal
    i_p = scale * f * w.added_inertia_pitch
    wn_w = jnp.sum(u_w * n, -1)
    kappa = (th_dot * (jnp.sum(cross(ax, n) * u_w, -1) + jnp.sum(n * cross(om_s, wg.arm_b), -1))
             + jnp.sum(n * cross(om, current_b), -1))
    f_t = -(m_n * wn_w)[:, None] * cross(om_s, n)
    F = -(m_n * kappa)[:, None] * n + f_t
    M = -(m_n * wn_w)[:, None] * cross(u_w, n) - (i_p * adot)[:, None] * cross(om_s, pa)
    z_dot = jnp.zeros((f.shape[0], 2), dt)
    area = w.chord * w.span
    model = p.wing_model
    if model in ("unsteady", "quasi-steady"):
        # Garrick's leading-edge suction replaces the acyclic edge suction of Kirchhoff's terms
        F = F - jnp.sum(f_t * ch, -1)[:, None] * ch
        rho = envm.blend_density(env, f)
        mu = env.mu_air + f * (env.mu_water - env.mu_air)
        gam = lag_circulation(p.wing_aero, uc, 0.25 * w.chord * adot - wn, state.wagner, rho, mu, w.chord)
        w_ind = w.induced @ gam
        f_n, f_c, m_p, z_dot = section_loads(p.wing_aero, model, uc, wn, adot, w_ind, state.wagner, rho, mu,
                                             w.chord, w.span)
        F = F + f_n[:, None] * n + f_c[:, None] * ch
        M = M + m_p[:, None] * pa
    else:
        rho_d = env.rho_water * f if model == "paper-averaged" else envm.blend_density(env, f)
        F = F - 0.5 * (rho_d * area)[:, None] * ((w.cd_normal * wn * jnp.abs(wn))[:, None] * n
                                                   + (w.cf_chord * uc * jnp.abs(uc))[:, None] * ch)
        if model == "paper-averaged":
            # the dry share keeps the quasi-steady polar (lift in flight), the wet share gets the
            # paper's time-averaged flapping thrust
            rho_a = env.rho_air * (1.0 - f)
            zero = jnp.zeros_like(wn)
            f_n, f_c, m_p, _ = section_loads(p.wing_aero, "quasi-steady", uc, wn, adot, zero, jnp.zeros_like(z_dot),
                                             rho_a, env.mu_air + zero, w.chord, w.span)
            thrust = paper_averaged_thrust(p.wing_aero, env.rho_water, f, w.te_arm, th_dot, w.chord, w.span)
            F = F + f_n[:, None] * n + (f_c + thrust)[:, None] * ch
            M = M + m_p[:, None] * pa
    g9 = jnp.concatenate([n, cross(r, n), onehot * jnp.sum(wg.arm_b * n, -1)[:, None]], -1)
    e9 = jnp.concatenate([jnp.zeros_like(pa), pa, onehot * jnp.sum(ax * pa, -1)[:, None]], -1)
    hinge = onehot.T @ (jnp.sum(wg.arm_b * F, -1) + jnp.sum(ax * M, -1))
    gen = jnp.concatenate([jnp.sum(F, 0), jnp.sum(cross(r, F) + M, 0), hinge])
    return gen, g9, e9, m_n, i_p, z_dot


def wing_loads(p: VehicleParams, env: Environment, state: State, nu_dot, t=0.0):
    """Total fluid load on the wing strips for prescribed accelerations ``nu_dot`` (9,).

    The generalised force (9,: force and moment on the body about the CG, moments about the
    W1-W3 hinges) including the strips' added-mass reaction -M_A nu_dot, and the Wagner-state
    rates. The state's wing angles set the geometry; for prescribed-motion checks.
    """
    state = complete_state(p, state)
    R = R_from_quat(state.quat_be)
    zero3 = jnp.zeros((3,), state.velocity_b.dtype)
    wg = wing_geometry(p, state.wing_angle, jnp.zeros_like(state.rotor_speed), state.wing_angle)
    im = immersion(p, env, state, wg, t, R)
    gen, g9, e9, m_n, i_p, z_dot = strip_loads(p, env, state, wg, im, R, matTvec(R, env.wind_e),
                                               matTvec(R, env.current_e), state.wing_rate + zero3, t)
    return gen - (m_n * (g9 @ nu_dot)) @ g9 - (i_p * (e9 @ nu_dot)) @ e9, z_dot


def _strip_drag(p: VehicleParams, env: Environment, state: State, wg: Held, im: Immersion, R, wind_b, current_b, t):
    """Flat-plate normal drag and skin friction of the strips held at their angles (body wrench).

    Strip velocities along the normal and the chord = J [v - v_wind; omega] - f (water - wind) . dir,
    with the wave orbital velocity at each strip in its wet share. Written as broadcast sums
    over at most the strip count (no dot kernels: the passive model's single-kernel form).
    """
    w = p.wings
    f = im.strip_fraction
    jn, jc = wg.jac_normal, wg.jac_chord
    tw = jnp.concatenate([state.velocity_b - wind_b, state.omega_b])
    cw = current_b - wind_b
    vn = jnp.sum(jn * tw, -1) - f * jnp.sum(wg.normal_b * cw, -1)
    vc = jnp.sum(jc * tw, -1) - f * jnp.sum(wg.chord_b * cw, -1)
    if env.waves.amplitude.shape[0] > 0:  # static: wave orbital velocity at each strip
        orb_b = matTvec(R, envm.orbital_velocity(env, state.position_e + matvec(R, wg.center_b), t))
        vn = vn - f * jnp.sum(orb_b * wg.normal_b, -1)
        vc = vc - f * jnp.sum(orb_b * wg.chord_b, -1)
    area = w.chord * w.span
    cd_area, cf_area = w.cd_normal * area, w.cf_chord * area
    rho = envm.blend_density(env, f)
    fn = -0.5 * rho * cd_area * vn * jnp.abs(vn)
    fc = -0.5 * rho * cf_area * vc * jnp.abs(vc)
    return jnp.sum(fn[:, None] * jn + fc[:, None] * jc, 0)


def _entry_passive(p: VehicleParams, env: Environment, wg: Held, rates: Immersion, nu_r):
    """``entry_wrench(p, env, wg, rates, nu_r)`` (6,) as broadcast sums (the passive model's form)."""
    scale = env.rho_water / 1000.0
    w = p.wings
    g6 = wg.jac_normal
    a = scale * rates.strip_fraction * w.added_mass_normal * jnp.sum(g6 * nu_r, -1)
    b = scale * rates.strip_fraction * w.added_inertia_pitch * jnp.sum(w.span_axis_b * nu_r[3:], -1)
    ell_m = jnp.sum((scale * rates.ellipsoid_fraction)[:, None, None] * p.ellipsoids.added_mass, 0)
    ell = jnp.sum(ell_m * nu_r, -1)
    strips = jnp.sum(a[:, None] * g6, 0) + jnp.concatenate([jnp.zeros((3,), a.dtype), jnp.sum(b[:, None] * w.span_axis_b, 0)])
    return -p.entry_momentum * (strips + ell)


def derivative_held(p: VehicleParams, env: Environment, state: State, wg: Held, t, _general=False) -> State:
    """The derivative with the held commands (``hold_controls``); ``state`` must be complete.

    ``_general`` forces the per-strip formulation in the passive model too (for the tests that
    check the two agree). Generalised velocities nu = [v_b; omega_b; wing rates]: with dynamic
    servos the wing angles are degrees of freedom of their own (9x9 mass matrix with the wings' added mass coupling
    them to the body); with ideal servos they follow the commands (6x6).
    """
    dynamic = p.servo_model == "dynamic"
    R = R_from_quat(state.quat_be)
    ez_b = R[2]
    v, om = state.velocity_b, state.omega_b
    dt = v.dtype
    g = env.gravity
    wing_rate = state.wing_rate if dynamic else jnp.zeros((3,), dt)
    if dynamic:
        wg = wing_geometry(p, state.wing_angle, wg.throttle, wg.command)
    passive = p.wing_model == "potential" and not dynamic and not _general
    im = immersion(p, env, state, wg, t, R, elementwise=passive)

    # ---- fluid velocities seen by the body (uniform wind and current; wave orbital at strips)
    current_b = matTvec(R, env.current_e)
    wind_b = matTvec(R, env.wind_e)
    fbar = im.hull_fraction
    v_fluid_cg = wind_b + fbar * (current_b - wind_b)
    rho_cg = envm.blend_density(env, fbar)

    # ---- gravity and buoyancy (buoyancy at the centre of the submerged volume)
    f_grav = -p.mass * g * ez_b
    f_buoy = env.rho_water * g * im.submerged_volume * ez_b
    m_buoy = env.rho_water * g * cross(im.buoyancy_moment_arm_b, ez_b)

    # ---- fuselage force coefficients (both media, blended density) and water damping
    v_r = v - v_fluid_cg
    f_body, m_body = body_fluid_wrench(p, rho_cg, v_r, om)
    nu_r = jnp.concatenate([v - current_b, om])  # relative to the current
    d = p.damping
    damp = -fbar * (d.linear + d.quadratic * jnp.abs(nu_r)) * nu_r

    # ---- wing strips. Passive model (potential flow, wings held): the strips' added mass joins the
    # body-level Kirchhoff terms (exact without wing rates, and cheaper); otherwise each strip has
    # its own loads and added-mass rows g9, e9 (wing rates are degrees of freedom)
    if passive:
        strips = jnp.concatenate([_strip_drag(p, env, state, wg, im, R, wind_b, current_b, t), jnp.zeros((3,), dt)])
        z_dot = jnp.zeros_like(state.wagner)
        M_body = added_mass_matrix(p, env, wg, im, elementwise=True)
    else:
        strips, g9, e9, m_n, i_p, z_dot = strip_loads(p, env, state, wg, im, R, wind_b, current_b, wing_rate, t)
        M_body = (env.rho_water / 1000.0) * (im.ellipsoid_fraction @ p.ellipsoids.added_mass.reshape(-1, 36)).reshape(6, 6)

    # ---- rotors (they ride on the wings and tilt with them)
    if passive:  # wings held: the body wrench alone (the same sums without the zero wing rates)
        rot_body, rotor_accel = rotor_wrench(p, env, state, wg, t, R, wind_b, current_b)
        rot_gen = jnp.concatenate([rot_body, jnp.zeros((3,), dt)])
    else:
        rot_gen, rotor_accel = rotor_wrench(p, env, state, wg, t, R, wind_b, current_b, wing_rate=wing_rate)

    # ---- body-level added mass (hull ellipsoids; with the strips in the passive model): Kirchhoff
    # form (Coriolis, Munk moment, current)
    # current constant in E: d/dt(v_c in body) = -omega x v_c, so M_A nu_r_dot adds M_A [omega x v_c; 0]
    if passive:  # the same products as broadcast sums
        pa, dcur = jnp.sum(M_body * nu_r, -1), jnp.sum(M_body[:, :3] * cross(om, current_b), -1)
    else:
        twists = jnp.stack([nu_r, jnp.concatenate([cross(om, current_b), jnp.zeros_like(om)])], 1)
        products = M_body @ twists
        pa, dcur = products[:, 0], products[:, 1]
    pa1, pa2 = pa[:3], pa[3:]
    c_a = jnp.concatenate([cross(om, pa1), cross(om, pa2) + cross(nu_r[:3], pa1)])
    c_rb = jnp.concatenate([cross(om, p.mass * v), cross(om, matvec(p.inertia_b, om))])
    tau6 = (jnp.concatenate([f_grav + f_buoy + f_body, m_buoy + m_body]) + damp - c_rb - c_a - dcur)
    tau = jnp.concatenate([tau6, jnp.zeros((3,), dt)]) + strips + rot_gen
    nu9_r = jnp.concatenate([nu_r, wing_rate])
    if p.water_entry:  # static: entering elements take their added-mass momentum from the body
        rates = entering_rates(p, env, state, wg, im, R, t)
        if passive:
            tau = tau + jnp.concatenate([_entry_passive(p, env, wg, rates, nu_r), jnp.zeros((3,), dt)])
        else:
            tau = tau + entry_wrench(p, env, wg, rates, nu9_r, g9, e9)

    # ---- mass matrix: rigid body, servo rotors, added mass of strips and ellipsoids
    if passive:
        M_A = None  # only its 6x6 body block, M_body, enters below
    elif _general:
        # one product over the strips' rows [g9; e9] weighted by [m_n; i_p]
        M_A = (m_n[:, None] * g9).T @ g9 + (i_p[:, None] * e9).T @ e9 + _pad_to(M_body, 9)
    else:  # only the blocks the solves read (the same sums as M_A's, a third of the products)
        M_A = strip_mass_blocks(m_n, i_p, g9, e9, M_body)
    fixed = p.mount == "fixed"
    if dynamic:
        tau = jnp.concatenate([tau[:6], tau[6:] + servo_torque(p.servos, state.wing_angle, state.wing_rate, wg.command)])
        if _general:  # the assembled 9x9 matrix, Gauss-Jordan (the reference of solve_mass_blocks)
            M_rb = _pad_to(rigid_body_mass_matrix(p), 9) + jnp.pad(jnp.diag(p.servos.inertia), ((6, 0), (6, 0)))
            if fixed:  # the stand holds the body's velocities: only the wings accelerate (hinge block)
                nu_dot = jnp.concatenate([jnp.zeros((6,), dt), solve_spd((M_rb + M_A)[6:, 6:], tau[6:])])
            else:
                nu_dot = solve_spd(M_rb + M_A, tau)
        else:  # the hinge block is diagonal (solve_mass_blocks)
            d_hinge = p.servos.inertia + M_A.hinge
            if fixed:
                nu_dot = jnp.concatenate([jnp.zeros((6,), dt), tau[6:] / d_hinge])
            else:
                nu_dot = solve_mass_blocks(rigid_body_mass_matrix(p) + M_A.body, M_A.coupling, d_hinge, tau[:6], tau[6:])
        angle_dot, rate_dot = state.wing_rate, nu_dot[6:]
    elif fixed:
        nu_dot = jnp.zeros((6,), dt)
        angle_dot = rate_dot = jnp.zeros((3,), dt)
    elif _general:  # Gauss-Jordan, the reference of solve_spd_ldl
        nu_dot = solve_spd(rigid_body_mass_matrix(p) + M_A[:6, :6], tau[:6])
        angle_dot = rate_dot = jnp.zeros((3,), dt)
    else:  # LDL^T of the lower triangle, entry by entry (20-30 % faster than Gauss-Jordan here)
        nu_dot = solve_spd_ldl(rigid_body_mass_matrix(p) + (M_body if passive else M_A.body), tau[:6])
        angle_dot = rate_dot = jnp.zeros((3,), dt)

    return State(
        position_e=matvec(R, v),
        quat_be=quat_derivative(state.quat_be, om),
        velocity_b=nu_dot[:3],
        omega_b=nu_dot[3:6],
        rotor_speed=rotor_accel,
        wing_angle=angle_dot,
        wing_rate=rate_dot,
        wagner=z_dot,
    )


def energy(p: VehicleParams, env: Environment, state: State, controls: Controls, t=0.0):
    """Kinetic energy 1/2 nu^T (M_RB + M_A) nu (still water) plus gravity potential."""
    wg = hold_controls(p, controls)
    M = rigid_body_mass_matrix(p) + added_mass_matrix(p, env, wg, immersion(p, env, state, wg, t))
    nu = jnp.concatenate([state.velocity_b, state.omega_b])
    return 0.5 * nu @ M @ nu + p.mass * env.gravity * state.position_e[2]


def momentum_e(p: VehicleParams, env: Environment, state: State, controls: Controls, t=0.0):
    """Linear and angular impulse (body + fluid) in the inertial frame, about the origin."""
    R = R_from_quat(state.quat_be)
    wg = hold_controls(p, controls)
    M = rigid_body_mass_matrix(p) + added_mass_matrix(p, env, wg, immersion(p, env, state, wg, t, R))
    h = M @ jnp.concatenate([state.velocity_b, state.omega_b])
    lin_e = matvec(R, h[:3])
    ang_e = matvec(R, h[3:]) + cross(state.position_e, lin_e)
    return lin_e, ang_e
