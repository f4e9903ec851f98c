"""Level-flight trim."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.app.cli import main, parse_speeds
from zspuffin.environment import make_environment
from zspuffin.core.frames import euler_from_quat
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.sim import Hold, rollout
from zspuffin.analysis.trim import _fixed_point, _trim_state, trim_sweep
from zspuffin.core.types import replace

P = load_vehicle()


@pytest.fixture(scope="module")
def sweep():
    return trim_sweep(P, [10.0, 18.0, 19.0, 20.0, 22.0, 24.0, 26.0])


def test_trim_exists_above_the_stall_and_not_far_below_it(sweep):
    """Every speed from 18 m/s up trims (docs/flight.md)."""
    slow, *fast = sweep
    assert not slow["trimmable"]
    assert all(r["trimmable"] for r in fast)
    aoa = [r["aoa_deg"] for r in fast]
    assert all(a > b for a, b in zip(aoa, aoa[1:])) and aoa[-1] > 0  # faster: less incidence for the same lift
    assert all(0 < r["throttle"] < 1 for r in fast)


def test_restarts_and_more_newton_steps_find_the_trims_a_first_start_misses():
    """With the fuselage carrying no lift ("lifting-line"): at 20 m/s the start seeded by 22 m/s's
    trim ends in a local minimum of the residual, and only the restarts (trim.RESTART_AOA_DEG)
    find the trim; at 19 m/s the Wagner states settle only with Newton steps beyond the first
    six (trim.SETTLE_MAX_EXTRA)."""
    rows = trim_sweep(load_vehicle(overrides={"wing_aero.downwash": "lifting-line"}), [22.0, 20.0, 19.0])
    assert all(r["trimmable"] for r in rows)


def test_a_trimmed_vehicle_flies_on_level_by_itself(sweep):
    row = sweep[5]  # 24 m/s
    env = make_environment()
    s, u = _trim_state(P, 24.0, jnp.asarray(row["x"]))
    s = replace(s, wagner=_fixed_point(P, env, s, u, 6))
    tr = rollout(P, env, s, Hold(), u, 0.3)  # the shipped model: dynamic servos hold the wings
    assert int(tr.status) == 0
    z = np.asarray(tr.state.position_e)[:, 2]
    speed = np.linalg.norm(np.asarray(tr.state.velocity_b), axis=-1)
    pitch = np.asarray(euler_from_quat(tr.final_state.quat_be))[1]
    assert np.abs(z - z[0]).max() < 0.02  # m, against 0.44 m of free fall in 0.3 s
    assert np.abs(speed - 24.0).max() < 0.05
    assert abs(pitch - np.radians(row["pitch_deg"])) < np.radians(1.0)


def test_trim_cli_writes_its_table_and_rejects_bad_ranges(tmp_path, capsys):
    out = tmp_path / "trim.json"
    assert main(["trim", "--speeds", "24:26:2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["airspeed_mps"] for r in rows] == [24.0, 26.0]
    assert {"aoa_deg", "pitch_deg", "throttle", "elevator_deg", "trimmable"} <= set(rows[0])
    for bad in ["24:20:1", "a:b:c", "10:20:0", "10:20", "1e300:1e300:1"]:
        assert main(["trim", "--speeds", bad]) == 2
        assert "--speeds" in capsys.readouterr().err
    assert parse_speeds("1:2:0.5") == [1.0, 1.5, 2.0]
