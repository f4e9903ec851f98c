"""Gaits of the flapping wings (paper Table II), their controller file, schedules and the CPG controller.

The controller file (``controllers/zs_puffin_cpg.toml``) holds the controller rate, the wings'
neutral angles, the gains a_r, a_x, a_c, the coupling w_ij and the named gaits; every value is
``{value, unit, source[, note]}`` as in a vehicle file and is checked on loading. A problem is a
:class:`ControllerFileError` naming the file, the field and the reason.

A :class:`GaitSchedule` lists switch times and one gait per segment, stacked so that the
controller jits; :class:`CPGController` steps the CPG once per call and commands the wings to
``neutral + theta``.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..vehicle.loader import VehicleFileError, _Section, check_meta, read_toml, reraise_as
from ..core.types import Controls, pytree, replace
from .cpg import (CPGParams, CPGState, Gait, biases_from_phases, cpg_init, cpg_output, cpg_step,
                  step_change_bounds)

WINGS = ("W1", "W2", "W3")


class ControllerFileError(VehicleFileError):
    """A controller file is broken or names no such gait; the message names file, field, reason."""


def default_controller_path() -> Path:
    return Path(str(resources.files("zspuffin") / "controllers" / "zs_puffin_cpg.toml"))


@dataclasses.dataclass(frozen=True)
class ServoOutput:
    """The controller file's ``[firmware]`` section: how the firmware turns wing angles into servo
    pulses (firmware/core/zsp_servo.h). Each array has one entry per wing (W1, W2, W3)."""

    pwm_hz: float  # Hz, servo frame rate
    neutral_us: np.ndarray  # us, pulse at wing angle 0
    direction: np.ndarray  # +1 or -1
    us_per_rad: np.ndarray  # us/rad
    min_us: np.ndarray  # us
    max_us: np.ndarray  # us


def _servo_output(sec) -> ServoOutput:
    pwm = float(sec.param("pwm_frequency", "Hz", minimum=0.0, exclusive_min=True))
    neutral = sec.param("neutral_pulse", "us", (3,), minimum=0.0, exclusive_min=True)
    direction = sec.param("direction", "-", (3,))
    if not np.all(np.abs(direction) == 1.0):
        sec.fail("firmware.direction", f"each direction must be +1 or -1, got {direction.tolist()}")
    per_rad = sec.param("pulse_per_rad", "us/rad", (3,), minimum=0.0, exclusive_min=True)
    lo = sec.param("min_pulse", "us", (3,), minimum=0.0, exclusive_min=True)
    hi = sec.param("max_pulse", "us", (3,), maximum=1e6 / pwm)
    if not np.all((lo < neutral) & (neutral < hi)):
        sec.fail("firmware", f"need min_pulse < neutral_pulse < max_pulse for every servo, got "
                             f"{lo.tolist()}, {neutral.tolist()}, {hi.tolist()}")
    sec.done()
    return ServoOutput(pwm, neutral, direction, per_rad, lo, hi)


@dataclasses.dataclass(frozen=True)
class CPGConfig:
    """A loaded controller file: rate, neutral angles, gains and the named gaits (NumPy float64)."""

    file: str
    name: str
    rate_hz: float
    neutral_rad: np.ndarray  # (3,) rad, wing angle at theta = 0
    a_r: float  # 1/s
    a_x: float  # 1/s
    a_c: float  # 1/s
    coupling_rad_s: np.ndarray  # (3, 3) rad/s
    gaits: dict  # name -> Gait of NumPy arrays
    descriptions: dict  # name -> one line
    servos: ServoOutput | None = None  # the [firmware] section, if the file has one

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def gait(self, name: str) -> Gait:
        """The named gait; an unknown name is a ControllerFileError listing the known ones."""
        if name not in self.gaits:
            raise ControllerFileError(self.file, f"gaits.{name}", f"no such gait; known: {', '.join(self.gaits)}")
        return self.gaits[name]

    def params(self, gait: str, dtype=jnp.float64) -> CPGParams:
        """CPG parameters commanded to the named gait, as arrays of dtype."""
        a = lambda x: jnp.asarray(x, dtype)
        return CPGParams(gait=jax.tree.map(a, self.gait(gait)), coupling_rad_s=a(self.coupling_rad_s),
                         a_r=a(self.a_r), a_x=a(self.a_x), a_c=a(self.a_c))


def load_cpg_config(path: str | Path | None = None) -> CPGConfig:
    """Load and check a controller file (default: the shipped ZS-Puffin CPG)."""
    path = Path(path) if path is not None else default_controller_path()
    return reraise_as(ControllerFileError, config_from_dict, read_toml(path, ControllerFileError), str(path))


def config_from_dict(raw: dict, file: str = "<controller>") -> CPGConfig:
    """Check a parsed controller file and convert it (``file`` names it in the errors)."""
    top = _Section(file, "", raw)
    name = check_meta(top)
    ctl = top.sub("controller")
    rate = float(ctl.param("rate", "Hz", minimum=0.0, exclusive_min=True))
    neutral = ctl.param("neutral", "rad", (3,))
    ctl.done()
    gains = top.sub("gains")
    a_r = float(gains.param("a_r", "1/s", minimum=0.0, exclusive_min=True))
    a_x = float(gains.param("a_x", "1/s", minimum=0.0, exclusive_min=True))
    a_c = float(gains.param("a_c", "1/s", minimum=0.0, exclusive_min=True))
    w = gains.param("coupling", "rad/s", (3, 3), minimum=0.0)
    if np.any(np.diag(w) != 0):
        gains.fail("gains.coupling", f"the diagonal w_ii must be 0, got {np.diag(w).tolist()}")
    gains.done()
    omega0 = amp0 = None
    if "defaults" in raw:
        defaults = top.sub("defaults")
        omega0 = defaults.param("angular_frequency", "rad/s", (3,), minimum=0.0, exclusive_min=True, required=False)
        amp0 = defaults.param("amplitude", "rad", (3,), minimum=0.0, required=False)
        defaults.done()
    gaits, descriptions = {}, {}
    table = top.sub("gaits")
    for gname, sec in table.subsections():
        descriptions[gname] = sec.string("description")
        omega = sec.param("angular_frequency", "rad/s", (3,), minimum=0.0, exclusive_min=True, required=False, default=omega0)
        amp = sec.param("amplitude", "rad", (3,), minimum=0.0, required=False, default=amp0)
        for key, v in (("angular_frequency", omega), ("amplitude", amp)):
            if v is None:
                sec.fail(f"gaits.{gname}.{key}", f"missing (and no defaults.{key})")
        offset = sec.param("offset", "rad", (3,))
        phase = sec.param("phase", "rad", (3,))
        sec.done()
        gaits[gname] = Gait(omega_rad_s=np.asarray(omega, float), amplitude_rad=np.asarray(amp, float),
                            offset_rad=np.asarray(offset, float), bias_rad=biases_from_phases(np.asarray(phase, float)))
    if not gaits:
        table.fail("gaits", "no gait defined")
    table.done()
    servos = _servo_output(top.sub("firmware")) if "firmware" in raw else None
    top.done()
    fastest = max(float(g.omega_rad_s.max()) for g in gaits.values()) + float(w.sum(1).max())
    if fastest >= math.pi * rate:  # cpg_step wraps the phase once per step
        ctl.fail("controller.rate", f"{rate:g} Hz is too slow: the phase may turn by up to {fastest:g} rad/s, "
                                    f"more than pi per step")
    return CPGConfig(file, name, rate, np.asarray(neutral, float), a_r, a_x, a_c, np.asarray(w, float), gaits, descriptions,
                     servos)


# --------------------------------------------------------------------------- schedules
@pytree
class GaitSchedule:
    """Gait k is commanded from ``start_time_s[k]`` until the next start (the first one also before)."""

    start_time_s: jax.Array  # (K,) s, increasing
    gaits: Gait  # stacked (K, ...)

    def gait_at(self, t, tolerance_s) -> Gait:
        """The gait commanded at time t; a start within tolerance_s after t counts as reached."""
        k = jnp.sum(self.start_time_s <= t + tolerance_s) - 1
        k = jnp.clip(k, 0, self.start_time_s.shape[0] - 1)
        return jax.tree.map(lambda a: a[k], self.gaits)


SCHEDULE_PAD_START_S = 1.0e9  # s: padding entries start here (never reached by a run)


def make_schedule(config: CPGConfig, switches, dtype=jnp.float64, length: int | None = None) -> GaitSchedule:
    """A schedule from ``[(start time s, gait name), ...]`` with increasing times.

    ``length`` pads it with its last gait at far-future times (from ``SCHEDULE_PAD_START_S``) to
    that many entries: the commanded gaits are the same, and runs whose schedules have one length
    share a compilation."""
    if not switches:
        raise ValueError("a gait schedule needs at least one (time, gait) pair")
    times = [float(t) for t, _ in switches]
    if any(b <= a for a, b in zip(times, times[1:])) or not all(math.isfinite(t) for t in times):
        raise ValueError(f"gait switch times must be finite and increasing, got {times}")
    if length is not None:
        if length < len(switches) or times[-1] >= SCHEDULE_PAD_START_S:
            raise ValueError(f"cannot pad a schedule of {len(switches)} switches up to {times[-1]} s to {length}")
        extra = length - len(switches)
        times += [SCHEDULE_PAD_START_S + k for k in range(extra)]
        switches = list(switches) + [switches[-1]] * extra
    gaits = [config.gait(name) for _, name in switches]
    stacked = jax.tree.map(lambda *xs: jnp.asarray(np.stack(xs), dtype), *gaits)
    return GaitSchedule(jnp.asarray(times, dtype), stacked)


@pytree
class CPGInputs:
    """What the CPG controller is given: gains, the gait schedule and the wings' neutral angles."""

    params: CPGParams  # its gait is replaced by the schedule's at every step
    schedule: GaitSchedule
    neutral_rad: jax.Array  # (3,) rad


