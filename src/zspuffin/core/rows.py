"""Vector algebra on *rows*: a vector is a tuple of its components, each an array of any shape
(the batch, or elements x batch). The physics is written on rows so that every operation is one
vectorized loop over the batch (docs/speed.md); one vehicle is a batch of one."""

from __future__ import annotations

import jax.numpy as jnp


def dot_rows(a, b):
    """a . b of vectors given as their three components (rows)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross_rows(a, b):
    """Cross product of vectors given as sequences of their three components (rows)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def rotation_rows(q):
    """Rotation matrix entries R[i][j] (body -> inertial) of quaternions (4, ...), as frames.R_from_quat."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def body_rows(R, v_e):
    """R^T v_e for a constant inertial vector (3,): its components in body axes, as rows."""
    return tuple(R[0][j] * v_e[0] + R[1][j] * v_e[1] + R[2][j] * v_e[2] for j in range(3))


def sum_ordered(terms):
    """terms[0] + terms[1] + ... in this order (a fixed round-off)."""
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


REDUCE_ROWS = 32  # XLA:CPU rewrites a reduction of more elements into a slow windowed one


def lead_sum(x):
    """Sum over the leading axis, in pieces of at most REDUCE_ROWS rows (one reduction each:
    XLA:CPU turns a longer one into a reduce-window, which also keeps the loop off the
    single-function path, docs/speed.md)."""
    n = x.shape[0]
    return sum_ordered([jnp.sum(x[i:i + REDUCE_ROWS], 0) for i in range(0, max(n, 1), REDUCE_ROWS)])


def matrows(a, rows):
    """A constant matrix a (m, K) times a vector given as K rows (...): (m, ...), as a broadcast
    sum (no array of the rows is built)."""
    ex = (1,) * jnp.ndim(rows[0])
    return sum_ordered([a[:, j].reshape((-1,) + ex) * rows[j] for j in range(len(rows))])


def pick(part, values, fixed):
    """values[part] per element (part (n, 1): 0-2 pick rows of ``values`` (3, B), 3 gets ``fixed``),
    as a select chain (no gather)."""
    return jnp.where(part == 0, values[0], jnp.where(part == 1, values[1], jnp.where(part == 2, values[2], fixed)))


def symmetric_rows(lower):
    """A symmetric 6x6 matrix of rows M[i][j] from its lower triangle, a dict {(i, j): row} with i >= j."""
    return [[lower[(i, j) if i >= j else (j, i)] for j in range(6)] for i in range(6)]


TRIL = [(i, j) for i in range(6) for j in range(i + 1)]  # the 6x6 lower triangle, row by row


def project(rows, v, matmul: bool = False):
    """Per element, its vector (rows (n, B)) dotted with the batch's vector v (rows (B,)): (n, B).
    ``matmul``: the elements' vectors are shared by the batch ((n, 1)): one matrix product."""
    if matmul:
        return jnp.stack([r[:, 0] for r in rows], -1) @ jnp.stack(v)
    return dot_rows(rows, v) if len(rows) == 3 else sum_ordered([rows[j] * v[j] for j in range(len(rows))])


def contract(rows, x, matmul: bool = False):
    """sum over the elements of rows[i] * x ((n, B) each): one row (B,) per row i. ``matmul``: the
    rows are shared by the batch ((n, 1)): one matrix product."""
    if matmul:
        m = jnp.stack([r[:, 0] for r in rows]) @ x
        return [m[i] for i in range(len(rows))]
    return [lead_sum(r * x) for r in rows]
