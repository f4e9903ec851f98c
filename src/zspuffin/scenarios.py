"""Named scenarios: initial state, controller and inputs, default duration and metrics."""

from __future__ import annotations

import dataclasses
import hashlib
import threading
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .components.rotor import steady_state
from .control.cpg import cpg_output
from .control.flight import (
    WaterExitController,
    check_two_rotors,
    exit_inputs,
    load_flight_config,
    make_allocation,
    throttle_for,
    transition_inputs,
)
from .control.gaits import CPGController, continuity_metrics, cpg_inputs, load_cpg_config
from .control.supervisor import Supervisor, mode_log, plan_inputs, supervisor_inputs
from .control.vectored import COMMANDS, VectoredController, load_vectored_config, vectored_inputs
from .core.frames import attitude_of
from .core.types import Controls, Environment, State, VehicleParams, make_state, zero_controls
from .physics.vehicle import flooded_state, immersion_of, rotor_outputs
from .sim import Hold

SETTLE_SPEED = 0.01  # m/s: below this (and SETTLE_RATE) the vehicle counts as at rest
SETTLE_RATE = np.radians(1.0)  # rad/s


@dataclasses.dataclass(frozen=True)
class ControllerReport:
    """What a scenario reports of its controller: extra CSV columns, metrics, plots and events."""

    columns: dict  # name (unit in it) -> (n,) array, one row per control step
    metrics: dict
    plots: dict  # PNG file name -> (title, column names, unit)
    events: tuple = ()  # (time s, label) marked on those plots


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    initial_state: Callable[[VehicleParams, Environment], State]
    controller: object
    inputs: Callable[[VehicleParams], object]
    metrics: Callable[..., dict]  # (params, env, time, states, controls, final_state) -> dict
    controller_report: Callable[..., ControllerReport] | None = None  # (inputs, time, ctrl_states)
    combine: Callable[[dict], dict] | None = None  # the metrics and the controller report's -> final metrics
    mount: str = "free"  # "fixed": the body is held on a test stand (VehicleParams.mount)


def level_state(p: VehicleParams, z_cg: float) -> State:
    """Level, at rest, rotors stopped, CG at height z_cg."""
    return make_state((0.0, 0.0, z_cg), rotor_speed=jnp.zeros(p.rotors.diameter.shape[0]))


def lowest_point_b(p: VehicleParams) -> float:
    """Lowest body-frame z of the hull cells and wing strips in level attitude (m)."""
    h, e, w = p.hull, p.ellipsoids, p.wings
    z = [np.asarray(h.center_b)[:, 2] - np.asarray(h.size)[:, 2] / 2,  # (NumPy: eager JAX would compile
         np.asarray(e.center_b)[:, 2] - np.asarray(e.semi_axes)[:, 2],  # each operation)
         np.asarray(w.center0_b)[:, 2] - np.asarray(w.thickness_eq) / 2]
    return float(min(a.min() for a in z if a.size))


def settle_time(time, states: State) -> float | None:
    """First time after which speed and rate stay below the settle thresholds; None if never."""
    v = np.linalg.norm(np.asarray(states.velocity_b), axis=-1)
    w = np.linalg.norm(np.asarray(states.omega_b), axis=-1)
    moving = (v > SETTLE_SPEED) | (w > SETTLE_RATE)
    if moving[-1]:
        return None
    idx = np.nonzero(moving)[0]
    return float(np.asarray(time)[idx[-1] + 1]) if len(idx) else float(np.asarray(time)[0])


@jax.jit
def _final_immersion(p, env, final: State, t):
    return immersion_of(p, env, final, t)


