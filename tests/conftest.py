import jax

import zspuffin  # noqa: F401  (turns on float64 before any test builds arrays)

# No silent dtype promotion in the tests: a float32 batch must stay float32 end to end.
jax.config.update("jax_numpy_dtype_promotion", "strict")
