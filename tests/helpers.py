"""Small vehicle files for physics tests (built as dicts, loaded through the real loader)."""

from __future__ import annotations

import copy

from zspuffin.core import types
from zspuffin.vehicle.loader import read_vehicle_toml, vehicle_from_dict


def P(value, unit, source="estimate"):
    return {"value": value, "unit": unit, "source": source}


ZERO_AERO = {k: P(0.0, u) for k, u in [
    ("cd0", "-"), ("cd_cross", "-"), ("cl_alpha", "1/rad"), ("cy_beta", "1/rad"), ("cl_beta", "1/rad"),
    ("cm_alpha", "1/rad"), ("cn_beta", "1/rad"), ("cl_p", "-"), ("cm_q", "-"), ("cn_r", "-")]}


def body_dict(hull: dict, cell_size, mass_items: dict, wings: dict | None = None):
    """A vehicle with the given hull primitives and mass items, no damping, no fluid forces."""
    return {
        "meta": {"name": "test body", "description": "physics test"},
        "mass": mass_items,
        "hull": {"cell_size": P(list(cell_size), "m"), **hull},
        "wings": wings or {},
        "added_mass": {"wing_3d_factor": P(1.0, "-"), "entry_momentum": P(1.0, "-"), "flat_plate_normal_drag": P(0.0, "-"), "skin_friction": P(0.0, "-")},
        "aero": {"s_ref": P(0.01, "m^2"), "c_ref": P(0.1, "m"), **ZERO_AERO},
        "damping": {"linear": P([0.0] * 6, "N s/m, N m s"), "quadratic": P([0.0] * 6, "N s^2/m^2, N m s^2")},
    }


def box_item(mass, position, size):
    return {"mass": P(mass, "kg"), "position": P(list(position), "m"), "size": P(list(size), "m")}


def load(d):
    return vehicle_from_dict(d, "<test>")


def puffin_without_losses():
    """The shipped ZS-Puffin with every dissipative term set to zero."""
    raw = copy.deepcopy(read_vehicle_toml())
    for k in ZERO_AERO:
        raw["aero"][k]["value"] = 0.0
    raw["damping"]["linear"]["value"] = [0.0] * 6
    raw["damping"]["quadratic"]["value"] = [0.0] * 6
    raw["damping"]["radiation"]["value"] = [0.0] * 6
    raw["added_mass"]["flat_plate_normal_drag"]["value"] = 0.0
    raw["added_mass"]["skin_friction"]["value"] = 0.0
    raw["wing_aero"]["model"] = "potential"  # no circulation: no shed vorticity carrying energy away
    raw["servos"]["model"] = "ideal"  # wings held by the servos, which would otherwise work on them
    return vehicle_from_dict(raw, "<lossless puffin>")


def make_state(position, euler=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), rotor_speed=(0.0, 0.0)):
    return types.make_state(position, euler, velocity, omega, rotor_speed)
