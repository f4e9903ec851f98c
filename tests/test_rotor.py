"""Rotors in both media against closed forms and an independent steady-state solution."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from zspuffin.core import types
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from helpers import make_state
from zspuffin.components.rotor import propeller, static_table, steady_state
from zspuffin.physics import state_derivative
from zspuffin.physics.vehicle import center_of_mass_b
from zspuffin.physics.vehicle import rotor_outputs
from zspuffin.environment import RHO_AIR, RHO_WATER_FRESH, make_environment
from zspuffin.vehicle.loader import load_vehicle, read_vehicle_toml
from zspuffin.core.types import Controls

P = load_vehicle()
R1 = jax.tree.map(lambda x: x[:1], P.rotors)  # one rotor alone (the battery then feeds only it)
RAW = read_vehicle_toml()


def c(name):
    return float(getattr(P.rotors, name)[0])


def algebraic_steady_speed(rho, duty, n_motors=2):
    """Independent answer: the torque balance K_t (I - I0) = C_Q rho n^2 D^5 solved for omega,
    with I = (d (V0 - R_b n_motors d I) - omega / K_v) / R clipped at the ESC limit."""
    V0, Rb = float(P.battery.voltage), float(P.battery.resistance)
    kv = RAW["rotors"]["R1"]["kv"]["value"] * 2 * np.pi / 60
    R, I0, Imax = c("resistance"), c("no_load_current"), c("current_limit")
    D, cq = c("diameter"), c("cp0") / (2 * np.pi)

    def current(w):
        i = (duty * V0 - w / kv) / (R + Rb * n_motors * duty * duty)
        return np.clip(i, -Imax, Imax)

    def balance(w):
        return (current(w) - I0 * w / np.sqrt(w * w + 1.0)) / kv - cq * rho * (w / (2 * np.pi)) ** 2 * D**5

    w = brentq(balance, 1.0, 6000.0, xtol=1e-12)
    i = current(w)
    # battery voltage: open circuit minus the sag of what all motors draw, (R i + e) i each
    p_motor = (R * i + w / kv) * i
    k = Rb * n_motors * p_motor
    v_bat = brentq(lambda v: v - (V0 - k / v), np.sqrt(k), V0, xtol=1e-14) if k > 0 else V0
    return w, i, v_bat


@pytest.mark.parametrize("rho,duty", [(RHO_AIR, 1.0), (RHO_AIR, 0.5), (RHO_WATER_FRESH, 1.0), (RHO_WATER_FRESH, 0.1)])
def test_spin_up_reaches_the_algebraic_steady_state(rho, duty):
    w, (thrust, tau, current, v_bat) = steady_state(P.rotors, P.battery, jnp.full(2, duty), rho)
    w_ref, i_ref, v_ref = algebraic_steady_speed(rho, duty)
    np.testing.assert_allclose(w, w_ref, rtol=1e-7)
    np.testing.assert_allclose(current, i_ref, rtol=1e-6)
    np.testing.assert_allclose(v_bat, v_ref, rtol=1e-9)


def test_current_limited_thrust_matches_the_closed_form_in_water():
    w, (thrust, tau, current, v_bat) = steady_state(P.rotors, P.battery, jnp.full(2, 1.0), RHO_WATER_FRESH)
    np.testing.assert_allclose(current, c("current_limit"), rtol=1e-12)
    q = (c("current_limit") - c("no_load_current")) / c("kv_rad")  # shaft torque at the limit (omega >> 1 rad/s)
    ratio = c("ct0") / (c("cp0") / (2 * np.pi) * c("diameter"))
    np.testing.assert_allclose(thrust, ratio * q, rtol=1e-4)
    # about 1/29 of the speed in air for the same torque: sqrt(rho_air / rho_water)
    n = np.sqrt(q / (c("cp0") / (2 * np.pi) * RHO_WATER_FRESH * c("diameter") ** 5))
    np.testing.assert_allclose(w / (2 * np.pi), n, rtol=1e-4)


def test_in_water_the_current_limit_binds_at_low_duty_and_most_power_is_heat():
    duties = np.linspace(0.05, 1.0, 20)
    currents = [float(steady_state(P.rotors, P.battery, jnp.full(2, d), RHO_WATER_FRESH)[1][2][0]) for d in duties]
    first = duties[np.argmax(np.isclose(currents, c("current_limit")))]
    assert first < 0.35
    w, (thrust, tau, current, v_bat) = steady_state(P.rotors, P.battery, jnp.full(2, 1.0), RHO_WATER_FRESH)
    heat = float(current[0]) ** 2 * c("resistance")
    shaft = float(tau[0] * w[0])
    assert heat / (heat + shaft) > 0.8
    # the ESC limits the current by lowering its duty: the battery supplies only R I^2 + shaft power
    _, _, v_ref = algebraic_steady_speed(RHO_WATER_FRESH, 1.0)
    np.testing.assert_allclose(v_bat, v_ref, rtol=1e-9)
    assert float(v_bat) > 14.0


def test_thrust_at_equal_torque_does_not_depend_on_density():
    for q in (0.02, 0.1, 0.18):
        thrusts = []
        for rho in (RHO_AIR, 500.0, RHO_WATER_FRESH):
            n = np.sqrt(q / (c("cp0") / (2 * np.pi) * rho * c("diameter") ** 5))
            t, q_back = propeller(P.rotors, jnp.full(2, 2 * np.pi * n), rho, 0.0)
            np.testing.assert_allclose(q_back, q, rtol=1e-12)
            thrusts.append(float(t[0]))
        np.testing.assert_allclose(thrusts, thrusts[0], rtol=1e-12)


def test_thrust_falls_with_advance_ratio():
    w = jnp.full(2, 2500.0)
    n, D = 2500.0 / (2 * np.pi), c("diameter")
    t0, _ = propeller(P.rotors, w, RHO_AIR, 0.0)
    t1, _ = propeller(P.rotors, w, RHO_AIR, 0.3 * n * D)
    tz, _ = propeller(P.rotors, w, RHO_AIR, c("j_zero_thrust") * n * D)
    assert float(t1[0]) < float(t0[0]) and abs(float(tz[0])) < 1e-7 * float(t0[0])


def test_max_static_thrust_in_air_against_the_paper():
    # Both rotors at full throttle on the 4S battery (nominal voltage, internal resistance).
    # The paper measured 31.6 N for two. The model is a prediction from datasheet-class
    # estimates (no constant was fitted): it lands at about 15.0 N per rotor, 5 % low,
    # because the battery sags under 90 A. The 10 % bound catches unit or model errors.
    rows = static_table(P.rotors, P.battery, RHO_AIR, [1.0])
    assert rows[0]["total_thrust_N"] == pytest.approx(31.6, rel=0.10)
    assert 25000 < rows[0]["speed_rpm"] < 31000


def _held(gamma, throttle):
    return Controls(wing_angle_rad=jnp.array([gamma, gamma, 0.0]), throttle=jnp.asarray(throttle))


def test_rotor_wrench_is_thrust_at_the_tilted_hub_plus_the_motor_reaction():
    env = make_environment()
    gamma = np.radians(90.0)
    held = _held(gamma, [1.0, 0.0])
    s = types.make_state([0.0, 0.0, 10.0], rotor_speed=(2800.0, 0.0), wing_angle=held.wing_angle_rad)
    wrench, accel, out = rotor_outputs(P, env, s, held, 0.0)
    T = float(out.thrust[0])
    # independent geometry: R1's hub rotated by gamma about the (-y) hinge through W1's hinge point
    hinge, hub0 = np.asarray(P.rotors.hinge_b[0]), np.asarray(P.rotors.hub0_b[0])
    rot = Rotation.from_rotvec(np.array([0.0, -1.0, 0.0]) * gamma)
    hub = hinge + rot.apply(hub0 - hinge)
    axis = rot.apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(axis, [0, 0, 1], atol=1e-12)  # belly-sitter hover: thrust up
    np.testing.assert_allclose(wrench[:3], T * axis, atol=1e-9)
    reaction = -float(P.rotors.spin[0]) * float(out.motor_torque[0]) * axis
    np.testing.assert_allclose(wrench[3:], np.cross(hub, T * axis) + reaction, atol=1e-9)
    assert wrench[3] > 0  # R1 (left) pushing up rolls the vehicle right-wing-down: the paper's T1 a s(gamma1)


def test_partly_immersed_rotor_blends_continuously_between_air_and_water():
    env = make_environment()
    held = _held(0.0, [0.0, 0.0])
    thrust = []
    for z in np.linspace(0.2, -0.2, 81):  # hub height relative to the CG, level attitude
        s = make_state([0.0, 0.0, z - float(P.rotors.hub0_b[0, 2])], rotor_speed=(300.0, 300.0))
        thrust.append(float(rotor_outputs(P, env, s, held, 0.0)[2].thrust[0]))
    thrust = np.array(thrust)
    assert np.all(np.diff(thrust) >= -1e-12)  # more water, more thrust at the same speed
    assert thrust[-1] / thrust[0] == pytest.approx(RHO_WATER_FRESH / RHO_AIR, rel=1e-9)
    assert np.max(np.diff(thrust)) < 0.1 * (thrust[-1] - thrust[0])  # no jump at the surface


def test_hover_thrust_accelerates_the_vehicle_by_its_net_force():
    # High in calm air, wings at 90 deg (rotors up), both rotors at their full-throttle speed.
    w, (thrust, _, _, _) = steady_state(P.rotors, P.battery, jnp.full(2, 1.0), RHO_AIR)
    env = make_environment()
    u = Controls(wing_angle_rad=jnp.array([np.pi / 2, np.pi / 2, 0.0]), throttle=jnp.ones(2))
    s = types.make_state([0.0, 0.0, 50.0], rotor_speed=tuple(np.asarray(w)), wing_angle=u.wing_angle_rad)  # servos there
    # without the wing strips' added mass in air (a thousandth of the wet one, which couples the
    # thrust's pitch moment into the linear accelerations), the vehicle is a rigid body whose CG
    # the tilted wings' masses have moved: Newton for its CG (at rest: a_cg = v' + omega' x r_cg)
    p = load_vehicle(overrides={"added_mass.wing_3d_factor": 0.0})
    p = dataclasses.replace(p, servo_model="ideal")  # the wings held at 90 deg (no hinge accelerations)
    d = state_derivative(p, env, s, u, 0.0)
    r_cg = np.asarray(center_of_mass_b(p, u.wing_angle_rad))
    a_cg = np.asarray(d.velocity_b) + np.cross(np.asarray(d.omega_b), r_cg)
    np.testing.assert_allclose(a_cg, [0.0, 0.0, float(jnp.sum(thrust)) / float(P.mass) - env.gravity], atol=1e-9)
    np.testing.assert_allclose(d.rotor_speed, 0.0, atol=1e-6)  # already at its steady speed
    # counter-rotating: the reaction torques cancel, the thrusts' roll moments cancel
    assert abs(float(d.omega_b[0])) < 1e-9 and abs(float(d.omega_b[2])) < 1e-9


def test_cli_rotor_table(capsys, tmp_path):
    import json

    from zspuffin.app import cli

    assert cli.main(["rotors", "--throttle", "1.0", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "air" in out and "water" in out
    table = json.loads((tmp_path / "r.json").read_text())
    assert table["water"][0]["current_A"] == pytest.approx(c("current_limit"))
    assert cli.main(["rotors", "--throttle", "1.5"]) == 2
