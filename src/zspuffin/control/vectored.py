"""Underwater vectored propulsion: the pilot's mixer, scripted command profiles and their controller.

In this mode (paper Sec. II-C) the air rotors R1, R2 push the vehicle under water and the pilot
flies it open loop: a mixing module turns the sticks (throttle, pitch, yaw and roll) into the two
ESC duties and the three wing-servo set-points. Yaw comes from the rotors' speed difference,
pitch from the common tilt of W1/W2 (which carry the rotors) together with W3 as an elevator,
roll from the differential tilt of W1/W2 (the wings are the ailerons). The equations, limits
and signs are in docs/vectored.md.

The gains and limits are read from ``controllers/zs_puffin_vectored.toml`` (every value
``{value, unit, source[, note]}``); a problem is a :class:`~zspuffin.control.gaits.ControllerFileError`
naming the file, the field and the reason. A :class:`CommandProfile` is a piecewise-linear
schedule of pilot commands (stacked arrays, so it jits); :class:`VectoredController` plays it
through the mixer in a rollout.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..vehicle.loader import _Section, check_meta, read_toml, reraise_as
from ..core.types import Controls, pytree
from .gaits import ControllerFileError

COMMANDS = ("throttle", "pitch", "yaw", "roll")  # order of a pilot command vector
LIMITS = ("neutral_tilt", "max_tilt", "max_elevator", "min_throttle", "max_throttle")
GAINS = ("throttle_scale", "yaw_differential", "tilt_per_pitch", "elevator_per_pitch", "tilt_per_roll")
UNITS = {"neutral_tilt": "rad", "max_tilt": "rad", "max_elevator": "rad", "min_throttle": "-", "max_throttle": "-",
         "throttle_scale": "-", "yaw_differential": "-", "tilt_per_pitch": "rad", "elevator_per_pitch": "rad",
         "tilt_per_roll": "rad"}


def default_vectored_path() -> Path:
    return Path(str(resources.files("zspuffin") / "controllers" / "zs_puffin_vectored.toml"))


@pytree
class MixerParams:
    """Gains and limits of the vectored-propulsion mixer (arrays, so that they can be calibrated)."""

    neutral_tilt: jax.Array  # rad, W1/W2 tilt for straight swimming (zero pitch and roll)
    max_tilt: jax.Array  # rad, largest |W1/W2 tilt - neutral_tilt|
    max_elevator: jax.Array  # rad, largest |W3 angle|
    min_throttle: jax.Array  # -, ESC duty floor
    max_throttle: jax.Array  # -, ESC duty ceiling
    throttle_scale: jax.Array  # -, common duty at full throttle
    yaw_differential: jax.Array  # -, duty moved from R1 to R2 at full +yaw
    tilt_per_pitch: jax.Array  # rad, common W1/W2 tilt (down) at full +pitch
    elevator_per_pitch: jax.Array  # rad, W3 angle (leading edge up) at full +pitch
    tilt_per_roll: jax.Array  # rad, W1 up / W2 down at full +roll


@dataclasses.dataclass(frozen=True)
class VectoredConfig:
    """A loaded vectored-propulsion controller file (floats)."""

    file: str
    name: str
    rate_hz: float
    values: dict  # field name (LIMITS + GAINS) -> float

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def mixer(self, dtype=jnp.float64) -> MixerParams:
        """The mixer's gains and limits as arrays of dtype."""
        return MixerParams(**{k: jnp.asarray(v, dtype) for k, v in self.values.items()})


def load_vectored_config(path: str | Path | None = None) -> VectoredConfig:
    """Load and check a vectored-propulsion controller file (default: the shipped ZS-Puffin mixer)."""
    path = Path(path) if path is not None else default_vectored_path()
    return vectored_config_from_dict(read_toml(path, ControllerFileError), str(path))


def vectored_config_from_dict(raw: dict, file: str = "<controller>") -> VectoredConfig:
    """Check a parsed vectored-propulsion controller file and convert it (``file`` names it in errors)."""
    return reraise_as(ControllerFileError, _config_from_dict, raw, file)


def _config_from_dict(raw: dict, file: str) -> VectoredConfig:
    top = _Section(file, "", raw)
    name = check_meta(top)
    ctl = top.sub("controller")
    rate = float(ctl.param("rate", "Hz", minimum=0.0, exclusive_min=True))
    ctl.done()
    values = {}
    lim = top.sub("limits")
    values["neutral_tilt"] = float(lim.param("neutral_tilt", "rad", minimum=-math.pi / 2, maximum=math.pi / 2))
    values["max_tilt"] = float(lim.param("max_tilt", "rad", minimum=0.0, maximum=math.pi / 2))
    values["max_elevator"] = float(lim.param("max_elevator", "rad", minimum=0.0, maximum=math.pi / 2))
    values["min_throttle"] = float(lim.param("min_throttle", "-", minimum=0.0, maximum=1.0))
    values["max_throttle"] = float(lim.param("max_throttle", "-", minimum=0.0, maximum=1.0))
    if values["max_throttle"] <= values["min_throttle"]:
        lim.fail("limits.max_throttle", f"must be > limits.min_throttle ({values['min_throttle']:g}), "
                                        f"got {values['max_throttle']:g}")
    lim.done()
    gains = top.sub("gains")
    for key in GAINS:
        values[key] = float(gains.param(key, UNITS[key], minimum=0.0))
    gains.done()
    top.done()
    return VectoredConfig(file, name, rate, values)


