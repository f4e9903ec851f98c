"""Parameter files: TOML tables of ``{value, unit, source[, note]}`` entries, read and checked.

Every zspuffin parameter file (vehicle, controllers, sensors, calibration targets) is read with
these: unknown keys, wrong types, units and shapes are errors naming the file, the field and
the reason (``VehicleFileError`` and its subclasses), never something JAX meets later.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

SOURCES = ("paper", "datasheet", "estimate", "calibrated")
# the largest magnitude a parameter may have (the shipped files' largest is 7,895: a seabed
# stiffness in N/m); beyond it sums, squares and products of parameters can overflow float64
MAX_MAGNITUDE = 1e9


class VehicleFileError(ValueError):
    """A vehicle file (or an override of it) is broken; the message names file, field, reason."""

    def __init__(self, file: str, field: str, reason: str):
        self.file, self.field, self.reason = file, field, reason
        super().__init__(f"{file}: {field}: {reason}")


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
        if np.any(np.abs(arr) > MAX_MAGNITUDE):
            self.fail(field, f"{value!r} is beyond {MAX_MAGNITUDE:g} (no parameter of a vehicle or controller file, "
                             "in SI units, comes near it; larger values overflow what is derived from them)")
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
