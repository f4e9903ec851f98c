"""``zspuffin reproduce``: the paper's experiments in one process, results.json, figures, report.

Runs every experiment scenario of the paper (issue 5) and a few physical checks, each written to
``DIR/NAME/`` by :func:`zspuffin.app.output.write_outputs`; a level-flight trim sweep; the figures
in the style of the paper's Fig. 6 (CPG oscillator outputs) and Fig. 9 (attitude of the four
flapping tests) in ``DIR/figures/``; ``DIR/results.json`` and a self-contained
``DIR/report.html``. A scenario that fails (diverges, raises) is recorded with its status and
the others go on; :func:`reproduce` reports whether everything succeeded.

Measured values come only from the calibration targets file (the paper's two calibration
figures); every other simulated figure is a prediction (or, for the extra scenarios, a check).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import subprocess
import sys
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from importlib.metadata import version
from pathlib import Path

import jax
import jaxlib
import numpy as np
from tqdm import tqdm

from ..analysis.trim import trim_sweep
from ..control.supervisor import MODES
from ..core.frames import attitude_of
from ..report.formatting import fmt
from ..report.html import write_report
from ..report.plots import plot_cpg_outputs, plot_mission, plot_swimming_attitude
from ..scenarios import CPG_TRANSITIONS, FLAPPING_STEADY_FROM_S, SCENARIOS, shared_template
from ..vehicle.loader import VehicleFileError, default_vehicle_path, load_vehicle, read_vehicle_toml
from .calibrate import default_targets_path, load_targets
from .output import _clean, write_outputs
from .runner import ConfigError, run_scenario, status_message

# The paper's experiments (issue 5), then the blueprint mission when it exists, then checks of
# the physics that the paper has no experiment for.
EXPERIMENTS = ("water-exit", "vectored-propulsion", "flapping-test1", "flapping-test2", "flapping-yaw-x1",
               "flapping-yaw-x2", "cpg-transitions", "static-thrust")
BLUEPRINT = "blueprint"
CHECKS = ("drop", "release-submerged", "water-entry")
FLAPPING = ("flapping-test1", "flapping-test2", "flapping-yaw-x1", "flapping-yaw-x2")
TRIM_SPEEDS = tuple(float(v) for v in range(16, 31, 2))  # m/s: about 2.5 s on the 2-core machine

SWIM = ("mean_speed_mps", "pitch_mean_deg", "pitch_range_deg", "roll_mean_deg", "roll_range_deg")
# the metrics the table shows, per scenario (all of them are in results.json)
TABLE_METRICS = {
    "water-exit": ("t_exit_start_s", "t_exit_clear_s", "t_vertical_flight_s", "final_nose_up_deg"),
    "vectored-propulsion": SWIM + ("time_for_timed_distance_s",),
    "flapping-test1": SWIM, "flapping-test2": SWIM,
    "flapping-yaw-x1": SWIM + ("yaw_rate_mean_dps", "yaw_rate_peak_hz"),
    "flapping-yaw-x2": SWIM + ("yaw_rate_mean_dps", "yaw_rate_peak_hz"),
    "cpg-transitions": ("max_theta_jump_rad", "theta_jump_bound_rad", "max_theta_rate_jump_rad_s",
                        "theta_rate_jump_bound_rad_s", "within_bounds", "max_abs_roll_deg", "max_abs_pitch_deg"),
    "static-thrust": ("total_thrust_n", "rotor_speed_rpm", "battery_voltage_v"),
    "drop": ("submerged_volume_m3", "weight_equivalent_volume_m3", "cb_above_cg_m", "settle_time_s"),
    "release-submerged": ("submerged_volume_m3", "weight_equivalent_volume_m3", "settle_time_s", "max_cg_height_m"),
    "water-entry": ("final_submerged_volume_m3", "weight_equivalent_volume_m3", "min_cg_height_m", "final_speed_mps"),
}
# metrics of the controller itself (not of the vehicle's physics): checks, not predictions
CONTROLLER_CHECKS = {"max_theta_jump_rad", "theta_jump_bound_rad", "max_theta_rate_jump_rad_s",
                     "theta_rate_jump_bound_rad_s", "within_bounds"}
# which part of the run each scenario's metrics are computed over (from the scenario metric code)
COMPUTED_OVER = {
    "water-exit": "whole run; times measured from the start of the thrust rise (t = 0)",
    "vectored-propulsion": "steady part, from 3 s (after the throttle ramp, the dive and the level-off) to the end",
    **{n: "steady part, from 5 s (CPG amplitude built up, speed settled) to the end" for n in FLAPPING},
    "cpg-transitions": "whole run (step-to-step changes of the CPG outputs, around each gait switch and overall)",
    "static-thrust": "final state, after 3 s at full throttle on the stand (the rotors at their steady speed)",
    "drop": "final state; settle time over the whole run",
    "release-submerged": "final state; settle time over the whole run",
    "water-entry": "final state; lowest CG height over the whole run",
    BLUEPRINT: "whole run (first entry time of each supervisor mode)",
}
# metrics that may be None, and what None means (anything else must be a finite number)
NONE_MEANS = {
    "t_exit_start_s": "the submerged volume never fell below half its floating value",
    "t_exit_clear_s": "the vehicle never left the water completely",
    "t_vertical_flight_s": "stable vertical flight never held for 1 s",
    "time_for_timed_distance_s": "the timed distance was not covered in the steady part",
    "settle_time_s": "still moving at the end of the run",
    "yaw_rate_peak_hz": "steady part too short for a spectrum",
}


# Scenarios that share one compiled rollout (same controller, input shapes and chunk length): the
# first compiles, then the others run on whichever worker is free. Every scenario runs as a
# Supervisor with inputs of scenarios.shared_template's structure (control/supervisor.supervised:
# the same commands as its own controller's; drop and release-submerged, zero controls held, as
# the floating mode).
SUPERVISED = (("water-exit", "vectored-propulsion") + FLAPPING
              + ("cpg-transitions", BLUEPRINT, "drop", "release-submerged", "water-entry"))
SHARED_COMPILATION = (SUPERVISED,)
# rough cost of each scenario (s, on the 2-core machine, a family's first with the compilation), to
# start the costliest first (a family's first is ranked by the family's total)
EXPECTED_S = {"water-exit": 22.0, "vectored-propulsion": 1.0, "flapping-test1": 1.5, "flapping-test2": 1.5,
              "flapping-yaw-x1": 1.5, "flapping-yaw-x2": 1.5, "cpg-transitions": 1.5, "blueprint": 6.0,
              "water-entry": 1.5, "drop": 2.0, "release-submerged": 2.0, "static-thrust": 6.0, "trim": 5.0}


def compile_families(names) -> list[list[str]]:
    """``names`` grouped into the families of SHARED_COMPILATION (each in its given order)."""
    families, seen = [], set()
    for n in names:
        if n in seen:
            continue
        group = next((g for g in SHARED_COMPILATION if n in g), (n,))
        fam = [m for m in names if m in group and m not in seen]
        seen.update(fam)
        families.append(fam)
    return families


def none_meaning(metric: str) -> str | None:
    """What None means for a metric (None: it must not be None)."""
    if metric in NONE_MEANS:
        return NONE_MEANS[metric]
    if metric.startswith("t_") and metric.endswith("_s"):  # a first time (e.g. the blueprint's mode entries)
        return "did not happen in the run"
    return None


class ReproduceError(ValueError):
    """Bad input to reproduce (an unwritable --out, an unknown scenario): one line, exit 2."""

def default_scenarios() -> list[str]:

    names = list(EXPERIMENTS) + ([BLUEPRINT] if BLUEPRINT in SCENARIOS else []) + list(CHECKS)
    return [n for n in names if n in SCENARIOS]


def check_out_dir(out) -> Path:
    """Create ``out`` if needed and make sure files can be written there."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".zspuffin-write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ReproduceError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    return out


