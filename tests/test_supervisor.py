"""The mode supervisor: water entry from hover, and the whole vertical cycle from floating."""

import dataclasses

import jax
import numpy as np
import pytest

from zspuffin.control.flight import exit_inputs, load_flight_config
from zspuffin.core.frames import R_from_quat
from zspuffin.control.supervisor import MODES, Supervisor, mode_log, supervised, supervisor_inputs
from zspuffin.environment import make_environment
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.app.runner import run_scenario
from zspuffin.scenarios import _exit_state, get, shared_template
from zspuffin.sim import rollout


def test_water_entry_from_hover_ends_in_the_water_and_the_supervisor_says_so():
    r = run_scenario("water-entry")
    assert r.status == 0
    m = r.metrics
    steps = [(e["from"], e["to"], e["reason"]) for e in m["mode_log"]]
    assert steps[0][1] == "hover"
    assert [s[1] for s in steps[1:]] == ["water-entry", "water-entry", "floating"]
    assert "rotors off" in steps[2][2] and "under the surface" in steps[3][2]
    assert m["final_mode"] == "floating" and m["t_water_entry_s"] < m["t_floating_s"]
    assert m["final_cg_height_m"] < 0.0
    assert m["final_submerged_volume_m3"] > 0.9 * m["weight_equivalent_volume_m3"]  # in the water, afloat or under
    assert np.all(np.asarray(r.controls.throttle)[np.asarray(r.time) > m["t_floating_s"]] == 0.0)


def test_supervised_cycle_floating_exit_hover_entry_floating():
    p, env = load_vehicle(), make_environment()
    inputs = supervisor_inputs(exit_inputs(p, load_flight_config()), takeoff_time=0.5, hover_time=2.0)
    # padded to the shared structure, as zspuffin reproduce runs a plan (one compiled rollout for every
    # supervised scenario; the same commands as the plan's own inputs, test_scenarios_run_as_one_shared_...)
    inputs, _ = supervised(Supervisor(), inputs, shared_template(p))
    tr = rollout(p, env, _exit_state(p, env), Supervisor(), inputs, 12.0)
    assert int(tr.status) == 0
    log = mode_log(tr.time, tr.ctrl_states)
    changes = [e for e in log[1:] if e["from"] != e["to"]]
    assert [e["to"] for e in changes] == ["water-exit", "hover", "water-entry", "floating"]
    times = [e["time_s"] for e in changes]
    assert times == sorted(times) and times[0] == pytest.approx(0.5, abs=1e-9)
    assert times[2] - times[1] == pytest.approx(2.0, abs=1e-9)  # hovered for the planned time
    assert [e["reason"] for e in changes] == ["planned time over", "vertical flight held", "planned time over",
                                              "CG under the surface"]
    cut = [e for e in log[1:] if e["from"] == e["to"] == "water-entry"]
    assert len(cut) == 1 and times[2] < cut[0]["time_s"] < times[3]  # the rotors cut once, before the splash


def test_plans_the_supervisor_cannot_fly_are_refused_with_the_step_named():
    from zspuffin.control.supervisor import plan_inputs

    ex = exit_inputs(load_vehicle(), load_flight_config())
    with pytest.raises(ValueError, match="unknown mode 'gliding'"):
        plan_inputs(ex, [("hover", 1.0), ("gliding", 1.0)])
    with pytest.raises(ValueError, match="step 1: floating cannot follow hover"):
        plan_inputs(ex, [("hover", 1.0), ("floating", 1.0)])
    with pytest.raises(ValueError, match="step 1 .transition.: no controller inputs"):
        plan_inputs(ex, [("hover", 1.0), ("transition", 0.0), ("level-flight", 1.0)])
    with pytest.raises(ValueError, match="for hover steps only"):
        plan_inputs(ex, [("floating", 1.0, (0.0, 0.0, 1.0))])
    with pytest.raises(ValueError, match="must be >= 0 s"):
        plan_inputs(ex, [("floating", -1.0)])
    fake = object()  # transition inputs are not looked at by the checks below
    with pytest.raises(ValueError, match="step 3 .transition.: after level-flight it must lead to hover"):
        plan_inputs(ex, [("hover", 1.0), ("transition", 0.0), ("level-flight", 1.0), ("transition", 0.0),
                         ("level-flight", 1.0)], transition=fake)
    with pytest.raises(ValueError, match="plan step 0 .level-flight.: a plan starts"):
        plan_inputs(ex, [("level-flight", 1.0), ("transition", 0.0), ("hover", 1.0)], transition=fake)
    with pytest.raises(ValueError, match="step 1 .transition.: after hover it must lead to level-flight"):
        plan_inputs(ex, [("hover", 1.0), ("transition", 0.0), ("hover", 1.0)], transition=fake)


