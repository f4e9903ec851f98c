"""Cross-check of the flapping-foil strip model against PteraSoftware's unsteady vortex lattice.

One rectangular wing pitches ``alpha0 sin(omega t)`` (nose up positive) about its quarter
chord in a uniform stream ``U`` of water. The same geometry and motion are run through

* PteraSoftware's unsteady ring-vortex-lattice solver (an independent, inviscid 3D panel
  method: ``pip install -e ".[dev]"``), and
* our strip model (``zspuffin.physics.vehicle.wing_loads``: Wagner states, Garrick suction, strip
  added mass, optional lifting-line downwash), integrated exactly as ``tests/test_wing.py``
  does for its closed-form checks (the small helpers are copied here so that the tool does
  not import the test suite).

For each case it prints a markdown table of the mean thrust (N, along the direction of travel),
the lift amplitude at the pitching frequency (N, first harmonic of the vertical force) and the
ratios ours / UVLM, and optionally writes the numbers (and the force histories' harmonics) as
JSON. The 2D closed form (Theodorsen lift, Garrick thrust, times the span) is given as context.

    .venv/bin/python tools/crosscheck_uvlm.py                    # both cases, doc settings
    .venv/bin/python tools/crosscheck_uvlm.py --cases a --quick  # coarse, a few seconds
    .venv/bin/python tools/crosscheck_uvlm.py --json out.json --markdown out.md

Conventions: PteraSoftware's geometry axes are x aft, y right, z up; its wing angle about +y is
nose up for a positive value (the leading edge rises), as is our W1 angle with its hinge axis
along -y. Thrust is -F_x(geometry) there and +F_x(body) here; lift is +F_z in both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

RHO_WATER = 998.2  # kg/m^3, zspuffin.environment.RHO_WATER_FRESH
NU_WATER = 1.002e-3 / RHO_WATER  # m^2/s (PteraSoftware only stores it)


@dataclasses.dataclass(frozen=True)
class Case:
    key: str
    title: str
    span: float  # m
    chord: float  # m
    alpha0: float  # rad, pitch amplitude
    omega: float  # rad/s
    U: float  # m/s, stream speed
    pivot: float = 0.25  # pitch axis behind the leading edge, fraction of the chord
    rho: float = RHO_WATER
    # ours: (polar, downwash) variants
    ours: tuple = (("thin-airfoil", "lifting-line"),)
    strips: int = 16
    # UVLM discretisation
    chordwise: int = 8
    spanwise: int = 16
    steps_per_period: int = 60
    cycles: int = 5
    prescribed_wake: bool = True

    @property
    def k(self):
        return self.omega * 0.5 * self.chord / self.U

    def quick(self):
        return dataclasses.replace(self, chordwise=4, spanwise=8, steps_per_period=30, cycles=3, strips=8)


CASES = {
    "a": Case("a", "AR 6 plate, 5 deg about c/4, k = 0.5, U = 1 m/s", span=0.6, chord=0.1,
              alpha0=math.radians(5.0), omega=0.5 * 1.0 / 0.05, U=1.0, steps_per_period=120),
    "b": Case("b", "ZS-Puffin main wing, 0.5 rad about c/4, 15 rad/s, U = 0.3 m/s", span=0.69, chord=0.11,
              alpha0=0.5, omega=15.0, U=0.3,
              ours=(("thin-airfoil", "lifting-line"), ("naca0015", "lifting-line"), ("thin-airfoil", "none"),
                    ("naca0015", "none")),
              # k = 2.75: the UVLM mean thrust converges only slowly with the time step (docs)
              steps_per_period=120, cycles=6),
}


# --------------------------------------------------------------------------- harmonics
def first_harmonics(t, thrust, lift, omega, periods=1):
    """Mean thrust, complex lift amplitude at omega (phase relative to alpha0 sin(omega t), so a
    real positive value is lift in phase with the pitch angle), mean lift and the amplitude of
    the thrust at 2 omega, over the last whole ``periods`` of samples spaced evenly in time."""
    t, thrust, lift = (np.asarray(x, float) for x in (t, thrust, lift))
    T = 2 * np.pi / omega
    dt = t[1] - t[0]
    n = int(round(periods * T / dt))
    t, thrust, lift = t[-n:], thrust[-n:], lift[-n:]
    ref = np.exp(-1j * omega * t)
    lift_c = 2 * np.mean(lift * ref) * 1j  # alpha0 sin(wt) = Re(-i alpha0 e^{iwt}): divide by -i
    return {
        "mean_thrust_N": float(np.mean(thrust)),
        "lift_amplitude_N": float(abs(lift_c)),
        "lift_phase_deg": float(np.degrees(np.angle(lift_c))),  # lead over the pitch angle
        "mean_lift_N": float(np.mean(lift)),
        "thrust_2w_amplitude_N": float(abs(2 * np.mean(thrust * ref**2))),
        "peak_thrust_N": float(np.max(thrust)),
        "min_thrust_N": float(np.min(thrust)),
    }


def theodorsen_garrick(case: Case):
    """2D flat plate, small amplitude (Theodorsen lift, Garrick thrust) times the span."""
    from scipy.special import hankel2
    U, b, k, rho, alpha0 = case.U, 0.5 * case.chord, case.k, case.rho, case.alpha0
    a = 2 * case.pivot - 1
    C = hankel2(1, k) / (hankel2(1, k) + 1j * hankel2(0, k))
    w = case.omega
    Q = alpha0 * (U + b * (0.5 - a) * 1j * w)
    L = np.pi * rho * b**2 * (U * 1j * w + b * a * w**2) * alpha0 + 2 * np.pi * rho * U * b * C * Q
    suction = np.pi * rho * b / 4 * abs(2 * C * Q - 1j * w * b * alpha0) ** 2
    thrust = suction - 0.5 * np.real(L * np.conj(alpha0))
    return {"mean_thrust_N": float(thrust * case.span), "lift_amplitude_N": float(abs(L) * case.span),
            "lift_phase_deg": float(np.degrees(np.angle(L))), "theodorsen_C": [float(C.real), float(C.imag)]}


# --------------------------------------------------------------------------- PteraSoftware
def pterasoftware_version():
    try:
        from importlib.metadata import version
        return version("pterasoftware")
    except Exception:  # noqa: BLE001
        return None


def run_uvlm(case: Case):
    """Time, thrust and lift histories (N) from PteraSoftware's unsteady ring-vortex solver."""
    import pterasoftware as ps

    c, s = case.chord, case.span
    period = 2 * np.pi / case.omega
    airfoil = ps.geometry.airfoil.Airfoil(name="naca0015")  # symmetric: its camber line is the flat plate
    root = ps.geometry.wing_cross_section.WingCrossSection(
        airfoil=airfoil, num_spanwise_panels=case.spanwise, chord=c, Lp_Wcsp_Lpp=(0.0, 0.0, 0.0),
        spanwise_spacing="cosine")
    tip = ps.geometry.wing_cross_section.WingCrossSection(
        airfoil=airfoil, num_spanwise_panels=None, chord=c, Lp_Wcsp_Lpp=(0.0, s, 0.0))
    wing = ps.geometry.wing.Wing(wing_cross_sections=[root, tip], name="W1", Ler_Gs_Cgs=(0.0, -s / 2, 0.0),
                                 num_chordwise_panels=case.chordwise, chordwise_spacing="uniform")
    airplane = ps.geometry.airplane.Airplane(wings=[wing], name="pitching foil")
    section_moves = [ps.movements.wing_cross_section_movement.WingCrossSectionMovement(base_wing_cross_section=x)
                     for x in wing.wing_cross_sections]
    # the whole wing pitches about y through the pivot (offset from the leading-edge root point)
    wing_move = ps.movements.wing_movement.WingMovement(
        base_wing=wing, wing_cross_section_movements=section_moves,
        ampAngles_Gs_to_Wn_ixyz=(0.0, math.degrees(case.alpha0), 0.0), periodAngles_Gs_to_Wn_ixyz=(0.0, period, 0.0),
        spacingAngles_Gs_to_Wn_ixyz=("sine", "sine", "sine"), rotationPointOffset_Gs_Ler=(case.pivot * c, 0.0, 0.0))
    airplane_move = ps.movements.airplane_movement.AirplaneMovement(base_airplane=airplane, wing_movements=[wing_move])
    op = ps.operating_point.OperatingPoint(rho=case.rho, vCg__E=case.U, alpha=0.0, beta=0.0, nu=NU_WATER)
    op_move = ps.movements.operating_point_movement.OperatingPointMovement(base_operating_point=op)
    movement = ps.movements.movement.Movement(
        airplane_movements=[airplane_move], operating_point_movement=op_move,
        delta_time=period / case.steps_per_period, num_steps=case.cycles * case.steps_per_period + 1)
    problem = ps.problems.UnsteadyProblem(movement=movement)
    solver = ps.unsteady_ring_vortex_lattice_method.UnsteadyRingVortexLatticeMethodSolver(unsteady_problem=problem)
    t0 = time.time()
    solver.run(prescribed_wake=case.prescribed_wake, calculate_streamlines=False, show_progress=False)
    wall = time.time() - t0
    forces, times = [], []
    for i, sp in enumerate(problem.steady_problems):
        panels = np.ravel(sp.airplanes[0].wings[0].panels)
        if panels[0].forces_GP1 is None:
            continue
        forces.append(np.sum([p.forces_GP1 for p in panels], axis=0))  # geometry axes: x aft, z up
        times.append(i * movement.delta_time)
    f = np.asarray(forces)
    return np.asarray(times), -f[:, 0], f[:, 2], {"wall_s": wall, "delta_time_s": movement.delta_time,
                                                  "num_steps": movement.num_steps,
                                                  "bound_panels": int(wing.num_panels)}