def _finite_problems(x, path=""):
    """Paths of the non-finite numbers in a metrics tree."""
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _finite_problems(v, f"{path}.{k}" if path else str(k))]
    if isinstance(x, (list, tuple, np.ndarray)):
        return [p for i, v in enumerate(np.asarray(x, object).ravel().tolist() if isinstance(x, np.ndarray) else x)
                for p in _finite_problems(v, f"{path}[{i}]")]
    if isinstance(x, (bool, np.bool_, str)) or x is None:
        return []
    if isinstance(x, (int, float, np.integer, np.floating)):
        return [] if math.isfinite(float(x)) else [path]
    return []


def table_metrics(name: str, metrics: dict) -> list[str]:
    """The metrics the results table shows for a scenario."""
    if name in TABLE_METRICS:
        return [k for k in TABLE_METRICS[name] if k in metrics]
    # a scenario without a list (the blueprint): its flags and times
    return [k for k, v in metrics.items() if isinstance(v, bool) or (k.startswith("t_") and k.endswith("_s"))]


def metric_kind(name: str, metric: str, measured: dict, steadiness: dict | None = None) -> str:
    """calibration, check, prediction, or unsteady: a metric of a steady part that was not steady
    (``scenarios.steadiness``) is no prediction."""
    if metric in measured:
        return "calibration"
    if name in CHECKS or metric in CONTROLLER_CHECKS:
        return "check"
    if steadiness is not None and not steadiness["steady"]:
        return "unsteady"
    return "prediction"


