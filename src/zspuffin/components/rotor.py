"""Rotors: battery -> ESC -> BLDC motor -> propeller, in whatever medium is at the hub.

Electrical model (winding inductance neglected: its time constant, about 0.1 ms, is far below
sim_dt): the ESC applies duty d (= throttle, in [0, 1]) of the battery voltage, so each motor
sees ``d_j V_b - omega_j / K_v = R_j I_j`` with the battery sagging under the total current,
``V_b = V_0 - R_b sum_j d_j I_j``. That linear system is solved in closed form; then each ESC
clips its motor current to +-I_max (its current limit).

Motor: K_t = 1 / K_v (SI); torque on the rotor ``K_t (I - I_0 s(omega))`` with the no-load
current I_0 as friction, s a smooth sign. Rotor: ``J_r omega' = K_t (I - I_0 s) - Q``.

Propeller (n = omega / 2 pi rev/s, J = V_axial / (|n| D)):
``T = C_T(J) rho n |n| D^4``, ``Q = C_Q(J) rho n |n| D^5``, ``C_Q = C_P / (2 pi)``,
``C_T(J) = C_T0 (1 - J / J_T0)``, ``C_P(J) = C_P0 (1 - J / J_P0)`` (linear falls with advance ratio).
rho is the density at the hub, blended by the share of the propeller disc's sphere under water,
so a partly immersed propeller (ventilating) gets an intermediate density. At a fixed shaft
torque the thrust is ``T = C_T / (C_Q D) Q`` whatever rho: in water the same torque gives about
the same thrust at about sqrt(rho_air / rho_water) of the speed.

On the body: thrust along the rotor axis at the hub, and the reaction of the motor torque
``-s_j K_t (I - I_0 s) a_j`` (s_j = spin sense) plus the gyroscopic term ``-omega_b x h_r``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.integrators import rk4_step
from ..core.types import Battery, Rotors

SIGN_SCALE = 1.0  # rad/s: width of the smooth sign of the no-load friction


def smooth_sign(x, scale=SIGN_SCALE):
    return x / jnp.sqrt(x * x + scale * scale)


def motor_currents(r: Rotors, b: Battery, duty, omega):
    """Motor currents (A), battery voltage (V) and the ESCs' effective duties.

    The rotors are the leading axis (any trailing axes are a batch, with the parameters
    broadcast along them).

    Unlimited motors: ``I = (d V_b - e) / R`` (e = omega / K_v). A motor over its ESC's limit
    runs at ``I = +-I_max`` and the ESC lowers its duty to ``(R I + e) / V_b``, so it draws
    ``(R I + e) I / V_b`` from the battery. ``V_b = V_0 - R_b I_bat`` then solves
    ``V_b^2 (1 + R_b A) - V_b (V_0 + R_b B) + R_b C = 0`` with A = sum d^2/R, B = sum d e/R over
    the unlimited motors and C = sum (R I + e) I over the limited ones (the larger root). Which
    motors are limited is decided from the solution without limits.
    """
    e = omega / r.kv_rad
    d = jnp.clip(duty, 0.0, 1.0)
    # without limits: sum_j d_j I_j in closed form (rank-1 coupling through the battery)
    s = jnp.sum((d * d * b.voltage - d * e) / r.resistance, 0) / (1.0 + b.resistance * jnp.sum(d * d / r.resistance, 0))
    free = (d * (b.voltage - b.resistance * s) - e) / r.resistance
    limited = jnp.abs(free) > r.current_limit
    i_lim = jnp.clip(free, -r.current_limit, r.current_limit)
    u = jnp.where(limited, 0.0, 1.0)
    A = jnp.sum(u * d * d / r.resistance, 0)
    B = jnp.sum(u * d * e / r.resistance, 0)
    C = jnp.sum((1.0 - u) * (r.resistance * i_lim + e) * i_lim, 0)
    a2 = 1.0 + b.resistance * A
    b1 = b.voltage + b.resistance * B
    v_bat = (b1 + jnp.sqrt(jnp.maximum(b1 * b1 - 4.0 * a2 * b.resistance * C, 0.0))) / (2.0 * a2)
    current = jnp.where(limited, i_lim, jnp.clip((d * v_bat - e) / r.resistance, -r.current_limit, r.current_limit))
    duty_eff = jnp.where(limited, (r.resistance * current + e) / v_bat, d)
    return current, v_bat, duty_eff


def motor_torque(r: Rotors, current, omega):
    return (current - r.no_load_current * smooth_sign(omega)) / r.kv_rad


def propeller(r: Rotors, omega, rho, v_axial):
    """Thrust (N) and aerodynamic torque (N m) of each propeller."""
    n = omega / (2 * jnp.pi)
    nn = n * jnp.abs(n)
    J = v_axial / (jnp.abs(n) * r.diameter + 1e-6)
    ct = r.ct0 * (1.0 - J / r.j_zero_thrust)
    cq = r.cp0 * (1.0 - J / r.j_zero_power) / (2 * jnp.pi)
    return ct * rho * nn * r.diameter**4, cq * rho * nn * r.diameter**5


def rotor_speed_derivative(r: Rotors, b: Battery, duty, omega, rho, v_axial):
    """omega' (rad/s^2), and (thrust, motor torque, current, battery voltage) for the body."""
    current, v_bat, _ = motor_currents(r, b, duty, omega)
    tau_m = motor_torque(r, current, omega)
    thrust, q_aero = propeller(r, omega, rho, v_axial)
    return (tau_m - q_aero) / r.inertia, (thrust, tau_m, current, v_bat)


def steady_state(r: Rotors, b: Battery, duty, rho, v_axial=0.0, duration=3.0, dt=2e-4):
    """Rotor speeds (rad/s) after spinning up from rest for ``duration`` s at fixed duty and inflow.

    RK4 on the rotor equation alone (the vehicle held still); returns the speeds and
    (thrust, motor torque, current, battery voltage) there.
    """
    f = lambda w, t: rotor_speed_derivative(r, b, duty, w, rho, v_axial)[0]
    w0 = jnp.zeros_like(r.diameter)
    w, _ = jax.lax.scan(lambda w, i: (rk4_step(f, w, 0.0, dt), None), w0, None, length=round(duration / dt))
    return w, rotor_speed_derivative(r, b, duty, w, rho, v_axial)[1]


def static_table(r: Rotors, b: Battery, rho, duties):
    """Rows of steady static performance (all rotors at the same duty): dicts with units in keys."""
    w, (thrust, tau, current, v_bat), power = jax.device_get(_static_rows(r, b, rho, jnp.asarray(duties, float)))
    return [{"duty": float(d), "speed_rpm": float(w[k, 0] * 60 / (2 * np.pi)), "thrust_N": float(thrust[k, 0]),
             "total_thrust_N": float(np.sum(thrust[k])), "current_A": float(current[k, 0]),
             "battery_V": float(v_bat[k]), "shaft_power_W": float(tau[k, 0] * w[k, 0]),
             "electrical_power_W": float(power[k, 0])} for k, d in enumerate(duties)]


@jax.jit
def _static_rows(r: Rotors, b: Battery, rho, duties):
    """steady_state and the electrical power at each duty (all rotors alike), in one compiled function."""
    def one(d):
        w, out = steady_state(r, b, jnp.full_like(r.diameter, d), rho)
        return w, out, electrical_power(r, out[2], w)

    return jax.vmap(one)(duties)


def electrical_power(r: Rotors, current, omega):
    """Electrical power into each motor (W): winding heat R I^2 plus back-EMF power e I."""
    return (r.resistance * current + omega / r.kv_rad) * current