# --------------------------------------------------------------------------- mixer
def sanitize_command(command):
    """Pilot command (..., 3 or 4) -> (..., 4) [throttle, pitch, yaw, roll] inside the stick ranges.

    A NaN entry counts as 0: rotors off for the throttle, centred stick for pitch, yaw and roll
    (a lost or garbled channel must not run a rotor). Out-of-range values (inf included) are
    clipped to [0, 1] for the throttle and [-1, 1] for the others. A missing roll is 0.
    """
    c = jnp.asarray(command)
    if c.shape[-1] == 3:
        c = jnp.concatenate([c, jnp.zeros_like(c[..., :1])], -1)
    if c.shape[-1] != 4:
        raise ValueError(f"a pilot command has 3 or 4 entries {COMMANDS}, got shape {c.shape}")
    c = jnp.where(jnp.isnan(c), 0.0, c)
    lo = jnp.asarray([0.0, -1.0, -1.0, -1.0], c.dtype)
    return jnp.clip(c, lo, 1.0)


def mix(m: MixerParams, command) -> Controls:
    """The mixing module: pilot command [throttle, pitch, yaw(, roll)] -> Controls.

    With u = sanitize_command(command):
    duty_1,2 = clip(throttle_scale u_T -+ yaw_differential u_y, min_throttle, max_throttle);
    gamma_1,2 = neutral_tilt + clip(-tilt_per_pitch u_p +- tilt_per_roll u_r, -max_tilt, max_tilt);
    delta_3 = clip(elevator_per_pitch u_p, -max_elevator, max_elevator).
    Positive pitch, yaw and roll ask for positive moments about y_b (nose down), z_b (nose
    left) and x_b (right wing down). Batched commands (..., 4) give batched controls.
    """
    u = sanitize_command(command)
    u_t, u_p, u_y, u_r = (u[..., i] for i in range(4))
    common = m.throttle_scale * u_t
    duty = jnp.stack([common - m.yaw_differential * u_y, common + m.yaw_differential * u_y], -1)
    duty = jnp.clip(duty, m.min_throttle, m.max_throttle)
    pitch_tilt = -m.tilt_per_pitch * u_p
    tilt = jnp.stack([pitch_tilt + m.tilt_per_roll * u_r, pitch_tilt - m.tilt_per_roll * u_r], -1)
    tilt = m.neutral_tilt + jnp.clip(tilt, -m.max_tilt, m.max_tilt)
    elevator = jnp.clip(m.elevator_per_pitch * u_p, -m.max_elevator, m.max_elevator)
    return Controls(wing_angle_rad=jnp.concatenate([tilt, elevator[..., None]], -1), throttle=duty)


# --------------------------------------------------------------------------- profiles
@pytree
class CommandProfile:
    """Pilot commands linear between knots, held before the first and after the last knot."""

    time_s: jax.Array  # (K,) s, strictly increasing
    command: jax.Array  # (K, 4) [throttle, pitch, yaw, roll] at each knot

    def at(self, t) -> jax.Array:
        """The (4,) pilot command at time t (linear interpolation between the knots)."""
        return jax.vmap(lambda col: jnp.interp(t, self.time_s, col), in_axes=1)(self.command)


def make_profile(knots, dtype=jnp.float64) -> CommandProfile:
    """A profile from ``[(time s, (throttle, pitch, yaw[, roll])), ...]`` with increasing times.

    A step is written as a short ramp (two knots close together); a constant stretch as two
    knots with the same command. Values must be finite; the mixer clips them to the stick ranges.
    """
    if not knots:
        raise ValueError("a command profile needs at least one (time, command) knot")
    times = [float(t) for t, _ in knots]
    if not all(math.isfinite(t) for t in times) or any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"profile times must be finite and strictly increasing, got {times}")
    rows = []
    for t, c in knots:
        c = [float(x) for x in c]
        if len(c) not in (3, 4) or not all(math.isfinite(x) for x in c):
            raise ValueError(f"profile knot at {t} s: expected 3 or 4 finite values {COMMANDS}, got {c}")
        rows.append(c + [0.0] * (4 - len(c)))
    return CommandProfile(jnp.asarray(times, dtype), jnp.asarray(np.asarray(rows), dtype))


@pytree
class VectoredInputs:
    """What the vectored controller is given: the mixer's gains and limits and the command profile."""

    mixer: MixerParams
    profile: CommandProfile


def vectored_inputs(config: VectoredConfig, knots, dtype=jnp.float64) -> VectoredInputs:
    """Controller inputs from a controller file and profile knots (see :func:`make_profile`)."""
    return VectoredInputs(config.mixer(dtype), make_profile(knots, dtype))


@dataclasses.dataclass(frozen=True)
class VectoredController:
    """Open-loop pilot through the mixer, as a rollout controller.

    At time t it commands ``mix(mixer, profile.at(t))``; the mixer has no memory, so it runs at
    any ``ctrl_dt``. Its state is the (sanitized) pilot command in force, so that a run records
    the sticks beside the actuator commands; ``init`` gives the profile's first knot.
    """

    def init(self, inputs: VectoredInputs, state):
        return sanitize_command(inputs.profile.command[0])

    def __call__(self, inputs: VectoredInputs, ctrl_state, t, state):
        command = sanitize_command(inputs.profile.at(t))
        return command, mix(inputs.mixer, command)
