"""Where the time goes inside XLA's compiled code: samples of the instruction pointer, by loop.

    python benchmarks/profile_jit.py [--model passive|full|batch|full-batch] [--seconds S] [--top 15]

A whole rollout runs as one compiled function on XLA:CPU (docs/speed.md), so a profiler sees
one anonymous block of machine code. This script runs the rollout under Linux ``perf record``
(software clock, 10 kHz: no hardware counters needed), copies the executable anonymous memory
of its own process once the rollout is compiled, disassembles it with ``objdump`` and reports:

* the share of samples in the compiled code, and in scalar floating-point instructions
  (``...sd``/``...ss``: code that is not vectorized);
* the hottest inner loops (a backward jump and the at most 1,000 instructions it spans; nested
  loops count in each), each with its share, its scalar share and the compare that bounds it
  (a trip count, which often says which array it walks);
* blocks that only move data (copies).

This is how the slow spots of docs/speed.md's "Profiling the compiled code" were found: a
matrix product emitted as a scalar loop, concatenated vectors run as scalar code, slices of a
loop invariant copied in every derivative and trajectory updates that were not in place.
Needs ``perf`` (with ``kernel.perf_event_paranoid`` <= 2) and ``objdump``; nothing else.
A profile of samples, not a benchmark: for speeds run bench_passive.py and bench_full.py.
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import re
import shutil
import subprocess
import sys
import tempfile

PASSIVE = {"wing_aero.model": "potential", "servos.model": "ideal"}
FULL = {f"wings.{w}.strips": 8 for w in ("W1", "W2", "W3", "inner_left", "inner_right")}
INSTR = re.compile(r"\s*([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*(.*)")
JUMP = re.compile(r"j[a-z]+\s+0x([0-9a-f]+)")
MOVES = ("mov", "vmov", "add", "cmp", "inc", "lea", "j", "nop", "xchg", "data16", "cs")


def child(model: str, seconds: float, out: str):
    """Compile the rollout, dump the executable anonymous mappings, run it (under perf)."""
    import zspuffin

    zspuffin.configure(cpu_devices=1)  # before JAX starts
    from zspuffin.sim import rollout_batch
    import jax
    import jax.numpy as jnp

    from zspuffin import Hold, load_vehicle, make_environment, make_state, rollout, zero_controls

    p = load_vehicle(overrides=FULL if model.startswith("full") else PASSIVE)
    env, u = make_environment(), zero_controls()
    if model == "batch":
        states = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.3, 0.3, 128))
        run = lambda: jax.block_until_ready(rollout_batch(p, env, states, Hold(), u, seconds, record=False).final_state)
    elif model == "full-batch":  # one chunk of rollout_batch
        states = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.3, 0.3, 32))
        run = lambda: jax.block_until_ready(rollout_batch(p, env, states, Hold(), u, seconds, record=False,
                                                          chunk=32).final_state)
    else:
        s = make_state((0.0, 0.0, 0.3))
        run = lambda: rollout(p, env, s, Hold(), u, seconds).status.block_until_ready()
    run()
    with open("/proc/self/maps") as f, open("/proc/self/mem", "rb") as mem:
        for line in f:
            fields = line.split()
            if "x" in fields[1] and len(fields) < 6:  # executable and anonymous: JIT code
                lo, hi = (int(x, 16) for x in fields[0].split("-"))
                if hi - lo > 8192:
                    mem.seek(lo)
                    with open(os.path.join(out, f"jit_{lo:x}.bin"), "wb") as g:
                        g.write(mem.read(hi - lo))
    for _ in range(3):
        run()


def report(out: str, top: int, show: int = 0):
    script = subprocess.run(["perf", "script", "-i", os.path.join(out, "perf.data"), "-F", "ip"], capture_output=True,
                            text=True, check=True).stdout
    ips = collections.Counter(int(x, 16) for x in script.split())
    total = sum(ips.values())
    regions = []
    for path in glob.glob(os.path.join(out, "jit_*.bin")):
        lo = int(os.path.basename(path)[4:-4], 16)
        hi = lo + os.path.getsize(path)
        regions.append((sum(v for k, v in ips.items() if lo <= k < hi), lo, path))
    if not regions or total == 0:
        raise SystemExit("no samples in compiled code (is perf allowed to sample this process?)")
    hits, base, path = max(regions)
    asm = subprocess.run(["objdump", "-D", "-b", "binary", "-m", "i386:x86-64", f"--adjust-vma={base:#x}", path],
                         capture_output=True, text=True, check=True).stdout
    ins = [(int(m.group(1), 16), m.group(2).strip()) for m in map(INSTR.match, asm.splitlines()) if m and m.group(2).strip()]
    count = [ips.get(a, 0) for a, _ in ins]
    prefix = [0]
    for c in count:
        prefix.append(prefix[-1] + c)
    index = {a: i for i, (a, _) in enumerate(ins)}
    scalar = [c if t.split()[0].endswith(("sd", "ss")) else 0 for c, (_, t) in zip(count, ins, strict=True)]
    sprefix = [0]
    for c in scalar:
        sprefix.append(sprefix[-1] + c)
    pct = lambda c: 100.0 * c / hits
    print(f"{total} samples, {100.0 * hits / total:.1f} % in the compiled code ({len(ins)} instructions); of those "
          f"{pct(sprefix[-1]):.1f} % in scalar floating-point instructions")
    loops = []
    for i, (a, t) in enumerate(ins):
        m = JUMP.match(t)
        if m and int(m.group(1), 16) < a and int(m.group(1), 16) in index:
            j = index[int(m.group(1), 16)]
            bound = next((ins[k][1] for k in range(i - 1, max(j, i - 4) - 1, -1) if ins[k][1].startswith("cmp")), "")
            loops.append((prefix[i + 1] - prefix[j], sprefix[i + 1] - sprefix[j], a - base, i - j + 1, bound))
    # loops of at most 1,000 instructions: the outer loops (RK4 stages, steps) span everything
    print("\nhottest inner loops (offset of the back edge, instructions, share, scalar share, bound):")
    hottest = sorted((x for x in loops if x[3] <= 1000), reverse=True)
    for c, s, off, n, bound in hottest[:top]:
        print(f"  {off:#8x} {n:6d} instr {pct(c):5.1f} %  scalar {pct(s):5.1f} %  {bound}")
    covered = bytearray(len(ins))  # instructions inside some inner loop
    for _, _, off, n, _ in hottest:
        end = index[base + off]
        covered[end - n + 1:end + 1] = b"\1" * n
    straight = sum(c for c, inside in zip(count, covered, strict=True) if not inside)
    print(f"  straight-line code (in no inner loop: per-vehicle scalar work) {pct(straight):5.1f} %")
    for c, _, off, n, _ in hottest[:show]:  # the instructions of the hottest loops, with their samples
        end = index[base + off]
        print(f"\nloop at {off:#x} ({pct(c):.1f} %):")
        for k in range(end - n + 1, end + 1):
            print(f"  {ins[k][0] - base:#8x} {count[k]:6d}  {ins[k][1]}")
    blocks, start = [], 0
    for i, (_, t) in enumerate(ins):
        if t.startswith(("j", "ret")):
            body = ins[start:i + 1]
            if len(body) > 3 and all(x.split()[0].startswith(MOVES) for _, x in body):
                blocks.append((prefix[i + 1] - prefix[start], body[0][0] - base, len(body)))
            start = i + 1
    moved = sum(c for c, _, _ in blocks)
    print(f"\ncopy-like blocks (data moves only): {pct(moved):.1f} % in all")
    for c, off, n in sorted(blocks, reverse=True)[:5]:
        if c:
            print(f"  {off:#8x} {n:6d} instr {pct(c):5.1f} %")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=("passive", "full", "batch", "full-batch"), default="passive")
    ap.add_argument("--seconds", type=float, default=None, help="simulated seconds per run (default 20, 5, 2)")
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--show", type=int, default=0, help="print the instructions of this many hottest loops")
    ap.add_argument("--child", metavar="DIR", help=argparse.SUPPRESS)
    args = ap.parse_args()
    seconds = args.seconds or {"passive": 20.0, "full": 5.0, "batch": 2.0, "full-batch": 0.5}[args.model]
    if args.child:
        return child(args.model, seconds, args.child)
    for tool in ("perf", "objdump"):
        if shutil.which(tool) is None:
            raise SystemExit(f"profile_jit.py needs {tool!r} on PATH")
    with tempfile.TemporaryDirectory() as out:
        subprocess.run(["perf", "record", "-q", "-e", "cpu-clock", "-F", "10000", "-o", os.path.join(out, "perf.data"),
                        sys.executable, os.path.abspath(__file__), "--model", args.model, "--seconds", str(seconds),
                        "--child", out], check=True, env=dict(os.environ, JAX_ENABLE_COMPILATION_CACHE="false"))
        report(out, args.top, args.show)


if __name__ == "__main__":
    main()
