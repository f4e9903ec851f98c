"""Integrators and the rollout engine.

The physics runs at a fixed ``sim_dt`` with classical RK4 inside ``lax.scan``; a controller
is called every ``ctrl_dt`` and its commands are held (zero-order hold) in between. Health
is a value: a status code, the time of failure and the last healthy state; nothing inside
jit raises or prints.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from functools import cache, partial
from typing import Any

import jax
import jax.numpy as jnp

from .dynamics import derivative_held, hold_controls
from .frames import quat_normalize
from .types import (
    Controls,
    Environment,
    State,
    VehicleParams,
    complete_state,
    pytree,
    replace,
)

# XLA:CPU runs a while loop whose body touches less than this many bytes as one compiled
# function (its "small while loop hoisting"); above it, every fused kernel of the body is a
# separate thunk with its own dispatch cost (~0.1-1 us), which dominates a single vehicle's RK4
# step and the chunks of zspuffin.batch. The default threshold (1 KiB) leaves the physics loops
# out; 8 MiB takes in a single vehicle's loop (~0.2 MB) and a batch chunk of a few hundred
# vehicles, and leaves large batches to the thunk runtime. The second option (enabled by its
# presence) runs XLA:CPU's multi-output fusion pass, off by default: sibling and producer-consumer
# fusions that share operands become one loop with several outputs, so fewer intermediate
# arrays are written and read back (+30 % for a batch chunk, +25-50 % for the full model's single
# vehicle, measured 2026-12-15). See docs/speed.md.
XLA_CPU_BACKEND_OPTIONS = "xla_cpu_small_while_loop_byte_threshold=8388608,xla_cpu_use_multi_output_fusion"
# XLA:CPU (JAX 0.10) hands some dot and reduce fusions to its YNNPACK library; those are calls
# the single-function path cannot contain, so they keep a loop out of it. An empty fusion-type
# list turns them off (checked on JAX 0.10 only: XLA rejects flags it does not know).
XLA_CPU_FLAGS_JAX_0_10 = "--xla_cpu_experimental_ynn_fusion_type="
# Backend options that start with "-" go to LLVM. Its loop vectorizer gives up on a loop that
# would need more than 8 run-time pointer-overlap checks (the default): a multi-output fusion
# with ten outputs over a batch then runs as scalar code. Raised limits let it vectorize those
# loops (the batched full model: +14 % float64, +21 % float32; the passive batch +0-6 %; the
# single vehicle unchanged; first compilations 10-20 % longer; measured 2026-12-15, JAX 0.10.2).
# On JAX 0.10 only: LLVM aborts on an option it does not know.
LLVM_OPTIONS_JAX_0_10 = "-runtime-memory-check-threshold=256,-vectorize-memory-check-threshold=1024"
# XLA:CPU asks LLVM for 256-bit vectors by default. On a CPU with AVX-512, 512-bit vectors run
# the strip loops faster: the full model's single vehicle +7 %, its batch +4-8 % (float64) and
# +9 % (float32), the passive model +7-10 % (alternating runs, 2026-12-15, JAX 0.10.2, Xeon
# with AVX-512). Set only where /proc/cpuinfo lists avx512f.
XLA_CPU_VECTOR_FLAG = "--xla_cpu_prefer_vector_width=512"


@cache
def cpu_has_avx512() -> bool:
    """Whether this (Linux) machine's CPU reports AVX-512 Foundation; False where unknown (read
    once per process)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx512f" in line for line in f)
    except OSError:
        return False


# ZSPUFFIN_XLA_TUNING=full-single also makes LLVM vectorize every loop it can at 8 lanes (the
# 512-bit float64 width), whatever its cost model says. One vehicle of the full model has loops
# over its 40 strips that need run-time pointer-overlap checks, which LLVM's cost model refuses
# at so few iterations (it keeps the checks under a tenth of the scalar loop's cost): forced,
# that vehicle runs 10 % faster, while batches of the full model run 11-14 % and one vehicle of
# the passive model 20 % slower (alternating runs, 2026-12-15, JAX 0.10.2). Hence not the default.
LLVM_FULL_SINGLE_JAX_0_10 = "-force-vector-width=8"
XLA_TUNINGS = ("0", "1", "full-single")


def xla_tuning() -> str:
    """ZSPUFFIN_XLA_TUNING: "1" (default), "0" (none of zspuffin's XLA settings) or "full-single"
    (the default and LLVM_FULL_SINGLE_JAX_0_10, for single-vehicle runs of the full model). The
    LLVM option is added only on JAX 0.10, on a CPU with AVX-512, and (like all of zspuffin's
    backend options) only if XLA_FLAGS does not already carry ``--xla_backend_extra_options``."""
    value = os.environ.get("ZSPUFFIN_XLA_TUNING", "1")
    if value not in XLA_TUNINGS:
        raise ValueError(f"ZSPUFFIN_XLA_TUNING must be one of {', '.join(XLA_TUNINGS)} (got {value!r})")
    return value


