import jax

import zspuffin

# The project's settings (float64, the compilation cache, XLA:CPU flags), as the CLI applies them,
# and two JAX CPU devices (tests/test_batching.py splits batches over them; everything else runs on
# the first)
zspuffin.configure(cpu_devices=2)
# No silent dtype promotion in the tests: a float32 batch must stay float32 end to end.
jax.config.update("jax_numpy_dtype_promotion", "strict")
