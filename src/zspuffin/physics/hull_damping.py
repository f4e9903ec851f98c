"""Water damping of the hull, scaled by the vehicle's wetted share.

    tau_i = -fbar (d_lin,i + d_rad,i exp(-max(d, 0) / L) + d_quad,i |nu_r,i|) nu_r,i,   nu_r = [v - v_current; omega]

``d_lin`` is viscous (skin friction and separation at low speed: at any depth); ``d_rad`` is the
damping of the waves the hull radiates, which needs the surface: a source at depth d radiates
waves of amplitude ~ exp(-k d) and power ~ exp(-2 k d), so it fades as exp(-d / L) with
L = 1 / (2 k) at the wavenumber k = omega^2 / g of the motion (``radiation_depth``; the shipped
0.23 m is the floating heave's, omega about 4.6 rad/s). At and above the surface (d <= 0) it is
whole; fbar takes it away as the hull leaves the water.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.types import VehicleParams


def hull_damping(p: VehicleParams, fbar, cg_depth, nu_r):
    """Generalised damping force (6 rows) for the twist relative to the current ``nu_r`` (6 rows),
    with the CG ``cg_depth`` (m) under the surface."""
    d = p.damping
    fade = jnp.exp(-jnp.maximum(cg_depth, 0.0) / d.radiation_depth)
    return tuple(-fbar * (d.linear[i] + d.radiation[i] * fade + d.quadratic[i] * jnp.abs(nu_r[i])) * nu_r[i]
                 for i in range(6))
