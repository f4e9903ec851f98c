"""The wing servos: with ``servos.model = "dynamic"`` the wing angles are degrees of freedom
driven by the servos' torque (``components.servo``) and loaded by the hinge moments; with
``"ideal"`` they follow their commands exactly (no hinge degrees of freedom)."""

from __future__ import annotations

import jax

from ..components.servo import servo_torque


def servo_hinge_torque(p, angle, rate, command):
    """The servos' torque on the three hinges (3 rows) and their rotor inertias (3 rows)."""
    col = lambda a: a.reshape(a.shape + (1,) * (angle.ndim - 1))
    servos = jax.tree.map(col, p.servos)
    torque = servo_torque(servos, angle, rate, command)
    return [torque[j] for j in range(3)], [servos.inertia[j] for j in range(3)]
