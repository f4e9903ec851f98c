"""Water entry (von Karman): entering elements take their added-mass momentum from the body.

    tau_entry = -k_entry dM_A/dt nu_r,   d(fraction)/dt = d(fraction)/d(eta) (eta' - z')

with z' the vertical speed of the element's centre (body motion incl. rotation and, with dynamic
servos, a strip's motion about its hinge: a flapping wing's strips re-enter by their own stroke)
and eta' the local surface rise; leaving elements count zero. A strip's share is that of its
added mass, the free surface's image included (``free_surface``: its added mass also grows as
it goes deeper). The change of an element's vertical extent as it rotates (its trailing edge's
motion relative to its mid-chord) is left out. ``entry_momentum`` (k_entry) is the vehicle's named share.
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import environment as envm
from ..core.rows import contract, cross_rows, dot_rows, lead_sum, matrows, project
from .added_mass import entry_scale, water_scale
from .geometry import shared_by_batch


def entering_rates(env, k, g, im, pos, R, v, om, t, strip_rate=None):
    """Rates (1/s) at which strips (S, B; their added mass' share, images included) and ellipsoids
    (E, B) enter the water; with the strips' wing rates, their mid-chords' motion about the hinges too."""
    ezr = R[2]
    v_up, spin_up = dot_rows(v, ezr), cross_rows(ezr, om)
    r = g.center
    zd_s = v_up + project(r, spin_up, shared_by_batch(g, v_up))
    if strip_rate is not None:
        zd_s = zd_s + strip_rate * dot_rows(g.arm, ezr)
    zd_e = v_up + dot_rows(k.ell_c, tuple(c[None] for c in spin_up))
    if env.waves.amplitude.shape[0] > 0:  # static
        zd_s = zd_s - envm.surface_elevation_rate(env, pos[0] + dot_rows(r, R[0]), pos[1] + dot_rows(r, R[1]), t)
        ec = tuple(tuple(c[None] for c in row) for row in R)
        zd_e = zd_e - envm.surface_elevation_rate(env, pos[0] + dot_rows(k.ell_c, ec[0]),
                                                  pos[1] + dot_rows(k.ell_c, ec[1]), t)
    return jnp.maximum(-im.strip_mass_density * zd_s, 0.0), jnp.maximum(-im.ellipsoid_density * zd_e, 0.0)


def water_entry(p, env, k, g, im, pos, R, v, om, nu_r, t, g6, gh=None, strip_rate=None):
    """Generalised force of water entry: body wrench (6 rows) and, with the strips' hinge entries
    ``gh`` and wing rates ``strip_rate`` (dynamic servos), hinge moments (3 rows; else None)."""
    scale = entry_scale(env)  # the strips' added mass gained per share wetted (the hull's: water_scale)
    r_s, r_e = entering_rates(env, k, g, im, pos, R, v, om, t, strip_rate)
    mm = shared_by_batch(g, v[0])
    gnu = project(g6, nu_r, mm)
    enu = project(k.pitch, nu_r[3:], mm)
    if strip_rate is not None:
        gnu, enu = gnu + gh * strip_rate, enu + k.eh * strip_rate
    a = scale * r_s * k.m_n * gnu
    b = scale * r_s * k.i_p * enu
    ell_m = lead_sum(matrows(k.ell_am6, nu_r).reshape((-1, 6) + a.shape[1:]) * (water_scale(env) * r_e)[:, None])
    ga, pb = contract(g6, a, mm), contract(k.pitch, b, mm)
    ent = [ga[i] + (pb[i - 3] if i >= 3 else 0.0) + ell_m[i] for i in range(6)]
    body = [-p.entry_momentum * ent[i] for i in range(6)]
    if strip_rate is None:
        return body, None
    ent_h = k.onehot @ (a * gh + b * k.eh)
    return body, [-p.entry_momentum * ent_h[j] for j in range(3)]
