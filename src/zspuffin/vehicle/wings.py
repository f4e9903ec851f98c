"""The wings: spanwise strips from the vehicle file's panels (chords, axes, hinges, added mass per
strip), and the lifting line's influence matrix between them.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.parameter_files import _Section
from ..core.types import WingStrips

WING_PARTS = {"W1": 0, "W2": 1, "W3": 2, "fixed": 3}
NACA4_AREA_FACTOR = 0.6851  # section area of a NACA 4-digit profile = 0.6851 * t * c
MAX_STRIPS = 500  # per wing: the lifting line's matrix grows with the square of all strips


# --------------------------------------------------------------------------- wings
def wing_strips(sec: _Section, cg, wing_3d, cd_normal, cf, rho_ref=1000.0):
    out = {k: [] for k in WingStrips.__dataclass_fields__}
    hinges = {}
    for key, w in sec.subsections():
        part_name = w.string("part", tuple(WING_PARTS))
        part = WING_PARTS[part_name]
        y0 = float(w.param("y_root", "m"))
        y1 = float(w.param("y_tip", "m"))
        chord = float(w.param("chord", "m", minimum=0.0, exclusive_min=True))
        tc = float(w.param("thickness_ratio", "-", minimum=0.0, exclusive_min=True, maximum=0.5))
        hinge = w.param("hinge_point", "m", (3,))
        axis = w.param("hinge_axis", "-", (3,))
        xh = float(w.param("hinge_chord_fraction", "-", minimum=0.0, maximum=1.0))
        n = w.param("strips", "-", integer=True, minimum=1, maximum=MAX_STRIPS)
        flooded = float(w.param("flooded_fraction", "-", minimum=0.0, maximum=1.0))
        w.done()
        if abs(y1 - y0) <= 0:
            w.fail(f"{w.path}.y_tip", "zero span")
        norm = np.linalg.norm(axis)
        if norm == 0:
            w.fail(f"{w.path}.hinge_axis", "zero vector")
        axis = axis / norm
        if abs(abs(axis[1]) - 1.0) > 1e-9:  # the strips' pitch and span axes are +-y (planar wings)
            w.fail(f"{w.path}.hinge_axis", "must run spanwise, along +-y (the strip model assumes planar wings)")
        hinges.setdefault(part_name, (hinge - cg, axis))
        edges = np.linspace(y0, y1, n + 1)
        width = abs(y1 - y0) / n
        # chord line at zero angle: leading edge towards +x; mid-chord behind the hinge
        x_mid = hinge[0] + (xh - 0.5) * chord
        section_area = NACA4_AREA_FACTOR * tc * chord * chord
        for i in range(n):
            yc = 0.5 * (edges[i] + edges[i + 1])
            out["part"].append(part)
            out["hinge_b"].append(hinge - cg)
            out["hinge_axis_b"].append(axis)
            out["center0_b"].append(np.array([x_mid, yc, hinge[2]]) - cg)
            out["chord_axis0_b"].append(np.array([1.0, 0.0, 0.0]))
            out["normal_axis0_b"].append(np.array([0.0, 0.0, 1.0]))
            out["span_axis_b"].append(np.array([0.0, 1.0, 0.0]))
            out["chord"].append(chord)
            out["span"].append(width)
            vol = section_area * width * (1.0 - flooded)
            out["thickness_eq"].append(section_area / chord)
            out["volume"].append(vol)
            out["flooded_volume"].append(section_area * width * flooded)
            # 2D flat plate: m' = rho pi c^2 / 4 at mid-chord; I' = rho pi (c/2)^4 / 8 about it
            out["added_mass_normal"].append(wing_3d * rho_ref * math.pi * chord**2 / 4 * width)
            out["added_inertia_pitch"].append(wing_3d * rho_ref * math.pi * (chord / 2) ** 4 / 8 * width)
            out["cd_normal"].append(float(cd_normal))
            out["cf_chord"].append(float(cf))
            out["pitch_axis_b"].append(np.cross([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
            out["te_arm"].append((1.0 - xh) * chord)
            out["induced"].append(None)  # filled below, once all strips are known
    sec.done()
    vec = {"hinge_b", "hinge_axis_b", "center0_b", "chord_axis0_b", "normal_axis0_b", "span_axis_b", "pitch_axis_b"}
    out.pop("induced")
    arrays = element_arrays(out, vec)
    arrays["induced"] = np.zeros((len(arrays["chord"]),) * 2)
    return arrays, hinges


def strip_ends(strips: dict):
    """(quarter-chord points, edges a = qc - span/2 along the pitch axis, edges b) of the strips."""
    qc = strips["center0_b"] + 0.25 * strips["chord"][:, None] * strips["chord_axis0_b"]
    half = 0.5 * strips["span"][:, None] * strips["pitch_axis_b"]
    return qc, qc - half, qc + half


def free_root_edges(strips: dict, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Per strip, whether its edge a (quarter chord - span/2 along the pitch axis) or b is a
    wing root at the fuselage's side: an edge at a spanwise station (y, z) no other strip's edge
    shares (so not a joint with the next wing, whatever the chords), nearer the plane of
    symmetry than the strip's other edge and off it (a wing that crosses the plane has no root
    there)."""
    _, a, b = strip_ends(strips)
    ends = np.concatenate([a, b])[:, 1:]
    shared = lambda e: np.sum(np.all(np.abs(ends[:, None, :] - e[None, :, 1:]) < tol, -1), 0) > 1
    inner_a = (np.abs(a[:, 1]) < np.abs(b[:, 1])) & (np.abs(a[:, 1]) > tol)
    inner_b = (np.abs(b[:, 1]) < np.abs(a[:, 1])) & (np.abs(b[:, 1]) > tol)
    return inner_a & ~shared(a), inner_b & ~shared(b)


