import jax

import zspuffin

# The project's settings (float64, the compilation cache, XLA:CPU flags), as the CLI applies them,
# and two JAX CPU devices (tests/test_batching.py splits batches over them; everything else runs on
# the first)
zspuffin.configure(cpu_devices=2)
# No silent dtype promotion in the tests: a float32 batch must stay float32 end to end.
jax.config.update("jax_numpy_dtype_promotion", "strict")

# The files that take longest with an empty compilation cache go first, so that the pytest-xdist
# workers (make test: --dist loadfile) do not end waiting on one long file started last.
LONGEST_FIRST = ("test_supervisor.py", "test_batching.py", "test_sensors.py", "test_flight.py", "test_reproduce.py",
                 "test_cli.py", "test_wing.py", "test_rigid_body.py", "test_calibrate.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: a file's own order is kept
