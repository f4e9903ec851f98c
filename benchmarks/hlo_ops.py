"""Where a derivative's operations go: XLA's compiled HLO, counted per source line.

    python benchmarks/hlo_ops.py [--model passive|full|full-soa] [--batch B] [--top 30]

Compiles the one derivative (``zspuffin.physics.derivative``; a single vehicle, or with
``--batch`` B vehicles side by side) with the persistent cache off, and counts the
elementwise operations of the optimized HLO (each weighted by its element count, per vehicle)
by the innermost zspuffin source line that produced them. XLA fuses cheap producers into each
of their users, so a line whose count is several times its own arithmetic is being recomputed:
that is how the sliced projections and the added-mass matrix of the batched kernel were found
(docs/speed.md). Also prints XLA's own flop count, the number of fused loops and of dots;
``--loops`` ranks the lines by the fused loops and dots they end instead.
A count of operations, not of time: see docs/speed.md for what the time follows.
"""

from __future__ import annotations

import argparse
import collections
import os
import re

os.environ["JAX_ENABLE_COMPILATION_CACHE"] = "false"  # a cached executable keeps stale metadata

import zspuffin  # noqa: E402

zspuffin.configure(cache_dir="")

ELEMENTWISE = {"add", "subtract", "multiply", "divide", "maximum", "minimum", "compare", "select", "abs", "sqrt",
               "rsqrt", "negate", "exponential", "log", "power", "and", "or", "not", "clamp", "tanh", "sign", "floor",
               "cosine", "sine", "atan2", "remainder", "round-nearest-even", "round-nearest-afz"}
LINE = re.compile(r"^\s*(?:ROOT\s+)?%?[\w.\-]+ = \w+\[([\d,]*)\][^ ]* ([\w\-]+)\(")


def compile_derivative(model: str, batch: int):
    """The physics' one derivative for ``batch`` vehicles (0: one, as a batch of one), compiled as
    a rollout runs it: params and the vehicle's constants are values; with ideal servos the held
    geometry (built once per control step) enters as a value too."""
    import jax
    import jax.numpy as jnp

    from zspuffin import load_vehicle, make_environment, make_state
    from zspuffin.core.types import complete_state
    from zspuffin.physics import derivative, hold
    from zspuffin.physics.constants import vehicle_constants
    from zspuffin.physics.derivative import to_rows

    over = {"wing_aero.model": "potential", "servos.model": "ideal"} if model == "passive" else {}
    if model == "full-soa":
        over = {f"wings.{w}.strips": 8 for w in ("W1", "W2", "W3", "inner_left", "inner_right")}
    p, env = load_vehicle(overrides=over), make_environment()
    n = max(batch, 1)
    sb = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.3, 0.3, n))
    x = to_rows(complete_state(p, sb))
    uu = (jnp.zeros((p.rotors.diameter.shape[0], n)), jnp.zeros((3, n)))
    f = lambda p, k, x, held: derivative(p, env, k, x, held, 0.0)
    k = vehicle_constants(p)
    return jax.jit(f).lower(p, k, x, hold(p, k, uu)).compile()


def _table(txt: str, name: str) -> list[str]:
    part = txt.split("\n" + name + "\n", 1)
    return part[1].split("\n\n", 1)[0].splitlines() if len(part) == 2 else []


def attribute(txt: str):
    """Counters by 'file:function:line': elementwise operations (element-weighted), and fused
    loops and dots (by the line of the instruction that names them)."""
    files = {int(a): b.strip('"') for a, b in (l.split(" ", 1) for l in _table(txt, "FileNames"))}
    funcs = {int(a): b.strip('"') for a, b in (l.split(" ", 1) for l in _table(txt, "FunctionNames"))}
    locs, frames = {}, {}
    for l in _table(txt, "FileLocations"):
        d = dict(re.findall(r"(\w+)=(\d+)", l))
        locs[int(l.split(" ", 1)[0])] = (int(d["file_name_id"]), int(d["function_name_id"]), int(d["line"]))
    for l in _table(txt, "StackFrames"):
        d = dict(re.findall(r"(\w+)=(\d+)", l))
        frames[int(l.split(" ", 1)[0])] = (int(d["file_location_id"]), int(d.get("parent_frame_id", 0)))
    names = {}

    def where(frame: int) -> str:
        if frame not in names:
            out, fid, seen = "?", frame, 0
            while fid in frames and seen < 64:  # innermost first: the first frame in zspuffin
                f, fn, line = locs[frames[fid][0]]
                if "/zspuffin/" in files[f]:
                    out = f"{files[f].rsplit('/zspuffin/', 1)[1]}:{funcs[fn]}:{line}"
                    break
                fid, seen = frames[fid][1], seen + 1
            names[frame] = out
        return names[frame]

    count, loops = collections.Counter(), collections.Counter()
    for l in txt.splitlines():
        m = LINE.match(l)
        if not m:
            continue
        sf = re.search(r"stack_frame_id=(\d+)", l)
        key = where(int(sf.group(1))) if sf else "?"
        if m.group(2) in ("fusion", "dot"):
            loops[key] += 1
        if m.group(2) not in ELEMENTWISE:
            continue
        n = 1
        for d in m.group(1).split(","):
            n *= int(d) if d else 1
        count[key] += n
    return count, loops


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=("passive", "full", "full-soa"), default="full")
    ap.add_argument("--batch", type=int, default=0, help="this many vehicles side by side (default: one); "
                    "full-soa is the full model with 40 strips")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--loops", action="store_true", help="rank lines by the fused loops and dots they end")
    args = ap.parse_args()
    c = compile_derivative(args.model, args.batch)
    txt = c.as_text()
    per = max(args.batch, 1)
    ca = c.cost_analysis()
    ca = ca[0] if isinstance(ca, list) else ca
    count, loops = attribute(txt)
    what = f"{args.model} model, {per} vehicle(s)"
    print(f"derivative of the {what}, per vehicle: XLA flops {ca['flops'] / per:,.0f}, elementwise operations "
          f"{sum(count.values()) / per:,.0f}; {txt.count(' fusion(')} fused loops, {txt.count(' dot(')} dots")
    if args.loops:
        print("  loops  operations  line")
        for k, v in loops.most_common(args.top):
            print(f"  {v:5d}  {count[k] / per:10,.0f}  {k}")
        return
    for k, v in count.most_common(args.top):
        print(f"  {v / per:9,.0f}  {k}")


if __name__ == "__main__":
    main()
