"""Firmware core (firmware/core, C99): built here with the system C compiler and loaded with ctypes.

The C CPG against the simulator's float32 CPG over 60 s of the cpg-transitions sequence, the
exported header against the gait it was exported from, the servo pulse limits for any input,
and the export command's errors. Without any C compiler the tests that need one are skipped
with that reason (CI has one: see docs/firmware.md)."""

import ctypes
import math
import os
import shutil
import subprocess
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin import scenarios
from zspuffin.app import cli
from zspuffin.app.firmware import HEADER_NAME, c_float, export_firmware, render_header, spec_from_scenario
from zspuffin.vehicle.loader import VehicleFileError
from zspuffin.control.gaits import CPGController, config_from_dict, cpg_inputs, load_cpg_config, run_cpg

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "firmware" / "core"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-ffp-contract=off"]
CFG = load_cpg_config()
C100 = CPGController(CFG.period_s)
F3, F33 = ctypes.c_float * 3, (ctypes.c_float * 3) * 3


def compiler():
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    pytest.skip("no C compiler (cc, gcc, clang or $CC) on PATH: the firmware core cannot be built")


def build(out: Path, sources, *extra) -> Path:
    cmd = [compiler(), *CFLAGS, f"-I{CORE}", *extra, *map(str, sources), "-lm", "-o", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stderr}"
    return out


class Gait(ctypes.Structure):
    _fields_ = [("omega", F3), ("amplitude", F3), ("offset", F3), ("bias", F33)]


class Gains(ctypes.Structure):
    _fields_ = [("coupling", F33), ("a_r", ctypes.c_float), ("a_x", ctypes.c_float), ("a_c", ctypes.c_float)]


class State(ctypes.Structure):
    _fields_ = [(n, F3) for n in ("phase", "carry", "r", "rd", "x", "xd", "omega")] + [("bias", F33)]


class Servo(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("neutral_us", "direction", "us_per_rad", "min_us", "max_us")]


class ServoState(ctypes.Structure):
    _fields_ = [("last_us", ctypes.c_float)]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    path = build(tmp_path_factory.mktemp("fw") / "libzsp_core.so", sorted(CORE.glob("*.c")), "-shared", "-fPIC")
    so = ctypes.CDLL(str(path))
    so.zsp_servo_pulse_us.restype = ctypes.c_float
    so.zsp_servo_pulse_us.argtypes = [ctypes.POINTER(ServoState), ctypes.POINTER(Servo), ctypes.c_float]
    so.zsp_cpg_step.argtypes = [ctypes.POINTER(State), ctypes.POINTER(Gains), ctypes.POINTER(Gait), ctypes.c_float]
    so.zsp_rx_gait.argtypes = [ctypes.c_float, ctypes.c_int, ctypes.c_int]
    so.zsp_servo_duty.restype = ctypes.c_uint32
    so.zsp_servo_duty.argtypes = [ctypes.c_float, ctypes.c_float, ctypes.c_uint]
    return so


def c_gait(g) -> Gait:
    f = lambda a: np.asarray(a, np.float32).tolist()
    return Gait(F3(*f(g.omega_rad_s)), F3(*f(g.amplitude_rad)), F3(*f(g.offset_rad)),
                F33(*[F3(*row) for row in f(g.bias_rad)]))


def c_gains(cfg) -> Gains:
    w = np.asarray(cfg.coupling_rad_s, np.float32).tolist()
    return Gains(F33(*[F3(*row) for row in w]), cfg.a_r, cfg.a_x, cfg.a_c)


def transitions_60s():
    """The cpg-transitions sequence repeated to fill 60 s (five 12 s rounds)."""
    return [(12.0 * k + t, g) for k in range(5) for t, g in scenarios.CPG_TRANSITIONS]


