"""Batched passive model: many vehicles at once, laid out so that XLA vectorizes over them.

The passive model is the vehicle with its wings held (wing model ``potential``, ``ideal``
servos): hull volume elements and ellipsoids, added mass in the mass matrix (Kirchhoff terms,
Munk moment, water entry), hull damping, fuselage coefficients, strip drag and the rotors.
:func:`passive_rollout` integrates it for a batch of initial states with the same RK4 step,
quaternion projection and health checks as :func:`zspuffin.sim.rollout` with a ``Hold``
controller; ``tests/test_speed_paths.py`` checks that the two agree.

Layout ("structure of arrays", batch last): every per-vehicle quantity is an array whose
trailing axis is the batch, vectors carry their components on the leading axis ((3, B)),
per-element quantities are (elements, B) and the vehicle's constants broadcast along the batch
((S, 1)). Each XLA kernel then runs one vectorized loop over the batch instead of many tiny
per-vehicle operations, and there are no batched small matrix products. When JAX has several
CPU devices (``use_all_cores()`` before the first computation) the batch is split over them
with ``shard_map``, one core each. The same kernel with an empty batch shape is the single
vehicle's passive derivative (:func:`passive_derivative`). See docs/speed.md.

Any other model or controller: :func:`rollout_batch`, ``jax.vmap(rollout)``'s result with the
batch split over the CPU devices and run one vehicle (or one vmapped chunk) at a time on each.
"""

from __future__ import annotations

import os
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from . import environment as envm
from .batch_full import (
    TRIL,
    TRIL_FLAT,
    body_rows,
    body_terms,
    box_fraction,
    cross_rows,
    dot_rows,
    ellipsoid_rows,
    healthy_rows,
    kinematics_rows,
    lead_sum,
    matrows,
    rotation_rows,
    rk4_rows,
    rotor_rows,
    sum_ordered,
)
from .dynamics import solve_spd_ldl as _solve  # LDL^T of the batch's 6x6 mass matrices
from .dynamics import full_volume, hold_controls, rigid_body_mass_matrix
from .sim import (
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_OUT_OF_BOUNDS,
    Trajectory,
    check_controller_rate,
    is_passive,
    rollout,
    steps_for,
)
from .types import Controls, Environment, State, VehicleParams, complete_state, pytree, replace

CHUNK = 128  # vehicles per chunk of a device's share (see passive_rollout)
# rollout_batch's batched full model: a chunk's RK4 loop must stay under XLA:CPU's single-function
# threshold (sim.XLA_CPU_BACKEND_OPTIONS, 8 MiB): 32 vehicles of 40 strips in float64 do (64 do
# not, measured 2026-12-15); fewer strips or float32 leave room, but larger chunks ran no faster
FULL_CHUNK = 32
FULL_CHUNK_STRIP_BYTES = 32 * 40 * 8  # chunk x strips x bytes per number that fits


def full_chunk(p: VehicleParams, dtype) -> int:
    """Default chunk of rollout_batch's batched kernel: FULL_CHUNK, halved until the chunk's
    strips fit FULL_CHUNK_STRIP_BYTES."""
    per = max(p.wings.chord.shape[0], 1) * jnp.dtype(dtype).itemsize
    chunk = FULL_CHUNK
    while chunk > 1 and chunk * per > FULL_CHUNK_STRIP_BYTES:
        chunk //= 2
    return chunk


def use_all_cores(n: int | None = None):
    """Give JAX one CPU device per core (call before the first JAX computation).

    ``passive_rollout`` and ``rollout_batch`` split their batch over the CPU devices; JAX starts
    with one unless told.
    Returns the number asked for; has no effect once JAX's CPU backend is running.
    """
    n = (os.cpu_count() or 1) if n is None else n
    jax.config.update("jax_num_cpu_devices", int(n))
    return n


def _over_devices(run, batch: int, devices: int | None, in_specs, out_specs):
    """``run`` split over at most ``devices`` CPU devices (default: all), as many as divide the
    batch, with ``shard_map`` (specs name the batch axis "batch"); ``run`` itself on one."""
    cpus = jax.devices("cpu")
    n = len(cpus) if devices is None else devices
    n = max(1, min(n, len(cpus)))
    while batch % n:
        n -= 1
    if n == 1:
        return run
    from jax.sharding import Mesh

    return jax.shard_map(run, mesh=Mesh(np.array(cpus[:n]), ("batch",)), in_specs=in_specs, out_specs=out_specs,
                         check_vma=False)