def test_blueprint_mission_flies_every_mode_in_order_and_ends_hovering():
    from zspuffin.scenarios import BLUEPRINT_PLAN

    r = run_scenario("blueprint", shared=shared_template)  # as zspuffin reproduce runs it
    assert r.status == 0 and r.settings["shared_rollout"]
    m = r.metrics
    changes = [e for e in m["mode_log"][1:] if e["from"] != e["to"]]
    assert [e["to"] for e in changes] == [s[0] for s in BLUEPRINT_PLAN[1:]]
    assert m["mission_complete"] is True
    assert set(MODES) - {"vectored-swimming"} <= {k[2:-2].replace("_", "-") for k in m if k.startswith("t_")}
    assert m["t_level_flight_s"] < m["t_water_entry_s"] < m["t_flapping_swimming_s"] < m["t_water_exit_s"]
    z = np.asarray(r.states.position_e)[:, 2]
    level = np.asarray(r.ctrl_states.mode) == MODES.index("level-flight")
    assert np.abs(z[level] - 10.0).max() < 2.0  # the aerial leg at its altitude
    swim = np.asarray(r.ctrl_states.mode) == MODES.index("flapping-swimming")
    assert np.all(z[swim] < 0.1) and np.ptp(np.asarray(r.states.position_e)[swim, 0]) > 0.5  # swims at the surface
    assert m["final_cg_height_m"] > 3.0  # climbed away


def test_a_head_wind_does_not_hold_the_pitch_over_short_of_level_flight():
    # the pitch-over hands over at 80 % of the trim speed over ground; a 4 m/s head wind keeps the
    # vehicle below that for good (2 m/s did with the lifting line of separate roots; with the
    # fuselage carrying the lift, 2 m/s reaches it at 8.8 s and 3 m/s does not), so level flight
    # takes over level_wait s after the ramp anyway
    r = run_scenario("blueprint", duration=16.0, overrides=["env.wind_e=[-4.0, 0.0, 0.0]"], shared=shared_template)
    assert r.status == 0 and r.settings["shared_rollout"]  # (the compiled rollout of the blueprint test)
    assert r.metrics["t_level_flight_s"] == pytest.approx(4.0 + 4.0 + 2.0, abs=0.02)  # start, ramp, wait
    level = np.asarray(r.ctrl_states.mode) == MODES.index("level-flight")
    speed = np.linalg.norm(np.asarray(r.states.velocity_b)[level], axis=-1)
    assert speed[-1] > speed[0] + 1.0  # the level loop accelerates towards the trim speed
    assert np.abs(np.asarray(r.states.position_e)[level, 2] - 10.0).max() < 2.0  # at the leg's altitude


def test_state_source_switch_runs_the_controller_on_the_sensed_estimate():
    from zspuffin.app.runner import ConfigError

    r = run_scenario("drop", duration=0.3, overrides=["sim.state=sensed", "sim.sensor_seed=3"])
    assert r.status == 0 and r.settings["state_source"] == "sensed"
    est = np.asarray(r.ctrl_states.estimate.position_e)
    true = np.asarray(r.states.position_e)
    # an estimate, not the truth (sensor noise and offsets), and a sane one
    assert est.shape == true.shape and np.all(np.isfinite(est)) and 0 < np.abs(est - true).max() < 15.0
    with pytest.raises(ConfigError, match="sim.sensor_seed: only used with sim.state=sensed"):
        run_scenario("drop", duration=0.3, overrides=["sim.sensor_seed=3"])
    with pytest.raises(ConfigError, match="expected one of true, sensed"):
        run_scenario("drop", duration=0.3, overrides=["sim.state=estimated"])
    # the documented default spelled out (a bare true reads as a TOML boolean) is the true state
    assert run_scenario("drop", duration=0.3, overrides=["sim.state=true"]).settings["state_source"] == "true"


