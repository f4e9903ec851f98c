"""The rollout engine: one loop for one vehicle and for a batch (batch last inside).

``run`` integrates a batch of complete states (batch in front) with a controller called for
all vehicles at once (``jax.vmap``) at each control step; its commands are held while RK4
integrates the batch in the physics' batch-last layout (``physics.derivative``); with ideal
servos the wing geometry is built once per control step (``physics.hold``). ``rollout`` is
``run`` for one vehicle (a batch of one).

The loop is ``start`` (the carry at t0), ``advance`` (control steps j0 <= j < j0 + count, the
step indices traced) and ``assemble`` (the Trajectory). Called outside jit, ``rollout`` and
``rollout_batch`` compile ``advance`` once and call it in segments of SEGMENT_STEPS control steps
(without recording, once): one compilation per vehicle structure, controller and batch shape
serves every duration, start time and initial state. Inside jit the same loop runs as one.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..core.integrators import rk4_step
from ..core.rows import REDUCE_ROWS
from ..core.types import (
    Controls,
    Environment,
    State,
    VehicleParams,
    complete_state,
    pytree,
)
from ..physics.constants import vehicle_constants
from ..physics.derivative import HELD_SERVO_MODELS, derivative, from_rows, hold, to_rows
from ..physics.strips import section_model

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_OUT_OF_BOUNDS = 2
STATUS_MESSAGES = {
    STATUS_OK: "ok",
    STATUS_NONFINITE: "non-finite state",
    STATUS_OUT_OF_BOUNDS: "left the world bounds",
}


@dataclasses.dataclass(frozen=True)
class Hold:
    """Passive controller: holds the controls given as its inputs.

    ``commands_are_inputs``: its commands are its inputs, so a batch that shares the inputs shares
    the commands, and ``run`` builds their held geometry once for the whole batch."""

    commands_are_inputs = True

    def init(self, inputs, state):
        return ()

    def __call__(self, inputs: Controls, ctrl_state, t, state):
        return ctrl_state, inputs


@pytree
class Trajectory:
    """A rollout: states, controller states and held controls at every control step, and the run's health."""

    time: jax.Array  # (n,) s, at each control step (first row: the initial state)
    state: State  # stacked (n, ...)
    controls: Controls  # stacked (n, ...), the commands applied from that time on
    ctrl_states: Any  # the controller's state at each control step, stacked (n, ...)
    status: jax.Array  # int, STATUS_*
    fail_time: jax.Array  # s, when the status left ok (nan if ok)
    final_state: State  # the last healthy state
    final_ctrl_state: Any


def check_controller_rate(controller, ctrl_dt: float):
    """Raise ValueError if the controller cannot run at ctrl_dt (its optional ``check_ctrl_dt``)."""
    check = getattr(controller, "check_ctrl_dt", None)
    if check is not None:
        check(ctrl_dt)


def _weakly_typed(x) -> bool:
    """A JAX array (or tracer) whose dtype gives way to the other operand's, as a Python number's."""
    return bool(getattr(x, "weak_type", False) or getattr(getattr(x, "aval", None), "weak_type", False))


def check_ctrl_state(controller, given, expected, batch: int | None = None):
    """Raise ValueError, naming the first difference, unless ``given`` (a ``ctrl_state0``) has the
    tree structure, shapes and dtypes of ``expected`` (the controller's own ``init``; with
    ``batch``, each leaf of ``given`` has the batch in front of ``expected``'s shape)."""
    name = f"{type(controller).__name__}.init"
    t_given, t_expected = jax.tree.structure(given), jax.tree.structure(expected)
    if t_given != t_expected:
        raise ValueError(f"ctrl_state0 is not a state of this controller: {name} gives {t_expected}, "
                         f"ctrl_state0 is {t_given}")
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(given), jax.tree.leaves(expected)):
        want = ((batch,) if batch is not None else ()) + tuple(jnp.shape(b))
        got, dt_got, dt_want = tuple(jnp.shape(a)), jnp.result_type(a), jnp.result_type(b)
        # (a plain number or a weakly typed array from init takes the given leaf's dtype, as scan's carry)
        typed = hasattr(b, "dtype") and not _weakly_typed(b) and not _weakly_typed(a)
        if got != want or (typed and dt_got != dt_want):
            raise ValueError(f"ctrl_state0{jax.tree_util.keystr(path)} has shape {got} and dtype {dt_got}; "
                             f"{name} gives shape {want} and dtype {dt_want}"
                             + (f" ({batch} vehicles in front)" if batch is not None else ""))


