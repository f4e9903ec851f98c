"""Calibration: fit at most three named vehicle parameters to measured scenario figures.

A targets file (``vehicles/calibration_targets.toml`` by default) lists the targets (a
scenario, one of its metrics, the ``measured`` value and, optionally, a shorter duration) and the
parameters to fit (a vehicle-file path with bounds). ``calibrate`` runs the scenarios with the
parameters set by ``--set``-style overrides and minimises the relative residuals
(model - measured) / measured with SciPy's bounded least squares (finite differences); it
writes a calibrated vehicle file whose fitted values have ``source = "calibrated"`` and whose
``[calibration]`` section records what was fitted to what, the residuals and the date.
"""

from __future__ import annotations

import dataclasses
import datetime
import re
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..scenarios import SCENARIOS
from ..vehicle.loader import (
    VehicleFileError,
    _Section,
    check_meta,
    default_vehicle_path,
    load_vehicle,
    parse_override,
    read_toml,
    read_vehicle_toml,
    reraise_as,
)
from .runner import ConfigError, run_scenario

MAX_PARAMETERS = 3
CONTROL_STEP_S = 0.01  # s, the scenarios' controller period: the shortest duration a target can run


# smallest measured figure (in its SI unit) a relative residual can be taken against: a model value
# of up to the files' largest (1e9) then misses it by at most 1e18, whose square the fit can sum
MIN_MEASURED = 1e-9


class CalibrationFileError(VehicleFileError):
    """A broken targets file; the message names the file, the field and the reason."""


class CalibrationError(ValueError):
    """A fit that has nothing to fit to (every run of a target failed): nothing is written."""


@dataclasses.dataclass(frozen=True)
class Target:
    name: str
    scenario: str
    metric: str
    value: float
    unit: str
    duration: float | None  # s, None: the scenario's own
    source: str = "paper"  # the measured figure's source (its vehicle-file-style entry)


@dataclasses.dataclass(frozen=True)
class Parameter:
    name: str
    path: str  # vehicle-file path
    lower: float
    upper: float


def default_targets_path() -> Path:
    return Path(str(resources.files("zspuffin") / "vehicles" / "calibration_targets.toml"))


def load_targets(path: str | Path | None = None) -> tuple[list[Target], list[Parameter]]:
    """Read and check a targets file (default: the shipped one)."""
    path = Path(path) if path is not None else default_targets_path()
    return reraise_as(CalibrationFileError, _targets_from_dict, read_toml(path, CalibrationFileError), str(path))


def _targets_from_dict(raw, file):

    top = _Section(file, "", raw)
    check_meta(top)
    targets, params = [], []
    for name, sec in top.sub("targets").subsections():
        scenario = sec.string("scenario", tuple(SCENARIOS))
        metric = sec.string("metric")
        entry = sec.table.get("measured")
        unit = entry.get("unit", "-") if isinstance(entry, dict) else "-"
        value = float(sec.param("measured", unit, minimum=0.0, exclusive_min=True))
        if value < MIN_MEASURED:  # the residuals are relative: (model - measured) / measured
            sec.fail(sec._field("measured"), f"{value!r} is below {MIN_MEASURED:g}: the fit's residuals are "
                     "relative to the measured value, and against one this small they overflow")
        duration = float(sec.param("duration", "s", minimum=CONTROL_STEP_S)) if "duration" in sec.table else None
        sec.done()
        source = entry.get("source", "-") if isinstance(entry, dict) else "-"
        targets.append(Target(name, scenario, metric, value, unit, duration, source))
    for name, sec in top.sub("parameters").subsections():
        path = sec.string("path")
        lo, hi = float(sec.param("lower", "-")), float(sec.param("upper", "-"))
        if not lo < hi:
            sec.fail(f"parameters.{name}.upper", f"must exceed lower ({lo})")
        sec.done()
        params.append(Parameter(name, path, lo, hi))
    top.done()
    if not targets:
        top.fail("targets", "no targets")
    if not 1 <= len(params) <= MAX_PARAMETERS:
        top.fail("parameters", f"{len(params)} parameters; fit between 1 and {MAX_PARAMETERS}")
    if len(params) > len(targets):
        top.fail("parameters", f"{len(params)} parameters for {len(targets)} target figure(s): no more fitted "
                 "parameters than figures (the fit would not be identifiable)")
    return targets, params


