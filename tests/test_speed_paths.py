"""The fast paths of the passive model compute the same physics as the general code.

They compare paths on whatever the shipped vehicle currently is (no hard-coded numbers):
the passive branch of ``derivative_held`` against its per-strip formulation, the batched
kernel (``zspuffin.batch``) against ``derivative_held``, and ``passive_rollout`` against
``jax.vmap(rollout)`` after a few hundred RK4 steps through the free surface.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin import (
    Hold,
    make_environment,
    make_state,
    regular_wave,
    rollout,
    zero_controls,
)
from zspuffin.batch import passive_derivative, passive_rollout
from zspuffin.dynamics import derivative_held, hold_controls
from zspuffin.params import load_vehicle
from zspuffin.sim import STATUS_NONFINITE, STATUS_OK, to_dtype
from zspuffin.types import Controls, complete_state

PASSIVE = {"wing_aero.model": "potential", "servos.model": "ideal"}
P = load_vehicle(overrides=PASSIVE)
CALM = make_environment()
ROUGH = make_environment(waves=regular_wave(0.2, 2.0, direction_rad=0.4), current_e=(0.3, 0.1, 0.0),
                         wind_e=(2.0, -1.0, 0.0))
# in the air, crossing the surface (tilted, moving, rotors turning), submerged, dropping in
STATES = [
    make_state((0.0, 0.0, 0.6)),
    make_state((0.0, 0.0, 0.02), (0.1, 0.2, 0.3), (0.3, 0.1, -0.5), (0.2, -0.3, 0.4), rotor_speed=(50.0, -20.0)),
    make_state((1.0, -2.0, -0.3), (0.5, -0.2, 0.0), (1.0, 0.0, 0.2), (0.0, 0.5, -0.1)),
    make_state((0.0, 0.0, 0.1), (0.0, 0.3, 0.0), (0.5, 0.0, -1.5)),
]
CONTROLS = Controls(wing_angle_rad=jnp.array([0.2, -0.1, 0.3]), throttle=jnp.zeros(2))


def _close(a, b, rtol, atol):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


@pytest.mark.parametrize("env", [CALM, ROUGH], ids=["calm", "waves-current-wind"])
@pytest.mark.parametrize("controls", [zero_controls(), CONTROLS], ids=["wings-zero", "wings-set"])
def test_passive_derivative_paths_agree(env, controls):
    wg = hold_controls(P, controls)
    for s in STATES:
        s = complete_state(P, s)
        fast = derivative_held(P, env, s, wg, 0.3)
        general = derivative_held(P, env, s, wg, 0.3, _general=True)
        kernel = passive_derivative(P, env, s, controls, 0.3)
        scale = float(jnp.max(jnp.abs(general.omega_b))) + 1.0
        _close(fast, general, 1e-9, 1e-10 * scale)
        _close(kernel, fast, 1e-12, 1e-13 * scale)


def _batch(states):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[complete_state(P, s) for s in states])


@pytest.mark.parametrize("env", [CALM, ROUGH], ids=["calm", "waves-current-wind"])
def test_passive_rollout_matches_vmap_of_rollout(env):
    batch = _batch(STATES)
    ref = jax.jit(jax.vmap(lambda s: rollout(P, env, s, Hold(), CONTROLS, 0.3)))(batch)
    out = passive_rollout(P, env, batch, CONTROLS, 0.3, record=True)
    _close(out.final_state, ref.final_state, 1e-9, 1e-11)
    _close(out.states, ref.state, 1e-9, 1e-11)
    np.testing.assert_array_equal(out.status, ref.status)
    np.testing.assert_allclose(out.time, ref.time[0], rtol=0, atol=1e-15)


def test_passive_rollout_health_per_vehicle():
    bad = complete_state(P, STATES[1])
    bad = type(bad)(**{**vars(bad), "velocity_b": jnp.array([jnp.nan, 0.0, 0.0])})
    batch = _batch([STATES[0], bad, STATES[2], STATES[3]])
    ref = jax.vmap(lambda s: rollout(P, CALM, s, Hold(), CONTROLS, 0.1))(batch)
    out = passive_rollout(P, CALM, batch, CONTROLS, 0.1)
    assert list(np.asarray(out.status)) == [STATUS_OK, STATUS_NONFINITE, STATUS_OK, STATUS_OK]
    np.testing.assert_array_equal(out.status, ref.status)
    np.testing.assert_array_equal(np.isnan(out.fail_time), np.isnan(ref.fail_time))


def test_passive_rollout_float32_stays_close_to_float64():
    batch = _batch(STATES)
    f32 = lambda x: to_dtype(x, jnp.float32)
    out = passive_rollout(f32(P), f32(CALM), f32(batch), f32(CONTROLS), 0.3)
    ref = passive_rollout(P, CALM, batch, CONTROLS, 0.3)
    assert out.final_state.position_e.dtype == jnp.float32
    np.testing.assert_allclose(out.final_state.position_e, ref.final_state.position_e, atol=2e-4)


def test_passive_rollout_rejects_other_models():
    with pytest.raises(ValueError, match="potential"):
        passive_rollout(load_vehicle(), CALM, _batch(STATES[:2]), zero_controls(), 0.1)


def test_passive_rollout_chunks_give_the_same_answer():
    states = STATES + [complete_state(P, s) for s in STATES[1:]]  # 7 -> pad to 8 below
    states = states + [STATES[2]]
    batch = _batch(states)
    whole = passive_rollout(P, CALM, batch, CONTROLS, 0.2, chunk=0, record=True)
    chunked = passive_rollout(P, CALM, batch, CONTROLS, 0.2, chunk=2, record=True)
    _close(chunked.final_state, whole.final_state, 1e-12, 1e-13)
    _close(chunked.states, whole.states, 1e-12, 1e-13)
    np.testing.assert_array_equal(chunked.status, whole.status)