def steps_for(duration: float, sim_dt: float, ctrl_dt: float):
    """(control steps, physics steps per control step); structural errors raise here, at trace time."""
    if not (sim_dt > 0 and ctrl_dt > 0 and duration > 0):
        raise ValueError(f"duration ({duration}), sim_dt ({sim_dt}) and ctrl_dt ({ctrl_dt}) must be > 0")
    sub = round(ctrl_dt / sim_dt)
    if sub < 1 or abs(sub * sim_dt - ctrl_dt) > 1e-9 * ctrl_dt:
        raise ValueError(f"ctrl_dt ({ctrl_dt}) must be a whole multiple of sim_dt ({sim_dt})")
    n = math.ceil(round(duration / ctrl_dt, 9))
    return n, sub


def _pack(tree, dtype, batched: bool = False):
    """The leaves of ``tree`` of ``dtype`` as one flat vector, and the other leaves (a list);
    ``batched``: leaves with a batch in front, one row (B, F) per vehicle.

    A rollout records one such vector per control step: one in-place update of one buffer.
    As separate leaves, XLA:CPU's multi-output fusion merges their updates into one fusion,
    which it cannot emit in place: it rewrote every recorded row at every control step.
    """
    leaves = jax.tree.leaves(tree)
    lead = (leaves[0].shape[0],) if batched else ()
    same = [jnp.reshape(x, lead + (-1,)) for x in leaves if x.dtype == dtype]
    other = [x for x in leaves if x.dtype != dtype]
    return (jnp.concatenate(same, -1) if same else jnp.zeros(lead + (0,), dtype)), other


def _unpack(packed, like, dtype, batched: bool = False):
    """Inverse of ``_pack`` for stacked records (leading axis n), shaped as the tree ``like``;
    ``batched``: records (n, B, F) of leaves like (B, ...), returned as (B, n, ...)."""
    vec, other = packed
    leaves, treedef = jax.tree.flatten(like)
    lead = vec.shape[:-1]
    out, i, j = [], 0, 0
    for x in leaves:
        shape = x.shape[1:] if batched else x.shape
        if x.dtype == dtype:
            n = math.prod(shape)
            out.append(vec[..., i:i + n].reshape(lead + shape))
            i += n
        else:
            out.append(other[j])
            j += 1
        if batched:
            out[-1] = jnp.swapaxes(out[-1], 0, 1)
    return jax.tree.unflatten(treedef, out)


def healthy_rows(x, env):
    """Per vehicle (batch last): every state entry finite, and the CG inside the world bounds;
    x a tuple of arrays (..., B)."""
    rows = [jnp.isfinite(a.reshape(-1, a.shape[-1])) for a in x]
    finite = jnp.all(jnp.stack([jnp.all(r[i:i + REDUCE_ROWS], axis=0) for r in rows
                                for i in range(0, r.shape[0], REDUCE_ROWS)]), axis=0)
    pos = x[0]
    inside = ((jnp.abs(pos[0]) <= env.bounds_xy) & (jnp.abs(pos[1]) <= env.bounds_xy)
              & (pos[2] >= env.bounds_z[0]) & (pos[2] <= env.bounds_z[1]))
    return finite, inside


def _moving(p):
    """Which of the state's parts (``physics.derivative``'s x) can change: held wings keep their
    angles and rates, and a section model without lag keeps its Wagner states (their rates are
    zero); RK4 integrates the others only (the trapped water always)."""
    held = p.servo_model in HELD_SERVO_MODELS
    return (True,) * 5 + (not held, not held, section_model(p).lagged, True)