@pytree
class Kernel:
    """Constants of the passive model at held controls, for a batch of ``nb`` trailing axes.

    Contractions over the elements are matrix products (constant matrix @ (elements, B)): one
    GEMM per sum. Element scalars that multiply per-vehicle arrays are (n, 1...).
    """

    cell_c: jax.Array  # (N, 3) hull cell centres
    cell_size: jax.Array  # (3, N, 1...)
    cell_vol: jax.Array  # (N, 1...)
    proj: jax.Array  # (4S, 3) [mid-chords; chords; span axes; normals] at the held angles
    strip_cT: jax.Array  # (3, S) mid-chords
    jac: jax.Array  # (2S, 6) [[n, r x n]; [c, r x c]]
    jacT: jax.Array  # (6, 2S)
    dirs: jax.Array  # (2S, 3) [n; c]
    spanT: jax.Array  # (3, S)
    span_ax: jax.Array  # (S, 3)
    chord: jax.Array  # (S, 1...)
    span: jax.Array
    thick: jax.Array
    strip_vol: jax.Array
    m_n: jax.Array  # (S, 1...) kg, fully wetted normal added mass
    i_p: jax.Array  # (S, 1...) kg m^2, pitch added inertia
    drag_area: jax.Array  # (2S, 1...) [cd_normal; cf_chord] * chord * span
    am: jax.Array  # (21, S + E) fully wetted 6x6 added mass of each strip and ellipsoid, lower triangle (TRIL)
    ell_c: jax.Array  # (3, E, 1...)
    ell_semi: jax.Array  # (3, E, 1...)
    ell_vol: jax.Array  # (E, 1...)
    ell_am6: jax.Array  # (6 E, 6) the ellipsoids' added-mass matrices, stacked
    rigid: jax.Array  # (6, 6, 1...) rigid-body mass matrix
    hub: jax.Array  # (3, R, 1...) rotor hubs at the held angles
    axis: jax.Array  # (3, R, 1...) thrust axes
    throttle: jax.Array  # (R,)
    full_volume: jax.Array


def make_kernel(p: VehicleParams, controls: Controls, nb: int = 1) -> Kernel:
    """The passive model's constants at ``controls`` for ``nb`` trailing batch axes."""
    wg = hold_controls(p, controls)
    jac = jnp.concatenate([wg.jac_normal, wg.jac_chord])
    ex = (1,) * nb
    vec = lambda a: jnp.moveaxis(a, -1, 0).reshape((3, a.shape[0]) + ex)  # (n, 3) -> (3, n, 1...)
    sca = lambda a: a.reshape(a.shape + ex)
    w, el = p.wings, p.ellipsoids
    area = w.chord * w.span
    return Kernel(
        cell_c=p.hull.center_b, cell_size=vec(p.hull.size), cell_vol=sca(p.hull.volume),
        proj=wg.projections, strip_cT=wg.center_b.T, jac=jac, jacT=jac.T,
        dirs=jnp.concatenate([wg.normal_b, wg.chord_b]), spanT=w.span_axis_b.T, span_ax=w.span_axis_b,
        chord=sca(w.chord), span=sca(w.span), thick=sca(w.thickness_eq), strip_vol=sca(w.volume),
        m_n=sca(w.added_mass_normal), i_p=sca(w.added_inertia_pitch),
        drag_area=sca(jnp.concatenate([w.cd_normal * area, w.cf_chord * area])),
        am=jnp.concatenate([wg.added_mass_b, el.added_mass.reshape(-1, 36)])[:, TRIL_FLAT].T,
        ell_c=vec(el.center_b), ell_semi=vec(el.semi_axes), ell_vol=sca(el.volume),
        ell_am6=el.added_mass.reshape(-1, 6), rigid=sca(rigid_body_mass_matrix(p)),
        hub=vec(wg.rotor_hub_b), axis=vec(wg.rotor_axis_b), throttle=wg.throttle, full_volume=full_volume(p),
    )


def _check(p: VehicleParams):
    if not is_passive(p):
        raise ValueError("the batched passive model needs wing_aero.model = potential and servos.model = ideal "
                         f"(got {p.wing_model!r}, {p.servo_model!r}); use jax.vmap(rollout) for the others")