def xla_cpu_backend_options(tuning: str | None = None) -> str:
    """The backend options zspuffin sets (XLA_CPU_BACKEND_OPTIONS, and LLVM's on JAX 0.10) for a
    ``tuning`` value of ZSPUFFIN_XLA_TUNING (default: this process's, ``xla_tuning``)."""
    tuning = xla_tuning() if tuning is None else tuning
    if jax.__version__.startswith("0.10."):
        extra = "," + LLVM_FULL_SINGLE_JAX_0_10 if tuning == "full-single" and cpu_has_avx512() else ""
        return XLA_CPU_BACKEND_OPTIONS + "," + LLVM_OPTIONS_JAX_0_10 + extra
    return XLA_CPU_BACKEND_OPTIONS


ADDED_XLA_FLAGS: list[str] = []  # what _tune_xla_cpu added to XLA_FLAGS in this process


def _tune_xla_cpu():
    """Add xla_cpu_backend_options() (and the YNN setting on JAX 0.10, and 512-bit vectors on a CPU
    with AVX-512) to XLA_FLAGS, each unless set there.

    XLA reads XLA_FLAGS when JAX starts its CPU backend (the first computation), so this takes
    effect when zspuffin is imported before anything has run; ZSPUFFIN_XLA_TUNING=0 turns it off
    (``xla_tuning``).
    """
    if xla_tuning() == "0":
        return
    flags = os.environ.get("XLA_FLAGS", "")
    extra = []
    if "xla_backend_extra_options" not in flags:
        extra.append("--xla_backend_extra_options=" + xla_cpu_backend_options())
    if "xla_cpu_experimental_ynn_fusion_type" not in flags and jax.__version__.startswith("0.10."):
        extra.append(XLA_CPU_FLAGS_JAX_0_10)
    if "xla_cpu_prefer_vector_width" not in flags and cpu_has_avx512():
        extra.append(XLA_CPU_VECTOR_FLAG)
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([flags] + extra).strip()
    ADDED_XLA_FLAGS.extend(extra)


_tune_xla_cpu()

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_OUT_OF_BOUNDS = 2
STATUS_MESSAGES = {
    STATUS_OK: "ok",
    STATUS_NONFINITE: "non-finite state",
    STATUS_OUT_OF_BOUNDS: "left the world bounds",
}


RK4_NODES = (0.0, 0.5, 0.5, 1.0)  # classical Runge-Kutta: c_i, and a_{i,i-1} = c_i
RK4_WEIGHTS = (1 / 6, 2 / 6, 2 / 6, 1 / 6)


def rk4_step(f: Callable, x, t, dt):
    """One classical Runge-Kutta step of x' = f(x, t) for any pytree x.

    The four stages run in a ``fori_loop`` so that the derivative is compiled once: this
    compiles in a third of the time of four inlined copies and runs faster on the CPU.
    """
    dtype = jax.tree.leaves(x)[0].dtype
    c = jnp.asarray(RK4_NODES, dtype)
    b = jnp.asarray(RK4_WEIGHTS, dtype)
    zero = jax.tree.map(jnp.zeros_like, x)

    def stage(i, carry):
        acc, k = carry
        k = f(jax.tree.map(lambda x0, kk: x0 + (c[i] * dt) * kk, x, k), t + c[i] * dt)
        return jax.tree.map(lambda a, kk: a + b[i] * kk, acc, k), k

    acc, _ = jax.lax.fori_loop(0, 4, stage, (zero, zero))
    return jax.tree.map(lambda x0, a: x0 + dt * a, x, acc)


def is_passive(p: VehicleParams) -> bool:
    """The passive model: wing model "potential" with ideal servos (dynamics.derivative_held's
    passive branch); every other setting is the full model."""
    return p.wing_model == "potential" and p.servo_model == "ideal"


def physics_step(p: VehicleParams, env: Environment, state: State, controls: Controls, t, dt, wg=None,
                 kernel=None) -> State:
    """One RK4 step of the vehicle, then the quaternion is projected back to unit norm.

    ``wg`` (the wing geometry of ``controls``) may be passed in when it is already known (the
    passive model uses it). With ideal servos the wing angles of the state are set to the
    commands. The full model (not ``is_passive``) steps through the batched kernel of
    ``zspuffin.batch_full`` with a batch of one (``kernel``: its constants,
    ``batch_full.make_full_kernel(p)``, made here if None): the same derivative as
    ``derivative_held`` to round-off, and about 30 % faster on XLA:CPU than derivative_held's
    own layout (docs/speed.md).
    """
    state = complete_state(p, state)
    if p.servo_model == "ideal":
        state = replace(state, wing_angle=controls.wing_angle_rad, wing_rate=jnp.zeros_like(controls.wing_angle_rad))
    if not is_passive(p):
        from .batch_full import step_one  # (batch_full imports this module)

        return step_one(p, env, state, controls, t, dt, kernel)
    wg = hold_controls(p, controls) if wg is None else wg
    f = lambda s, tt: derivative_held(p, env, s, wg, tt)
    new = rk4_step(f, state, t, dt)
    return replace(new, quat_be=quat_normalize(new.quat_be))