def rk4_rows(p, env, k, x, held, t, dt):
    """One RK4 step of the batch-last state x (its parts that can change), then unit quaternions."""
    moving = _moving(p)
    keep = lambda full: tuple(a for a, m in zip(full, moving) if m)

    def f(xm, tt):
        it = iter(xm)
        full = tuple(next(it) if m else a for a, m in zip(x, moving))
        return keep(derivative(p, env, k, full, held, tt))

    new = iter(rk4_step(f, keep(x), t, dt))
    new = tuple(next(new) if m else a for a, m in zip(x, moving))
    qn = new[1] / jnp.sqrt(jnp.sum(new[1] * new[1], axis=0, keepdims=True))
    return (new[0], qn) + new[2:]


def _held_start(p, x, u):
    """With ideal servos the wing angles follow the commands (their rates are zero)."""
    if p.servo_model in HELD_SERVO_MODELS:
        return x[:5] + (u[1], jnp.zeros_like(x[6])) + x[7:]
    return x


def step(p: VehicleParams, env: Environment, state: State, controls: Controls, t, dt) -> State:
    """One RK4 step of one complete state (or a batch, in front) with held controls."""
    single = state.velocity_b.ndim == 1
    if single:
        state, controls = jax.tree.map(lambda a: a[None], (state, controls))
    k = vehicle_constants(p)
    u = (controls.throttle.T, controls.wing_angle_rad.T)
    new = from_rows(rk4_rows(p, env, k, _held_start(p, to_rows(state), u), hold(p, k, u), t, dt))
    return jax.tree.map(lambda a: a[0], new) if single else new


def _where_batch(good, a, b):
    """Per vehicle a where ``good`` else b, for arrays with the batch in front."""
    return jnp.where(good.reshape(good.shape + (1,) * (a.ndim - 1)), a, b)


def start(env: Environment, states: State, controller, inputs, t0, batched_inputs: bool = False,
          ctrl_state0=None):
    """The loop's carry at t0 for a batch of complete states (batch in front): (states, controller
    states, status, fail time). ``ctrl_state0``: the controllers' initial states, batch in front
    (default: ``controller.init`` of each vehicle). An unhealthy state fails at t0 (and stays the
    "last" state, there being no other)."""
    dtype = states.position_e.dtype
    in_u = 0 if batched_inputs else None
    cs0 = jax.vmap(controller.init, in_axes=(in_u, 0))(inputs, states)  # (unused if ctrl_state0 is given)
    if ctrl_state0 is not None:
        ref = jax.tree.map(lambda a: a[0], cs0)
        check_ctrl_state(controller, ctrl_state0, ref, states.position_e.shape[0])
        cs0 = ctrl_state0
    finite0, inside0 = healthy_rows(to_rows(states), env)
    status0 = jnp.where(~finite0, STATUS_NONFINITE, jnp.where(~inside0, STATUS_OUT_OF_BOUNDS, STATUS_OK)).astype(jnp.int32)
    fail0 = jnp.where(status0 != STATUS_OK, t0, jnp.full(status0.shape, jnp.nan, dtype))
    return states, cs0, status0, fail0


