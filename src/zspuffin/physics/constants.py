"""The vehicle's constants in the batched layout (a trailing batch axis of size 1, or none).

Geometry that turns with a wing is stored as the three Rodrigues terms d + e cos + f sin of its
wing angle, so the geometry stage is a few multiply-adds. Fields noted with leading axes
(3, 3, ...), (2, 3, ...) or (3, ...), except ``ell_c`` and ``ell_semi``, are nested tuples of
arrays along those axes: slices of one stacked constant were copied out in every derivative by
XLA:CPU (docs/speed.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.rows import TRIL
from ..core.types import VehicleParams, pytree
from .rigid_body import rigid_body_mass_matrix

TRIL_FLAT = np.array([6 * i + j for i, j in TRIL])
PITCH_TRIL = [(i, j) for i in range(3, 6) for j in range(3, i + 1)]  # entries of the moment block


def full_volume(p: VehicleParams):
    """Displacing volume of the whole vehicle when fully submerged (m^3)."""
    return jnp.sum(p.hull.volume) + jnp.sum(p.ellipsoids.volume) + jnp.sum(p.wings.volume)


def _turning(v0, axis):
    """A body vector v0 turned about ``axis`` by a wing angle is d + e cos + f sin, with
    d = axis (axis . v0), e = v0 - d, f = axis x v0 (Rodrigues): (3 [d, e, f], 3, n)."""
    d = axis * jnp.sum(axis * v0, -1, keepdims=True)
    return jnp.stack([d, v0 - d, jnp.cross(axis, v0)]).transpose(0, 2, 1)


def _on_wing(point0, hinge, axis, part):
    """A point riding on a wing (mid-chord, propeller hub): its position turning about the hinge
    (``_turning`` with the hinge point added to d) and its velocity per unit wing rate, axis x
    lever = arm[0] cos + arm[1] sin (2, 3, n), zero for the fixed part."""
    lever = _turning(point0 - hinge, axis)
    moving = (part < 3).astype(point0.dtype)[:, None]
    arm = jnp.stack([jnp.cross(axis, lever[1].T), jnp.cross(axis, lever[2].T)]) * moving
    return lever.at[0].add(hinge.T), arm.transpose(0, 2, 1)


def _split(a, depth):
    """The leading ``depth`` axes of a as nested tuples of arrays."""
    if depth == 0:
        return a
    return tuple(_split(a[i], depth - 1) for i in range(a.shape[0]))


@pytree
class VehicleConstants:
    part: jax.Array  # (S, 1) int, each strip's wing [W1, W2, W3, fixed]
    center: jax.Array  # (3, 3, S, 1) mid-chords turning with their wings (``_turning``, hinge point added)
    chord_dir: jax.Array  # (3, 3, S, 1) unit chords
    normal: jax.Array  # (3, 3, S, 1) unit normals
    arm: jax.Array  # (2, 3, S, 1) hinge axis x lever = arm[0] cos + arm[1] sin (zero for the fixed wings)
    axis: jax.Array  # (3, S, 1) hinge axes
    pitch: jax.Array  # (3, S, 1) nose-up pitch axes
    span_ax: jax.Array  # (3, S, 1)
    chord: jax.Array  # (S, 1) m
    span: jax.Array  # (S, 1) m
    thick: jax.Array  # (S, 1) m, equivalent thickness (volume / area)
    strip_vol: jax.Array  # (S, 1) m^3
    flood_vol: jax.Array  # (S, 1) m^3, the strips' flooded parts
    m_n: jax.Array  # (S, 1) kg, fully wetted normal added mass (water density 1000)
    i_p: jax.Array  # (S, 1) kg m^2, fully wetted pitch added inertia
    eh: jax.Array  # (S, 1) hinge axis . pitch axis (zero for the fixed wings)
    induced: jax.Array  # (S, S) 1/m, lifting line
    onehot: jax.Array  # (3, S) strip s rides on wing k
    pitch_mass: jax.Array  # (18, S) per unit wetted share and water density 1000: the pitch added inertia's
    # moment-block entries (PITCH_TRIL), its hinge coupling (3 x 3, moment axis by wing) and its hinge diagonal
    ell_c: jax.Array  # (3, E, 1) hull ellipsoid centres
    ell_semi: jax.Array  # (3, E, 1) semi-axes
    ell_vol: jax.Array  # (E, 1)
    ell_am: jax.Array  # (21, E) lower triangle (TRIL) of the ellipsoids' added mass
    ell_am6: jax.Array  # (6 E, 6)
    cell_c: jax.Array  # (3, N, 1) hull box cells
    cell_size: jax.Array  # (3, N, 1)
    cell_vol: jax.Array  # (N, 1)
    hub: jax.Array  # (3, 3, R, 1) propeller hubs turning with their wings
    rotor_axis: jax.Array  # (3, 3, R, 1) thrust axes
    rotor_arm: jax.Array  # (2, 3, R, 1)
    rotor_hinge_axis: jax.Array  # (3, R, 1)
    rotor_part: jax.Array  # (R, 1) int
    rotor_onehot: jax.Array  # (3, R, 1)
    mass_center: jax.Array  # (3, 3, P, 1) the masses riding on the wings, turning with them
    mass_arm: jax.Array  # (2, 3, P, 1)
    mass_part: jax.Array  # (P, 1) int
    mass_onehot: jax.Array  # (3, P, 1) mass p rides on wing k
    mass_r0: jax.Array  # (3, P, 1) their positions at zero wing angles
    mass_axis: jax.Array  # (3, P, 1) the hinge axes they turn about
    point_mass: jax.Array  # (P, 1) kg
    rigid: jax.Array  # (6, 6) rigid-body mass matrix
    full_volume: jax.Array  # m^3, displaced when fully submerged


def vehicle_constants(p: VehicleParams, nb: int = 1) -> VehicleConstants:
    """The constants of the derivative for ``nb`` trailing batch axes (1, or 0: one vehicle
    without a batch axis)."""
    w, el, r = p.wings, p.ellipsoids, p.rotors
    col = lambda a: a.reshape(a.shape + (1,) * nb)  # (..., n) -> (..., n, 1)
    vec = lambda a: col(a.T)  # (n, 3) -> (3, n, 1)
    moving = (w.part < 3).astype(w.chord.dtype)[:, None]
    center, arm = _on_wing(w.center0_b, w.hinge_b, w.hinge_axis_b, w.part)
    hub, r_arm = _on_wing(r.hub0_b, r.hinge_b, r.hinge_axis_b, r.part)
    onehot = (w.part[None, :] == jnp.arange(3, dtype=w.part.dtype)[:, None]).astype(w.chord.dtype)
    eh = jnp.sum(w.hinge_axis_b * w.pitch_axis_b, -1) * moving[:, 0]
    pa = w.pitch_axis_b
    pm_body = jnp.stack([w.added_inertia_pitch * pa[:, i - 3] * pa[:, j - 3] for i, j in PITCH_TRIL])
    pm_coupling = jnp.stack([w.added_inertia_pitch * pa[:, i] * eh * onehot[k] for i in range(3) for k in range(3)])
    pm_hinge = w.added_inertia_pitch * eh * eh * onehot
    mm = p.moving_masses
    m_center, m_arm = _on_wing(mm.position0_b, mm.hinge_b, mm.hinge_axis_b, mm.part)
    m_onehot = (mm.part[None, :] == jnp.arange(3, dtype=mm.part.dtype)[:, None]).astype(mm.mass.dtype)
    r_moving = (r.part < 3).astype(r.diameter.dtype)
    r_onehot = (jnp.minimum(r.part, 2)[None, :] == jnp.arange(3, dtype=r.part.dtype)[:, None]).astype(r.diameter.dtype) * r_moving
    return VehicleConstants(
        part=col(w.part), center=_split(col(center), 2),
        chord_dir=_split(col(_turning(w.chord_axis0_b, w.hinge_axis_b)), 2),
        normal=_split(col(_turning(w.normal_axis0_b, w.hinge_axis_b)), 2),
        arm=_split(col(arm), 2), axis=_split(vec(w.hinge_axis_b), 1), pitch=_split(vec(pa), 1),
        span_ax=_split(vec(w.span_axis_b), 1),
        chord=col(w.chord), span=col(w.span), thick=col(w.thickness_eq), strip_vol=col(w.volume), flood_vol=col(w.flooded_volume),
        m_n=col(w.added_mass_normal), i_p=col(w.added_inertia_pitch), eh=col(eh), induced=w.induced, onehot=onehot,
        pitch_mass=jnp.concatenate([pm_body, pm_coupling, pm_hinge]),
        ell_c=vec(el.center_b), ell_semi=vec(el.semi_axes), ell_vol=col(el.volume),
        ell_am=el.added_mass.reshape(-1, 36)[:, TRIL_FLAT].T, ell_am6=el.added_mass.reshape(-1, 6),
        cell_c=_split(vec(p.hull.center_b), 1), cell_size=_split(vec(p.hull.size), 1), cell_vol=col(p.hull.volume),
        hub=_split(col(hub), 2), rotor_axis=_split(col(_turning(r.axis0_b, r.hinge_axis_b)), 2),
        rotor_arm=_split(col(r_arm), 2), rotor_hinge_axis=_split(vec(r.hinge_axis_b), 1), rotor_part=col(r.part),
        rotor_onehot=_split(col(r_onehot), 1),
        mass_center=_split(col(m_center), 2), mass_arm=_split(col(m_arm), 2), mass_part=col(mm.part),
        mass_onehot=_split(col(m_onehot), 1), mass_r0=_split(vec(mm.position0_b), 1),
        mass_axis=_split(vec(mm.hinge_axis_b), 1), point_mass=col(mm.mass),
        rigid=rigid_body_mass_matrix(p), full_volume=full_volume(p),
    )
