"""Contact of the hull with the seabed, the plane z = -h (h the water depth of the wave field).

Each hull element touches at its lowest point: an ellipsoid x = c + diag(a) u, |u| <= 1, at
c - diag(a)^2 g / |diag(a) g| (g = e_z in body axes, inertial up), a box cell at its lowest
corner c - (s / 2) sign(g). Where that point is below the bed by d > 0 it gets the penalty force

    F = max(k d - c_n z', 0) e_z - c_t (v_p - z' e_z)

(z' the point's vertical speed, v_p its velocity; the normal part only pushes) and the moment
r_p x F about the CG. k, c_n, c_t are the vehicle's ``[seabed_contact]`` (``SeabedContact``).
Shortcuts: the wing strips do not touch, and the bed is flat and rigid.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.rows import cross_rows, dot_rows, lead_sum


def _point_loads(sb, depth, pos, R, v, om, point):
    """Force and moment (rows (n, B)) on contact points ``point`` (3 rows (n, B), body axes)."""
    ez = tuple(c[None] for c in R[2])
    sink = -depth - (pos[2] + dot_rows(point, ez))  # how far below the bed
    vp = tuple(v[i][None] + c for i, c in enumerate(cross_rows(tuple(w[None] for w in om), point)))
    vz = dot_rows(vp, ez)
    touching = sink > 0.0
    normal = jnp.where(touching, jnp.maximum(sb.stiffness * sink - sb.damping * vz, 0.0), 0.0)
    slide = jnp.where(touching, sb.friction, 0.0)
    force = tuple(normal * ez[i] - slide * (vp[i] - vz * ez[i]) for i in range(3))
    return force, cross_rows(point, force)


def seabed_contact(p, env, k, pos, R, v, om):
    """Body wrench (6 rows) of the seabed on the hull's ellipsoids and box cells."""
    ez = jnp.stack([c[None] for c in R[2]])  # (3, 1, B)
    ge = k.ell_semi * ez
    size = jnp.sqrt(ge[0] * ge[0] + ge[1] * ge[1] + ge[2] * ge[2])
    lowest = tuple(k.ell_c[i] - k.ell_semi[i] * ge[i] / size for i in range(3))
    forces, moments = _point_loads(p.seabed, env.waves.depth, pos, R, v, om, lowest)
    wrench = [lead_sum(c) for c in forces + moments]
    if k.cell_vol.shape[0] > 0:  # static: box cells
        corner = tuple(k.cell_c[i] - 0.5 * k.cell_size[i] * jnp.sign(R[2][i])[None] for i in range(3))
        forces, moments = _point_loads(p.seabed, env.waves.depth, pos, R, v, om, corner)
        wrench = [w + lead_sum(c) for w, c in zip(wrench, forces + moments, strict=True)]
    return wrench
