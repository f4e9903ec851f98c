"""The mission campaign (app/campaign.py, ``zspuffin campaign``): its summary, its outcomes and
its refusals of bad input. The 100-seed figures are in docs/campaign.md (too long for a test)."""

import json
import types

import pytest

from zspuffin.app import cli
from zspuffin.app.campaign import _conditions, _outcome, run_campaign
from zspuffin.app.runner import ConfigError


def test_a_campaign_of_the_sensed_water_exit_reports_its_success_rate_and_phase_times(tmp_path, capsys):
    # the water exit (8 s) on the sensed state for seeds 0 and 1: both reach vertical flight
    # (docs/sensors.md: at 3.4 and 4.2 s), so both succeed; the JSON carries the summary
    out = tmp_path / "c.json"
    assert cli.main(["campaign", "water-exit", "--seeds", "2", "--json", str(out), "--figure",
                     str(tmp_path / "c.png")]) == 0
    s = json.loads(out.read_text())
    assert s["success_rate"] == 1.0 and s["completed"] == 2 and s["failures"] == []
    assert [r["seed"] for r in s["runs"]] == [0, 1] and s["conditions"]["state"] == "sensed"
    assert (tmp_path / "c.png").stat().st_size > 0
    assert "2 of 2 complete" in capsys.readouterr().out


def test_a_failed_run_is_counted_with_its_phase_and_cause():
    crashed = types.SimpleNamespace(status=1, fail_time=12.345, error=None, metrics={})
    ok, cause = _outcome(crashed)
    assert not ok and "at t = 12.35 s" in cause
    unfinished = types.SimpleNamespace(status=0, fail_time=None, error=None, metrics={
        "mission_complete": False, "final_mode": "water-exit", "final_nose_up_deg": 80.0, "final_speed_mps": 0.1,
        "final_rate_radps": 2.0, "final_cg_height_m": 2.0})
    assert _outcome(unfinished) == (False, "the plan was not completed: the run ended in water-exit")
    rocking = types.SimpleNamespace(status=0, fail_time=None, error=None, metrics={
        **unfinished.metrics, "final_mode": "hover"})
    ok, cause = _outcome(rocking)
    assert not ok and cause.startswith("not in stable hover at the end") and "rates 2.00 rad/s" in cause
    # hover judged on the thrust axis the hover loop asked for: leaning into a wind as asked (nose
    # 74 deg up, 73 asked) is stable hover; leaning 16 deg where the loop asked for the vertical is not
    from zspuffin.scenarios import ends_in_stable_hover
    leaning = {"final_nose_up_deg": 74.0, "final_speed_mps": 0.2, "final_rate_radps": 0.1, "final_cg_height_m": 4.0}
    assert ends_in_stable_hover({**leaning, "final_thrust_axis_up_deg": 73.0})
    assert not ends_in_stable_hover({**leaning, "final_thrust_axis_up_deg": 90.0}) and not ends_in_stable_hover(leaning)
    ok, cause = _outcome(types.SimpleNamespace(status=0, fail_time=None, error=None, metrics={
        **leaning, "mission_complete": False, "final_mode": "hover", "final_thrust_axis_up_deg": 90.0}))
    assert not ok and "nose 74.0 deg up (asked 90.0)" in cause
    done = types.SimpleNamespace(status=0, fail_time=None, error=None, metrics={"mission_complete": True})
    assert _outcome(done) == (True, None)


def test_conditions_become_the_environment_overrides():
    assert _conditions(0.0, 0.0, 0.0, 2.0) == []
    wind = _conditions(5.0, 90.0, 0.15, 1.8)
    assert wind[0].startswith("env.wind_e=[") and "5.0, 0.0]" in wind[0]
    assert wind[1:] == ["env.waves.kind=jonswap", "env.waves.hs=0.15", "env.waves.tp=1.8"]
    assert _conditions(5.0, 0.0, 0.0, 2.0, turbulence=True)[-1] == "env.turbulence.kind=dryden"


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0"], "--seeds 0: must be between 1"),
    (["--seeds", "2", "--wind", "-1"], "--wind: must be zero or positive"),
    (["--seeds", "2", "--waves-tp", "nan"], "--waves-tp nan: not finite"),
    (["--seeds", "2", "--set", "sim.sensor_seed=4"], "the campaign sets it per seed"),
    (["--seeds", "2", "--turbulence"], "--turbulence: needs a mean wind"),
])
def test_bad_campaign_options_are_one_message_and_exit_2(argv, message, capsys):
    assert cli.main(["campaign", "water-exit", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_an_unknown_scenario_is_refused():
    with pytest.raises(ConfigError, match="no-such"):
        run_campaign("no-such", 1)


def test_turbulence_settings_are_checked():
    from zspuffin.app.runner import build_environment

    env = build_environment({"wind_e": [5.0, 0.0, 0.0], "turbulence.kind": "dryden", "turbulence.seed": 3})
    assert env.turbulence.wavenumber.shape == (64,)
    with pytest.raises(ConfigError, match="needs a horizontal mean wind"):
        build_environment({"turbulence.kind": "dryden"})
    with pytest.raises(ConfigError, match="only used with env.turbulence.kind=dryden"):
        build_environment({"turbulence.seed": 3})