def _walk(raw: dict, path: str):
    node = raw
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def calibration_section(vehicle, targets, parameters, experiments: dict, duration) -> dict:
    """What the vehicle file records of its calibration, with this run's values of the targets."""
    raw = read_vehicle_toml(vehicle)
    record = {k[len("record_"):]: v for k, v in (raw.get("calibration") or {}).items() if k.startswith("record_")}
    calibrated = "fitted_to" in record
    params = {}
    for p in parameters:
        node = _walk(raw, p.path)
        entry = node if isinstance(node, dict) else {"value": node}
        params[p.name] = {"path": p.path, "value": entry.get("value"), "unit": entry.get("unit"),
                          "source": entry.get("source"), "note": entry.get("note"), "bounds": [p.lower, p.upper]}
    tgt = []
    for t in targets:
        ex = experiments.get(t.scenario)
        sim = ex["metrics"].get(t.metric) if ex is not None else None
        ok = isinstance(sim, (int, float)) and not isinstance(sim, bool) and math.isfinite(sim)
        st = ex.get("steadiness") if ex is not None else None
        tgt.append({"name": t.name, "value": t.value, "unit": t.unit, "source": t.source, "scenario": t.scenario,
                    "metric": t.metric, "simulated": sim if ok else None,
                    "residual": (sim - t.value) / t.value if ok else None, "ran": ex is not None,
                    "steady": None if st is None else st["steady"]})
    out = {"status": "calibrated" if calibrated else "not calibrated", "calibrated": calibrated,
           "vehicle": str(vehicle) if vehicle is not None else f"{default_vehicle_path().name} (built-in)",
           "record": record, "parameters": params, "targets": tgt}
    if not calibrated:
        out["note"] = ("The vehicle file has no calibration record (no record_fitted_to in its [calibration] "
                       "section): its parameters are the estimates, nothing was fitted to the measured figures. "
                       "The residuals are this run's model minus the measured figure, not a fit's.")
    if duration is not None:
        out["duration_override_s"] = duration
        out["note_duration"] = "run with a shortened duration: the simulated target values are not comparable"
    return out