# --------------------------------------------------------------------------- our strip model
def _P(value, unit):
    return {"value": value, "unit": unit, "source": "estimate"}


def strip_vehicle(case: Case, polar, downwash):
    """A small box body (no fluid loads of its own) carrying the wing as part W1, as tests/test_wing.py."""
    span, chord = case.span, case.chord
    zero_aero = {k: _P(0.0, u) for k, u in [
        ("cd0", "-"), ("cd_cross", "-"), ("cl_alpha", "1/rad"), ("cy_beta", "1/rad"), ("cl_beta", "1/rad"),
        ("cm_alpha", "1/rad"), ("cn_beta", "1/rad"), ("cl_p", "-"), ("cm_q", "-"), ("cn_r", "-")]}
    wing = {"part": "W1", "y_root": _P(-span / 2, "m"), "y_tip": _P(span / 2, "m"), "chord": _P(chord, "m"),
            "thickness_ratio": _P(0.01, "-"), "hinge_point": _P([0.0, 0.0, 0.0], "m"),
            "hinge_axis": _P([0.0, -1.0, 0.0], "-"), "hinge_chord_fraction": _P(case.pivot, "-"),
            "strips": _P(case.strips, "-"), "flooded_fraction": _P(1.0, "-")}
    return {
        "meta": {"name": "crosscheck foil", "description": "tools/crosscheck_uvlm.py"},
        "mass": {"body": {"mass": _P(3.0, "kg"), "position": _P([0.0, 0.0, -0.3], "m"),
                          "size": _P([0.2, 0.1, 0.1], "m")}},
        "hull": {"cell_size": _P([0.05, 0.05, 0.05], "m"),
                 "body": {"shape": "box", "center": _P([0.0, 0.0, -0.3], "m"), "size": _P([0.2, 0.1, 0.1], "m")}},
        "wings": {"W": wing},
        "added_mass": {"wing_3d_factor": _P(1.0, "-"), "entry_momentum": _P(1.0, "-"),
                       "flat_plate_normal_drag": _P(0.0, "-"), "skin_friction": _P(0.0, "-")},
        "aero": {"s_ref": _P(0.01, "m^2"), "c_ref": _P(0.1, "m"), **zero_aero},
        "damping": {"linear": _P([0.0] * 6, "N s/m, N m s"), "quadratic": _P([0.0] * 6, "N s^2/m^2, N m s^2")},
        "wing_aero": {"model": "unsteady", "polar": polar, "downwash": downwash,
                      "le_suction_efficiency": _P(1.0, "-"), "wagner_a": _P([0.165, 0.335], "-"),
                      "wagner_b": _P([0.0455, 0.3], "-"), "vortex_core": _P(1e-4, "m"),
                      "paper_thrust_coefficient": _P(0.0, "-")},
    }