def advance(p: VehicleParams, env: Environment, carry, controller, inputs, j0, count, n_ctrl, length: int | None,
            sub: int, sim_dt: float, ctrl_dt: float, t0, batched_inputs: bool = False, record: bool = True,
            unroll: int = 1):
    """Control steps j0 <= j < j0 + count of a run of n_ctrl + 1 (the last only asks the controller
    for its next command: the trajectory's last row of controls) from ``carry`` (``start``'s): the
    controller called for the whole batch (``jax.vmap``), zero-order hold, RK4, health per vehicle.
    j0, count and n_ctrl may be traced: one compilation serves any duration. Returns the carry and,
    with ``record``, the states, controls and controller states after each step, batch in front
    and ``length`` (>= count) rows (rows from count on are zeros); else None.
    """
    states, cs, status, t_fail = carry
    k = vehicle_constants(p)
    dtype = states.position_e.dtype
    last = jnp.asarray(n_ctrl).astype(dtype)  # (the step index j is a number of dtype)
    in_u = 0 if batched_inputs else None
    call = jax.vmap(controller, in_axes=(in_u, 0, None, 0))
    # commands shared by the whole batch (a Hold of shared inputs): one held geometry for all, with a
    # batch axis of 1 (the vehicle's constants broadcast along the batch, as (S, 1) arrays)
    shared = None
    if getattr(controller, "commands_are_inputs", False) and not batched_inputs:
        shared = hold(p, k, (jnp.asarray(inputs.throttle, dtype)[:, None], jnp.asarray(inputs.wing_angle_rad, dtype)[:, None]))

    def control_step(j, x, cs, status, t_fail):
        t = t0 + j * ctrl_dt
        cs_new, u = call(inputs, cs, t, from_rows(x))
        cu = (u.throttle.T, u.wing_angle_rad.T)
        held = hold(p, k, cu) if shared is None else shared  # (ideal servos: the geometry at the commands)
        new, _ = jax.lax.scan(lambda s, i: (rk4_rows(p, env, k, s, held, t + i * sim_dt, sim_dt), None),
                              _held_start(p, x, cu), jnp.arange(sub, dtype=dtype), unroll=unroll)
        finite, inside = healthy_rows(new, env)
        active = j < last
        new_status = jnp.where((status != STATUS_OK) | ~active, status,
                               jnp.where(~finite, STATUS_NONFINITE, jnp.where(~inside, STATUS_OUT_OF_BOUNDS, STATUS_OK)))
        good = (new_status == STATUS_OK) & active
        x_out = tuple(jnp.where(good, a, b) for a, b in zip(new, x, strict=True))
        cs_out = jax.tree.map(lambda a, b: _where_batch(good, a, b), cs_new, cs)
        t_fail = jnp.where((status == STATUS_OK) & (new_status != STATUS_OK), t + ctrl_dt, t_fail)
        rec = jax.tree.map(jnp.asarray, (from_rows(x_out), u, cs_out))  # (a controller may give numbers)
        return x_out, cs_out, new_status, t_fail, rec

    x0 = to_rows(states)
    def rec_like():  # what control_step records (its states have the carry's shapes), without the physics
        cs_new, u = call(inputs, cs, t0 + jnp.asarray(j0, dtype) * ctrl_dt, states)
        cs_out = jax.tree.map(lambda a, b: _where_batch(status == STATUS_OK, a, b), cs_new, cs)
        return jax.tree.map(jnp.asarray, (states, u, cs_out))

    if record:  # one packed vector per control step: one in-place update of one buffer (``_pack``)
        like = jax.eval_shape(rec_like)
        buf0 = jax.tree.map(lambda a: jnp.zeros((length,) + a.shape, a.dtype),
                            _pack(jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), like), dtype, batched=True))
    else:
        like, buf0 = None, ()

    def body(i, c):
        x, cs, status, t_fail, buf = c
        x, cs, status, t_fail, rec = control_step((j0 + i).astype(dtype), x, cs, status, t_fail)
        if record:
            buf = jax.tree.map(lambda b, r: jax.lax.dynamic_update_index_in_dim(b, r, i, 0), buf,
                               _pack(rec, dtype, batched=True))
        return x, cs, status, t_fail, buf

    x, cs, status, t_fail, buf = jax.lax.fori_loop(0, count, body, (x0, cs, status, t_fail, buf0))
    return (from_rows(x), cs, status, t_fail), (_unpack(buf, like, dtype, batched=True) if record else None)


def assemble(carry0, carry, records, n_ctrl: int, t0, ctrl_dt: float, xp=jnp) -> Trajectory:
    """The Trajectory of a run from ``carry0`` (``start``'s) to ``carry`` with the records of its
    n_ctrl + 1 steps (batch in front, or None without record); ``xp``: jax.numpy, or numpy for
    arrays outside jit."""
    states0, cs0 = carry0[:2]
    states, cs, status, t_fail = carry
    if records is None:
        return Trajectory(None, None, None, None, status, t_fail, states, cs)
    st, us, css = records
    batch = status.shape[0]
    # row k of controls is what was applied from time k on; the last row what would follow
    cat = lambda a, b: xp.concatenate([a[:, None], b[:, :n_ctrl]], 1)
    t0 = xp.asarray(t0)
    times = xp.concatenate([t0[None], (t0 + xp.arange(n_ctrl, dtype=t0.dtype) * ctrl_dt) + ctrl_dt])
    return Trajectory(xp.broadcast_to(times, (batch, n_ctrl + 1)), jax.tree.map(cat, states0, st), us,
                      jax.tree.map(cat, cs0, css), status, t_fail, states, cs)