def floating_metrics(p: VehicleParams, env: Environment, time, states: State, controls: Controls,
                     final: State) -> dict:
    """Hydrostatic figures of the final state and how the run got there."""
    im = _final_immersion(p, env, final, jnp.asarray(float(np.asarray(time)[-1])))
    vol = float(im.volume)
    R = attitude_of(np.asarray(final.quat_be))[1]
    cb_b = np.asarray(jnp.stack(im.volume_moment)) / vol if vol > 0 else np.full(3, np.nan)
    z = np.asarray(states.position_e)[:, 2]
    return {
        "submerged_volume_m3": vol,
        "weight_equivalent_volume_m3": float(p.mass / env.rho_water),
        "cb_above_cg_m": float((R @ cb_b)[2]),
        "settle_time_s": settle_time(time, states),
        "min_cg_height_m": float(z.min()),
        "max_cg_height_m": float(z.max()),
        "final_speed_mps": float(np.linalg.norm(np.asarray(final.velocity_b))),
    }


def _drop_state(p, env):
    # released level and at rest, its lowest point 1 m above the calm surface
    return level_state(p, 1.0 - lowest_point_b(p))


_flooded = jax.jit(flooded_state)  # (one compilation, not one per operation)


def _submerged_state(p, env):
    return _flooded(p, env, level_state(p, -0.5))


@jax.jit
def _level_submerged_volume(p, env, z, wing_angle):
    return immersion_of(p, env, dataclasses.replace(level_state(p, z), wing_angle=wing_angle), 0.0).volume


def _floating_state(p, env, wing_angle=(0.0, 0.0, 0.0)):
    # level and at rest at the draft where buoyancy equals weight, the wings at wing_angle
    lo, hi, target = -1.0, 1.0, float(p.mass / env.rho_water)
    angles = jnp.asarray(wing_angle, jnp.float64)
    for _ in range(40):  # the submerged volume falls as the CG rises
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if float(_level_submerged_volume(p, env, jnp.asarray(mid), angles)) > target else (lo, mid)
    return _flooded(p, env, dataclasses.replace(level_state(p, 0.5 * (lo + hi)), wing_angle=angles))


def _exit_state(p, env):
    # floating with W1, W2 already at the take-off tilt (rotors up), as before the thrust rises
    tilt = FLIGHT.water_exit["tilt"]
    return _floating_state(p, env, (tilt, tilt, 0.0))


def attitude_metrics(p, env, time, states: State, controls, final) -> dict:
    """Ranges of the CG height and of the roll and pitch angles over the run."""
    z = np.asarray(states.position_e)[:, 2]
    eul = np.degrees(attitude_of(np.asarray(states.quat_be))[0])
    return {"min_cg_height_m": float(z.min()), "max_cg_height_m": float(z.max()),
            "max_abs_roll_deg": float(np.abs(eul[:, 0]).max()), "max_abs_pitch_deg": float(np.abs(eul[:, 1]).max())}


CPG = load_cpg_config()
CPG_TRANSITIONS = (  # (start s, gait): every preset, back and forth in phase, one switch mid-transition
    (0.0, "forward"), (2.0, "forward-antiphase"), (4.0, "roll"), (5.5, "pitch"), (7.0, "yaw-w1"),
    (8.5, "yaw-w2"), (8.8, "forward-antiphase"), (10.5, "forward"))


@jax.jit
def _cpg_outputs(params, states):
    return jax.vmap(lambda s: cpg_output(params, s))(states)


def cpg_report(switches, controller: CPGController):
    """ControllerReport of a CPG run: its outputs as columns, continuity metrics, theta plots."""
    def report(inputs, time, ctrl_states) -> ControllerReport:
        theta, theta_dot = (np.asarray(a, np.float64) for a in
                            _cpg_outputs(inputs.params, jax.tree.map(jnp.asarray, ctrl_states)))
        cols = {}
        for name, unit, a in (("theta", "rad", theta), ("theta_dot", "radps", theta_dot),
                              ("phase", "rad", ctrl_states.phase_rad), ("amplitude", "rad", ctrl_states.amplitude_rad),
                              ("offset", "rad", ctrl_states.offset_rad)):
            for i in range(3):
                cols[f"cpg_{name}_{i + 1}_{unit}"] = np.asarray(a, np.float64)[:, i]
        metrics = continuity_metrics(controller, inputs, time, theta, theta_dot, [n for _, n in switches])
        plots = {"cpg_theta.png": ("CPG outputs theta_i (gait switches dashed)",
                                   [f"cpg_theta_{i}_rad" for i in (1, 2, 3)], "rad"),
                 "cpg_theta_dot.png": ("CPG output rates (gait switches dashed)",
                                       [f"cpg_theta_dot_{i}_radps" for i in (1, 2, 3)], "rad/s")}
        events = tuple((t, n) for t, n in switches[1:] if t <= float(time[-1]))
        return ControllerReport(cols, metrics, plots, events)

    return report



