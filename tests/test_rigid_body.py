"""Rigid body with added mass against closed-form answers and conservation laws."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import P, body_dict, load, make_state, puffin_without_losses
from zspuffin.physics import state_derivative
from zspuffin.physics.fuselage import fuselage_wrench
from zspuffin.physics.vehicle import added_mass_of, energy, entry_wrench_of, flooded_state, momentum_e, rigid_body_mass_matrix
from zspuffin.environment import make_environment, no_waves
from zspuffin.sim import Hold, rollout, step
from zspuffin.core.types import complete_state, zero_controls

RHO = 998.2
G = 9.80665


def sphere_vehicle(radius, mass, cell=0.01):
    hull = {"ball": {"shape": "ellipsoid", "center": P([0.0, 0.0, 0.0], "m"), "semi_axes": P([radius] * 3, "m")}}
    # a uniform solid ball of that mass (inertia 2/5 m r^2), entered as its own central inertia
    J = 0.4 * mass * radius**2
    item = {"mass": P(mass, "kg"), "position": P([0.0, 0.0, 0.0], "m"),
            "inertia": P([[J, 0, 0], [0, J, 0], [0, 0, J]], "kg m^2")}
    return load(body_dict(hull, (cell, cell, cell), {"ball": item}))


def test_submerged_sphere_accelerates_at_force_over_mass_plus_half_displaced_mass():
    r = 0.05
    V = 4 / 3 * np.pi * r**3
    mass = 1.3 * RHO * V  # heavier than water: net force (m - rho V) g, downwards
    p = sphere_vehicle(r, mass)
    env = make_environment()
    s = make_state([0, 0, -1.0], rotor_speed=())
    d = state_derivative(p, env, s, zero_controls(0), 0.0)
    expected = -(mass - RHO * float(p.ellipsoids.volume.sum())) * G / (mass + RHO * V / 2)
    np.testing.assert_allclose(d.velocity_b, [0, 0, expected], rtol=1e-12, atol=1e-14)
    # and keeps that acceleration (no drag, no damping): v(t) = a t
    tr = rollout(p, env, s, Hold(), zero_controls(0), 0.5)
    np.testing.assert_allclose(tr.final_state.velocity_b[2], expected * 0.5, rtol=1e-10)


def test_sphere_added_mass_is_half_the_displaced_mass_in_every_direction():
    r = 0.05
    p = sphere_vehicle(r, 0.5)
    env = make_environment()
    s = make_state([0, 0, -1.0])
    M = np.asarray(added_mass_of(p, env, s))
    np.testing.assert_allclose(np.diag(M)[:3], RHO * 4 / 3 * np.pi * r**3 / 2, rtol=1e-12)
    np.testing.assert_allclose(M[3:, 3:], 0.0, atol=1e-15)


def test_added_mass_scales_with_the_wetted_fraction():
    p = sphere_vehicle(0.05, 0.5, cell=0.005)
    env = make_environment()
    m = lambda z: float(added_mass_of(p, env, make_state([0, 0, z]))[2, 2])
    assert m(0.5) == 0.0  # the hull's air loads are the fuselage's aerodynamic coefficients
    assert m(0.0) == pytest.approx(0.5 * m(-1.0), rel=1e-6)


def symmetric_top(I1, I3):
    hull = {"ball": {"shape": "ellipsoid", "center": P([0.0, 0.0, 0.0], "m"), "semi_axes": P([0.05] * 3, "m")}}
    item = {"mass": P(1.0, "kg"), "position": P([0.0, 0.0, 0.0], "m"),
            "inertia": P([[I1, 0, 0], [0, I1, 0], [0, 0, I3]], "kg m^2")}
    return load(body_dict(hull, (0.02, 0.02, 0.02), {"top": item}))


def test_torque_free_symmetric_top_precesses_at_the_analytic_rate():
    I1, I3, w3, w_perp = 0.02, 0.035, 3.0, 0.8
    p = symmetric_top(I1, I3)
    env = make_environment(gravity=0.0)
    s = make_state([0, 0, 100.0], omega=(w_perp, 0.0, w3), rotor_speed=())
    T = 2.0
    tr = rollout(p, env, s, Hold(), zero_controls(0), T)
    lam = (I3 - I1) / I1 * w3
    expected = [w_perp * np.cos(lam * T), w_perp * np.sin(lam * T), w3]
    np.testing.assert_allclose(tr.final_state.omega_b, expected, atol=1e-9)


def test_lossless_motion_conserves_energy_and_momentum_over_1e5_steps():
    # A submerged ZS-Puffin with no damping, drag or gravity: Kirchhoff's equations with the
    # full added-mass matrix (Munk moment included) conserve kinetic energy and impulse. In deep
    # water: it drifts about 20 m, and the bed (z = -depth) would take energy and impulse.
    p = puffin_without_losses()
    env = make_environment(gravity=0.0, waves=no_waves(1000.0))
    s = make_state([0, 0, -3.0], (0.2, -0.3, 0.1), velocity=(0.6, 0.1, -0.2), omega=(0.5, -0.8, 0.4))
    s = flooded_state(p, env, s)  # its flooded parts full: the trapped water is part of the moving mass
    u = zero_controls()
    tr = rollout(p, env, s, Hold(), u, 100.0, 1e-3, 1e-1)
    e0, e1 = energy(p, env, s), energy(p, env, tr.final_state)
    l0, a0 = momentum_e(p, env, s)
    l1, a1 = momentum_e(p, env, tr.final_state)
    assert abs(float(e1 - e0) / float(e0)) < 1e-9
    assert float(jnp.linalg.norm(l1 - l0) / jnp.linalg.norm(l0)) < 1e-9
    assert float(jnp.linalg.norm(a1 - a0) / jnp.linalg.norm(a0)) < 1e-9
    # the motion is not trivial: the body rates were redistributed by the coupling terms
    assert float(jnp.linalg.norm(tr.final_state.omega_b - s.omega_b)) > 0.3


def test_rigid_body_in_air_conserves_energy_and_angular_momentum():
    p = symmetric_top(0.02, 0.035)
    p = load(body_dict({"ball": {"shape": "ellipsoid", "center": P([0.0, 0.0, 0.0], "m"), "semi_axes": P([0.05] * 3, "m")}},
                       (0.02, 0.02, 0.02), {"b": {"mass": P(1.0, "kg"), "position": P([0.0, 0.0, 0.0], "m"),
                                                   "inertia": P([[0.02, 0.003, 0], [0.003, 0.03, 0], [0, 0, 0.045]], "kg m^2")}}))
    env = make_environment(gravity=0.0)
    s = make_state([0, 0, 50.0], omega=(1.0, 2.0, 0.5), rotor_speed=())
    tr = rollout(p, env, s, Hold(), zero_controls(0), 100.0, 1e-3, 1e-1)
    J = np.asarray(p.inertia_b)
    from zspuffin.core.frames import R_from_quat
    ke = lambda st: 0.5 * np.asarray(st.omega_b) @ J @ np.asarray(st.omega_b)
    h = lambda st: np.asarray(R_from_quat(st.quat_be)) @ (J @ np.asarray(st.omega_b))
    assert abs(ke(tr.final_state) / ke(s) - 1) < 1e-9
    assert np.linalg.norm(h(tr.final_state) - h(s)) / np.linalg.norm(h(s)) < 1e-9


def test_rk4_converges_at_fourth_order():
    p = puffin_without_losses()
    env = make_environment()  # gravity on, fully submerged: smooth forces
    s = make_state([0, 0, -3.0], (0.2, -0.3, 0.1), velocity=(0.6, 0.1, -0.2), omega=(1.5, -2.0, 1.0))
    T = 0.8
    flat = lambda st: np.concatenate([np.ravel(x) for x in jax.tree.leaves(st)])

    # the engine's RK4 step (sim.step, as rollout steps) n times at dt; dt and n traced: one compilation for all
    @jax.jit
    def integrate(p, env, s, dt, n):
        return jax.lax.fori_loop(0, n, lambda i, x: step(p, env, x, zero_controls(), i * dt, dt), s)

    s = complete_state(p, s)
    ref = flat(integrate(p, env, s, T / 640, 640))
    dts = [T / 20, T / 40, T / 80, T / 160]
    errs = [np.linalg.norm(flat(integrate(p, env, s, dt, round(T / dt))) - ref) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 <= slope <= 4.3, (slope, errs)


def test_mass_matrix_is_symmetric_positive_definite_at_any_immersion():
    from zspuffin.vehicle.loader import load_vehicle
    p = load_vehicle()
    env = make_environment()
    for z, eul in [(-1.0, (0, 0, 0)), (0.0, (0.3, 0.5, 0)), (0.01, (0, 1.2, 0)), (1.0, (0, 0, 0))]:
        M = np.asarray(rigid_body_mass_matrix(p) + added_mass_of(p, env, make_state([0, 0, z], eul)))
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0


def test_wing_added_mass_is_strip_theory_with_the_3d_factor():
    from zspuffin.vehicle.loader import load_vehicle
    p = load_vehicle()
    w = p.wings
    expected = 0.9 * 1000.0 * np.pi * np.asarray(w.chord) ** 2 / 4 * np.asarray(w.span)
    np.testing.assert_allclose(w.added_mass_normal, expected, rtol=1e-12)
    # about 6 kg for the whole wing set: more than three times the vehicle's own mass
    assert 4.0 < float(w.added_mass_normal.sum()) < 7.0


@pytest.mark.parametrize("seed", range(6))
def test_fluid_force_drag_opposes_and_lift_is_perpendicular_for_any_alpha_beta(seed):
    from zspuffin.vehicle.loader import load_vehicle
    p = load_vehicle()
    rng = np.random.default_rng(seed)
    for _ in range(50):
        alpha, beta = rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi / 2, np.pi / 2)
        V = rng.uniform(0.1, 20)
        v_r = V * np.array([np.cos(alpha) * np.cos(beta), np.sin(beta), -np.sin(alpha) * np.cos(beta)])
        a = p.aero
        only = lambda **k: type(p)(**{**vars(p), "aero": type(a)(**{**{f: 0.0 * getattr(a, f) for f in vars(a)}, "s_ref": a.s_ref, "c_ref": a.c_ref, **k})})
        f_drag, _ = fuselage_wrench(only(cd0=a.cd0, cd_cross=a.cd_cross), 1.2, tuple(jnp.asarray(v_r)), tuple(jnp.zeros(3)))
        f_lift, _ = fuselage_wrench(only(cl_alpha=jnp.asarray(0.8)), 1.2, tuple(jnp.asarray(v_r)), tuple(jnp.zeros(3)))
        f_drag, f_lift = np.asarray(f_drag), np.asarray(f_lift)
        assert f_drag @ v_r < 0
        np.testing.assert_allclose(np.cross(f_drag, v_r), 0.0, atol=1e-9 * V * np.linalg.norm(f_drag) + 1e-15)
        assert abs(f_lift @ v_r) <= 1e-9 * V * (np.linalg.norm(f_lift) + 1e-12)
        # positive incidence (flow from below the nose, |alpha| < 90 deg) lifts towards +z_b
        if 0.05 < alpha < np.pi / 2 - 0.05 and abs(beta) < 1.4:
            assert f_lift[2] > 0


def test_water_entry_conserves_momentum_with_the_added_mass():
    # von Karman: a body entering water (no gravity, no drag) keeps (m + m_a(t)) v constant, so a
    # sphere that ends fully submerged slows to m v0 / (m + rho V / 2).
    r, mass, v0 = 0.05, 0.4, -1.0
    p = sphere_vehicle(r, mass)
    env = make_environment(gravity=0.0)
    s = make_state([0, 0, 0.1], velocity=(0.0, 0.0, v0), rotor_speed=())
    tr = rollout(p, env, s, Hold(), zero_controls(0), 0.3, 1e-4, 1e-2)
    assert float(tr.final_state.position_e[2]) < -r  # fully under
    V = 4 / 3 * np.pi * r**3
    assert float(tr.final_state.velocity_b[2]) == pytest.approx(mass * v0 / (mass + RHO * V / 2), rel=1e-3)
    # leaving the entry momentum out keeps v0 and so gains kinetic energy (the documented alternative)
    p0 = type(p)(**{**vars(p), "entry_momentum": jnp.asarray(0.0), "water_entry": False})
    assert float(rollout(p0, env, s, Hold(), zero_controls(0), 0.3, 1e-4, 1e-2).final_state.velocity_b[2]) == pytest.approx(v0)


def test_entry_wrench_is_the_rate_of_added_mass_times_the_twist():
    # von Karman: tau = -k dM_A/dt nu_r. dM_A/dt here is a central difference of the added mass
    # itself along the motion (sinking, every wetted share growing; no rotation, so the change of
    # the elements' vertical extents that the model leaves out is zero), an answer independent
    # of the entry stage's own rates.
    from zspuffin.vehicle.loader import load_vehicle
    from zspuffin.core.types import replace

    p, env = load_vehicle(), make_environment()
    w = jnp.array([0.0, 0.0, -0.7])  # m/s, sinking (inertial = body: level attitude)
    for z in (0.02, 0.0, -0.01):  # the surface across the hull and the wings
        s = make_state([0, 0, z], (0.0, 0.0, 0.0), velocity=tuple(w))
        h = 1e-5
        M = lambda dz: added_mass_of(p, env, replace(s, position_e=s.position_e + jnp.array([0.0, 0.0, dz])))
        dM_dt = (M(w[2] * h) - M(-w[2] * h)) / (2 * h)
        nu = jnp.concatenate([s.velocity_b, s.omega_b])
        expected = -float(p.entry_momentum) * (dM_dt @ nu)
        got = np.asarray(entry_wrench_of(p, env, s))
        assert np.linalg.norm(expected) > 1e-3  # the entry load is not trivially zero here
        np.testing.assert_allclose(got, expected, rtol=2e-4, atol=1e-6 * np.linalg.norm(expected))
