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
    assert np.all(np.diff(z[:50]) > 0)  # rising from rest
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