# --------------------------------------------------------------------------- the derivative
def _rows(c, R, i):
    """Row i of R dotted with body points: c (n, 3) -> (n, ...)."""
    return c @ jnp.stack(R[i])


def _surface(env, pos, R, c, z, t):
    """Surface elevation over body points c (n, 3) whose heights z are known."""
    if env.waves.amplitude.shape[0] == 0:  # static: calm water
        return jnp.zeros_like(z)
    return envm.surface_elevation(env, pos[0] + _rows(c, R, 0), pos[1] + _rows(c, R, 1), t)


def derivative_soa(p: VehicleParams, env: Environment, k: Kernel, x, t):
    """d/dt of a SoA state x = (position (3, ...), quat (4, ...), velocity (3, ...), omega (3, ...),
    rotor speed (R, ...)): the passive branch of ``dynamics.derivative_held``, term by term."""
    pos, q, v, om, w_rot = x
    R = rotation_rows(q)
    ez = jnp.stack(R[2])
    scale = env.rho_water / 1000.0
    # ---- immersion: box cells, strips (boxes), ellipsoids (exact caps)
    if k.cell_vol.shape[0] > 0:  # static
        zc = pos[2] + k.cell_c @ ez
        aez = jnp.abs(ez)[:, None]
        f_cell, _ = box_fraction(p, zc, _surface(env, pos, R, k.cell_c, zc, t), k.cell_size[0] * aez[0],
                                 k.cell_size[1] * aez[1], k.cell_size[2] * aez[2])
        v_cell = f_cell * k.cell_vol
    n = k.chord.shape[0]
    # heights of the mid-chords, vertical components of the edges: four products, not one of
    # (4S, 3) sliced (XLA recomputes a fused product whole in each user of a slice)
    proj = [k.proj[i * n:(i + 1) * n] @ ez for i in range(4)]
    z_s = pos[2] + proj[0]
    f_s, d_s = box_fraction(p, z_s, _surface(env, pos, R, k.proj[:n], z_s, t), k.chord * jnp.abs(proj[1]),
                            k.span * jnp.abs(proj[2]), k.thick * jnp.abs(proj[3]))
    f_e, c_e, d_e = ellipsoid_rows(env, k.ell_c, k.ell_semi, pos, R, t)
    v_strip = f_s * k.strip_vol
    v_ell = f_e * k.ell_vol
    vol = lead_sum(v_strip)
    arm = k.strip_cT @ v_strip + jnp.sum(v_ell[None] * c_e, 1)
    if k.cell_vol.shape[0] > 0:
        vol = lead_sum(v_cell) + vol
        arm = arm + k.cell_c.T @ v_cell
    vol = vol + lead_sum(v_ell)
    fbar = vol / k.full_volume

    # ---- per-vehicle 3- and 6-vectors as tuples of rows from here on: XLA:CPU emits a loop over
    # a (3, B) or (6, B) array built by concatenating different expressions as scalar code
    # (a branch on the row), but rows of their own as vector loops over the batch
    vr, wr, ezr = (v[0], v[1], v[2]), (om[0], om[1], om[2]), R[2]
    cur, wnd = body_rows(R, env.current_e), body_rows(R, env.wind_e)

    # ---- strip drag (flat plate normal drag and skin friction), along [normals; chords]
    f2 = jnp.concatenate([f_s, f_s])
    vel = (matrows(k.jac, tuple(vr[i] - wnd[i] for i in range(3)) + wr)
           - f2 * matrows(k.dirs, tuple(cur[i] - wnd[i] for i in range(3))))
    if env.waves.amplitude.shape[0] > 0:  # static: wave orbital velocity at each strip
        pe = jnp.stack([pos[i] + _rows(k.proj[:n], R, i) for i in range(3)], -1)
        orb = envm.orbital_velocity(env, pe, t)  # (S, ..., 3) inertial
        orb_b = [orb[..., 0] * R[0][j] + orb[..., 1] * R[1][j] + orb[..., 2] * R[2][j] for j in range(3)]
        col = lambda j: k.dirs[:, j].reshape((-1,) + (1,) * (v.ndim - 1))
        vel = vel - f2 * sum_ordered([jnp.concatenate([orb_b[j], orb_b[j]]) * col(j) for j in range(3)])
    load = -0.5 * envm.blend_density(env, f2) * k.drag_area * vel * jnp.abs(vel)
    # two products of S terms, not one of 2S: XLA:CPU emits this (6, 2S) x (2S, B) product as a
    # scalar loop (a quarter of the kernel's time), the (6, S) x (S, B) ones as vector code
    drag = k.jacT[:, :n] @ load[:n] + k.jacT[:, n:] @ load[n:]

    # ---- added mass of the wetted strips and ellipsoids (6x6 per vehicle, flattened)
    # one product for the 21 entries of the symmetric matrix, M[i][j] its rows (separate arrays:
    # XLA would recompute an elementwise (36, B) result whole in each user of one entry)
    bs = v.shape[1:]
    m_low = k.am @ (scale * jnp.concatenate([f_s, f_e]))
    entry = {ij: m_low[r] for r, ij in enumerate(TRIL)}
    M = [[entry[(i, j) if i >= j else (j, i)] for j in range(6)] for i in range(6)]

    # ---- body-level terms with the added mass of the strips and ellipsoids (Kirchhoff form)
    base, nu_r, _, _ = body_terms(p, env, R, vr, wr, vol, arm, fbar, M)

    # ---- rotors (body wrench and rotor accelerations); (R, B) arrays, components as rows
    rotors = jax.tree.map(lambda a: a.reshape(a.shape + (1,) * (v.ndim - 1)), p.rotors)  # constants along the batch
    rot, accel, _ = rotor_rows(p, env, rotors, k.throttle.reshape(rotors.spin.shape), w_rot, pos, R, vr, wr, cur, wnd,
                               k.hub, k.axis, t)
    tau = [base[i] + drag[i] + rot[i] for i in range(6)]

    # ---- water entry: entering elements take their added-mass momentum from the body
    if p.water_entry:  # static
        v_up, spin_up = dot_rows(vr, ezr), cross_rows(ezr, wr)

        def rate(c, density):
            z_dot = v_up + matrows(c, spin_up)
            if env.waves.amplitude.shape[0] > 0:  # static
                z_dot = z_dot - envm.surface_elevation_rate(env, pos[0] + _rows(c, R, 0), pos[1] + _rows(c, R, 1), t)
            return jnp.maximum(-density * z_dot, 0.0)

        r_s = rate(k.proj[:n], d_s)
        r_e = rate(jnp.moveaxis(k.ell_c.reshape(3, -1), 0, -1), d_e)
        gnu = matrows(k.jac[:n], nu_r)
        enu = matrows(k.span_ax, wr)
        a = scale * r_s * k.m_n * gnu
        b = scale * r_s * k.i_p * enu
        ell_m = lead_sum(matrows(k.ell_am6, nu_r).reshape((-1, 6) + bs) * (scale * r_e)[:, None])
        ent_s, ent_p = k.jacT[:, :n] @ a, k.spanT @ b
        ent = [ent_s[i] + ell_m[i] if i < 3 else ent_s[i] + ent_p[i - 3] + ell_m[i] for i in range(6)]
        tau = [tau[i] - p.entry_momentum * ent[i] for i in range(6)]

    # ---- mass matrix solve
    if p.mount == "fixed":
        nu_dot = [jnp.zeros_like(c) for c in tau]
    else:
        nu_dot = _solve([[M[i][j] + k.rigid[i, j] for j in range(6)] for i in range(6)], tau, rows=True)
    pos_dot, qd = kinematics_rows(R, q, v, om)
    return (pos_dot, qd, jnp.stack(nu_dot[:3]), jnp.stack(nu_dot[3:]), accel)


