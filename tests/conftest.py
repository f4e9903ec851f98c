import logging
import os

import jax

import zspuffin

# The project's settings (float64, the compilation cache, XLA:CPU flags), as the CLI applies them,
# and two JAX CPU devices (tests/test_batching.py splits batches over them; everything else runs on
# the first)
zspuffin.configure(cpu_devices=2)
# No silent dtype promotion in the tests: a float32 batch must stay float32 end to end.
jax.config.update("jax_numpy_dtype_promotion", "strict")

# Where the suite's time goes: ZSPUFFIN_COMPILE_LOG=PREFIX writes JAX's compilation log (each
# traced and compiled function with its time) to PREFIX.<worker>.log, one file per pytest worker
# (a developer's tool, off by default; docs/speed.md)
if os.environ.get("ZSPUFFIN_COMPILE_LOG"):
    jax.config.update("jax_log_compiles", True)
    _handler = logging.FileHandler(f"{os.environ['ZSPUFFIN_COMPILE_LOG']}.{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.log")
    _handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    logging.getLogger("jax").addHandler(_handler)


def pytest_runtest_logstart(nodeid, location):
    if os.environ.get("ZSPUFFIN_COMPILE_LOG"):
        logging.getLogger("jax").warning("TEST %s", nodeid)
