"""Shared timing code of the benchmark scripts (they print figures; nothing here is a test)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

COMPILE_SNIPPET = r"""
import json, sys, time, zspuffin, jax.numpy as jnp
zspuffin.configure()
from zspuffin import load_vehicle, make_environment, make_state, rollout, Hold, zero_controls
p, env = load_vehicle(overrides=json.loads(sys.argv[1])), make_environment()
s = make_state((0.0, 0.0, 0.3))
t = time.perf_counter()
rollout(p, env, s, Hold(), zero_controls(), 1.0).status.block_until_ready()
print(time.perf_counter() - t)
"""


SINGLE_SNIPPET = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import zspuffin
zspuffin.configure()
from common import single_rate
print(single_rate(json.loads(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])))
"""

BATCH_SNIPPET = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import zspuffin
zspuffin.configure()
import jax.numpy as jnp
from common import batch_rate
print(batch_rate(json.loads(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]), getattr(jnp, sys.argv[6])))
"""


def _env(extra: dict | None) -> dict:
    """The environment for a child process; with ZSPUFFIN_XLA_TUNING in ``extra`` also without the
    XLA flags that zspuffin.configure() here added to XLA_FLAGS (``config.ADDED_XLA_FLAGS``: the child
    inherits them otherwise, and then adds none of its own)."""
    env = dict(os.environ)
    env.update(extra or {})
    if "ZSPUFFIN_XLA_TUNING" in (extra or {}):  # the child sets its own flags
        from zspuffin.config import ADDED_XLA_FLAGS
        flags = env.get("XLA_FLAGS", "").split()
        env["XLA_FLAGS"] = " ".join(f for f in flags if f not in ADDED_XLA_FLAGS)  # (the user's own stay)
    return env


def compile_times(overrides: dict, extra_env: dict | None = None) -> tuple[float, float]:
    """First compilation of a one-second rollout in a fresh process: cold, then from the cache."""
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(_env(extra_env), ZSPUFFIN_CACHE_DIR=cache)
        for _ in range(2):
            r = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET, json.dumps(overrides)], capture_output=True,
                               text=True, env=env, check=True)
            out.append(float(r.stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def best(fn, repeats: int) -> float:
    """Shortest wall time of ``repeats`` calls (the machine's other load only adds)."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def single_rate_subprocess(overrides: dict, seconds: float, repeats: int, extra_env: dict | None = None) -> float:
    """``single_rate`` in a fresh process with ``extra_env`` (XLA reads its flags once per process)."""
    return _subprocess(SINGLE_SNIPPET, [json.dumps(overrides), str(seconds), str(repeats)], extra_env)


def batch_rate_subprocess(overrides: dict, batch: int, seconds: float, repeats: int, dtype: str,
                          extra_env: dict | None = None) -> float:
    """``batch_rate`` (jit of vmap of rollout) in a fresh process with ``extra_env``."""
    return _subprocess(BATCH_SNIPPET, [json.dumps(overrides), str(batch), str(seconds), str(repeats), dtype], extra_env)


def _subprocess(snippet: str, args: list, extra_env: dict | None) -> float:
    here = os.path.dirname(os.path.abspath(__file__))
    r = subprocess.run([sys.executable, "-c", snippet, here] + args, capture_output=True, text=True,
                       env=_env(extra_env), check=True)
    return float(r.stdout.strip().splitlines()[-1])


def single_rate(overrides: dict, seconds: float, repeats: int) -> float:
    """RK4 steps per second of one vehicle (sim_dt 1 ms) after compilation."""
    from zspuffin import (
        Hold,
        load_vehicle,
        make_environment,
        make_state,
        rollout,
        zero_controls,
    )

    p, env, u = load_vehicle(overrides=overrides), make_environment(), zero_controls()
    s = make_state((0.0, 0.0, 0.3))
    run = lambda: rollout(p, env, s, Hold(), u, seconds).status.block_until_ready()
    run()
    return seconds / 1e-3 / best(run, repeats)


def _batch_setup(overrides: dict, batch: int, dtype):
    """(params, environment, controls, states) of a batch of initial heights, cast to dtype."""
    import jax
    import jax.numpy as jnp

    from zspuffin import load_vehicle, make_environment, make_state, zero_controls
    from zspuffin.sim import to_dtype

    p, env, u = load_vehicle(overrides=overrides), make_environment(), zero_controls()
    sb = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.3, 0.3, batch))
    return to_dtype(p, dtype), to_dtype(env, dtype), to_dtype(u, dtype), to_dtype(sb, dtype)


def _batch_run_rate(run, batch: int, seconds: float, repeats: int) -> float:
    """Vehicle-steps per second (sim_dt 1 ms) of ``run``, after one call that compiles it."""
    run()
    return batch * seconds / 1e-3 / best(run, repeats)


def batch_rate(overrides: dict, batch: int, seconds: float, repeats: int, dtype) -> float:
    """Vehicle-steps per second of jit(vmap(rollout)) over a batch of initial heights."""
    import jax

    from zspuffin import Hold, rollout

    pb, eb, ub, sb = _batch_setup(overrides, batch, dtype)
    # params, environment and controls as arguments: closed over, they would be compiled in as
    # constants, which XLA:CPU runs slower (a single-vehicle rollout about 3 times)
    f = jax.jit(jax.vmap(lambda p, e, u, st: rollout(p, e, st, Hold(), u, seconds).final_state,
                         in_axes=(None, None, None, 0)))
    return _batch_run_rate(lambda: jax.block_until_ready(f(pb, eb, ub, sb)), batch, seconds, repeats)


def rollout_batch_rate(overrides: dict, batch: int, seconds: float, repeats: int, dtype, chunk: int | None = None,
                       method: str = "auto") -> float:
    """Vehicle-steps per second of zspuffin.sim.rollout_batch (any model; split over the CPU devices),
    keeping the final states only (``record=False``), as ``batch_rate`` does."""
    import jax

    from zspuffin import Hold
    from zspuffin.sim import rollout_batch

    pb, eb, ub, sb = _batch_setup(overrides, batch, dtype)
    run = lambda: jax.block_until_ready(rollout_batch(pb, eb, sb, Hold(), ub, seconds, chunk=chunk, method=method,
                                                          record=False).final_state)
    return _batch_run_rate(run, batch, seconds, repeats)


def header(title: str) -> str:
    import jax
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"zspuffin {title} ({os.cpu_count()} CPUs, {len(jax.devices('cpu'))} JAX CPU devices, JAX {jax.__version__}, "
            f"load average {load:.1f} at the end)")