def passive_derivative(p: VehicleParams, env: Environment, state: State, controls: Controls, t=0.0) -> State:
    """d(state)/dt of one vehicle through the batched kernel (empty batch shape); for checks."""
    _check(p)
    state = complete_state(p, state)
    k = make_kernel(p, controls, nb=0)
    x = (state.position_e, state.quat_be, state.velocity_b, state.omega_b, state.rotor_speed)
    d = derivative_soa(p, env, k, x, t)
    z = jnp.zeros_like(state.wing_angle)
    return State(d[0], d[1], d[2], d[3], d[4], z, z, jnp.zeros_like(state.wagner))


# --------------------------------------------------------------------------- rollout
def _rk4(p, env, k, x, t, dt):
    return rk4_rows(lambda xx, tt: derivative_soa(p, env, k, xx, tt), x, t, dt)


def _run_chunks(p, env, controls, x0, extra0, t0, chunk, **kw):
    """_run over consecutive chunks of the (local) batch, one after the other (lax.map)."""
    b = x0[0].shape[-1]
    if chunk <= 0 or chunk >= b or b % chunk:
        return _run(p, env, controls, x0, extra0, t0, **kw)
    n = b // chunk
    split = lambda a: jnp.moveaxis(a.reshape(a.shape[:-1] + (n, chunk)), -2, 0)  # (..., B) -> (n, ..., chunk)
    x, status, t_fail, xs = jax.lax.map(lambda a: _run(p, env, controls, a[0], a[1], t0, **kw),
                                        (tuple(map(split, x0)), tuple(map(split, extra0))))
    join = lambda a: jnp.moveaxis(a, 0, -2).reshape(a.shape[1:-1] + (b,))  # (n, ..., chunk) -> (..., B)
    return tuple(map(join, x)), join(status), join(t_fail), (None if xs is None else tuple(map(join, xs)))