def test_a_plan_with_vectored_swimming_runs_the_pilot_profile_from_the_step_start():
    from zspuffin.control.supervisor import plan_inputs
    from zspuffin.control.vectored import vectored_inputs
    from zspuffin.scenarios import VECTORED, _floating_state, vectored_profile

    p, env = load_vehicle(), make_environment()
    plan = [("floating", 0.5), ("vectored-swimming", 3.0), ("floating", 0.0)]
    inputs = plan_inputs(exit_inputs(p, load_flight_config()), plan, vectored=vectored_inputs(VECTORED, vectored_profile(p)))
    tr = rollout(p, env, _floating_state(p, env), Supervisor(), inputs, 4.5)
    assert int(tr.status) == 0
    changes = [(e["to"], e["time_s"]) for e in mode_log(tr.time, tr.ctrl_states)[1:]]
    assert [c[0] for c in changes] == ["vectored-swimming", "floating"]
    assert changes[0][1] == pytest.approx(0.5, abs=1e-9) and changes[1][1] == pytest.approx(3.5, abs=1e-9)
    t = np.asarray(tr.time)
    thr = np.asarray(tr.controls.throttle)
    swim = (t > 0.5) & (t < 3.5)
    assert np.all(thr[~swim] < 1e-9) and thr[swim].max() > 0.05  # rotors only while swimming
    # the pilot profile starts from its own t = 0 at the step's start: zero throttle there
    assert thr[np.argmax(t > 0.5)].max() < 0.05
    z = np.asarray(tr.state.position_e)[:, 2]
    x = np.asarray(tr.state.position_e)[:, 0]
    assert z[swim].min() < -0.1 and x[-1] - x[0] > 0.3  # dived and moved forward


@pytest.mark.parametrize("name, overrides", [("water-exit", []), ("vectored-propulsion", []), ("flapping-yaw-x1", []),
                                             ("water-entry", []), ("drop", []),
                                             ("flapping-test2", ["sim.precision=float32"])])
def test_scenarios_run_as_one_shared_supervisor_give_their_own_controllers_results(name, overrides):
    # reproduce runs every controlled scenario as a Supervisor with inputs of one structure (one
    # compiled rollout); the commands must be the scenario's own controller's (over two chunks:
    # the controller state carried from one to the next)
    from zspuffin.scenarios import shared_template

    duration = 1.0 if overrides else 3.0
    own = run_scenario(name, duration=duration, overrides=overrides)
    shared = run_scenario(name, duration=duration, overrides=overrides, shared=shared_template)
    assert shared.settings["shared_rollout"] and not own.settings["shared_rollout"]
    assert shared.status == own.status == 0
    for a, b in zip(jax.tree.leaves((own.states, own.controls)), jax.tree.leaves((shared.states, shared.controls))):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    assert jax.tree.structure(shared.ctrl_states) == jax.tree.structure(own.ctrl_states)  # the scenario's own states
    assert shared.metrics.keys() == own.metrics.keys()


def test_controllers_or_inputs_unlike_the_shared_structure_are_not_shared():
    from zspuffin.control.gaits import CPGController, cpg_inputs
    from zspuffin.control.supervisor import can_supervise, supervised
    from zspuffin.scenarios import CPG, CPG_TRANSITIONS, shared_template
    from zspuffin.sim import Hold
    from zspuffin.core.types import zero_controls

    template = shared_template(load_vehicle())
    held = supervised(Hold(), zero_controls(), template)  # zero controls held: the floating mode
    assert held is not None and int(held[0].plan_modes[0]) == MODES.index("floating") and held[1](None) == ()
    throttled = zero_controls()
    throttled = dataclasses.replace(throttled, throttle=throttled.throttle + 0.3)
    assert supervised(Hold(), throttled, template) is None  # other held commands: no mode commands them
    short = cpg_inputs(CPG, ((0.0, "forward"),))  # a schedule of another length than the template's
    assert supervised(CPGController(CPG.period_s), short, template) is None
    assert supervised(CPGController(0.02), cpg_inputs(CPG, ((0.0, "forward"),), length=len(CPG_TRANSITIONS)),
                      template) is None  # another rate than the supervisor's
    inputs, own = supervised(CPGController(CPG.period_s), cpg_inputs(CPG, ((0.0, "roll"),), length=len(CPG_TRANSITIONS)),
                             template)
    assert int(inputs.plan_length) == 1 and inputs.plan_modes.shape == template.plan_modes.shape
    # the runner runs a scenario as it is when the supervisor cannot take its rate, or when no
    # template can be made for the vehicle (here: too heavy a battery to trim level flight)
    assert not can_supervise(CPGController(CPG.period_s), 0.02) and can_supervise(CPGController(CPG.period_s), 0.01)
    r = run_scenario("vectored-propulsion", duration=0.3, overrides=["sim.ctrl_dt=0.02"], shared=shared_template)
    assert r.status == 0 and not r.settings["shared_rollout"]
    r = run_scenario("flapping-test1", duration=0.3, overrides=["mass.battery.mass=1.5"], shared=shared_template)
    assert r.status == 0 and not r.settings["shared_rollout"]


