"""Generated inputs (hypothesis): broken vehicle files, ``--set`` overrides and command lines give
one clear message and nothing else; the frame conversions hold as properties.

* vehicle files: the shipped file with up to three random edits (a value, a parameter's table,
  a key or a whole section replaced by numbers of any size, NaN, inf, strings, lists, tables, or
  deleted): it loads (every array finite) or raises a VehicleFileError whose one-line message
  names the file and a field; never another exception, never a warning;
* ``--set`` overrides of vehicle, environment and simulation settings with generated values:
  the vehicle and environment build, or ConfigError/VehicleFileError with one line;
* the command line with a certainly broken vehicle file (bytes that are not UTF-8, broken TOML, a
  duplicated key, a parameter that is not a finite number of the right shape, an unknown key,
  a wrong unit): exit 2, one line on stderr naming the problem, no traceback, no output folder;
* frames: quaternion -> rotation matrix -> quaternion, ZXY angles -> quaternion -> ZXY angles,
  orthonormal matrices, composition as matrix product.

* a command line with one option or value no command takes: exit 2, one line, no output.

Over 1,000 generated cases in all, none of them running a simulation (about 20 s).
"""

import contextlib
import copy
import io
import math
import warnings

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from zspuffin.app import cli
from zspuffin.app.runner import ENV_KEYS, SIM_KEYS, ConfigError, build_environment, split_overrides
from zspuffin.core import frames as F
from zspuffin.core.parameter_files import VehicleFileError
from zspuffin.vehicle.loader import default_vehicle_path, load_vehicle, read_vehicle_toml, vehicle_from_dict

BASE = read_vehicle_toml()
TEXT = default_vehicle_path().read_text()
# derandomized: the same cases on every run (CI reproducible); each test sets its number of cases
FUZZ = dict(deadline=None, database=None, suppress_health_check=list(HealthCheck), derandomize=True)


def _tables(d, pre=()):
    """Every key path of the raw vehicle file (sections, parameters and their fields)."""
    for k, v in d.items():
        yield pre + (k,)
        if isinstance(v, dict):
            yield from _tables(v, pre + (k,))


def _params(d, pre=""):
    """The dotted paths of every parameter ({value, unit, source}) of the file."""
    for k, v in d.items():
        if isinstance(v, dict):
            yield from ([pre + k] if "value" in v else _params(v, pre + k + "."))


KEY_PATHS = list(_tables(BASE))
PARAMS = list(_params(BASE))
ODD = st.sampled_from([0.0, -0.0, 5e-324, 1e-300, -1e-300, 1e300, -1e300, 1.7e308, math.nan, math.inf, -math.inf])
VALUES = st.one_of(ODD, st.floats(), st.integers(-10**30, 10**30), st.booleans(), st.text(max_size=8),
                   st.text(min_size=2000, max_size=2100), st.just([]), st.just({}), st.lists(st.floats(), max_size=4),
                   st.lists(st.lists(st.floats(-3, 3), max_size=4), max_size=4))


def _one_line_naming(err: Exception, file: str):
    text = str(err)
    assert "\n" not in text and text.startswith(f"{file}: ") and len(text.split(": ")) >= 3, text


def _edit(raw, path, how, value):
    node = raw
    for k in path[:-1]:
        node = node[k]
    key = path[-1]
    if how == "delete":
        del node[key]
    elif how == "value" and isinstance(node[key], dict) and "value" in node[key]:
        node[key]["value"] = value
    else:
        node[key] = value


@settings(max_examples=500, **FUZZ)
@given(st.lists(st.one_of(st.tuples(st.sampled_from([tuple(p.split(".")) for p in PARAMS]), st.just("value"),
                                    st.one_of(ODD, VALUES)),
                          st.tuples(st.sampled_from(KEY_PATHS), st.sampled_from(["replace", "delete"]), VALUES)),
                min_size=1, max_size=3))