VECTORED = load_vectored_config()
# Pilot script of the underwater vectored-propulsion run (docs/vectored.md): knots (time s,
# (throttle, pitch, yaw, roll)), linear in between. The paper gives no stick settings: half
# throttle; a pitch-down pulse (+pitch is nose down) to leave the surface, an equal pitch-up pulse
# to level off, then the stick centred, open loop as the paper's pilot. From 2.5 s (after a 0.5 s
# ramp) the timed part is flown at the vehicle file's calibration.vectored_throttle, the pilot's
# throttle, which the paper does not give (zspuffin calibrate fits it to the measured speed).
VECTORED_THROTTLE = 0.5
VECTORED_PROFILE = (
    (0.0, (0.0, 0.0, 0.0, 0.0)), (0.5, (VECTORED_THROTTLE, 0.3, 0.0, 0.0)), (1.0, (VECTORED_THROTTLE, 0.3, 0.0, 0.0)),
    (1.25, (VECTORED_THROTTLE, -0.3, 0.0, 0.0)), (1.75, (VECTORED_THROTTLE, -0.3, 0.0, 0.0)),
    (2.0, (VECTORED_THROTTLE, 0.0, 0.0, 0.0)))
VECTORED_STEADY_FROM_S = 3.0  # after the throttle ramp, the dive and the level-off (and 1 s to settle)
VECTORED_TIMED_DISTANCE_M = 2.0  # the paper times a fixed distance without giving it: a pool-side 2 m (estimate)
VECTORED_CRUISE_FROM_S = 2.5  # s: the timed part's throttle is reached (0.5 s ramp from the script's)


def _vectored_inputs(p: VehicleParams):
    check_two_rotors(p, "the vectored mixer")
    return vectored_inputs(VECTORED, vectored_profile(p))


def vectored_profile(p: VehicleParams):
    """The pilot script with the timed part at the vehicle's calibration.vectored_throttle."""
    return VECTORED_PROFILE + ((VECTORED_CRUISE_FROM_S, (float(p.vectored_throttle), 0.0, 0.0, 0.0)),)


def _percentile_spread(a):
    return float(np.percentile(a, 95) - np.percentile(a, 5))


# A steady part is steady when the linear drift fitted to it would change each quantity, over the
# whole window, by less than these limits: otherwise its means describe a drift, not a state.
STEADY_PITCH_CHANGE_DEG = 2.0  # about the resolution of the paper's attitude figures read by eye
STEADY_DEPTH_CHANGE_M = 0.10  # a quarter of the vehicle's 0.4 m height: it holds its depth band
STEADY_SPEED_CHANGE = 0.05  # of the mean speed: the speed metric's own tolerance (a 5 % figure)


def _drift(t, x):
    """Slope of the least-squares line through x(t) (units of x per second)."""
    tc = t - t.mean()
    return float(np.dot(tc, x - x.mean()) / max(float(np.dot(tc, tc)), 1e-300))