def run(p: VehicleParams, env: Environment, states: State, controller, inputs, n_ctrl: int, sub: int,
        sim_dt: float, ctrl_dt: float, t0, batched_inputs: bool = False, record: bool = True,
        unroll: int = 1, ctrl_state0=None) -> Trajectory:
    """Integrate a batch of complete states (batch in front) for n_ctrl control steps in one loop
    (``start``, ``advance``, ``assemble``: the form for use inside jit; ``rollout`` and
    ``rollout_batch`` called outside it run the same loop in segments). Returns a Trajectory with
    the batch in front; with ``record=False`` its time, state, controls and controller states are None.
    """
    steps = lambda c, j0, count, n, length: advance(p, env, c, controller, inputs, j0, count, n, length, sub, sim_dt,
                                                    ctrl_dt, t0, batched_inputs, record, unroll)
    return simulate(steps, env, states, controller, inputs, n_ctrl, t0, ctrl_dt, batched_inputs, record, ctrl_state0)


def simulate(steps, env: Environment, states: State, controller, inputs, n_ctrl: int, t0, ctrl_dt: float,
             batched_inputs: bool = False, record: bool = True, ctrl_state0=None, compiled: bool = False,
             host_carry: bool = False) -> Trajectory:
    """``start``, the control steps and ``assemble`` of a run of n_ctrl control steps, with
    ``steps(carry, j0, count, n_ctrl, length)`` an ``advance`` (or its split over devices).
    Inside jit (``compiled`` False) one loop of the whole run; with ``compiled`` (``steps`` jitted,
    called outside jit) in segments (``drive``), the records joined on the host: the Trajectory's
    recorded leaves are numpy arrays, and with ``host_carry`` its final carry too."""
    if not compiled:
        carry0 = start(env, states, controller, inputs, t0, batched_inputs, ctrl_state0)
        carry, records = steps(carry0, 0, n_ctrl + 1, n_ctrl, n_ctrl + 1 if record else None)
        return assemble(carry0, carry, records, n_ctrl, t0, ctrl_dt)
    carry0 = start_jit(env, states, controller, inputs, t0, batched_inputs=batched_inputs, ctrl_state0=ctrl_state0)
    length = segment_length(carry0, record)
    carry, records = drive(carry0, lambda c, j0, count: steps(c, j0, count, np.int32(n_ctrl), length), n_ctrl,
                           length, record)
    host = lambda tree: jax.tree.map(np.asarray, tree)
    return assemble(host(carry0), host(carry) if host_carry else carry, records, n_ctrl, t0, ctrl_dt, xp=np)


# --------------------------------------------------------------------------- runs in segments
SEGMENT_STEPS = 1000  # control steps per call of a recording run's compiled loop (any duration: one compilation)
SEGMENT_BYTES = 64 * 2**20  # at most this much recorded per call: a large batch records shorter segments


def tracing(*trees) -> bool:
    """Whether any leaf is a tracer (called inside jit, vmap or grad)."""
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(trees))


def segment_length(carry, record: bool) -> int | None:
    """Control steps per call: SEGMENT_STEPS, halved until a segment's records of this batch fit
    SEGMENT_BYTES (the states and controller states, and as much again for the controls); None
    without record (one call runs the whole duration)."""
    if not record:
        return None
    row = 2 * sum(a.size * a.dtype.itemsize for a in jax.tree.leaves(carry[:2]))
    length = SEGMENT_STEPS
    while length > 1 and length * row > SEGMENT_BYTES:
        length //= 2
    return length


