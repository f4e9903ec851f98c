"""Water trapped in the flooded parts of the wings: it fills them while they are wetted, rides with
them as mass, and drains when they leave the water.

Each strip's flooded part (``wings.*.flooded_fraction`` of its section volume V_f) holds m kg of
water, a state. Wetted by the share f, it tends to m_eq = rho_water V_f f with a time constant
(``[flooding]``): the fill time while m < m_eq, the drain time while m > m_eq,

    m' = (m_eq - m) / tau.

What floods is taken from the surrounding water at rest in its current: it must be brought to the
strip's velocity u, a force -m'_in (u - v_current) on the strip (m'_in = max(m', 0)). What drains
leaves with the strip's velocity and takes its own momentum along: no force. The mass of vehicle
and trapped water is m_vehicle + sum m and changes only by what floods in and drains out.

The water is a point mass at each strip's mid-chord turning with its wing (``moving_masses``'
point-mass terms: the whole m J^T J in the mass matrix, -m J^T kappa, its weight at the strip),
and the wetted part of the flooded volume displaces water again: buoyancy rho_water g V_f f at the
strip (the hull's buoyancy leaves the flooded volume out). When the trapped water has settled,
m = m_eq, its weight and that buoyancy cancel: the statics of a submerged vehicle are those of a
vehicle whose flooded parts are not there, and the water's mass still takes part in the dynamics.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.rows import cross_rows
from .moving_masses import point_mass_blocks, point_mass_forces
from .strips import strip_wrench


def trapped_water_rate(p, k, env, im, trapped):
    """dm/dt (S, B) kg/s of the strips' trapped water ``trapped`` (S, B) at the immersion ``im``."""
    target = env.rho_water * k.flood_vol * im.strip_fraction
    filling = target > trapped
    return (target - trapped) / jnp.where(filling, p.flooding.fill_time, p.flooding.drain_time)


def _onehot(k):
    return tuple(k.onehot[h][:, None] for h in range(3))  # (S, 1) rows: strip s rides on wing h


def trapped_water_blocks(k, g, trapped, hinges: bool):
    """The trapped water's mass-matrix blocks: body block (dict of the lower triangle's rows),
    body-hinge coupling (6 x 3 rows) and hinge diagonal (3 rows) with ``hinges`` (else None)."""
    return point_mass_blocks(trapped, g.center, g.arm, _onehot(k), hinges)


def trapped_water_loads(k, g, env, R, im, trapped, rate_in, v, om, cur, strip_rate=None):
    """The trapped water's generalised force: its weight less its inertia (-m kappa), the buoyancy of
    the wetted flooded volume, and the momentum of the inflow ``rate_in`` (S, B, kg/s, >= 0); body
    rows (6) and, with the strips' wing rates ``strip_rate`` (dynamic servos), hinge rows (3)."""
    r, e = g.center, g.arm
    grav = tuple(-env.gravity * c for c in R[2])
    f = point_mass_forces(trapped, r, e, k.axis, grav, v, om, strip_rate)
    lift = env.rho_water * env.gravity * k.flood_vol * im.strip_fraction
    u = tuple(a + b for a, b in zip(v, cross_rows(om, r), strict=True))
    if strip_rate is not None:
        u = tuple(u[i] + strip_rate * e[i] for i in range(3))
    f = tuple(f[i] + lift * R[2][i] - rate_in * (u[i] - cur[i]) for i in range(3))
    return strip_wrench(k, g, f, (0.0, 0.0, 0.0), strip_rate is not None)  # forces at the mid-chords