def steadiness(t, pitch_deg, depth_m, speed_mps) -> dict:
    """How steady a window is: the fitted drifts of pitch (deg/s), depth (m/s, positive sinking) and
    horizontal speed (m/s^2), the changes they make over the window, and ``steady`` if each change is
    inside its limit (STEADY_*)."""
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    dp, dd, ds = _drift(t, pitch_deg), _drift(t, depth_m), _drift(t, speed_mps)
    mean_speed = float(np.mean(speed_mps))
    change = {"pitch_change_deg": dp * span, "depth_change_m": dd * span,
              "speed_change_fraction": ds * span / mean_speed if mean_speed > 0 else float("inf")}
    steady = (abs(change["pitch_change_deg"]) <= STEADY_PITCH_CHANGE_DEG
              and abs(change["depth_change_m"]) <= STEADY_DEPTH_CHANGE_M
              and abs(change["speed_change_fraction"]) <= STEADY_SPEED_CHANGE)
    return {"steady": bool(steady), "pitch_drift_dps": dp, "depth_drift_mps": dd, "speed_drift_mps2": ds, **change,
            "limits": {"pitch_change_deg": STEADY_PITCH_CHANGE_DEG, "depth_change_m": STEADY_DEPTH_CHANGE_M,
                       "speed_change_fraction": STEADY_SPEED_CHANGE}}


def swim_metrics(steady_from_s: float, distance_m: float | None = None, yaw: bool = False):
    """Metrics of a swimming run over its steady part: from ``steady_from_s`` to the end, or the
    second half of a run too short for that. Speed is horizontal speed over ground; attitude
    ranges are 5th-95th percentile spreads; with ``yaw`` also the mean yaw rate and the frequency
    of the largest peak of the yaw-rate spectrum (mean removed); with ``distance_m`` the time to
    cover that distance from the start of the steady part. ``steadiness`` says whether the steady
    part is one (``steadiness``)."""
    def metrics(p, env, time, states: State, controls, final) -> dict:
        t = np.asarray(time)
        t0 = steady_from_s if t[-1] > steady_from_s else 0.5 * (t[0] + t[-1])
        w = t >= t0
        pos = np.asarray(states.position_e)[w]
        eul, R = attitude_of(np.asarray(states.quat_be)[w])
        v_e = np.einsum("nij,nj->ni", R, np.asarray(states.velocity_b)[w])
        eul = np.degrees(eul)
        speed = np.linalg.norm(v_e[:, :2], axis=-1)
        out = {
            "steady_window_s": [float(t[w][0]), float(t[w][-1])],
            "steadiness": steadiness(t[w], eul[:, 1], -pos[:, 2], speed),
            "mean_speed_mps": float(speed.mean()),
            "pitch_mean_deg": float(eul[:, 1].mean()), "pitch_range_deg": _percentile_spread(eul[:, 1]),
            "roll_mean_deg": float(eul[:, 0].mean()), "roll_range_deg": _percentile_spread(eul[:, 0]),
            "heading_change_deg": float(eul[-1, 2] - eul[0, 2]),
            "min_cg_height_m": float(pos[:, 2].min()), "max_cg_height_m": float(pos[:, 2].max()),
        }
        if distance_m is not None:
            travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=-1))])
            reached = np.nonzero(travelled >= distance_m)[0]
            out.update({"distance_m": float(travelled[-1]), "timed_distance_m": distance_m,
                        "time_for_timed_distance_s": float(t[w][reached[0]] - t[w][0]) if len(reached) else None})
        if yaw:
            rate = np.degrees(np.einsum("nij,nj->ni", R, np.asarray(states.omega_b)[w])[:, 2])  # about inertial z
            spectrum = np.abs(np.fft.rfft(rate - rate.mean()))
            freqs = np.fft.rfftfreq(len(rate), float(np.mean(np.diff(t[w]))))
            out.update({"yaw_rate_mean_dps": float(rate.mean()),
                        "yaw_rate_peak_hz": float(freqs[1:][np.argmax(spectrum[1:])]) if len(rate) > 2 else None})
        return out

    return metrics


def vectored_metrics(steady_from_s: float, distance_m: float):
    """Metrics of a vectored-propulsion run (``swim_metrics`` with a timed distance)."""
    return swim_metrics(steady_from_s, distance_m)


