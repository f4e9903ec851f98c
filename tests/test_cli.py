import json

import numpy as np
import pytest

from zspuffin.app import cli


def test_scenarios_are_listed_with_descriptions(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "drop" in out and "release-submerged" in out and "splashes down" in out and "cpg-transitions" in out


def test_help_everywhere(capsys):
    for argv in (["--help"], ["run", "--help"], ["scenarios", "--help"]):
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 0
    assert "--set" in capsys.readouterr().out


def test_run_writes_trajectory_summary_and_plots(tmp_path, capsys):
    out = tmp_path / "drop"
    code = cli.main(["run", "drop", "--duration", "2", "--out", str(out), "--json", str(tmp_path / "s.json"),
                     "--set", "env.rho_water=1025", "--quiet"])
    assert code == 0
    summ = json.loads((tmp_path / "s.json").read_text())
    assert summ == json.loads((out / "summary.json").read_text())
    assert summ["scenario"] == "drop" and summ["status"] == "ok"
    assert summ["sim_time_s"] == pytest.approx(2.0)
    fs = summ["final_state"]
    assert len(fs["position_m"]) == 3 and len(fs["euler_zxy_deg"]) == 3 and len(fs["velocity_b_mps"]) == 3
    assert {"submerged_volume_m3", "cb_above_cg_m", "settle_time_s"} <= set(summ["metrics"])
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["time_s", "x_m", "y_m", "z_m"] and "theta_deg" in header
    data = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert data.shape[0] == 201
    np.testing.assert_allclose(data[-1, 1:4], fs["position_m"], rtol=1e-8)
    for png in ("position.png", "attitude.png", "velocity.png"):
        assert (out / png).stat().st_size > 1000


@pytest.mark.parametrize("argv,needle", [
    (["run", "nosuch"], "unknown scenario 'nosuch'"),
    (["run", "drop", "--set", "mass.battery.mass"], "expected path.to.param=value"),
    (["run", "drop", "--set", "mass..mass=1"], "malformed path"),
    (["run", "drop", "--set", "mass.batery.mass=0.2"], "no such parameter"),
    (["run", "drop", "--set", "mass.battery.mass=-0.2"], "must be >"),
    (["run", "drop", "--set", "mass.battery.mass=heavy"], "expected a number"),
    (["run", "drop", "--set", "env.rho_water=-1"], "must be > 0"),
    (["run", "drop", "--set", "env.nosuch=1"], "unknown environment setting"),
    (["run", "drop", "--set", "sim.sim_dt=0.003"], "whole multiple"),
    (["run", "drop", "--set", "env.waves.hs=0.2"], "not used by env.waves.kind='flat'"),
    (["run", "drop", "--duration", "-1"], "--duration"),
    (["run", "cpg-transitions", "--set", "sim.ctrl_dt=0.02"], "ctrl_dt must be 0.01 s"),
    (["run", "drop", "--duration", "1e-12"], "shorter than one control step"),
    (["run", "drop", "--duration", "1e300"], "at most 10000000 in one run"),
    (["run", "blueprint", "--set", "aero.cd0=50"], "scenario 'blueprint' cannot be set up for this vehicle: no level-flight trim"),
    (["run", "drop", "--set", "sim.sim_dt=1e-300"], "physics steps per control step, at most 100000"),
    (["run", "drop", "--set", "env.waves.kind=jonswap", "--set", "env.waves.seed=99999999999999999999"],
     "must be between -2**31 and 2**32 - 1"),
    (["run", "drop", "--set", "env.bounds_z=[2, 5]"], "scenario 'drop' starts outside env.bounds_xy / env.bounds_z"),
    (["run", "drop", "--set", "nosuch=1"], "nosuch (override): no such parameter"),
    (["run", "drop", "--set", "wing_aero.vortex_core=1e-300"], "wing_aero.vortex_core: 1e-300 m makes the lifting line"),
    (["run", "drop", "--set", "wings.W1.strips=100000"], "wings.W1.strips: must be <= 500"),
])
def test_bad_input_gives_one_clear_message_and_exit_2(argv, needle, tmp_path, capsys):
    code = cli.main(argv + ["--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err and "Traceback" not in err


def _one_rotor_vehicle(tmp_path):
    from zspuffin.vehicle.loader import default_vehicle_path

    lines, out, skip = default_vehicle_path().read_text().splitlines(), [], False
    for ln in lines:  # drop the [rotors.R2] section
        if ln.startswith("["):
            skip = ln.strip() == "[rotors.R2]"
        if not skip:
            out.append(ln)
    path = tmp_path / "one_rotor.toml"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.parametrize("scenario", ["vectored-propulsion", "water-exit"])
def test_a_scenario_the_vehicle_cannot_fly_is_a_clear_error(scenario, tmp_path, capsys):
    code = cli.main(["run", scenario, "--vehicle", str(_one_rotor_vehicle(tmp_path)), "--out", str(tmp_path / "o"),
                     "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert f"scenario {scenario!r} cannot be set up for this vehicle" in err and "needs exactly two rotors; the vehicle has 1" in err


def test_unusable_output_folder_and_unreadable_vehicle_stop_before_the_run(tmp_path, capsys):
    afile = tmp_path / "a_file"
    afile.write_text("x")
    assert cli.main(["run", "drop", "--out", str(afile), "--quiet"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert cli.main(["run", "drop", "--out", str(tmp_path / "o"), "--json", str(tmp_path), "--quiet"]) == 2
    assert f"--json {tmp_path}: is a folder" in capsys.readouterr().err and not (tmp_path / "o").exists()
    binary = tmp_path / "v.toml"
    binary.write_bytes(b"\x80\x81 not text")
    for argv in (["run", "drop", "--vehicle", str(binary), "--out", str(tmp_path / "o")],
                 ["rotors", "--vehicle", str(binary)]):
        assert cli.main(argv + (["--quiet"] if argv[0] == "run" else [])) == 2
        err = capsys.readouterr().err
        assert f"{binary}: (file): not a UTF-8 text file" in err and "Traceback" not in err
    assert cli.main(["rotors", "--json", str(tmp_path)]) == 2  # a folder
    assert "cannot write" in capsys.readouterr().err


def test_failing_metrics_keep_the_trajectory(tmp_path, capsys, monkeypatch):
    import dataclasses

    from zspuffin import scenarios

    def broken(*args):
        raise ZeroDivisionError("made to fail")

    monkeypatch.setitem(scenarios.SCENARIOS, "drop", dataclasses.replace(scenarios.SCENARIOS["drop"], metrics=broken))
    code = cli.main(["run", "drop", "--duration", "0.2", "--out", str(tmp_path), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 3 and "the metrics of 'drop' failed: ZeroDivisionError: made to fail" in err
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert summ["metrics"] == {} and "made to fail" in summ["error"]
    assert np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1).shape[0] == 21


def test_python_dash_m_runs_the_command_line():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "zspuffin", "scenarios"], capture_output=True, text=True)
    assert done.returncode == 0 and "vectored-propulsion" in done.stdout


def test_non_finite_run_is_reported_and_its_trajectory_kept(tmp_path, capsys):
    code = cli.main(["run", "drop", "--duration", "1", "--set", "env.gravity=1e5", "--out", str(tmp_path), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 3
    assert "non-finite state" in err
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert summ["status"] == "non-finite state" and summ["fail_time_s"] is not None
    data = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1, ndmin=2)
    assert data.shape[0] >= 1 and np.all(np.isfinite(data))


def test_waves_and_current_are_accepted(tmp_path):
    code = cli.main(["run", "drop", "--duration", "1", "--out", str(tmp_path), "--quiet", "--no-plots",
                     "--set", "env.waves.kind=jonswap", "--set", "env.waves.hs=0.1", "--set", "env.waves.tp=1.5",
                     "--set", "env.waves.seed=4", "--set", "env.current_e=[0.2, 0, 0]"])
    assert code == 0


def test_unwritable_output_folder_is_a_clear_error(tmp_path, capsys):
    """Found before the run (which may be long), not after it."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = cli.main(["run", "drop", "--duration", "0.1", "--out", str(blocker / "sub"), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2 and f"--out {blocker / 'sub'}: {blocker} is not a folder" in err and "Traceback" not in err


def test_cpg_transitions_writes_the_oscillator_outputs_plot_and_continuity_metrics(tmp_path):
    out = tmp_path / "cpg"
    assert cli.main(["run", "cpg-transitions", "--duration", "2.5", "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "summary.json").read_text())["metrics"]
    assert 0 < m["max_theta_jump_rad"] <= m["theta_jump_bound_rad"]
    assert 0 < m["max_theta_rate_jump_rad_s"] <= m["theta_rate_jump_bound_rad_s"]
    assert m["switch_times_s"] == [2.0] and m["switches"] == ["forward -> forward-antiphase"]
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    col = lambda name: data[:, header.index(name)]
    dt = 0.01
    for i in (1, 2, 3):
        theta, rate = col(f"cpg_theta_{i}_rad"), col(f"cpg_theta_dot_{i}_radps")
        np.testing.assert_allclose(col(f"wing_angle_{i}_rad"), theta, atol=1e-9)  # neutral angle 0
        # the rate column is the derivative of theta: central differences err by dt^2 |theta'''| / 6
        # (about r phi'^3 dt^2 / 6 = 0.13 rad/s with phi' up to 25 rad/s while the phases shift), and by
        # dt |jump of theta''| / 4 at the switch (row 200), where theta'' jumps but theta' does not;
        # a rate column one row off would err by theta'' dt, about 1 rad/s
        err = np.abs((theta[2:] - theta[:-2]) / (2 * dt) - rate[1:-1])
        assert np.delete(err, 199).max() < 0.2 and err[199] < 0.5
    assert (out / "cpg_theta.png").stat().st_size > 1000 and (out / "cpg_theta_dot.png").stat().st_size > 1000
