"""The calibration tool recovers a parameter from figures the model itself produced."""

import warnings

import numpy as np
import pytest

from zspuffin.app.calibrate import calibrate, load_targets, model_values
from zspuffin.app.cli import main
from zspuffin.vehicle.loader import VehicleFileError, default_vehicle_path, load_vehicle, read_vehicle_toml

TARGETS = """
[meta]
name = "synthetic"
description = "a figure made by the model at a known drag factor"

[targets.vectored]
scenario = "vectored-propulsion"
metric = "mean_speed_mps"
duration = {{value = 4.0, unit = "s", source = "estimate"}}
measured = {{value = {speed!r}, unit = "m/s", source = "estimate", note = "model at hull_drag_factor = 1.6"}}

[parameters.hull_drag_factor]
path = "calibration.hull_drag_factor"
lower = {{value = 0.5, unit = "-", source = "estimate"}}
upper = {{value = 3.0, unit = "-", source = "estimate"}}
"""


def test_calibration_recovers_a_known_drag_factor_and_records_it(tmp_path):
    probe = tmp_path / "probe.toml"
    probe.write_text(TARGETS.format(speed=1.0))
    targets, params = load_targets(probe)
    truth = float(model_values(targets, params, [1.6])[0])  # what the model gives at the known factor
    path = tmp_path / "targets.toml"
    path.write_text(TARGETS.format(speed=truth))
    out = tmp_path / "calibrated.toml"
    report = calibrate(path, out=out, max_evals=12)
    assert report["parameters"]["hull_drag_factor"]["fitted"] == pytest.approx(1.6, rel=0.02)
    assert abs(report["targets"]["vectored"]["residual"]) < 0.005
    # the written file loads, carries the fitted value as calibrated, and says what it was fitted to
    text = out.read_text()
    assert 'source = "calibrated"' in text and "record_fitted_to" in text
    # a refit of the shipped (calibrated) factor keeps the estimate the first fit started from
    line = next(ln for ln in text.splitlines() if ln.startswith("hull_drag_factor ="))
    shipped_line = next(ln for ln in default_vehicle_path().read_text().splitlines() if ln.startswith("hull_drag_factor ="))
    assert "the estimate was 1.0, refitted from" in line and "the estimate was 1.0" in shipped_line
    p = load_vehicle(out)
    ref = load_vehicle()
    shipped = read_vehicle_toml()["calibration"]["hull_drag_factor"]["value"]  # the reference's own factor
    assert float(p.damping.linear[0]) == pytest.approx(float(ref.damping.linear[0]) / shipped * 1.6, rel=0.02)


