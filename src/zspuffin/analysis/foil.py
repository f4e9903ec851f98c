"""One amphibious wing alone in a uniform stream: the designer's foil characterisation.

The wing's strips (and nothing else of the vehicle's fluid loads) are towed at a constant speed U
along the body's x axis through still water or air, on a test stand (``mount = "fixed"``), its
hinge angle commanded as the CPG's sinusoid ``offset + amplitude sin(2 pi f t)`` (or held at
``alpha``). The wing follows the command through the vehicle's own servo model (the dynamic servo:
its achieved stroke under the fluid's hinge moment), and its loads come from the vehicle's own
section model (``physics.vehicle.wing_loads``): the same physics as in a vehicle run.

Loads, from the fluid on the wing: thrust along +x (the direction of travel), lift along the wing's
zero-angle normal (made perpendicular to the stream), the moment about the hinge axis (positive
raising the leading edge) and the hinge moment the servo holds against it (its negative). Means over
the last whole periods, and the amplitudes of the first harmonics at f, 2f, 3f.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..core.types import Controls, Environment, VehicleParams, make_state
from ..environment import make_environment
from ..physics.derivative import state_derivative
from ..physics.vehicle import geometry_of, wing_loads
from ..sim import rollout
from ..vehicle.wings import WING_PARTS

AIR_HEIGHT_M = 50.0  # m: a wing in air is towed well above the water
HARMONICS = 3


def wing_alone(p: VehicleParams, wing: str) -> VehicleParams:
    """The vehicle with only the strips of ``wing`` (W1, W2, W3), on a test stand."""
    if wing not in WING_PARTS or WING_PARTS[wing] > 2:
        raise ValueError(f"unknown wing {wing!r}; a movable wing is one of W1, W2, W3")
    idx = np.nonzero(np.asarray(p.wings.part) == WING_PARTS[wing])[0]
    if idx.size == 0:
        raise ValueError(f"the vehicle has no strips on wing {wing}")
    w = p.wings
    strips = dataclasses.replace(
        w, **{f.name: (getattr(w, f.name)[idx][:, idx] if f.name == "induced" else getattr(w, f.name)[idx])
              for f in dataclasses.fields(w)})
    return dataclasses.replace(p, wings=strips, mount="fixed")


FOIL_CTRL_DT_S = 0.01  # s, the commanded angle's sample time (the CPG's control step)


@dataclasses.dataclass(frozen=True)
class Sinusoid:
    """Commands ``offset + amplitude sin(omega t)`` to one wing (index ``part``), rotors off."""

    part: int
    n_rotors: int

    def init(self, inputs, state):
        return ()

    def __call__(self, inputs, ctrl_state, t, state):
        offset, amplitude, omega = inputs
        angle = jnp.zeros(3, offset.dtype).at[self.part].set(offset + amplitude * jnp.sin(omega * t))
        return ctrl_state, Controls(wing_angle_rad=angle, throttle=jnp.zeros(self.n_rotors, offset.dtype))


def _harmonics(t, x, omega):
    """Mean and amplitudes at omega, 2 omega, ... of x over t (whole periods)."""
    amps = [float(np.abs(np.mean(x * np.exp(-1j * (h + 1) * omega * t))) * 2) for h in range(HARMONICS)]
    return {"mean": float(np.mean(x)), "harmonics": amps}


def foil(p: VehicleParams, wing: str, medium: str = "water", speed: float = 0.3, alpha_deg: float = 0.0,
         depth: float = 1.0, frequency: float = 0.0, amplitude: float = 0.0, offset: float | None = None,
         periods: int = 6, env: Environment | None = None) -> dict:
    """Tow ``wing`` of the vehicle ``p`` at ``speed`` (m/s) in ``medium``; see the module. With
    ``frequency`` 0 (or ``amplitude`` 0) the wing is held at ``alpha_deg`` (its hinge angle, deg) and
    the run lasts until its loads have settled; otherwise it pitches ``offset`` (rad; default the
    ``alpha_deg`` angle) + ``amplitude`` sin(2 pi f t) for ``periods`` periods (the last two are
    measured). ``depth``: of the wing's mid-chord below the surface (m, water)."""
    if medium not in ("water", "air"):
        raise ValueError(f"--medium {medium!r}: water or air")
    for name, v in (("speed", speed), ("depth", depth), ("frequency", frequency), ("amplitude", amplitude)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"--{name} {v}: must be a finite number >= 0")
    if not math.isfinite(alpha_deg):
        raise ValueError(f"--alpha {alpha_deg}: must be finite")
    nyquist = 0.5 / FOIL_CTRL_DT_S
    if amplitude > 0 and frequency >= nyquist:
        raise ValueError(f"--frequency {frequency:g}: at or above the {nyquist:g} Hz that a command sampled every "
                         f"{FOIL_CTRL_DT_S:g} s can carry (the stroke would be aliased)")
    env = make_environment() if env is None else env
    q = wing_alone(p, wing)
    part = WING_PARTS[wing]
    oscillating = frequency > 0 and amplitude > 0
    off = math.radians(alpha_deg) if offset is None else float(offset)
    omega = 2 * math.pi * frequency if oscillating else 0.0
    amp = amplitude if oscillating else 0.0
    duration = periods / frequency if oscillating else max(3.0, 40.0 * float(np.max(q.wings.chord)) / max(speed, 1e-3))
    z0 = float(np.mean(np.asarray(q.wings.center0_b)[:, 2]))
    z = AIR_HEIGHT_M if medium == "air" else -depth - z0
    angle0 = jnp.zeros(3).at[part].set(off)
    state = make_state((0.0, 0.0, z), velocity_b=(speed, 0.0, 0.0), rotor_speed=jnp.zeros(q.rotors.diameter.shape[0]),
                       wing_angle=angle0)
    ctrl = Sinusoid(part, int(q.rotors.diameter.shape[0]))
    inputs = (jnp.asarray(off), jnp.asarray(amp), jnp.asarray(omega))
    traj = rollout(q, env, state, ctrl, inputs, duration, ctrl_dt=FOIL_CTRL_DT_S)
    if int(traj.status) != 0:
        raise RuntimeError(f"the towed wing's run failed at t = {float(traj.fail_time):.3f} s")

    def loads(s, u):
        nu_dot = jnp.zeros(9).at[6:].set(state_derivative(q, env, s, u).wing_rate)
        return wing_loads(q, env, s, nu_dot)[0]

    gen = np.asarray(jax.jit(jax.vmap(loads))(traj.state, traj.controls))
    t = np.asarray(traj.time)
    last = t >= (t[-1] - 2.0 / frequency + 1e-9) if oscillating else t >= t[-1] - 1e-9
    n0 = np.mean(np.asarray(q.wings.normal_axis0_b), axis=0)
    n0 = n0 - n0[0] * np.array([1.0, 0.0, 0.0])
    n0 = n0 / np.linalg.norm(n0)
    thrust, lift, moment = gen[:, 0], gen[:, :3] @ n0, gen[:, 6 + part]
    angle = np.asarray(traj.state.wing_angle)[:, part]
    out = {"wing": wing, "medium": medium, "speed_mps": speed, "depth_m": depth if medium == "water" else None,
           "section_model": q.wing_model, "servo_model": q.servo_model, "duration_s": float(t[-1])}
    if oscillating:
        tw = t[last]
        out.update({
            "frequency_hz": frequency, "amplitude_rad": amplitude, "offset_rad": off,
            "thrust_n": _harmonics(tw, thrust[last], omega), "lift_n": _harmonics(tw, lift[last], omega),
            "moment_n_m": _harmonics(tw, moment[last], omega), "hinge_moment_n_m": _harmonics(tw, -moment[last], omega),
            "achieved_stroke_rad": float(0.5 * (angle[last].max() - angle[last].min())),
            "achieved_offset_rad": float(0.5 * (angle[last].max() + angle[last].min())),
        })
    else:
        N = float(gen[-1, :3] @ np.mean(np.asarray(_normals_at(q, part, float(angle[-1]))), axis=0))
        chord = float(np.mean(np.asarray(q.wings.chord)))
        hinge_from_le = chord - float(np.mean(np.asarray(q.wings.te_arm)))
        cp = (hinge_from_le - float(moment[-1]) / N) / chord if abs(N) > 1e-12 else None
        out.update({"alpha_deg": alpha_deg, "achieved_angle_deg": math.degrees(float(angle[-1])),
                    "thrust_n": float(thrust[-1]), "lift_n": float(lift[-1]), "normal_force_n": N,
                    "moment_n_m": float(moment[-1]), "hinge_moment_n_m": float(-moment[-1]),
                    "center_of_pressure_chord": cp})
    return out


def _normals_at(q: VehicleParams, part: int, angle: float):
    """The strips' normals at the wing angle (body axes)."""
    g = geometry_of(q, jnp.zeros(3).at[part].set(angle))
    return jnp.stack(g.normal, -1)
