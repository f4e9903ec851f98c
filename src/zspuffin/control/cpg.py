"""Central pattern generator of the flapping wings (paper Eqs. 14-17, NOTES.md item 5).

Three coupled, amplitude-controlled phase oscillators, one per wing (CPG1-3 drive W1-W3):

    phi_i'  = omega_i + sum_j w_ij sin(phi_j - phi_i - b_ij)           (Eq. 14, omega_i = 2 pi f_i)
    r_i''   = a_r (a_r / 4 (R_i - r_i) - r_i')                         (Eq. 15, target R_i: item 5)
    x_i''   = a_x (a_x / 4 (X_i - x_i) - x_i')                         (Eq. 16)
    theta_i = x_i + r_i cos(phi_i)                                     (Eq. 17)

plus one addition (docs/control.md): the frequency and the phase biases that enter Eq. 14 are
states that follow the commanded gait through a first-order filter,

    omega_i' = a_c (2 pi f_i - omega_i),    b_ij' = a_c (phi_ij - b_ij),

so that a gait switch (a step of the commands) leaves phi_i', hence theta_i', continuous; r and
x are second order and already continuous to their first derivative. Everything is pure JAX and
runs the same in float32 (what the wing controller's microcontroller computes) and float64.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..core.integrators import rk4_step
from ..core.types import pytree, replace

TWO_PI = 2.0 * math.pi
TWO_PI_TAIL = 2.4492935982947064e-16  # 2 pi - float64(2 pi)


def two_pi_split(dtype):
    """(hi, lo): 2 pi rounded to dtype, and the rest 2 pi - hi rounded to dtype."""
    hi = np.asarray(TWO_PI, dtype)
    lo = np.asarray((TWO_PI - float(hi)) + TWO_PI_TAIL, dtype)
    return hi, lo


@pytree
class Gait:
    """The commanded parameters of one gait (one row of the paper's Table II); rows = W1, W2, W3."""

    omega_rad_s: jax.Array  # (3,) rad/s, 2 pi f_i, commanded angular frequency
    amplitude_rad: jax.Array  # (3,) rad, R_i, commanded amplitude
    offset_rad: jax.Array  # (3,) rad, X_i, commanded offset
    bias_rad: jax.Array  # (3, 3) rad, phi_ij: the commanded phi_j - phi_i


@pytree
class CPGParams:
    """Gains and coupling of the CPG, with the gait it is commanded to."""

    gait: Gait
    coupling_rad_s: jax.Array  # (3, 3) rad/s, w_ij (diagonal 0)
    a_r: jax.Array  # 1/s, amplitude gain (Eq. 15): double pole at -a_r / 2
    a_x: jax.Array  # 1/s, offset gain (Eq. 16): double pole at -a_x / 2
    a_c: jax.Array  # 1/s, gain of the command filter of omega_i and b_ij (not in the paper)


@pytree
class CPGState:
    """The oscillators' state; every field has one row per wing (bias: one matrix)."""

    phase_rad: jax.Array  # (3,) rad, phi_i, kept in [-pi, pi)
    phase_carry_rad: jax.Array  # (3,) rad, what the rounded phase lacks: phi_i - carry_i is the
    # compensated (Kahan) phase sum; bookkeeping only, its derivative is zero
    amplitude_rad: jax.Array  # (3,) rad, r_i
    amplitude_rate: jax.Array  # (3,) rad/s, r_i'
    offset_rad: jax.Array  # (3,) rad, x_i
    offset_rate: jax.Array  # (3,) rad/s, x_i'
    omega_rad_s: jax.Array  # (3,) rad/s, filtered 2 pi f_i (the omega_i of Eq. 14)
    bias_rad: jax.Array  # (3, 3) rad, filtered phi_ij (the b_ij of Eq. 14)


def biases_from_phases(phase_rad):
    """Phase-bias matrix phi_ij = psi_j - psi_i of desired phases psi (an array: NumPy in, NumPy out).

    Biases built this way are consistent (phi_ij + phi_jk = phi_ik), so a locked pattern exists."""
    return phase_rad[..., None, :] - phase_rad[..., :, None]


def cpg_init(params: CPGParams) -> CPGState:
    """Wings at rest at their neutral angle (r = x = 0), phases already at the gait's biases.

    phi_i(0) = phi_1i (so phi_1 = 0), in [-pi, pi): starting on the locked pattern avoids the
    unstable equilibrium of sine coupling half a period away from it.
    """
    g = params.gait
    zero = jnp.zeros_like(g.amplitude_rad)
    phase, carry = wrap_phase(g.bias_rad[0], zero)
    return CPGState(phase_rad=phase, phase_carry_rad=carry, amplitude_rad=zero, amplitude_rate=zero,
                    offset_rad=zero, offset_rate=zero, omega_rad_s=g.omega_rad_s, bias_rad=g.bias_rad)


def wrap_phase(phase, carry):
    """One exact shift of the phase by 2 pi into [-pi, pi), the rest of 2 pi moved into the carry.

    ``if (phi >= PI) {phi -= TWO_PI; carry += TWO_PI_LO;} else if (phi < -PI) {phi += TWO_PI;
    carry -= TWO_PI_LO;}`` with PI = TWO_PI / 2: both shifts are exact (Sterbenz), and
    phi - carry keeps its value. Enough for any phase in [-3 pi, 3 pi).
    """
    hi, lo = (jnp.asarray(c) for c in two_pi_split(phase.dtype))
    half = jnp.asarray(0.5 * hi, phase.dtype)
    up, down = phase >= half, phase < -half
    phase = jnp.where(up, phase - hi, jnp.where(down, phase + hi, phase))
    carry = jnp.where(up, carry + lo, jnp.where(down, carry - lo, carry))
    return phase, carry


def phase_rate(params: CPGParams, state: CPGState) -> jax.Array:
    """phi_i' of Eq. 14 with the filtered omega_i and b_ij; the sum over j runs left to right."""
    p = state.phase_rad
    terms = params.coupling_rad_s * jnp.sin((p[None, :] - p[:, None]) - state.bias_rad)  # [i, j]
    total = terms[:, 0]
    for j in range(1, terms.shape[1]):
        total = total + terms[:, j]
    return state.omega_rad_s + total


def _critically_damped(a, target, value, rate):
    # a (a / 4 (target - value) - rate): the double pole at -a/2 of Eqs. 15 and 16
    return a * ((a * jnp.asarray(0.25, value.dtype)) * (target - value) - rate)


def cpg_derivative(params: CPGParams, state: CPGState) -> CPGState:
    """Time derivative of the CPG state (the same pytree structure as the state)."""
    g = params.gait
    return CPGState(
        phase_rad=phase_rate(params, state),
        phase_carry_rad=jnp.zeros_like(state.phase_carry_rad),
        amplitude_rad=state.amplitude_rate,
        amplitude_rate=_critically_damped(params.a_r, g.amplitude_rad, state.amplitude_rad, state.amplitude_rate),
        offset_rad=state.offset_rate,
        offset_rate=_critically_damped(params.a_x, g.offset_rad, state.offset_rad, state.offset_rate),
        omega_rad_s=params.a_c * (g.omega_rad_s - state.omega_rad_s),
        bias_rad=params.a_c * (g.bias_rad - state.bias_rad),
    )


def cpg_step(params: CPGParams, state: CPGState, dt) -> CPGState:
    """One controller step of length dt: classical RK4, the phase added with compensation, wrapped.

    The exact sequence (every operation rounded on its own in the state's dtype; the float32
    mode is the reference for a C99 port, compiled without FMA contraction, -ffp-contract=off):

    1. ``f(y)`` is :func:`cpg_derivative`, component by component:
       ``phi' = omega + (((w_i0 s_i0) + w_i1 s_i1) + w_i2 s_i2)`` with
       ``s_ij = sin((phi_j - phi_i) - b_ij)``; ``r'' = a_r ((a_r * 0.25) (R - r) - r')`` (the same
       for x with a_x); ``omega' = a_c (Omega - omega)``, ``b' = a_c (B - b)``; carry' = 0.
    2. RK4 on y with its phase replaced by the phase increment d (d = 0 at the start; f sees
       the phase ``phi_n + d``): ``k1 = f(y)``, ``k2 = f(y + (0.5 dt) k1)``,
       ``k3 = f(y + (0.5 dt) k2)``, ``k4 = f(y + (1 dt) k3)`` (``0.5 dt``, ``1 dt`` are exact).
    3. ``acc = B1 k1``, ``acc = acc + B2 k2``, ``acc = acc + B2 k3``, ``acc = acc + B1 k4`` with
       ``B1 = 1/6`` and ``B2 = 2/6`` rounded to the dtype (float32: 0x3E2AAAAB, 0x3EAAAAAB);
       ``y = y + dt acc`` for r, r', x, x', omega, b; the increment is ``d = dt acc_phi``.
    4. Kahan sum of the phase: ``u = d - carry``, ``s = phi + u``, ``carry = (s - phi) - u``,
       ``phi = s``; then :func:`wrap_phase` (float32 constants: PI = 0x40490FDB,
       TWO_PI = 0x40C90FDB, TWO_PI_LO = 2 pi - TWO_PI = 0xB43BBD2E).

    The compensation keeps the float32 phase within rounding of the float64 one over a long
    run (the plain sum drifts by about 2e-4 rad a minute at 15 rad/s). No state is clipped.
    XLA on the CPU fuses some ``a * b + c`` into one FMA: its float32 results differ from the
    sequence above in the last bit of such operations (tests/test_cpg.py runs a NumPy copy of
    the sequence against it). One wrap per step needs |phi'| dt < pi.
    """
    dtype = state.phase_rad.dtype
    dt = jnp.asarray(dt, dtype)
    base = state.phase_rad
    f = lambda y, _t: cpg_derivative(params, replace(y, phase_rad=base + y.phase_rad))
    new = rk4_step(f, replace(state, phase_rad=jnp.zeros_like(base)), jnp.zeros((), dtype), dt)
    u = new.phase_rad - state.phase_carry_rad
    s = base + u
    phase, carry = wrap_phase(s, (s - base) - u)
    return replace(new, phase_rad=phase, phase_carry_rad=carry)


def cpg_output(params: CPGParams, state: CPGState):
    """(theta, theta') of Eq. 17 in rad and rad/s: ``theta = x + r cos(phi)``,
    ``theta' = (x' + r' cos(phi)) - (r sin(phi)) phi'``. theta' depends on the state only
    (the commands enter through the filtered omega and b)."""
    c, s = jnp.cos(state.phase_rad), jnp.sin(state.phase_rad)
    theta = state.offset_rad + state.amplitude_rad * c
    theta_dot = (state.offset_rate + state.amplitude_rate * c) - (state.amplitude_rad * s) * phase_rate(params, state)
    return theta, theta_dot


# --------------------------------------------------------------------------- continuity bounds
def step_change_bounds(params: CPGParams, gaits: Gait, state0: CPGState, dt: float) -> dict:
    """Bounds on |theta(t + dt) - theta(t)| and |theta'(t + dt) - theta'(t)| from the gains alone.

    Valid for any gait schedule whose gaits are the rows of ``gaits`` (stacked, any number, any
    switch times), started from ``state0`` with r' = x' = 0. The derivation (docs/control.md)
    uses only that the critically damped r, x and the first-order filtered omega, b are
    weighted averages of their commands (non-negative impulse responses of unit area):

        |x'| <= a dX / (2e),  |x''| <= a^2 dX (1 + e^-2) / 4   (dX: range of X_i and x_i(0))
        |r| <= R_max,  |phi'| <= Om = omega_max + sum_j |w_ij|
        |phi''| <= a_c d_omega + sum_j |w_ij| (d_omega_ij + W_i + W_j + a_c d_b_ij)

    and theta' = x' + r' cos - r sin phi', theta'' = x'' + r'' cos - 2 r' sin phi' - r cos phi'^2
    - r sin phi''. The bounds hold for the exact flow; RK4's values differ from it by O(dt^5)
    per step, far inside the bounds' margin.
    """
    f = lambda a: np.asarray(a, np.float64)
    if np.any(f(state0.amplitude_rate) != 0) or np.any(f(state0.offset_rate) != 0):
        raise ValueError("step_change_bounds assumes a start with r' = x' = 0")
    g = jax.tree.map(f, gaits)
    a_r, a_x, a_c = float(params.a_r), float(params.a_x), float(params.a_c)
    w = np.abs(f(params.coupling_rad_s))
    rng = lambda cmd, init: np.max(np.vstack([cmd, init[None]]), 0) - np.min(np.vstack([cmd, init[None]]), 0)
    dX = rng(g.offset_rad.reshape(-1, 3), f(state0.offset_rad))
    dR = rng(g.amplitude_rad.reshape(-1, 3), f(state0.amplitude_rad))
    r_max = np.max(np.abs(np.vstack([g.amplitude_rad.reshape(-1, 3), f(state0.amplitude_rad)[None]])), 0)
    om = np.vstack([g.omega_rad_s.reshape(-1, 3), f(state0.omega_rad_s)[None]])
    om_lo, om_hi = om.min(0), om.max(0)
    b = np.concatenate([g.bias_rad.reshape(-1, 3, 3), f(state0.bias_rad)[None]], 0)
    d_b = b.max(0) - b.min(0)
    W = w.sum(1)
    Om = np.maximum(np.abs(om_lo), np.abs(om_hi)) + W
    e = math.e
    x_dot, r_dot = a_x * dX / (2 * e), a_r * dR / (2 * e)
    x_dd, r_dd = a_x**2 * dX * (1 + e**-2) / 4, a_r**2 * dR * (1 + e**-2) / 4
    d_om_ij = np.maximum(om_hi[None, :] - om_lo[:, None], om_hi[:, None] - om_lo[None, :])
    phi_dd = a_c * (om_hi - om_lo) + np.sum(w * (d_om_ij + W[:, None] + W[None, :] + a_c * d_b), 1)
    theta_dot_max = x_dot + r_dot + r_max * Om
    theta_dd_max = x_dd + r_dd + 2 * r_dot * Om + r_max * Om**2 + r_max * phi_dd
    return {"theta_rad": float(dt * theta_dot_max.max()), "theta_rate_rad_s": float(dt * theta_dd_max.max()),
            "theta_rate_max_rad_s": float(theta_dot_max.max()), "theta_accel_max_rad_s2": float(theta_dd_max.max())}