def run_ours(case: Case, polar, downwash, periods=6, steps_per_period=400):
    """Time, thrust and lift (N) of our unsteady strip model, body held in a current of -U (RK4)."""
    import jax
    import jax.numpy as jnp

    import zspuffin

    zspuffin.configure()  # float64
    from zspuffin.core.integrators import rk4_step
    from zspuffin.core.types import make_state
    from zspuffin.environment import make_environment
    from zspuffin.physics.vehicle import wing_loads
    from zspuffin.vehicle.loader import vehicle_from_dict

    p = vehicle_from_dict(strip_vehicle(case, polar, downwash), "<crosscheck>")
    env = make_environment(current_e=(-case.U, 0.0, 0.0), rho_water=case.rho)
    alpha0, omega = case.alpha0, case.omega
    dt = 2 * np.pi / omega / steps_per_period

    def loads(z, t):
        th = alpha0 * jnp.sin(omega * t)
        rate = alpha0 * omega * jnp.cos(omega * t)
        acc = -alpha0 * omega**2 * jnp.sin(omega * t)
        s = make_state((0.0, 0.0, -5.0), wing_angle=jnp.stack([th, 0.0 * th, 0.0 * th]),
                       wing_rate=jnp.stack([rate, 0.0 * rate, 0.0 * rate]))
        s = type(s)(**{**vars(s), "wagner": z})
        return wing_loads(p, env, s, jnp.zeros(9).at[6].set(acc), t)

    def step(z, t):
        return rk4_step(lambda zz, tt: loads(zz, tt)[1], z, t, dt), loads(z, t)[0]

    t0 = time.time()
    times = jnp.arange(periods * steps_per_period, dtype=jnp.float64) * dt
    _, gens = jax.jit(lambda z: jax.lax.scan(step, z, times))(jnp.zeros((p.wings.chord.shape[0], 2)))
    gens = np.asarray(gens)
    return np.asarray(times), gens[:, 0], gens[:, 2], {"wall_s": time.time() - t0, "strips": case.strips,
                                                       "periods": periods, "steps_per_period": steps_per_period}


