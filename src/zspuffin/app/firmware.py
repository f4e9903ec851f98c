"""The firmware's parameter header: the gaits, gains and servo mapping that were simulated, as C.

``zspuffin export-firmware`` writes ``zsp_params.h`` for the C99 core in ``firmware/core``
(docs/firmware.md). Every float is written as the shortest decimal that reads back as the
float32 the simulator's float32 mode uses (``np.float32(value)``), so that the firmware computes
with the same bits. The header defines only macros (initializers), no objects, so that it
compiles warning-free into any file that includes it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from .. import scenarios
from ..control.gaits import (
    SCHEDULE_PAD_START_S,
    ControllerFileError,
    CPGConfig,
    CPGController,
    CPGInputs,
    load_cpg_config,
)
from ..vehicle.loader import load_vehicle

HEADER_NAME = "zsp_params.h"


class ExportError(ValueError):
    """A request the export cannot satisfy (no such scenario, no CPG in it, no servo section)."""


@dataclass(frozen=True)
class FirmwareSpec:
    """What goes into the header: named gaits (NumPy), gains, neutral angles, schedule, servos."""

    sources: tuple  # lines naming where the values come from
    period_s: float
    names: tuple  # gait names, table order
    gaits: tuple  # Gait of NumPy arrays, one per name
    coupling_rad_s: np.ndarray
    a_r: float
    a_x: float
    a_c: float
    neutral_rad: np.ndarray
    schedule: tuple  # ((start s, gait index), ...), at least one entry
    servos: object  # ServoOutput


def _shown(file: str) -> str:
    """A controller file's path as the header names it: package-relative for the built-in one."""
    pkg = Path(__file__).resolve().parents[1]
    try:
        return f"zspuffin/{Path(file).resolve().relative_to(pkg).as_posix()} (built in)"
    except ValueError:
        return file


def _version() -> str:
    try:
        return metadata.version("zspuffin")
    except metadata.PackageNotFoundError:
        return "unknown"


def spec_from_gaits(config: CPGConfig, gaits: list[str] | None = None) -> FirmwareSpec:
    """The named gaits of a controller file (default: all of them, in file order); the schedule
    commands the first one from t = 0 (the firmware switches on the receiver's command)."""
    names = list(gaits) if gaits else list(config.gaits)
    for n in names:
        config.gait(n)  # an unknown name raises a ControllerFileError listing the known ones
    names = list(dict.fromkeys(names))
    return FirmwareSpec((f"controller file {_shown(config.file)}",), config.period_s, tuple(names),
                        tuple(config.gait(n) for n in names), config.coupling_rad_s, config.a_r, config.a_x,
                        config.a_c, config.neutral_rad, ((0.0, 0),), _servos(config))


def spec_from_scenario(name: str) -> FirmwareSpec:
    """The CPG gains, gaits and gait schedule of a scenario's controller inputs."""
    if name not in scenarios.SCENARIOS:
        raise ExportError(f"unknown scenario {name!r}; known: {', '.join(scenarios.SCENARIOS)}")
    sc = scenarios.SCENARIOS[name]
    inputs = sc.inputs(load_vehicle())
    if not isinstance(sc.controller, CPGController) or not isinstance(inputs, CPGInputs):
        cpg = [n for n, s in scenarios.SCENARIOS.items() if isinstance(s.controller, CPGController)]
        raise ExportError(f"scenario {name!r} runs no CPG; scenarios with one: {', '.join(cpg)}")
    config = scenarios.CPG
    f = lambda a: np.asarray(a, np.float64)
    stacked = inputs.schedule.gaits
    names, gaits, schedule = [], [], []

    for k, t in enumerate(f(inputs.schedule.start_time_s)):
        if t >= SCHEDULE_PAD_START_S:  # padding (the same gait, never reached)
            continue
        row = type(stacked)(**{fl: f(getattr(stacked, fl))[k] for fl in ("omega_rad_s", "amplitude_rad",
                                                                          "offset_rad", "bias_rad")})
        gname = next((n for n, g in config.gaits.items() if _same_gait(g, row)), f"gait-{k}")
        if gname not in names:
            names.append(gname)
            gaits.append(row)
        schedule.append((float(t), names.index(gname)))
    p = inputs.params
    return FirmwareSpec((f"scenario {name} (zspuffin.scenarios)", f"controller file {_shown(config.file)}"),
                        sc.controller.period_s, tuple(names), tuple(gaits), f(p.coupling_rad_s), float(p.a_r),
                        float(p.a_x), float(p.a_c), f(inputs.neutral_rad), tuple(schedule), _servos(config))


def _same_gait(a, b) -> bool:
    return all(np.array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)))
               for k in ("omega_rad_s", "amplitude_rad", "offset_rad", "bias_rad"))


def _servos(config: CPGConfig):
    if config.servos is None:
        raise ControllerFileError(config.file, "firmware", "missing: the servo pulse mapping the firmware needs")
    return config.servos


def c_float(v) -> str:
    """A C float literal that reads back as float32(v) exactly (shortest round-trip decimal)."""
    s = np.format_float_positional(np.float32(v), unique=True, trim="0") if abs(float(v)) >= 1e-4 or v == 0 \
        else np.format_float_scientific(np.float32(v), unique=True, trim="0")
    return s + "f"


def _vec(a) -> str:
    return "{" + ", ".join(c_float(x) for x in np.ravel(a)) + "}"


