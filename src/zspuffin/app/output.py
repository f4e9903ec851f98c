"""Writing a run to disk: trajectory CSV (units in the column names), JSON summary, plots."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..core.frames import attitude_of
from ..report.plots import plot_run
from .runner import RunResult, status_message


def trajectory_columns(res: RunResult) -> dict[str, np.ndarray]:
    s = res.states
    eul = np.degrees(attitude_of(np.asarray(s.quat_be))[0])
    cols = {"time_s": np.asarray(res.time)}
    for i, k in enumerate("xyz"):
        cols[f"{k}_m"] = np.asarray(s.position_e)[:, i]
    for i, k in enumerate(("phi", "theta", "psi")):
        cols[f"{k}_deg"] = eul[:, i]
    for i, k in enumerate("wxyz"):
        cols[f"q{k}"] = np.asarray(s.quat_be)[:, i]
    for i, k in enumerate("uvw"):
        cols[f"{k}_mps"] = np.asarray(s.velocity_b)[:, i]
    for i, k in enumerate("pqr"):
        cols[f"{k}_radps"] = np.asarray(s.omega_b)[:, i]
    for i in range(np.asarray(s.rotor_speed).shape[1]):
        cols[f"rotor_{i + 1}_speed_radps"] = np.asarray(s.rotor_speed)[:, i]
    for i in range(np.asarray(res.controls.wing_angle_rad).shape[1]):
        cols[f"wing_angle_{i + 1}_rad"] = np.asarray(res.controls.wing_angle_rad)[:, i]
    for i in range(np.asarray(res.controls.throttle).shape[1]):
        cols[f"throttle_{i + 1}"] = np.asarray(res.controls.throttle)[:, i]
    if res.report is not None:  # the scenario's controller outputs
        cols.update(res.report.columns)
    return cols


def write_csv(cols: dict[str, np.ndarray], path: Path):
    data = np.column_stack([cols[k] for k in cols])
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_clean(v) for v in np.asarray(x).tolist()] if isinstance(x, np.ndarray) else [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def summary(res: RunResult) -> dict:
    f = res.final_state
    return _clean({
        "scenario": res.scenario,
        "status": "ok" if res.status == 0 else status_message(res.status),
        "fail_time_s": res.fail_time,
        "sim_time_s": float(res.time[-1] - res.time[0]),
        "wall_time_s": res.wall_time_s,
        "final_state": {
            "position_m": np.asarray(f.position_e),
            "euler_zxy_deg": np.degrees(attitude_of(np.asarray(f.quat_be))[0]),
            "quaternion_wxyz": np.asarray(f.quat_be),
            "velocity_b_mps": np.asarray(f.velocity_b),
            "omega_b_radps": np.asarray(f.omega_b),
            "rotor_speed_radps": np.asarray(f.rotor_speed),
        },
        "metrics": {k: v for k, v in res.metrics.items() if k != "steadiness"},
        "steadiness": res.metrics.get("steadiness"),  # of the steady part (scenarios.steadiness), if it has one
        **({"error": res.error} if res.error is not None else {}),
        "settings": res.settings,
    })


def write_outputs(res: RunResult, out_dir: Path, json_path: Path | None = None, plots: bool = True) -> dict:
    """Write trajectory.csv, summary.json and plots; the data first, so a failed plot loses nothing."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cols = trajectory_columns(res)
    write_csv(cols, out_dir / "trajectory.csv")
    summ = summary(res)
    text = json.dumps(summ, indent=2)
    (out_dir / "summary.json").write_text(text + "\n")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(text + "\n")
    if plots:

        extra = res.report.plots if res.report is not None else None
        plot_run(cols, out_dir, res.scenario, extra, res.report.events if res.report is not None else ())
    return summ
