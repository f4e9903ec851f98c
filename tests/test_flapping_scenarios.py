"""The paper's flapping tests as scenarios: they run, report their metrics, and mirror each other."""

import pytest

from zspuffin.app.runner import run_scenario

KEYS = {"mean_speed_mps", "pitch_range_deg", "roll_range_deg", "roll_mean_deg", "pitch_mean_deg"}


def test_forward_flapping_swims_forward_and_reports_its_attitude():
    r = run_scenario("flapping-test1", duration=7.0)
    assert r.status == 0
    assert KEYS <= set(r.metrics)
    assert r.metrics["steady_window_s"][0] == pytest.approx(5.0)
    assert r.metrics["mean_speed_mps"] > 0.02
    assert abs(r.metrics["roll_mean_deg"]) < 1.0  # a symmetric gait does not roll the vehicle


def test_yaw_gaits_with_either_wing_turn_the_vehicle_opposite_ways():
    a = run_scenario("flapping-yaw-x1", duration=7.0).metrics
    b = run_scenario("flapping-yaw-x2", duration=7.0).metrics
    assert {"yaw_rate_mean_dps", "yaw_rate_peak_hz"} <= set(a)
    assert abs(a["yaw_rate_mean_dps"]) > 5.0
    # W1 and W2 are mirror images: the same turn, the other way, to rounding
    assert b["yaw_rate_mean_dps"] == pytest.approx(-a["yaw_rate_mean_dps"], rel=1e-6)
    assert b["roll_mean_deg"] == pytest.approx(-a["roll_mean_deg"], rel=1e-6)
    assert a["yaw_rate_peak_hz"] == pytest.approx(b["yaw_rate_peak_hz"])
