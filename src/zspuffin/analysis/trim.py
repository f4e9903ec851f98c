"""Level-flight trim: angle of attack, throttle and elevator for steady, straight, level flight.

At airspeed V in calm air the vehicle flies along +x_e, wings level, rotors untilted
(W1 = W2 = 0). Unknowns: the angle of attack alpha (body x above the flight path: ZXY pitch
-alpha, positive pitch being nose-down with z up), both rotors' throttle d and speed w_r, and
the W3 (elevator) angle. Residuals of the vehicle's own derivative, servos held ideal:
u', w' (body accelerations along x_b and z_b), q' (pitch acceleration) and the rotor
acceleration. The wing strips' Wagner states are put at their steady values (the fixed point
z_j = A_j Q of their equation, solved with the lifting line by Newton's method). Solved with SciPy's bounded
least squares; a speed is "not trimmable" when the residual does not vanish inside the bounds.
"""

from __future__ import annotations

import dataclasses
import math
import threading

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from ..core.types import Controls, Environment, VehicleParams, complete_state, make_state, replace
from ..environment import make_environment
from ..physics import state_derivative

BOUNDS = (np.array([math.radians(-10.0), 0.0, -0.6, 0.0]), np.array([math.radians(30.0), 1.0, 0.6, 5000.0]))
TOLERANCE = 1e-6  # residual norm (m/s^2, rad/s^2 and rotor rad/s^2 / 1000) counted as trimmed


def _trim_state(p: VehicleParams, speed, x):
    alpha, duty, elevator, w_rot = x[0], x[1], x[2], x[3]
    zero = jnp.zeros_like(alpha)
    vel_b = speed * jnp.stack([jnp.cos(alpha), zero, -jnp.sin(alpha)])  # level path, nose up by alpha
    s = make_state((0.0, 0.0, 100.0), jnp.stack([zero, -alpha, zero]), vel_b,
                   rotor_speed=jnp.full(p.rotors.diameter.shape[0], 1.0) * w_rot,
                   wing_angle=jnp.stack([zero, zero, elevator]))
    u = Controls(wing_angle_rad=jnp.stack([zero, zero, elevator]), throttle=jnp.full(p.rotors.diameter.shape[0], 1.0) * duty)
    return complete_state(p, s), u


def _fixed_point(p, env, s, controls, iterations):
    """Steady Wagner states: the root of their rates (z_j = A_j Q, with Q depending on z through
    the lifting line), by Newton's method on the rates (plain iteration diverges: the lifting
    line's feedback gain exceeds 1 where the section's lift slope is steep); see _settled."""
    return _settled(p, env, s, controls, iterations)[0].wagner


# Newton steps on the Wagner fixed point beyond the ones asked for, while its rates are not yet
# below SETTLE_TOLERANCE (1 + speed) m/s^2: the section's polar is piecewise linear in the angle
# (a 1-degree table), and near a kink Newton's method needs a few more steps (at 19 m/s, 8)
SETTLE_MAX_EXTRA = 14
SETTLE_TOLERANCE = 1e-10


def _settled(p, env, s, controls, iterations):
    """(the state with its Wagner states settled by at least ``iterations`` Newton steps, the
    derivative there), with one copy of the derivative: each step takes the rates from the
    Jacobian's own primal evaluation, and one step more gives the derivative at the last
    iterate (about half the compilation time of separate evaluations). Up to SETTLE_MAX_EXTRA
    more steps while the rates are not settled."""
    shape = s.wagner.shape
    tol = SETTLE_TOLERANCE * (1.0 + jnp.sqrt(jnp.sum(s.velocity_b * s.velocity_b)))

    def rates(zf):
        d = state_derivative(p, env, replace(s, wagner=zf.reshape(shape)), controls, 0.0)
        return d.wagner.reshape(-1), d

    def body(carry):
        i, zf, _, _ = carry
        J, d = jax.jacfwd(rates, has_aux=True)(zf)
        return i + 1, zf - jnp.linalg.solve(J, d.wagner.reshape(-1)), zf, d

    def more(carry):
        i, _, _, d = carry
        unsettled = jnp.max(jnp.abs(d.wagner)) > tol
        return (i < iterations + 1) | ((i < iterations + 1 + SETTLE_MAX_EXTRA) & unsettled)

    z0 = jnp.zeros_like(s.wagner).reshape(-1)
    _, _, z, d = jax.lax.while_loop(more, body, (0, z0, z0, jax.tree.map(jnp.zeros_like, s)))
    return replace(s, wagner=z.reshape(shape)), d