@pytree
class BatchResult:
    """A batched passive rollout: final states and health per vehicle (batch on the leading axis)."""

    final_state: State  # the last healthy state of each vehicle, fields (B, ...)
    status: jax.Array  # (B,) int, sim.STATUS_*
    fail_time: jax.Array  # (B,) s, when the status left ok (nan if ok)
    states: State | None  # with record=True: states at every control step, fields (B, n + 1, ...)
    time: jax.Array | None  # with record=True: (n + 1,) s


def _run(p, env, controls, x0, extra0, t0, n_ctrl, sub, sim_dt, ctrl_dt, record, unroll):
    k = make_kernel(p, controls, nb=1)
    dtype = x0[0].dtype
    finite0, inside0 = healthy_rows(x0 + extra0, env)
    ctrl_ok = jnp.all(jnp.isfinite(controls.wing_angle_rad))  # the held wing angles are part of the state
    status0 = jnp.where(~finite0, STATUS_NONFINITE, jnp.where(~inside0, STATUS_OUT_OF_BOUNDS, STATUS_OK)).astype(jnp.int32)
    fail0 = jnp.where(status0 != STATUS_OK, t0, jnp.asarray(jnp.nan, dtype))

    def control_step(carry, j):
        x, status, t_fail = carry
        t = t0 + j * ctrl_dt
        new, _ = jax.lax.scan(lambda s, i: (_rk4(p, env, k, s, t + i * sim_dt, sim_dt), None), x,
                              jnp.arange(sub, dtype=dtype), unroll=unroll)
        finite, inside = healthy_rows(new, env)
        finite = finite & ctrl_ok
        new_status = jnp.where(status != STATUS_OK, status,
                               jnp.where(~finite, STATUS_NONFINITE, jnp.where(~inside, STATUS_OUT_OF_BOUNDS, STATUS_OK)))
        good = new_status == STATUS_OK
        x_out = tuple(jnp.where(good, a, b) for a, b in zip(new, x))
        t_fail = jnp.where((status == STATUS_OK) & ~good, t + ctrl_dt, t_fail)
        # one recorded array per control step (sim._pack: separate ones are not updated in place)
        return (x_out, new_status, t_fail), (jnp.concatenate(x_out) if record else None)

    (x, status, t_fail), xs = jax.lax.scan(control_step, (x0, status0, fail0), jnp.arange(n_ctrl, dtype=dtype))
    if record:
        ends = np.cumsum([a.shape[0] for a in x0])[:-1]
        xs = tuple(jnp.split(xs, ends, axis=1))
    return x, status, t_fail, xs


