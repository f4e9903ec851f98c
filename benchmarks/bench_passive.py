"""Speed of the passive model (hull elements, added mass, damping): prints the figures.

    python benchmarks/bench_passive.py [--batch 4096] [--repeats 5] [--no-old]

The passive model is the shipped vehicle with the wings as added mass and flat-plate drag
(wing_aero.model = potential) held by ideal servos, rotors off. Figures, each the best of
--repeats runs (the machine's other load only adds, so run it on a quiet machine):

* first compilation of a single-vehicle rollout in a fresh process (cold, and from JAX's
  persistent compilation cache);
* single-vehicle RK4 steps per second after compilation (``rollout``), with zspuffin's XLA
  setting (small while loops compiled as one kernel, see docs/speed.md) and, for comparison,
  without it (ZSPUFFIN_XLA_TUNING=0: one thunk per fused kernel, the old path);
* vehicle-steps per second of a batch: ``zspuffin.sim.rollout_batch`` (the one rollout engine,
  batch on the trailing axis in chunks, one CPU device per core) and jit(vmap(rollout)) with and without the XLA
  setting (the old path: without), in float64 and float32.

"Old path" lines run in a fresh process with ZSPUFFIN_XLA_TUNING=0, which turns off both of
zspuffin's XLA:CPU settings (the small-loop threshold and multi-output fusion); the code changes
of the passive derivative (no gathers, scatters or small dots) are in both. The multi-output
fusion's own share was measured separately (docs/speed.md).
"""

from __future__ import annotations

import argparse

import zspuffin
from zspuffin.config import all_cores

from common import (batch_rate, batch_rate_subprocess, compile_times, header,  # isort: skip
                    rollout_batch_rate, single_rate, single_rate_subprocess)

PASSIVE = {"wing_aero.model": "potential", "servos.model": "ideal"}
OLD = {"ZSPUFFIN_XLA_TUNING": "0"}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--single-seconds", type=float, default=10.0, help="simulated seconds for the single-vehicle run")
    ap.add_argument("--batch-seconds", type=float, default=0.2, help="simulated seconds for the batch run")
    ap.add_argument("--no-old", action="store_true", help="skip the old paths (they take a while)")
    args = ap.parse_args()
    zspuffin.configure(cpu_devices=all_cores())  # before the first JAX computation
    import jax.numpy as jnp

    rows = []
    cold, warm = compile_times(PASSIVE)
    rows.append(f"  first compilation, cold cache        {cold:8.2f} s      (target <= 3 s)")
    rows.append(f"  first compilation, persistent cache  {warm:8.2f} s")
    if not args.no_old:
        cold0, warm0 = compile_times(PASSIVE, OLD)
        rows.append(f"  ... old path (ZSPUFFIN_XLA_TUNING=0) {cold0:8.2f} s cold, {warm0:.2f} s cached")
    single = single_rate(PASSIVE, args.single_seconds, args.repeats)
    rows.append(f"  single vehicle, float64              {single:10,.0f} RK4 steps/s   (target >= 150,000)")
    noentry = single_rate({**PASSIVE, "added_mass.entry_momentum": 0.0}, args.single_seconds, args.repeats)
    rows.append(f"  ... with entry_momentum = 0          {noentry:10,.0f} RK4 steps/s")
    if not args.no_old:
        old = single_rate_subprocess(PASSIVE, args.single_seconds, args.repeats, OLD)
        rows.append(f"  ... old path (ZSPUFFIN_XLA_TUNING=0) {old:10,.0f} RK4 steps/s")
    for name, d in (("float64", jnp.float64), ("float32", jnp.float32)):
        v = rollout_batch_rate(PASSIVE, args.batch, args.batch_seconds, args.repeats, d)
        rows.append(f"  batch of {args.batch}, {name}, rollout_batch   {v:10,.0f} vehicle-steps/s (target >= 1,000,000)")
        if not args.no_old:
            v1 = batch_rate(PASSIVE, args.batch, args.batch_seconds, min(args.repeats, 3), d)
            rows.append(f"  ... jit(vmap(rollout)), XLA tuning on  {v1:10,.0f} vehicle-steps/s")
            v0 = batch_rate_subprocess(PASSIVE, args.batch, args.batch_seconds, min(args.repeats, 3), name, OLD)
            rows.append(f"  ... old path jit(vmap(rollout)), off  {v0:10,.0f} vehicle-steps/s")
    print(header("passive-model benchmark"))
    print("\n".join(rows))


if __name__ == "__main__":
    main()
