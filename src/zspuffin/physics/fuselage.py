"""Fuselage force and moment (paper Eq. F_f, M_f) from aircraft-convention coefficients.

The coefficients follow Etkin's convention (y right, z down, C_m positive nose-up); here y is
left and z up, so the pitching and yawing moments and side force change sign. Drag is along
-v_r and lift along (v_r x y_b), perpendicular to v_r, for every alpha and beta. The density is
the blend of the two media by the vehicle's wetted share.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.types import VehicleParams

EPS_SPEED = 1e-6  # m/s, regularises directions of zero relative velocity


def fuselage_wrench(p: VehicleParams, rho, v_r, omega):
    """Force and moment (two 3-tuples of rows) for the velocity relative to the fluid ``v_r`` and
    the angular velocity ``omega`` (rows, body axes)."""
    a = p.aero
    u, v, w = v_r[0], v_r[1], v_r[2]
    V2 = u * u + v * v + w * w
    V = jnp.sqrt(V2 + EPS_SPEED**2)
    half_rho_s = 0.5 * rho * a.s_ref
    # drag: cd0 plus cross-flow drag, growing with sin^2 of the total incidence
    cd_v = a.cd0 * V + a.cd_cross * (v * v + w * w) / V
    k_drag = -half_rho_s * cd_v
    # lift: C_L = cl_alpha sin(a) cos(a) cos^2(b) -> |L| = q S cl_alpha (-w u) / V^2
    xz = jnp.sqrt(u * u + w * w + EPS_SPEED**2)
    k_lift = half_rho_s * a.cl_alpha * (-w * u) / xz
    force = (k_drag * u + k_lift * -w, k_drag * v + half_rho_s * a.cy_beta * V * v, k_drag * w + k_lift * u)
    c = a.c_ref
    k_s, k_r = half_rho_s * c, 0.5 * half_rho_s * c * c * V
    moment = (k_s * (-a.cl_beta * V * v) + k_r * (a.cl_p * omega[0]), k_s * (a.cm_alpha * w * u) + k_r * (a.cm_q * omega[1]),
              k_s * (a.cn_beta * V * v) + k_r * (a.cn_r * omega[2]))
    return force, moment