def vectored_report(inputs, time, ctrl_states) -> ControllerReport:
    """ControllerReport of a vectored run: the pilot's sticks as columns and a plot."""
    sticks = np.asarray(ctrl_states, np.float64)
    cols = {f"pilot_{name}": sticks[:, i] for i, name in enumerate(COMMANDS)}
    plots = {"pilot_commands.png": ("Pilot commands (throttle 0..1; pitch, yaw, roll -1..1)",
                                    [f"pilot_{n}" for n in COMMANDS], "stick")}
    return ControllerReport(cols, {}, plots)


_CPG_CONTROLLER = CPGController(CPG.period_s)
FLIGHT = load_flight_config()
VERTICAL_TOLERANCE = np.radians(15.0)  # rad: "vertical flight" is within this of nose-up vertical ...
VERTICAL_RATE = 0.5  # rad/s: ... with body rates below this ...
VERTICAL_HOLD_S = 1.0  # s: ... held for this long


@jax.jit
def _submerged_volumes(p, env, states: State, times):
    """Submerged volume (m^3) of each state of a trajectory, with its own wing angles."""
    def one(s, t):
        return immersion_of(p, env, s, t).volume
    return jax.vmap(one)(states, times)


def first_time_held(time, ok, hold_s: float):
    """First time from which ``ok`` stays true for hold_s seconds (None if never)."""
    t = np.asarray(time)
    ok = np.asarray(ok, bool)
    for i in np.nonzero(ok)[0]:
        end = np.searchsorted(t, t[i] + hold_s)
        if end <= len(t) - 1 and ok[i:end + 1].all():
            return float(t[i])
    return None


def water_exit_metrics(p, env, time, states: State, controls, final) -> dict:
    """Water-exit times, measured from the start of the thrust rise (t = 0 of the run).

    t_exit_start_s: first time the submerged volume is below half its value at the start;
    t_exit_clear_s: first time nothing is submerged; t_vertical_flight_s: first time from which
    the nose stays within 15 deg of vertical with body rates below 0.5 rad/s for 1 s.
    """
    t = np.asarray(time)
    vol = np.asarray(_submerged_volumes(p, env, states, jnp.asarray(t)))
    first = lambda mask: float(t[np.argmax(mask)]) if np.any(mask) else None
    R = attitude_of(np.asarray(states.quat_be))[1]
    nose_up = np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    rates = np.linalg.norm(np.asarray(states.omega_b), axis=-1)
    vertical = (np.abs(nose_up - np.pi / 2) < VERTICAL_TOLERANCE) & (rates < VERTICAL_RATE)
    z = np.asarray(states.position_e)[:, 2]
    return {"t_exit_start_s": first(vol < 0.5 * vol[0]), "t_exit_clear_s": first(vol <= 1e-12),
            "t_vertical_flight_s": first_time_held(t, vertical, VERTICAL_HOLD_S),
            "floating_submerged_volume_m3": float(vol[0]), "max_cg_height_m": float(z.max()),
            "final_nose_up_deg": float(np.degrees(nose_up[-1])), "final_cg_height_m": float(z[-1])}

def _hover_state(p, env, height=3.0):
    # hovering in the tail-sitter attitude (nose up), rotors at the speed that holds the weight

    duty = throttle_for(make_allocation(p, FLIGHT), jnp.full(p.rotors.diameter.shape[0], float(p.mass * env.gravity) / 2))
    w, _ = steady_state(p.rotors, p.battery, duty, float(env.rho_air))
    return make_state((0.0, 0.0, height), (0.0, -0.5 * np.pi, 0.0), rotor_speed=tuple(np.asarray(w)))


def supervisor_report(inputs, time, ctrl_states) -> ControllerReport:
    """ControllerReport of a supervised run: the mode per step and the log of mode changes."""
    log = mode_log(time, ctrl_states)
    entries = {}
    for entry in log:  # the first time each mode was entered (the start mode at the start)
        if entry["from"] != entry["to"]:
            entries.setdefault(f"t_{entry['to'].replace('-', '_')}_s", entry["time_s"])
    axis = np.asarray(ctrl_states.hover.thrust_axis)[-1]  # asked for by the hover loop's last call
    metrics = {"mode_log": log, "final_mode": log[-1]["to"], **entries,
               "final_thrust_axis_up_deg": float(np.degrees(np.arcsin(np.clip(axis[2], -1.0, 1.0))))}
    return ControllerReport({"mode_index": np.asarray(ctrl_states.mode, np.float64)}, metrics, {})


