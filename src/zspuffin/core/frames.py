"""Reference frames and attitude.

Inertial frame E: origin on the mean water surface, x_e along the initial heading,
z_e up (right-handed, so y_e points to the left of the nose). Body frame B: origin at
the centre of gravity, x_b to the nose, z_b up in level attitude, y_b to the left.

The paper reports attitude as ZXY Euler angles, R_b_to_e = Rz(psi) Rx(phi) Ry(theta).
Because z is up and y is left, a positive pitch theta (about +y_b) turns the nose
*down*. The integrated attitude is a unit quaternion q = [w, x, y, z] (scalar first)
mapping body vectors into the inertial frame; Euler angles are only reported.

All functions are pure, take and return ``jax.Array`` and are jit/vmap friendly.
Products are written as explicit sums so that a vmapped batch vectorizes without
batched small matrix multiplications.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def cross(a, b):
    """Cross product of two (..., 3) arrays, written out componentwise."""
    return jnp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def skew(v):
    """The cross-product matrix [v]x of one vector (3,), so that skew(a) @ b = cross(a, b)."""
    z = jnp.zeros_like(v[0])
    return jnp.stack([jnp.stack([z, -v[2], v[1]]), jnp.stack([v[2], z, -v[0]]), jnp.stack([-v[1], v[0], z])])


def matvec(m, v):
    """m @ v for a (..., 3, 3) matrix and a (..., 3) vector, as an elementwise sum."""
    return jnp.sum(m * v[..., None, :], axis=-1)


def matTvec(m, v):
    """m.T @ v for a (..., 3, 3) matrix and a (..., 3) vector."""
    return jnp.sum(m * v[..., :, None], axis=-2)


# --------------------------------------------------------------------------- ZXY Euler
def R_zxy(phi, theta, psi):
    """Body-to-inertial rotation R_B^E exactly as printed in the paper (ZXY order)."""
    cph, sph = jnp.cos(phi), jnp.sin(phi)
    cth, sth = jnp.cos(theta), jnp.sin(theta)
    cps, sps = jnp.cos(psi), jnp.sin(psi)
    return jnp.array(
        [
            [cth * cps - sph * sth * sps, -cph * sps, sth * cps + sph * cth * sps],
            [cth * sps + sph * sth * cps, cph * cps, sth * sps - sph * cth * cps],
            [-cph * sth, sph, cph * cth],
        ]
    )


def W_zxy(phi, theta):
    """Paper's W: [phi_dot, theta_dot, psi_dot] = W @ [p, q, r] (singular at phi = +-90 deg)."""
    cph, tph = jnp.cos(phi), jnp.tan(phi)
    cth, sth = jnp.cos(theta), jnp.sin(theta)
    zero, one = jnp.zeros_like(phi), jnp.ones_like(phi)
    return jnp.array(
        [
            [cth, zero, sth],
            [sth * tph, one, -cth * tph],
            [-sth / cph, zero, cth / cph],
        ]
    )


def euler_from_R(R):
    """ZXY angles (phi, theta, psi) of a body-to-inertial rotation matrix (..., 3, 3)."""
    phi = jnp.arcsin(jnp.clip(R[..., 2, 1], -1.0, 1.0))
    theta = jnp.arctan2(-R[..., 2, 0], R[..., 2, 2])
    psi = jnp.arctan2(-R[..., 0, 1], R[..., 1, 1])
    return jnp.stack([phi, theta, psi], axis=-1)


# --------------------------------------------------------------------------- quaternions
def quat_mul(a, b):
    """Hamilton product a * b of scalar-first quaternions (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_normalize(q):
    return q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))


def R_from_quat(q):
    """Body-to-inertial rotation matrix of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_R(R):
    """Unit quaternion (w >= 0) of a rotation matrix; branch-free choice of the largest pivot."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
            jnp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
            jnp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1]], -1),
            jnp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )
    pivots = jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = jnp.argmax(pivots, axis=-1)
    q = jnp.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def quat_from_euler(phi, theta, psi):
    """Quaternion of R_zxy(phi, theta, psi) = qz(psi) * qx(phi) * qy(theta)."""
    z = jnp.zeros(jnp.shape(phi), jnp.result_type(phi, theta, psi, 0.0))  # the angles' float type (float32 stays)
    qz = jnp.stack([jnp.cos(psi / 2), z, z, jnp.sin(psi / 2)], -1)
    qx = jnp.stack([jnp.cos(phi / 2), jnp.sin(phi / 2), z, z], -1)
    qy = jnp.stack([jnp.cos(theta / 2), z, jnp.sin(theta / 2), z], -1)
    return quat_mul(quat_mul(qz, qx), qy)


def euler_from_quat(q):
    """ZXY Euler angles [phi, theta, psi] (rad) of a unit quaternion."""
    return euler_from_R(R_from_quat(q))


def quat_derivative(q, omega_b):
    """q_dot = 1/2 q * [0, omega_b] (omega_b: body angular rate)."""
    zero = jnp.zeros_like(omega_b[..., :1])
    return 0.5 * quat_mul(q, jnp.concatenate([zero, omega_b], axis=-1))


def rotate_about_axis(v, axis, angle):
    """Rodrigues rotation of vectors v (..., 3) about unit axes (..., 3) by angle (...)."""
    return rotate_cos_sin(v, axis, jnp.cos(angle)[..., None], jnp.sin(angle)[..., None])


def rotate_cos_sin(v, axis, c, s):
    """``rotate_about_axis`` with the angle's cosine and sine given, (..., 1) each."""
    d = jnp.sum(axis * v, axis=-1, keepdims=True)
    return v * c + cross(axis, v) * s + axis * d * (1 - c)


# --------------------------------------------------------------------------- host-side analysis
@jax.jit
def _attitude(q):
    R = R_from_quat(q)
    return euler_from_R(R), R


def attitude_of(quats):
    """ZXY Euler angles (rad, (..., 3)) and rotation matrices ((..., 3, 3)) of quaternions
    (..., 4), as NumPy arrays: for analysing whole trajectories on the host, one compiled
    function per array shape (eager JAX would compile each of its operations)."""
    euler, R = _attitude(jnp.asarray(quats))
    return np.asarray(euler), np.asarray(R)
