"""The hull: volume elements (box cells and ellipsoids) from the vehicle file's primitives, the
ellipsoids' added mass (Lamb's coefficients for spheroids, moved to the CG), and the wetted-share
laws of boxes, spheres and ellipsoid caps under a free surface that ``physics.immersion`` uses.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import elliprd

from ..core.parameter_files import _Section

CELL_MODELS = ("box-exact", "linear")


# --------------------------------------------------------------------------- hull cells
def inside_primitive(prim, p):
    q = (np.asarray(p) - prim["center"])
    if prim["shape"] == "ellipsoid":
        return float(np.sum((q / prim["semi_axes"]) ** 2)) <= 1.0
    return bool(np.all(np.abs(q) <= prim["size"] / 2))


def hull_elements(sec: _Section, cg):
    """Box primitives -> box cells; ellipsoids -> analytic elements with their added mass.

    Returns (cells, ellipsoids, primitives, cell_model)."""
    cell = sec.param("cell_size", "m", (3,), minimum=0.0, exclusive_min=True)
    cell_model = sec.string("cell_model", CELL_MODELS) if "cell_model" in sec.table else "box-exact"
    prims = []
    for key, p in sec.subsections():
        shape = p.string("shape", ("ellipsoid", "box"))
        center = p.param("center", "m", (3,))
        if shape == "ellipsoid":
            axes = p.param("semi_axes", "m", (3,), minimum=0.0, exclusive_min=True)
            prims.append(dict(name=key, shape=shape, center=center, semi_axes=axes, half=axes))
        else:
            size = p.param("size", "m", (3,), minimum=0.0, exclusive_min=True)
            prims.append(dict(name=key, shape=shape, center=center, size=size, half=size / 2))
        p.done()
    if not prims:
        sec.fail(sec.path, "no hull primitives")
    # overlapping primitives would count their common volume twice
    for prim in prims:
        half = prim["half"]
        g = [np.linspace(-0.95, 0.95, 9) * half[i] for i in range(3)]
        pts = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3) + prim["center"]
        pts = [q for q in pts if inside_primitive(prim, q)]
        for other in prims:
            if other is not prim and any(inside_primitive(other, q) for q in pts):
                sec.fail(f"{sec.path}.{prim['name']}", f"overlaps hull primitive '{other['name']}' (volume would count twice)")
    centers, sizes, volumes = [], [], []
    ell = {k: [] for k in ("center_b", "semi_axes", "volume", "added_mass")}
    for prim in prims:
        if prim["shape"] == "ellipsoid":
            ell["center_b"].append(prim["center"] - cg)
            ell["semi_axes"].append(prim["semi_axes"])
            ell["volume"].append(4.0 / 3.0 * math.pi * float(np.prod(prim["semi_axes"])))
            ell["added_mass"].append(translate_added_mass(hull_ellipsoid_added_mass(sec, prim), prim["center"] - cg))
            continue
        half = prim["half"]
        n = np.maximum(1, np.round(2 * half / cell).astype(int))
        d = 2 * half / n
        grids = [(-half[i] + d[i] * (np.arange(n[i]) + 0.5)) for i in range(3)]
        pts = np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, 3) + prim["center"]
        centers.append(pts - cg)
        sizes.append(np.tile(d, (len(pts), 1)))
        volumes.append(np.full(len(pts), float(np.prod(d))))
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)
    cells = dict(center_b=cat(centers, (0, 3)), size=cat(sizes, (0, 3)), volume=cat(volumes, (0,)))
    ellipsoids = {k: (np.asarray(v) if v else np.zeros({"center_b": (0, 3), "semi_axes": (0, 3), "volume": (0,),
                                                      "added_mass": (0, 6, 6)}[k])) for k, v in ell.items()}
    return cells, ellipsoids, prims, cell_model


# --------------------------------------------------------------------------- added mass
def spheroid_k_factors(a: float, b: float):
    """Lamb's inertia coefficients of a prolate spheroid (semi-axes a >= b).

    Returns (k1, k2, k_prime): axial, transverse and rotational (Fossen 2011, 8.4.2;
    Lamb 1932, art. 373). A sphere gives (0.5, 0.5, 0).
    """
    if a < b:
        raise ValueError("prolate spheroid needs a >= b")
    e = math.sqrt(1.0 - (b / a) ** 2)
    if e < 1e-4:
        return 0.5, 0.5, 0.0
    L = math.log((1 + e) / (1 - e))
    alpha0 = 2 * (1 - e * e) / e**3 * (0.5 * L - e)
    beta0 = 1 / e**2 - (1 - e * e) / (2 * e**3) * L
    k1 = alpha0 / (2 - alpha0)
    k2 = beta0 / (2 - beta0)
    kp = e**4 * (beta0 - alpha0) / ((2 - e * e) * (2 * e * e - (2 - e * e) * (beta0 - alpha0)))
    return k1, k2, kp


def ellipsoid_coefficients(a: float, b: float, c: float):
    """Lamb's integrals (alpha0, beta0, gamma0) of an ellipsoid with semi-axes a, b, c (Lamb 1932,
    art. 114 and 373): alpha0 = a b c int_0^inf dl / ((a^2 + l) D), D^2 = (a^2 + l)(b^2 + l)(c^2 + l),
    that is (2/3) a b c R_D(b^2, c^2, a^2) with Carlson's symmetric integral R_D (SciPy). They add up
    to 2; a sphere has 2/3 each."""
    abc = a * b * c
    return (2.0 / 3.0 * abc * float(elliprd(b * b, c * c, a * a)), 2.0 / 3.0 * abc * float(elliprd(c * c, a * a, b * b)),
            2.0 / 3.0 * abc * float(elliprd(a * a, b * b, c * c)))


def ellipsoid_added_mass(a: float, b: float, c: float, rho=1000.0):
    """6x6 added mass (positive, Fossen's -X_udot etc.) of a solid ellipsoid with semi-axes a, b, c
    along x, y, z, about its centre, in an unbounded fluid (Lamb 1932, art. 373):

        m_x = alpha0 / (2 - alpha0) rho V   (and cyclically)
        I_x = rho V / 5 (b^2 - c^2)^2 (gamma0 - beta0) / (2 (b^2 - c^2) + (b^2 + c^2)(beta0 - gamma0))

    (zero for rotation about an axis of symmetry). A prolate spheroid gives ``spheroid_k_factors``."""
    al, be, ga = ellipsoid_coefficients(a, b, c)
    m = rho * 4.0 / 3.0 * math.pi * a * b * c
    coef = (al, be, ga)
    axes = (a * a, b * b, c * c)

    def rot(i):
        j, k = (i + 1) % 3, (i + 2) % 3  # about axis i: the other two, in cyclic order
        d = axes[j] - axes[k]
        if abs(d) <= 1e-12 * max(axes):
            return 0.0
        return m / 5.0 * d * d * (coef[k] - coef[j]) / (2.0 * d + (axes[j] + axes[k]) * (coef[j] - coef[k]))

    return np.diag([al / (2 - al) * m, be / (2 - be) * m, ga / (2 - ga) * m, rot(0), rot(1), rot(2)])


def hull_ellipsoid_added_mass(sec: _Section, prim, rho=1000.0):
    """6x6 added mass of a hull ellipsoid about its centre (``ellipsoid_added_mass`` of its own
    semi-axes: the real cross-section, not an equivalent spheroid)."""
    a, b, c = prim["semi_axes"]
    if min(a, b, c) < 1e-3 * max(a, b, c):
        sec.fail(f"hull.{prim['name']}.semi_axes", "a semi-axis under 1/1000 of the longest (not a hull)")
    return ellipsoid_added_mass(a, b, c, rho)


def skew(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def translate_added_mass(M, r):
    """Move a 6x6 generalized mass from a point r (relative to the CG) to the CG: H^T M H."""
    H = np.eye(6)
    H[:3, 3:] = -skew(r)
    return H.T @ M @ H
