"""Position servos that drive W1, W2 and W3 (one model, loaded by the wings' hinge moments).

Each servo is a PD position loop on its output shaft, limited by a DC motor's torque-speed
line and by its travel:

    J theta'' = tau_motor - tau_load,
    tau_motor = clip(J w_n^2 (theta_c - theta) - 2 zeta w_n J theta', -tau_avail(-), +tau_avail(+)),
    tau_avail = tau_stall (1 -+ theta' / w_free), never below zero,

with theta_c the command clipped to the travel limits, w_n the loop's natural frequency (its
bandwidth), zeta its damping, tau_stall the stall torque and w_free the no-load speed (which is
the rate limit: the available torque falls to zero there). J is the output-side inertia (motor
rotor through the gearbox plus the wing about its hinge). Unsaturated and unloaded this is the
second-order system w_n^2 / (s^2 + 2 zeta w_n s + w_n^2).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.types import Servos


def servo_torque(s: Servos, angle, rate, command):
    """Motor torque at the output shaft (N m) for the current angle and rate (rad, rad/s)."""
    target = jnp.clip(command, -s.travel, s.travel)
    demand = s.inertia * s.natural_frequency * (s.natural_frequency * (target - angle) - 2 * s.damping_ratio * rate)
    up = s.stall_torque * jnp.clip(1.0 - rate / s.no_load_speed, 0.0, 2.0)  # available in +direction
    down = s.stall_torque * jnp.clip(1.0 + rate / s.no_load_speed, 0.0, 2.0)  # available in -direction
    return jnp.clip(demand, -down, up)


def servo_derivative(s: Servos, angle, rate, command, load_torque):
    """(angle', rate') of each servo; load_torque opposes the servo (hinge moment of the wing)."""
    return rate, (servo_torque(s, angle, rate, command) - load_torque) / s.inertia
