"""Hover control and the tilt-rotor allocation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.components.rotor import steady_state
from zspuffin.control.flight import (HoverController, allocate, hover_inputs, load_flight_config, make_allocation,
                                     throttle_for)
from zspuffin.physics.vehicle import geometry_of
from zspuffin.environment import make_environment
from zspuffin.core.frames import cross
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.sim import rollout
from zspuffin.core.types import make_state

P = load_vehicle()
CFG = load_flight_config()
ALLOC = make_allocation(P, CFG)


def rotor_wrench_by_geometry(thrusts, tilts):
    """[F_x, M_x, M_y, M_z] from the tilted hubs and axes of the vehicle model (cross products)."""
    geo = geometry_of(P, jnp.concatenate([tilts, jnp.zeros(1)]))
    axis_b, hub_b = jnp.stack(geo.rotor_axis, -1), jnp.stack(geo.hub, -1)
    f = thrusts[:, None] * axis_b
    r = P.rotors
    kq = r.cp0 * r.diameter / (2 * np.pi * r.ct0)  # motor torque per thrust at steady speed
    m = jnp.sum(cross(hub_b, f), 0) - jnp.sum((r.spin * kq * thrusts)[:, None] * axis_b, 0)
    return np.asarray(jnp.concatenate([jnp.sum(f, 0)[:1], m]))


@pytest.mark.parametrize("moment", [(0.0, 0.0, 0.0), (0.05, -0.1, 0.2), (-0.2, 0.15, -0.4), (0.3, 0.0, 0.0)])
def test_allocation_reproduces_a_feasible_wrench(moment):
    thrust = 15.0
    t, g, scale = allocate(ALLOC, jnp.asarray(thrust), jnp.asarray(moment))
    assert float(scale) == 1.0
    np.testing.assert_allclose(rotor_wrench_by_geometry(t, g), [thrust, *moment], atol=1e-9)
    assert np.all(np.asarray(t) <= np.asarray(ALLOC.thrust_max)) and np.all(np.abs(np.asarray(g)) <= float(ALLOC.tilt_max))


def within_limits(alloc, t, g):
    assert np.all(np.isfinite(t)) and np.all(np.isfinite(g))
    assert np.all(t >= float(alloc.thrust_min) - 1e-9) and np.all(t <= np.asarray(alloc.thrust_max) + 1e-9)
    assert np.all(np.abs(g) <= float(alloc.tilt_max) + 1e-9)


@pytest.mark.parametrize("thrust,moment", [(15.0, (0.0, 0.0, 5.0)), (15.0, (0.0, 3.0, 0.0)), (25.0, (1.0, 1.0, 1.0))])
def test_allocation_scales_down_moments_that_no_thrust_can_hold(thrust, moment):
    t, g, scale = allocate(ALLOC, jnp.asarray(thrust), jnp.asarray(moment))
    t, g, scale = np.asarray(t), np.asarray(g), float(scale)
    within_limits(ALLOC, t, g)
    assert 0.0 < scale < 1.0
    # the moment keeps its direction, scaled down; the thrust moved at most by the allowed shift
    w = rotor_wrench_by_geometry(jnp.asarray(t), jnp.asarray(g))
    np.testing.assert_allclose(w[1:], scale * np.asarray(moment), atol=1e-9)
    assert abs(w[0] - thrust) <= float(ALLOC.collective_shift) + 1e-9


# (thrust N, moment N m, the limit the rotors meet): a thrust beyond the range, and moments that
# need a rotor below its least thrust, above its most, or a tilt beyond its range at this thrust
SATURATING = [(0.1, (0.0, 0.0, 0.0), "least"), (40.0, (0.0, 0.0, 0.0), "most"), (0.6, (0.0, 0.0, 0.3), "least"),
              (30.0, (0.0, 0.0, 0.3), "most"), (0.6, (0.1, 0.0, 0.0), "tilt"), (0.6, (0.0, 0.1, 0.0), "tilt")]


@pytest.mark.parametrize("thrust,moment,limit", SATURATING)
def test_allocation_keeps_the_moments_and_moves_the_thrust_the_least(thrust, moment, limit):
    """Moments first (a mixer's desaturation): the total thrust moves to the nearest value at
    which the moments fit, so that one rotor ends exactly on the limit it met."""
    t, g, scale = allocate(ALLOC, jnp.asarray(thrust), jnp.asarray(moment))
    t, g, scale = np.asarray(t), np.asarray(g), float(scale)
    within_limits(ALLOC, t, g)
    assert scale == 1.0
    w = rotor_wrench_by_geometry(jnp.asarray(t), jnp.asarray(g))
    np.testing.assert_allclose(w[1:], moment, atol=1e-9)
    if limit == "least":
        assert t.min() == pytest.approx(float(ALLOC.thrust_min), abs=1e-9) and w[0] > thrust
    elif limit == "most":
        assert t.max() == pytest.approx(float(ALLOC.thrust_max[0]), abs=1e-9) and w[0] < thrust
    else:
        assert np.abs(g).max() == pytest.approx(float(ALLOC.tilt_max), abs=1e-9) and w[0] > thrust


@pytest.mark.parametrize("shift", [0.0, 0.5])
def test_allocation_moves_the_thrust_no_more_than_its_limit(shift):
    """With the shift limited (0: thrust first), a moment that needs more is scaled down instead."""
    alloc = dataclasses.replace(ALLOC, collective_shift=jnp.asarray(shift))
    thrust, moment = 1.0, np.array([0.0, 0.0, 0.3])  # needs about 1.4 N more total thrust
    t, g, scale = allocate(alloc, jnp.asarray(thrust), jnp.asarray(moment))
    t, g, scale = np.asarray(t), np.asarray(g), float(scale)
    within_limits(alloc, t, g)
    w = rotor_wrench_by_geometry(jnp.asarray(t), jnp.asarray(g))
    assert 0.0 < scale < 1.0 and abs(w[0] - thrust) <= shift + 1e-9
    np.testing.assert_allclose(w[1:], scale * moment, atol=1e-9)


def test_throttle_map_inverts_the_static_rotor_model():
    duty = float(throttle_for(ALLOC, jnp.asarray(8.0)))
    _, (thrust, _, _, _) = steady_state(P.rotors, P.battery, jnp.full(2, duty), 1.204)
    assert float(thrust[0]) == pytest.approx(8.0, rel=0.01)


def hover_run(wind=0.0, duration=12.0):
    inp = hover_inputs(P, CFG, [0.0], [[0.0, 0.0, 10.0]])
    w, _ = steady_state(P.rotors, P.battery, throttle_for(inp.allocation, jnp.full(2, float(P.mass) * 9.80665 / 2)), 1.204)
    s0 = make_state((0.0, 0.0, 10.0), euler_zxy=(0.0, -np.pi / 2, 0.0), rotor_speed=tuple(np.asarray(w)))
    tr = rollout(P, make_environment(wind_e=(wind, 0.0, 0.0)), s0, HoverController(), inp, duration)
    assert int(tr.status) == 0
    return np.asarray(tr.time), np.asarray(tr.state.position_e) - np.array([0.0, 0.0, 10.0])


def test_hover_holds_position_in_still_air_and_recovers_from_a_gust():
    t, err = hover_run()
    assert np.sqrt(np.mean(np.sum(err**2, -1))) < 0.1  # m RMS over the whole run, start-up included
    for wind in (2.0, -2.0):  # a 2 m/s gust hits the hovering vehicle at t = 0
        t, err = hover_run(wind)
        dist = np.linalg.norm(err, axis=-1)
        assert dist.max() < 1.0
        assert np.sqrt(np.mean(dist[t > t[-1] - 3.0] ** 2)) < 0.1  # back on station


def test_level_flight_holds_altitude_and_airspeed_after_a_disturbance():
    from zspuffin.analysis import trim as trim_mod
    from zspuffin.control.flight import LevelController, level_inputs
    from zspuffin.core.frames import euler_from_quat
    from zspuffin.core.types import replace

    env = make_environment()
    inp = level_inputs(P, CFG, 24.0, altitude=51.0)
    row = trim_mod.trim_level(P, 24.0, env)
    s, u = trim_mod._trim_state(P, 24.0, jnp.asarray(row["x"]))
    s = replace(s, wagner=trim_mod._fixed_point(P, env, s, u, 6))
    # 1 m below the set-point, 2 m/s slow, and a roll-pitch rate kick
    s = replace(s, position_e=jnp.array([0.0, 0.0, 50.0]), velocity_b=s.velocity_b * (22.0 / 24.0),
                omega_b=jnp.array([0.2, 0.1, 0.0]))
    tr = rollout(P, env, s, LevelController(), inp, 15.0)
    assert int(tr.status) == 0
    t = np.asarray(tr.time)
    late = t > 12.0
    z = np.asarray(tr.state.position_e)[:, 2]
    speed = np.linalg.norm(np.asarray(tr.state.velocity_b), axis=-1)
    euler = np.asarray(jax.vmap(euler_from_quat)(tr.state.quat_be))
    assert np.abs(z[late] - 51.0).max() < 0.2
    assert np.abs(speed[late] - 24.0).max() < 0.2
    assert np.abs(euler[late, 0]).max() < np.radians(1.0) and np.abs(euler[late, 2]).max() < np.radians(1.0)


def test_level_flight_pitch_loop_at_its_trim_has_its_margins():
    """The level-flight controller's pitch loop (broken at W3) at its 24 m/s trim: the closed loop
    is stable, with the margins docs/flight.md states (gain 6.1, phase 25 deg at 1.3 Hz, 2026-12-22)
    and no less than a gain margin of 2 (6 dB) and a phase margin of 20 deg."""
    from zspuffin.analysis import trim as trim_mod
    from zspuffin.analysis.margins import loop_margins
    from zspuffin.control.flight import LevelController, level_inputs
    from zspuffin.core.types import replace

    p, env = P, make_environment()
    inp = level_inputs(p, CFG, 24.0, altitude=100.0)
    row = trim_mod.trim_level(p, 24.0, env)
    s, u = trim_mod._trim_state(p, 24.0, jnp.asarray(row["x"]))
    s = replace(s, wagner=trim_mod._fixed_point(p, env, s, u, 6))
    c = LevelController()
    cs = c.init(inp, s)
    np.testing.assert_allclose(c(inp, cs, 0.0, s)[1].wing_angle_rad, u.wing_angle_rad, atol=1e-12)  # at rest there
    m = loop_margins(p, env, c, inp, s, cs, ("wing_angle_rad", 2))
    assert m.spectral_radius < 1.0
    assert m.gain_margin_up > 2.0 and m.phase_margin_deg > 20.0
    assert 0.3 < m.gain_crossover_hz < 5.0


def test_hover_loops_at_rest_have_their_margins():
    """The hover controller at rest 5 m up (in a 2 cm/s breeze: at exactly zero airspeed the
    aerodynamics' |v| has no derivative), broken at one rotor's throttle and at one W1/W2 tilt:
    the margins docs/flight.md states (rotor: gain 7.6, phase 39 deg at 2.4 Hz; tilt: gain 1.44,
    phase 39 deg at 1.6 Hz, 2026-12-22), no less than a gain margin of 4 (rotor) and a phase
    margin of 30 deg. A heading attitude gain of 6 (before 2026-12-22) gave the rotor loop 3 deg."""
    from zspuffin.analysis.margins import loop_margins
    from zspuffin.core.types import complete_state
    from zspuffin.scenarios import _hover_state

    env = make_environment(wind_e=(0.02, 0.0, 0.0))
    inp = hover_inputs(P, CFG, [0.0], [[0.0, 0.0, 5.0]])
    c = HoverController()
    tr = rollout(P, env, complete_state(P, _hover_state(P, env, 5.0)), c, inp, 15.0)
    s, cs = tr.final_state, tr.final_ctrl_state
    assert float(jnp.linalg.norm(s.omega_b)) < 1e-4 and float(jnp.linalg.norm(s.velocity_b)) < 1e-3  # at rest
    rotor = loop_margins(P, env, c, inp, s, cs, ("throttle", 0), t=15.0)
    tilt = loop_margins(P, env, c, inp, s, cs, ("wing_angle_rad", 0), t=15.0)
    print("rotor", rotor, "tilt", tilt)
    assert rotor.spectral_radius < 1.0
    assert rotor.gain_margin_up > 4.0 and rotor.phase_margin_deg > 30.0
    assert tilt.gain_margin_up > 1.3 and tilt.phase_margin_deg > 30.0  # the pitch loop's gain margin is low (docs)


def test_water_exit_from_floating_completes_into_stable_hover():
    from zspuffin.app.runner import run_scenario

    r = run_scenario("water-exit")
    assert r.status == 0
    m = r.metrics
    assert m["floating_submerged_volume_m3"] == pytest.approx(float(P.mass) / 998.2, rel=0.02)
    assert 0 < m["t_exit_start_s"] < m["t_exit_clear_s"] < m["t_vertical_flight_s"] < 6.0
    s = r.final_state
    assert np.linalg.norm(np.asarray(s.omega_b)) < 0.1 and np.linalg.norm(np.asarray(s.velocity_b)) < 0.2
    assert m["final_nose_up_deg"] > 75.0 and m["final_cg_height_m"] > 1.0  # hovering, tail-sitter


def test_water_exit_from_its_back_is_the_mirror_image_and_hovers_turned_round():
    """Both floats are stable (waves can capsize the vehicle after a swim, and it stays on its
    back): from its back the exit tilts W1, W2 the other way and pitches the nose up all the same;
    it reaches vertical flight about as soon as from its belly (measured 2.79 s against 2.69 s) and
    hovers with its belly towards +x instead of -x (the heading turned by pi)."""
    from zspuffin.control.flight import WaterExitController, exit_inputs
    from zspuffin.core.frames import R_from_quat, quat_from_euler
    from zspuffin.scenarios import _floating_state, water_exit_metrics

    env = make_environment()
    out = {}
    for roll in (0.0, np.pi):
        s0 = _floating_state(P, env)
        s0 = dataclasses.replace(s0, quat_be=quat_from_euler(jnp.asarray(roll), jnp.asarray(0.0), jnp.asarray(0.3)))
        tr = rollout(P, env, s0, WaterExitController(), exit_inputs(P, CFG), 8.0)
        assert int(tr.status) == 0
        m = water_exit_metrics(P, env, tr.time, tr.state, tr.controls, tr.final_state)
        R = np.asarray(R_from_quat(tr.final_state.quat_be))
        side = np.asarray(tr.ctrl_states.side)
        tilt = np.asarray(tr.controls.wing_angle_rad)[:, :2]
        out[roll] = (m, R, side, tilt)
    for roll, belly_x in ((0.0, -1.0), (np.pi, 1.0)):
        m, R, side, tilt = out[roll]
        assert m["t_vertical_flight_s"] is not None and m["t_vertical_flight_s"] < 4.0
        assert m["final_nose_up_deg"] > 80.0 and m["final_cg_height_m"] > 1.5
        assert R[0, 2] == pytest.approx(belly_x, abs=0.05)  # the belly's direction (heading 0, or pi)
        assert np.all(side == (1.0 if roll == 0.0 else -1.0))
        assert np.sign(tilt[5:20]).tolist() == [[np.sign(belly_x) * -1.0] * 2] * 15  # W1, W2 tilted for the rotors to point up


def test_water_exit_keeps_its_wings_level_with_differential_thrust():
    """While lifting out (phase 0) a bank (the +y_b wing high) takes throttle off the rotor on
    that wing and adds it on the other, whichever way up the vehicle floats."""
    from zspuffin.control.flight import WaterExitController, exit_inputs
    from zspuffin.core.frames import quat_from_euler
    from zspuffin.core.types import complete_state

    c, inp = WaterExitController(), exit_inputs(P, CFG)
    call = jax.jit(lambda s: c(inp, c.init(inp, s), 1.0, s)[1].throttle)
    hub_y = np.asarray(ALLOC.hub_y)
    for roll0 in (0.0, np.pi):
        level = np.asarray(call(complete_state(P, make_state(euler_zxy=(roll0, 0.0, 0.0)))))
        assert level[0] == pytest.approx(level[1], abs=1e-12)
        for bank in (0.1, -0.1):  # rotation about x_b that lifts the +y_b wing by sin(0.1) (mirrored on its back)
            s = complete_state(P, make_state(euler_zxy=(roll0, 0.0, 0.0)))
            s = dataclasses.replace(s, quat_be=quat_from_euler(jnp.asarray(roll0 + (bank if roll0 == 0.0 else -bank)),
                                                               jnp.asarray(0.0), jnp.asarray(0.0)))
            thr = np.asarray(call(s))
            high = hub_y > 0  # the +y_b wing
            assert (thr[high][0] - thr[~high][0]) * np.sign(bank) < -0.01


def test_the_pitch_up_hands_over_to_hover_leaning_into_a_wind_after_its_wait():
    """The pitch-up back to hover hands over once the nose is within 0.2 rad of vertical below
    hover_speed, or, level_wait after its speed ramp, at any speed with the nose within the hover
    loop's largest lean (max_tilt, 0.5 rad) of vertical: holding a point in a wind takes a lean
    into it, and in gusts over waves (wind campaign seed 96) the pitch-up had hung on nose-up at
    65-75 deg for 26 s. One controller call at the wait's end, 4 m/s, the nose 70 deg up: hover;
    55 deg up (beyond the lean): not yet; 70 deg up before the wait's end: not yet."""
    from zspuffin.control.flight import HOVER_AGAIN, PITCH_UP, TransitionController, transition_inputs
    from zspuffin.core.types import complete_state

    inp = transition_inputs(P, CFG, 24.0, 30.0, start=1.0, pitch_time=4.0, back_start=10.0, back_time=8.0)
    c = TransitionController()
    wait = float(inp.back_time + inp.level_wait)

    @jax.jit
    def phase_after(nose_deg, since):
        up = jnp.radians(nose_deg)
        s = complete_state(P, make_state((0.0, 0.0, 30.0), (0.0, -up, 0.0), velocity_b=(4.0 * jnp.sin(up), 0.0,
                                                                                          4.0 * jnp.cos(up))))
        cs = dataclasses.replace(c.init(inp, s), phase=jnp.asarray(PITCH_UP, jnp.int32), t_phase=jnp.asarray(20.0))
        return c(inp, cs, 20.0 + since, s)[0].phase

    assert int(phase_after(70.0, wait)) == HOVER_AGAIN
    assert int(phase_after(55.0, wait)) == PITCH_UP
    assert int(phase_after(70.0, wait - 1.0)) == PITCH_UP


def test_level_flight_flies_the_airspeed_through_the_wind_it_is_told():
    """The level loops fly the speed through the air they know (``LevelInputs.wind_e``; zero: the
    ground speed, as without an estimator). 24 m/s over the ground in a 5 m/s tail wind is 19 m/s
    through the air: the throttle rises above the trim's; the same in a head wind (29 m/s) falls.
    The supervisor and the transition hand the wind down to the level loops (``with_wind``), which
    is how ``Sensed`` tells them its estimate."""
    from zspuffin.control.flight import LevelController, TransitionController, airspeed, transition_inputs
    from zspuffin.control.supervisor import Supervisor, plan_inputs
    from zspuffin.control.flight import exit_inputs
    from zspuffin.core.types import complete_state

    inp = transition_inputs(P, CFG, 24.0, 30.0, start=1.0, pitch_time=4.0, back_start=10.0, back_time=8.0)
    lv = inp.level
    trim = float(lv.trim_aoa)
    from zspuffin.core.frames import R_from_quat

    s = complete_state(P, make_state((0.0, 0.0, 30.0), (0.0, -trim, 0.0)))
    s = dataclasses.replace(s, velocity_b=R_from_quat(s.quat_be).T @ jnp.asarray([24.0, 0.0, 0.0]))  # level, 24 m/s
    c = LevelController()
    call = jax.jit(lambda w: c(LevelController.with_wind(lv, w), c.init(lv, s), 0.0, s)[1].throttle)
    calm, tail, head = (np.asarray(call(jnp.asarray(w))) for w in ((0.0, 0.0, 0.0), (5.0, 0.0, 0.0), (-5.0, 0.0, 0.0)))
    assert float(airspeed(LevelController.with_wind(lv, jnp.asarray([5.0, 0.0, 0.0])), s)) == pytest.approx(19.0, abs=1e-9)
    assert np.all(tail > calm + 0.2) and np.all(head < calm - 0.2)
    w = jnp.asarray([1.0, -2.0, 0.0])
    assert np.array_equal(np.asarray(TransitionController.with_wind(inp, w).level.wind_e), np.asarray(w))
    sup_in = plan_inputs(exit_inputs(P, CFG), [("hover", 1.0), ("transition", 0.0), ("level-flight", 1.0),
                                               ("transition", 0.0), ("hover", 1.0)], transition=inp)
    assert np.array_equal(np.asarray(Supervisor.with_wind(sup_in, w).transition.level.wind_e), np.asarray(w))


def test_hover_level_hover_transitions_lose_under_2_m_and_end_in_stable_hover():
    from zspuffin.control.flight import TRANSITION_PHASES, TransitionController, transition_inputs
    from zspuffin.core.frames import euler_from_quat
    from zspuffin.scenarios import _hover_state

    env = make_environment()
    inp = transition_inputs(P, CFG, 24.0, 30.0, start=1.0, pitch_time=4.0, back_start=10.0, back_time=8.0)
    tr = rollout(P, env, _hover_state(P, env, 30.0), TransitionController(), inp, 22.0)
    assert int(tr.status) == 0
    t = np.asarray(tr.time)
    z = np.asarray(tr.state.position_e)[:, 2]
    assert z.min() > 30.0 - 2.0  # the bound, over the whole round trip
    phase = np.asarray(tr.ctrl_states.phase)
    assert list(np.unique(phase)) == list(range(len(TRANSITION_PHASES))) and np.all(np.diff(phase) >= 0)
    speed = np.linalg.norm(np.asarray(tr.state.velocity_b), axis=-1)
    nose_up = -np.asarray(jax.vmap(euler_from_quat)(tr.state.quat_be))[:, 1]
    level = np.nonzero(phase == 2)[0]
    assert speed[level[-1]] == pytest.approx(24.0, abs=1.0)  # level flight reached before the pitch-up
    assert nose_up[level[-1]] == pytest.approx(float(inp.level.trim_aoa), abs=0.05)
    wings = np.asarray(tr.controls.wing_angle_rad)
    throttle = np.asarray(tr.controls.throttle)
    for k in (1, 2, 3, 4):  # no command jump at any phase change
        i = np.argmax(phase == k)
        assert np.abs(np.diff(wings[i - 3:i + 3], axis=0)).max() < 0.1, TRANSITION_PHASES[k]
        assert np.abs(np.diff(throttle[i - 3:i + 3], axis=0)).max() < 0.15, TRANSITION_PHASES[k]
    late = t > t[-1] - 1.0  # hovering again: at rest, nose up
    assert np.all(speed[late] < 0.3) and np.all(nose_up[late] > np.radians(80.0))
    assert np.linalg.norm(np.asarray(tr.final_state.omega_b)) < 0.1