def _attitude_series(res) -> dict:
    """Pitch and roll (ZXY, deg) and yaw rate about the vertical (deg/s) of a run, for Fig. 9."""
    eul, R = attitude_of(np.asarray(res.states.quat_be))
    eul = np.degrees(eul)
    rate = np.degrees(np.einsum("nij,nj->ni", R, np.asarray(res.states.omega_b))[:, 2])
    return {"time_s": np.asarray(res.time), "roll_deg": eul[:, 0], "pitch_deg": eul[:, 1], "yaw_rate_dps": rate}


def _versions() -> dict:
    try:
        zsp = version("zspuffin")
    except Exception:  # noqa: BLE001 - not installed as a distribution (a source checkout on sys.path)
        zsp = "unknown"
    return {"zspuffin": zsp, "jax": jax.__version__, "jaxlib": jaxlib.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def _git_commit() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                           text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def machine() -> dict:
    return {"platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor() or None,
            "cpu_count": os.cpu_count(), "python": platform.python_version()}


def table_rows(results: dict) -> list[dict]:
    """Rows of the results table: experiment, metric, simulated, measured, kind, status."""
    rows = []
    for name, ex in results["experiments"].items():
        if not ex["table"]:
            rows.append({"experiment": name, "metric": "-", "simulated": None, "measured": None, "kind": "-",
                         "status": ex["status"]})
        for metric, kind in ex["table"].items():
            rows.append({"experiment": name, "metric": metric, "simulated": ex["metrics"].get(metric),
                         "measured": ex["measured"].get(metric), "kind": kind, "status": ex["status"]})
    return rows


def print_table(results: dict, stream=None):
    stream = sys.stdout if stream is None else stream
    rows = table_rows(results)
    w = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h)
         for h, k in (("experiment", "experiment"), ("metric", "metric"))]
    head = f"{'experiment':<{w[0]}}  {'metric':<{w[1]}}  {'simulated':>10}  {'measured':>9}  kind"
    print(head, file=stream)
    print("-" * len(head), file=stream)
    for r in rows:
        flag = "" if r["status"] == "ok" else f"  [{r['status']}]"
        print(f"{r['experiment']:<{w[0]}}  {r['metric']:<{w[1]}}  {fmt(r['simulated']):>10}  {fmt(r['measured']):>9}  "
              f"{r['kind']}{flag}", file=stream)
    steady = {n: ex["steadiness"] for n, ex in results["experiments"].items() if ex.get("steadiness")}
    if steady:
        print("\nsteady parts (the changes the fitted drifts make over each window; unsteady runs are no predictions):",
              file=stream)
        for n, st in steady.items():
            print(f"  {n:<{w[0]}}  {'steady' if st['steady'] else 'UNSTEADY':<8}  pitch {st['pitch_change_deg']:+7.2f} deg"
                  f"  depth {st['depth_change_m']:+7.3f} m  speed {100 * st['speed_change_fraction']:+6.1f} %", file=stream)


def print_timing(results: dict, stream=None):
    stream = sys.stdout if stream is None else stream
    timing = results["run"]["timing"]
    print("wall time per step (s, compilation included; each scenario's outputs are written on a second thread "
          "while the next one simulates):", file=stream)
    for name, ex in results["experiments"].items():
        print(f"  {name:<22} {ex['wall_time_s']:7.2f}   (simulation {ex['run_time_s']:.2f}, outputs "
              f"{ex['outputs_time_s']:.2f} in the background)", file=stream)
    print(f"  {'trim':<22} {timing['trim_s']:7.2f}", file=stream)
    print(f"  {'all of the above':<22} {timing['simulate_s']:7.2f}   ({timing['workers']} at a time, the outputs "
          "still being written)", file=stream)
    for k in ("figures_s", "report_s"):
        print(f"  {k[:-2]:<22} {timing[k]:7.2f}", file=stream)
    print(f"  {'total':<22} {timing['total_s']:7.2f}   (import and set-up {timing['setup_s']:.2f})", file=stream)


