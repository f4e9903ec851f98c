"""Vehicle files: loading, validation and conversion into the typed parameter pytree.

A vehicle file is TOML. Every parameter is an inline table ``{value, unit, source[, note]}``
with ``source`` one of ``paper``, ``datasheet``, ``estimate`` or ``calibrated`` (fitted to a
measurement by ``zspuffin calibrate``; the note says to what). Loading checks every key,
type, unit and physical constraint and raises :class:`VehicleFileError` naming the file, the
field and the reason; nothing inside JAX ever sees a broken file.

Geometry is given in the file's datum frame (x forward, y left, z up) and moved to the body
frame (origin at the CG computed from the mass breakdown).
"""

from __future__ import annotations

import copy
import math
import warnings
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import config

from .components.polar import load_polar, thin_airfoil_polar
from .components.wing import WING_MODELS
from .types import (Battery, BodyAero, Ellipsoids, HullCells, HydroDamping, Rotors, Servos, VehicleParams, WingAero,
                    WingStrips)

SOURCES = ("paper", "datasheet", "estimate", "calibrated")
CELL_MODELS = ("box-exact", "linear")
WING_PARTS = {"W1": 0, "W2": 1, "W3": 2, "fixed": 3}
VECTORED_THROTTLE_DEFAULT = 0.5  # -, pilot throttle of the timed vectored run when a file has none
NACA4_AREA_FACTOR = 0.6851  # section area of a NACA 4-digit profile = 0.6851 * t * c


MAX_STRIPS = 500  # per wing: the lifting line's matrix grows with the square of all strips


class VehicleFileError(ValueError):
    """A vehicle file (or an override of it) is broken; the message names file, field, reason."""

    def __init__(self, file: str, field: str, reason: str):
        self.file, self.field, self.reason = file, field, reason
        super().__init__(f"{file}: {field}: {reason}")


def default_vehicle_path() -> Path:
    return Path(str(resources.files("zspuffin") / "vehicles" / "zs_puffin.toml"))