@pytest.mark.parametrize("axis,kick", [(0, 1e-2), (2, 1e-3)])
def test_the_blueprint_back_transition_survives_a_small_rate_disturbance(axis, kick):
    """A roll- or yaw-rate kick of 1e-3-1e-2 rad/s at take-off (the mission is symmetric: without
    one its lateral motion is round-off) must not grow into a lateral departure in the pitch-up
    from level flight: the rotors keep their differential thrust at the thrust floor (the
    allocation moves the total thrust, control/flight.allocate) and a differential tilt is not
    taken for a rotor moment at speed (it also turns the wings). Before both, such kicks grew at
    about 10/s into metres and crashed the vehicle into the water."""

    p, env = load_vehicle(), make_environment()
    sc = get("blueprint")
    s0 = sc.initial_state(p, env)
    s0 = dataclasses.replace(s0, omega_b=s0.omega_b.at[axis].add(kick))
    tr = rollout(p, env, s0, sc.controller, shared_template(p), 24.0)
    assert int(tr.status) == 0
    t = np.asarray(tr.time)
    mode = np.asarray(tr.ctrl_states.mode)
    up = (t > 12.0) & (mode == MODES.index("transition"))
    assert up.sum() > 300  # the pitch-up was flown (several seconds)
    y = np.asarray(tr.state.position_e)[:, 1]
    assert np.abs(y[up]).max() < 1.5
    end = tr.final_state
    nose_up = np.degrees(np.arcsin(float(R_from_quat(end.quat_be)[2, 0])))
    assert mode[-1] == MODES.index("hover") and nose_up > 75.0 and float(end.position_e[2]) > 8.0


def test_a_level_leg_going_wrong_is_aborted_into_the_pitch_up_and_hover():
    """A level leg below its abort height (here set above the leg's 10 m, so that it is below it
    from the start) ends at once: the transition after it (the pitch-up back to hover) begins with
    the reason logged, well before the leg's planned 6 s, and the vehicle ends hovering. Flown on
    the shared supervisor structure (the blueprint's compiled rollout)."""
    from zspuffin.control.flight import transition_inputs
    from zspuffin.control.supervisor import plan_inputs
    from zspuffin.scenarios import BLUEPRINT_ALTITUDE_M, BLUEPRINT_SPEED_MPS

    p, env = load_vehicle(), make_environment()
    cfg = load_flight_config()
    plan = [("hover", 4.0, (0.0, 0.0, BLUEPRINT_ALTITUDE_M)), ("transition", 0.0), ("level-flight", 6.0),
            ("transition", 0.0), ("hover", 4.0)]
    inputs = plan_inputs(exit_inputs(p, cfg), plan, abort_height=BLUEPRINT_ALTITUDE_M + 2.0,
                         transition=transition_inputs(p, cfg, BLUEPRINT_SPEED_MPS, BLUEPRINT_ALTITUDE_M))
    inputs, _ = supervised(Supervisor(), inputs, shared_template(p))
    tr = rollout(p, env, get("blueprint").initial_state(p, env), Supervisor(), inputs, 24.0)
    assert int(tr.status) == 0
    changes = [e for e in mode_log(tr.time, tr.ctrl_states)[1:] if e["from"] != e["to"]]
    assert [e["to"] for e in changes] == ["transition", "level-flight", "transition", "hover"]
    level, back = changes[1], changes[2]
    assert back["reason"] == "aborted: below the abort height"
    assert back["time_s"] - level["time_s"] < 0.05  # at once, not after the planned 6 s
    R = R_from_quat(tr.final_state.quat_be)
    assert float(R[2, 0]) > np.cos(np.radians(15.0))  # nose up: hovering again
    assert float(np.linalg.norm(tr.final_state.velocity_b)) < 1.0 and float(tr.final_state.position_e[2]) > 3.0


