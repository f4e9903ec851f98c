"""360-degree airfoil polar tables (shipped as package data) interpolated in JAX.

Tables are generated offline by ``tools/generate_polars.py`` (NeuralFoil through AeroSandbox's
360-degree blend) on a uniform angle-of-attack grid from -180 to 180 deg and a few Reynolds
numbers. Lookup is bilinear in (alpha, log10 Re); alpha wraps around, Re is clamped to the
table's range.
"""

from __future__ import annotations

import math
from importlib import resources

import jax.numpy as jnp
import numpy as np

from ..core.types import Polar

__all__ = ["Polar", "load_polar", "polar_coefficients", "thin_airfoil_polar"]


def load_polar(name: str = "naca0015") -> Polar:
    path = resources.files("zspuffin") / "vehicles" / "polars" / f"{name}.csv"
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    if lines[0].split(",") != ["alpha_deg", "reynolds", "cl", "cd", "cm"]:
        raise ValueError(f"{path}: expected the header alpha_deg,reynolds,cl,cd,cm")
    data = np.loadtxt(lines[1:], delimiter=",")
    alpha, re = data[:, 0], data[:, 1]
    res = np.unique(re)
    alphas = np.unique(alpha)
    m, n = len(res), len(alphas)
    if data.shape[0] != m * n or not np.allclose(np.diff(alphas), alphas[1] - alphas[0]):
        raise ValueError(f"{path}: expected a full uniform (alpha x Re) grid")
    order = np.lexsort((alpha, re))
    table = data[order].reshape(m, n, 5)
    if not (np.isclose(alphas[0], -180.0) and np.isclose(alphas[-1], 180.0)):
        raise ValueError(f"{path}: alpha must run from -180 to 180 deg")
    f = lambda x: jnp.asarray(x, jnp.float64)
    return Polar(f(np.radians(alphas[0])), f(np.radians(alphas[1] - alphas[0])), f(np.log10(res)),
                 tuple(f(table[:, :, c].reshape(m * n)) for c in (2, 3, 4)))


def thin_airfoil_polar(n: int = 721) -> Polar:
    """Potential-flow flat plate: C_L = pi sin(2 alpha), C_D = 0, C_M = 0 (one Reynolds number).

    Thin-airfoil theory's lift slope 2 pi, extended periodically; used to compare the strip
    model with Theodorsen's and Garrick's closed forms, which assume it.
    """
    a = np.linspace(-np.pi, np.pi, n)
    cl = np.pi * np.sin(2 * a)
    f = lambda x: jnp.asarray(x, jnp.float64)
    columns = (cl, np.zeros(n), np.zeros(n))
    return Polar(f(a[0]), f(a[1] - a[0]), f([3.0, 8.0]), tuple(f(np.concatenate([c, c])) for c in columns))


# ln m = 2 atanh(s), s = (m - 1) / (m + 1), |s| <= 0.172 for m in [sqrt(1/2), sqrt(2)): the series
# 2 s sum s^(2j) / (2j + 1) through j = 10 (the first term left out is below 2^-55 of the sum)
LOG_SERIES = tuple(1.0 / (2 * j + 1) for j in range(11))


def log10(x):
    """log10 of positive, finite, normal (not subnormal) x in vector arithmetic (equal to jnp.log10
    to round-off).

    XLA:CPU calls the C library's scalar log per element; this (exponent and mantissa split,
    one division, a short series) is several times cheaper for the strips' Reynolds numbers.
    """
    m, e = jnp.frexp(x)
    low = m < math.sqrt(0.5)
    m = jnp.where(low, 2.0 * m, m)
    e = (e - low.astype(e.dtype)).astype(x.dtype)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    acc = LOG_SERIES[-1]
    for c in LOG_SERIES[-2::-1]:
        acc = c + s2 * acc
    return (e * math.log(2.0) + 2.0 * s * acc) * (1.0 / math.log(10.0))


def polar_coefficients(p: Polar, alpha, reynolds):
    """(C_L, C_D, C_M) at angles of attack alpha (rad, any value) and Reynolds numbers.

    Four gathers of single numbers (the neighbouring grid points) from each coefficient's table,
    which LLVM vectorizes; the Reynolds-number cell is found by counting grid points below, not
    by a search loop.
    """
    m = p.log10_re.shape[0]
    n = p.table[0].shape[0] // m
    a = alpha - p.alpha_start
    a = a - (2 * jnp.pi) * jnp.floor(a / (2 * jnp.pi))  # jnp.mod, without the C library's scalar fmod
    x = a / p.alpha_step
    i = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, n - 2)
    t = x - i.astype(x.dtype)
    lr = jnp.clip(log10(jnp.maximum(reynolds, 1.0)), p.log10_re[0], p.log10_re[-1])
    j = jnp.sum(lr[..., None] >= p.log10_re[1:-1], -1).astype(jnp.int32) if m > 2 else jnp.zeros_like(i)
    lo, hi = p.log10_re[j], p.log10_re[j + 1]
    s = (lr - lo) / (hi - lo)
    base = j * n + i
    w = ((1 - s) * (1 - t), (1 - s) * t, s * (1 - t), s * t)
    idx = (base, base + 1, base + n, base + n + 1)
    return tuple(w[0] * c[idx[0]] + w[1] * c[idx[1]] + w[2] * c[idx[2]] + w[3] * c[idx[3]] for c in p.table)