def lifting_line_matrix(strips: dict, core: float, wake_length: float = 100.0, carry_through: bool = False) -> np.ndarray:
    """Velocity along each strip's normal induced by unit circulation on every strip (1/m).

    Each strip carries a horseshoe vortex (Prandtl's lifting line, discretised): a bound segment
    along its quarter chord, in the direction of its nose-up pitch axis (the circulation that
    lifts along +normal), and two trailing legs that run downstream (along -chord) from its
    edges. Evaluated at the quarter-chord points of all strips, zero wing angles: on a straight
    wing the bound segments of the same line add nothing, and a strip behind (the tail) also
    feels the main wing's bound vortex. Biot-Savart with a cut-off core of radius ``core``.

    ``carry_through`` (downwash model "lifting-line-carry-through"): the fuselage carries the
    lift across, so a strip whose edge is a wing root at the fuselage's side (``free_root_edges``)
    continues its bound vortex from that edge to the plane of symmetry (y = 0) and sheds its
    trailing leg there, not at the fuselage's side; with a symmetric load the two roots' legs
    cancel. Without it (the default) each root sheds its whole circulation at the fuselage side.
    """
    c = strips["chord"]
    qc, a, b = strip_ends(strips)
    if carry_through:
        root_a, root_b = free_root_edges(strips)
        a = np.where(root_a[:, None], a * np.array([1.0, 0.0, 1.0]), a)  # the edge moved to y = 0
        b = np.where(root_b[:, None], b * np.array([1.0, 0.0, 1.0]), b)
    far = wake_length * max(float(np.max(np.abs(qc[:, 1]))), float(np.max(c)))
    a_far = a - far * strips["chord_axis0_b"]
    b_far = b - far * strips["chord_axis0_b"]
    x = qc[:, None, :]  # evaluation points i, segments j

    def segment(p1, p2):
        r0 = (p2 - p1)[None]
        r1, r2 = x - p1[None], x - p2[None]
        cr = np.cross(r1, r2)
        den = np.sum(cr * cr, -1) + (core * np.linalg.norm(r0, axis=-1)) ** 2
        proj = np.sum(r0 * (r1 / np.linalg.norm(r1, axis=-1, keepdims=True)
                            - r2 / np.linalg.norm(r2, axis=-1, keepdims=True)), -1)
        return cr * (proj / (4 * np.pi * den))[..., None]

    v = segment(a_far, a) + segment(a, b) + segment(b, b_far)
    return np.sum(v * strips["normal_axis0_b"][:, None, :], -1)


def element_arrays(out: dict, vector_keys: set):
    """Lists of per-element values -> arrays; a vehicle without such elements gets empty arrays
    of the right shape ((0, 3) for the vector fields, int for the part index)."""
    return {k: (np.asarray(v) if v else np.zeros((0, 3) if k in vector_keys else (0,), int if k == "part" else float))
            for k, v in out.items()}