def test_c_core_agrees_with_the_simulator_float32_cpg_over_60_s_of_cpg_transitions(lib):
    sw, n = transitions_60s(), 6000
    _, _, theta_py, _ = run_cpg(C100, cpg_inputs(CFG, sw, jnp.float32), n)
    gaits = [c_gait(CFG.gait(g)) for _, g in sw]
    starts = np.array([t for t, _ in sw])
    gains, state, dt = c_gains(CFG), State(), ctypes.c_float(CFG.period_s)
    lib.zsp_cpg_init(ctypes.byref(state), ctypes.byref(gaits[0]))
    theta_c, out = np.empty((n + 1, 3), np.float32), F3()
    for k in range(n + 1):
        lib.zsp_cpg_output(ctypes.byref(state), ctypes.byref(gains), out, None)
        theta_c[k] = out[:]
        g = gaits[int(np.sum(starts <= (k + 0.5) * CFG.period_s)) - 1]  # switch times are on the 10 ms grid
        lib.zsp_cpg_step(ctypes.byref(state), ctypes.byref(gains), ctypes.byref(g), dt)
    diff = np.abs(theta_c.astype(np.float64) - np.asarray(theta_py, np.float64)).max()
    print(f"max |theta_C - theta_sim_float32| over 60 s: {diff:.3g} rad")
    assert diff < 1e-5  # measured 3.2e-6 (gcc 12, glibc sinf/cosf against XLA's)
    assert np.ptp(theta_c[:, 0]) > 2.0  # it did flap and switch (sanity)


def replay(tmp_path, header_dir: Path, steps: int) -> np.ndarray:
    exe = build(tmp_path / "zsp_replay", [ROOT / "firmware" / "host" / "zsp_replay.c", *sorted(CORE.glob("*.c"))],
                f"-I{header_dir}")
    out = subprocess.run([str(exe), str(steps)], capture_output=True, text=True, check=True).stdout.split("\n")
    return np.array([[float(int(w[0]))] + [float.fromhex(x) for x in w[1:]] for w in map(str.split, out) if w])


@pytest.mark.parametrize("request_", [{"gaits": ["pitch"]}, {"scenario": "cpg-transitions"}], ids=["gait", "scenario"])
def test_exported_header_compiles_and_reproduces_the_gait_it_came_from(lib, tmp_path, request_):
    header = export_firmware(tmp_path / "hdr", **request_)
    if "scenario" in request_:
        steps, switches = 1200, list(scenarios.CPG_TRANSITIONS)
    else:
        steps, switches = 300, [(0.0, "pitch")]
    rows = replay(tmp_path, header.parent, steps)
    _, _, theta, _ = run_cpg(C100, cpg_inputs(CFG, switches, jnp.float32), steps - 1)
    assert np.abs(rows[:, 1:4] - np.asarray(theta, np.float64)).max() < 1e-5
    # the servo pulses are the documented mapping of neutral + theta
    s = CFG.servos
    want = np.clip(s.neutral_us + s.direction * s.us_per_rad * (CFG.neutral_rad + rows[:, 1:4]), s.min_us, s.max_us)
    np.testing.assert_allclose(rows[:, 4:], want, atol=2e-3)
    if "scenario" in request_:  # the gait indices follow the scenario's schedule
        names = spec_from_scenario("cpg-transitions").names
        t = np.arange(steps) * CFG.period_s
        expect = [names.index(g) for g in (dict(switches)[max(s for s, _ in switches if s <= tk + 5e-3)] for tk in t)]
        np.testing.assert_array_equal(rows[:, 0], expect)


def test_the_esp32_application_header_is_the_export_of_the_controller_file():
    committed = (ROOT / "firmware" / "esp32" / "main" / HEADER_NAME).read_text()
    from zspuffin.app.firmware import spec_from_gaits
    assert committed == render_header(spec_from_gaits(CFG), "zspuffin export-firmware"), \
        "regenerate it: zspuffin export-firmware --out firmware/esp32/main"


def test_c_float_literals_read_back_as_the_float32_value():
    for v in (0.01, math.pi, -math.pi / 4, 424.4, 1e-7, 0.0, 2387.0, 1 / 3):
        lit = c_float(v)
        assert lit.endswith("f") and np.float32(float(lit[:-1])) == np.float32(v), lit


def servo(k):
    s = CFG.servos
    return Servo(s.neutral_us[k], s.direction[k], s.us_per_rad[k], s.min_us[k], s.max_us[k])