def test_a_lost_water_exit_cuts_the_rotors_and_begins_again():
    """One supervisor call in a water exit that hover control has taken over (exit phase 1), the
    nose back down to 10 deg with the CG 0.2 m up (as in 5 m/s of cross wind over waves): the exit
    starts again from its first phase with the throttle ramp exit_retry_wait s away (rotors off
    now), counted and logged; with the nose up at the same height nothing happens."""
    import jax.numpy as jnp

    from zspuffin.control.supervisor import EXIT_RETRY_WAIT_S, WATER_EXIT, plan_inputs
    from zspuffin.core.types import complete_state, make_state, replace

    p, cfg = load_vehicle(), load_flight_config()
    inputs = plan_inputs(exit_inputs(p, cfg), [("floating", 1.0), ("water-exit", 0.0), ("hover", 2.0)])
    sup = Supervisor()
    call = jax.jit(lambda cs, t, s: sup(inputs, cs, t, s))

    def at(nose_deg):
        s = complete_state(p, make_state((0.0, 0.0, 0.2), (0.0, -np.radians(nose_deg), 0.0)))
        cs = sup.init(inputs, s)
        cs = replace(cs, step=jnp.asarray(1, jnp.int32), mode=jnp.asarray(WATER_EXIT, jnp.int32),
                     exit=replace(cs.exit, phase=jnp.asarray(1, jnp.int32)))
        return call(cs, 20.0, s)

    cs, u = at(10.0)
    assert int(cs.retries) == 1 and int(cs.exit.phase) == 0 and int(cs.mode) == WATER_EXIT
    assert float(cs.exit.t_start) == pytest.approx(20.0 + EXIT_RETRY_WAIT_S)
    assert np.all(np.asarray(u.throttle) == 0.0)
    log = mode_log(np.array([19.99, 20.0]), jax.tree.map(lambda a, b: np.stack([a, b]), sup.init(inputs, complete_state(
        p, make_state((0.0, 0.0, 0.2)))), cs))
    assert log[-1]["reason"] == "water exit lost: rotors off, retried"
    cs, u = at(80.0)
    assert int(cs.retries) == 0 and int(cs.exit.phase) == 1


def test_vertical_flight_is_judged_on_the_thrust_axis_hover_control_asks_for():
    """Holding its point in a wind the hover loop leans the vehicle into it (14-17 deg in 5 m/s):
    the water exit's vertical flight is the nose within the tolerance of the thrust axis the loop
    asks for. The nose 70 deg up counts with that axis asked for, and not with the vertical asked for."""
    import jax.numpy as jnp

    from zspuffin.control.supervisor import WATER_EXIT, plan_inputs
    from zspuffin.core.types import complete_state, make_state, replace

    p, cfg = load_vehicle(), load_flight_config()
    inputs = plan_inputs(exit_inputs(p, cfg), [("floating", 1.0), ("water-exit", 0.0), ("hover", 2.0)])
    sup = Supervisor()
    call = jax.jit(lambda cs, t, s: sup(inputs, cs, t, s))
    up = np.radians(70.0)
    s = complete_state(p, make_state((0.0, 0.0, 3.0), (0.0, -up, 0.0)))
    for asked, counts in (((np.cos(up), 0.0, np.sin(up)), True), ((0.0, 0.0, 1.0), False)):
        cs = sup.init(inputs, s)
        cs = replace(cs, step=jnp.asarray(1, jnp.int32), mode=jnp.asarray(WATER_EXIT, jnp.int32),
                     exit=replace(cs.exit, phase=jnp.asarray(1, jnp.int32),
                                  hover=replace(cs.exit.hover, thrust_axis=jnp.asarray(asked))))
        out, _ = call(cs, 20.0, s)
        assert (float(out.t_vertical) == 20.0) == counts and np.isnan(float(out.t_vertical)) != counts


def test_every_shipped_scenario_reruns_bit_for_bit_in_float32():
    """Determinism in float32: each default scenario of ``zspuffin reproduce`` run twice (0.5 s, the
    shared rollout of the float32 test above) gives the same states, commands and controller states
    to the last bit."""
    from zspuffin.app import reproduce as rp
    from zspuffin.scenarios import shared_template

    for name in rp.default_scenarios():
        a, b = (run_scenario(name, duration=0.5, overrides=["sim.precision=float32"], shared=shared_template)
                for _ in range(2))
        assert a.status == b.status == 0, name
        leaves = lambda r: jax.tree.leaves((r.time, r.states, r.controls, r.ctrl_states))
        assert np.asarray(a.states.position_e).dtype == np.float32
        for x, y in zip(leaves(a), leaves(b), strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True), name