def cpg_inputs(config: CPGConfig, switches, dtype=jnp.float64, length: int | None = None) -> CPGInputs:
    """Controller inputs from a controller file and ``[(start time s, gait name), ...]`` (padded
    to ``length`` entries, see :func:`make_schedule`)."""
    schedule = make_schedule(config, switches, dtype, length)
    return CPGInputs(config.params(switches[0][1], dtype), schedule, jnp.asarray(config.neutral_rad, dtype))


@dataclasses.dataclass(frozen=True)
class CPGController:
    """The CPG as a rollout controller: one CPG step of ``period_s`` per call.

    At time t it commands ``Controls(neutral + theta(t), throttle 0)`` and advances the CPG
    to t + period_s with the gait the schedule gives at t (switch times round to the nearest
    step). It therefore runs at its own rate only when the rollout's ``ctrl_dt`` equals
    ``period_s``; :meth:`check_ctrl_dt` (called by the rollout and the runner) refuses others.
    ``init`` starts at rest on the schedule's first gait.
    """

    period_s: float = 0.01

    def check_ctrl_dt(self, ctrl_dt: float):
        if abs(ctrl_dt - self.period_s) > 1e-9 * self.period_s:
            raise ValueError(f"the CPG controller runs at {1 / self.period_s:g} Hz (one step per call): "
                             f"ctrl_dt must be {self.period_s:g} s, got {ctrl_dt:g} s")

    def init(self, inputs: CPGInputs, state) -> CPGState:
        return cpg_init(replace(inputs.params, gait=jax.tree.map(lambda a: a[0], inputs.schedule.gaits)))

    def step(self, inputs: CPGInputs, cs: CPGState, t):
        """(next CPG state, theta(t), theta'(t)) for the gait commanded at t."""
        params = replace(inputs.params, gait=inputs.schedule.gait_at(t, 0.5 * self.period_s))
        theta, theta_dot = cpg_output(params, cs)
        return cpg_step(params, cs, self.period_s), theta, theta_dot

    def __call__(self, inputs: CPGInputs, cs: CPGState, t, state):
        new, theta, _ = self.step(inputs, cs, t)
        return new, Controls(wing_angle_rad=inputs.neutral_rad + theta, throttle=jnp.zeros_like(state.rotor_speed))


