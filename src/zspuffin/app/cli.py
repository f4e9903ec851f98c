"""Command line: ``zspuffin run SCENARIO ...``, ``zspuffin scenarios``, ``zspuffin campaign``,
``zspuffin rotors``, ``zspuffin trim``, ``zspuffin calibrate``, ``zspuffin reproduce`` and
``zspuffin export-firmware``."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from .. import scenarios
from ..analysis.foil import foil
from ..analysis.trim import trim_sweep
from ..components.rotor import static_table
from ..config import configure
from ..environment import RHO_AIR, RHO_WATER_FRESH
from ..vehicle.loader import VehicleFileError, load_vehicle, parse_override
from .campaign import campaign_figure, run_campaign
from .calibrate import CalibrationError, calibrate, default_targets_path, load_targets, start_values
from .firmware import ExportError, export_firmware
from .output import write_outputs
from .reproduce import ReproduceError, print_table, print_timing, reproduce
from .runner import ConfigError, run_scenario, status_message

EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 3


def _write_json(path, obj) -> int:
    """Write obj as JSON to path: 0, or one clear message and EXIT_BAD_INPUT."""
    try:
        Path(path).write_text(json.dumps(obj, indent=2) + "\n")
    except OSError as e:
        print(f"zspuffin: error: cannot write {path}: {e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


def _vehicle_options(p, set_help: str | None, vehicle_help: str = "vehicle TOML file (default: the built-in ZS-Puffin)"):
    """The --vehicle FILE and (if set_help) --set PATH=VALUE options shared by the subcommands."""
    p.add_argument("--vehicle", default=None, metavar="FILE", help=vehicle_help)
    if set_help is not None:
        p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", dest="overrides", help=set_help)


class _Parser(argparse.ArgumentParser):
    """argparse, with a wrong command line as one line (the problem and where the help is) and exit 2;
    its subcommands' parsers are of this class too."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser():
    ap = _Parser(prog="zspuffin", description="Simulator of the ZS-Puffin aerial-aquatic vehicle.")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and write its outputs",
                         description="Run a named scenario; writes trajectory.csv, summary.json and PNG plots to --out.")
    run.add_argument("scenario", help="scenario name (see `zspuffin scenarios`)")
    run.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds, rounded up to whole control steps (default: the scenario's)")
    _vehicle_options(run, "override a parameter: a vehicle-file path (mass.battery.mass=0.25), env.* (env.rho_water=1025, "
                          "env.waves.kind=jonswap, env.waves.hs=0.2) or sim.* (sim.sim_dt=0.0005); repeatable")
    run.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    run.add_argument("--json", default=None, metavar="FILE", help="also write the JSON summary to FILE")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary on stdout")
    sub.add_parser("scenarios", help="list the scenarios", description="List the named scenarios with a one-line description.")
    cp = sub.add_parser("campaign", help="a scenario on the sensed state over many sensor seeds: its success rate",
                        description="Run a scenario on the sensed state (sim.state=sensed) once per sensor seed, in "
                                    "steady wind and JONSWAP waves if asked (each seed its own sea), and report the "
                                    "success rate, each failure's phase and cause and the spread of the phase times.")
    cp.add_argument("scenario", help="scenario name (see `zspuffin scenarios`)")
    cp.add_argument("--seeds", type=int, required=True, metavar="N", help="number of seeds")
    cp.add_argument("--first-seed", type=int, default=0, metavar="K", help="the first seed (default 0)")
    cp.add_argument("--wind", type=float, default=0.0, metavar="M/S", help="steady wind speed (default 0)")
    cp.add_argument("--wind-direction", type=_direction, default=0.0, metavar="DEG",
                    help="direction the wind blows towards, from +x (the flight direction) towards +y (default 0: a "
                         "tail wind), or 'random': each seed its own")
    cp.add_argument("--turbulence", action="store_true",
                    help="Dryden gusts in the mean wind (MIL-F-8785C low-altitude, intensity from --wind), each seed its own")
    cp.add_argument("--waves", type=float, default=0.0, metavar="HS", help="JONSWAP significant wave height, m (default 0: flat)")
    cp.add_argument("--waves-tp", type=float, default=2.0, metavar="S", help="JONSWAP peak period (default 2 s)")
    _vehicle_options(cp, "override a parameter, as for `zspuffin run`; repeatable")
    cp.add_argument("--json", default=None, metavar="FILE", help="write the campaign summary (success_rate, failures, runs) to FILE")
    cp.add_argument("--figure", default=None, metavar="FILE", help="write the outcome and phase-time figure (PNG) to FILE")
    cp.add_argument("--quiet", action="store_true", help="no line per run")
    rot = sub.add_parser("rotors", help="static rotor performance in air and water",
                         description="Steady static thrust, speed, current and power of the rotors (vehicle held still, "
                                     "all rotors at the same throttle) in air and in water.")
    _vehicle_options(rot, "override a vehicle-file parameter, e.g. rotors.R1.resistance=0.05 (applies to this table only)")
    rot.add_argument("--throttle", type=float, action="append", default=None, metavar="D",
                     help="throttle(s) in [0, 1] to tabulate (default 0.1, 0.25, 0.5, 0.75, 1)")
    rot.add_argument("--json", default=None, metavar="FILE", help="also write the table as JSON")
    tr = sub.add_parser("trim", help="level-flight trim over a range of airspeeds",
                        description="Trim steady, straight, level flight in calm air at each airspeed: angle of attack, "
                                    "pitch (ZXY, positive nose-down), throttle and W3 (elevator) angle, rotors untilted; "
                                    "speeds where no trim exists are marked not trimmable.")
    tr.add_argument("--speeds", required=True, metavar="A:B:STEP", help="airspeeds from A to B (inclusive) by STEP, m/s")
    _vehicle_options(tr, "override a vehicle-file parameter; repeatable")
    tr.add_argument("--json", default=None, metavar="FILE", help="also write the table as JSON")
    cal = sub.add_parser("calibrate", help="fit the named calibration parameters to measured figures",
                         description="Fit at most three named vehicle parameters (bounded least squares, SciPy) to "
                                     "the targets file's measured scenario figures and write a calibrated vehicle file "
                                     "(fitted values with source = calibrated, and a record of what was fitted to what).")
    cal.add_argument("--targets", default=None, metavar="FILE", help="targets TOML (default: the paper's three calibration figures)")
    _vehicle_options(cal, None, "vehicle TOML file to start from (default: the built-in)")
    cal.add_argument("--out", default="zs_puffin_calibrated.toml", metavar="FILE", help="calibrated vehicle file to write")
    cal.add_argument("--max-evals", type=int, default=40, metavar="N", help="most residual evaluations (default 40)")
    cal.add_argument("--json", default=None, metavar="FILE", help="also write the fit report as JSON")
    fo = sub.add_parser("foil", help="one wing alone in a uniform stream: mean and harmonic loads, centre of pressure",
                        description="Tow one wing of the vehicle (its strips only, on a test stand) at --speed through "
                                    "still water or air, held at --alpha or pitching about its hinge as the CPG's "
                                    "sinusoid (--offset + --amplitude sin(2 pi --frequency t)) on the vehicle's servo "
                                    "model, through the vehicle's own section model. Prints and writes the mean and "
                                    "first harmonics of thrust, lift and the moment about the hinge, the hinge moment "
                                    "the servo holds, the achieved stroke, and for a held wing its centre of pressure.")
    fo.add_argument("wing", help="W1, W2 or W3")
    fo.add_argument("--medium", default="water", choices=("water", "air"), help="default: water")
    fo.add_argument("--speed", type=float, default=0.3, metavar="U", help="towing speed, m/s (default 0.3)")
    fo.add_argument("--alpha", type=float, default=0.0, metavar="DEG", help="held hinge angle, deg (default 0)")
    fo.add_argument("--depth", type=float, default=1.0, metavar="M", help="mid-chord depth in water, m (default 1)")
    fo.add_argument("--frequency", type=float, default=0.0, metavar="HZ", help="pitching frequency (default 0: held)")
    fo.add_argument("--amplitude", type=float, default=0.0, metavar="RAD", help="pitching amplitude (default 0)")
    fo.add_argument("--offset", type=float, default=None, metavar="RAD", help="mean commanded angle (default: --alpha)")
    _vehicle_options(fo, "override a vehicle-file parameter; repeatable")
    fo.add_argument("--json", default=None, metavar="FILE", help="also write the results as JSON")
    rep = sub.add_parser("reproduce", help="run the paper's experiments; results.json, figures and report.html",
                         description="Run every experiment scenario of the paper (and the extra checks) in one process, "
                                     "a level-flight trim sweep, the paper-style figures and a self-contained HTML "
                                     "report; each scenario's outputs go to DIR/NAME/. Exit 3 if any step failed "
                                     "(the others' results are still written).")
    rep.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    _vehicle_options(rep, None)
    rep.add_argument("--quiet", action="store_true", help="no progress bar, no table on stdout")
    fw = sub.add_parser("export-firmware", help="write the firmware's C parameter header",
                        description="Write zsp_params.h (gaits, gains, controller rate, servo mapping) for the C core "
                                    "in firmware/core, from a scenario's CPG or from the controller file's gaits.")
    src = fw.add_mutually_exclusive_group()
    src.add_argument("--scenario", default=None, metavar="NAME", help="a scenario with a CPG: its gaits and schedule")
    src.add_argument("--gait", action="append", default=None, metavar="NAME",
                     help="a gait of the controller file; repeatable (default: all of them)")
    fw.add_argument("--controller", default=None, metavar="FILE", help="controller TOML file (default: the built-in CPG)")
    fw.add_argument("--out", required=True, metavar="DIR", help="output folder (created if needed)")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    configure()  # float64, the compilation cache and zspuffin's XLA:CPU settings (zspuffin.config)

    if args.command == "scenarios":
        width = max(len(n) for n in scenarios.SCENARIOS)
        for name, sc in scenarios.SCENARIOS.items():
            print(f"{name:<{width}}  {sc.description}")
        return 0


    if args.command == "campaign":
        return _campaign(args)
    if args.command == "rotors":
        return _rotors(args)
    if args.command == "export-firmware":
        return _export_firmware(args)
    if args.command == "trim":
        return _trim(args)
    if args.command == "calibrate":
        return _calibrate(args)
    if args.command == "reproduce":
        return _reproduce(args)
    if args.command == "foil":
        return _foil(args)

    out = Path(args.out)
    for option, problem in (("--out", writable_folder(out)),  # before the run, so that no simulation is lost
                            ("--json", writable_file(Path(args.json)) if args.json else None)):
        if problem:
            print(f"zspuffin: error: {option} {args.out if option == '--out' else args.json}: {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT
    try:
        res = run_scenario(args.scenario, duration=args.duration, vehicle=args.vehicle,
                           overrides=args.overrides, progress=not args.quiet)
    except (ConfigError, VehicleFileError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        summ = write_outputs(res, out, Path(args.json) if args.json else None, plots=not args.no_plots)
    except OSError as e:
        run = "" if res.status == 0 else f" (and the run failed: {status_message(res.status)} at t = {res.fail_time:.3f} s)"
        print(f"zspuffin: error: cannot write the outputs ({e.filename or out}): {e.strerror or e}{run}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.quiet:
        fs = summ["final_state"]
        print(f"{res.scenario}: {summ['status']} after {summ['sim_time_s']:.2f} s simulated in {summ['wall_time_s']:.2f} s")
        print(f"  final position {fs['position_m']} m, ZXY attitude {[round(a, 2) for a in fs['euler_zxy_deg']]} deg")
        for k, v in summ["metrics"].items():
            print(f"  {k}: {v}")
        print(f"  outputs in {out}/")
    if res.error is not None and res.status != 0:
        print(f"zspuffin: error: {res.error}", file=sys.stderr)
    if res.status != 0:
        print(f"zspuffin: run failed: {summ['status']} at t = {res.fail_time:.3f} s; "
              f"the trajectory up to the last healthy state is in {out}/trajectory.csv", file=sys.stderr)
        return EXIT_RUN_FAILED
    if res.error is not None:
        print(f"zspuffin: error: {res.error}; the trajectory is in {out}/trajectory.csv", file=sys.stderr)
        return EXIT_RUN_FAILED
    return 0


def writable_folder(path: Path) -> str | None:
    """Why ``path`` cannot be (made) a folder to write in, or None."""
    try:
        if path.exists() and not path.is_dir():
            return "exists and is not a folder"
        top = path.absolute()
        while not top.exists():
            top = top.parent
        if not top.is_dir():
            return f"{top} is not a folder"
        if not os.access(top, os.W_OK | os.X_OK):
            return f"{top} is not writable"
    except OSError as e:  # (a folder on the way that may not be looked into)
        return f"cannot be checked: {e.strerror or e}"
    return None


def writable_file(path: Path) -> str | None:
    """Why a file cannot be written at ``path``, or None (its folder may still have to be made)."""
    try:
        if path.is_dir():
            return "is a folder"
    except OSError as e:
        return f"cannot be checked: {e.strerror or e}"
    return writable_folder(path.parent)


def _direction(text: str):
    """--wind-direction: degrees, or 'random' (None)."""
    if text.strip().lower() == "random":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected degrees or 'random'") from None


def _campaign(args) -> int:
    for option, path in (("--json", args.json), ("--figure", args.figure)):  # before the runs: nothing lost after
        problem = writable_file(Path(path)) if path else None
        if problem:
            print(f"zspuffin: error: {option} {path}: {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT

    def line(k, run):
        if not args.quiet:
            what = "complete" if run["success"] else f"FAILED in {run['last_phase']}: {run['cause']}"
            wind = "" if run["wind_direction_deg"] is None else f" (wind towards {run['wind_direction_deg']:.0f} deg)"
            print(f"  seed {k}{wind}: {what}", flush=True)

    try:
        summary = run_campaign(args.scenario, args.seeds, first_seed=args.first_seed, wind=args.wind,
                               wind_direction_deg=args.wind_direction, waves_hs=args.waves, waves_tp=args.waves_tp,
                               turbulence=args.turbulence, vehicle=args.vehicle, overrides=args.overrides, progress=line)
    except (ConfigError, VehicleFileError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"{args.scenario}: {summary['completed']} of {summary['seeds']} complete "
          f"(success_rate {summary['success_rate']:.3f}), sensed state, wind {args.wind} m/s"
          f"{' with Dryden gusts' if args.turbulence else ''}, "
          f"waves {'Hs ' + str(args.waves) + ' m' if args.waves > 0 else 'flat'}")
    for f in summary["failures"]:
        print(f"  seed {f['seed']}: failed in {f['phase']}: {f['cause']}")
    if args.json and (rc := _write_json(args.json, summary)):
        return rc
    if args.figure:
        try:
            campaign_figure(summary, args.figure)
        except OSError as e:
            print(f"zspuffin: error: cannot write {args.figure}: {e.strerror or e}", file=sys.stderr)
            return EXIT_BAD_INPUT
    return 0


def _rotors(args) -> int:


    throttles = args.throttle or [0.1, 0.25, 0.5, 0.75, 1.0]
    bad = [t for t in throttles if not 0.0 <= t <= 1.0]
    if bad:
        print(f"zspuffin: error: --throttle {bad[0]}: must be in [0, 1]", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        overrides = dict(parse_override(t) for t in args.overrides)
        p = load_vehicle(args.vehicle, overrides)
    except (ValueError, VehicleFileError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if p.rotors.diameter.shape[0] == 0:
        print("zspuffin: error: the vehicle has no rotors", file=sys.stderr)
        return EXIT_BAD_INPUT
    table = {}
    for medium, rho in (("air", RHO_AIR), ("water", RHO_WATER_FRESH)):
        rows = static_table(p.rotors, p.battery, rho, throttles)
        table[medium] = rows
        print(f"{medium} (rho = {rho} kg/m^3), each rotor:")
        print(f"  {'throttle':>8} {'thrust N':>9} {'total N':>8} {'rpm':>7} {'current A':>9} {'battery V':>9} {'shaft W':>8} {'electric W':>10}")
        for r in rows:
            print(f"  {r['duty']:8.2f} {r['thrust_N']:9.2f} {r['total_thrust_N']:8.2f} {r['speed_rpm']:7.0f} {r['current_A']:9.1f} "
                  f"{r['battery_V']:9.2f} {r['shaft_power_W']:8.1f} {r['electrical_power_W']:10.1f}")
    if args.json:
        return _write_json(args.json, table)
    return 0


MAX_TRIM_SPEED = 300.0  # m/s


def parse_speeds(text: str) -> list[float]:
    """'A:B:STEP' -> [A, A + STEP, ..., B] (m/s); ValueError naming the problem."""
    parts = text.split(":")
    try:
        a, b, step = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"--speeds {text!r}: expected A:B:STEP (three numbers, m/s)") from None
    if not all(math.isfinite(x) for x in (a, b, step)) or step <= 0 or a <= 0 or b < a:
        raise ValueError(f"--speeds {text!r}: need 0 < A <= B and STEP > 0")
    if b > MAX_TRIM_SPEED:
        raise ValueError(f"--speeds {text!r}: at most {MAX_TRIM_SPEED:g} m/s (the model's air is incompressible)")
    n = int(math.floor((b - a) / step + 1e-9)) + 1
    if n > 200:
        raise ValueError(f"--speeds {text!r}: {n} speeds, at most 200")
    return [a + i * step for i in range(n)]


def _trim(args) -> int:
    try:
        speeds = parse_speeds(args.speeds)
        p = load_vehicle(args.vehicle, dict(parse_override(t) for t in args.overrides))
    except (ValueError, VehicleFileError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if p.rotors.diameter.shape[0] == 0:
        print("zspuffin: error: the vehicle has no rotors to trim with", file=sys.stderr)
        return EXIT_BAD_INPUT
    rows = trim_sweep(p, speeds)
    print(f"  {'airspeed m/s':>12} {'aoa deg':>8} {'pitch deg':>9} {'throttle':>8} {'elevator deg':>12}")
    for r in rows:
        if r["trimmable"]:
            print(f"  {r['airspeed_mps']:12.2f} {r['aoa_deg']:8.2f} {r['pitch_deg']:9.2f} {r['throttle']:8.3f} "
                  f"{r['elevator_deg']:12.2f}")
        else:
            print(f"  {r['airspeed_mps']:12.2f}   not trimmable (residual {r['residual']:.3g})")
    if args.json:

        finite = lambda v: None if isinstance(v, float) and not math.isfinite(v) else v  # (JSON has no NaN)
        out = [{k: finite(v) for k, v in r.items() if k != "x"} for r in rows]
        return _write_json(args.json, out)
    return 0


def _foil(args) -> int:
    problem = writable_file(Path(args.json)) if args.json else None
    if problem:
        print(f"zspuffin: error: --json {args.json}: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        p = load_vehicle(args.vehicle, dict(parse_override(t) for t in args.overrides))
        res = foil(p, args.wing, args.medium, args.speed, args.alpha, args.depth, args.frequency, args.amplitude,
                   args.offset)
    except (ValueError, VehicleFileError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RuntimeError as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_RUN_FAILED
    where = f"{res['depth_m']:g} m deep" if res["medium"] == "water" else "in air"
    print(f"{res['wing']} towed at {res['speed_mps']:g} m/s {where} ({res['section_model']} sections, "
          f"{res['servo_model']} servo), {res['duration_s']:.2f} s")
    for key in ("thrust_n", "lift_n", "moment_n_m", "hinge_moment_n_m"):
        v = res[key]
        if isinstance(v, dict):
            harm = ", ".join(f"{a:.4g}" for a in v["harmonics"])
            print(f"  {key:<18} mean {v['mean']:+.4g}   harmonics at f, 2f, 3f: {harm}")
        else:
            print(f"  {key:<18} {v:+.4g}")
    if "achieved_stroke_rad" in res:
        print(f"  achieved stroke    {res['achieved_stroke_rad']:.4g} rad of {res['amplitude_rad']:.4g} commanded "
              f"(offset {res['achieved_offset_rad']:+.4g} rad)")
    else:
        cp = res["center_of_pressure_chord"]
        print(f"  center_of_pressure_chord {'-' if cp is None else f'{cp:.4f}'} (from the leading edge, in chords)")
    if args.json:
        return _write_json(args.json, res)
    return 0


def _calibrate(args) -> int:
    if args.max_evals < 1:
        print(f"zspuffin: error: --max-evals {args.max_evals}: must be at least 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out)
    try:  # everything that can be checked before the fit (which takes minutes)
        _, params = load_targets(args.targets)
        load_vehicle(args.vehicle)
        start_values(params, args.vehicle, str(args.targets or default_targets_path()))
        if not out.parent.is_dir():
            raise OSError(f"--out {out}: no folder {out.parent}")
        for option, path in (("--out", out), ("--json", Path(args.json) if args.json else None)):
            problem = writable_file(path) if path is not None else None
            if problem:
                raise OSError(f"{option} {path}: {problem}")
    except (VehicleFileError, OSError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        report = calibrate(args.targets, args.vehicle, out, args.max_evals)
    except (VehicleFileError, CalibrationError, ConfigError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT if isinstance(e, VehicleFileError) else EXIT_RUN_FAILED
    except OSError as e:
        print(f"zspuffin: error: cannot write {e.filename or out}: {e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for name, p in report["parameters"].items():
        se = p["standard_error"]
        spread = f"+- {se:.2g}" if math.isfinite(se) else "(not fixed by the figures)"
        print(f"  {name} ({p['path']}): {p['start']:.4g} -> {p['fitted']:.4g} {spread}   bounds {p['bounds']}")
    for name, t in report["targets"].items():
        print(f"  {name}: measured {t['measured']:.4g}, model {t['model']:.4g} ({t['residual']:+.2%})  "
              f"[{t['scenario']} {t['metric']}]")
    ident = report["identifiability"]
    names = list(report["parameters"])
    worst = max((abs(ident["correlation"][a][b]), a, b) for i, a in enumerate(names) for b in names[i + 1:]) \
        if len(names) > 1 else None
    print(f"  identifiability: Jacobian condition number {ident['condition_number']:.3g}"
          + (f", largest correlation {worst[0]:.2f} ({worst[1]}, {worst[2]})" if worst else "")
          + f"; standard errors for figures known to {100 * ident['figure_relative_sd']:g} %")
    print(f"  {report['evaluations']} evaluations; {report['message']}; wrote {out}")
    if args.json:
        try:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        except OSError as e:
            print(f"zspuffin: error: cannot write {args.json}: {e.strerror or e} (the calibrated vehicle is in {out})",
                  file=sys.stderr)
            return EXIT_BAD_INPUT
    return 0


def _reproduce(args) -> int:
    try:
        results = reproduce(args.out, vehicle=args.vehicle, progress=not args.quiet, quiet=args.quiet)
    except ReproduceError as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.quiet:
        print_table(results)
        print()
        print_timing(results)
        print(f"results in {Path(args.out) / 'results.json'}, report in {Path(args.out) / 'report.html'}")
    if not results["run"]["ok"]:
        for p in results["run"]["problems"]:
            print(f"zspuffin: failed: {p}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return 0

def _export_firmware(args) -> int:
    words = ["zspuffin export-firmware"] + ([f"--scenario {args.scenario}"] if args.scenario else []) + \
        [f"--gait {g}" for g in args.gait or []] + ([f"--controller {args.controller}"] if args.controller else [])
    try:
        path = export_firmware(args.out, args.scenario, args.gait, args.controller, " ".join(words))
    except (ExportError, VehicleFileError) as e:
        print(f"zspuffin: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as e:
        print(f"zspuffin: error: cannot write the header ({e.filename or args.out}): {e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