def reproduce(out, scenarios=None, duration: float | None = None, vehicle=None, trim_speeds=None,
              progress: bool = True, quiet: bool = False, workers: int | None = None) -> dict:
    """Run the scenarios, the trim sweep, the figures and the report into ``out``; return the results.

    ``scenarios`` (default :func:`default_scenarios`), ``duration`` (simulated seconds for
    every scenario, default each one's own) and ``trim_speeds`` (m/s, default
    :data:`TRIM_SPEEDS`; empty: no trim) exist to keep tests short; ``workers`` (default 2, or 1
    on a one-core machine) is how many scenarios simulate at once. The returned dict is what
    results.json holds; ``results["run"]["ok"]`` is False when any step failed.
    """
    t_start = time.perf_counter()
    out = check_out_dir(out)

    names = default_scenarios() if scenarios is None else list(scenarios)
    trim_speeds = TRIM_SPEEDS if trim_speeds is None else tuple(float(v) for v in trim_speeds)
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        raise ReproduceError(f"unknown scenario {unknown[0]!r}; known: {', '.join(SCENARIOS)}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ReproduceError(f"duration {duration}: must be a positive number of seconds")
    try:
        params = load_vehicle(vehicle)
        targets, cal_params = load_targets()
    except VehicleFileError as e:
        raise ReproduceError(str(e)) from None


    bar = tqdm(total=len(names) + 3, disable=not progress, unit="step", leave=False, file=sys.stderr,
               bar_format="{desc:<22}{percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]")
    say = (lambda text: None) if quiet else (lambda text: tqdm.write(text, file=sys.stderr))
    problems: list[str] = []
    experiments: dict = {}
    setup_s = time.perf_counter() - t_start
    # Two workers on the 2-core machine (JAX leaves the interpreter lock while it compiles and
    # computes) take the scenarios (see SHARED_COMPILATION and the scheduling below); the trim
    # sweep is one more task. Each scenario's CSV and plots go
    # to one writer thread (so that matplotlib stays on one thread) while the simulations go on.
    writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="zspuffin-outputs")
    pending = {}
    for name in names:
        experiments[name] = {
            "kind": "check" if name in CHECKS else "experiment", "description": SCENARIOS[name].description,
            "computed_over": COMPUTED_OVER.get(name, "see the scenario's metric code"), "metrics": {},
            "measured": {t.metric: t.value for t in targets if t.scenario == name}, "table": {}, "status": "ok",
            "steadiness": None, "sim_time_s": None, "run_time_s": 0.0, "outputs_time_s": 0.0, "wall_time_s": 0.0}
    figure_data = {}

    def run_one(name):
        entry = experiments[name]
        t0 = time.perf_counter()
        try:
            res = run_scenario(name, duration=duration, vehicle=vehicle, shared=shared_template)
            bad = _finite_problems(res.metrics)
            entry["metrics"] = _clean(res.metrics)
            entry["steadiness"] = entry["metrics"].pop("steadiness", None)
            entry["sim_time_s"] = float(res.time[-1] - res.time[0])
            if "steady_window_s" in entry["metrics"]:
                a, b = entry["metrics"]["steady_window_s"]
                entry["computed_over"] += f" (this run: {a:.2f} to {b:.2f} s)"
            if res.status != 0:
                entry["status"] = f"failed: {status_message(res.status)} at t = {res.fail_time:.3f} s"
            elif res.error is not None:
                entry["status"] = f"error: {res.error}"
            elif bad:
                entry["status"] = f"failed: non-finite metric(s) {', '.join(bad)}"
            if name == "cpg-transitions" and res.report is not None:
                theta = np.column_stack([res.report.columns[f"cpg_theta_{i}_rad"] for i in (1, 2, 3)])
                figure_data[name] = (np.asarray(res.time), theta, tuple(res.report.events) or tuple(
                    (t, g) for t, g in CPG_TRANSITIONS[1:] if t <= float(res.time[-1])))
            if name in FLAPPING:
                figure_data[name] = _attitude_series(res)
            if name == "blueprint" and res.ctrl_states is not None:
                figure_data[name] = (np.asarray(res.time), np.asarray(res.states.position_e),
                                     np.linalg.norm(np.asarray(res.states.velocity_b), axis=-1),
                                     np.asarray(res.ctrl_states.mode))
            pending[name] = writer.submit(_timed, write_outputs, res, out / name)
            del res
        except (ConfigError, VehicleFileError) as e:
            entry["status"] = f"error: {e}"
        except Exception as e:  # noqa: BLE001 - a broken scenario must not lose the others' results
            entry["status"] = f"error: {type(e).__name__}: {e}"
            if not quiet:
                traceback.print_exc(file=sys.stderr)
        entry["run_time_s"] = time.perf_counter() - t0
        bar.set_description_str(name)
        bar.update(1)

    trim_box = {"rows": [], "status": "ok", "time_s": 0.0}

    def run_trim():
        t0 = time.perf_counter()
        if trim_speeds:
            try:

                trim_box["rows"] = [{k: v for k, v in r.items() if k != "x"}
                                    for r in trim_sweep(params, list(trim_speeds))]
            except Exception as e:  # noqa: BLE001 - recorded, the run goes on
                trim_box["status"] = f"error: {type(e).__name__}: {e}"
        trim_box["time_s"] = time.perf_counter() - t0
        bar.set_description_str("trim")
        bar.update(1)

    # Each family's first scenario compiles (the costliest families first); once it is done, the
    # family's other scenarios are free for either worker. The pool takes tasks in the order given
    # and every first scenario comes before the tasks that wait for it, so a waiting task's first
    # scenario is always running or done.
    heads, rest = [], []
    for fam in compile_families(names):
        compiled = threading.Event()

        def head(n=fam[0], done=compiled):
            try:
                run_one(n)
            finally:
                done.set()

        heads.append((sum(EXPECTED_S.get(n, 60.0) for n in fam), head))
        rest += [(EXPECTED_S.get(n, 60.0), lambda n=n, done=compiled: (done.wait(), run_one(n))) for n in fam[1:]]
    heads.append((EXPECTED_S["trim"], run_trim))
    heads.sort(key=lambda t: -t[0])
    rest.sort(key=lambda t: -t[0])
    t_phase = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="zspuffin-run") as pool:
        for f in [pool.submit(task) for _, task in heads + rest]:
            f.result()
    trim, trim_status, trim_s = trim_box["rows"], trim_box["status"], trim_box["time_s"]
    simulate_s = time.perf_counter() - t_phase
    cpg_series = figure_data.get("cpg-transitions")
    swim_series = {n: figure_data[n] for n in names if n in FLAPPING and n in figure_data}

    for name, entry in experiments.items():  # the outputs written, each scenario's outcome
        if name in pending:
            try:
                entry["outputs_time_s"] = pending[name].result()
            except Exception as e:  # noqa: BLE001 - the run's figures stand, its files are incomplete
                if entry["status"] == "ok":
                    entry["status"] = f"error writing the outputs: {type(e).__name__}: {e}"
        entry["wall_time_s"] = entry["run_time_s"] + entry["outputs_time_s"]
        entry["table"] = {m: metric_kind(name, m, entry["measured"], entry["steadiness"])
                          for m in table_metrics(name, entry["metrics"])}
        for m in entry["measured"]:  # a calibration figure is always in the table, even if the run lost it
            entry["table"].setdefault(m, "calibration")
        if entry["status"] != "ok":
            problems.append(f"{name}: {entry['status']}")
            say(f"zspuffin reproduce: {name}: {entry['status']}")
    writer.shutdown()
    if trim_status != "ok":
        problems.append(f"trim: {trim_status}")
        say(f"zspuffin reproduce: trim: {trim_status}")

    results = {
        "experiments": experiments,
        "trim": _clean(trim),
        "calibration": _clean(calibration_section(vehicle, targets, cal_params, experiments, duration)),
        "run": {
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "machine": machine(), "versions": _versions(), "git_commit": _git_commit(),
            "vehicle": str(vehicle) if vehicle is not None else "zs_puffin (built-in)",
            "targets_file": str(default_targets_path()), "duration_override_s": duration,
            "trim_speeds_mps": list(trim_speeds), "trim_status": trim_status,
            "none_means": {**NONE_MEANS, "t_*_s (other first times)": none_meaning("t_x_s")},
            "figures": {}, "problems": problems, "ok": not problems,
            "timing": {"setup_s": setup_s, "simulate_s": simulate_s, "workers": workers, "trim_s": trim_s,
                       "figures_s": 0.0, "report_s": 0.0, "total_s": 0.0},
        },
    }
    _write_json(out / "results.json", results)  # the data first: a failed figure loses nothing

    bar.set_description_str("figures")
    t0 = time.perf_counter()
    results["run"]["figures"] = _figures(out / "figures", cpg_series, swim_series, FLAPPING_STEADY_FROM_S,
                                         problems, say, figure_data.get("blueprint"))
    results["run"]["timing"]["figures_s"] = time.perf_counter() - t0
    bar.update(1)

    bar.set_description_str("report")
    t0 = time.perf_counter()
    try:

        results["run"]["timing"]["total_s"] = time.perf_counter() - t_start  # so far; rewritten below
        write_report(out / "report.html", results, out)
    except Exception as e:  # noqa: BLE001 - recorded, results.json is already written
        problems.append(f"report: {type(e).__name__}: {e}")
        say(f"zspuffin reproduce: report: {type(e).__name__}: {e}")
    results["run"]["timing"]["report_s"] = time.perf_counter() - t0
    bar.update(1)
    bar.close()
    results["run"]["ok"] = not problems
    results["run"]["timing"]["total_s"] = time.perf_counter() - t_start
    _write_json(out / "results.json", results)
    return results


