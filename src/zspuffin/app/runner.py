"""Running a scenario from user settings: overrides, environment, chunked rollout, metrics.

Everything a user can get wrong (a path, a value) is checked here, before any JAX code
runs, and reported as a :class:`ConfigError` (or :class:`VehicleFileError`) with one line.
"""

from __future__ import annotations

import dataclasses
import math
import time
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from .. import environment as envm
from .. import scenarios as scen
from ..control.sensors import Sensed, load_sensors, sensed_inputs
from ..control.supervisor import Supervisor, can_supervise, supervised
from ..core.types import Environment, complete_state
from ..sim import STATUS_MESSAGES, STATUS_OK, check_controller_rate, rollout, steps_for, to_dtype
from ..vehicle.loader import VehicleFileError, load_vehicle, parse_override


class ConfigError(ValueError):
    """A bad option or --set value (not a vehicle-file problem)."""


MAX_SUBSTEPS = 100_000  # physics steps per control step (sim.ctrl_dt / sim.sim_dt)
MAX_CONTROL_STEPS = 10_000_000  # control steps in one run (the trajectory keeps every one)


def _inside_bounds(state, env: Environment) -> bool:
    p = np.asarray(state.position_e, float)
    lo, hi = (float(x) for x in np.asarray(env.bounds_z))
    return bool(np.all(np.abs(p[:2]) <= float(env.bounds_xy)) and lo <= p[2] <= hi)


ENV_KEYS = {
    "rho_water": "positive", "rho_air": "positive", "water_depth": "positive", "gravity": "positive",
    "wind_e": "vec3", "current_e": "vec3",
    "waves.kind": ("flat", "regular", "jonswap"), "waves.height": "nonneg", "waves.period": "positive",
    "waves.hs": "nonneg", "waves.tp": "positive", "waves.direction_deg": "number",
    "waves.components": "count", "waves.seed": "seed", "waves.gamma": "positive",
    "bounds_xy": "positive", "bounds_z": "vec2",
    "turbulence.kind": ("none", "dryden"), "turbulence.seed": "seed", "turbulence.altitude": "positive",
    "turbulence.components": "count",
}
SIM_KEYS = {"sim_dt": "positive", "ctrl_dt": "positive", "precision": ("float64", "float32"),
            "state": ("true", "sensed"), "sensor_seed": "seed"}


