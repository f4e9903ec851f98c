"""Batching by vmap gives the same answers as a loop; runs are deterministic."""

import jax
import jax.numpy as jnp
import numpy as np

from helpers import make_state
from zspuffin.environment import make_environment
from zspuffin.params import load_vehicle
from zspuffin.sim import Hold, rollout, to_dtype
from zspuffin.types import zero_controls

P0 = load_vehicle()
ENV = make_environment()
U = zero_controls()
STATES = [make_state([0.0, 0.0, z], (r, th, 0.0), velocity=(0.1 * i, 0.0, -0.2)) for i, (z, r, th) in
          enumerate([(0.05, 0.0, 0.0), (-0.2, 0.2, -0.1), (0.3, -0.3, 0.4), (-0.6, 0.1, 0.9)])]


def run(params, state):
    return rollout(params, ENV, state, Hold(), U, 0.3).state


def test_jit_vmap_over_initial_states_equals_a_loop():
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *STATES)
    out = jax.jit(jax.vmap(lambda s: run(P0, s)))(batch)
    for i, s in enumerate(STATES):
        ref = run(P0, s)
        for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref)):
            np.testing.assert_allclose(a[i], b, rtol=1e-12, atol=1e-13)


def test_jit_vmap_over_parameters_equals_a_loop():
    masses = jnp.array([1.4, 1.61, 1.8])
    params = [jax.tree.map(lambda x: x, P0) for _ in masses]
    params = [type(P0)(**{**vars(p), "mass": m}) for p, m in zip(params, masses)]
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *params)
    out = jax.jit(jax.vmap(lambda p: run(p, STATES[1])))(batch)
    for i, p in enumerate(params):
        ref = run(p, STATES[1])
        for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref)):
            np.testing.assert_allclose(a[i], b, rtol=1e-12, atol=1e-13)
    # the parameter mattered
    assert float(jnp.abs(out.position_e[0, -1, 2] - out.position_e[2, -1, 2])) > 1e-3


def test_same_inputs_give_bit_identical_outputs():
    a = run(P0, STATES[2])
    b = run(P0, STATES[2])
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y))


def test_float32_batches_run_and_stay_close_to_float64():
    s32 = to_dtype(STATES[0], jnp.float32)
    tr = rollout(to_dtype(P0, jnp.float32), to_dtype(ENV, jnp.float32), s32, Hold(), to_dtype(U, jnp.float32), 0.3)
    assert tr.final_state.position_e.dtype == jnp.float32
    ref = rollout(P0, ENV, STATES[0], Hold(), U, 0.3)
    np.testing.assert_allclose(tr.final_state.position_e, ref.final_state.position_e, atol=1e-4)


def test_unhealthy_initial_state_fails_at_the_start():
    bad = type(STATES[0])(**{**vars(STATES[0]), "velocity_b": jnp.array([jnp.nan, 0.0, 0.0])})
    tr = rollout(P0, ENV, bad, Hold(), U, 0.1)
    assert int(tr.status) == 1 and float(tr.fail_time) == 0.0
    far = type(STATES[0])(**{**vars(STATES[0]), "position_e": jnp.array([2e4, 0.0, 0.0])})
    assert int(rollout(P0, ENV, far, Hold(), U, 0.1).status) == 2


def test_structural_errors_raise_at_trace_time():
    import pytest

    with pytest.raises(ValueError, match="whole multiple"):
        rollout(P0, ENV, STATES[0], Hold(), U, 0.1, 3e-3, 1e-2)
    with pytest.raises(ValueError, match="must be > 0"):
        rollout(P0, ENV, STATES[0], Hold(), U, 0.0)