def _figures(fig_dir: Path, cpg_series, swim_series, steady_from_s, problems, say, mission=None) -> dict:
    """The paper-style figures (and the blueprint mission's); returns {key: path relative to the
    output folder}."""
    made = {}
    jobs = []
    if cpg_series is not None:
        t, theta, events = cpg_series
        jobs.append(("fig6_cpg_outputs", lambda p: plot_cpg_outputs(
            t, theta, events, p, "CPG oscillator outputs through the gait switches (cpg-transitions; cf. paper Fig. 6)")))
    if swim_series:
        labels = {"flapping-test1": "test 1: phi_1 = phi_2 = phi_3, X = 0",
                  "flapping-test2": "test 2: phi_1 = phi_2 = -phi_3, X = 0",
                  "flapping-yaw-x1": "test 3: X_1 = pi/2", "flapping-yaw-x2": "test 3: X_2 = pi/2"}
        runs = {f"{n} ({labels.get(n, '')})": s for n, s in swim_series.items()}
        jobs.append(("fig9_swimming_attitude", lambda p: plot_swimming_attitude(
            runs, p, steady_from_s, "Flapping swimming tests: pitch, roll and yaw rate (cf. paper Fig. 9)")))
    if mission is not None:
        jobs.append(("fig1_blueprint_mission", lambda p: plot_mission(
            *mission, MODES, p, "Blueprint mission (cf. paper Fig. 1): height, distance, speed; supervisor modes shaded")))
    if jobs:
        fig_dir.mkdir(parents=True, exist_ok=True)
    for key, draw in jobs:
        try:
            draw(fig_dir / f"{key}.png")
            made[key] = f"{fig_dir.name}/{key}.png"
        except Exception as e:  # noqa: BLE001 - recorded, the other figures go on
            problems.append(f"figure {key}: {type(e).__name__}: {e}")
            say(f"zspuffin reproduce: figure {key}: {type(e).__name__}: {e}")
    return made


def _timed(fn, *args):
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def _write_json(path: Path, results: dict):
    path.write_text(json.dumps(_clean(results), indent=2) + "\n")
