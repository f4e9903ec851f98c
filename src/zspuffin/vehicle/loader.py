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

import dataclasses
import functools
import math
import tomllib
import warnings
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import config
from ..components.polar import load_polar, thin_airfoil_polar
from ..components.wing import WING_MODELS
from ..core.parameter_files import (  # noqa: F401
    SOURCES,
    VehicleFileError,
    _Section,
    apply_overrides,
    check_meta,
    parse_override,
    read_toml,
    reraise_as,
)
from ..core.types import (
    Battery,
    BodyAero,
    Ellipsoids,
    HullCells,
    FREE_SURFACE_MODELS,
    Flooding,
    FreeSurface,
    MovingMasses,
    HydroDamping,
    Rotors,
    SeabedContact,
    Servos,
    VehicleParams,
    WingAero,
    WingStrips,
)
from .hull import hull_elements, inside_primitive
from .wings import WING_PARTS, element_arrays, lifting_line_matrix, wing_strips

VECTORED_THROTTLE_DEFAULT = 0.5  # -, pilot throttle of the timed vectored run when a file has none




def default_vehicle_path() -> Path:
    return Path(str(resources.files("zspuffin") / "vehicles" / "zs_puffin.toml"))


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
    """The vehicle of a raw (parsed) vehicle file; a VehicleFileError names what is wrong, including
    values that are valid alone but give a non-finite derived quantity (a sum, product or ratio of
    them out of float64's range)."""
    try:
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # (checked below, not warned)
            p = _vehicle_from_dict(raw, file)
    except (OverflowError, ZeroDivisionError) as e:
        raise VehicleFileError(file, "(derived quantities)", f"the file's values cannot be combined: {e}") from None
    for path, leaf in jax.tree_util.tree_leaves_with_path(p):
        if jnp.issubdtype(jnp.result_type(leaf), jnp.floating) and not bool(np.all(np.isfinite(np.asarray(leaf)))):
            raise VehicleFileError(file, f"(derived) {jax.tree_util.keystr(path).lstrip('.')}",
                                   "not finite: the file's values are too large or too small to combine")
    return p


def _vehicle_from_dict(raw: dict, file: str) -> VehicleParams:
    top = _Section(file, "", raw)
    meta = top.sub("meta")
    name = meta.string("name")
    meta.string("description")
    for key, unit in (("reference_mass", "kg"), ("wingspan", "m"), ("length", "m"), ("height", "m"), ("wing_area", "m^2")):
        meta.param(key, unit, minimum=0.0, exclusive_min=True, required=False)
    meta.done()

    mass, cg, inertia, riding = _mass_properties(top.sub("mass"))
    hull_sec = top.sub("hull")
    cells, ellipsoids, primitives, cell_model = hull_elements(hull_sec, cg)
    hull_sec.done()
    am = top.sub("added_mass")
    wing_3d = am.param("wing_3d_factor", "-", minimum=0.0, maximum=1.0)
    entry_momentum = am.param("entry_momentum", "-", minimum=0.0, maximum=1.0)
    cd_normal = am.param("flat_plate_normal_drag", "-", minimum=0.0)
    cf = am.param("skin_friction", "-", minimum=0.0)
    am.done()
    wings, hinges = wing_strips(top.sub("wings"), cg, wing_3d, cd_normal, cf)
    moving = _moving_masses(riding, hinges, top)
    flooding = _flooding(top.sub("flooding") if "flooding" in raw else None)
    free_surface = _free_surface(top.sub("free_surface") if "free_surface" in raw else None)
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
    if not any(inside_primitive(prim, cb_b + cg) for prim in primitives):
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
    # wave radiation is optional (absent: none, all of the linear damping at any depth)
    radiation = damp_sec.param("radiation", "N s/m, N m s", (6,), minimum=0.0, required=False, default=np.zeros(6))
    radiation_depth = damp_sec.param("radiation_depth", "m", minimum=0.0, exclusive_min=True, required=False,
                                     default=1.0)
    damping = HydroDamping(
        linear=damp_sec.param("linear", "N s/m, N m s", (6,), minimum=0.0),
        quadratic=damp_sec.param("quadratic", "N s^2/m^2, N m s^2", (6,), minimum=0.0),
        radiation=np.asarray(radiation, float), radiation_depth=float(radiation_depth),
    )
    damp_sec.done()
    # named calibration parameters (zspuffin calibrate fits them; absent: factors 1, half throttle)
    drag_factor, vectored_throttle, thrust_factor = 1.0, VECTORED_THROTTLE_DEFAULT, 1.0
    if "calibration" in raw:
        cal = top.sub("calibration")
        drag_factor = float(cal.param("hull_drag_factor", "-", minimum=0.0, exclusive_min=True))
        if "vectored_throttle" in cal.table:
            vectored_throttle = float(cal.param("vectored_throttle", "-", minimum=0.0, maximum=1.0))
        if "thrust_factor" in cal.table:
            thrust_factor = float(cal.param("thrust_factor", "-", minimum=0.0, exclusive_min=True))
        for key in [k for k in cal.table if k.startswith("record_")]:  # what was fitted to what
            cal.string(key)
        cal.done()
    # the factor scales the surge water damping only: a swimming speed measures the along-track
    # resistance, not heave, roll or pitch damping, nor the fuselage's drag in air (cd0, cd_cross
    # serve both media)
    surge = np.array([drag_factor, 1.0, 1.0, 1.0, 1.0, 1.0])
    damping = dataclasses.replace(damping, linear=damping.linear * surge, quadratic=damping.quadratic * surge,
                                  radiation=damping.radiation * surge)
    # the thrust factor scales every propeller's static thrust coefficient (its power coefficient,
    # and so the rotor speed the motor reaches, is left alone)
    rotors["ct0"] = [c * thrust_factor for c in rotors["ct0"]]
    seabed = _seabed_contact(top.sub("seabed_contact") if "seabed_contact" in raw else None, mass)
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
        damping=HydroDamping(**{k: f(v) for k, v in vars(damping).items()}),
        entry_momentum=f(entry_momentum),
        rotors=Rotors(**{k: (jnp.asarray(v, jnp.int32) if k == "part" else f(v)) for k, v in rotors.items()}),
        battery=Battery(**{k: f(v) for k, v in battery.items()}),
        servos=Servos(**{k: f(v) for k, v in servos.items()}),
        wing_aero=wing_aero,
        vectored_throttle=f(vectored_throttle),
        seabed=SeabedContact(**{k: f(v) for k, v in seabed.items()}),
        flooding=Flooding(**{k: f(v) for k, v in flooding.items()}),
        moving_masses=MovingMasses(**{k: (jnp.asarray(v, jnp.int32) if k == "part" else f(v)) for k, v in moving.items()}),
        name=name,
        cell_model=cell_model,
        free_surface=free_surface,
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
        wing = item.string("wing", ("W1", "W2", "W3", "fixed")) if "wing" in item.table else "fixed"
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
        items.append((float(m), r, J, wing, item.path))
    sec.done()
    if not items:
        sec.fail("mass", "no mass items")
    mass = sum(it[0] for it in items)
    cg = sum(it[0] * it[1] for it in items) / mass
    inertia = np.zeros((3, 3))
    for m, r, J, _, _ in items:
        d = r - cg
        inertia += J + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    _check_inertia(sec, "mass (total)", inertia)
    riding = [(m, r - cg, wing, path) for m, r, _, wing, path in items if wing != "fixed"]
    return mass, cg, inertia, riding


