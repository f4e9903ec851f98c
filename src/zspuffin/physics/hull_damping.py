"""Linear and quadratic water damping of the hull, scaled by the vehicle's wetted share.

    tau_i = -fbar (d_lin,i + d_quad,i |nu_r,i|) nu_r,i,   nu_r = [v - v_current; omega]
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.types import VehicleParams


def hull_damping(p: VehicleParams, fbar, nu_r):
    """Generalised damping force (6 rows) for the twist relative to the current ``nu_r`` (6 rows)."""
    lin, quad = p.damping.linear, p.damping.quadratic
    return tuple(-fbar * (lin[i] + quad[i] * jnp.abs(nu_r[i])) * nu_r[i] for i in range(6))
