"""Speed of the passive model (hull elements, added mass, damping): prints the figures.

    python benchmarks/bench_passive.py [--batch 4096] [--repeats 3]

Figures: first compilation of a single-vehicle rollout (cold and with JAX's persistent
cache), single-vehicle RK4 steps per second after compilation, and vehicle-steps per second
for a batch (jit of vmap of the rollout) in float64 and float32. Each timing is the best of
--repeats runs; the machine's other load shows up as spread, so run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

COMPILE_SNIPPET = r"""
import time, zspuffin, jax.numpy as jnp
from zspuffin import load_vehicle, make_environment, make_state, rollout, Hold, zero_controls
p, env = load_vehicle(), make_environment()
s = make_state((0.0, 0.0, 0.3))
t = time.perf_counter()
rollout(p, env, s, Hold(), zero_controls(), 1.0).status.block_until_ready()
print(time.perf_counter() - t)
"""


def compile_time(cache_dir: str) -> float:
    env = dict(os.environ, ZSPUFFIN_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def best(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--single-seconds", type=float, default=10.0, help="simulated seconds for the single-vehicle run")
    ap.add_argument("--batch-seconds", type=float, default=0.2, help="simulated seconds for the batch run")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as cache:
        cold = compile_time(cache)
        warm = compile_time(cache)

    import jax
    import jax.numpy as jnp
    import zspuffin  # noqa: F401
    from zspuffin import Hold, load_vehicle, make_environment, make_state, rollout, zero_controls
    from zspuffin.sim import to_dtype

    p, env, u = load_vehicle(), make_environment(), zero_controls()
    s = make_state((0.0, 0.0, 0.3))
    T = args.single_seconds
    run1 = lambda: rollout(p, env, s, Hold(), u, T).status.block_until_ready()
    run1()
    single = T / 1e-3 / best(run1, args.repeats)
    p_noentry = load_vehicle(overrides={"added_mass.entry_momentum": 0.0})
    run0 = lambda: rollout(p_noentry, env, s, Hold(), u, T).status.block_until_ready()
    run0()
    single_noentry = T / 1e-3 / best(run0, args.repeats)

    B = args.batch
    results = {}
    for name, dt in (("float64", jnp.float64), ("float32", jnp.float32)):
        sb = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.3, 0.3, B))
        pb, eb, ub, sb = to_dtype(p, dt), to_dtype(env, dt), to_dtype(u, dt), to_dtype(sb, dt)
        Tb = args.batch_seconds
        f = jax.jit(jax.vmap(lambda st: rollout(pb, eb, st, Hold(), ub, Tb).final_state))
        jax.block_until_ready(f(sb))
        results[name] = B * Tb / 1e-3 / best(lambda: jax.block_until_ready(f(sb)), args.repeats)

    print(f"zspuffin passive-model benchmark ({os.cpu_count()} CPUs, JAX {jax.__version__}, {jax.devices()[0].platform})")
    print(f"  first compilation, cold cache        {cold:8.2f} s      (target <= 3 s)")
    print(f"  first compilation, persistent cache  {warm:8.2f} s")
    print(f"  single vehicle, float64              {single:10,.0f} RK4 steps/s   (target >= 150,000)")
    print(f"  ... with entry_momentum = 0          {single_noentry:10,.0f} RK4 steps/s")
    for name, v in results.items():
        print(f"  batch of {B}, {name}             {v:10,.0f} vehicle-steps/s (target >= 1,000,000)")


if __name__ == "__main__":
    main()
