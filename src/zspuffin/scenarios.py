"""Named scenarios: initial state, controller and inputs, default duration and metrics."""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import immersion, hold_controls
from .frames import R_from_quat
from .sim import Hold
from .types import Controls, Environment, State, VehicleParams, make_state, zero_controls

SETTLE_SPEED = 0.01  # m/s: below this (and SETTLE_RATE) the vehicle counts as at rest
SETTLE_RATE = np.radians(1.0)  # rad/s


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    initial_state: Callable[[VehicleParams, Environment], State]
    controller: object
    inputs: Callable[[VehicleParams], object]
    metrics: Callable[..., dict]  # (params, env, time, states, controls, final_state) -> dict


def level_state(p: VehicleParams, z_cg: float) -> State:
    """Level, at rest, rotors stopped, CG at height z_cg."""
    return make_state((0.0, 0.0, z_cg), rotor_speed=jnp.zeros(p.rotors.diameter.shape[0]))


def lowest_point_b(p: VehicleParams) -> float:
    """Lowest body-frame z of the hull cells and wing strips in level attitude (m)."""
    z = [np.asarray(p.hull.center_b[:, 2] - p.hull.size[:, 2] / 2),
         np.asarray(p.ellipsoids.center_b[:, 2] - p.ellipsoids.semi_axes[:, 2]),
         np.asarray(p.wings.center0_b[:, 2] - p.wings.thickness_eq / 2)]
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


def floating_metrics(p: VehicleParams, env: Environment, time, states: State, controls: Controls,
                     final: State) -> dict:
    """Hydrostatic figures of the final state and how the run got there."""
    last_controls = jax.tree.map(lambda a: jnp.asarray(a[-1]), controls)
    t_end = float(np.asarray(time)[-1])
    im = immersion(p, env, final, hold_controls(p, last_controls), t_end)
    vol = float(im.submerged_volume)
    R = np.asarray(R_from_quat(final.quat_be))
    cb_b = np.asarray(im.buoyancy_moment_arm_b) / vol if vol > 0 else np.full(3, np.nan)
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


def _submerged_state(p, env):
    return level_state(p, -0.5)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        Scenario("drop", "released level, 1 m above calm water, at rest: splashes down and settles floating",
                 20.0, _drop_state, Hold(), lambda p: zero_controls(p.rotors.diameter.shape[0]), floating_metrics),
        Scenario("release-submerged", "released level at 0.5 m depth (CG), at rest: rises, surfaces and floats",
                 20.0, _submerged_state, Hold(), lambda p: zero_controls(p.rotors.diameter.shape[0]), floating_metrics),
    ]
}


def get(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
