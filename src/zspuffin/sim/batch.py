"""Batches on all cores: the engine's batch split over the CPU devices and run in chunks.

When JAX has several CPU devices (``zspuffin.configure(cpu_devices=...)`` or ``use_all_cores()``
before the first computation) the batch is split over them with ``shard_map``, one core each,
and each device runs its share in chunks of vehicles one after the other, so that a chunk's
working set stays in the core's cache and its RK4 loop under XLA:CPU's single-function
threshold (docs/speed.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from ..config import all_cores
from ..core.types import Environment, State, VehicleParams, complete_state
from ..physics.derivative import HELD_SERVO_MODELS
from .engine import (
    Trajectory,
    advance,
    check_controller_rate,
    simulate,
    steps_for,
    to_device,
    tracing,
)

# a chunk's RK4 loop must stay under XLA:CPU's single-function threshold (config.XLA_CPU_BACKEND_OPTIONS,
# 8 MiB): 32 vehicles of 40 strips in float64 do (64 do not, measured 2026-12-15); fewer strips or
# float32 leave room, but larger chunks ran no faster
FULL_CHUNK = 32
FULL_CHUNK_STRIP_BYTES = 32 * 40 * 8  # chunk x strips x bytes per number that fits
# with held wings (ideal servos) the loop body is smaller (no hinge degrees of freedom, the geometry
# outside the RK4 loop): 128 vehicles of 26 strips (the passive model) ran 1.5-2 times faster
# than 32 and no slower than 64; 256 was 30 % slower (session 11)
HELD_CHUNK = 128
HELD_CHUNK_STRIP_BYTES = 128 * 26 * 8


def full_chunk(p: VehicleParams, dtype) -> int:
    """Default chunk of rollout_batch: FULL_CHUNK (HELD_CHUNK with ideal servos), halved until the
    chunk's strips fit FULL_CHUNK_STRIP_BYTES (HELD_CHUNK_STRIP_BYTES)."""
    per = max(p.wings.chord.shape[0], 1) * jnp.dtype(dtype).itemsize
    held = p.servo_model in HELD_SERVO_MODELS
    chunk, fits = (HELD_CHUNK, HELD_CHUNK_STRIP_BYTES) if held else (FULL_CHUNK, FULL_CHUNK_STRIP_BYTES)
    while chunk > 1 and chunk * per > fits:
        chunk //= 2
    return chunk


def use_all_cores(n: int | None = None):
    """Give JAX one CPU device per core (call before the first JAX computation); the number
    asked for. The same as ``zspuffin.configure(cpu_devices=n)`` for this one setting."""
    n = all_cores() if n is None else n
    jax.config.update("jax_num_cpu_devices", int(n))
    return n


def over_devices(fn, batch: int, devices: int | None, in_specs, out_specs):
    """``fn`` split over at most ``devices`` CPU devices (default: all), as many as divide the
    batch, with ``shard_map`` (specs name the batch axis "batch"); ``fn`` itself on one."""
    cpus = jax.devices("cpu")
    n = len(cpus) if devices is None else devices
    n = max(1, min(n, len(cpus)))
    while batch % n:
        n -= 1
    if n == 1:
        return fn

    return jax.shard_map(fn, mesh=Mesh(np.array(cpus[:n]), ("batch",)), in_specs=in_specs, out_specs=out_specs,
                         check_vma=False)


def _advance_split(params, env, carry, controller, inputs, j0, count, n_ctrl, length, sub, sim_dt, ctrl_dt, t0,
                   batched_inputs, record, unroll, devices, chunk, method, batched_params):
    """``engine.advance`` with the batch split over the CPU devices and each device's share run in
    chunks one after the other: with method "soa" chunks of ``chunk`` vehicles side by side (batch
    last inside), with "map" one vehicle at a time (``chunk`` > 1: vmapped chunks of them)."""

    def local(p, e, u, c):
        b = c[2].shape[0]
        if method == "soa":
            go = lambda uu, cc: advance(p, e, cc, controller, uu, j0, count, n_ctrl, length, sub, sim_dt, ctrl_dt, t0,
                                        batched_inputs, record, unroll)
            if chunk >= b or b % chunk:
                return go(u, c)
            n = b // chunk
            split = lambda a: a.reshape((n, chunk) + a.shape[1:])
            own = jax.tree.map(split, u) if batched_inputs else None
            out = jax.lax.map(lambda a: go(u if a[0] is None else a[0], a[1]), (own, jax.tree.map(split, c)))
            return jax.tree.map(lambda a: a.reshape((b,) + a.shape[2:]), out)

        def one(a):  # one vehicle: its own params and inputs where they are batched
            pp, uu, cc = p if a[0] is None else a[0], u if a[1] is None else a[1], jax.tree.map(lambda x: x[None], a[2])
            out = advance(pp, e, cc, controller, uu, j0, count, n_ctrl, length, sub, sim_dt, ctrl_dt, t0, False, record,
                          unroll)
            return jax.tree.map(lambda x: x[0], out)

        own = (p if batched_params else None, u if batched_inputs else None, c)
        return jax.lax.map(one, own, batch_size=None if chunk == 1 else chunk)

    lead = P("batch")
    fn = over_devices(local, carry[2].shape[0], devices, out_specs=lead,
                      in_specs=(lead if batched_params else P(), P(), lead if batched_inputs else P(), lead))
    return fn(params, env, inputs, carry)