# --------------------------------------------------------------------------- driver
def run_case(case: Case, ours=True):
    out = {"case": dataclasses.asdict(case) | {"k": case.k, "strouhal_te": 2 * case.alpha0 * (1 - case.pivot)
                                                * case.chord * case.omega / (2 * np.pi) / case.U},
           "theory_2d": theodorsen_garrick(case)}
    t, thrust, lift, info = run_uvlm(case)
    out["uvlm"] = first_harmonics(t, thrust, lift, case.omega) | info
    # cycle-to-cycle change of the UVLM mean thrust: is the start-up wake forgotten?
    n = case.steps_per_period
    if len(thrust) >= 2 * n:
        out["uvlm"]["mean_thrust_previous_period_N"] = float(np.mean(thrust[-2 * n:-n]))
    out["ours"] = {}
    if ours:
        for polar, downwash in case.ours:
            t2, th2, l2, info2 = run_ours(case, polar, downwash)
            out["ours"][f"{polar}/{downwash}"] = first_harmonics(t2, th2, l2, case.omega) | info2
    return out


def markdown(results):
    rows = ["| case | model | mean thrust (N) | lift amplitude at f (N) | lift phase (deg) | thrust ratio ours/UVLM | lift ratio ours/UVLM |",
            "|---|---|---:|---:|---:|---:|---:|"]
    for r in results:
        key, u = r["case"]["key"], r["uvlm"]
        rows.append(f"| {key} | UVLM (PteraSoftware) | {u['mean_thrust_N']:.4g} | {u['lift_amplitude_N']:.4g} | "
                    f"{u['lift_phase_deg']:.1f} | 1 | 1 |")
        for name, o in r["ours"].items():
            rows.append(f"| {key} | ours {name} | {o['mean_thrust_N']:.4g} | {o['lift_amplitude_N']:.4g} | "
                        f"{o['lift_phase_deg']:.1f} | {o['mean_thrust_N'] / u['mean_thrust_N']:.3f} | "
                        f"{o['lift_amplitude_N'] / u['lift_amplitude_N']:.3f} |")
        th = r["theory_2d"]
        rows.append(f"| {key} | 2D Theodorsen/Garrick x span | {th['mean_thrust_N']:.4g} | "
                    f"{th['lift_amplitude_N']:.4g} | {th['lift_phase_deg']:.1f} | "
                    f"{th['mean_thrust_N'] / u['mean_thrust_N']:.3f} | {th['lift_amplitude_N'] / u['lift_amplitude_N']:.3f} |")
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=sorted(CASES), choices=sorted(CASES))
    ap.add_argument("--quick", action="store_true", help="coarse discretisation (seconds, for smoke tests)")
    ap.add_argument("--chordwise", type=int)
    ap.add_argument("--spanwise", type=int)
    ap.add_argument("--steps-per-period", type=int)
    ap.add_argument("--cycles", type=int)
    ap.add_argument("--free-wake", action="store_true", help="PteraSoftware's free wake (slow)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--markdown", help="write the table here")
    a = ap.parse_args(argv)
    if pterasoftware_version() is None:
        sys.exit("pterasoftware is not installed: pip install -e '.[dev]'")
    results = []
    for key in a.cases:
        case = CASES[key].quick() if a.quick else CASES[key]
        over = {k: v for k, v in dict(chordwise=a.chordwise, spanwise=a.spanwise, steps_per_period=a.steps_per_period,
                                      cycles=a.cycles).items() if v is not None}
        if a.free_wake:
            over["prescribed_wake"] = False
        case = dataclasses.replace(case, **over)
        r = run_case(case)
        print(f"case {key}: {case.title}; UVLM {case.chordwise}x{case.spanwise} panels, "
              f"{case.steps_per_period} steps/period, {case.cycles} periods, "
              f"{'prescribed' if case.prescribed_wake else 'free'} wake: {r['uvlm']['wall_s']:.1f} s", flush=True)
        results.append(r)
    table = markdown(results)
    print(table)
    meta = {"pterasoftware": pterasoftware_version(), "results": results}
    if a.json:
        with open(a.json, "w") as f:
            json.dump(meta, f, indent=1)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write(table + "\n")
    return meta


if __name__ == "__main__":
    main()
