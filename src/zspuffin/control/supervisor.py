"""Mode supervisor: which controller runs, when modes change, and why.

Modes (the paper's operating modes): floating, water-exit, hover, transition, level-flight,
water-entry, vectored-swimming, flapping-swimming. The supervisor flies a *mission plan*: a
sequence of steps, each a mode with a planned time (s) and, for hover, a position set-point.
It moves on to the next step when the current one is done and its planned time is over:

    floating           done at once (waits its planned time)
    water-exit         done when vertical flight (the nose on the thrust axis hover control asks
                       for: vertical in calm air, leaning into a wind) has been held ``vertical_hold`` s (a lost exit,
                       the nose back below ``exit_retry_pitch`` near the surface after the
                       hand-over, begins again: rotors off for ``exit_retry_wait`` s, logged;
                       from its back the vehicle exits mirrored, and hovers turned by pi)
    hover              done at once (its set-point: the step's position, NaN: where it began)
    transition         from hover: done when level flight is reached (pitch-over);
                       from level flight: done when hovering again (pitch-up)
    level-flight       done at once (flies the transition inputs' trim speed and altitude)
    water-entry        done when the CG is under the surface (the rotors are cut once the CG
                       is within ``touch_height`` of it: an event of its own in the log)
    vectored-swimming  done at once (the pilot profile, its times from the step's start)
    flapping-swimming  done at once (the CPG gait schedule, its times from the step's start)

The last step lasts until the run ends. What each mode commands: floating: rotors off, wings
neutral; water-exit: :class:`WaterExitController`; hover: :class:`HoverController`
(the loops' integrators carry over from the mode before); transition and level flight:
:class:`TransitionController`; water-entry: hover control with the set-point sinking at
``descent_rate``, then rotors off and wings neutral so that the vehicle drops in; the two
swimming modes: :class:`VectoredController` and :class:`CPGController`, started afresh.
Every change is recorded with its time and a reason code (``REASONS``); :func:`mode_log`
turns a run's controller states into the log.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..core.frames import R_from_quat
from ..core.types import Controls, pytree
from ..sim import Hold, check_controller_rate
from .flight import (
    HOVER_AGAIN,
    LEVEL_PHASE,
    PITCH_OVER,
    ExitInputs,
    ExitState,
    HoverController,
    HoverState,
    TransitionController,
    WaterExitController,
    airspeed,
    heading_after_exit,
    jax_tree_where,
)
from .gaits import CPGController
from .vectored import VectoredController

MODES = ("floating", "water-exit", "hover", "transition", "level-flight", "water-entry", "vectored-swimming",
         "flapping-swimming")
FLOATING, WATER_EXIT, HOVER, TRANSITION, LEVEL, WATER_ENTRY, VECTORED, FLAPPING = range(len(MODES))
REASONS = ("start", "planned time over", "vertical flight held", "level flight reached", "hovering again",
           "CG below the touch-down height: rotors off", "CG under the surface",
           "aborted: below the abort height", "aborted: slower than the abort speed",
           "water exit lost: rotors off, retried")
(START, TIME_OVER, VERTICAL_HELD, LEVEL_REACHED, HOVERING_AGAIN, ROTORS_OFF, UNDER_SURFACE, ABORT_LOW,
 ABORT_SLOW, EXIT_RETRY) = range(len(REASONS))


# a level leg is aborted below this CG height (the blueprint flies at 10 m; the pitch-up back to hover
# loses under 2 m, docs/flight.md) or below this share of its trim speed (the level trims end at 18 m/s of 24)
ABORT_HEIGHT_M = 3.0
ABORT_SPEED_FRACTION = 0.5
# a water exit is lost when, after hover control took over, the nose falls back below this pitch with
# the CG still this near the surface (seen in wind and waves: it skims across the water, thrust level);
# the rotors are cut, and after the wait it starts again from floating
EXIT_RETRY_PITCH_RAD = float(np.radians(30.0))
EXIT_RETRY_HEIGHT_M = 1.0
EXIT_RETRY_WAIT_S = 2.0


@pytree
class SupervisorInputs:
    """The mission plan and the controllers' inputs (transition, vectored and CPG inputs may be
    None when the plan has no such mode)."""

    exit: ExitInputs
    plan_modes: jnp.ndarray  # (K,) int, MODES indices of the plan's steps
    plan_times: jnp.ndarray  # (K,) s, planned time of each step (the least it lasts)
    plan_positions: jnp.ndarray  # (K, 3) m, hover set-point of each step (NaN: where the step began)
    plan_climbs: jnp.ndarray  # (K,) m, added to the height of the step's hover set-point
    plan_length: jnp.ndarray  # int, steps in the plan: the arrays' rows after these (padding) are never flown
    descent_rate: jnp.ndarray  # m/s, sink rate of the landing set-point
    touch_height: jnp.ndarray  # m, CG height at which the rotors are cut
    vertical_tolerance: jnp.ndarray  # rad, the nose within this of the thrust axis hover control asks for (vertical in calm air) counts as vertical flight
    vertical_rate: jnp.ndarray  # rad/s, ... with body rates below this
    vertical_hold: jnp.ndarray  # s, ... held this long
    abort_height: jnp.ndarray  # m, level flight with the CG below this height is aborted: the pitch-up back to hover begins
    abort_speed: jnp.ndarray  # m/s, ... and so is level flight slower than this
    exit_retry_pitch: jnp.ndarray  # rad, a water exit whose nose falls below this after the hand-over ...
    exit_retry_height: jnp.ndarray  # m, ... with the CG below this height is lost: rotors off, and again
    exit_retry_wait: jnp.ndarray  # s, ... after this wait
    transition: object = None  # TransitionInputs
    vectored: object = None  # VectoredInputs
    cpg: object = None  # CPGInputs


def plan_inputs(exit_in: ExitInputs, plan, transition=None, vectored=None, cpg=None, descent_rate=0.6,
                touch_height=0.4, vertical_tolerance=np.radians(15.0), vertical_rate=0.5,
                vertical_hold=0.5, length: int | None = None, abort_height=ABORT_HEIGHT_M,
                abort_speed_fraction=ABORT_SPEED_FRACTION, exit_retry_pitch=EXIT_RETRY_PITCH_RAD,
                exit_retry_height=EXIT_RETRY_HEIGHT_M, exit_retry_wait=EXIT_RETRY_WAIT_S) -> SupervisorInputs:
    """Supervisor inputs from a plan ``[(mode name, planned time s[, (x, y, z) m or None[, climb m]]), ...]``.

    The position (hover steps only) is the set-point; without it (or None), the point where
    the step began; ``climb`` is added to its height. ``length`` pads the plan's arrays to that
    many rows (copies of the last step, never flown), so that plans of different lengths share
    one compiled rollout. A level-flight step going wrong is aborted (the transition after it, the
    pitch-up back to hover, begins at once): the CG below ``abort_height`` m, or the speed below
    ``abort_speed_fraction`` of the level trim's. A water exit whose nose falls back below
    ``exit_retry_pitch`` (rad) after hover control took over, with the CG below
    ``exit_retry_height`` m, is lost: the rotors stop and it begins again after ``exit_retry_wait`` s.
    Raises ValueError for an unknown mode, a
    negative time, a mode whose controller inputs are missing, a step the vehicle cannot be in after the one before, or a
    ``length`` shorter than the plan. Build SupervisorInputs here (its fields may change).
    """
    if not plan:
        raise ValueError("the mission plan is empty")
    modes, times, positions, climbs = [], [], [], []
    for i, step in enumerate(plan):
        if not 2 <= len(step) <= 4:
            raise ValueError(f"plan step {i}: expected (mode, time s[, (x, y, z) or None[, climb m]]), got {step!r}")
        name, dur = step[0], float(step[1])
        if name not in MODES:
            raise ValueError(f"plan step {i}: unknown mode {name!r}; known: {', '.join(MODES)}")
        if not (math.isfinite(dur) and dur >= 0.0):
            raise ValueError(f"plan step {i} ({name}): planned time {step[1]!r} must be >= 0 s")
        given = len(step) >= 3 and step[2] is not None
        pos = np.asarray(step[2], float) if given else np.full(3, np.nan)
        climb = float(step[3]) if len(step) == 4 else 0.0
        bad_pos = given and (pos.shape != (3,) or not np.all(np.isfinite(pos)))
        if (given or climb) and (name != "hover" or bad_pos or not math.isfinite(climb)):
            raise ValueError(f"plan step {i} ({name}): a set-point (x, y, z) m or a climb is for hover steps only")
        needs = {"transition": transition, "level-flight": transition, "vectored-swimming": vectored,
                 "flapping-swimming": cpg}
        if name in needs and needs[name] is None:
            raise ValueError(f"plan step {i} ({name}): no controller inputs for this mode were given")
        modes.append(MODES.index(name))
        times.append(dur)
        positions.append(pos)
        climbs.append(climb)
    for i in range(1, len(modes)):
        a, b = MODES[modes[i - 1]], MODES[modes[i]]
        if b not in _NEXT[a]:
            raise ValueError(f"plan step {i}: {b} cannot follow {a} (after {a}: {', '.join(_NEXT[a])})")
    names = [MODES[m] for m in modes]
    if names[0] in ("transition", "level-flight"):
        raise ValueError(f"plan step 0 ({names[0]}): a plan starts floating, hovering or swimming")
    for i, name in enumerate(names):
        if name == "transition":  # hover -> transition -> level flight, or level flight -> transition -> hover
            after = names[i + 1] if i + 1 < len(names) else None
            want = {"hover": "level-flight", "level-flight": "hover"}[names[i - 1]]
            if after != want:
                raise ValueError(f"plan step {i} (transition): after {names[i - 1]} it must lead to {want}")
    f = lambda v: jnp.asarray(v, jnp.float64)
    abort_speed = 0.0 if transition is None else abort_speed_fraction * float(transition.level.trim_speed)
    arrays = SupervisorInputs(exit_in, jnp.asarray(modes, jnp.int32), f(times), f(np.stack(positions)), f(climbs),
                              jnp.asarray(len(modes), jnp.int32), f(descent_rate), f(touch_height),
                              f(vertical_tolerance), f(vertical_rate), f(vertical_hold), f(abort_height),
                              f(abort_speed), f(exit_retry_pitch), f(exit_retry_height), f(exit_retry_wait),
                              transition, vectored, cpg)
    return arrays if length is None else pad_plan(arrays, length)


def pad_plan(inputs: SupervisorInputs, length: int) -> SupervisorInputs:
    """``inputs`` with the plan's arrays padded to ``length`` rows (copies of the last row); on
    the host (concrete arrays, not inside jit)."""
    k = inputs.plan_modes.shape[0]
    if length < k:
        raise ValueError(f"a plan of {k} steps cannot be padded to {length}")
    pad = lambda a: jnp.asarray(np.concatenate([np.asarray(a), np.repeat(np.asarray(a)[-1:], length - k, axis=0)]))
    return dataclasses.replace(inputs, plan_modes=pad(inputs.plan_modes), plan_times=pad(inputs.plan_times),
                               plan_positions=pad(inputs.plan_positions), plan_climbs=pad(inputs.plan_climbs))


_NEXT = {  # which mode may follow which in a plan
    "floating": ("water-exit", "vectored-swimming", "flapping-swimming"),
    "water-exit": ("hover",),
    "hover": ("transition", "water-entry"),
    "transition": ("level-flight", "hover"),
    "level-flight": ("transition",),
    "water-entry": ("floating",),
    "vectored-swimming": ("floating", "flapping-swimming"),
    "flapping-swimming": ("floating", "vectored-swimming"),
}


def supervisor_inputs(exit_in: ExitInputs, takeoff_time=1.0, hover_time=3.0, descent_rate=0.6, touch_height=0.4,
                      vertical_tolerance=np.radians(15.0), vertical_rate=0.5, vertical_hold=0.5,
                      start_mode="floating") -> SupervisorInputs:
    """The vertical cycle: (floating until ``takeoff_time``, water exit,) hover ``hover_time``
    s, water entry, floating; from ``start_mode`` "floating" or "hover"."""
    plan = [("floating", takeoff_time), ("water-exit", 0.0)] if start_mode == "floating" else []
    if start_mode not in ("floating", "hover"):
        raise ValueError(f"start_mode {start_mode!r}: only 'floating' or 'hover'")
    plan += [("hover", hover_time), ("water-entry", 0.0), ("floating", 0.0)]
    return plan_inputs(exit_in, plan, descent_rate=descent_rate, touch_height=touch_height,
                       vertical_tolerance=vertical_tolerance, vertical_rate=vertical_rate, vertical_hold=vertical_hold)


@pytree
class SupervisorState:
    step: jnp.ndarray  # int, index into the plan
    mode: jnp.ndarray  # int, index into MODES
    reason: jnp.ndarray  # int, index into REASONS of the last change
    t_mode: jnp.ndarray  # s, when the current step began
    t_vertical: jnp.ndarray  # s, since when the vehicle has been in vertical flight (NaN: not)
    cut: jnp.ndarray  # bool, rotors cut during water entry
    target: jnp.ndarray  # (3,) m, hover set-point
    heading: jnp.ndarray  # rad, yaw of the nose when the water exit began (hover keeps it, plus pi after an exit from the back); the plan's before
    exit: ExitState
    hover: HoverState
    retries: jnp.ndarray  # int, water exits lost and begun again
    transition: object  # TransitionState (None without transition inputs)
    vectored: object
    cpg: object


@dataclasses.dataclass(frozen=True)
class Supervisor:
    """The mission state machine of the module docstring (runs at ``dt``, s). The first step
    begins at t = 0: roll out from t0 = 0."""
    dt: float = 0.01

    def check_ctrl_dt(self, ctrl_dt: float):
        HoverController(self.dt).check_ctrl_dt(ctrl_dt)

    @staticmethod
    def with_wind(inputs: SupervisorInputs, wind_e) -> SupervisorInputs:
        """``inputs`` whose level-flight and transition loops know the wind ``wind_e`` (3,) m/s
        (an estimator's: ``Sensed`` hands its estimate over at every call)."""
        if inputs.transition is None:
            return inputs
        return dataclasses.replace(inputs, transition=TransitionController.with_wind(inputs.transition, wind_e))

    def _subs(self):
        return TransitionController(self.dt), VectoredController(), CPGController(self.dt)

    def init(self, inputs: SupervisorInputs, state):
        dt = state.velocity_b.dtype
        tc, vc, cc = self._subs()
        sub = lambda ctrl, inp: None if inp is None else ctrl.init(inp, state)
        return SupervisorState(jnp.zeros((), jnp.int32), inputs.plan_modes[0].astype(jnp.int32),
                               jnp.zeros((), jnp.int32), jnp.zeros((), dt), jnp.full((), jnp.nan, dt),
                               jnp.zeros((), bool), self._target(inputs, 0, state.position_e),
                               jnp.asarray(inputs.exit.hover.heading, dt), WaterExitController(self.dt).init(inputs.exit, state),
                               HoverController(self.dt).init(inputs.exit.hover, state), jnp.zeros((), jnp.int32),
                               sub(tc, inputs.transition), sub(vc, inputs.vectored), sub(cc, inputs.cpg))

    @staticmethod
    def _target(inputs, k, here):
        sp = inputs.plan_positions[k]
        return jnp.where(jnp.isnan(sp), here, sp) + jnp.stack([0.0, 0.0, 1.0]) * inputs.plan_climbs[k]

    def __call__(self, inputs: SupervisorInputs, cs: SupervisorState, t, state):
        tc, vc, cc = self._subs()
        R = R_from_quat(state.quat_be)
        nose_up = jnp.arcsin(jnp.clip(R[2, 0], -1.0, 1.0))
        # vertical flight: the nose within the tolerance of the thrust axis hover control asks for
        # (vertical in calm air; leaning into a wind, which it must to hold its point) and the rates low
        off_axis = jnp.arccos(jnp.clip(jnp.dot(R[:, 0], cs.exit.hover.thrust_axis), -1.0, 1.0))
        vertical = (off_axis < inputs.vertical_tolerance) & (jnp.linalg.norm(state.omega_b) < inputs.vertical_rate)
        t_vert = jnp.where(vertical, jnp.where(jnp.isnan(cs.t_vertical), t, cs.t_vertical), jnp.nan)
        z = state.position_e[2]
        k, mode = cs.step, cs.mode
        last = inputs.plan_length - 1
        prev_mode = inputs.plan_modes[jnp.maximum(k - 1, 0)]
        tr_phase = cs.transition.phase if cs.transition is not None else jnp.zeros((), jnp.int32)
        # ---- is the current step done? (then, its planned time over, the next one begins)
        cut = cs.cut | ((mode == WATER_ENTRY) & (z < inputs.touch_height))
        # (times compare with half a control step to spare: a planned time rounds to the nearest
        # step, and the decision does not hang on the last bit of t)
        half = 0.5 * self.dt
        conds = [mode == WATER_EXIT, mode == TRANSITION, mode == WATER_ENTRY]
        done = jnp.select(conds, [(cs.exit.phase == 1) & (t - t_vert >= inputs.vertical_hold - half),
                                  jnp.where(prev_mode == HOVER, tr_phase == LEVEL_PHASE, tr_phase == HOVER_AGAIN),
                                  cut & (z < 0.0)], True)
        why = jnp.select(conds, [VERTICAL_HELD, jnp.where(prev_mode == HOVER, LEVEL_REACHED, HOVERING_AGAIN),
                                 UNDER_SURFACE], TIME_OVER)
        # a level leg going wrong (too low, too slow) ends before its planned time: the pitch-up follows
        low = z < inputs.abort_height
        slow = (jnp.linalg.norm(state.velocity_b) if inputs.transition is None
                else airspeed(inputs.transition.level, state, R)) < inputs.abort_speed
        time_over = t - cs.t_mode >= inputs.plan_times[k] - half
        abort = (mode == LEVEL) & (low | slow) & ~time_over
        why = jnp.where(abort, jnp.where(low, ABORT_LOW, ABORT_SLOW), why)
        advance = done & (time_over | abort) & (k < last)
        k_new = jnp.where(advance, k + 1, k)
        new_mode = inputs.plan_modes[k_new]
        reason = jnp.where(advance, why, cs.reason)
        reason = jnp.where((mode == WATER_ENTRY) & cut & ~cs.cut & ~advance, ROTORS_OFF, reason)
        t_mode = jnp.where(advance, t, cs.t_mode)
        entering = lambda m: advance & (new_mode == m)
        # hover set-point: the step's, or where it began; after a pitch-up, the transition's own
        here = state.position_e
        if cs.transition is not None:
            here = jnp.where(mode == TRANSITION, cs.transition.target, here)
        here_sp = self._target(inputs, k_new, here)
        target = jnp.where(entering(HOVER) | entering(WATER_ENTRY), here_sp, cs.target)
        cut = jnp.where(advance, False, cut)
        # ---- the controllers (all evaluated, the mode's selected)
        # the water exit (and hover after it) keeps the heading the vehicle has when it begins
        psi = jnp.arctan2(R[1, 0], R[0, 0])
        heading = jnp.where(entering(WATER_EXIT), psi, cs.heading)
        exit_in = dataclasses.replace(inputs.exit, hover=dataclasses.replace(inputs.exit.hover, heading=heading))
        exit_state = jax_tree_where(entering(WATER_EXIT), WaterExitController(self.dt).init(exit_in, state), cs.exit)
        exit_state = dataclasses.replace(exit_state, t_start=jnp.where(entering(WATER_EXIT), t, exit_state.t_start))
        # a water exit gone wrong (the nose back down at the surface after the hand-over) starts again:
        # rotors off (the throttle ramp begins exit_retry_wait from now), from floating
        lost = ((mode == WATER_EXIT) & ~advance & (cs.exit.phase == 1) & (nose_up < inputs.exit_retry_pitch)
                & (z < inputs.exit_retry_height))
        again = WaterExitController(self.dt).init(exit_in, state)
        again = dataclasses.replace(again, t_start=jnp.asarray(t + inputs.exit_retry_wait, again.t_start.dtype))
        exit_state = jax_tree_where(lost, again, exit_state)
        reason = jnp.where(lost, EXIT_RETRY, reason)
        es_new, u_exit = WaterExitController(self.dt)(exit_in, exit_state, t, state)
        es = jax_tree_where(new_mode == WATER_EXIT, es_new, exit_state)
        # hover continues from the loops of the mode before (water exit or the transition)
        hover_state = jax_tree_where(entering(HOVER) & (mode == WATER_EXIT), es.hover, cs.hover)
        if cs.transition is not None:
            hover_state = jax_tree_where(entering(HOVER) & (mode == TRANSITION), cs.transition.hover, hover_state)
        sink = jnp.where(new_mode == WATER_ENTRY, inputs.descent_rate * (t - t_mode), 0.0)
        sp = target - jnp.stack([0.0, 0.0, 1.0]) * sink
        # after an exit from the back, the belly faces the other way: the heading held from then is turned by pi
        flown = heading_after_exit(exit_in.hover.heading, es.side)
        hover_in = dataclasses.replace(exit_in.hover, times=exit_in.hover.times[:1], positions=sp[None, :],
                                       heading=flown)
        hs_new, u_hover = HoverController(self.dt)(hover_in, hover_state, t, state)
        flying = (new_mode == HOVER) | ((new_mode == WATER_ENTRY) & ~cut)
        hs = jax_tree_where(flying, hs_new, hover_state)
        n = state.rotor_speed.shape[0]
        dtype = state.velocity_b.dtype
        u_off = Controls(wing_angle_rad=jnp.zeros((3,), dtype), throttle=jnp.zeros((n,), dtype))  # floating, cut
        u = jax_tree_where(new_mode == WATER_EXIT, u_exit, jax_tree_where(flying, u_hover, u_off))
        ts = cs.transition
        if ts is not None:  # transition and level flight
            start_over = entering(TRANSITION) & (mode == HOVER)
            ts = dataclasses.replace(
                ts, phase=jnp.where(start_over, PITCH_OVER, ts.phase).astype(jnp.int32),
                t_phase=jnp.where(start_over, t, ts.t_phase), nose0=jnp.where(start_over, nose_up, ts.nose0),
                z_int=jnp.where(start_over, 0.0, ts.z_int),
                hover=jax_tree_where(start_over, cs.hover, ts.hover))
            # the pitch-up begins with a transition step that follows level flight; both fly the
            # heading the hover before them held (the plan's, or the vehicle's since a water exit)
            after_level = (new_mode == TRANSITION) & (inputs.plan_modes[jnp.maximum(k_new - 1, 0)] == LEVEL)
            tr_in = dataclasses.replace(inputs.transition,
                                        hover=dataclasses.replace(inputs.transition.hover, heading=flown),
                                        level=dataclasses.replace(inputs.transition.level, heading=flown),
                                        start=jnp.full_like(t, jnp.inf),
                                        back_start=jnp.where(after_level, t - 1.0, jnp.inf))
            ts_new, u_tr = tc(tr_in, ts, t, state)
            active = (new_mode == TRANSITION) | (new_mode == LEVEL)
            ts = jax_tree_where(active, ts_new, ts)
            u = jax_tree_where(active, u_tr, u)
        vs = cs.vectored
        if vs is not None:
            vs_new, u_vec = vc(inputs.vectored, vs, t - t_mode, state)
            vs = jax_tree_where(entering(VECTORED), vc.init(inputs.vectored, state), jax_tree_where(
                new_mode == VECTORED, vs_new, vs))
            u = jax_tree_where(new_mode == VECTORED, u_vec, u)
        ps = cs.cpg
        if ps is not None:
            ps = jax_tree_where(entering(FLAPPING), cc.init(inputs.cpg, state), ps)
            ps_new, u_cpg = cc(inputs.cpg, ps, t - t_mode, state)
            ps = jax_tree_where(new_mode == FLAPPING, ps_new, ps)
            u = jax_tree_where(new_mode == FLAPPING, u_cpg, u)
        return SupervisorState(k_new.astype(jnp.int32), new_mode.astype(jnp.int32), reason.astype(jnp.int32), t_mode,
                               t_vert, cut, target, heading, es, hs, cs.retries + lost.astype(jnp.int32), ts, vs,
                               ps), u


def mode_log(time, ctrl_states: SupervisorState) -> list[dict]:
    """Every mode change of a run: time (s), from, to and reason."""
    t = np.asarray(time)
    steps = np.asarray(ctrl_states.step)
    modes = np.asarray(ctrl_states.mode)
    reasons = np.asarray(ctrl_states.reason)
    cut = np.asarray(ctrl_states.cut)
    retries = np.asarray(ctrl_states.retries)
    t_mode = np.asarray(ctrl_states.t_mode)
    # row i holds the state after the controller call at t[i - 1]: a change happened at that call
    log = [{"time_s": float(t[0]), "from": None, "to": MODES[int(modes[0])], "reason": REASONS[START]}]
    for i in range(1, len(t)):
        if steps[i] != steps[i - 1]:
            log.append({"time_s": float(t_mode[i]), "from": MODES[int(modes[i - 1])], "to": MODES[int(modes[i])],
                        "reason": REASONS[int(reasons[i])]})
        elif cut[i] and not cut[i - 1]:
            log.append({"time_s": float(t[i - 1]), "from": MODES[int(modes[i])], "to": MODES[int(modes[i])],
                        "reason": REASONS[ROTORS_OFF]})
        elif retries[i] > retries[i - 1]:
            log.append({"time_s": float(t[i - 1]), "from": MODES[int(modes[i])], "to": MODES[int(modes[i])],
                        "reason": REASONS[EXIT_RETRY]})
    return log


def _one_step_kinds(sup: "Supervisor") -> dict:
    """Controllers a one-step plan stands for: controller -> (its inputs' field, mode). A Hold
    (of zero controls: rotors off, wings neutral) is the floating mode, with no inputs."""
    _, vc, cc = sup._subs()
    return {cc: ("cpg", FLAPPING), vc: ("vectored", VECTORED), WaterExitController(sup.dt): ("exit", WATER_EXIT),
            Hold(): (None, FLOATING)}


def can_supervise(controller, ctrl_dt: float) -> bool:
    """Whether :func:`supervised` can take ``controller`` (its kind and rate) at ``ctrl_dt``: a
    cheap check before making a template."""
    sup = Supervisor()
    if controller != sup and controller not in _one_step_kinds(sup):
        return False
    try:
        check_controller_rate(sup, ctrl_dt)
    except ValueError:
        return False
    return True


def supervised(controller, inputs, template: SupervisorInputs):
    """``controller`` and its ``inputs`` as a :class:`Supervisor` whose inputs have the
    structure of ``template`` (every mode's controller inputs, a plan of the template's length),
    so that runs of different controllers share one compiled rollout.

    A :class:`CPGController`, :class:`VectoredController` or :class:`WaterExitController` (at
    the supervisor's rate) becomes a one-step plan in its mode, a :class:`~zspuffin.sim.Hold` of
    zero controls (rotors off, wings neutral) a one-step plan floating, a ``Supervisor()`` plan
    is padded and its missing controller inputs are taken from the template; the commands are
    the controller's own (the other modes' controllers run beside it, unused). Returns
    ``(supervisor inputs, own)``, ``own`` taking the supervisor's controller states to
    ``controller``'s, or None when the controller or its inputs' shapes do not fit the template.
    """
    sup = Supervisor()
    n = template.plan_modes.shape[0]
    if controller == sup:
        if inputs.plan_modes.shape[0] > n:
            return None
        fill = {k: getattr(template, k) for k in ("transition", "vectored", "cpg") if getattr(inputs, k) is None}
        new = pad_plan(dataclasses.replace(inputs, **fill), n)
        own = lambda cs: dataclasses.replace(cs, **{k: None for k in fill})  # without the borrowed modes' states
    else:
        field, mode = _one_step_kinds(sup).get(controller, (None, None))
        if mode is None or (mode == FLOATING and any(np.any(np.asarray(x) != 0) for x in jax.tree.leaves(inputs))):
            return None  # (held commands other than zero: no mode commands them)
        a = lambda v, like: jnp.asarray(v, like.dtype)  # (the template's dtypes: float32 runs too)
        t = template
        one_step = dict(plan_modes=a(np.full(n, mode), t.plan_modes), plan_times=a(np.zeros(n), t.plan_times),
                        plan_positions=a(np.full((n, 3), np.nan), t.plan_positions),
                        plan_climbs=a(np.zeros(n), t.plan_climbs), plan_length=a(1, t.plan_length))
        new = dataclasses.replace(template, **one_step, **({} if field is None else {field: inputs}))
        own = (lambda cs: ()) if field is None else (lambda cs: getattr(cs, field))  # (a Hold has no state)
    shape = lambda tree: (jax.tree.structure(tree), [(jnp.shape(a), jnp.result_type(a)) for a in jax.tree.leaves(tree)])
    return (new, own) if shape(new) == shape(template) else None
