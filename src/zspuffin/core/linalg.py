"""Small symmetric positive definite solves, entry by entry (each entry may be a batch of rows)."""

from __future__ import annotations

import jax.numpy as jnp


def solve_spd_ldl(M, b, rows: bool = False):
    """Solve M x = b for a small SPD M (n, n, ...) and b (n, ...), element by element: LDL^T of
    the lower triangle (M is symmetric, only M[i][j] with i >= j is read), one reciprocal per
    pivot. Trailing axes are a batch; M may also be rows of separate arrays (M[i][j]), and b a
    tuple of rows (with ``rows`` the solution is returned as a list of them)."""
    n = len(M)
    L = [[None] * n for _ in range(n)]
    d_inv = [None] * n
    dd = [None] * n
    for j in range(n):
        dj = M[j][j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * dd[k]
        dd[j] = dj
        d_inv[j] = 1.0 / dj
        for i in range(j + 1, n):
            a = M[i][j]
            for k in range(j):
                a = a - L[i][k] * L[j][k] * dd[k]
            L[i][j] = a * d_inv[j]
    y = [None] * n
    for i in range(n):
        yi = b[i]
        for k in range(i):
            yi = yi - L[i][k] * y[k]
        y[i] = yi
    x = [None] * n
    for i in reversed(range(n)):
        xi = y[i] * d_inv[i]
        for k in range(i + 1, n):
            xi = xi - L[k][i] * x[k]
        x[i] = xi
    return x if rows else jnp.stack(x)


def solve_mass_blocks(A, B, d, t6, t3, rows: bool = False):
    """Solve [[A, B], [B^T, diag(d)]] [x6; x3] = [t6; t3] for the 9x9 mass matrix of the body
    (A, 6x6) and the three wing hinges, whose block is diagonal (d, (3,)): every strip and rotor
    rides on one wing, so no term couples two hinges. The hinge rates are eliminated first
    (Schur complement A - B diag(1/d) B^T, SPD like the whole matrix), then the 6x6 system is
    solved by ``solve_spd_ldl``. Written entry by entry, so that A[i][j], B[i][k], d[k], t6[i],
    t3[k] may also be separate arrays of a batch (``rows``: the solution is then a list of its
    nine entries)."""
    Bd = [[B[i][k] / d[k] for k in range(3)] for i in range(6)]
    # the lower triangle entry by entry (XLA would recompute a whole (6, 6) result in each of
    # the factorisation's users of one entry)
    schur = [[A[i][j] - (Bd[i][0] * B[j][0] + Bd[i][1] * B[j][1] + Bd[i][2] * B[j][2]) if j <= i else None
              for j in range(6)] for i in range(6)]
    rhs = [t6[i] - (Bd[i][0] * t3[0] + Bd[i][1] * t3[1] + Bd[i][2] * t3[2]) for i in range(6)]
    x6 = solve_spd_ldl(schur, rhs, rows=True)
    x3 = [(t3[k] - sum(B[i][k] * x6[i] for i in range(6))) / d[k] for k in range(3)]
    return x6 + x3 if rows else jnp.stack(x6 + x3)