def _check(path: str, kind, value):
    bad = lambda why: ConfigError(f"--set {path}={value!r}: {why}")
    if isinstance(kind, tuple):
        if isinstance(value, bool):  # the override's value is read as TOML: a bare true is a boolean
            value = "true" if value else "false"
        if value not in kind:
            raise bad(f"expected one of {', '.join(kind)}")
        return value
    if kind in ("count", "seed"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("expected an integer")
        if kind == "count" and not 1 <= value <= 10_000:
            raise bad("must be between 1 and 10000")
        if kind == "seed" and not -(2**31) <= value < 2**32:
            raise bad("must be between -2**31 and 2**32 - 1")
        return value
    if kind in ("vec3", "vec2"):
        n = int(kind[-1])
        if not (isinstance(value, list) and len(value) == n and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
            raise bad(f"expected a list of {n} numbers, e.g. [{', '.join(['0.5'] + ['0'] * (n - 1))}]")
        if not all(math.isfinite(x) for x in value):
            raise bad("not finite")
        if kind == "vec2" and not value[0] < value[1]:
            raise bad("expected [lowest, highest] with lowest < highest")
        return [float(x) for x in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise bad("expected a number")
    value = float(value)
    if not math.isfinite(value):
        raise bad("not finite")
    if kind == "positive" and value <= 0:
        raise bad("must be > 0")
    if kind == "nonneg" and value < 0:
        raise bad("must be >= 0")
    return value


def split_overrides(pairs: list[str]):
    """'--set' strings -> (vehicle overrides, environment settings, sim settings)."""
    vehicle, env, sim = {}, {}, {}
    for text in pairs:
        try:
            path, value = parse_override(text)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        head, _, rest = path.partition(".")
        if head == "env":
            if rest not in ENV_KEYS:
                raise ConfigError(f"--set {path}: unknown environment setting; known: env.{', env.'.join(ENV_KEYS)}")
            env[rest] = _check(path, ENV_KEYS[rest], value)
        elif head == "sim":
            if rest not in SIM_KEYS:
                raise ConfigError(f"--set {path}: unknown simulation setting; known: sim.{', sim.'.join(SIM_KEYS)}")
            sim[rest] = _check(path, SIM_KEYS[rest], value)
        else:
            vehicle[path] = value
    return vehicle, env, sim


def build_environment(settings: dict[str, Any]) -> Environment:
    s = dict(settings)
    kind = s.pop("waves.kind", "flat")
    depth = s.pop("water_depth", 10.0)
    direction = math.radians(s.pop("waves.direction_deg", 0.0))
    wave_keys = {k for k in s if k.startswith("waves.")}
    allowed = {"flat": set(), "regular": {"waves.height", "waves.period"},
               "jonswap": {"waves.hs", "waves.tp", "waves.components", "waves.seed", "waves.gamma"}}[kind]
    if wave_keys - allowed:
        raise ConfigError(f"--set env.{sorted(wave_keys - allowed)[0]}: not used by env.waves.kind={kind!r}")
    turbulence = s.pop("turbulence.kind", "none")
    gust_keys = {k for k in s if k.startswith("turbulence.")}
    if gust_keys and turbulence != "dryden":
        raise ConfigError(f"--set env.{sorted(gust_keys)[0]}: only used with env.turbulence.kind=dryden")
    gusts = None
    if turbulence == "dryden":
        wind = s.get("wind_e", (0.0, 0.0, 0.0))
        if math.hypot(wind[0], wind[1]) == 0.0:
            raise ConfigError("--set env.turbulence.kind=dryden: needs a horizontal mean wind (env.wind_e), which "
                              "sets its intensity and carries the gusts")
        altitude = s.pop("turbulence.altitude", 10.0)
        if altitude > envm.DRYDEN_MAX_ALTITUDE_M:
            raise ConfigError(f"--set env.turbulence.altitude={altitude!r}: the low-altitude Dryden model holds below "
                              f"1000 ft ({envm.DRYDEN_MAX_ALTITUDE_M} m)")
        with np.errstate(all="raise"):
            try:
                gusts = envm.dryden_turbulence(jax.random.PRNGKey(s.pop("turbulence.seed", 0)), wind, altitude,
                                               s.pop("turbulence.components", 64))
            except FloatingPointError:
                raise ConfigError(f"--set env.wind_e={list(wind)}: too strong a wind for the turbulence model "
                                  "(its gusts overflow)") from None
    g = s.get("gravity", envm.GRAVITY)
    if kind == "regular":
        waves = envm.regular_wave(s.pop("waves.height", 0.1), s.pop("waves.period", 2.0), direction, depth, g=g)
    elif kind == "flat":
        waves = envm.no_waves(depth)
    elif kind == "jonswap":
        key = jax.random.PRNGKey(s.pop("waves.seed", 0))
        waves = envm.jonswap_sea(key, s.pop("waves.hs", 0.1), s.pop("waves.tp", 2.0), direction,
                                 s.pop("waves.components", 32), depth, s.pop("waves.gamma", 3.3), g=g)
    return envm.make_environment(
        waves=waves, rho_water=s.get("rho_water", envm.RHO_WATER_FRESH), rho_air=s.get("rho_air", envm.RHO_AIR),
        wind_e=s.get("wind_e", (0.0, 0.0, 0.0)), current_e=s.get("current_e", (0.0, 0.0, 0.0)), turbulence=gusts, gravity=g,
        bounds_xy=s.get("bounds_xy", 1.0e4), bounds_z=s.get("bounds_z", (-500.0, 5000.0)))


@dataclasses.dataclass
class RunResult:
    scenario: str
    time: np.ndarray
    states: Any  # State of numpy arrays, rows = time
    controls: Any
    status: int
    fail_time: float | None
    final_state: Any
    wall_time_s: float
    metrics: dict
    settings: dict
    ctrl_states: Any = None  # the controller's state at each row (a pytree of numpy arrays)
    report: Any = None  # the scenario's ControllerReport (extra columns, plots, events), if any
    error: str | None = None  # why the metrics could not be computed (the trajectory is still here)


@partial(jax.jit, static_argnums=0)
def _init(controller, inputs, state):
    """controller.init as one compiled function (eagerly, each of its operations would compile)."""
    return controller.init(inputs, state)


def _chunks(n_ctrl: int, ctrl_dt: float, target_s: float = 5.0) -> list[int]:
    """Control steps of each rollout call: about ``target_s`` at a time, the rest last (one
    compilation serves them all: the engine's loop takes any duration)."""
    per = max(1, round(target_s / ctrl_dt))
    return [min(per, n_ctrl - j) for j in range(0, n_ctrl, per)]


def run_scenario(name: str, *, duration: float | None = None, vehicle: str | None = None,
                 overrides: list[str] = (), progress: bool = False, shared=None) -> RunResult:
    """Run a scenario. ``shared`` (a function of the vehicle params giving Supervisor inputs,
    e.g. scenarios.shared_template) runs a controller the supervisor can express as a Supervisor
    with inputs of that structure (control/supervisor.supervised): one compiled rollout for
    many scenarios, the same commands (the result agrees with a plain run to round-off)."""
    try:
        sc = scen.get(name)
    except KeyError as e:
        raise ConfigError(str(e.args[0])) from None
    veh_over, env_set, sim_set = split_overrides(list(overrides))
    params = load_vehicle(vehicle, veh_over)
    if sc.mount != params.mount:  # a test stand holds the body
        params = dataclasses.replace(params, mount=sc.mount)
    try:
        env = build_environment(env_set)
    except ConfigError:
        raise
    except (ValueError, OverflowError, FloatingPointError) as e:
        raise ConfigError(f"--set env.*: the environment cannot be built from {env_set}: {e}") from None
    sim_dt = sim_set.get("sim_dt", 1e-3)
    ctrl_dt = sim_set.get("ctrl_dt", 1e-2)
    duration = sc.duration_s if duration is None else duration
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration {duration}: must be a positive number of seconds")
    try:
        n_ctrl, sub = steps_for(duration, sim_dt, ctrl_dt)
        check_controller_rate(sc.controller, ctrl_dt)  # (the sensed wrapper checks the same)
    except (ValueError, OverflowError) as e:
        raise ConfigError(str(e)) from None
    if n_ctrl > MAX_CONTROL_STEPS:
        raise ConfigError(f"--duration {duration:g}: {n_ctrl} control steps, at most {MAX_CONTROL_STEPS} in one run")
    if n_ctrl < 1:
        raise ConfigError(f"--duration {duration:g}: shorter than one control step (sim.ctrl_dt = {ctrl_dt:g} s)")
    if sub > MAX_SUBSTEPS:
        raise ConfigError(f"--set sim.sim_dt={sim_dt:g}: {sub} physics steps per control step, at most {MAX_SUBSTEPS}")
    dtype = jnp.float32 if sim_set.get("precision") == "float32" else jnp.float64
    sensed = sim_set.get("state", "true") == "sensed"
    if "sensor_seed" in sim_set and not sensed:
        raise ConfigError("--set sim.sensor_seed: only used with sim.state=sensed")
    try:  # the scenario's set-up for this vehicle (a trim, an allocation, a rotor count) may not exist
        state = to_dtype(complete_state(params, sc.initial_state(params, env)), dtype)
        controller, inner_inputs = sc.controller, sc.inputs(params)
        inputs = inner_inputs
        if sensed:  # the controller sees the sensors' estimate (control/sensors.py), not the true state

            controller = Sensed(controller, "sensed")
            inputs = sensed_inputs(inner_inputs, load_sensors(vehicle=params), env, sim_set.get("sensor_seed", 0))
    except VehicleFileError:
        raise
    except ValueError as e:
        raise ConfigError(f"scenario {name!r} cannot be set up for this vehicle: {e}") from None
    if not all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree.leaves(state)):
        raise ConfigError(f"scenario {name!r} starts from a non-finite state")
    if not _inside_bounds(state, env):
        raise ConfigError(f"scenario {name!r} starts outside env.bounds_xy / env.bounds_z (its initial position "
                          f"{[round(float(x), 3) for x in state.position_e]} m)")
    p_run, env_run = to_dtype(params, dtype), to_dtype(env, dtype)
    inputs = to_dtype(inputs, dtype)
    own_inputs = inputs.inner if sensed else inputs  # what the scenario's report reads
    own = None  # with a shared structure: the scenario's controller states out of the supervisor's
    if shared is not None and not sensed:

        template = None
        if can_supervise(controller, ctrl_dt):
            try:
                template = shared(params)
            except ValueError:  # no template for this vehicle (e.g. no level-flight trim): run as it is
                pass
        got = None if template is None else supervised(controller, inputs, to_dtype(template, dtype))
        if got is not None:
            (inputs, own), controller = got, Supervisor()

    chunks = _chunks(n_ctrl, ctrl_dt)
    chunk_s = chunks[0] * ctrl_dt
    times, states, controls, ctrl_states = [], [], [], []
    cs = _init(controller, inputs, state)
    status, fail_time = STATUS_OK, None
    t_start = time.perf_counter()
    bar = None
    if progress and len(chunks) > 1:
        bar = tqdm(total=n_ctrl * ctrl_dt, unit="sim s", delay=2.0, leave=False, bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]")
    for i, steps in enumerate(chunks):
        tr = rollout(p_run, env_run, state, controller, inputs, steps * ctrl_dt, sim_dt, ctrl_dt, t0=i * chunk_s,
                     ctrl_state0=cs)
        tr = jax.device_get(tr)
        sl = slice(0 if i == 0 else 1, None)
        times.append(tr.time[sl])
        states.append(jax.tree.map(lambda a: a[sl], tr.state))
        controls.append(jax.tree.map(lambda a: a[sl], tr.controls))
        ctrl_states.append(jax.tree.map(lambda a: a[sl], tr.ctrl_states))
        state, cs = tr.final_state, tr.final_ctrl_state
        if bar is not None:
            bar.update(steps * ctrl_dt)
        if int(tr.status) != STATUS_OK:
            status, fail_time = int(tr.status), float(tr.fail_time)
            break
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t_start
    t = np.concatenate(times)
    cat = lambda *xs: np.concatenate(xs, 0)
    st = jax.tree.map(cat, *states)
    us = jax.tree.map(cat, *controls)
    cst = jax.tree.map(cat, *ctrl_states)
    if fail_time is not None:  # rows after the failure repeat the last healthy state: drop them
        valid = max(1, int(np.sum(t <= fail_time - ctrl_dt + 1e-9 * ctrl_dt)))  # (the start at least)
        t, st, us, cst = t[:valid], *(jax.tree.map(lambda a: a[:valid], x) for x in (st, us, cst))
    final64 = to_dtype(jax.tree.map(jnp.asarray, state), jnp.float64)
    # the scenario's report reads its own controller's states and inputs (inside the sensed wrapper's)
    cst = own(cst) if own is not None else cst
    cst_own = cst.inner if sensed else cst
    metrics, report, error = {}, None, None
    try:  # a metric that fails must not cost the trajectory: the error goes with the result
        metrics = sc.metrics(params, env, t, st, us, final64)
        report = sc.controller_report(own_inputs, t, cst_own) if sc.controller_report is not None else None
        if report is not None:
            metrics = {**metrics, **report.metrics}
        if sc.combine is not None:
            metrics = sc.combine(metrics)
    except Exception as e:  # noqa: BLE001 (reported by the caller; the run's outputs are still written)
        error = f"the metrics of {name!r} failed: {type(e).__name__}: {e}"
    settings = {"duration_s": duration, "sim_dt_s": sim_dt, "ctrl_dt_s": ctrl_dt,
                "precision": "float32" if dtype == jnp.float32 else "float64",
                "vehicle": vehicle or "zs_puffin (built-in)", "overrides": list(overrides),
                "state_source": "sensed" if sensed else "true", "shared_rollout": own is not None}
    return RunResult(name, t, st, us, status, fail_time, final64, wall, metrics, settings, cst, report, error)


def status_message(status: int) -> str:
    return STATUS_MESSAGES.get(status, f"status {status}")