def test_broken_targets_files_are_clear_errors(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TARGETS.format(speed=1.0).replace('"vectored-propulsion"', '"no-such-scenario"'))
    with pytest.raises(VehicleFileError, match="scenario"):
        load_targets(bad)
    assert main(["calibrate", "--targets", str(bad), "--out", str(tmp_path / "x.toml")]) == 2
    assert "no-such-scenario" in capsys.readouterr().err
    four = TARGETS.format(speed=1.0) + "".join(
        f'\n[parameters.p{i}]\npath = "calibration.hull_drag_factor"\nlower = {{value = 0.5, unit = "-", source = "estimate"}}\n'
        f'upper = {{value = 2.0, unit = "-", source = "estimate"}}\n' for i in range(3))
    bad.write_text(four)
    with pytest.raises(VehicleFileError, match="between 1 and 3"):
        load_targets(bad)
    bad.write_text(TARGETS.format(speed=1.0).replace("value = 4.0, unit", "value = 1e-12, unit"))
    with pytest.raises(VehicleFileError, match=r"targets.vectored.duration: must be >= 0.01"):
        load_targets(bad)
    # a measured figure so small that relative residuals overflow the fit (it printed SciPy's
    # overflow warnings and a traceback): one line, exit 2, nothing written, no warning
    bad.write_text(TARGETS.format(speed=1e-300))
    out = tmp_path / "never.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["calibrate", "--targets", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "targets.vectored.measured: 1e-300 is below 1e-09" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("path,needle", [
    ("calibration.no_such", "parameters.hull_drag_factor.path: no vehicle parameter 'calibration.no_such'"),
    ("calibration", "is not a parameter with one number"),
    ("meta.name", "is not a parameter with one number"),
    ("wings.W1.strips", "does not take the start values"),
])
def test_targets_naming_no_real_parameter_fail_before_the_fit(path, needle, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TARGETS.format(speed=1.0).replace('path = "calibration.hull_drag_factor"', f'path = "{path}"'))
    assert main(["calibrate", "--targets", str(bad), "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and not (tmp_path / "x.toml").exists()


def test_calibrate_checks_its_outputs_first_and_a_missing_metric_is_named(tmp_path, capsys):
    good = tmp_path / "t.toml"
    good.write_text(TARGETS.format(speed=1.0))
    (tmp_path / "folder").mkdir()
    for argv in (["--out", str(tmp_path / "folder")], ["--out", str(tmp_path / "x.toml"), "--json", str(tmp_path / "folder")]):
        assert main(["calibrate", "--targets", str(good)] + argv) == 2
        err = capsys.readouterr().err
        assert "is a folder" in err and "Traceback" not in err
    bad = tmp_path / "m.toml"
    bad.write_text(TARGETS.format(speed=1.0).replace('"mean_speed_mps"', '"no_such_metric"')
                   .replace("value = 4.0, unit", "value = 0.2, unit"))
    assert main(["calibrate", "--targets", str(bad), "--out", str(tmp_path / "x.toml"), "--max-evals", "1"]) == 2
    err = capsys.readouterr().err
    assert "targets.vectored.metric: scenario 'vectored-propulsion' has no metric 'no_such_metric'" in err
    assert "mean_speed_mps" in err and not (tmp_path / "x.toml").exists()


# --------------------------------------------------------------------------- the shipped vehicle
def test_shipped_vehicle_is_the_calibrated_one():
    from zspuffin.app.calibrate import read_record

    record = read_record()
    assert record, "the shipped vehicle file has no calibration record"
    raw = read_vehicle_toml()
    targets, params = load_targets()
    assert sorted(record["parameters"]) == sorted(p.path for p in params)
    for p in params:
        node = raw
        for part in p.path.split("."):
            node = node[part]
        assert node["source"] == "calibrated", p.path
        assert node["value"] == record["parameters"][p.path], p.path  # the record is the file's value
        assert p.lower <= node["value"] <= p.upper, p.path
    for t in targets:
        assert f"{t.scenario} {t.metric} = {t.value}" in record["fitted_to"]
        assert t.name in record["residuals"]
    p = load_vehicle()
    assert float(p.vectored_throttle) == record["parameters"]["calibration.vectored_throttle"]


def test_shipped_vehicle_reproduces_its_calibration_record_and_misses_only_at_a_bound():
    """The shipped vehicle's runs give the model values its [calibration] record names; a figure it
    misses by more than 5 % (flapping test 1 since 2026-12-18, docs/calibration.md) is missed with a
    fitted parameter on its bound: the fit's limit, not a fit left unfinished."""
    import re

    from zspuffin.app.calibrate import read_record
    from zspuffin.app.runner import run_scenario

    targets, params = load_targets()
    record = read_record()
    recorded = dict(re.findall(r"(\w+): model ([-+0-9.e]+)", record["residuals"]))
    assert sorted(recorded) == sorted(t.name for t in targets)
    on_bound = any(np.isclose(record["parameters"][p.path], (p.lower, p.upper), rtol=1e-6).any() for p in params)
    for t in targets:
        r = run_scenario(t.scenario, duration=t.duration)
        assert r.status == 0, t.name
        got = r.metrics[t.metric]
        assert got == pytest.approx(float(recorded[t.name]), rel=2e-3), t.name  # (the record has 4 digits)
        assert abs(got / t.value - 1) < 0.05 or on_bound, (t.name, got, t.value)




def test_a_parameter_the_figures_do_not_fix_has_an_infinite_standard_error():
    """J's null space: a column of zeros (no target depends on the parameter), or two columns that
    move the residuals alike, leaves those parameters unfixed; the pseudo-inverse would give them a
    standard error of 0. Closed form for the fixed one: s / |J column|."""
    from zspuffin.app.calibrate import FIGURE_RELATIVE_SD, identifiability

    one = identifiability(np.array([[2.0, 0.0], [0.0, 0.0]]), ["fixed", "free"])
    assert one["standard_error"]["free"] == np.inf and one["condition_number"] == np.inf
    assert one["standard_error"]["fixed"] == pytest.approx(FIGURE_RELATIVE_SD / 2.0)
    alike = identifiability(np.array([[1.0, 1.0], [2.0, 2.0]]), ["a", "b"])
    assert alike["standard_error"] == {"a": np.inf, "b": np.inf}
    fine = identifiability(np.array([[1.0, 0.5], [0.0, 2.0]]), ["a", "b"])
    assert all(np.isfinite(v) for v in fine["standard_error"].values())
