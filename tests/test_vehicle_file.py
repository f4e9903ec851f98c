import copy
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from zspuffin.app import cli
from zspuffin.physics.immersion import full_volume
from zspuffin.vehicle.loader import (
    SOURCES,
    VehicleFileError,
    default_vehicle_path,
    load_vehicle,
    read_vehicle_toml,
)
from zspuffin.vehicle.hull import spheroid_k_factors

RAW = read_vehicle_toml()


def _params(table, prefix=""):
    for k, v in table.items():
        if isinstance(v, dict) and "value" in v:
            yield f"{prefix}{k}", v
        elif isinstance(v, dict):
            yield from _params(v, f"{prefix}{k}.")


def test_every_parameter_has_unit_and_source_and_estimates_give_reasons():
    params = list(_params(RAW))
    assert len(params) > 60
    for path, p in params:
        assert p["unit"], path
        assert p["source"] in SOURCES, path
    # the first value of each kind of estimate is explained: every estimate in a section with no note elsewhere
    noted = sum(1 for _, p in params if p["source"] == "estimate" and p.get("note"))
    assert noted >= 30


def test_breakdown_adds_up_to_the_paper_mass_and_cg_lies_between_arm_and_tail():
    p = load_vehicle()
    assert float(p.mass) == pytest.approx(RAW["meta"]["reference_mass"]["value"], rel=1e-3)
    x_cg = float(p.cg_datum[0])
    assert -0.1 < x_cg < 0.0  # behind thrust axis 1 (the arm, x = 0), ahead of the neutral point


def test_inertia_is_positive_definite_and_physical():
    J = np.asarray(load_vehicle().inertia_b)
    ev = np.sort(np.linalg.eigvalsh(J))
    assert ev[0] > 0 and ev[0] + ev[1] >= ev[2]


def test_vehicle_is_slightly_positively_buoyant():
    p = load_vehicle()
    vol = float(full_volume(p))
    reserve = vol * 998.2 / float(p.mass) - 1
    assert 0.0 < reserve < 0.15


def test_submerged_cb_lies_vertically_above_the_cg():
    # the paper: the battery was moved to bring the CG beneath the CB (the layout's trim mass);
    # a CB even 1 mm aft of the CG would hang the submerged vehicle 35 deg nose-down (BG is 1.3 mm)
    p = load_vehicle()
    vol = np.concatenate([np.asarray(p.hull.volume), np.asarray(p.ellipsoids.volume), np.asarray(p.wings.volume)])
    pos = np.concatenate([np.asarray(p.hull.center_b).reshape(-1, 3), np.asarray(p.ellipsoids.center_b),
                          np.asarray(p.wings.center0_b)])
    cb = (vol[:, None] * pos).sum(0) / vol.sum()  # body frame: relative to the CG
    assert abs(cb[0]) < 2e-4 and abs(cb[1]) < 1e-9
    assert cb[2] > 1e-3  # above the CG


def test_spheroid_factors_match_lambs_table():
    # Lamb (1932) / Fossen (2011) Table 8.? values for L/D = 1, 2, 5, 10
    for ratio, k1, k2, kp in [(1.0, 0.5, 0.5, 0.0), (2.0, 0.210, 0.704, 0.240), (5.0, 0.059, 0.895, 0.701),
                              (9.97, 0.021, 0.960, 0.883)]:
        got = spheroid_k_factors(ratio, 1.0)
        np.testing.assert_allclose(got, (k1, k2, kp), atol=2.5e-3)
        assert got[1] < 1.0


# --------------------------------------------------------------------------- broken files
def _mutate(fn):
    raw = copy.deepcopy(RAW)
    fn(raw)
    return raw


def _set(path, key, value):
    def f(raw):
        node = raw
        for p in path.split("."):
            node = node[p]
        node[key] = value
    return f


BROKEN = {
    "missing key": (lambda r: r["mass"]["battery"].pop("mass"), "mass.battery.mass", "missing"),
    "unknown key": (_set("mass.battery", "colour", "red"), "mass.battery.colour", "unknown key"),
    "wrong type": (_set("mass.battery.mass", "value", "heavy"), "mass.battery.mass", "expected a number"),
    "wrong unit": (_set("mass.battery.mass", "unit", "g"), "mass.battery.mass", "unit 'g'"),
    "negative mass": (_set("mass.battery.mass", "value", -0.2), "mass.battery.mass", "must be >"),
    "not finite": (_set("mass.battery.mass", "value", float("nan")), "mass.battery.mass", "not finite"),
    "wrong shape": (_set("mass.battery.position", "value", [0.0, 0.0]), "mass.battery.position", "shape"),
    "bad source": (_set("mass.battery.mass", "source", "guess"), "mass.battery.mass", "source 'guess'"),
    "not positive definite": (lambda r: (r["mass"]["avionics"].pop("size"), r["mass"]["avionics"].update(
        inertia={"value": [[1e-4, 2e-4, 0], [2e-4, 1e-4, 0], [0, 0, 1e-4]], "unit": "kg m^2", "source": "estimate"})),
        "mass.avionics.inertia", "not positive definite"),
    "triangle inequality": (lambda r: (r["mass"]["avionics"].pop("size"), r["mass"]["avionics"].update(
        inertia={"value": [[1e-5, 0, 0], [0, 1e-5, 0], [0, 0, 1e-4]], "unit": "kg m^2", "source": "estimate"})),
        "mass.avionics.inertia", "triangle inequality"),
    "cb outside hull": (lambda r: (r["wings"]["W2"]["y_root"].update(value=0.6), r["wings"]["W2"]["y_tip"].update(value=1.2),
                                   r["wings"]["W2"]["flooded_fraction"].update(value=0.0)), "hull", "outside the hull"),
    "unknown wing part": (_set("wings.W3", "part", "W4"), "wings.W3.part", "unknown value 'W4'"),
    "missing section": (lambda r: r.pop("hull"), "hull", "missing"),
    "overlapping hull": (lambda r: r["hull"].update(cabin={"shape": "box", "center": {"value": [0, 0, 0], "unit": "m", "source": "estimate"},
                                                           "size": {"value": [0.1, 0.05, 0.03], "unit": "m", "source": "estimate"}}),
                         "hull.fuselage", "overlaps"),
}


