"""Wing servos: linear tracking against the closed form; torque and speed limits bite."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.components.servo import servo_derivative
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.sim import rk4_step
from zspuffin.core.types import Servos

S = jax.tree.map(lambda x: x[:1], load_vehicle().servos)  # the W1 servo


def respond(servo: Servos, amplitude, omega, load=lambda rate: 0.0, periods=12, dt=1e-4):
    """Sinusoidal command; returns (amplitude, phase lag) of the angle over the last 4 periods."""
    n = int(round(periods * 2 * np.pi / omega / dt))

    def f(x, t):
        a, r = servo_derivative(servo, x[0], x[1], amplitude * jnp.sin(omega * t), load(x[1]))
        return jnp.stack([a, r])

    def step(x, k):
        x = rk4_step(f, x, k * dt, dt)
        return x, x[0]

    _, angle = jax.lax.scan(step, jnp.zeros((2, 1)), jnp.arange(n, dtype=float))
    t = (np.arange(n) + 1) * dt
    keep = t > (periods - 4) * 2 * np.pi / omega
    A = np.column_stack([np.sin(omega * t[keep]), np.cos(omega * t[keep])])
    (s, c), *_ = np.linalg.lstsq(A, np.asarray(angle)[keep, 0], rcond=None)
    return float(np.hypot(s, c)), float(-np.arctan2(c, s))


@pytest.mark.parametrize("omega", [5.0, 15.0, 40.0])
def test_small_unloaded_commands_follow_the_second_order_closed_form(omega):
    wn, z = float(S.natural_frequency[0]), float(S.damping_ratio[0])
    G = wn**2 / complex(wn**2 - omega**2, 2 * z * wn * omega)
    amp, lag = respond(S, 0.01, omega)
    assert amp == pytest.approx(0.01 * abs(G), rel=1e-3)
    assert lag == pytest.approx(-np.angle(G), abs=2e-3)


def test_within_its_limits_the_servo_tracks_a_large_slow_stroke():
    amp, lag = respond(S, 0.5, 4.0, load=lambda r: 2e-3 * r * jnp.abs(r))
    assert amp == pytest.approx(0.5, rel=0.01) and lag < np.radians(8)


def test_beyond_its_torque_limit_the_servo_loses_amplitude_and_lags():
    # the paper's stroke (2 pi f = 15 rad/s, R = 0.5 rad) against a hinge load growing with rate^2
    load = lambda r: 5e-3 * r * jnp.abs(r)
    strong = respond(S, 0.5, 15.0, load)
    weak_servo = Servos(**{**vars(S), "stall_torque": S.stall_torque * 0.1})
    weak = respond(weak_servo, 0.5, 15.0, load)
    assert weak[0] < 0.8 * strong[0]
    assert weak[1] > strong[1] + np.radians(10)


def test_rate_never_exceeds_the_no_load_speed():
    w_free = float(S.no_load_speed[0])
    f = lambda y, t: jnp.stack(servo_derivative(S, y[0], y[1], jnp.array([1.5]), 0.0))
    step = lambda x, k: (rk4_step(f, x, 0.0, 1e-4), x[1, 0])
    _, rates = jax.jit(lambda x: jax.lax.scan(step, x, jnp.arange(3000)))(jnp.zeros((2, 1)))
    peak = float(jnp.max(jnp.abs(rates)))  # a large step command
    assert peak <= w_free * (1 + 1e-6)
    assert peak > 0.9 * w_free  # and it does run at about that speed on the way