@jax.jit
def settled_derivative(p: VehicleParams, env: Environment, speed, x, wings):
    """The state derivative in level flight at ``speed`` (m/s) with the trim unknowns ``x``
    (see _trim_state) but the wing angles ``wings`` (rad, (3,)), the wings' Wagner states
    settled to them (their fixed point). ``p`` should have ideal servos. One compiled function
    serves the trim residual and the controllers' linearisation about the trim."""
    s, u = _trim_state(p, speed, x)
    u = replace(u, wing_angle_rad=wings)
    s = replace(s, wing_angle=wings)
    return _settled(p, env, s, u, 6)[1]


_SETTLED_LOCK = threading.Lock()


def settled_derivative_host(p: VehicleParams, env: Environment, speed: float, x, wings):
    """settled_derivative as NumPy arrays, one call at a time: threads that ask for it at once
    (reproduce runs the trim sweep beside the scenarios) would each compile it."""
    with _SETTLED_LOCK:
        return jax.device_get(settled_derivative(p, env, jnp.asarray(float(speed)), jnp.asarray(np.asarray(x, float)),
                                                 jnp.asarray(np.asarray(wings, float))))


def make_residual(p: VehicleParams, env: Environment):
    """Residual r(x, speed) (NumPy) of the trim unknowns x = [alpha, throttle, elevator, rotor speed]."""
    p = dataclasses.replace(p, servo_model="ideal")

    def residual(x, speed):
        x = np.asarray(x, float)
        d = settled_derivative_host(p, env, speed, x, [0.0, 0.0, x[2]])
        # the Wagner states must have settled too (their rates, per unit of flight speed)
        wagner = np.max(np.abs(d.wagner)) / float(speed)
        return np.array([d.velocity_b[0], d.velocity_b[2], d.omega_b[1], np.mean(d.rotor_speed) / 1000.0, wagner])

    return residual


# incidences (deg) the solver starts from when the first start does not trim: the section's lift
# curve is strongly nonlinear (docs/model.md), and a start on the wrong side of a kink ends in a
# local minimum of the residual at speeds that do trim
RESTART_AOA_DEG = (12.0, 16.0)


def trim_level(p: VehicleParams, speed: float, env: Environment | None = None, guess=None, residual=None) -> dict:
    """Trim at one airspeed (m/s). Returns a dict of the trimmed values (or trimmable False).

    Starts from ``guess`` (default 5 deg, throttle 0.3); if that does not trim, from each of
    ``RESTART_AOA_DEG`` in turn, and keeps the first trim (or the smallest residual)."""
    env = make_environment() if env is None else env
    res = make_residual(p, env) if residual is None else residual
    f = lambda x: np.asarray(res(x, speed))
    first = np.array([math.radians(5.0), 0.3, 0.0, 1500.0]) if guess is None else np.asarray(guess, float)
    best = None
    for x0 in [first] + [np.array([math.radians(a), 0.4, 0.0, 1500.0]) for a in RESTART_AOA_DEG]:
        if not np.all(np.isfinite(f(np.clip(x0, *BOUNDS)))):  # (an airspeed the model cannot take)
            continue
        sol = least_squares(f, np.clip(x0, *BOUNDS), bounds=BOUNDS, x_scale=np.array([0.1, 0.1, 0.1, 500.0]),
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
        if best is None or np.linalg.norm(sol.fun) < np.linalg.norm(best.fun):
            best = sol
        if np.linalg.norm(sol.fun) < TOLERANCE:
            break
    if best is None:
        return {"airspeed_mps": float(speed), "trimmable": False, "aoa_deg": math.nan, "pitch_deg": math.nan,
                "throttle": math.nan, "elevator_deg": math.nan, "rotor_speed_rpm": math.nan, "residual": math.inf,
                "x": first.tolist()}
    sol = best
    alpha, duty, elevator, w_rot = sol.x
    norm = float(np.linalg.norm(sol.fun))
    return {"airspeed_mps": float(speed), "trimmable": bool(norm < TOLERANCE), "aoa_deg": math.degrees(alpha),
            "pitch_deg": -math.degrees(alpha), "throttle": float(duty), "elevator_deg": math.degrees(elevator),
            "rotor_speed_rpm": float(w_rot * 60 / (2 * math.pi)), "residual": norm, "x": sol.x.tolist()}


def trim_sweep(p: VehicleParams, speeds, env: Environment | None = None) -> list[dict]:
    """Trim at each speed, from the fastest down (each solution seeding the next slower one, which
    follows the trimmed branch towards the stall); rows come back in the order given."""
    env = make_environment() if env is None else env
    res = make_residual(p, env)
    rows, guess = {}, None
    for v in sorted(set(float(x) for x in speeds), reverse=True):
        row = trim_level(p, v, env, guess, res)
        rows[v] = row
        guess = row["x"] if row["trimmable"] else guess
    return [rows[float(v)] for v in speeds]
