"""zspuffin's JAX settings, all in one place. Importing zspuffin changes nothing in JAX.

``configure()`` applies what zspuffin's speed and accuracy figures assume; the command line
(``zspuffin ...``), ``make test`` and the benchmarks call it for you. In your own script call it
first, before any JAX computation::

    import zspuffin
    zspuffin.configure()              # float64, compilation cache, XLA:CPU settings
    zspuffin.configure(x64=False)     # the same, but leave JAX's precision as it is

What it sets, each only where you have not set it yourself:

* ``jax_enable_x64`` (``x64=True``): simulations run in float64 (batches may still opt into float32
  with ``sim.to_dtype``). Without it JAX makes float32 arrays, and zspuffin's vehicle loader warns.
* JAX's persistent compilation cache in ``cache_dir`` (default ``$ZSPUFFIN_CACHE_DIR``, else
  ``~/.cache/zspuffin/jax``; an empty string turns it off), unless ``jax_compilation_cache_dir``
  is already set.
* XLA:CPU flags in ``XLA_FLAGS`` (``tuning``, default ``$ZSPUFFIN_XLA_TUNING`` or ``"1"``;
  ``"0"`` adds none), each only if ``XLA_FLAGS`` does not carry it already, and only before JAX's
  CPU backend has started (afterwards they could not take effect: ``configure`` then says so).
* ``cpu_devices``: JAX's number of CPU devices (``jax_num_cpu_devices``), so that batches split
  over the cores (``sim.rollout_batch``); default: leave it.

``configure`` returns what it changed (``Configuration``).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from functools import cache

import jax
from jax._src import xla_bridge

# XLA:CPU runs a while loop whose body touches less than this many bytes as one compiled
# function (its "small while loop hoisting"); above it, every fused kernel of the body is a
# separate thunk with its own dispatch cost (~0.1-1 us), which dominates a single vehicle's RK4
# step and the chunks of zspuffin.sim.rollout_batch. The default threshold (1 KiB) leaves the physics loops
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


def _tune_xla_cpu(tuning: str | None = None):
    """Add xla_cpu_backend_options() (and the YNN setting on JAX 0.10, and 512-bit vectors on a CPU
    with AVX-512) to XLA_FLAGS, each unless set there.

    XLA reads XLA_FLAGS when JAX starts its CPU backend (the first computation), so this takes
    effect only before anything has run (``configure``).
    """
    tuning = xla_tuning() if tuning is None else tuning
    if tuning == "0":
        return
    flags = os.environ.get("XLA_FLAGS", "")
    extra = []
    if "xla_backend_extra_options" not in flags:
        extra.append("--xla_backend_extra_options=" + xla_cpu_backend_options(tuning))
    if "xla_cpu_experimental_ynn_fusion_type" not in flags and jax.__version__.startswith("0.10."):
        extra.append(XLA_CPU_FLAGS_JAX_0_10)
    if "xla_cpu_prefer_vector_width" not in flags and cpu_has_avx512():
        extra.append(XLA_CPU_VECTOR_FLAG)
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([flags] + extra).strip()
    ADDED_XLA_FLAGS.extend(extra)



@dataclasses.dataclass(frozen=True)
class Configuration:
    """What ``configure`` changed in this process."""
    x64: bool  # jax_enable_x64 turned on here
    cache_dir: str | None  # the compilation cache turned on here, or None
    xla_flags: tuple[str, ...]  # flags added to XLA_FLAGS
    cpu_devices: int | None  # jax_num_cpu_devices set here, or None


def default_cache_dir() -> str:
    return os.environ.get("ZSPUFFIN_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "zspuffin", "jax"))


def backend_started() -> bool:
    return bool(xla_bridge.backends_are_initialized())


CONFIGURED: list[Configuration] = []  # what each configure() call of this process changed


def configure(x64: bool = True, cache_dir: str | None = None, tuning: str | None = None,
              cpu_devices: int | None = None) -> Configuration:
    """Apply zspuffin's JAX settings (see the module); safe to call more than once."""
    started = backend_started()
    tuning = xla_tuning() if tuning is None else tuning
    if tuning not in XLA_TUNINGS:
        raise ValueError(f"tuning must be one of {', '.join(XLA_TUNINGS)} (got {tuning!r})")
    flags: list[str] = []
    if not started:
        before = len(ADDED_XLA_FLAGS)
        _tune_xla_cpu(tuning)
        flags = ADDED_XLA_FLAGS[before:]
    elif tuning != "0" and "xla_backend_extra_options" not in os.environ.get("XLA_FLAGS", ""):
        warnings.warn("zspuffin.configure(): JAX has already run a computation, so zspuffin's XLA:CPU settings "
                      "cannot take effect in this process (call configure() first)", stacklevel=2)
    devices = None
    if cpu_devices is not None and not started:
        jax.config.update("jax_num_cpu_devices", int(cpu_devices))
        devices = int(cpu_devices)
    turned_x64 = False
    if x64 and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
        turned_x64 = True
    path = default_cache_dir() if cache_dir is None else cache_dir
    used = None
    if path and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        used = path
    done = Configuration(turned_x64, used, tuple(flags), devices)
    CONFIGURED.append(done)
    return done


def all_cores() -> int:
    """The number of cores of this machine (for ``configure(cpu_devices=...)``)."""
    return os.cpu_count() or 1
