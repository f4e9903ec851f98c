"""A mission campaign: one scenario on the sensed state over many sensor (and wave) seeds, with
the success rate, each failure's phase and cause, and the spread of the phase times
(``zspuffin campaign``; docs/campaign.md).

Seed k runs the scenario with ``sim.state=sensed`` and ``sim.sensor_seed=k``; with waves, the
sea is the JONSWAP realisation ``env.waves.seed=k``, and with turbulence the Dryden gust field
``env.turbulence.seed=k``, so each run meets its own sea and its own gusts. A run succeeds when
it ends without a failure (crash, divergence, bounds) and, for a scenario that reports
``mission_complete`` (the blueprint), when that is true.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..scenarios import ends_in_stable_hover
from .runner import ConfigError, RunResult, run_scenario, status_message

MAX_SEEDS = 10_000


def _conditions(wind: float, wind_direction_deg: float | None, waves_hs: float, waves_tp: float,
                turbulence: bool = False) -> list[str]:
    """The --set overrides of a campaign's conditions (the per-seed ones are added per run; a wind
    direction of None is drawn per seed, and its wind set then)."""
    for name, value in (("--wind", wind), ("--wind-direction", wind_direction_deg or 0.0), ("--waves", waves_hs),
                        ("--waves-tp", waves_tp)):
        if not math.isfinite(value):
            raise ConfigError(f"{name} {value}: not finite")
    if wind < 0 or waves_hs < 0:
        raise ConfigError(f"{'--wind' if wind < 0 else '--waves'}: must be zero or positive")
    if waves_tp <= 0:
        raise ConfigError(f"--waves-tp {waves_tp}: must be positive")
    if turbulence and wind == 0:
        raise ConfigError("--turbulence: needs a mean wind (--wind), which sets its intensity and carries the gusts")
    out = []
    if wind > 0 and wind_direction_deg is not None:  # towards, from +x (the flight direction), degrees
        out.append(_wind_override(wind, wind_direction_deg))
    if waves_hs > 0:
        out += ["env.waves.kind=jonswap", f"env.waves.hs={waves_hs!r}", f"env.waves.tp={waves_tp!r}"]
    if turbulence:
        out.append("env.turbulence.kind=dryden")
    return out


def _wind_override(speed: float, direction_deg: float) -> str:
    a = math.radians(direction_deg)
    return f"env.wind_e=[{speed * math.cos(a)!r}, {speed * math.sin(a)!r}, 0.0]"


def seed_direction_deg(seed: int) -> float:
    """The wind direction a campaign with random directions gives seed ``seed``: uniform in [0, 360)."""
    return float(np.random.default_rng([seed, 0x77]).uniform(0.0, 360.0))


_FINAL_KEYS = ("final_nose_up_deg", "final_thrust_axis_up_deg", "final_speed_mps", "final_rate_radps",
               "final_cg_height_m")  # how each run ended (the JSON's runs)


def _last_mode(r: RunResult) -> str | None:
    log = r.metrics.get("mode_log")
    return log[-1]["to"] if log else None


def _outcome(r: RunResult) -> tuple[bool, str | None]:
    """(success, cause of the failure)."""
    if r.status != 0:
        return False, f"{status_message(r.status)} at t = {r.fail_time:.2f} s"
    if r.error is not None:
        return False, r.error
    if "mission_complete" in r.metrics and not r.metrics["mission_complete"]:
        m = r.metrics
        if m.get("final_mode") != "hover":
            return False, f"the plan was not completed: the run ended in {m.get('final_mode')}"
        if not ends_in_stable_hover(m):
            return False, (f"not in stable hover at the end: nose {m['final_nose_up_deg']:.1f} deg up (asked "
                           f"{m.get('final_thrust_axis_up_deg', 90.0):.1f}), speed "
                           f"{m['final_speed_mps']:.2f} m/s, rates {m['final_rate_radps']:.2f} rad/s, "
                           f"height {m['final_cg_height_m']:.2f} m")
        return False, "the plan's steps were not entered in order"
    return True, None


def _spread(values: list[float]) -> dict:
    a = np.asarray(values, float)
    return {"n": int(a.size), "min": float(a.min()), "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max())}


def run_campaign(scenario: str, seeds: int, *, first_seed: int = 0, wind: float = 0.0,
                 wind_direction_deg: float | None = 0.0, waves_hs: float = 0.0, waves_tp: float = 2.0,
                 turbulence: bool = False, vehicle: str | None = None, overrides: list[str] = (), progress=None) -> dict[str, Any]:
    """Run ``scenario`` on the sensed state for ``seeds`` seeds from ``first_seed``; returns the
    campaign's summary (see the module). ``wind_direction_deg`` None: each seed its own direction
    (``seed_direction_deg``). ``progress(k, run_summary)`` is called after each run."""
    if not 1 <= seeds <= MAX_SEEDS:
        raise ConfigError(f"--seeds {seeds}: must be between 1 and {MAX_SEEDS}")
    per_seed_keys = ("sim.state", "sim.sensor_seed", "env.waves.seed", "env.turbulence.seed")
    taken = [o for o in overrides if o.split("=", 1)[0].strip() in per_seed_keys]
    if taken:
        raise ConfigError(f"--set {taken[0]}: the campaign sets it per seed")
    conditions = _conditions(wind, wind_direction_deg, waves_hs, waves_tp, turbulence)
    runs, failures, phase_times, wall = [], [], {}, 0.0
    for k in range(first_seed, first_seed + seeds):
        per_seed = (["sim.state=sensed", f"sim.sensor_seed={k}"] + ([f"env.waves.seed={k}"] if waves_hs > 0 else [])
                    + ([f"env.turbulence.seed={k}"] if turbulence else []))
        direction = wind_direction_deg if wind_direction_deg is not None else seed_direction_deg(k)
        if wind > 0 and wind_direction_deg is None:
            per_seed.append(_wind_override(wind, direction))
        r = run_scenario(scenario, vehicle=vehicle, overrides=[*overrides, *conditions, *per_seed])
        ok, cause = _outcome(r)
        wall += r.wall_time_s
        times = {key[2:-2]: v for key, v in r.metrics.items() if key.startswith("t_") and key.endswith("_s")
                 and isinstance(v, (int, float))}
        for phase, v in times.items():
            phase_times.setdefault(phase, []).append(float(v))
        run = {"seed": k, "success": ok, "status": status_message(r.status), "last_phase": _last_mode(r),
               "wind_direction_deg": direction if wind > 0 else None, "phase_times_s": times,
               "final": {key: r.metrics[key] for key in _FINAL_KEYS if key in r.metrics}}
        if not ok:
            run["cause"] = cause
            failures.append({"seed": k, "phase": _last_mode(r), "cause": cause, **(
                {"wind_direction_deg": direction} if wind > 0 else {})})
        runs.append(run)
        if progress is not None:
            progress(k, run)
    n_ok = sum(r["success"] for r in runs)
    return {"scenario": scenario, "seeds": seeds, "first_seed": first_seed,
            "conditions": {"state": "sensed", "wind_mps": wind,
                           "wind_direction_deg": "random per seed" if wind_direction_deg is None else wind_direction_deg,
                           "turbulence": ({"kind": "dryden (MIL-F-8785C, low altitude, at 10 m)",
                                           "seed": "the run's seed"} if turbulence else {"kind": "none"}),
                           "waves": ({"kind": "jonswap", "hs_m": waves_hs, "tp_s": waves_tp, "seed": "the run's seed"}
                                     if waves_hs > 0 else {"kind": "flat"}),
                           "overrides": list(overrides)},
            "success_rate": n_ok / seeds, "completed": n_ok, "failed": seeds - n_ok, "failures": failures,
            "phase_times_s": {phase: _spread(v) for phase, v in phase_times.items()},
            "simulation_wall_time_s": wall, "runs": runs}


def campaign_figure(summary: dict, path) -> None:
    """Two panels: the outcome of each run by its last phase, and each phase's entry times."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [1, 2]})
    last = {}
    for r in summary["runs"]:
        key = "completed" if r["success"] else f"failed in\n{r['last_phase']}"
        last[key] = last.get(key, 0) + 1
    names = sorted(last, key=lambda s: (s != "completed", s))
    a.bar(range(len(names)), [last[n] for n in names], color=["tab:green" if n == "completed" else "tab:red" for n in names])
    a.set_xticks(range(len(names)), names, fontsize=8)
    a.set_ylabel("runs")
    a.set_title(f"{summary['scenario']}: {summary['completed']} of {summary['seeds']} complete "
                f"({100 * summary['success_rate']:.0f} %)", fontsize=10)
    phases = [p for p, s in sorted(summary["phase_times_s"].items(), key=lambda kv: kv[1]["median"])]
    data = [[r["phase_times_s"][p] for r in summary["runs"] if p in r["phase_times_s"]] for p in phases]
    for i, values in enumerate(data):  # each run's entry time a tick, the median a dot
        b.plot(values, [i] * len(values), "|", color="tab:blue", markersize=12, alpha=0.5)
        b.plot([float(np.median(values))], [i], "o", color="black", markersize=4)
    b.set_yticks(range(len(phases)), phases, fontsize=8)
    b.set_xlabel("time the phase was entered, s (ticks: runs; dot: median)")
    c = summary["conditions"]
    waves = "flat water" if c["waves"]["kind"] == "flat" else f"JONSWAP Hs {c['waves']['hs_m']} m"
    gusts = " + Dryden gusts" if c["turbulence"]["kind"] != "none" else ""
    b.set_title(f"sensed state, wind {c['wind_mps']} m/s{gusts}, {waves}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["campaign_figure", "run_campaign"]