def run_cpg(controller: CPGController, inputs: CPGInputs, n_steps: int, t0=0.0, cs0: CPGState | None = None):
    """The CPG alone for n_steps controller steps from t0 (default start: ``controller.init``).

    Returns (times, states, theta, theta'), each with n_steps + 1 rows.
    """
    cs0 = controller.init(inputs, None) if cs0 is None else cs0
    return _run_cpg(controller, inputs, n_steps, t0, cs0)


@partial(jax.jit, static_argnames=("controller", "n_steps"))
def _run_cpg(controller: CPGController, inputs: CPGInputs, n_steps: int, t0, cs0: CPGState):
    dtype = cs0.phase_rad.dtype
    times = jnp.asarray(t0, dtype) + jnp.arange(n_steps + 1, dtype=dtype) * jnp.asarray(controller.period_s, dtype)

    def body(cs, t):
        new, _, _ = controller.step(inputs, cs, t)
        return new, new

    _, states = jax.lax.scan(body, cs0, times[:-1])
    states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b], 0), cs0, states)
    theta, theta_dot = jax.vmap(lambda s: cpg_output(inputs.params, s))(states)
    return times, states, theta, theta_dot


def continuity_metrics(controller: CPGController, inputs: CPGInputs, time, theta, theta_dot, names=None) -> dict:
    """Largest step-to-step changes of theta and theta', overall and around each gait switch,
    with the bounds of :func:`~zspuffin.control.cpg.step_change_bounds` they must stay under.

    ``time``, ``theta`` and ``theta_dot`` hold one row per controller step from the start of the
    schedule; ``names`` (optional) are the gaits of the schedule, for the labels.
    """
    time, theta, theta_dot = (np.asarray(a, np.float64) for a in (time, theta, theta_dot))
    d_theta, d_rate = np.abs(np.diff(theta, axis=0)).max(1), np.abs(np.diff(theta_dot, axis=0)).max(1)
    bounds = step_change_bounds(inputs.params, inputs.schedule.gaits, controller.init(inputs, None), controller.period_s)
    starts = np.asarray(inputs.schedule.start_time_s, np.float64)
    names = list(names) if names is not None else [f"gait {k}" for k in range(len(starts))]
    sw_t, sw_label, sw_theta, sw_rate = [], [], [], []
    for k in range(1, len(starts)):
        if len(d_theta) == 0 or starts[k] > time[-1]:
            break
        i = int(np.searchsorted(time + 0.5 * controller.period_s, starts[k]))  # first step under the new gait
        window = slice(max(i - 1, 0), min(i + 2, len(d_theta)))
        sw_t.append(float(starts[k]))
        sw_label.append(f"{names[k - 1]} -> {names[k]}")
        sw_theta.append(float(d_theta[window].max()))
        sw_rate.append(float(d_rate[window].max()))
    m_theta = float(d_theta.max()) if len(d_theta) else 0.0
    m_rate = float(d_rate.max()) if len(d_rate) else 0.0
    return {
        "max_theta_jump_rad": m_theta,
        "max_theta_rate_jump_rad_s": m_rate,
        "theta_jump_bound_rad": bounds["theta_rad"],
        "theta_rate_jump_bound_rad_s": bounds["theta_rate_rad_s"],
        "within_bounds": bool(m_theta <= bounds["theta_rad"] and m_rate <= bounds["theta_rate_rad_s"]),
        "switch_times_s": sw_t,
        "switches": sw_label,
        "switch_theta_jump_rad": sw_theta,
        "switch_theta_rate_jump_rad_s": sw_rate,
    }