@partial(jax.jit, static_argnames=("duration", "sim_dt", "ctrl_dt", "record", "unroll", "devices", "chunk"))
def passive_rollout(params: VehicleParams, env: Environment, states: State, controls: Controls, duration: float,
                    sim_dt: float = 1e-3, ctrl_dt: float = 1e-2, t0=0.0, record: bool = False, unroll: int = 1,
                    devices: int | None = None, chunk: int = CHUNK) -> BatchResult:
    """Simulate a batch of passive vehicles for ``duration`` s (controls held, shared by all).

    ``states`` stacks the initial states on a leading batch axis (as for ``jax.vmap(rollout)``);
    params, environment and controls are shared. The result equals ``jax.vmap`` of
    ``rollout(params, env, state, Hold(), controls, duration, sim_dt, ctrl_dt, t0)`` (final
    state, status, fail time; with ``record`` the states at each control step) to round-off.
    The batch is split over ``devices`` CPU devices (default: all that JAX has, when they divide
    the batch), and each device's share runs in chunks of ``chunk`` vehicles one after the other
    (the whole rollout per chunk, so that a chunk's working set stays in the core's cache; a
    share that ``chunk`` does not divide runs whole). float32 runs: cast params, env, states and
    controls with ``sim.to_dtype``.
    """
    _check(params)
    n_ctrl, sub = steps_for(duration, sim_dt, ctrl_dt)
    states = complete_state(params, states)
    batch = states.velocity_b.shape[0]
    dtype = states.position_e.dtype
    t0 = jnp.asarray(t0, dtype)
    # SoA: components first, batch last
    x0 = tuple(a.T for a in (states.position_e, states.quat_be, states.velocity_b, states.omega_b, states.rotor_speed))
    run = partial(_run_chunks, chunk=chunk, n_ctrl=n_ctrl, sub=sub, sim_dt=sim_dt, ctrl_dt=ctrl_dt, record=record,
                  unroll=unroll)
    lead = P(None, "batch")
    run = _over_devices(run, batch, devices, in_specs=(P(), P(), P(), lead, lead, P()),
                        out_specs=(lead, P("batch"), P("batch"), P(None, None, "batch")))
    # the wing angles, rates and Wagner states only enter the first health check (they are held)
    extra0 = (states.wing_angle.T, states.wing_rate.T, states.wagner.reshape(batch, -1).T)
    x, status, t_fail, xs = run(params, env, controls, x0, extra0, t0)
    ideal = jnp.broadcast_to(controls.wing_angle_rad, (batch, 3)).astype(dtype)
    final = State(x[0].T, x[1].T, x[2].T, x[3].T, x[4].T, ideal, jnp.zeros_like(ideal), states.wagner)
    if not record:
        return BatchResult(final, status, t_fail, None, None)
    first = (states.position_e, states.quat_be, states.velocity_b, states.omega_b, states.rotor_speed)
    # (n, components, B) -> (B, n + 1, components), the layout of jax.vmap(rollout).state
    hist = [jnp.concatenate([f[:, None], jnp.transpose(h, (2, 0, 1))], 1) for f, h in zip(first, xs)]
    n1 = n_ctrl + 1
    later = jnp.broadcast_to(ideal[:, None], (batch, n_ctrl, 3))
    wing = jnp.concatenate([states.wing_angle[:, None], later], 1)
    rate = jnp.concatenate([states.wing_rate[:, None], jnp.zeros_like(later)], 1)
    wagner = jnp.broadcast_to(states.wagner[:, None], (batch, n1) + states.wagner.shape[1:])
    traj = State(*hist, wing, rate, wagner)
    times = jnp.concatenate([t0[None], (t0 + jnp.arange(n_ctrl, dtype=dtype) * ctrl_dt) + ctrl_dt])
    return BatchResult(final, status, t_fail, traj, times)


# --------------------------------------------------------------------------- any model
@partial(jax.jit, static_argnames=("controller", "duration", "sim_dt", "ctrl_dt", "unroll", "devices", "chunk",
                                   "batched_params", "batched_inputs", "record", "method"))
