"""Section loads of the lifting strips: one model for fixed wings in air and flapping foils in water.

Each strip is a 2D section moving with the chordwise speed ``U`` (towards its leading edge,
relative to the local fluid), the normal speed ``w`` of its mid-chord and the nose-up pitch
rate ``alpha_dot``. In the notation of Theodorsen's theory (b = c/2, upwash positive):

    V0 = -w                       upwash at mid-chord
    V1 = b alpha_dot              change of upwash from mid-chord to trailing edge
    Q  = V0 + V1/2 + w_ind        upwash at the three-quarter chord, with the lifting line's
                                  induced velocity w_ind (negative: downwash)

Circulatory loads (Wagner). The upwash seen by the circulation lags Q through Jones's
two-exponential approximation of Wagner's function, in reduced time s = 2 V t / c:

    Q_e = (1 - A1 - A2) Q + z1 + z2,    z_j' = (2 V / c) b_j (A_j Q - z_j),  V = |(U, Q)|

and the section polar gives the loads at the effective incidence alpha_e = atan2(Q_e, U): lift
perpendicular and drag parallel to the effective relative velocity (U, Q_e), pitching moment
about the quarter chord, where the circulatory force acts, with the dynamic pressure of the
current speed V (not of the lagged upwash: a foil that stops keeps no lift). In steady flow
this is the polar exactly; for small amplitudes it is Theodorsen's circulatory lift
2 pi rho U b C(k) Q.

Leading-edge suction. Garrick's suction force is S = 2 pi rho b (Q_e - V1/2)^2 per unit span.
Its steady part 2 pi rho b Q_e^2 is the chordwise component of the polar's lift; the rest,

    dS = eta 2 pi rho b (V1^2 / 4 - Q_G V1),   Q_G = C_L V / (2 pi)  (circulation as upwash),

is added along the chord towards the leading edge with the named efficiency eta (1 = Garrick,
0 = no unsteady suction). Using the polar's C_L in Q_G lets the suction collapse with the
circulation when the section stalls.

In the quasi-steady model Q_e = Q; the lifting line still takes its circulation from the
Wagner states (which then only lag the induced velocity). Non-circulatory loads are not here: they are the strips' added mass, which sits in the
vehicle's mass matrix (physics/added_mass.py), with its Kirchhoff terms and the Munk moment.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..core.types import WingAero
from .polar import polar_coefficients

EPS_SPEED = 1e-6  # m/s, regularises the direction of a zero relative velocity
WING_MODELS = ("unsteady", "quasi-steady", "paper-averaged", "potential")


# atan on [0, 1] as atan(k/8) + atan(u) with k = round(8 t), u = (t - k/8) / (1 + t k/8), |u| <= 1/16,
# and atan(u) by its series through u^15 (the first term left out is below 2^-56 of atan(u))
ATAN_NODES = tuple(float(a) for a in np.arctan(np.arange(9) / 8.0))
ATAN_SERIES = tuple((-1.0) ** j / (2 * j + 1) for j in range(8))


def atan2(y, x):
    """atan2(y, x) in vector arithmetic (equal to numpy.arctan2 to round-off, tests/test_numerics.py).

    XLA:CPU calls the C library's scalar atan2 for each element; the strips need two angles of
    attack per derivative, and this form (two divisions, a select chain, a short polynomial) is
    several times cheaper. Octant reduction to t = min/max in [0, 1], then ``ATAN_NODES``.
    """
    ax, ay = jnp.abs(x), jnp.abs(y)
    big, small = jnp.maximum(ax, ay), jnp.minimum(ax, ay)
    t = small / jnp.where(big == 0, 1.0, big)
    k = jnp.round(8.0 * t)
    tk = 0.125 * k
    u = (t - tk) / (1.0 + t * tk)
    u2 = u * u
    acc = ATAN_SERIES[-1]
    for c in ATAN_SERIES[-2::-1]:
        acc = c + u2 * acc
    node = jnp.full_like(t, ATAN_NODES[0])
    for j in range(1, 9):
        node = jnp.where(k == j, ATAN_NODES[j], node)
    r = node + u * acc  # in [0, pi/4]: the angle of (big, small)
    r = jnp.where(ay > ax, 0.5 * math.pi - r, r)
    r = jnp.where(jnp.signbit(x), math.pi - r, r)
    return jnp.where(jnp.signbit(y), -r, r)


def _angle(y, x):
    """atan2(y, x) whose gradient stays finite at (0, 0) (the angle is taken as 0 there)."""
    zero = (x * x + y * y) == 0
    return jnp.where(zero, 0.0, atan2(jnp.where(zero, 0.0, y), jnp.where(zero, 1.0, x)))


def _wagner_sum(z):
    """Sum of the Wagner states: z (..., 2), or a tuple of them (the batched kernel's rows)."""
    if not isinstance(z, (tuple, list)):
        return jnp.sum(z, -1)
    out = z[0]
    for zj in z[1:]:
        out = out + zj
    return out


def lag_circulation(wa: WingAero, U, q_geo, z, rho, mu, chord):
    """Circulation (m^2/s) of the lagged upwash held in the Wagner states (for the lifting line).

    The lagged upwash sets the incidence; the speed is the current one, |(U, q_geo)|. ``z`` is
    (..., 2) or a pair of arrays shaped like U (as in ``section_loads``).
    """
    q_lag = _wagner_sum(z) / jnp.sum(wa.wagner_a)
    v = jnp.sqrt(U * U + q_geo * q_geo + EPS_SPEED**2)
    cl, _, _ = polar_coefficients(wa.polar, _angle(q_lag, U), rho * v * chord / mu)
    return 0.5 * v * chord * cl


def section_loads(wa: WingAero, model: str, U, w, alpha_dot, w_ind, z, rho, mu, chord, width, image=1.0):
    """Circulatory and suction loads of strips and the rates of their Wagner states.

    Returns (F_n, F_c, M_p, z_dot): force along the strip normal and along the chord (towards
    the leading edge), nose-up moment about mid-chord (N, N m), and dz/dt (m/s^2). The Wagner
    states ``z`` are (S, 2), or a pair of arrays shaped like U (then so is z_dot). ``image``: a
    factor on the three-quarter-chord upwash (a free surface's image, ``physics.free_surface``).
    """
    b = 0.5 * chord
    v1 = b * alpha_dot
    q = image * (-w + 0.5 * v1 + w_ind)
    a, bj = wa.wagner_a, wa.wagner_b
    v_rel = jnp.sqrt(U * U + q * q + EPS_SPEED**2)
    rate = 2.0 * v_rel / chord
    if isinstance(z, (tuple, list)):
        z_dot = tuple(rate * bj[j] * (a[j] * q - z[j]) for j in range(len(z)))
    else:
        z_dot = rate[:, None] * bj * (a * q[:, None] - z)
    q_e = q if model == "quasi-steady" else (1.0 - jnp.sum(a)) * q + _wagner_sum(z)
    ve = jnp.sqrt(U * U + q_e * q_e + EPS_SPEED**2)
    cl, cd, cm = polar_coefficients(wa.polar, _angle(q_e, U), rho * v_rel * chord / mu)
    qs = 0.5 * rho * (U * U + q * q) * chord * width
    f_n = qs * (cl * U + cd * q_e) / ve
    f_c = qs * (cl * q_e - cd * U) / ve
    q_gamma = cl * v_rel / (2.0 * math.pi)
    f_c = f_c + wa.le_suction * 2.0 * math.pi * rho * b * width * (0.25 * v1 * v1 - q_gamma * v1)
    m_p = qs * chord * cm + 0.25 * chord * f_n
    return f_n, f_c, m_p, z_dot


def paper_averaged_thrust(wa: WingAero, rho_water, wet, te_arm, wing_rate, chord, width):
    """Paper's time-averaged flapping thrust (NOTES.md item 4 resolved), along each strip's chord.

    T = 1/2 rho_w C_fx S V_f^2 with V_f = te_arm * |wing rate| the trailing edge's flapping speed
    (its cycle mean square is (te_arm omega R)^2 / 2): it does not vanish at zero vehicle speed,
    and it points along the wing's chord, i.e. along the offset X_i on average.
    """
    vf = te_arm * wing_rate
    return 0.5 * rho_water * wet * wa.paper_thrust_coefficient * chord * width * vf * vf