def model_values(targets, params, x, vehicle=None, file: str = "<targets>", failures: dict | None = None) -> np.ndarray:
    """The targets' metrics from the model with the parameters at x (NaN where a run failed; why,
    in ``failures`` by target name). A metric the scenario does not have is a CalibrationFileError
    naming the target."""
    sets = [f"{p.path}={float(v)!r}" for p, v in zip(params, x)]
    failures = {} if failures is None else failures
    out = []
    for t in targets:
        try:
            r = run_scenario(t.scenario, duration=t.duration, vehicle=vehicle, overrides=sets)
        except ConfigError as e:  # e.g. no trim for the scenario at these values: a failed run
            failures[t.name] = str(e)
            out.append(np.nan)
            continue
        ok = r.status == 0 and r.error is None
        if not ok:
            failures[t.name] = r.error or f"run failed at t = {r.fail_time} s (status {r.status})"
        if ok and t.metric not in r.metrics:
            raise CalibrationFileError(file, f"targets.{t.name}.metric", f"scenario {t.scenario!r} has no metric "
                                       f"{t.metric!r}; it has {', '.join(sorted(r.metrics))}")
        v = r.metrics.get(t.metric) if ok else None
        out.append(np.nan if v is None else float(v))
    return np.asarray(out)


def start_values(params, vehicle=None, file: str = "<targets>") -> list[float]:
    """The parameters' values in the vehicle file; a path that is not a real-valued parameter of
    that file is a CalibrationFileError naming ``parameters.<name>.path``."""
    raw = read_vehicle_toml(vehicle)
    x0 = []
    for p in params:
        node = raw
        for part in p.path.split("."):
            if not isinstance(node, dict) or part not in node:
                raise CalibrationFileError(file, f"parameters.{p.name}.path", f"no vehicle parameter {p.path!r}")
            node = node[part]
        value = node.get("value") if isinstance(node, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CalibrationFileError(file, f"parameters.{p.name}.path",
                                       f"{p.path!r} is not a parameter with one number as its value")
        x0.append(float(value))
    try:  # the loader's own checks (an integer-only parameter, a bound)
        load_vehicle(vehicle, dict(parse_override(f"{p.path}={v!r}") for p, v in zip(params, x0)))
    except VehicleFileError as e:
        raise CalibrationFileError(file, "parameters", f"the vehicle does not take the start values: {e}") from None
    return x0


def calibrate(targets_path=None, vehicle=None, out=None, max_evals: int = 40, start=None) -> dict:
    """Fit the parameters; write the calibrated vehicle file to ``out`` (if given). Returns a report."""
    targets, params = load_targets(targets_path)
    file = str(targets_path or default_targets_path())
    x0 = start_values(params, vehicle, file)
    x0 = np.clip(np.asarray(x0 if start is None else start, float), [p.lower for p in params], [p.upper for p in params])
    measured = np.array([t.value for t in targets])
    failures: dict[str, str] = {}

    def residual(x):
        r = (model_values(targets, params, x, vehicle, file, failures) - measured) / measured
        return np.where(np.isfinite(r), r, 10.0)  # a failed run counts as a large miss

    try:  # (no floating-point warnings beside the one message: a fit that overflows is that message)
        with np.errstate(all="ignore"):
            sol = least_squares(residual, x0, bounds=([p.lower for p in params], [p.upper for p in params]),
                                diff_step=0.05, max_nfev=max_evals, xtol=1e-4, ftol=1e-6)
    except VehicleFileError:  # (a broken targets or vehicle file found by a run: its own message)
        raise
    except ValueError as e:
        raise CalibrationError(f"the fit failed from the start values {dict(zip((p.name for p in params), x0))}: "
                               f"{e}; nothing was written") from None
    failures.clear()
    final = model_values(targets, params, sol.x, vehicle, file, failures)
    failed = [t.name for t, m in zip(targets, final) if not np.isfinite(m)]
    if failed:
        why = "; ".join(f"{k}: {failures.get(k, 'no value')}" for k in failed)
        raise CalibrationError(f"the runs of target(s) {', '.join(failed)} fail at the fitted parameters "
                               f"{dict(zip((p.name for p in params), map(float, sol.x)))} ({why}): nothing was written")
    ident = identifiability(sol.jac, [p.name for p in params])
    report = {
        "parameters": {p.name: {"path": p.path, "start": float(s), "fitted": float(v), "bounds": [p.lower, p.upper],
                                "standard_error": ident["standard_error"][p.name]}
                       for p, s, v in zip(params, x0, sol.x)},
        "identifiability": ident,
        "targets": {t.name: {"scenario": t.scenario, "metric": t.metric, "measured": t.value, "model": float(m),
                             "residual": float((m - t.value) / t.value)} for t, m in zip(targets, final)},
        "evaluations": int(sol.nfev), "converged": bool(sol.success), "message": str(sol.message),
    }
    if out is not None:
        try:
            write_calibrated(vehicle, out, report)
        except ValueError as e:  # (the fit is not lost: its values are in the message)
            fitted = {k: v["fitted"] for k, v in report["parameters"].items()}
            raise CalibrationError(f"fitted {fitted}, but {out} cannot be written: {e}") from None
    return report


# The paper's figures carry no stated uncertainty: each is taken as known to this relative standard
# deviation (a mean of a few timed runs, a bench reading) for the fitted values' standard errors.
FIGURE_RELATIVE_SD = 0.05


def identifiability(jac, names) -> dict:
    """Standard errors and correlations of the fitted values from the Jacobian of the relative
    residuals at the fit (J; cov = s^2 (J^T J)^-1 with s = FIGURE_RELATIVE_SD), and the
    Jacobian's condition number: a large one, or a correlation near +-1, means the figures do not
    fix the parameters separately."""
    J = np.atleast_2d(np.asarray(jac, float))
    _, sv, vt = np.linalg.svd(J)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    cov = FIGURE_RELATIVE_SD**2 * np.linalg.pinv(J.T @ J)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # a parameter with a share in a direction the residuals do not change along (J's null space)
    # is not fixed by the figures: its standard error is infinite (the pseudo-inverse says 0)
    rank = int(np.sum(sv > max(J.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)))
    se = np.where(np.any(np.abs(vt[rank:]) > 1e-8, axis=0), np.inf, se)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    return {"figure_relative_sd": FIGURE_RELATIVE_SD, "condition_number": cond,
            "standard_error": {n: float(e) for n, e in zip(names, se)},
            "correlation": {a: {b: float(corr[i, j]) for j, b in enumerate(names)} for i, a in enumerate(names)},
            "jacobian": {n: [float(x) for x in J[:, i]] for i, n in enumerate(names)}}


def write_calibrated(vehicle, out, report: dict):
    """Copy a vehicle file with the fitted values (source "calibrated") and the record."""
    path = Path(vehicle) if vehicle is not None else default_vehicle_path()
    lines = path.read_text().splitlines()
    date = datetime.date.today().isoformat()
    fitted_to = "; ".join(f"{k} ({t['scenario']} {t['metric']} = {t['measured']})" for k, t in report["targets"].items())
    for p in report["parameters"].values():
        section, key = p["path"].rsplit(".", 1)
        lines = _replace_value(lines, section, key, p["fitted"], f"fitted by zspuffin calibrate on {date} to {fitted_to}",
                               p["start"])
    record = [f'record_date = "{date}"', f'record_fitted_to = "{fitted_to}"',
              'record_parameters = "' + "; ".join(f"{p['path']} = {p['fitted']!r}" for p in report["parameters"].values()) + '"',
              'record_residuals = "' + "; ".join(f"{k}: model {t['model']:.4g}, residual {t['residual']:+.3%}"
                                                 for k, t in report["targets"].items()) + '"',
              'record_standard_errors = "' + "; ".join(
                  f"{p['path']} +- {p['standard_error']:.3g}" for p in report["parameters"].values())
              + f" (each figure known to {100 * FIGURE_RELATIVE_SD:g} %; Jacobian condition number "
              + f"{report['identifiability']['condition_number']:.3g})" + '"']
    lines = _append_to_section(lines, "calibration", record)
    Path(out).write_text("\n".join(lines) + "\n")


def read_record(vehicle=None) -> dict:
    """The ``[calibration]`` record of a vehicle file: ``{"date", "fitted_to", "residuals": str,
    "parameters": {vehicle-file path: fitted value}}``; an empty dict if it was never calibrated."""
    cal = read_vehicle_toml(vehicle).get("calibration", {})
    if "record_parameters" not in cal:
        return {}
    pairs = (item.split("=", 1) for item in cal["record_parameters"].split(";") if item.strip())
    return {"date": cal.get("record_date"), "fitted_to": cal.get("record_fitted_to"),
            "residuals": cal.get("record_residuals"),
            "parameters": {k.strip(): float(v) for k, v in pairs}}


def _section_span(lines, section):
    start = next((i for i, ln in enumerate(lines) if ln.strip() == f"[{section}]"), None)
    if start is None:
        return None, None
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    return start, end


def _replace_value(lines, section, key, value, note, start_value):
    """The line ``key = {...}`` of [section] with ``value``, source "calibrated" and ``note``; the
    parameter's meaning (its old note before any earlier fit) stays, and so does the estimate a
    refit (of a value already calibrated) started from."""
    start, end = _section_span(lines, section)
    if start is None:
        raise ValueError(f"no section [{section}] written as such in the vehicle file")
    pattern = re.compile(rf"^{re.escape(key)}\s*=\s*\{{.*\}}\s*(#.*)?$")
    for i in range(start + 1, end):
        match = pattern.match(lines[i])
        if match:
            comment = f"  {match.group(1)}" if match.group(1) else ""  # (a trailing comment stays)
            unit = re.search(r'unit\s*=\s*"([^"]*)"', lines[i]).group(1)
            old = re.search(r'note\s*=\s*"([^"]*)"', lines[i])
            meaning = old.group(1).split("; fitted by zspuffin calibrate")[0] if old else ""
            if meaning.startswith("fitted by zspuffin calibrate"):
                meaning = ""
            estimate = re.search(r"the estimate was ([^;,\s]+)", old.group(1)) if old else None
            note = (f"{note}; the estimate was {estimate.group(1)}, refitted from {start_value!r}" if estimate
                    else f"{note}; the estimate was {start_value!r}")
            note = f"{meaning}; {note}" if meaning else note  # what the parameter means stays
            lines = list(lines)
            lines[i] = f'{key} = {{value = {value!r}, unit = "{unit}", source = "calibrated", note = "{note}"}}{comment}'
            return lines
    raise ValueError(f"no line '{key} = {{...}}' in [{section}]")


def _append_to_section(lines, section, new):
    start, end = _section_span(lines, section)
    if start is None:  # a vehicle file without the section: it is added at the end
        return list(lines) + ["", f"[{section}]"] + new
    keep = [ln for ln in lines[start + 1:end] if not ln.startswith("record_")]
    tail = []  # blank and comment lines at the end belong to the next section's heading
    while keep and (not keep[-1].strip() or keep[-1].lstrip().startswith("#")):
        tail.insert(0, keep.pop())
    while tail and not tail[0].strip():
        tail.pop(0)
    while tail and not tail[-1].strip():
        tail.pop()
    return lines[:start + 1] + keep + new + [""] + tail + lines[end:]
