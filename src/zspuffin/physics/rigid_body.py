"""The rigid body: mass matrix, Coriolis and centripetal terms, kinematics (Fossen 2011, eq. 3.x).

    M_RB = [[m I, 0], [0, J]] about the CG,   C_RB(nu) nu = [omega x m v; omega x J omega]
    p_e' = R v,   q' = q (x) [0; omega] / 2
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.rows import cross_rows
from ..core.types import VehicleParams


def rigid_body_mass_matrix(p: VehicleParams):
    z = jnp.zeros((3, 3), p.inertia_b.dtype)
    return jnp.block([[p.mass * jnp.eye(3, dtype=p.inertia_b.dtype), z], [z, p.inertia_b]])


def rigid_body_coriolis(p: VehicleParams, v, om):
    """C_RB(nu) nu (6 rows) for body velocity v and angular velocity om (rows)."""
    I = p.inertia_b
    Iom = tuple(I[i, 0] * om[0] + I[i, 1] * om[1] + I[i, 2] * om[2] for i in range(3))
    return cross_rows(om, tuple(p.mass * c for c in v)) + cross_rows(om, Iom)


def kinematics(R, q, v, om):
    """Position rate R v (inertial, (3, ...)) and quaternion rate (4, ...) (frames.quat_derivative)."""
    qd = 0.5 * jnp.stack([-q[1] * om[0] - q[2] * om[1] - q[3] * om[2],
                          q[0] * om[0] + q[2] * om[2] - q[3] * om[1],
                          q[0] * om[1] - q[1] * om[2] + q[3] * om[0],
                          q[0] * om[2] + q[1] * om[1] - q[2] * om[0]])
    return jnp.stack([R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3)]), qd
