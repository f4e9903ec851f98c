"""Underwater vectored propulsion: the mixer's limits and signs, the command profile, the scenario."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.control.gaits import ControllerFileError
from zspuffin.control.vectored import (CommandProfile, load_vectored_config, make_profile, mix, sanitize_command,
                                       vectored_config_from_dict)
from zspuffin.physics.vehicle import geometry_of
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.app.runner import run_scenario

CFG = load_vectored_config()
M = CFG.mixer()
V = CFG.values


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


def test_mixer_output_stays_within_its_limits_for_any_input():
    rng = np.random.default_rng(0)
    cmds = rng.uniform(-5.0, 5.0, (4000, 4))
    cmds[::7, 0] = np.nan
    cmds[::11, 1] = np.inf
    cmds[::13, 2] = -np.inf
    cmds[::17, 3] = np.nan
    cmds[::5] = np.clip(cmds[::5], -1, 1)  # plenty inside the stick ranges too
    u = jax.jit(lambda c: mix(M, c))(jnp.asarray(cmds))
    duty, wing = np.asarray(u.throttle), np.asarray(u.wing_angle_rad)
    assert np.all(np.isfinite(duty)) and np.all(np.isfinite(wing))
    assert np.all((duty >= V["min_throttle"]) & (duty <= V["max_throttle"]))
    assert np.all(np.abs(wing[:, :2] - V["neutral_tilt"]) <= V["max_tilt"] + 1e-12)
    assert np.all(np.abs(wing[:, 2]) <= V["max_elevator"] + 1e-12)


def test_zero_and_nan_commands_give_the_neutral_outputs():
    neutral = np.array([V["neutral_tilt"], V["neutral_tilt"], 0.0])
    for c in ([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan] * 4):
        u = mix(M, jnp.asarray(c))
        np.testing.assert_array_equal(np.asarray(u.throttle), [V["min_throttle"]] * 2)
        np.testing.assert_allclose(np.asarray(u.wing_angle_rad), neutral, atol=0)
    # out of range clips to the stick end; NaN in one channel leaves the others alone
    np.testing.assert_array_equal(np.asarray(sanitize_command(jnp.asarray([2.0, -3.0, np.nan, np.inf]))),
                                  [1.0, -1.0, 0.0, 1.0])


def _rotate_minus_y(v, g):
    # rotation by g about -y_b: takes +x_b towards +z_b (the vehicle file's positive wing angle)
    return np.array([v[0] * np.cos(g) - v[2] * np.sin(g), v[1], v[0] * np.sin(g) + v[2] * np.cos(g)])


def _rotor_wrench(p, u, thrust_full=10.0):
    """Body force and moment (about the CG) of the rotors, from the mixer outputs alone:
    thrust T_i = thrust_full (duty_i / throttle_scale)^2 along (cos g_i, 0, sin g_i) at the hub,
    the hub swung about the wing's hinge by g_i."""
    duty, wing = np.asarray(u.throttle), np.asarray(u.wing_angle_rad)
    hub0, hinge = np.asarray(p.rotors.hub0_b), np.asarray(p.rotors.hinge_b)
    force, moment = np.zeros(3), np.zeros(3)
    for i in range(2):
        g = wing[i]
        a = np.array([np.cos(g), 0.0, np.sin(g)])
        r = hinge[i] + _rotate_minus_y(hub0[i] - hinge[i], g)
        f = thrust_full * (duty[i] / V["throttle_scale"]) ** 2 * a
        force += f
        moment += np.cross(r, f)
    return force, moment


def test_the_thrust_axes_are_those_the_wrench_check_assumes(vehicle):
    u = mix(M, jnp.asarray([0.7, 0.4, 0.3, -0.5]))
    g = np.asarray(u.wing_angle_rad)[:2]
    held = geometry_of(vehicle, u.wing_angle_rad)
    np.testing.assert_allclose(np.asarray(jnp.stack(held.rotor_axis, -1)), np.stack([np.cos(g), 0 * g, np.sin(g)], 1), atol=1e-12)
    hub = [_rotate_minus_y(h0 - hg, gi) + hg for h0, hg, gi in
           zip(np.asarray(vehicle.rotors.hub0_b), np.asarray(vehicle.rotors.hinge_b), g)]
    np.testing.assert_allclose(np.asarray(jnp.stack(held.hub, -1)), np.stack(hub), atol=1e-12)


@pytest.mark.parametrize("axis, channel", [(0, 3), (1, 1), (2, 2)])  # roll -> M_x, pitch -> M_y, yaw -> M_z
def test_the_commanded_moment_has_the_commanded_sign(vehicle, axis, channel):
    base = np.array([0.6, 0.0, 0.0, 0.0])
    _, m0 = _rotor_wrench(vehicle, mix(M, jnp.asarray(base)))
    for s in (-0.5, 0.5, 1.0):
        c = base.copy()
        c[channel] = s
        _, m = _rotor_wrench(vehicle, mix(M, jnp.asarray(c)))
        dm = m - m0
        assert np.sign(dm[axis]) == np.sign(s), (axis, s, dm)
        assert abs(dm[axis]) > 0.5 * np.abs(np.delete(dm, axis)).max(), (axis, s, dm)