def water_entry_metrics(p, env, time, states: State, controls, final) -> dict:
    """How the vehicle ended: submerged volume, depth reached, speed."""
    t = np.asarray(time)
    vol = np.asarray(_submerged_volumes(p, env, states, jnp.asarray(t)))
    z = np.asarray(states.position_e)[:, 2]
    return {"final_submerged_volume_m3": float(vol[-1]), "weight_equivalent_volume_m3": float(p.mass / env.rho_water),
            "min_cg_height_m": float(z.min()), "final_cg_height_m": float(z[-1]),
            "final_speed_mps": float(np.linalg.norm(np.asarray(final.velocity_b)))}


# The paper's Fig. 1 mission (blueprint): (a) vertical take-off from a platform, (b) an aerial
# leg in level flight, (c) back to hover and into the water, (e) flapping-wing swimming,
# (f) belly-sitter water exit, (g) climb away. The platform is not a contact model: the run
# starts at lift-off, the CG BLUEPRINT_PLATFORM_M above the water, nose up, rotors at hover speed.
BLUEPRINT_PLATFORM_M = 1.4  # m, CG height at lift-off (platform top about 1 m above the water)
BLUEPRINT_ALTITUDE_M = 10.0  # m, altitude of the aerial leg
BLUEPRINT_SPEED_MPS = 24.0  # m/s, airspeed of the aerial leg (trimmable from 18 m/s, docs/flight.md)
BLUEPRINT_PLAN = (  # (mode, planned time s[, hover set-point m or None[, climb m]])
    ("hover", 4.0, (0.0, 0.0, BLUEPRINT_ALTITUDE_M)),  # (a) take off and climb
    ("transition", 0.0),
    ("level-flight", 6.0),  # (b)
    ("transition", 0.0),
    ("hover", 2.0),
    ("water-entry", 0.0),  # (c)
    ("floating", 2.0),
    ("flapping-swimming", 10.0),  # (e)
    ("floating", 2.0),
    ("water-exit", 0.0),  # (f)
    ("hover", 0.0, None, 3.0),  # (g) climb away
)
BLUEPRINT_DESCENT_MPS = 1.5  # m/s, sink rate of the landing set-point
BLUEPRINT_DURATION_S = 62.0  # s


def _blueprint_inputs(p, vectored=None):
    return plan_inputs(exit_inputs(p, FLIGHT), BLUEPRINT_PLAN,
                       transition=transition_inputs(p, FLIGHT, BLUEPRINT_SPEED_MPS, BLUEPRINT_ALTITUDE_M),
                       # the schedule as long as the flapping scenarios' (one compiled rollout for all)
                       cpg=cpg_inputs(CPG, ((0.0, "forward"),), length=len(CPG_TRANSITIONS)),
                       vectored=vectored, descent_rate=BLUEPRINT_DESCENT_MPS)


_TEMPLATES: dict = {}
_TEMPLATE_LOCK = threading.Lock()


def shared_template(p: VehicleParams):
    """Supervisor inputs with every mode's controller inputs: the blueprint's, and the vectored
    run's pilot script. ``zspuffin reproduce`` runs every scenario as a Supervisor
    with inputs of this structure (control/supervisor.supervised), so that one compiled rollout
    serves them all. Made once per vehicle (cached by the parameters' values)."""
    leaves, treedef = jax.tree.flatten(p)
    digest = hashlib.sha256()
    for x in map(np.asarray, leaves):
        digest.update(f"{x.shape}{x.dtype.str}".encode())
        digest.update(x.tobytes())
    key = (treedef, digest.hexdigest())
    with _TEMPLATE_LOCK:
        if key not in _TEMPLATES:
            try:
                _TEMPLATES[key] = _blueprint_inputs(p, vectored_inputs(VECTORED, vectored_profile(p)))
            except ValueError as e:  # (e.g. no level-flight trim): remembered, not tried again
                _TEMPLATES[key] = e
        if isinstance(_TEMPLATES[key], ValueError):
            raise _TEMPLATES[key]
        return _TEMPLATES[key]


