"""Batching by vmap gives the same answers as a loop; runs are deterministic."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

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


def stack(items):
    """A batch from a list of pytrees (leading axis)."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)


def _assert_trees_close(out, ref, rtol=1e-12, atol=1e-13):
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


def run(params, state):
    return rollout(params, ENV, state, Hold(), U, 0.3).state


def test_jit_vmap_over_initial_states_equals_a_loop():
    batch = stack(STATES)
    out = jax.jit(jax.vmap(lambda s: run(P0, s)))(batch)
    for i, s in enumerate(STATES):
        _assert_trees_close(jax.tree.map(lambda a, i=i: a[i], out), run(P0, s))


def test_jit_vmap_over_parameters_equals_a_loop():
    masses = jnp.array([1.4, 1.61, 1.8])
    params = [jax.tree.map(lambda x: x, P0) for _ in masses]
    params = [type(P0)(**{**vars(p), "mass": m}) for p, m in zip(params, masses)]
    batch = stack(params)
    out = jax.jit(jax.vmap(lambda p: run(p, STATES[1])))(batch)
    for i, p in enumerate(params):
        _assert_trees_close(jax.tree.map(lambda a, i=i: a[i], out), run(p, STATES[1]))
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


def test_rollout_batch_equals_jit_vmap_of_rollout_per_vehicle_health_included():
    bad = make_state([0.0, 0.0, 0.1], velocity=(float("nan"), 0.0, 0.0))
    batch = stack(STATES[:3] + [bad])
    ref = jax.jit(jax.vmap(lambda s: rollout(P0, ENV, s, Hold(), U, 0.3, t0=0.5)))(batch)
    out = rollout_batch(P0, ENV, batch, Hold(), U, 0.3, t0=0.5)  # the batched kernel (method "soa")
    _assert_trees_close(out, ref)
    assert float(out.time[0, 0]) == 0.5
    assert list(np.asarray(out.status)) == [STATUS_OK] * 3 + [STATUS_NONFINITE]
    assert float(jnp.abs(out.final_state.position_e[0, 2] - out.final_state.position_e[2, 2])) > 1e-3
    ends = rollout_batch(P0, ENV, batch, Hold(), U, 0.3, t0=0.5, record=False)  # the ends only
    assert ends.state is None and ends.time is None and ends.controls is None
    _assert_trees_close((ends.final_state, ends.status, ends.fail_time), (ref.final_state, ref.status, ref.fail_time))


def test_rollout_batch_in_vmapped_chunks_over_parameters_and_inputs_equals_a_loop():
    masses = [1.4, 1.61, 1.8]  # chunk 2 of 3 vehicles: a chunk of 2, then the remainder
    params = [type(P0)(**{**vars(P0), "mass": jnp.asarray(m)}) for m in masses]
    inputs = [type(U)(**{**vars(U), "wing_angle_rad": U.wing_angle_rad + 0.2 * k}) for k in range(3)]
    states = stack([STATES[1]] * 3)
    out = rollout_batch(stack(params), ENV, states, Hold(), stack(inputs), 0.3, chunk=2, batched_params=True,
                        batched_inputs=True)
    for k in range(3):
        ref = rollout(params[k], ENV, STATES[1], Hold(), inputs[k], 0.3)
        _assert_trees_close(jax.tree.map(lambda a, k=k: a[k], out), ref)


def test_rollout_batch_rejects_a_batch_of_params_of_another_size():
    with pytest.raises(ValueError, match="batched params must stack 4 vehicles"):
        rollout_batch(stack([P0, P0]), ENV, stack(STATES), Hold(), U, 0.1, batched_params=True)


TWO_DEVICES = r"""
import zspuffin, jax, jax.numpy as jnp, numpy as np
from zspuffin.batch import use_all_cores, passive_rollout, rollout_batch
use_all_cores(2)
from zspuffin import load_vehicle, make_environment, make_state, zero_controls, Hold, rollout
assert len(jax.devices("cpu")) == 2
p = load_vehicle(overrides={"wing_aero.model": "potential", "servos.model": "ideal"})
env, u = make_environment(), zero_controls()
states = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.4, 0.6, 8))
ps = jax.vmap(lambda m: type(p)(**{**vars(p), "mass": m}))(jnp.linspace(1.4, 1.8, 8))
us = jax.vmap(lambda a: type(u)(**{**vars(u), "wing_angle_rad": u.wing_angle_rad + a}))(jnp.linspace(0, 0.3, 8))
vm = jax.jit(jax.vmap(lambda p, u, s: rollout(p, env, s, Hold(), u, 0.2)))
cases = [(lambda d: passive_rollout(p, env, states, u, 0.2, devices=d, chunk=2).final_state, None),
         (lambda d: rollout_batch(p, env, states, Hold(), u, 0.2, devices=d), None),
         (lambda d: rollout_batch(ps, env, states, Hold(), us, 0.2, devices=d, chunk=2, batched_params=True,
                                  batched_inputs=True), vm(ps, us, states))]
from zspuffin.control.gaits import CPGController, cpg_inputs, load_cpg_config
cfg = load_cpg_config()
cpg, ci = CPGController(cfg.period_s), cpg_inputs(cfg, [(0.0, "forward")], length=2)
go = lambda s, dur, t0, cs, d: rollout_batch(p, env, s, cpg, ci, dur, ctrl_dt=cfg.period_s, t0=t0, ctrl_state0=cs,
                                             devices=d, chunk=2)
first = go(states, 0.05, 0.0, None, 1)
cases.append((lambda d: go(first.final_state, 0.05, 0.05, first.final_ctrl_state, d), None))  # controller states
for f, ref in cases:
    one, two = f(1), f(2)
    assert len(jax.tree.leaves(two)[0].sharding.device_set) == 2
    for want in (one,) if ref is None else (one, ref):
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(two), strict=True):
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-13)
print("ok")
"""


def test_batches_split_over_two_cpu_devices_give_the_one_device_answer():
    # JAX's device count is fixed when its backend starts, so this runs in a fresh process
    r = subprocess.run([sys.executable, "-c", TWO_DEVICES], capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