def test_the_elevator_adds_to_the_commanded_pitch_moment(vehicle):
    # W3 as a flat plate in a flow from ahead (body moving +x): normal force along the plate
    # normal n = (-sin d, 0, cos d), proportional to sin d, at W3's hinge behind the CG
    w3 = np.asarray(vehicle.wings.hinge_b)[np.asarray(vehicle.wings.part) == 2][0]
    assert w3[0] < 0
    for s in (-1.0, -0.3, 0.3, 1.0):
        d = float(mix(M, jnp.asarray([0.5, s, 0.0, 0.0])).wing_angle_rad[2])
        f = np.sin(d) * np.array([-np.sin(d), 0.0, np.cos(d)])
        assert np.sign(np.cross(w3, f)[1]) == np.sign(s)


def test_zero_thrust_differential_needs_no_throttle_to_yaw(vehicle):
    # at zero throttle a yaw command still runs one rotor (the other stays at the duty floor)
    u = mix(M, jnp.asarray([0.0, 0.0, 1.0, 0.0]))
    np.testing.assert_allclose(np.asarray(u.throttle), [V["min_throttle"], V["yaw_differential"]])
    assert _rotor_wrench(vehicle, u)[1][2] > 0


def test_profile_interpolates_linearly_and_holds_its_ends():
    prof = make_profile([(1.0, (0.0, 0.0, 0.0)), (2.0, (1.0, -1.0, 0.5, 0.2)), (4.0, (0.5, 1.0, 0.5, 0.2))])
    at = jax.jit(lambda t: prof.at(t))
    np.testing.assert_allclose(np.asarray(at(0.0)), [0, 0, 0, 0])
    np.testing.assert_allclose(np.asarray(at(1.5)), [0.5, -0.5, 0.25, 0.1])
    np.testing.assert_allclose(np.asarray(at(2.0)), [1.0, -1.0, 0.5, 0.2])
    np.testing.assert_allclose(np.asarray(at(3.5)), [0.625, 0.5, 0.5, 0.2])
    np.testing.assert_allclose(np.asarray(at(9.0)), [0.5, 1.0, 0.5, 0.2])
    assert isinstance(prof, CommandProfile) and prof.command.shape == (3, 4)
    for bad in ([], [(1.0, (0, 0, 0)), (1.0, (1, 0, 0))], [(0.0, (0, 0))], [(0.0, (math.nan, 0, 0))],
                [(math.inf, (0, 0, 0))]):
        with pytest.raises(ValueError):
            make_profile(bad)


def _raw():
    import tomllib
    from zspuffin.control.vectored import default_vectored_path
    return tomllib.loads(default_vectored_path().read_text())


@pytest.mark.parametrize("edit, field, reason", [
    (lambda r: r["gains"].pop("tilt_per_pitch"), "gains.tilt_per_pitch", "missing"),
    (lambda r: r["limits"]["max_tilt"].update(unit="deg"), "limits.max_tilt", "unit"),
    (lambda r: r["limits"]["max_throttle"].update(value=0.0), "limits.max_throttle", "> limits.min_throttle"),
    (lambda r: r["gains"]["yaw_differential"].update(value=-0.1), "gains.yaw_differential", ">= 0"),
    (lambda r: r["gains"].update(extra={"value": 1.0, "unit": "-", "source": "estimate"}), "gains.extra", "unknown"),
])
def test_a_broken_controller_file_names_file_field_and_reason(edit, field, reason):
    raw = _raw()
    edit(raw)
    with pytest.raises(ControllerFileError) as e:
        vectored_config_from_dict(raw, "mixer.toml")
    assert e.value.file == "mixer.toml" and e.value.field == field and reason in e.value.reason


def test_every_value_of_the_shipped_file_is_sourced():
    raw = _raw()
    for sec in ("controller", "limits", "gains"):
        for key, entry in raw[sec].items():
            assert entry["source"] in ("paper", "estimate"), key
            assert entry["source"] == "paper" or entry.get("note"), f"{sec}.{key}: an estimate needs its reasoning"


def test_scenario_swims_forward_under_water_with_finite_metrics():
    r = run_scenario("vectored-propulsion", duration=2.0)
    assert r.status == 0
    m = r.metrics
    for k in ("mean_speed_mps", "pitch_range_deg", "roll_range_deg", "roll_mean_deg", "pitch_mean_deg", "distance_m"):
        assert math.isfinite(m[k]), k
    assert m["steady_window_s"] == pytest.approx([1.0, 2.0])  # a short run: its second half
    x, z = np.asarray(r.states.position_e)[:, 0], np.asarray(r.states.position_e)[:, 2]
    assert x[-1] > x[0] + 0.5 and np.all(np.diff(x[50:]) > 0)  # once the rotors are up, always forward
    # under water over the steady part: the CG 0.1 m down puts the whole hull (about 50 mm high) under
    assert z[-1] < -0.1 and m["max_cg_height_m"] < -0.1
    assert m["mean_speed_mps"] > 0.1
    duty = np.asarray(r.controls.throttle)
    assert np.all(duty <= V["max_throttle"]) and duty.max() > 0
    assert r.report is not None and "pilot_throttle" in r.report.columns