# found by this test (2026-12-22): an overflow in the strips' added mass (chord^2), a total mass of inf
@example([(("wings", "W3", "chord"), "value", 1e300)])
@example([(("mass", "fuselage_shell", "mass"), "value", 1.7e308), (("mass", "motor_r1", "mass"), "value", 1.7e308)])
def test_an_edited_vehicle_file_loads_or_names_its_problem_in_one_line(edits):
    raw = copy.deepcopy(BASE)
    for path, how, value in edits:
        try:
            _edit(raw, path, how, value)
        except (KeyError, TypeError):  # (an earlier edit removed or replaced the table above)
            pass
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning is a failure
        try:
            p = vehicle_from_dict(raw, "fuzz.toml")
        except VehicleFileError as e:
            _one_line_naming(e, "fuzz.toml")
            return
    assert all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree.leaves(p) if np.asarray(a).dtype.kind == "f")


SETTINGS = st.one_of(st.sampled_from(PARAMS), st.sampled_from(["env." + k for k in ENV_KEYS]),
                     st.sampled_from(["sim." + k for k in SIM_KEYS]), st.text(max_size=12))
SET_VALUES = st.one_of(
    st.floats().map(repr), st.integers(-10**25, 10**25).map(str), st.text(max_size=16),
    st.sampled_from(["nan", "inf", "-inf", "1e999", "-0", "0x10", "1_000", "true", "[]", "[1, 2]", "[1, 2, 3]",
                     "[nan, 1, 2]", "[[1, 2], [3, 4]]", "{}", '"x"', "", "1e-320", "float32", "sensed", "jonswap", "dryden"]))


@settings(max_examples=300, **FUZZ)
@given(st.lists(st.tuples(SETTINGS, SET_VALUES), min_size=1, max_size=3))
def test_generated_overrides_build_or_name_their_problem_in_one_line(pairs):
    texts = [f"{path}={value}" for path, value in pairs]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            vehicle, env, _ = split_overrides(texts)
            load_vehicle(None, vehicle)
            build_environment(env)
        except (ConfigError, VehicleFileError) as e:
            assert "\n" not in str(e) and str(e), str(e)


def _param_line(name: str):
    """The index of the line that sets the parameter ``name`` (its last key) in the shipped file."""
    key = name.split(".")[-1]
    lines = TEXT.splitlines()
    return next(i for i, ln in enumerate(lines) if ln.startswith(f"{key} = {{") and "value" in ln)


def _broken(kind: str, choice: int, value: str) -> bytes:
    """The shipped file broken in one certain way (``choice`` picks where)."""
    lines = TEXT.splitlines()
    if kind == "not utf-8":
        i = choice % len(lines)
        return ("\n".join(lines[:i]) + "\n").encode() + b"\xff\xfe" + ("\n".join(lines[i:]) + "\n").encode()
    if kind == "syntax":  # a line that is no TOML, before one of the tables
        heads = [i for i, ln in enumerate(lines) if ln.startswith("[")]
        i = heads[choice % len(heads)]
        return ("\n".join(lines[:i] + ["= = [" + value] + lines[i:]) + "\n").encode()
    if kind == "duplicated key":
        i = _param_line(PARAMS[choice % len(PARAMS)])
        return ("\n".join(lines[:i + 1] + [lines[i]] + lines[i + 1:]) + "\n").encode()
    i = _param_line(PARAMS[choice % len(PARAMS)])
    head, _, rest = lines[i].partition("value = ")
    old, _, tail = rest.partition(", unit")
    new = {"not a number": f"value = {value}, unit" + tail, "unknown key": lines[i].replace("{", "{ colour = 1,", 1),
           "unit": lines[i].replace('unit = "', 'unit = "furlong ', 1)}[kind]
    lines[i] = head + new if kind == "not a number" else new
    return ("\n".join(lines) + "\n").encode()


NOT_NUMBERS = st.sampled_from(["nan", "inf", "-inf", '"heavy"', "true", "{}", "[[1.0], [2.0, 3.0]]",
                               '"' + "x" * 5000 + '"', "[nan, nan, nan]", "[1.0, inf]"])


@settings(max_examples=150, **FUZZ)
@pytest.mark.filterwarnings("error")
@given(st.sampled_from(["not utf-8", "syntax", "duplicated key", "not a number", "unknown key", "unit"]),
       st.integers(0, 10**6), NOT_NUMBERS)