def rollout_batch(params: VehicleParams, env: Environment, states: State, controller, inputs, duration: float,
                  sim_dt: float = 1e-3, ctrl_dt: float = 1e-2, t0=0.0, unroll: int = 1, devices: int | None = None,
                  chunk: int | None = None, batched_params: bool = False, batched_inputs: bool = False,
                  record: bool = True, method: str = "auto", ctrl_state0=None) -> Trajectory:
    """``sim.rollout`` for a batch of initial states, any model and controller, on all cores.

    ``states`` stacks the initial states on a leading axis; so do ``params`` with
    ``batched_params`` and ``inputs`` with ``batched_inputs`` (otherwise they are shared). The
    result is ``jax.vmap(rollout)``'s (a Trajectory whose leaves have the batch in front, every
    control step included), to round-off. The batch is split over ``devices`` CPU devices
    (default: all that JAX has, see ``use_all_cores``; as many as divide the batch), and each
    device runs its share in chunks of ``chunk`` vehicles one after the other. ``method``:

    * ``"soa"``: the batched kernel of ``zspuffin.batch_full`` (the vehicles of a chunk side by
      side, batch last, the controller vmapped over them; ``chunk`` default ``full_chunk``: 32
      vehicles for up to 40 strips in float64; a larger batch is padded to whole chunks on every
      device). Shared params only.
    * ``"map"``: ``jax.lax.map`` over the vehicles (``chunk`` default 1: each vehicle is a
      single-vehicle rollout, which runs as one compiled function, docs/speed.md; larger chunks
      vmap the chunk's vehicles, a last, shorter chunk takes the remainder).
    * ``"auto"`` (default): ``"soa"`` unless ``batched_params``.

    ``ctrl_state0``: the controllers' initial states, stacked on a leading axis like the states
    (a previous run's ``final_ctrl_state``, to go on from where it stopped); by default each
    vehicle's ``controller.init``.

    The passive model with held controls has its own batched kernel: ``passive_rollout``. With
    ``record=False`` only the ends are kept (``time``, ``state``, ``controls`` and
    ``ctrl_states`` are None; final states, controller states, status and fail time remain), so
    a large batch over a long run does not hold every control step in memory.
    """
    if method not in ("auto", "soa", "map"):
        raise ValueError(f"method must be 'auto', 'soa' or 'map' (got {method!r})")
    if method == "soa" and batched_params:
        raise ValueError("method 'soa' needs shared params (batched_params=False); use method 'map'")
    method = ("map" if batched_params else "soa") if method == "auto" else method
    if chunk is None:
        dtype = jax.tree.leaves(states)[0].dtype
        chunk = 1 if method == "map" else full_chunk(params, dtype)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1 (got {chunk})")
    batch = jax.tree.leaves(states)[0].shape[0]
    for name, tree, on in (("params", params, batched_params), ("inputs", inputs, batched_inputs),
                           ("ctrl_state0", ctrl_state0, ctrl_state0 is not None)):
        sizes = {a.shape[0] if a.ndim else None for a in jax.tree.leaves(tree)} if on else set()
        if sizes and sizes != {batch}:
            raise ValueError(f"batched {name} must stack {batch} vehicles on their leading axis, as the states "
                             f"(leading sizes {sorted(sizes, key=str)})")
    states = complete_state(jax.tree.map(lambda a: a[0], params) if batched_params else params, states)
    t0 = jnp.asarray(t0, states.position_e.dtype)
    if method == "soa":
        from .batch_full import soa_rollout_batch

        n_ctrl, sub = steps_for(duration, sim_dt, ctrl_dt)
        check_controller_rate(controller, ctrl_dt)
        return soa_rollout_batch(params, env, states, controller, inputs, n_ctrl, sub, sim_dt, ctrl_dt, t0,
                                 batched_inputs, record, unroll, devices, chunk, _over_devices, ctrl_state0)
    own_cs = ctrl_state0 is not None

    def local(p, u, s, c):
        own = (p if batched_params else None, u if batched_inputs else None, s, c)  # what is per vehicle
        shared = lambda a, whole: whole if a is None else a
        def one(a):
            traj = rollout(shared(a[0], p), env, a[2], controller, shared(a[1], u), duration, sim_dt, ctrl_dt, t0,
                           ctrl_state0=a[3] if own_cs else None, unroll=unroll)
            return traj if record else replace(traj, time=None, state=None, controls=None, ctrl_states=None)

        return jax.lax.map(one, own, batch_size=None if chunk == 1 else chunk)

    lead = P("batch")
    run = _over_devices(local, batch, devices, in_specs=(lead if batched_params else P(),
                                                         lead if batched_inputs else P(), lead, lead), out_specs=lead)
    return run(params, inputs, states, ctrl_state0 if own_cs else ())


__all__ = ["BatchResult", "Kernel", "derivative_soa", "full_chunk", "make_kernel", "passive_derivative", "passive_rollout",
           "rollout_batch", "use_all_cores"]