# --------------------------------------------------------------------------- controllers
@dataclasses.dataclass(frozen=True)
class Hold:
    """Passive controller: holds the controls given as its inputs."""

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


def _healthy(state: State, env: Environment):
    leaves = jax.tree.leaves(state)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    p = state.position_e
    inside = (jnp.all(jnp.abs(p[:2]) <= env.bounds_xy) & (p[2] >= env.bounds_z[0]) & (p[2] <= env.bounds_z[1]))
    return finite, inside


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


@partial(jax.jit, static_argnames=("controller", "duration", "sim_dt", "ctrl_dt", "unroll"))
def rollout(params: VehicleParams, env: Environment, state0: State, controller, inputs, duration: float,
            sim_dt: float = 1e-3, ctrl_dt: float = 1e-2, t0=0.0, ctrl_state0=None, unroll: int = 1) -> Trajectory:
    """Simulate ``duration`` seconds: RK4 at sim_dt, controller every ctrl_dt (zero-order hold).

    ``controller`` is a hashable object with ``init(inputs, state)`` and
    ``__call__(inputs, ctrl_state, t, state) -> (ctrl_state, controls)``, and optionally
    ``check_ctrl_dt(ctrl_dt)``, which raises ValueError (at trace time) for a rate it cannot run at.
    """
    n_ctrl, sub = steps_for(duration, sim_dt, ctrl_dt)
    check_controller_rate(controller, ctrl_dt)
    state0 = complete_state(params, state0)
    cs0 = controller.init(inputs, state0)  # (unused if ctrl_state0 is given: XLA drops it)
    if ctrl_state0 is not None:
        check_ctrl_state(controller, ctrl_state0, cs0)
        cs0 = ctrl_state0
    dtype = state0.position_e.dtype
    t0 = jnp.asarray(t0, dtype)
    kernel = None
    if not is_passive(params):  # the full model's constants, once (see physics_step)
        from .batch_full import make_full_kernel

        kernel = make_full_kernel(params)

    layout = []  # the recorded tree's shapes and dtypes, noted when the scan traces its body

    # One scan of n_ctrl + 1 control steps, so that the controller is traced (and compiled) once:
    # the last step only asks the controller what it would command next (the trajectory's last
    # row of controls); its physics step is computed and thrown away.
    def control_step(carry, k):
        state, cs, status, t_fail = carry
        t = t0 + k * ctrl_dt
        cs_new, u = controller(inputs, cs, t, state)
        wg = hold_controls(params, u) if kernel is None else None

        def phys(s, i):
            return physics_step(params, env, s, u, t + i * sim_dt, sim_dt, wg, kernel), None

        new, _ = jax.lax.scan(phys, state, jnp.arange(sub, dtype=dtype), unroll=unroll)
        finite, inside = _healthy(new, env)
        active = k < n_ctrl
        new_status = jnp.where((status != STATUS_OK) | ~active, status,
                               jnp.where(~finite, STATUS_NONFINITE, jnp.where(~inside, STATUS_OUT_OF_BOUNDS, STATUS_OK)))
        good = (new_status == STATUS_OK) & active
        keep = lambda a, b: jnp.where(good, a, b)
        state_out = jax.tree.map(keep, new, state)
        cs_out = jax.tree.map(keep, cs_new, cs)
        t_fail = jnp.where((status == STATUS_OK) & (new_status != STATUS_OK), t + ctrl_dt, t_fail)
        record = jax.tree.map(jnp.asarray, (t + ctrl_dt, state_out, u, cs_out))  # (a controller may give numbers)
        layout.append(jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), record))  # at trace time
        return (state_out, cs_out, new_status, t_fail), _pack(record, dtype)

    # an unhealthy initial state fails at t0 (and stays the "last" state, there being no other)
    finite0, inside0 = _healthy(state0, env)
    status0 = jnp.where(~finite0, STATUS_NONFINITE, jnp.where(~inside0, STATUS_OUT_OF_BOUNDS, STATUS_OK)).astype(jnp.int32)
    init = (state0, cs0, status0, jnp.where(status0 != STATUS_OK, t0, jnp.asarray(jnp.nan, dtype)))
    (final, cs_final, status, t_fail), packed = jax.lax.scan(control_step, init, jnp.arange(n_ctrl + 1, dtype=dtype))
    times, states, us, css = _unpack(packed, layout[-1], dtype)
    # row k of controls is what was applied from time k on; the last row what would follow
    drop_last = lambda a: a[:n_ctrl]
    times, states, css = drop_last(times), jax.tree.map(drop_last, states), jax.tree.map(drop_last, css)
    cat = lambda a, b: jnp.concatenate([a[None], b], 0)
    return Trajectory(
        time=cat(t0, times),
        state=jax.tree.map(cat, state0, states),
        controls=us,
        ctrl_states=jax.tree.map(cat, cs0, css),
        status=status,
        fail_time=t_fail,
        final_state=final,
        final_ctrl_state=cs_final,
    )


def to_dtype(tree, dtype):
    """Cast the floating leaves of a pytree (params, environment, state) to dtype."""
    return jax.tree.map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree)