def test_a_broken_vehicle_file_on_the_command_line_is_one_message_exit_2_and_no_output(tmp_path_factory, kind, choice,
                                                                                       value):
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "broken.toml"
    path.write_bytes(_broken(kind, choice, value))
    out = folder / "out"
    code, err = _cli(["run", "drop", "--vehicle", str(path), "--out", str(out), "--quiet"])
    assert code == 2, (kind, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("zspuffin: ") and str(path) in lines[0], err
    assert "Traceback" not in err and not out.exists()


def _cli(argv):
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as e:  # (argparse's way out)
            code = e.code
    return code, buf.getvalue()


COMMANDS = ["run", "rotors", "trim", "calibrate", "foil", "reproduce", "export-firmware", "scenarios"]
TOKENS = st.one_of(st.sampled_from(["--duration", "--set", "--vehicle", "--out", "--json", "--quiet", "--no-plots",
                                    "--speed", "--medium", "--alpha", "--scenario", "--gait", "drop", "W1", "water",
                                    "nan", "-1", "1e999", "0", "mass.battery.mass=-1", "env.nosuch=1"]),
                   st.text(max_size=10).filter(lambda t: not t.startswith("-h") and "--help" not in t))
# one token no command takes, or a value no option takes: the command line is certainly wrong
WRONG = st.one_of(st.text(min_size=1, max_size=8).map(lambda t: "--zz-" + t),
                  st.sampled_from(["--duration=abc", "--duration=", "--medium=mud", "--speed=fast", "--alpha=[]"]))


@settings(max_examples=150, **FUZZ)
@given(st.sampled_from(COMMANDS), st.lists(TOKENS, max_size=5), WRONG, st.integers(0, 6))
def test_a_wrong_command_line_is_one_line_and_exit_2(tmp_path_factory, command, tokens, wrong, at):
    out = tmp_path_factory.mktemp("argv") / "out"
    argv = [command] + tokens[:at] + [wrong] + tokens[at:]
    argv = [a.replace("out", str(out)) if a == "out" else a for a in argv] + ["--out", str(out)]
    code, err = _cli(argv)
    assert code == 2, (argv, err)
    # one line (a generated token may hold characters that str.splitlines splits at)
    assert err.count("\n") == 1 and err.startswith("zspuffin"), (argv, err)
    assert "Traceback" not in err and not out.exists()


# --------------------------------------------------------------------------- frames as properties
ANGLE = st.floats(-math.pi, math.pi)
QUAT = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 1e-3)
_R_from_quat, _quat_from_R = jax.jit(F.R_from_quat), jax.jit(F.quat_from_R)
_quat_from_euler, _euler_from_quat = jax.jit(F.quat_from_euler), jax.jit(F.euler_from_quat)


@settings(max_examples=100, **FUZZ)
@given(QUAT, QUAT)
def test_quaternions_give_rotation_matrices_that_compose_and_come_back(a, b):
    qa, qb = (np.asarray(q) / np.linalg.norm(q) for q in (a, b))
    Ra, Rb = np.asarray(_R_from_quat(qa)), np.asarray(_R_from_quat(qb))
    np.testing.assert_allclose(Ra @ Ra.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(Ra) == pytest.approx(1.0, abs=1e-13)
    back = np.asarray(_quat_from_R(Ra))
    assert abs(float(back @ qa)) == pytest.approx(1.0, abs=1e-13)  # the same rotation (q and -q are one)
    np.testing.assert_allclose(np.asarray(_R_from_quat(np.asarray(F.quat_mul(qa, qb)))), Ra @ Rb, atol=1e-13)


@settings(max_examples=100, **FUZZ)
@given(st.floats(-1.5, 1.5), ANGLE, ANGLE)
def test_zxy_angles_come_back_from_their_quaternion(phi, theta, psi):
    """Inside the ZXY angles' domain (roll |phi| < pi/2, away from its singularity)."""
    q = np.asarray(_quat_from_euler(phi, theta, psi))
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(np.asarray(_R_from_quat(q)), np.asarray(F.R_zxy(phi, theta, psi)), atol=1e-14)
    got = np.asarray(_euler_from_quat(q))
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(wrap(got - [phi, theta, psi]), 0.0, atol=1e-9)
