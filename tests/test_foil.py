"""zspuffin foil: one wing towed alone, through the vehicle's own section and servo models."""

import json

import pytest

from zspuffin.app.cli import main


def run(tmp_path, *args):
    out = tmp_path / "foil.json"
    code = main(["foil", *args, "--json", str(out)])
    return code, (json.loads(out.read_text()) if out.exists() else None)


def test_held_thin_wing_has_its_centre_of_pressure_at_the_quarter_chord_in_water(tmp_path, capsys):
    code, res = run(tmp_path, "W1", "--speed", "1.0", "--alpha", "3", "--set", "wing_aero.polar=thin-airfoil")
    assert code == 0
    assert res["center_of_pressure_chord"] == pytest.approx(0.25, abs=0.01)
    assert res["lift_n"] > 0 and res["thrust_n"] < 0  # lifts up and drags back at a positive incidence
    assert res["hinge_moment_n_m"] == pytest.approx(-res["moment_n_m"])
    assert "center_of_pressure_chord" in capsys.readouterr().out


def test_pitching_wing_thrusts_and_its_stroke_follows_the_servo_model(tmp_path):
    # the paper's flapping stroke: 2 pi f = 15 rad/s, 0.5 rad
    stroke = ["W1", "--speed", "0.3", "--frequency", "2.387", "--amplitude", "0.5"]
    code, res = run(tmp_path, *stroke)
    assert code == 0 and res["servo_model"] == "dynamic"
    assert res["thrust_n"]["mean"] > 0  # a flapping foil makes thrust
    # the thrust pulses at twice the stroke's frequency, the lift at the stroke's own
    assert res["thrust_n"]["harmonics"][1] > 10 * res["thrust_n"]["harmonics"][0]
    assert res["lift_n"]["harmonics"][0] > 10 * res["lift_n"]["harmonics"][1]
    code, ideal = run(tmp_path, *stroke, "--set", "servos.model=ideal")
    assert code == 0 and ideal["servo_model"] == "ideal"
    assert ideal["achieved_stroke_rad"] == pytest.approx(0.5, abs=0.005)  # (commands sampled at 100 Hz)
    # the dynamic servo, loaded by the water's hinge moment, does not follow the command exactly
    assert abs(res["achieved_stroke_rad"] - ideal["achieved_stroke_rad"]) > 0.005


@pytest.mark.parametrize("args,needle", [(["W9"], "unknown wing"), (["W1", "--speed", "-1"], "--speed"),
                                         (["W1", "--set", "wings.nope=1"], "nope"),
                                         (["W1", "--frequency", "60", "--amplitude", "0.3"], "would be aliased")])
def test_bad_input_is_one_clear_message_and_exit_2(tmp_path, capsys, args, needle):
    code, _ = run(tmp_path, *args)
    assert code == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("error") == 1