FILL_TIME_S, DRAIN_TIME_S = 0.3, 1.0  # defaults of [flooding] (the shipped vehicle's estimates)


def _flooding(sec: _Section | None) -> dict:
    """[flooding]: the time constants of the flooded parts' water (absent: the defaults)."""
    if sec is None:
        return {"fill_time": FILL_TIME_S, "drain_time": DRAIN_TIME_S}
    out = {"fill_time": float(sec.param("fill_time", "s", minimum=0.0, exclusive_min=True)),
           "drain_time": float(sec.param("drain_time", "s", minimum=0.0, exclusive_min=True))}
    sec.done()
    return out


def _free_surface(sec: _Section | None) -> FreeSurface:
    """[free_surface]: the surface's limit for strips near it, its table (absent: "none")."""
    model = "none"
    if sec is not None:
        model = sec.string("model", FREE_SURFACE_MODELS)
        sec.done()
    x, table = surface_image_table()
    c, m = (np.ones_like(x), np.ones_like(x)) if model == "none" else table[model]
    f = lambda a: jnp.asarray(a, jnp.float64)
    return FreeSurface(f(x), f(c), f(m), f(np.gradient(m, x)), model=model)


@functools.cache
def surface_image_table():
    """vehicles/surface_images.csv (tools/generate_surface_images.py): the depth/chord nodes and, per
    limit, (circulation, added mass) over their deep values."""
    path = resources.files("zspuffin") / "vehicles" / "surface_images.csv"
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    head = lines[0].split(",")
    data = np.loadtxt(lines[1:], delimiter=",")
    col = lambda name: data[:, head.index(name)]
    return col("depth_chord"), {s: (col(f"circulation_{s}"), col(f"added_mass_{s}")) for s in ("phi0", "rigid")}


def _moving_masses(riding, hinges, top: _Section) -> dict:
    """The mass items that ride on a wing (``wing = "W1"``...) as MovingMasses fields."""
    out = {k: [] for k in ("mass", "part", "hinge_b", "hinge_axis_b", "position0_b")}
    for m, r, wing, path in riding:
        if wing not in hinges:
            top.fail(f"{path}.wing", f"no wing with part {wing!r} in [wings]")
        hinge_b, axis = hinges[wing]
        out["mass"].append(m)
        out["part"].append(WING_PARTS[wing])
        out["hinge_b"].append(hinge_b)
        out["hinge_axis_b"].append(axis)
        out["position0_b"].append(r)
    return {k: (np.asarray(v, np.int32) if k == "part" else np.asarray(v, float).reshape((-1, 3) if k != "mass" else (-1,)))
            for k, v in out.items()}


# --------------------------------------------------------------------------- propulsion
SEABED_SINK_M = 0.002  # m: the default stiffness lets the vehicle's weight in air press one contact this far in


def _seabed_contact(sec: _Section | None, mass: float) -> dict:
    """[seabed_contact]; absent: a stiff, critically damped contact from the vehicle's mass (the
    weight in air pressing one point SEABED_SINK_M in; damping ratio 1; viscous friction of ten
    times the mass per second, which stops a vehicle sliding on one point in about 0.1 s): a
    numerical contact, not a measured one."""
    g = 9.80665
    k = mass * g / SEABED_SINK_M
    default = {"stiffness": k, "damping": 2.0 * math.sqrt(k * mass), "friction": 10.0 * mass}
    if sec is None:
        return default
    out = {"stiffness": float(sec.param("stiffness", "N/m", minimum=0.0)),
           "damping": float(sec.param("damping", "N s/m", minimum=0.0)),
           "friction": float(sec.param("friction", "N s/m", minimum=0.0))}
    sec.done()
    return out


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
    return element_arrays(out, {"hinge_b", "hinge_axis_b", "hub0_b", "axis0_b"})