def _blueprint_state(p, env):
    return _hover_state(p, env, BLUEPRINT_PLATFORM_M)


def blueprint_metrics(p, env, time, states: State, controls, final) -> dict:
    """How the mission ended: height, speed and attitude at the end, the lowest height flown."""
    z = np.asarray(states.position_e)[:, 2]
    R = attitude_of(np.asarray(final.quat_be))[1]
    return {"final_cg_height_m": float(z[-1]), "final_speed_mps": float(np.linalg.norm(np.asarray(final.velocity_b))),
            "final_nose_up_deg": float(np.degrees(np.arcsin(np.clip(R[2, 0], -1.0, 1.0)))),
            "final_rate_radps": float(np.linalg.norm(np.asarray(final.omega_b))),
            "distance_flown_m": float(np.asarray(states.position_e)[:, 0].max()),
            "sim_time_s": float(np.asarray(time)[-1] - np.asarray(time)[0])}


HOVER_ATTITUDE_TOLERANCE_DEG = 15.0  # deg, stable hover: the nose's elevation within this of the thrust axis asked for


def ends_in_stable_hover(m: dict) -> bool:
    """The blueprint's end criterion on its metrics: the nose's elevation within 15 deg of the
    thrust axis' the hover loop asks for (``final_thrust_axis_up_deg``: vertical in calm air; a
    vehicle holding its point in a wind must lean into it, 14-17 deg in 5 m/s), speed below
    0.5 m/s, body rates below 0.5 rad/s, the CG above 1 m (above the water). Without the asked
    axis (a run not under the supervisor) the nose within 15 deg of vertical."""
    asked = m.get("final_thrust_axis_up_deg", 90.0)
    return (abs(m["final_nose_up_deg"] - asked) < HOVER_ATTITUDE_TOLERANCE_DEG and m["final_speed_mps"] < 0.5
            and m["final_rate_radps"] < 0.5 and m["final_cg_height_m"] > 1.0)


def blueprint_combine(m: dict) -> dict:
    """mission_complete: the run lasted its whole duration (a failed run is cut short), every
    step of the plan was entered in order, and it ends in stable hover (``ends_in_stable_hover``)."""
    changes = [e["to"] for e in m["mode_log"][1:] if e["from"] != e["to"]]
    planned = [s[0] for s in BLUEPRINT_PLAN]
    hovering = ends_in_stable_hover(m)
    whole = m["sim_time_s"] >= BLUEPRINT_DURATION_S - 0.02
    return {**m, "mission_complete": bool(whole and changes == planned[1:] and hovering)}


FLAPPING_STEADY_FROM_S = 5.0  # s: after the CPG's amplitude has built up and the speed has settled
FLAPPING_TESTS = (  # (scenario, gait, description): the paper's flapping tests, 2 pi f = 15 rad/s, R = 0.5 rad
    ("flapping-test1", "forward", "forward swimming at the surface, all three wings in phase, X = 0 (test 1)"),
    ("flapping-test2", "forward-antiphase", "as test 1 with W3 in anti-phase, phi_1 = phi_2 = -phi_3 (test 2)"),
    ("flapping-yaw-x1", "yaw-w1", "yaw swimming, X_1 = pi/2 (test 3)"),
    ("flapping-yaw-x2", "yaw-w2", "yaw swimming, X_2 = pi/2 (test 3)"),
)


STATIC_THRUST_HEIGHT_M = 10.0  # the stand stands well clear of the water


def _static_thrust_state(p, env):
    return level_state(p, STATIC_THRUST_HEIGHT_M)


def _full_throttle(p):
    return Controls(wing_angle_rad=jnp.zeros(3), throttle=jnp.ones(p.rotors.diameter.shape[0]))


