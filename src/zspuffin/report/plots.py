"""PNG plots of a run: position, attitude, velocities (and a scenario's controller outputs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

# matplotlib's object interface (Figure, not pyplot): no backend is chosen and no global state is
# touched in the user's process; Figure.savefig renders with the Agg canvas


def _subplots(*args, dpi=110, **kw):
    fig = Figure(figsize=kw.pop("figsize"), dpi=dpi)
    return fig, fig.subplots(*args, **kw)


def plot_run(columns: dict[str, np.ndarray], out_dir: Path, title: str, extra_groups: dict | None = None,
             events=()) -> list[Path]:
    """One PNG per group of columns; ``extra_groups`` (same form) get the ``(time, label)`` events
    marked as dashed vertical lines."""
    t = columns["time_s"]
    groups = {
        "position.png": ("Position (inertial, z up)", ["x_m", "y_m", "z_m"], "m"),
        "attitude.png": ("Attitude (ZXY Euler)", ["phi_deg", "theta_deg", "psi_deg"], "deg"),
        "velocity.png": ("Body velocity", ["u_mps", "v_mps", "w_mps"], "m/s"),
        "angular_rate.png": ("Body angular rate", ["p_radps", "q_radps", "r_radps"], "rad/s"),
    }
    marked = set(extra_groups or ())
    groups.update(extra_groups or {})
    written = []
    for fname, (label, keys, unit) in groups.items():
        fig, ax = _subplots(figsize=(7, 3.6), dpi=110)
        for k in keys:
            ax.plot(t, columns[k], label=k)
        for te, text in (events if fname in marked else ()):
            ax.axvline(te, color="0.4", ls="--", lw=0.8)
            ax.annotate(text, (te, 1.0), xycoords=("data", "axes fraction"), rotation=90, fontsize=6,
                        va="top", ha="right", color="0.3")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(unit)
        ax.set_title(f"{title}: {label}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        path = out_dir / fname
        fig.savefig(path)
        written.append(path)
    return written


def _mark_events(ax, events, label: bool):
    for te, text in events:
        ax.axvline(te, color="0.35", ls="--", lw=0.8)
        if label:
            ax.annotate(text, (te, 1.02), xycoords=("data", "axes fraction"), rotation=30, fontsize=6.5,
                        va="bottom", ha="left", color="0.25")


def plot_cpg_outputs(time, theta, events, path: Path, title: str = "CPG oscillator outputs") -> Path:
    """Paper Fig. 6 style: the three oscillator outputs theta_1..3 (rad) over time, one panel each,
    stacked, with the gait switches ``events`` = ((time s, gait name), ...) dashed and labelled."""
    t, theta = np.asarray(time), np.asarray(theta)
    fig, axes = _subplots(3, 1, figsize=(8, 6.2), dpi=110, sharex=True)
    colours = ("tab:blue", "tab:orange", "tab:green")
    for i, ax in enumerate(axes):
        ax.plot(t, theta[:, i], color=colours[i], lw=1.0)
        _mark_events(ax, events, label=i == 0)
        ax.set_ylabel(f"$\\theta_{i + 1}$ (rad)")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def plot_swimming_attitude(runs: dict, path: Path, steady_from_s: float | None = None,
                           title: str = "Flapping swimming tests: pitch, roll and yaw rate") -> Path:
    """Paper Fig. 9 style: one panel per run, stacked; pitch and roll (deg, left axis) and yaw
    rate (deg/s, right axis) over time. ``runs`` maps a label to a dict with ``time_s``,
    ``pitch_deg``, ``roll_deg`` and ``yaw_rate_dps`` arrays; the start of the steady part (if
    given) is marked."""
    n = max(len(runs), 1)
    # one yaw-rate scale for all panels (a symmetric test's rounding noise must not fill its panel)
    peak = max([float(np.max(np.abs(r["yaw_rate_dps"]))) for r in runs.values() if len(r["yaw_rate_dps"])] or [0.0])
    rate_lim = max(5.0, 1.1 * peak) if np.isfinite(peak) else 5.0
    fig, axes = _subplots(n, 1, figsize=(8, 2.3 * n + 0.6), dpi=110, sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax, (label, r) in zip(axes, runs.items()):
        t = np.asarray(r["time_s"])
        ax.plot(t, r["pitch_deg"], color="tab:blue", lw=0.9, label="pitch")
        ax.plot(t, r["roll_deg"], color="tab:orange", lw=0.9, label="roll")
        ax.set_ylabel("angle (deg)")
        lo, hi = ax.get_ylim()
        if hi - lo < 2.0:  # at least 2 deg of span, for the same reason
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 1.0, mid + 1.0)
        ax.grid(True, alpha=0.3)
        right = ax.twinx()
        right.plot(t, r["yaw_rate_dps"], color="tab:green", lw=0.8, alpha=0.85, label="yaw rate")
        right.set_ylim(-rate_lim, rate_lim)
        right.set_ylabel("yaw rate (deg/s)", color="tab:green")
        if steady_from_s is not None and t[-1] > steady_from_s:
            ax.axvline(steady_from_s, color="0.35", ls=":", lw=0.9)
        ax.set_title(label, fontsize=9, loc="left")
        lines = ax.get_lines()[:2] + right.get_lines()[:1]
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    if runs:  # one legend for all panels, under the title
        fig.legend(lines, [ln.get_label() for ln in lines], loc="upper center", bbox_to_anchor=(0.5, 0.965),
                   ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path)
    return Path(path)


def plot_mission(time, position, speed, mode_index, mode_names, path: Path,
                 title: str = "Mission") -> Path:
    """The blueprint mission: height and distance flown (top), speed (bottom), each supervisor
    mode shaded and named where it begins."""
    t = np.asarray(time)
    pos = np.asarray(position)
    modes = np.asarray(mode_index).astype(int)
    fig, (ax_z, ax_v) = _subplots(2, 1, figsize=(9.0, 5.6), sharex=True)
    ax_x = ax_z.twinx()
    ax_z.plot(t, pos[:, 2], color="tab:blue", lw=1.4, label="height z (m)")
    ax_x.plot(t, pos[:, 0], color="tab:gray", lw=1.0, ls="--", label="distance x (m)")
    ax_v.plot(t, np.asarray(speed), color="tab:red", lw=1.2)
    starts = np.concatenate([[0], np.nonzero(np.diff(modes))[0] + 1])
    ends = np.concatenate([starts[1:], [len(t) - 1]])
    colors = colormaps["tab10"]
    for k, (a, b) in enumerate(zip(starts, ends)):
        for ax in (ax_z, ax_v):
            ax.axvspan(t[a], t[b], color=colors(modes[a] % 10), alpha=0.12, lw=0)
        ax_z.text(t[a], 1.0, f" {mode_names[modes[a]]}", transform=ax_z.get_xaxis_transform(), rotation=90,
                  va="top", ha="left", fontsize=7)
    ax_z.axhline(0.0, color="tab:cyan", lw=0.8)  # the water surface
    ax_z.set_ylabel("height z (m)", color="tab:blue")
    ax_x.set_ylabel("distance x (m)", color="tab:gray")
    ax_v.set_ylabel("speed (m/s)")
    ax_v.set_xlabel("time (s)")
    ax_z.set_title(title, fontsize=10)
    for ax in (ax_z, ax_v):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