# --------------------------------------------------------------------------- raw access
class _Section:
    """A TOML table being read: tracks the keys used so that unknown keys are reported."""

    def __init__(self, file: str, path: str, table: Any):
        self.file, self.path = file, path
        if not isinstance(table, dict):
            self.fail(path, "expected a table")
        self.table = table
        self.used: set[str] = set()

    def fail(self, field, reason):
        raise VehicleFileError(self.file, field, reason)

    def _field(self, key):
        return f"{self.path}.{key}" if self.path else key

    def _take(self, key):
        if key not in self.table:
            self.fail(self._field(key), "missing")
        self.used.add(key)
        return self.table[key]

    def sub(self, key) -> "_Section":
        return _Section(self.file, self._field(key), self._take(key))

    def subsections(self):
        for key in list(self.table):
            if isinstance(self.table[key], dict) and "value" not in self.table[key]:
                yield key, self.sub(key)

    def string(self, key, choices=None) -> str:
        v = self._take(key)
        if not isinstance(v, str):
            self.fail(self._field(key), f"expected a string, got {type(v).__name__}")
        if choices is not None and v not in choices:
            self.fail(self._field(key), f"unknown value {v!r}; expected one of {', '.join(choices)}")
        return v

    def param(self, key, unit: str, shape=(), *, integer=False, minimum=None, exclusive_min=False,
              maximum=None, required=True, default=None):
        """Read ``{value, unit, source}`` and return its value as a float array (or int)."""
        field = self._field(key)
        if key not in self.table and not required:
            return default
        entry = self._take(key)
        if not isinstance(entry, dict):
            self.fail(field, "expected an inline table {value, unit, source}")
        unknown = set(entry) - {"value", "unit", "source", "note"}
        if unknown:
            self.fail(field, f"unknown key(s) {', '.join(sorted(unknown))}")
        for k in ("value", "unit", "source"):
            if k not in entry:
                self.fail(field, f"missing '{k}'")
        if entry["unit"] != unit:
            self.fail(field, f"unit {entry['unit']!r} where {unit!r} is expected")
        if entry["source"] not in SOURCES:
            self.fail(field, f"source {entry['source']!r}; expected one of {', '.join(SOURCES)}")
        value = entry["value"]
        if integer:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(field, f"expected an integer, got {value!r}")
            arr = np.asarray(value)
        else:
            try:
                if _has_non_number(value):
                    raise TypeError
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                self.fail(field, f"expected {_shape_words(shape)}, got {value!r}")
        if arr.shape != tuple(shape):
            self.fail(field, f"expected {_shape_words(shape)}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            self.fail(field, "value is not finite")
        if minimum is not None:
            bad = arr <= minimum if exclusive_min else arr < minimum
            if np.any(bad):
                rel = ">" if exclusive_min else ">="
                self.fail(field, f"must be {rel} {minimum}, got {value!r}")
        if maximum is not None and np.any(arr > maximum):
            self.fail(field, f"must be <= {maximum}, got {value!r}")
        return int(arr) if integer else arr

    def done(self):
        unknown = [k for k in self.table if k not in self.used]
        if unknown:
            self.fail(self._field(unknown[0]), "unknown key")


def _has_non_number(v):
    if isinstance(v, bool):
        return True
    if isinstance(v, list):
        return any(_has_non_number(x) for x in v)
    return not isinstance(v, (int, float))


def _shape_words(shape):
    if shape == ():
        return "a number"
    return "an array of shape " + "x".join(str(s) for s in shape)


# --------------------------------------------------------------------------- overrides
def parse_override(text: str):
    """'path.to.param=value' -> (path, python value). Value is TOML-parsed (numbers, lists)."""
    if "=" not in text:
        raise ValueError(f"--set {text!r}: expected path.to.param=value")
    path, _, raw = text.partition("=")
    path = path.strip()
    if not path or any(not p for p in path.split(".")):
        raise ValueError(f"--set {text!r}: malformed path {path!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(raw: dict, overrides: dict[str, Any], file: str) -> dict:
    """Replace the ``value`` of parameters given by dotted paths; unknown paths are errors."""
    raw = copy.deepcopy(raw)
    for path, value in overrides.items():
        node = raw
        parts = path.split(".")
        for i, p in enumerate(parts):
            if not isinstance(node, dict) or p not in node:
                raise VehicleFileError(file, f"{path} (override)",
                                       f"no such parameter (no '{p}' under '{'.'.join(parts[:i]) or 'top level'}')")
            if i == len(parts) - 1:
                if isinstance(node[p], dict) and "value" in node[p]:
                    node[p]["value"] = value
                elif isinstance(node[p], dict):
                    raise VehicleFileError(file, f"{path} (override)", "is a section, not a parameter")
                else:
                    node[p] = value
            else:
                node = node[p]
    return raw


# --------------------------------------------------------------------------- loading
def read_toml(path: str | Path, error: type = None) -> dict:
    """Parse a parameter file; an unreadable or malformed file raises ``error(file, field, reason)``
    (a VehicleFileError subclass; default VehicleFileError)."""
    error = VehicleFileError if error is None else error
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise error(str(path), "(file)", f"cannot be read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise error(str(path), "(file)", f"not a UTF-8 text file (byte {e.start}: {e.reason})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(str(path), "(syntax)", f"not valid TOML: {e}") from None


def reraise_as(error: type, fn, *args):
    """Call fn(*args); a VehicleFileError from the shared checks comes out as ``error``."""
    try:
        return fn(*args)
    except error:
        raise
    except VehicleFileError as e:
        raise error(e.file, e.field, e.reason) from None


def check_meta(top: "_Section") -> str:
    """The [meta] section every parameter file starts with: a name and a description. Returns the name."""
    meta = top.sub("meta")
    name = meta.string("name")
    meta.string("description")
    meta.done()
    return name


_WARNED_FLOAT32 = []


def _warn_if_float32():
    if not jax.config.jax_enable_x64 and not config.CONFIGURED and not _WARNED_FLOAT32:
        _WARNED_FLOAT32.append(True)
        warnings.warn("zspuffin: JAX runs in float32 (jax_enable_x64 is off), so the vehicle is loaded in float32; "
                      "zspuffin's results are float64 figures: call zspuffin.configure() before any JAX "
                      "computation (or zspuffin.configure(x64=False) to keep float32 and silence this)", stacklevel=3)


def load_vehicle(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> VehicleParams:
    """Load, validate and convert a vehicle file (default: the shipped ZS-Puffin).

    The numbers become arrays of JAX's default float type: float64 after ``zspuffin.configure()``;
    without it (``jax_enable_x64`` off) float32, with a warning the first time."""
    _warn_if_float32()
    path = Path(path) if path is not None else default_vehicle_path()
    file = str(path)
    raw = read_toml(path)
    if overrides:
        raw = apply_overrides(raw, overrides, file)
    return vehicle_from_dict(raw, file)


def read_vehicle_toml(path: str | Path | None = None) -> dict:
    path = Path(path) if path is not None else default_vehicle_path()
    return tomllib.loads(path.read_text())


def vehicle_from_dict(raw: dict, file: str = "<vehicle>") -> VehicleParams:
    top = _Section(file, "", raw)
    meta = top.sub("meta")
    name = meta.string("name")
    meta.string("description")
    for key, unit in (("reference_mass", "kg"), ("wingspan", "m"), ("length", "m"), ("height", "m"), ("wing_area", "m^2")):
        meta.param(key, unit, minimum=0.0, exclusive_min=True, required=False)
    meta.done()

    mass, cg, inertia = _mass_properties(top.sub("mass"))
    hull_sec = top.sub("hull")
    cells, ellipsoids, primitives, cell_model = _hull_elements(hull_sec, cg)
    hull_sec.done()
    am = top.sub("added_mass")
    wing_3d = am.param("wing_3d_factor", "-", minimum=0.0, maximum=1.0)
    entry_momentum = am.param("entry_momentum", "-", minimum=0.0, maximum=1.0)
    cd_normal = am.param("flat_plate_normal_drag", "-", minimum=0.0)
    cf = am.param("skin_friction", "-", minimum=0.0)
    am.done()
    wings, hinges = _wing_strips(top.sub("wings"), cg, wing_3d, cd_normal, cf)
    rotors = _rotors(top.sub("rotors"), cg, hinges) if "rotors" in raw else _rotors(None, cg, hinges)
    battery = _battery(top.sub("battery")) if "battery" in raw else dict(voltage=0.0, resistance=0.0)
    servos, servo_model = _servos(top.sub("servos")) if "servos" in raw else _servos(None)
    wing_aero, wing_model, downwash, core = _wing_aero(top.sub("wing_aero")) if "wing_aero" in raw else _wing_aero(None)
    if downwash.startswith("lifting-line") and len(wings["chord"]):
        with np.errstate(all="ignore"):
            wings["induced"] = lifting_line_matrix(wings, core, carry_through=downwash == "lifting-line-carry-through")
        if not np.all(np.isfinite(wings["induced"])):
            top.fail("wing_aero.vortex_core", f"{core:g} m makes the lifting line's influence matrix non-finite "
                     "(too small a vortex core)")

    # Centre of buoyancy when fully submerged must lie inside the hull.
    vol = np.concatenate([cells["volume"], ellipsoids["volume"], wings["volume"]])
    pos = np.concatenate([cells["center_b"], ellipsoids["center_b"], wings["center0_b"]])
    cb_b = (vol[:, None] * pos).sum(0) / vol.sum()
    if not any(_inside(prim, cb_b + cg) for prim in primitives):
        top.fail("hull", f"the centre of buoyancy {np.round(cb_b + cg, 4).tolist()} m (datum) lies outside the hull")


    aero_sec = top.sub("aero")
    aero = BodyAero(
        s_ref=aero_sec.param("s_ref", "m^2", minimum=0.0, exclusive_min=True),
        c_ref=aero_sec.param("c_ref", "m", minimum=0.0, exclusive_min=True),
        cd0=aero_sec.param("cd0", "-", minimum=0.0),
        cd_cross=aero_sec.param("cd_cross", "-", minimum=0.0),
        cl_alpha=aero_sec.param("cl_alpha", "1/rad"),
        cy_beta=aero_sec.param("cy_beta", "1/rad"),
        cl_beta=aero_sec.param("cl_beta", "1/rad"),
        cm_alpha=aero_sec.param("cm_alpha", "1/rad"),
        cn_beta=aero_sec.param("cn_beta", "1/rad"),
        cl_p=aero_sec.param("cl_p", "-", maximum=0.0),
        cm_q=aero_sec.param("cm_q", "-", maximum=0.0),
        cn_r=aero_sec.param("cn_r", "-", maximum=0.0),
    )
    aero_sec.done()
    damp_sec = top.sub("damping")
    damping = HydroDamping(
        linear=damp_sec.param("linear", "N s/m, N m s", (6,), minimum=0.0),
        quadratic=damp_sec.param("quadratic", "N s^2/m^2, N m s^2", (6,), minimum=0.0),
    )
    damp_sec.done()
    # named calibration parameters (zspuffin calibrate fits them; absent: drag factor 1, half throttle)
    drag_factor, vectored_throttle = 1.0, VECTORED_THROTTLE_DEFAULT
    if "calibration" in raw:
        cal = top.sub("calibration")
        drag_factor = float(cal.param("hull_drag_factor", "-", minimum=0.0, exclusive_min=True))
        if "vectored_throttle" in cal.table:
            vectored_throttle = float(cal.param("vectored_throttle", "-", minimum=0.0, maximum=1.0))
        for key in [k for k in cal.table if k.startswith("record_")]:  # what was fitted to what
            cal.string(key)
        cal.done()
    # the factor scales the surge water damping only: a swimming speed measures the along-track
    # resistance, not heave, roll or pitch damping, nor the fuselage's drag in air (cd0, cd_cross
    # serve both media)
    surge = np.array([drag_factor, 1.0, 1.0, 1.0, 1.0, 1.0])
    damping = HydroDamping(linear=damping.linear * surge, quadratic=damping.quadratic * surge)
    top.done()

    f = lambda x: jnp.asarray(x, dtype=jnp.float64)
    return VehicleParams(
        mass=f(mass),
        inertia_b=f(inertia),
        cg_datum=f(cg),
        hull=HullCells(**{k: f(v) for k, v in cells.items()}),
        ellipsoids=Ellipsoids(**{k: f(v) for k, v in ellipsoids.items()}),
        wings=WingStrips(**{k: (jnp.asarray(v, jnp.int32) if k == "part" else f(v)) for k, v in wings.items()}),
        aero=BodyAero(**{k: f(v) for k, v in vars(aero).items()}),
        damping=HydroDamping(linear=f(damping.linear), quadratic=f(damping.quadratic)),
        entry_momentum=f(entry_momentum),
        rotors=Rotors(**{k: (jnp.asarray(v, jnp.int32) if k == "part" else f(v)) for k, v in rotors.items()}),
        battery=Battery(**{k: f(v) for k, v in battery.items()}),
        servos=Servos(**{k: f(v) for k, v in servos.items()}),
        wing_aero=wing_aero,
        vectored_throttle=f(vectored_throttle),
        name=name,
        cell_model=cell_model,
        water_entry=bool(entry_momentum > 0),
        wing_model=wing_model,
        servo_model=servo_model,
    )


# --------------------------------------------------------------------------- mass properties
def _check_inertia(sec: _Section, field: str, J: np.ndarray):
    if not np.allclose(J, J.T, atol=1e-12):
        sec.fail(field, "inertia tensor is not symmetric")
    ev = np.linalg.eigvalsh(0.5 * (J + J.T))
    if np.any(ev <= 0):
        sec.fail(field, f"inertia tensor is not positive definite (principal moments {np.round(ev, 6).tolist()} kg m^2)")
    a, b, c = np.sort(ev)
    if a + b < c * (1 - 1e-9):
        sec.fail(field, f"principal moments {np.round([a, b, c], 6).tolist()} kg m^2 violate the triangle inequality (I1 + I2 >= I3)")


def _mass_properties(sec: _Section):
    items = []
    for key, item in sec.subsections():
        m = item.param("mass", "kg", minimum=0.0, exclusive_min=True)
        r = item.param("position", "m", (3,))
        size = item.param("size", "m", (3,), minimum=0.0, required=False)
        J = item.param("inertia", "kg m^2", (3, 3), required=False)
        if size is not None and J is not None:
            item.fail(f"{item.path}", "give either 'size' or 'inertia', not both")
        if J is not None:
            _check_inertia(item, f"{item.path}.inertia", J)
        elif size is not None:
            a, b, c = size
            J = m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        else:
            J = np.zeros((3, 3))
        item.done()
        items.append((float(m), r, J))
    sec.done()
    if not items:
        sec.fail("mass", "no mass items")
    mass = sum(m for m, _, _ in items)
    cg = sum(m * r for m, r, _ in items) / mass
    inertia = np.zeros((3, 3))
    for m, r, J in items:
        d = r - cg
        inertia += J + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    _check_inertia(sec, "mass (total)", inertia)
    return mass, cg, inertia


# --------------------------------------------------------------------------- hull cells
def _inside(prim, p):
    q = (np.asarray(p) - prim["center"])
    if prim["shape"] == "ellipsoid":
        return float(np.sum((q / prim["semi_axes"]) ** 2)) <= 1.0
    return bool(np.all(np.abs(q) <= prim["size"] / 2))


def _hull_elements(sec: _Section, cg):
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
        pts = [q for q in pts if _inside(prim, q)]
        for other in prims:
            if other is not prim and any(_inside(other, q) for q in pts):
                sec.fail(f"{sec.path}.{prim['name']}", f"overlaps hull primitive '{other['name']}' (volume would count twice)")
    centers, sizes, volumes = [], [], []
    ell = {k: [] for k in ("center_b", "semi_axes", "volume", "added_mass")}
    for prim in prims:
        if prim["shape"] == "ellipsoid":
            ell["center_b"].append(prim["center"] - cg)
            ell["semi_axes"].append(prim["semi_axes"])
            ell["volume"].append(4.0 / 3.0 * math.pi * float(np.prod(prim["semi_axes"])))
            ell["added_mass"].append(_translate_added_mass(_spheroid_added_mass(sec, prim), prim["center"] - cg))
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


# --------------------------------------------------------------------------- wings
def _wing_strips(sec: _Section, cg, wing_3d, cd_normal, cf, rho_ref=1000.0):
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
    arrays = _element_arrays(out, vec)
    arrays["induced"] = np.zeros((len(arrays["chord"]),) * 2)
    return arrays, hinges


def _strip_ends(strips: dict):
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
    _, a, b = _strip_ends(strips)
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
    qc, a, b = _strip_ends(strips)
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


# --------------------------------------------------------------------------- propulsion
def _battery(sec: _Section):
    out = dict(voltage=float(sec.param("voltage", "V", minimum=0.0, exclusive_min=True)),
               resistance=float(sec.param("resistance", "ohm", minimum=0.0)))
    sec.done()
    return out


SERVO_FIELDS = {  # field: unit (all must be > 0)
    "natural_frequency": "rad/s", "damping_ratio": "-", "stall_torque": "N m", "no_load_speed": "rad/s",
    "inertia": "kg m^2", "travel": "rad",
}


SERVO_MODELS = ("dynamic", "ideal")


def _servos(sec: _Section | None):
    """[servos.W1], [servos.W2], [servos.W3]: all three, or none (a vehicle without wing servos,
    whose wings then follow their commands exactly). Returns (fields, servo model)."""
    if sec is None:
        return {k: np.ones(3) for k in SERVO_FIELDS}, "ideal"
    model = sec.string("model", SERVO_MODELS) if "model" in sec.table else "dynamic"
    rows = []
    for name in ("W1", "W2", "W3"):
        sv = sec.sub(name)
        rows.append({k: float(sv.param(k, unit, minimum=0.0, exclusive_min=True)) for k, unit in SERVO_FIELDS.items()})
        sv.done()
    sec.done()
    return {k: np.array([r[k] for r in rows]) for k in SERVO_FIELDS}, model


DOWNWASH_MODELS = ("lifting-line", "lifting-line-carry-through", "none")
JONES_WAGNER = ((0.165, 0.335), (0.0455, 0.3))  # R. T. Jones (1938): A_j, b_j


def _wing_aero(sec: _Section | None):
    """[wing_aero]: the strips' section model. Absent: potential flow only (test bodies)."""
    f = lambda x: jnp.asarray(x, jnp.float64)
    if sec is None:
        polar = thin_airfoil_polar()
        return (WingAero(polar, f(1.0), f(JONES_WAGNER[0]), f(JONES_WAGNER[1]), f(0.0)), "potential", "none", 0.0)
    model = sec.string("model", WING_MODELS)
    name = sec.string("polar")
    try:
        polar = thin_airfoil_polar() if name == "thin-airfoil" else load_polar(name)
    except (OSError, ValueError) as e:
        sec.fail(f"{sec.path}.polar", f"cannot load polar {name!r}: {e}")
    eta = sec.param("le_suction_efficiency", "-", minimum=0.0, maximum=1.0)
    wa = sec.param("wagner_a", "-", (2,), minimum=0.0, exclusive_min=True)
    wb = sec.param("wagner_b", "-", (2,), minimum=0.0, exclusive_min=True)
    if float(np.sum(wa)) >= 1.0:
        sec.fail(f"{sec.path}.wagner_a", "A_1 + A_2 must be below 1 (Wagner's function starts at 1/2)")
    downwash = sec.string("downwash", DOWNWASH_MODELS)
    core = float(sec.param("vortex_core", "m", minimum=0.0, exclusive_min=True))
    cfx = sec.param("paper_thrust_coefficient", "-", minimum=0.0)
    sec.done()
    return WingAero(polar, f(eta), f(wa), f(wb), f(cfx)), model, downwash, core


def _rotors(sec: _Section | None, cg, hinges):
    keys = list(Rotors.__dataclass_fields__)
    out = {k: [] for k in keys}
    for key, r in (sec.subsections() if sec is not None else []):
        wing = r.string("wing", tuple(WING_PARTS))
        if wing != "fixed" and wing not in hinges:
            r.fail(f"{r.path}.wing", f"no wing with part {wing!r} in [wings]")
        hub = r.param("hub", "m", (3,))
        axis = r.param("axis", "-", (3,))
        if np.linalg.norm(axis) == 0:
            r.fail(f"{r.path}.axis", "zero vector")
        spin = r.param("spin", "-", integer=True)
        if spin not in (-1, 1):
            r.fail(f"{r.path}.spin", f"must be 1 or -1, got {spin}")
        hinge_b, hinge_axis = hinges.get(wing, (np.zeros(3), np.array([0.0, 1.0, 0.0])))
        out["part"].append(WING_PARTS[wing])
        out["hinge_b"].append(hinge_b)
        out["hinge_axis_b"].append(hinge_axis)
        out["hub0_b"].append(hub - cg)
        out["axis0_b"].append(axis / np.linalg.norm(axis))
        out["spin"].append(float(spin))
        out["diameter"].append(float(r.param("diameter", "m", minimum=0.0, exclusive_min=True)))
        out["ct0"].append(float(r.param("ct0", "-", minimum=0.0)))
        out["cp0"].append(float(r.param("cp0", "-", minimum=0.0, exclusive_min=True)))
        out["j_zero_thrust"].append(float(r.param("j_zero_thrust", "-", minimum=0.0, exclusive_min=True)))
        out["j_zero_power"].append(float(r.param("j_zero_power", "-", minimum=0.0, exclusive_min=True)))
        out["kv_rad"].append(float(r.param("kv", "rpm/V", minimum=0.0, exclusive_min=True)) * 2 * math.pi / 60)
        out["resistance"].append(float(r.param("resistance", "ohm", minimum=0.0, exclusive_min=True)))
        out["no_load_current"].append(float(r.param("no_load_current", "A", minimum=0.0)))
        out["inertia"].append(float(r.param("inertia", "kg m^2", minimum=0.0, exclusive_min=True)))
        out["current_limit"].append(float(r.param("current_limit", "A", minimum=0.0, exclusive_min=True)))
        r.done()
    if sec is not None:
        sec.done()
    return _element_arrays(out, {"hinge_b", "hinge_axis_b", "hub0_b", "axis0_b"})


def _element_arrays(out: dict, vector_keys: set):
    """Lists of per-element values -> arrays; a vehicle without such elements gets empty arrays
    of the right shape ((0, 3) for the vector fields, int for the part index)."""
    return {k: (np.asarray(v) if v else np.zeros((0, 3) if k in vector_keys else (0,), int if k == "part" else float))
            for k, v in out.items()}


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


def _spheroid_added_mass(sec: _Section, prim, rho=1000.0):
    """6x6 added mass (positive, Fossen's -X_udot etc.) of an ellipsoid about its centre.

    The two small semi-axes are replaced by their geometric mean (an equivalent prolate
    spheroid of the same volume), a documented shortcut; the long axis must be x.
    """
    a, b, c = prim["semi_axes"]
    if a < max(b, c) * (1 - 1e-12):
        sec.fail(f"hull.{prim['name']}.semi_axes", "the longest semi-axis must be along x (prolate spheroid added mass)")
    if min(b, c) < 1e-3 * a:
        sec.fail(f"hull.{prim['name']}.semi_axes", "a semi-axis under 1/1000 of the longest (not a hull)")
    b_eq = math.sqrt(b * c)
    k1, k2, kp = spheroid_k_factors(a, b_eq)
    m = rho * 4.0 / 3.0 * math.pi * a * b_eq * b_eq
    I_t = m * (a * a + b_eq * b_eq) / 5.0
    return np.diag([k1 * m, k2 * m, k2 * m, 0.0, kp * I_t, kp * I_t])


def skew(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def _translate_added_mass(M, r):
    """Move a 6x6 generalized mass from a point r (relative to the CG) to the CG: H^T M H."""
    H = np.eye(6)
    H[:3, 3:] = -skew(r)
    return H.T @ M @ H
