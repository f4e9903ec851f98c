"""The first scenarios end where physics says they must."""

import jax.numpy as jnp
import numpy as np

from zspuffin.physics.immersion import full_volume
import pytest

from zspuffin.environment import make_environment
from zspuffin.core.frames import euler_from_quat, quat_from_euler, quat_mul
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.app.runner import run_scenario
from zspuffin.sim import Hold, rollout
from zspuffin.core.types import zero_controls

RHO = 998.2


@pytest.fixture(scope="module")
def drop():
    return run_scenario("drop")


def test_drop_ends_floating_at_rest_with_the_weight_of_water_displaced(drop):
    assert drop.status == 0
    m = drop.metrics
    assert m["final_speed_mps"] < 1e-3
    assert m["submerged_volume_m3"] == pytest.approx(1.61 / RHO, rel=0.02)
    assert m["cb_above_cg_m"] > 0
    assert m["settle_time_s"] is not None and m["settle_time_s"] < 20.0
    # it really dropped: from 1 m above the water, through the surface
    assert m["max_cg_height_m"] > 1.0 and m["min_cg_height_m"] < 0.0


@pytest.mark.parametrize("axis", [0, 1])
def test_floating_equilibrium_is_stable_in_roll_and_pitch(drop, axis):
    p, env = load_vehicle(), make_environment()
    s = drop.final_state
    trim = np.asarray(euler_from_quat(s.quat_be))
    kick = [0.0, 0.0, 0.0]
    kick[axis] = np.radians(8.0)
    dq = quat_from_euler(*[jnp.asarray(k) for k in kick])
    s1 = type(s)(s.position_e, quat_mul(s.quat_be, dq), s.velocity_b, s.omega_b, s.rotor_speed)
    tr = rollout(p, env, s1, Hold(), zero_controls(), 30.0)
    final = np.asarray(euler_from_quat(tr.final_state.quat_be))
    assert abs(final[axis] - trim[axis]) < np.radians(0.5)
    assert int(tr.status) == 0


def test_release_submerged_rises_surfaces_and_floats():
    r = run_scenario("release-submerged")
    assert r.status == 0
    z = np.asarray(r.states.position_e)[:, 2]
    assert z[0] == pytest.approx(-0.5)
    # rising from rest (in the first 20 ms the servos take up the wings' weight: a few micrometres)
    assert np.all(z[:50] > z[0] - 1e-5) and np.all(np.diff(z[5:50]) > 0) and z[49] - z[0] > 0.01
    m = r.metrics
    assert m["submerged_volume_m3"] == pytest.approx(1.61 / RHO, rel=0.02)
    assert m["final_speed_mps"] < 1e-3 and m["cb_above_cg_m"] > 0
    # floats with some of the hull above the surface
    p = load_vehicle()
    assert m["submerged_volume_m3"] < float(full_volume(p))


def test_out_of_bounds_run_keeps_its_trajectory_up_to_the_failure():
    r = run_scenario("drop", overrides=["env.bounds_z=[0.3, 10]"])  # the CG falls below 0.3 m in free fall
    assert r.status == 2
    assert r.fail_time is not None and 0.3 < r.fail_time < 2.0
    z = np.asarray(r.states.position_e)[:, 2]
    assert len(z) == round((r.fail_time - 0.01) / 0.01) + 1
    assert z.min() >= 0.3  # all recorded states are inside the bounds


def test_steadiness_flags_a_drift_and_passes_an_oscillation_about_a_steady_state():
    from zspuffin.scenarios import STEADY_PITCH_CHANGE_DEG, steadiness
    t = np.linspace(5.0, 20.0, 1501)
    wobble = 3.0 * np.sin(2 * np.pi * 2.4 * t)  # a flapping vehicle's pitch: large, periodic
    still = steadiness(t, 2.0 + wobble, 0.03 + 0.002 * np.sin(15 * t), 0.36 + 0.02 * np.sin(15 * t))
    assert still["steady"] and abs(still["pitch_drift_dps"]) < 0.02
    # a dive: pitch 14 -> 56 deg and depth 0 -> 2.6 m over the window (what flapping test 2 did)
    dive = steadiness(t, 14.0 + 42.0 * (t - 5) / 15 + wobble, 2.6 * (t - 5) / 15, np.full_like(t, 0.24))
    assert not dive["steady"]
    assert dive["pitch_drift_dps"] == pytest.approx(42.0 / 15, rel=0.01)
    assert dive["depth_drift_mps"] == pytest.approx(2.6 / 15, rel=1e-6)
    # each limit on its own: just inside and just outside
    slope = STEADY_PITCH_CHANGE_DEG / 15
    assert steadiness(t, 0.99 * slope * t, 0 * t, 0 * t + 0.3)["steady"]
    assert not steadiness(t, 1.01 * slope * t, 0 * t, 0 * t + 0.3)["steady"]
    assert not steadiness(t, 0 * t, 0 * t, 0.3 * (1 + 0.06 * (t - 5) / 15))["steady"]
