"""Strip and rotor geometry at the wing angles W1, W2, W3 (rows, body axes).

Every strip, rotor and moving mass rides on one wing (part 0-2) or on the fixed tail (part 3, angle 0) and
turns with it about its hinge axis: a constant vector v0 becomes d + e cos(angle) + f sin(angle)
(``constants._turning``). With ideal servos the angles are the commands, so the geometry is
built once per control step (``hold``); with dynamic servos they are states, and it is built in
every derivative.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.rows import pick
from ..core.types import pytree
from .constants import VehicleConstants


@pytree
class Geometry:
    center: tuple  # 3 rows (S, B): strip mid-chords relative to the CG, m
    chord_dir: tuple  # 3 rows (S, B): unit chords (towards the leading edge)
    normal: tuple  # 3 rows (S, B): unit strip normals
    arm: tuple  # 3 rows (S, B): velocity of the mid-chord per unit wing rate (hinge axis x lever), m/rad
    hub: tuple  # 3 rows (R, B): propeller hubs, m
    rotor_axis: tuple  # 3 rows (R, B): unit thrust directions
    rotor_arm: tuple  # 3 rows (R, B): hub velocity per unit wing rate, m/rad
    mass_center: tuple  # 3 rows (P, B): the masses riding on the wings (``moving_masses``), m
    mass_arm: tuple  # 3 rows (P, B): their velocity per unit wing rate, m/rad


def _turned(t, c, s):
    return tuple(t[0][i] + t[1][i] * c + t[2][i] * s for i in range(3))


def geometry(k: VehicleConstants, wing_angle) -> Geometry:
    """Geometry at the wing angles (3, B) rad."""
    c3, s3 = jnp.cos(wing_angle), jnp.sin(wing_angle)
    cs, ss = pick(k.part, c3, 1.0), pick(k.part, s3, 0.0)
    cr, sr = pick(k.rotor_part, c3, 1.0), pick(k.rotor_part, s3, 0.0)
    cm, sm = pick(k.mass_part, c3, 1.0), pick(k.mass_part, s3, 0.0)
    return Geometry(
        center=_turned(k.center, cs, ss), chord_dir=_turned(k.chord_dir, cs, ss), normal=_turned(k.normal, cs, ss),
        arm=tuple(k.arm[0][i] * cs + k.arm[1][i] * ss for i in range(3)),
        hub=_turned(k.hub, cr, sr), rotor_axis=_turned(k.rotor_axis, cr, sr),
        rotor_arm=tuple(k.rotor_arm[0][i] * cr + k.rotor_arm[1][i] * sr for i in range(3)),
        mass_center=_turned(k.mass_center, cm, sm),
        mass_arm=tuple(k.mass_arm[0][i] * cm + k.mass_arm[1][i] * sm for i in range(3)))


def shared_by_batch(g: Geometry, batch_row) -> bool:
    """Whether one geometry (batch axis 1) serves a batch of several vehicles (``batch_row`` (B,)):
    the products over the strips are then matrix products. Only then: for a geometry per vehicle
    (dynamic servos) the dots of a few constant matrices cost more than they save (session 11:
    the full model's batch -12 to -16 % with them)."""
    c = g.center[0]
    return c.ndim == 2 and c.shape[1] == 1 and jnp.ndim(batch_row) >= 1 and jnp.shape(batch_row)[-1] > 1


def strip_wing_rate(k: VehicleConstants, wing_rate):
    """Each strip's wing rate (S, B) from the three wing rates (3, B); zero for the fixed part."""
    return pick(k.part, wing_rate, 0.0)


def rotor_wing_rate(k: VehicleConstants, wing_rate):
    return pick(k.rotor_part, wing_rate, 0.0)


def mass_wing_rate(k: VehicleConstants, wing_rate):
    return pick(k.mass_part, wing_rate, 0.0)


def broadcast_geometry(g: Geometry, batch_shape) -> Geometry:
    """The geometry with its batch axis broadcast to ``batch_shape`` (for recording or vmapping)."""
    return jax.tree.map(lambda a: jnp.broadcast_to(a, a.shape[:1] + tuple(batch_shape)), g)