def drive(carry0, step, n_ctrl: int, length: int | None, record: bool):
    """Run ``step(carry, j0, count)`` (a compiled ``advance``) over the n_ctrl + 1 steps, at most
    ``length`` per call (all in one without record); the final carry and the records joined on
    the host (numpy, batch in front), or None."""
    i32 = np.int32  # (numpy scalars: no dispatch of their own)
    if not record:
        carry, _ = step(carry0, i32(0), i32(n_ctrl + 1))
        return carry, None
    carry, pieces = carry0, []
    for j0 in range(0, n_ctrl + 1, length):
        count = min(length, n_ctrl + 1 - j0)
        carry, rec = step(carry, i32(j0), i32(count))
        pieces.append(jax.tree.map(lambda a, n=count: np.asarray(a)[:, :n], rec))
    return carry, jax.tree.map(lambda *xs: np.concatenate(xs, 1), *pieces)


def to_device(tree):
    """The tree with its numpy leaves on the default device, in one transfer (JAX arrays stay where they are)."""
    leaves, treedef = jax.tree.flatten(tree)
    host = [i for i, a in enumerate(leaves) if isinstance(a, (np.ndarray, np.generic))]
    for i, a in zip(host, jax.device_put([leaves[i] for i in host]), strict=True):
        leaves[i] = a
    return jax.tree.unflatten(treedef, leaves)


start_jit = jax.jit(start, static_argnames=("controller", "batched_inputs"))
advance_jit = jax.jit(advance, static_argnames=("controller", "length", "sub", "sim_dt", "ctrl_dt", "batched_inputs",
                                             "record", "unroll"))


def rollout(params: VehicleParams, env: Environment, state0: State, controller, inputs, duration: float,
            sim_dt: float = 1e-3, ctrl_dt: float = 1e-2, t0=0.0, ctrl_state0=None, unroll: int = 1) -> Trajectory:
    """Simulate one vehicle for ``duration`` seconds: RK4 at sim_dt, controller every ctrl_dt
    (zero-order hold); ``run`` with a batch of one.

    ``controller`` is a hashable object with ``init(inputs, state)`` and
    ``__call__(inputs, ctrl_state, t, state) -> (ctrl_state, controls)``, and optionally
    ``check_ctrl_dt(ctrl_dt)``, which raises ValueError (at trace time) for a rate it cannot run at.
    ``ctrl_state0``: the controller's initial state (default ``controller.init``).

    Called outside jit, the loop runs compiled in segments of SEGMENT_STEPS control steps: one
    compilation serves every duration (and t0, and initial state) of the same vehicle structure and
    controller. Inside jit it is one loop of the run's length.
    """
    n_ctrl, sub = steps_for(duration, sim_dt, ctrl_dt)
    check_controller_rate(controller, ctrl_dt)
    state0 = complete_state(params, state0)
    if ctrl_state0 is not None:
        check_ctrl_state(controller, ctrl_state0, controller.init(inputs, state0))
    dtype = state0.position_e.dtype
    traced = tracing(params, env, state0, inputs, t0, ctrl_state0)
    one = lambda tree: jax.tree.map(lambda a: (jnp if traced else np).asarray(a)[None], tree)
    cs0 = None if ctrl_state0 is None else one(ctrl_state0)
    if traced:
        t0 = jnp.asarray(t0, dtype)
        traj = run(params, env, one(state0), controller, inputs, n_ctrl, sub, sim_dt, ctrl_dt, t0, unroll=unroll,
                   ctrl_state0=cs0)
        return jax.tree.map(lambda a: a[0], traj)
    t0 = np.asarray(t0, dtype)
    steps = lambda c, j0, count, n, length: advance_jit(params, env, c, controller, inputs, j0, count, n, length, sub,
                                                        sim_dt, ctrl_dt, t0, unroll=unroll)
    traj = simulate(steps, env, one(state0), controller, inputs, n_ctrl, t0, ctrl_dt, ctrl_state0=cs0, compiled=True,
                    host_carry=True)
    return to_device(jax.tree.map(lambda a: a[0], traj))


def to_dtype(tree, dtype):
    """Cast the floating leaves of a pytree (params, environment, state) to dtype."""
    return jax.tree.map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree)