def test_servo_pulses_stay_within_limits_for_any_input_nan_holds_and_range_clamps(lib):
    for k in range(3):
        cfg, st = servo(k), ServoState()
        lib.zsp_servo_init(ctypes.byref(st), ctypes.byref(cfg))
        pulse = lambda a: lib.zsp_servo_pulse_us(ctypes.byref(st), ctypes.byref(cfg), a)
        assert pulse(math.nan) == cfg.neutral_us  # NaN before any valid angle: neutral
        rng = np.random.default_rng(k)
        specials = [math.inf, -math.inf, math.nan, 3.4e38, -3.4e38, 1e-45, -0.0, 10.0, -10.0, 2.09, -2.09]
        bits = rng.integers(0, 2**32, 500, dtype=np.uint64).astype(np.uint32).view(np.float32)  # any float32
        angles = np.concatenate([rng.normal(0, 3, 2000).astype(np.float32), rng.uniform(-1e30, 1e30, 200).astype(np.float32),
                                 np.array(specials, np.float32), bits])
        last = cfg.neutral_us
        for a in angles:
            p = pulse(float(a))
            assert cfg.min_us <= p <= cfg.max_us, (a, p)
            if np.isnan(a):
                assert p == last  # hold
            else:
                raw = np.float64(cfg.neutral_us) + cfg.direction * cfg.us_per_rad * np.float64(a)
                assert abs(p - min(max(raw, cfg.min_us), cfg.max_us)) <= 1e-3 * max(1.0, abs(p)), (a, p)
            last = p
        last = pulse(math.inf)
        assert last == (cfg.max_us if cfg.direction > 0 else cfg.min_us)  # clamp, by mounting direction
        assert pulse(math.nan) == last
    # LEDC duty counts of the limits at 50 Hz, 14 bits, and a NaN pulse is 0
    assert lib.zsp_servo_duty(1500.0, 20000.0, 14) == round(1500 / 20000 * 2**14)
    assert lib.zsp_servo_duty(math.nan, 20000.0, 14) == 0
    assert lib.zsp_servo_duty(1e9, 20000.0, 14) == 2**14 - 1


def test_receiver_channel_selects_gaits_by_band_with_hysteresis_and_holds_without_signal(lib):
    n = 6  # bands of 166.7 us from 1000 us
    assert [lib.zsp_rx_gait(p, n, 0) for p in (1000.0, 1250.0, 1580.0, 1990.0, 2050.0)] == [0, 1, 3, 5, 5]
    assert lib.zsp_rx_gait(0.0, n, 4) == 4 and lib.zsp_rx_gait(math.nan, n, 4) == 4  # no signal: keep
    assert lib.zsp_rx_gait(1170.0, n, 0) == 0 and lib.zsp_rx_gait(1170.0, n, 1) == 1  # at an edge: keep
    assert lib.zsp_rx_gait(1200.0, n, 0) == 1


def test_ms5837_compensation_matches_the_datasheet_example_and_depth_is_hydrostatic(lib):
    prom = (ctypes.c_uint16 * 7)(0, 34982, 36352, 20328, 22354, 26646, 26146)
    p, t = ctypes.c_int32(), ctypes.c_int32()
    lib.zsp_ms5837_compensate(prom, ctypes.c_uint32(4958179), ctypes.c_uint32(6815414), ctypes.byref(p), ctypes.byref(t))
    assert p.value == 399980  # 3999.8 mbar, the MS5837-30BA datasheet's example
    assert abs(t.value - 1981) <= 1  # 19.81 degC there; C's division truncates -18.6 to -18
    lib.zsp_depth_m.restype = ctypes.c_float
    lib.zsp_depth_m.argtypes = [ctypes.c_float] * 3
    assert lib.zsp_depth_m(101325.0 + 9806.65, 101325.0, 1000.0) == pytest.approx(1.0, rel=1e-6)


def test_controller_file_firmware_section_is_checked():
    import tomllib
    raw = tomllib.loads(Path(CFG.file).read_text())
    raw["firmware"]["direction"]["value"] = [1.0, 0.5, 1.0]
    with pytest.raises(VehicleFileError, match="firmware.direction"):
        config_from_dict(raw)
    raw = tomllib.loads(Path(CFG.file).read_text())
    raw["firmware"]["min_pulse"]["value"] = [1600.0, 613.0, 613.0]
    with pytest.raises(VehicleFileError, match="min_pulse < neutral_pulse"):
        config_from_dict(raw)


@pytest.mark.parametrize("argv, message", [
    (["--gait", "backflip"], "gaits.backflip: no such gait"),
    (["--scenario", "nope"], "unknown scenario 'nope'"),
    (["--scenario", "drop"], "runs no CPG"),
])
def test_export_firmware_bad_input_is_one_message_and_exit_2(tmp_path, capsys, argv, message):
    assert cli.main(["export-firmware", *argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("zspuffin: error: ") and message in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as e:  # argparse: both sources at once
        cli.main(["export-firmware", "--scenario", "cpg-transitions", "--gait", "roll", "--out", str(tmp_path)])
    assert e.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_export_firmware_unwritable_out_is_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["export-firmware", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("zspuffin: error: cannot write the header") and len(err.strip().splitlines()) == 1
