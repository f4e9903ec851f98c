"""Speed of the full model: prints the figures.

    python benchmarks/bench_full.py [--batch 4096] [--repeats 3]

Full model: the shipped vehicle with 2 rotors (motor states), 5 wings of 8 strips each
(W1, W2, W3 and the two inner wings; the shipped file has 8, 8, 6, 2, 2), unsteady section
model with Wagner states and the lifting line, dynamic servos (9x9 mass matrix). Figures as
in bench_passive.py: compilation, single vehicle, batch of 4096 in float64 and float32 with
``zspuffin.sim.rollout_batch`` (its default, the engine's batch-last layout in
chunks on each CPU device; and ``method="map"``, one single-vehicle rollout at a time on each),
and jit(vmap(rollout)) on one device. The single vehicle is also timed in a fresh process with
ZSPUFFIN_XLA_TUNING=full-single (config.LLVM_FULL_SINGLE_JAX_0_10: faster for this case, slower for
batches and for the passive model, so not the default).
"""

from __future__ import annotations

import argparse

import zspuffin
from zspuffin.config import LLVM_FULL_SINGLE_JAX_0_10, all_cores, xla_cpu_backend_options

from common import (  # isort: skip
    batch_rate,
    compile_times,
    header,
    rollout_batch_rate,
    single_rate,
    single_rate_subprocess,
)

FULL = {f"wings.{w}.strips": 8 for w in ("W1", "W2", "W3", "inner_left", "inner_right")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--single-seconds", type=float, default=5.0)
    ap.add_argument("--batch-seconds", type=float, default=0.1)
    args = ap.parse_args()
    zspuffin.configure(cpu_devices=all_cores())  # before the first JAX computation (rollout_batch splits its batch)
    import jax.numpy as jnp

    cold, warm = compile_times(FULL)
    single = single_rate(FULL, args.single_seconds, args.repeats)
    quasi = single_rate({**FULL, "wing_aero.model": "quasi-steady"}, args.single_seconds, args.repeats)
    ideal = single_rate({**FULL, "servos.model": "ideal"}, args.single_seconds, args.repeats)
    forced = single_rate_subprocess(FULL, args.single_seconds, args.repeats, {"ZSPUFFIN_XLA_TUNING": "full-single"})
    applies = LLVM_FULL_SINGLE_JAX_0_10 in xla_cpu_backend_options("full-single")
    dtypes = (("float64", jnp.float64), ("float32", jnp.float32))
    soa = {n: rollout_batch_rate(FULL, args.batch, args.batch_seconds, args.repeats, d) for n, d in dtypes}
    spread = {n: rollout_batch_rate(FULL, args.batch, args.batch_seconds, args.repeats, d, method="map")
              for n, d in dtypes}
    batch = {n: batch_rate(FULL, args.batch, args.batch_seconds, args.repeats, d) for n, d in dtypes}
    print(header("full-model benchmark (40 strips, unsteady, dynamic servos)"))
    print(f"  first compilation, cold cache        {cold:8.2f} s")
    print(f"  first compilation, persistent cache  {warm:8.2f} s")
    print(f"  single vehicle, float64              {single:10,.0f} RK4 steps/s   (target >= 75,000)")
    print(f"  ... quasi-steady sections            {quasi:10,.0f} RK4 steps/s")
    print(f"  ... ideal servos (6x6)               {ideal:10,.0f} RK4 steps/s")
    what = "LLVM vectorizes every loop, config.py" if applies else "no effect here: needs JAX 0.10 and AVX-512"
    print(f"  ... ZSPUFFIN_XLA_TUNING=full-single  {forced:10,.0f} RK4 steps/s   ({what})")
    for name, v in batch.items():
        print(f"  batch of {args.batch}, {name}, rollout_batch   {soa[name]:10,.0f} vehicle-steps/s "
              "(target >= 500,000)")
        print(f"  ... method='map' (one at a time)      {spread[name]:10,.0f} vehicle-steps/s")
        print(f"  ... jit(vmap(rollout)), one device    {v:10,.0f} vehicle-steps/s")


if __name__ == "__main__":
    main()
