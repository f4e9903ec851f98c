"""Stability margins of a closed loop (vehicle and controller) at an operating point.

The loop is broken at one actuator: the command the controller computes for it, y, is not
applied; a value v is applied instead. Linearised about the operating point over one control
step (the engine's zero-order hold and RK4 steps, ``sim.step``; the controller's own state
included), the broken loop is the discrete-time system

    z[k+1] = A z[k] + B v[k],    y[k] = C z[k] + D v[k]

(the Jacobians by ``jax.jacfwd``). Closing it (v = y) gives A + B C (D = 0: the controller sees
the state, not this step's command). The loop gain is L = -(C (e^{jwT} I - A)^{-1} B + D), so
that the closed loop is 1 + L = 0 as in the textbook negative-feedback loop. Reported:

* the gain margins: the factors k > 1 and k < 1 by which the actuator's command may be multiplied
  before the closed loop A + k B C has an eigenvalue on the unit circle (found on the eigenvalues
  themselves, not on a Nyquist plot, so that open-loop unstable modes need no counting);
* the phase margin: 180 deg + arg L at each frequency where |L| = 1 (the smallest);
* the closed loop's spectral radius and its slowest mode.

States that nothing depends on (the position along and across the path in still air and flat
water) are dropped: their eigenvalue 1 is neutral, not a margin. The operating point should be an
equilibrium of the closed loop (a trim with the controller at rest): the linearisation is then
the loop's small-signal behaviour there.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..core.types import Environment, State, VehicleParams, complete_state
from ..sim.engine import step


@dataclasses.dataclass(frozen=True)
class Margins:
    """Margins of one broken loop (see the module)."""

    gain_margin_up: float  # factor > 1 on the command at which the loop loses stability (inf: none up to 1e3)
    gain_margin_down: float  # factor < 1 (0: none down to zero gain)
    phase_margin_deg: float  # smallest over the gain crossovers (inf: |L| never crosses 1)
    gain_crossover_hz: float  # where that phase margin is taken (nan: none)
    spectral_radius: float  # of the closed loop's one-control-step map (< 1: stable)
    slowest_time_constant_s: float  # of its slowest mode, -T / ln|lambda|

    @property
    def gain_margin_db(self) -> float:
        """The smaller of the two gain margins, dB."""
        up = 20 * math.log10(self.gain_margin_up) if math.isfinite(self.gain_margin_up) else math.inf
        down = -20 * math.log10(self.gain_margin_down) if self.gain_margin_down > 0 else math.inf
        return min(up, down)


def linearise(p: VehicleParams, env: Environment, controller, inputs, state: State, ctrl_state, channel,
              t: float = 0.0, ctrl_dt: float = 0.01, sim_dt: float = 1e-3):
    """(A, B, C, D) of the loop broken at ``channel`` ((``"throttle"`` or ``"wing_angle_rad"``, index))
    about (state, ctrl_state) at time t, over one control step (see the module); z = the state's and
    the controller state's numbers (``jax.flatten_util.ravel_pytree``)."""
    field, index = channel
    if field not in ("throttle", "wing_angle_rad"):
        raise ValueError(f"channel {channel!r}: the field must be 'throttle' or 'wing_angle_rad'")
    sub = round(ctrl_dt / sim_dt)
    state = complete_state(p, state)
    z0, unravel = ravel_pytree((state, ctrl_state))

    def one_step(z, v):  # v: the applied value's change from the controller's command (0 at the point)
        s, cs = unravel(z)
        cs_new, u = controller(inputs, cs, t, s)
        y = getattr(u, field)[index]
        # the loop broken: the command's value is applied, its dependence on the state is not
        applied = dataclasses.replace(u, **{field: getattr(u, field).at[index].set(jax.lax.stop_gradient(y) + v)})
        s = jax.lax.fori_loop(0, sub, lambda i, x: step(p, env, x, applied, t + i * sim_dt, sim_dt), s)
        return ravel_pytree((s, cs_new))[0], y

    (A, B), (C, D) = jax.jit(jax.jacfwd(one_step, argnums=(0, 1)))(z0, jnp.zeros((), z0.dtype))
    out = tuple(np.asarray(m, float) for m in (A, B[:, None], C[None, :], np.reshape(D, (1, 1))))
    if not all(np.all(np.isfinite(m)) for m in out):
        raise ValueError("the loop's linearisation is not finite at this operating point: the vehicle or the "
                         "controller has no derivative there (a kink, such as the norm of a zero airspeed in hover)")
    return out