def _mat(a) -> str:
    return "{" + ", ".join(_vec(row) for row in np.asarray(a)) + "}"


def _ident(name: str) -> str:
    return "ZSP_GAIT_" + re.sub(r"[^0-9A-Za-z]", "_", name).upper()


def render_header(spec: FirmwareSpec, command: str = "zspuffin export-firmware") -> str:
    s = spec.servos
    lines = [
        f"/* {HEADER_NAME}: generated by zspuffin {_version()} (`{command}`). Do not edit; regenerate.",
        " *",
        " * Values from:",
        *[f" *   {src}" for src in spec.sources],
        " * Floats are the float32 roundings of the simulator's values (its float32 mode uses the same).",
        " * Only macros: use them as initializers, e.g.",
        " *   static const zsp_gait_t gaits[ZSP_N_GAITS] = ZSP_GAITS_INIT;",
        " *   zsp_ctrl_cfg_t cfg = {gaits, ZSP_N_GAITS, ZSP_GAINS_INIT, ZSP_NEUTRAL_RAD_INIT,",
        " *                         ZSP_SERVOS_INIT, ZSP_CTRL_PERIOD_S};",
        " */",
        "#ifndef ZSP_PARAMS_H",
        "#define ZSP_PARAMS_H",
        "",
        '#include "zsp_ctrl.h"',
        "",
        f"#define ZSP_CTRL_RATE_HZ {c_float(1.0 / spec.period_s)} /* controller rate, Hz */",
        f"#define ZSP_CTRL_PERIOD_S {c_float(spec.period_s)} /* controller period dt, s */",
        f"#define ZSP_SERVO_PWM_HZ {c_float(s.pwm_hz)} /* servo frame rate, Hz */",
        "",
        "/* Gains: {coupling w_ij (rad/s), a_r, a_x, a_c (1/s)} (zsp_cpg_gains_t). */",
        f"#define ZSP_GAINS_INIT {{{_mat(spec.coupling_rad_s)}, {c_float(spec.a_r)}, {c_float(spec.a_x)}, "
        f"{c_float(spec.a_c)}}}",
        f"#define ZSP_NEUTRAL_RAD_INIT {_vec(spec.neutral_rad)} /* wing angle at theta = 0, rad */",
        "",
        "/* Servos: {neutral_us, direction, us_per_rad, min_us, max_us} per wing (zsp_servo_cfg_t). */",
        "#define ZSP_SERVOS_INIT { \\",
        *[f"    {{{c_float(s.neutral_us[i])}, {c_float(s.direction[i])}, {c_float(s.us_per_rad[i])}, "
          f"{c_float(s.min_us[i])}, {c_float(s.max_us[i])}}}{',' if i < 2 else ''} /* W{i + 1} */ \\" for i in range(3)],
        "}",
        "",
        "/* Gaits: {omega (rad/s), amplitude R (rad), offset X (rad), bias phi_ij (rad)} (zsp_gait_t). */",
        f"#define ZSP_N_GAITS {len(spec.names)}",
        *[f"#define {_ident(n)} {k}" for k, n in enumerate(spec.names)],
        "#define ZSP_GAIT_NAMES_INIT {" + ", ".join(f'"{n}"' for n in spec.names) + "}",
        "#define ZSP_GAITS_INIT { \\",
        *[f"    {{{_vec(g.omega_rad_s)}, {_vec(g.amplitude_rad)}, {_vec(g.offset_rad)}, {_mat(g.bias_rad)}}}"
          f"{',' if k < len(spec.gaits) - 1 else ''} /* {spec.names[k]} */ \\" for k, g in enumerate(spec.gaits)],
        "}",
        "",
        "/* Gait schedule (what the simulation commanded): gait ZSP_SCHEDULE_GAIT_INIT[k] from",
        " * ZSP_SCHEDULE_START_S_INIT[k] on; look up with zsp_schedule_index(starts, n, t, 0.5f * dt). */",
        f"#define ZSP_INITIAL_GAIT {spec.schedule[0][1]} /* {spec.names[spec.schedule[0][1]]}: the gait at start-up */",
        f"#define ZSP_SCHEDULE_LEN {len(spec.schedule)}",
        "#define ZSP_SCHEDULE_START_S_INIT {" + ", ".join(c_float(t) for t, _ in spec.schedule) + "}",
        "#define ZSP_SCHEDULE_GAIT_INIT {" + ", ".join(str(k) for _, k in spec.schedule) + "}",
        "",
        "#endif /* ZSP_PARAMS_H */",
        "",
    ]
    return "\n".join(lines)


def export_firmware(out_dir, scenario: str | None = None, gaits: list[str] | None = None,
                    controller: str | None = None, command: str = "zspuffin export-firmware") -> Path:
    """Write ``zsp_params.h`` into out_dir (created if needed); returns its path.

    Raises ExportError or ControllerFileError for a bad request, OSError if out_dir is unwritable.
    """
    if scenario is not None and (gaits or controller):
        raise ExportError("--scenario takes its gaits and controller file from the scenario; "
                          "give either --scenario or --gait/--controller")
    spec = spec_from_scenario(scenario) if scenario is not None else spec_from_gaits(load_cpg_config(controller), gaits)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / HEADER_NAME
    path.write_text(render_header(spec, command))
    return path
