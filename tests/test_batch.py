"""Batching by vmap gives the same answers as a loop; runs are deterministic."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from helpers import make_state
from zspuffin.environment import make_environment
from zspuffin.params import load_vehicle
from zspuffin.batch import rollout_batch
from zspuffin.sim import STATUS_NONFINITE, STATUS_OK, Hold, rollout, to_dtype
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


def _assert_trees_close(out, ref, rtol=1e-12, atol=1e-13):
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


def test_rollout_batch_equals_jit_vmap_of_rollout_per_vehicle_health_included():
    bad = make_state([0.0, 0.0, 0.1], velocity=(float("nan"), 0.0, 0.0))
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *STATES[:3], bad)
    ref = jax.jit(jax.vmap(lambda s: rollout(P0, ENV, s, Hold(), U, 0.3)))(batch)
    out = rollout_batch(P0, ENV, batch, Hold(), U, 0.3)  # one vehicle at a time
    _assert_trees_close(out, ref)
    assert list(np.asarray(out.status)) == [STATUS_OK] * 3 + [STATUS_NONFINITE]
    assert float(jnp.abs(out.final_state.position_e[0, 2] - out.final_state.position_e[2, 2])) > 1e-3


def test_rollout_batch_in_vmapped_chunks_over_parameters_equals_a_loop():
    masses = jnp.array([1.4, 1.61, 1.8, 2.0])
    params = [type(P0)(**{**vars(P0), "mass": m}) for m in masses]
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *params)
    states = jax.tree.map(lambda *xs: jnp.stack(xs), *([STATES[1]] * 4))
    out = rollout_batch(batch, ENV, states, Hold(), U, 0.3, chunk=2, batched_params=True)
    for i, p in enumerate(params):
        _assert_trees_close(jax.tree.map(lambda a: a[i], out.state), run(p, STATES[1]))


TWO_DEVICES = r"""
import zspuffin, jax, jax.numpy as jnp, numpy as np
from zspuffin.batch import use_all_cores, passive_rollout, rollout_batch
use_all_cores(2)
from zspuffin import load_vehicle, make_environment, make_state, zero_controls, Hold
assert len(jax.devices("cpu")) == 2
p = load_vehicle(overrides={"wing_aero.model": "potential", "servos.model": "ideal"})
env, u = make_environment(), zero_controls()
states = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.4, 0.6, 8))
for f in (lambda d: passive_rollout(p, env, states, u, 0.2, devices=d, chunk=2).final_state,
          lambda d: rollout_batch(p, env, states, Hold(), u, 0.2, devices=d).final_state):
    one, two = f(1), f(2)
    assert len(jax.tree.leaves(two)[0].sharding.device_set) == 2
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
print("ok")
"""


def test_batches_split_over_two_cpu_devices_give_the_one_device_answer():
    # JAX's device count is fixed when its backend starts, so this runs in a fresh process
    r = subprocess.run([sys.executable, "-c", TWO_DEVICES], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
