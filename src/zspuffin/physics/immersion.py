"""Where the hull and the wing strips are relative to the free surface.

Each strip and hull cell is a box whose wetted share follows from its centre height and the
vertical projections of its edges (``environment.box_wetted_fraction_fast``, or a linear ramp
with ``cell_model = "linear"``); each hull ellipsoid's wet part is the exact cap under a surface
taken flat at the elevation over its centre. The displaced volume, its moment (for buoyancy)
and the volume-weighted wetted share of the whole vehicle (for the fuselage's medium) follow.
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import environment as envm
from ..core.rows import contract, dot_rows, lead_sum, project
from ..core.types import Environment, VehicleParams, pytree
from . import wetted_share as ws
from .constants import full_volume  # noqa: F401  (one of the vehicle's constants)
from .free_surface import strip_factors
from .geometry import shared_by_batch


@pytree
class Immersion:
    strip_fraction: object  # (S, B) wetted share of each wing strip
    strip_density: object  # (S, B) 1/m, d(strip_fraction)/d(surface height)
    strip_circulation: object  # (S, B) the surface's factor on each strip's circulatory upwash (``free_surface``)
    strip_mass_share: object  # (S, B) the wetted share that scales its added mass, images included
    strip_mass_density: object  # (S, B) 1/m, d(strip_mass_share)/d(surface height)
    ellipsoid_fraction: object  # (E, B)
    ellipsoid_centroid: object  # (3, E, B) m, centroid of each ellipsoid's wet part (body axes)
    ellipsoid_density: object  # (E, B) 1/m
    volume: object  # (B,) m^3 submerged
    volume_moment: tuple  # 3 rows (B,) m^4: sum of submerged volume x position (body axes)
    hull_fraction: object  # (B,) volume-weighted wetted share of the whole vehicle
    cg_depth: object  # (B,) m, depth of the CG under the surface over it (negative above)


def box_fraction(p: VehicleParams, z, eta, w0, w1, w2):
    """Wetted share of box elements with vertical edge projections w0, w1, w2, and its derivative
    with respect to the surface height (1/m)."""
    if p.cell_model == "linear":
        extent = w0 + w1 + w2
        f = ws.wetted_fraction(z, eta, extent)
        return f, jnp.where((f > 0) & (f < 1), 1.0 / extent, 0.0)
    return ws.box_wetted_fraction_fast(z, eta, w0, w1, w2)


def surface_over(env: Environment, pos, R, c, z, t):
    """Surface elevation over body points c (rows, any shape) whose heights z are known."""
    if env.waves.amplitude.shape[0] == 0:  # static: calm water
        return jnp.zeros_like(z)
    return envm.surface_elevation(env, pos[0] + dot_rows(c, R[0]), pos[1] + dot_rows(c, R[1]), t)


def ellipsoid_caps(env: Environment, ell_c, ell_semi, pos, R, t):
    """Exact wetted fractions, centroids (3, E, ...) and d(fraction)/d(eta) of ellipsoids with
    constant centres and semi-axes (3, E, 1...).

    The ellipsoid x = c + diag(semi) u, |u| <= 1, maps the surface z = eta onto the plane
    u . g_hat = s with g = semi * e_z (body), s = (eta - z_c) / |g|: the wet part is a cap of
    the unit ball of height h = 1 + s (``environment.ball_cap``)."""
    ez = tuple(c[None] for c in R[2])
    z_e = pos[2] + dot_rows(ell_c, ez)
    eta_e = surface_over(env, pos, tuple(tuple(c[None] for c in row) for row in R), ell_c, z_e, t)
    ge = ell_semi * jnp.stack(ez)
    ell = jnp.sqrt(ge[0] * ge[0] + ge[1] * ge[1] + ge[2] * ge[2])
    f_e, depth, dfrac = ws.ball_cap((eta_e - z_e) / ell)
    return f_e, ell_c - ell_semi * (ge / ell[None]) * depth[None], dfrac / ell


def immersion(p: VehicleParams, env: Environment, k, g, pos, R, t) -> Immersion:
    """Wetted shares of strips (geometry ``g``), ellipsoids and hull cells at position ``pos`` and
    attitude ``R`` (rows)."""
    ezr = R[2]
    r, ch, n = g.center, g.chord_dir, g.normal
    mm = shared_by_batch(g, pos[2])
    z_s = pos[2] + project(r, ezr, mm)
    eta_s, n_up = surface_over(env, pos, R, r, z_s, t), jnp.abs(project(n, ezr, mm))
    f_s, d_s = box_fraction(p, z_s, eta_s, k.chord * jnp.abs(project(ch, ezr, mm)),
                            k.span * jnp.abs(project(k.span_ax, ezr, mm)), k.thick * n_up)
    circulation, mass_share, mass_density = strip_factors(p.free_surface, k.chord, eta_s - z_s, n_up, f_s, d_s)
    f_e, c_e, d_e = ellipsoid_caps(env, k.ell_c, k.ell_semi, pos, R, t)
    v_strip, v_ell = f_s * k.strip_vol, f_e * k.ell_vol
    vol = lead_sum(v_strip) + lead_sum(v_ell)
    arm = [a + lead_sum(v_ell * c_e[i]) for i, a in enumerate(contract(r, v_strip, mm))]
    if k.cell_vol.shape[0] > 0:  # static
        ezc = tuple(c[None] for c in ezr)
        zc = pos[2] + dot_rows(k.cell_c, ezc)
        f_c, _ = box_fraction(p, zc, surface_over(env, pos, R, k.cell_c, zc, t), k.cell_size[0] * jnp.abs(ezc[0]),
                              k.cell_size[1] * jnp.abs(ezc[1]), k.cell_size[2] * jnp.abs(ezc[2]))
        v_cell = f_c * k.cell_vol
        vol = vol + lead_sum(v_cell)
        arm = [arm[i] + lead_sum(v_cell * k.cell_c[i]) for i in range(3)]
    eta_cg = surface_over(env, pos, R, (0.0, 0.0, 0.0), pos[2], t)  # (the CG: the body origin)
    return Immersion(f_s, d_s, circulation, mass_share, mass_density, f_e, c_e, d_e, vol, tuple(arm), vol / k.full_volume,
                     eta_cg - pos[2])