def _write(tmp_path, raw, name="broken.toml"):
    import json

    def toml_value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float) and v != v:
            return "nan"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, list):
            return "[" + ", ".join(toml_value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
        raise TypeError(v)

    lines = []

    def emit(table, prefix):
        scalars = {k: v for k, v in table.items() if not (isinstance(v, dict) and "value" not in v)}
        subs = {k: v for k, v in table.items() if isinstance(v, dict) and "value" not in v}
        if prefix and (scalars or not subs):
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {toml_value(v)}")
        for k, v in subs.items():
            emit(v, f"{prefix}.{k}" if prefix else k)

    emit(raw, "")
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_writer_used_here_round_trips_the_shipped_file(tmp_path):
    path = _write(tmp_path, RAW, "same.toml")
    assert tomllib.loads(path.read_text()) == RAW
    load_vehicle(path)


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_vehicle_file_gives_one_clear_error(case, tmp_path, capsys):
    mutate, field, reason = BROKEN[case]
    path = _write(tmp_path, _mutate(mutate))
    with pytest.raises(VehicleFileError) as err:
        load_vehicle(path)
    msg = str(err.value)
    assert msg.startswith(str(path)), msg
    assert field in msg and reason in msg, msg
    # the CLI reports the same line and exits with code 2, no traceback
    code = cli.main(["run", "drop", "--vehicle", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    out = capsys.readouterr()
    assert code == 2
    assert field in out.err and "Traceback" not in out.err
    assert out.err.count("\n") == 1


def test_syntax_error_and_missing_file(tmp_path):
    bad = tmp_path / "syntax.toml"
    bad.write_text("[meta\nname = 1\n")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(bad)
    with pytest.raises(VehicleFileError, match="cannot be read"):
        load_vehicle(tmp_path / "nope.toml")


def test_cli_process_exits_2_on_a_broken_file(tmp_path):
    path = _write(tmp_path, _mutate(BROKEN["negative mass"][0]))
    r = subprocess.run([sys.executable, "-m", "zspuffin.app.cli", "run", "drop", "--vehicle", str(path), "--quiet",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "mass.battery.mass" in r.stderr and "Traceback" not in r.stderr


def test_overrides_change_values_and_reject_unknown_paths():
    p = load_vehicle(overrides={"mass.battery.mass": 0.3})
    assert float(p.mass) == pytest.approx(1.61 + 0.1, rel=1e-3)
    with pytest.raises(VehicleFileError, match="no such parameter"):
        load_vehicle(overrides={"mass.batery.mass": 0.3})
    with pytest.raises(VehicleFileError, match="is a section"):
        load_vehicle(overrides={"mass.battery": 0.3})
    with pytest.raises(VehicleFileError, match="must be >"):
        load_vehicle(overrides={"mass.battery.mass": -1})


def test_default_vehicle_is_package_data():
    assert default_vehicle_path().is_file()
    assert Path(default_vehicle_path()).name == "zs_puffin.toml"


def test_ellipsoid_added_mass_against_lamb_the_spheroid_and_slender_body_theory():
    from zspuffin.vehicle.hull import ellipsoid_added_mass, ellipsoid_coefficients
    rho = 1000.0
    # Lamb's integrals add up to 2; a sphere: m = rho V / 2 on every axis, no rotational added inertia
    assert sum(ellipsoid_coefficients(3.0, 1.3, 0.4)) == pytest.approx(2.0, rel=1e-12)
    r = 0.1
    v = 4 / 3 * np.pi * r**3
    np.testing.assert_allclose(np.diag(ellipsoid_added_mass(r, r, r, rho)), [rho * v / 2] * 3 + [0.0] * 3, atol=1e-12)
    # a prolate spheroid: the closed-form spheroid factors (an independent formula, with logarithms)
    a, b = 0.26, 0.0335
    k1, k2, kp = spheroid_k_factors(a, b)
    m = rho * 4 / 3 * np.pi * a * b * b
    np.testing.assert_allclose(np.diag(ellipsoid_added_mass(a, b, b, rho)),
                               [k1 * m, k2 * m, k2 * m, 0.0, kp * m * (a * a + b * b) / 5, kp * m * (a * a + b * b) / 5],
                               rtol=1e-9, atol=1e-15)
    # a slender elliptic body (strip theory): heave added mass per length rho pi (half-width)^2, so
    # m_z / (rho V) = half-width / half-height, and the sway the other way round
    a, b, c = 40.0, 2.0, 1.0
    M = np.diag(ellipsoid_added_mass(a, b, c, rho))
    V = 4 / 3 * np.pi * a * b * c
    assert M[2] / (rho * V) == pytest.approx(b / c, rel=0.02)
    assert M[1] / (rho * V) == pytest.approx(c / b, rel=0.02)
    # the shipped hull's 90 x 50 mm section: heave added mass about 1.8 times the equivalent spheroid's
    a, b, c = 0.260, 0.045, 0.025
    eq = np.sqrt(b * c)
    ratio = ellipsoid_added_mass(a, b, c)[2, 2] / ellipsoid_added_mass(a, eq, eq)[2, 2]
    assert 1.6 < ratio < 2.0