advance_split_jit = jax.jit(_advance_split, static_argnames=(
    "controller", "length", "sub", "sim_dt", "ctrl_dt", "batched_inputs", "record", "unroll", "devices", "chunk",
    "method", "batched_params"))


def rollout_batch(params: VehicleParams, env: Environment, states: State, controller, inputs, duration: float,
                  sim_dt: float = 1e-3, ctrl_dt: float = 1e-2, t0=0.0, unroll: int = 1, devices: int | None = None,
                  chunk: int | None = None, batched_params: bool = False, batched_inputs: bool = False,
                  record: bool = True, method: str = "auto", ctrl_state0=None) -> Trajectory:
    """``rollout`` for a batch of initial states, any model and controller, on all cores.

    ``states`` stacks the initial states on a leading axis; so do ``params`` with
    ``batched_params`` and ``inputs`` with ``batched_inputs`` (otherwise they are shared). The
    result is ``jax.vmap(rollout)``'s (a Trajectory whose leaves have the batch in front, every
    control step included), to round-off. The batch is split over ``devices`` CPU devices
    (default: all that JAX has, see ``use_all_cores``; as many as divide the batch), and each
    device runs its share in chunks of ``chunk`` vehicles one after the other. ``method``:

    * ``"soa"``: the engine's batch (the vehicles of a chunk side by side, batch last, the
      controller vmapped over them; ``chunk`` default ``full_chunk``: 32 vehicles for up to 40
      strips in float64; a larger batch is padded to whole chunks on every device). Shared params only.
    * ``"map"``: ``jax.lax.map`` over the vehicles (``chunk`` default 1: each vehicle is a
      single-vehicle rollout; larger chunks vmap the chunk's vehicles, a last, shorter chunk
      takes the remainder).
    * ``"auto"`` (default): ``"soa"`` unless ``batched_params``.

    ``ctrl_state0``: the controllers' initial states, stacked on a leading axis like the states
    (a previous run's ``final_ctrl_state``, to go on from where it stopped); by default each
    vehicle's ``controller.init``. With ``record=False`` only the ends are kept (``time``,
    ``state``, ``controls`` and ``ctrl_states`` are None; final states, controller states,
    status and fail time remain), so a large batch over a long run does not hold every control
    step in memory. Called outside jit the loop is compiled once for any duration, as ``rollout``'s
    (a recording run goes in segments, ``engine.segment_length``).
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
    n_ctrl, sub = steps_for(duration, sim_dt, ctrl_dt)
    check_controller_rate(controller, ctrl_dt)
    traced = tracing(params, env, states, inputs, t0, ctrl_state0)
    states = complete_state(jax.tree.map(lambda a: a[0], params) if batched_params else params, states)
    dtype = states.position_e.dtype
    padded = batch
    if method == "soa":  # a batch larger than a chunk: padded (copies of its last vehicle) to whole chunks on every device
        n_dev = max(1, min(len(jax.devices("cpu")), devices or len(jax.devices("cpu"))))
        padded = batch if batch <= chunk else -(-batch // (n_dev * chunk)) * n_dev * chunk
    if padded > batch:
        pad = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], padded - batch, 0)])
        states = jax.tree.map(pad, states)
        inputs = jax.tree.map(pad, inputs) if batched_inputs else inputs
        ctrl_state0 = None if ctrl_state0 is None else jax.tree.map(pad, ctrl_state0)
    t0 = (jnp if traced else np).asarray(t0, dtype)
    statics = {"sub": sub, "sim_dt": sim_dt, "ctrl_dt": ctrl_dt, "batched_inputs": batched_inputs, "record": record,
               "unroll": unroll, "devices": devices, "chunk": chunk, "method": method, "batched_params": batched_params}
    split = _advance_split if traced else advance_split_jit
    steps = lambda c, j0, count, n, length: split(params, env, c, controller, inputs, j0, count, n, length, t0=t0,
                                                  **statics)
    traj = simulate(steps, env, states, controller, inputs, n_ctrl, t0, ctrl_dt, batched_inputs, record, ctrl_state0,
                    compiled=not traced)
    traj = traj if traced else to_device(traj)
    return jax.tree.map(lambda a: a[:batch], traj) if padded > batch else traj