def _active(A, C, tol=1e-12):
    """Indices of the states something depends on (the others, and the ones only they feed, dropped)."""
    keep = np.ones(A.shape[0], bool)
    off = np.abs(A - np.eye(A.shape[0])) * (1 - np.eye(A.shape[0]))  # influence of column j on row i != j
    while True:
        idx = np.flatnonzero(keep)
        if not idx.size:
            return idx
        used = (off[np.ix_(idx, idx)].max(axis=0) > tol) | (np.abs(C[0, idx]) > tol)
        if used.all():
            return idx
        keep[idx[~used]] = False


def margins_of(A, B, C, D, dt: float, n_freq: int = 4000) -> Margins:
    """Margins (see the module) of the discrete-time broken loop (A, B, C, D) at step dt (s)."""
    idx = _active(A, C)
    if not np.any(np.abs(C[0, idx]) > 0.0):  # the command does not depend on the state here (it is saturated)
        lam = np.linalg.eigvals(A[np.ix_(idx, idx)]) if idx.size else np.zeros(1)
        return Margins(math.inf, 0.0, math.inf, math.nan, float(np.max(np.abs(lam))), math.nan)
    A, B, C = A[np.ix_(idx, idx)], B[idx], C[:, idx]
    rho = lambda k: float(np.max(np.abs(np.linalg.eigvals(A + k * B @ C))))

    def edge(lo, hi):  # the gain between lo (stable) and hi (unstable) at which rho crosses 1
        for _ in range(60):
            mid = math.sqrt(lo * hi) if lo > 0 else 0.5 * (lo + hi)
            lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
        return hi

    lam = np.linalg.eigvals(A + B @ C)
    r1 = float(np.max(np.abs(lam)))
    if r1 < 1.0:
        up = next((k for k in np.geomspace(1.0, 1e3, 61)[1:] if rho(k) >= 1.0), None)
        gm_up = math.inf if up is None else edge(up / 10 ** 0.05, up)
        gm_down = 0.0 if rho(0.0) < 1.0 else edge(1.0, 0.0)
    else:
        gm_up, gm_down = math.nan, math.nan
    w = np.geomspace(1e-3, math.pi / dt, n_freq)  # rad/s, up to the Nyquist frequency
    eye = np.eye(A.shape[0])
    L = -np.array([(C @ np.linalg.solve(np.exp(1j * wk * dt) * eye - A, B))[0, 0] for wk in w]) - D[0, 0]
    mag = np.abs(L)
    cross = np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0)
    pm, f_c = math.inf, math.nan
    for i in cross:
        a = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        phase = np.angle(L[i] + a * (L[i + 1] - L[i]), deg=True)
        margin = 180.0 + phase if phase <= 0 else phase - 180.0
        if abs(margin) < abs(pm):
            pm, f_c = float(margin), float((w[i] + a * (w[i + 1] - w[i])) / (2 * math.pi))
    slow = float(np.max(np.abs(lam[np.abs(lam) > 1e-12]))) if np.any(np.abs(lam) > 1e-12) else 0.0
    tau = -dt / math.log(slow) if 0.0 < slow < 1.0 else math.inf
    return Margins(gm_up, gm_down, pm, f_c, r1, tau)


def loop_margins(p: VehicleParams, env: Environment, controller, inputs, state: State, ctrl_state, channel,
                 t: float = 0.0, ctrl_dt: float = 0.01, sim_dt: float = 1e-3) -> Margins:
    """``margins_of`` the loop broken at ``channel`` about (state, ctrl_state): ``linearise``'s."""
    return margins_of(*linearise(p, env, controller, inputs, state, ctrl_state, channel, t, ctrl_dt, sim_dt), ctrl_dt)