def static_thrust_metrics(p, env, time, states: State, controls, final) -> dict:
    """The rotors' thrust, speed and the pack's voltage at the end of the run (on the stand)."""
    last = jax.tree.map(lambda a: a[-1], controls)
    _, _, out = rotor_outputs(p, env, final, last, float(np.asarray(time)[-1]))
    return {"total_thrust_n": float(np.sum(np.asarray(out.thrust))),
            "rotor_speed_rpm": float(np.mean(np.asarray(final.rotor_speed)) * 60 / (2 * np.pi)),
            "battery_voltage_v": float(np.asarray(out.battery_voltage))}


def _flapping_scenario(name, gait, description):
    schedule = ((0.0, gait),)
    return Scenario(name, f"floating at the surface, the CPG flaps the wings: {description}", 20.0, _floating_state,
                    _CPG_CONTROLLER, lambda p: cpg_inputs(CPG, schedule, length=len(CPG_TRANSITIONS)),  # shares
                    # cpg-transitions' compilation
                    swim_metrics(FLAPPING_STEADY_FROM_S, yaw=gait.startswith("yaw")))


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        Scenario("drop", "released level, 1 m above calm water, at rest: splashes down and settles floating",
                 20.0, _drop_state, Hold(), lambda p: zero_controls(p.rotors.diameter.shape[0]), floating_metrics),
        Scenario("release-submerged", "released level at 0.5 m depth (CG), at rest: rises, surfaces and floats",
                 20.0, _submerged_state, Hold(), lambda p: zero_controls(p.rotors.diameter.shape[0]), floating_metrics),
        Scenario("cpg-transitions", "floating at the surface, the CPG drives the wings through every gait of "
                 "Table II, switching at arbitrary phases: theta and its rate stay continuous",
                 12.0, _floating_state, _CPG_CONTROLLER, lambda p: cpg_inputs(CPG, CPG_TRANSITIONS), attitude_metrics,
                 cpg_report(CPG_TRANSITIONS, _CPG_CONTROLLER)),
        Scenario("vectored-propulsion", "floating at the surface, the pilot script runs the rotors under water through "
                 "the mixer: throttle up, dive, level off, stick centred; speed and attitude over the steady part",
                 8.0, _floating_state, VectoredController(), _vectored_inputs,
                 vectored_metrics(VECTORED_STEADY_FROM_S, VECTORED_TIMED_DISTANCE_M), vectored_report),
        Scenario("water-exit", "belly-sitter take-off: floating, W1 and W2 at their extreme tilt, thrust up; the "
                 "vehicle pitches up out of the water and the hover controller holds it in vertical flight",
                 8.0, _exit_state, WaterExitController(), lambda p: exit_inputs(p, FLIGHT), water_exit_metrics),
        Scenario("water-entry", "hovering 3 m above calm water in the tail-sitter attitude, the supervisor lands: "
                 "the set-point sinks, the rotors are cut near the surface, the vehicle drops in and floats",
                 8.0, _hover_state, Supervisor(),
                 lambda p: supervisor_inputs(exit_inputs(p, FLIGHT), hover_time=1.0, start_mode="hover"),
                 water_entry_metrics, supervisor_report),
        Scenario("static-thrust", "on a test stand in still air, both rotors at full throttle (wings at zero, thrust "
                 "along x_b) for 3 s: the rotors' static thrust at the pack's loaded voltage",
                 3.0, _static_thrust_state, Hold(), _full_throttle, static_thrust_metrics, mount="fixed"),
        *[_flapping_scenario(*spec) for spec in FLAPPING_TESTS],
        Scenario("blueprint", "the paper's Fig. 1 mission: vertical take-off from a platform, a level-flight leg, "
                 "back to hover and into the water, flapping-wing swimming, belly-sitter water exit, climb away",
                 BLUEPRINT_DURATION_S, _blueprint_state, Supervisor(), _blueprint_inputs, blueprint_metrics,
                 supervisor_report,
                 blueprint_combine),
    ]
}


def get(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
