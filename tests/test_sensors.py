"""Sensors, estimator and the true/sensed switch (control/sensors.py), against independent answers:
rigid-body kinematics, the chi-square and sample-variance distributions, and closed-form geometry."""

import copy
import dataclasses
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.control.sensors import (Sensed, SensorFileError, estimate_state, estimator_init, gravity_b,
                                      load_sensors, noise_free, sensed_inputs, sensor_init, sensor_step,
                                      sensors_from_dict, specific_force, default_sensor_path)
from zspuffin.environment import make_environment, regular_wave, surface_elevation
from zspuffin.core.frames import quat_from_R, R_from_quat, R_zxy, quat_from_euler
from zspuffin.sim import Hold, to_dtype
from zspuffin.core.types import Controls, make_state, replace

SP = load_sensors()
SP0 = noise_free(SP)
ENV = make_environment()
G = float(ENV.gravity)
RATE = 100.0  # Hz, the calls of the statistics runs
KEY = jax.random.PRNGKey(7)


def at_rest(state, env=ENV):
    """Specific force of a vehicle at rest: -g in body axes."""
    return -gravity_b(state.quat_be, env.gravity)


N = 6000  # calls of every scan below (one length, so that they share one compilation)
T = np.arange(N) / RATE


@jax.jit
def simulate(params, key, states, est0):
    """N calls at RATE on the given per-call states (held at rest: f = -g): per call the sensor
    state, the measurements and the estimator state."""
    def body(carry, xs):
        ss, est = carry
        state, t = xs
        ss, m = sensor_step(params, ss, state, at_rest(state), ENV, t)
        est, _ = estimate_state(params, est, m, ENV, 1.0 / RATE, state)
        return (ss, est), (ss, m, est)

    _, out = jax.lax.scan(body, (sensor_init(params, key), est0), (states, jnp.asarray(T)))
    return out


def held(state):
    """The state repeated for the N calls."""
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (N,) + a.shape), state)


def record(params, state, est0=None):
    """(sensor states, measurements, estimator states) of N calls on a vehicle held in ``state``."""
    return simulate(params, KEY, held(state), estimator_init(params, state) if est0 is None else est0)


one_step = jax.jit(sensor_step)


def chi2_ok(samples, sigma, n_sigma=5.0):
    """Sample variance within n_sigma of sigma^2: (N-1) s^2 / sigma^2 ~ chi2(N-1), std sqrt(2 (N-1))."""
    n = samples.shape[0]
    ratio = np.var(samples, axis=0, ddof=1) / sigma**2
    return np.all(np.abs(ratio - 1) < n_sigma * math.sqrt(2 / (n - 1))), ratio


# --------------------------------------------------------------------------- IMU
def test_specific_force_of_a_level_vehicle_at_rest_is_plus_g_and_of_a_steady_turn_adds_the_centripetal_term():
    level = make_state()
    np.testing.assert_allclose(at_rest(level), [0.0, 0.0, G], atol=1e-15)
    # a tilted vehicle at rest: f_b = R^T (0, 0, g), R from the paper's ZXY formula (not the quaternion)
    ang = (0.3, -0.2, 0.5)
    tilted = make_state(euler_zxy=ang)
    np.testing.assert_allclose(at_rest(tilted), np.asarray(R_zxy(*ang)).T @ [0, 0, G], atol=1e-14)
    # level circle to the left at speed V and yaw rate r: v_b constant, so a_b = omega x v = (0, r V, 0)
    V, r = 12.0, 0.4
    turn = make_state(velocity_b=(V, 0.0, 0.0), omega_b=(0.0, 0.0, r))
    deriv = replace(turn, velocity_b=jnp.zeros(3))  # only velocity_b of the derivative is read
    np.testing.assert_allclose(specific_force(turn, deriv, ENV), [0.0, r * V, G], atol=1e-14)


def test_imu_at_rest_reads_bias_plus_white_noise_of_the_configured_std():
    sp = replace(SP, gyro_bias_walk=jnp.zeros(()), accel_bias_walk=jnp.zeros(()))
    n = N
    ss, m, _ = record(sp, make_state())
    gyro, acc = np.asarray(m.gyro_b), np.asarray(m.accel_b)
    b_g, b_a = np.asarray(ss.gyro_bias[0]), np.asarray(ss.accel_bias[0])
    assert np.all(np.asarray(ss.gyro_bias) == b_g)  # no walk: constant bias
    sig_g = float(SP.gyro_noise_density) * math.sqrt(float(SP.gyro_rate))
    sig_a = float(SP.accel_noise_density) * math.sqrt(float(SP.accel_rate))
    # mean = true value + bias, within 5 standard errors
    assert np.all(np.abs(gyro.mean(0) - b_g) < 5 * sig_g / math.sqrt(n))
    assert np.all(np.abs(acc.mean(0) - b_a - [0, 0, G]) < 5 * sig_a / math.sqrt(n))
    ok_g, ratio_g = chi2_ok(gyro, sig_g)
    ok_a, ratio_a = chi2_ok(acc, sig_a)
    assert ok_g and ok_a, (ratio_g, ratio_a)
    # the turn-on biases are draws of the configured std (8 numbers: only sanity-level)
    assert np.all(np.abs(b_g) < 5 * float(SP.gyro_bias_std)) and np.any(b_g != 0)


def test_random_walk_bias_variance_grows_linearly_in_time_whatever_the_call_rate():
    # 2000 independent sensors, gyro and accelerometer bias walk only; gyro sampled at 100 Hz but
    # called at 10 Hz (each call advances the walk by ten periods), accelerometer at 10 Hz
    sp = replace(SP0, gyro_bias_walk=SP.gyro_bias_walk, accel_bias_walk=SP.accel_bias_walk,
                 accel_rate=jnp.asarray(10.0, jnp.float64))
    m_chains, calls = 2000, 161
    state = make_state()

    def chain(key):
        def body(ss, k):
            ss, _ = sensor_step(sp, ss, state, at_rest(state), ENV, k / 10.0)
            return ss, (ss.gyro_bias, ss.accel_bias)

        _, out = jax.lax.scan(body, sensor_init(sp, key), jnp.arange(calls, dtype=jnp.float64))
        return out

    gb, ab = jax.jit(jax.vmap(chain))(jax.random.split(KEY, m_chains))
    bound = 5 * math.sqrt(2 / (m_chains - 1))  # relative std of a sample variance of m normals
    for t in (1.0, 4.0, 16.0):
        i = int(round(t * 10))
        for b, walk in ((gb, SP.gyro_bias_walk), (ab, SP.accel_bias_walk)):
            d = np.asarray(b[:, i] - b[:, 0])  # the walk over t seconds of calls
            ratio = d.var(axis=0, ddof=1) / (float(walk) ** 2 * t)
            assert np.all(np.abs(ratio - 1) < bound), (t, ratio)


# --------------------------------------------------------------------------- sample and hold
def test_each_sensor_changes_only_at_its_own_rate():
    sp = replace(SP, gyro_rate=jnp.asarray(50.0, jnp.float64), baro_resolution=jnp.zeros(()))  # no repeated steps
    state = make_state(position_e=(0.0, 0.0, 0.3))  # GPS and pitot above water: all report
    _, m, _ = record(sp, state)
    expected = {"gyro_b": 50.0, "accel_b": 100.0, "depth": 20.0, "gps_position_e": 5.0, "airspeed": 50.0,
                "baro_altitude": 50.0}
    for field, rate in expected.items():
        x = np.asarray(getattr(m, field)).reshape(N, -1)
        changed = np.nonzero(np.any(np.diff(x, axis=0) != 0, axis=1))[0] + 1  # calls with a new value
        every = int(round(RATE / rate))
        np.testing.assert_array_equal(changed, np.arange(every, N, every), err_msg=field)


# --------------------------------------------------------------------------- GPS, depth, airspeed
def test_gps_is_valid_only_with_the_antenna_above_water_after_the_reacquisition_time_and_holds_its_last_fix():
    sp = SP0
    r_ant = np.asarray(sp.gps_antenna_b)

    # 0-1 s: dived; 1-3 s: in the air (moving along x); from 3 s: dived again
    z = np.where((T >= 1.0 - 1e-9) & (T < 3.0 - 1e-9), 1.0, -0.5)
    states = jax.vmap(lambda x, z: make_state(position_e=jnp.stack([x, 0.0 * x, z]), velocity_b=(1.0, 0.0, 0.0)))(
        jnp.asarray(T), jnp.asarray(z))
    _, m, _ = simulate(sp, KEY, states, estimator_init(sp, make_state()))
    t = T
    valid = np.asarray(m.gps_valid)
    np.testing.assert_array_equal(valid, (t >= 2.0 - 1e-9) & (t < 3.0 - 1e-9))  # 1 s after surfacing
    pos = np.asarray(m.gps_position_e)
    np.testing.assert_array_equal(pos[t < 2.0 - 1e-9], 0.0)  # never a fix before
    # while valid: the antenna position at the last 5 Hz sample instant
    for i in np.nonzero(valid)[0]:
        t_fix = math.floor(t[i] * 5 + 1e-3) / 5
        np.testing.assert_allclose(pos[i], [t_fix + r_ant[0], 0.0, 1.0 + r_ant[2]], atol=1e-12)
    # dived again: invalid, the fix of t = 2.8 s held
    after = t >= 3.0 - 1e-9
    np.testing.assert_allclose(pos[after], np.broadcast_to([2.8 + r_ant[0], 0.0, 1.0 + r_ant[2]], (after.sum(), 3)),
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(m.gps_velocity_e)[valid], np.broadcast_to([1.0, 0, 0], (100, 3)), atol=1e-12)


def test_depth_is_minus_z_of_the_port_in_flat_water_follows_a_wave_and_reads_the_air_column_above():
    sp = replace(SP0, depth_position_b=jnp.zeros(3))
    for z in (-2.0, -0.3):
        s = make_state(position_e=(0.4, -1.0, z), euler_zxy=(0.2, 0.1, 0.0))
        _, m = one_step(sp, sensor_init(sp, KEY), s, at_rest(s), ENV, 0.0)
        assert float(m.depth) == pytest.approx(-z, abs=1e-15)
    s = make_state(position_e=(0.0, 0.0, 2.0))
    _, m = one_step(sp, sensor_init(sp, KEY), s, at_rest(s), ENV, 0.0)
    assert float(m.depth) == pytest.approx(-2.0 * float(ENV.rho_air / ENV.rho_water), rel=1e-12)
    # a regular wave of 0.4 m height and 2 s period: depth = eta(x, y, t) - z of the port
    env = make_environment(waves=regular_wave(0.4, 2.0))
    r = np.asarray(SP0.depth_position_b)
    ang = (0.1, -0.3, 0.7)
    p = np.array([1.3, 0.2, -0.8])
    for t in (0.0, 0.37, 1.1):
        s = make_state(position_e=p, euler_zxy=ang)
        _, m = one_step(SP0, sensor_init(SP0, KEY), s, at_rest(s, env), env, t)
        port = p + np.asarray(R_zxy(*ang)) @ r
        a, k, w = 0.2, float(env.waves.wavenumber[0]), math.pi
        eta = a * math.cos(k * port[0] - w * t)  # the Airy component, written out
        assert float(m.depth) == pytest.approx(eta - port[2], abs=1e-12)
        assert eta == pytest.approx(float(surface_elevation(env, port[0], port[1], t)), abs=1e-12)


def test_airspeed_is_the_projection_of_the_air_relative_velocity_on_the_pitot_axis_and_holds_under_water():
    ang = (0.2, -0.15, 0.9)
    v_b, om = np.array([9.0, 0.7, -1.1]), np.array([0.3, -0.2, 0.5])
    wind = np.array([2.0, -3.0, 0.4])
    env = make_environment(wind_e=wind)
    axis = np.array([0.96, 0.0, 0.28])
    sp = replace(SP0, pitot_axis_b=jnp.asarray(axis))
    s = make_state(position_e=(0.0, 0.0, 5.0), euler_zxy=ang, velocity_b=v_b, omega_b=om)
    ss, m = one_step(sp, sensor_init(sp, KEY), s, at_rest(s, env), env, 0.0)
    Rm = np.asarray(R_zxy(*ang))
    expected = axis @ (v_b + np.cross(om, np.asarray(sp.pitot_position_b)) - Rm.T @ wind)
    assert bool(m.airspeed_valid) and float(m.airspeed) == pytest.approx(expected, rel=1e-12)
    # the probe dives: invalid, the last reading held; it surfaces: invalid for the drain time
    wet = make_state(position_e=(0.0, 0.0, -1.0), velocity_b=(3.0, 0.0, 0.0))
    ss, m = one_step(sp, ss, wet, at_rest(wet), env, 0.02)
    assert not bool(m.airspeed_valid) and float(m.airspeed) == pytest.approx(expected, rel=1e-12)
    ss, m = one_step(sp, ss, s, at_rest(s), env, 0.04)
    assert not bool(m.airspeed_valid)
    ss, m = one_step(sp, ss, s, at_rest(s), env, 0.04 + float(sp.pitot_drain_time))
    assert bool(m.airspeed_valid)


# --------------------------------------------------------------------------- estimator
def run_estimator(params, state, est0):
    ss, _, est = record(params, state, est0)
    return jax.tree.map(lambda a: a[-1], ss), jax.tree.map(lambda a: a[-1], est)


def tilt_angle(q_a, up_b):
    """Angle between R(q_a)^T e_z and the body vector up_b."""
    up_a = np.asarray(R_from_quat(q_a))[2]
    c = up_a @ up_b / np.linalg.norm(up_b)
    return math.acos(min(1.0, c))


def test_attitude_filter_converges_to_the_tilt_of_a_static_vehicle():
    ang = (0.3, -0.2, 0.5)
    state = make_state(position_e=(0.0, 0.0, -1.0), euler_zxy=ang)
    up_true = np.asarray(R_zxy(*ang)).T @ [0, 0, 1]
    # a level guess, 21 deg off, with an attitude variance that says so (0.4 rad)
    guess = estimator_init(SP0, state)
    est0 = replace(guess, quat_be=quat_from_euler(0.0, 0.0, 0.5), covariance=guess.covariance.at[6:9, 6:9].set(0.16 * jnp.eye(3)))
    # under water (no GPS) ideal sensors: the tilt converges through the gravity rows (the heading is
    # not observed: no check); started at the truth the estimate stays there
    _, est = run_estimator(SP0, state, est0)
    # at a fixed attitude a horizontal accelerometer bias reads as a tilt: the filter gives the bias
    # estimate the share of the error its prior allows (0.05 m/s^2 against 0.4 rad * g), and the tilt
    # error decays to that split (measured 1.1e-4 rad)
    assert tilt_angle(est.quat_be, up_true) < 3e-4
    _, est = run_estimator(SP0, state, estimator_init(SP0, state))
    np.testing.assert_allclose(est.quat_be, state.quat_be, atol=1e-12)
    np.testing.assert_allclose(est.gyro_bias, 0.0, atol=1e-12)
    # the shipped sensors, 60 s: the filter sees f + b_a, so it settles on that direction; the
    # rest is filtered noise (about 2e-4 rad) and the decaying gyro-bias error
    ss, est = run_estimator(SP, state, est0)
    seen = up_true * G + np.asarray(ss.accel_bias)
    assert tilt_angle(est.quat_be, seen) < 2e-3
    assert tilt_angle(est.quat_be, up_true) < 2e-3 + np.linalg.norm(np.asarray(ss.accel_bias)) / G
    # the observable (horizontal) part of the gyro bias is estimated
    perp = lambda b: b - (b @ up_true) * up_true
    assert np.linalg.norm(perp(np.asarray(est.gyro_bias) - np.asarray(ss.gyro_bias))) < 2e-3


def test_a_sustained_acceleration_does_not_tilt_the_attitude_estimate():
    # level flight at 20 m accelerating at 2 m/s^2 forward for 20 s (to 40 m/s), shipped sensors: the
    # accelerometer reads f = a - g, 11.5 deg off the vertical. Taken as the gravity direction it would
    # tilt the estimate by that much. The filter knows the acceleration from the GPS velocity, so the
    # direction of f in inertial axes is observed: the attitude error about any axis perpendicular to
    # it stays small: 1.1 deg in the first second while the gyro bias is learnt, the noise's share after
    # (measured 0.23 deg after 5 s). A rotation about f itself is not
    # observed (no heading sensor): the unestimated vertical gyro bias turns the estimate about f, and
    # sin(11.5 deg) = 0.2 of that shows as tilt (measured 2.4 deg at 20 s, from 12 deg about f)
    a = 2.0
    t = jnp.asarray(T[:2000])
    states = jax.vmap(lambda tt: make_state(position_e=jnp.stack([0.5 * a * tt * tt, 0.0 * tt, 20.0 + 0.0 * tt]),
                                            velocity_b=jnp.stack([a * tt, 0.0 * tt, 0.0 * tt])))(t)
    f_b = jnp.asarray([a, 0.0, G])

    @jax.jit
    def run(states, key):
        def body(carry, xs):
            ss, est = carry
            state, tt = xs
            ss, m = sensor_step(SP, ss, state, f_b, ENV, tt)
            est, _ = estimate_state(SP, est, m, ENV, 1.0 / RATE, state)
            return (ss, est), est.quat_be
        s0 = jax.tree.map(lambda x: x[0], states)
        return jax.lax.scan(body, (sensor_init(SP, key), estimator_init(SP, s0)), (states, t))[1]

    R_est = np.asarray(jax.vmap(R_from_quat)(run(states, KEY)))[::10]
    axis = np.asarray(f_b) / np.linalg.norm(f_b)  # f in inertial axes (the vehicle is level)
    # the error rotation R_true R_est^T = R_est^T (true attitude: identity), as a rotation vector
    err = np.array([np.asarray(quat_from_R(jnp.asarray(Re.T)))[1:] * 2 for Re in R_est])
    about_f = err @ axis
    across = np.linalg.norm(err - about_f[:, None] * axis, axis=1)
    tilt = np.array([math.acos(min(1.0, Re[2, 2])) for Re in R_est])
    print("deg: across f max", np.degrees(across.max()), "after 5 s", np.degrees(across[50:].max()), "about f max", np.degrees(np.abs(about_f).max()),
          "tilt max", np.degrees(tilt.max()))
    assert np.degrees(across.max()) < 2.0 and np.degrees(across[50:].max()) < 0.75
    assert np.all(tilt <= across + abs(axis[0]) * np.abs(about_f) + 1e-6)  # the geometry of the split
    assert math.degrees(math.atan(a / G)) > 4 * np.degrees(tilt.max())  # what a gravity reference would give


def test_the_wind_is_estimated_from_the_pitot_and_zero_sideslip_in_wing_borne_flight():
    """Straight level flight at 20 m/s through the air, the nose 0.3 rad left of +x (into a wind of
    (3, -4, 0) m/s it flies crabbed: zero sideslip), shipped sensors with the air rows on, 30 s: the pitot observes the
    wind along the nose and the synthetic zero-sideslip row across it, so both components converge
    from zero (measured within 0.2 m/s after 10 s). At 6 m/s through the air (below
    wind_min_airspeed: a hover or a slow transition) neither row is used and the estimate stays at
    zero, its spread growing."""
    wind = jnp.asarray([3.0, -4.0, 0.0])
    env = make_environment(wind_e=tuple(float(w) for w in wind))
    sp = replace(SP, estimator=replace(SP.estimator, wind_rows=jnp.asarray(1.0)))  # (shipped off: docs/campaign.md)
    t = jnp.asarray(T[:3000])
    f_b = jnp.asarray([0.0, 0.0, G])  # level, unaccelerated

    @jax.jit
    def run(sp, air_speed, key):
        psi = 0.3
        Rz = jnp.array([[jnp.cos(psi), -jnp.sin(psi), 0.0], [jnp.sin(psi), jnp.cos(psi), 0.0], [0.0, 0.0, 1.0]])
        v_e = Rz @ jnp.stack([air_speed, 0.0, 0.0]) + wind
        states = jax.vmap(lambda tt: make_state(position_e=jnp.stack([v_e[0] * tt, v_e[1] * tt, 20.0 + 0.0 * tt]),
                                                euler_zxy=(0.0, 0.0, psi), velocity_b=Rz.T @ v_e))(t)

        def body(carry, xs):
            ss, est = carry
            state, tt = xs
            ss, m = sensor_step(sp, ss, state, f_b, env, tt)
            est, _ = estimate_state(sp, est, m, env, 1.0 / RATE, state)
            return (ss, est), (est.wind_e, jnp.diagonal(est.covariance)[15:])
        s0 = jax.tree.map(lambda x: x[0], states)
        return jax.lax.scan(body, (sensor_init(sp, key), estimator_init(sp, s0)), (states, t))[1]

    w_est, var = (np.asarray(a) for a in run(sp, jnp.asarray(20.0), KEY))
    err = np.abs(w_est[:, :2] - np.asarray(wind[:2]))
    print("wind error m/s after 10 s", err[1000:].max(0), "end", w_est[-1])
    assert np.all(err[1000:] < 0.5) and np.all(w_est[:, 2] == 0.0)
    assert err[0].max() > 1.0  # (from zero: the first call's fix is not yet the wind)
    w_slow, var_slow = (np.asarray(a) for a in run(sp, jnp.asarray(6.0), KEY))
    assert np.all(w_slow == 0.0) and np.all(np.diff(var_slow[:, 0]) > 0)
    # the shipped sensor file has the rows off (wind_rows = 0): the estimate stays zero at 20 m/s too
    w_off, _ = (np.asarray(a) for a in run(SP, jnp.asarray(20.0), KEY))
    assert np.all(w_off == 0.0)


def test_estimator_takes_z_from_depth_under_water_and_x_y_z_from_the_gps_in_the_air():
    under = make_state(position_e=(3.0, -2.0, -1.5), euler_zxy=(0.1, 0.2, 0.0))
    est0 = replace(estimator_init(SP0, under), position_e=jnp.asarray([3.0, -2.0, 0.0]))
    _, est = run_estimator(SP0, under, est0)
    np.testing.assert_allclose(est.position_e, [3.0, -2.0, -1.5], atol=1e-5)
    # in the air: x, y from the GPS, z from the barometer (exact without its 1 Pa steps, within half
    # a step with them); with the barometer's port wet (its reading below -1 m) z from the GPS
    air = make_state(position_e=(3.0, -2.0, 4.0))
    # a static Kalman filter's estimate is the information-weighted mean of its prior and the fixes,
    # so the start's error x0 - x is left as (r / P0) / (r / P0 + n) of itself after n fixes (the
    # velocity's process noise only forgets the prior faster): 300 fixes in 60 s, r = 2.12^2 m^2
    est0 = replace(estimator_init(SP0, air), position_e=jnp.zeros(3))
    n, r_p0 = 60.0 * float(SP0.gps_rate), float(SP0.estimator.gps_horizontal_noise / SP0.estimator.initial_position) ** 2
    left = r_p0 / (r_p0 + n)
    _, est = run_estimator(replace(SP0, baro_resolution=jnp.zeros(())), air, est0)
    assert np.all(np.abs(np.asarray(est.position_e[:2]) - [3.0, -2.0]) <= left * np.array([3.0, 2.0]))
    assert float(est.position_e[2]) == pytest.approx(4.0, abs=1e-4)  # the barometer, exact here
    _, est = run_estimator(SP0, air, est0)
    step = float(SP0.baro_resolution / (ENV.rho_air * ENV.gravity))
    assert abs(float(est.position_e[2]) - 4.0) <= 0.5 * step + 1e-9
    blocked = replace(SP0, baro_dynamic_coefficient=jnp.asarray(-1e5))  # reads far below -1 m: taken as wet
    moving = make_state(position_e=(3.0, -2.0, 4.0), velocity_b=(0.0, 0.0, 1e-3))
    _, est = run_estimator(blocked, moving, replace(estimator_init(SP0, moving), position_e=jnp.zeros(3)))
    assert float(est.position_e[2]) == pytest.approx(4.0, abs=0.05)  # the GPS (slow loop, 60 s)


def test_a_height_estimate_far_off_is_pulled_back_by_the_depth_sensor():
    # under water, the height estimate 400 m off with a variance that says 0.5 m (as after a drift the
    # filter did not see): the depth row is not innovation-gated, so the estimate returns to the
    # truth (a gated row refused it for ever: 2026-12-22, 200 m off after a dive over waves)
    under = make_state(position_e=(0.0, 0.0, -1.0))
    est0 = replace(estimator_init(SP, under), position_e=jnp.asarray([0.0, 0.0, -401.0]))
    _, est = run_estimator(SP, under, est0)
    assert float(est.position_e[2]) == pytest.approx(-1.0, abs=0.05)  # the depth offset (1 cm sigma) and noise


def test_barometer_reads_the_pressure_altitude_of_its_port_in_air_and_the_hydrostatic_pressure_under_water():
    sp = replace(SP0, baro_resolution=jnp.zeros(()))
    r = np.asarray(sp.baro_position_b)
    rho_a, rho_w, g = float(ENV.rho_air), float(ENV.rho_water), G
    ang = (0.3, -0.2, 0.5)
    for z in (5.0, 0.2):
        s = make_state(position_e=(1.0, 2.0, z), euler_zxy=ang)
        _, m = one_step(sp, sensor_init(sp, KEY), s, at_rest(s), ENV, 0.0)
        port = z + (np.asarray(R_zxy(*ang)) @ r)[2]
        assert float(m.baro_altitude) == pytest.approx(port, abs=1e-12)
    # port 0.3 m under flat water: dp = rho_w g 0.3, a pressure altitude of -0.3 rho_w / rho_a (hundreds of m)
    s = make_state(position_e=(0.0, 0.0, -0.3 - float(r[2])))
    _, m = one_step(sp, sensor_init(sp, KEY), s, at_rest(s), ENV, 0.0)
    assert float(m.baro_altitude) == pytest.approx(-0.3 * rho_w / rho_a, rel=1e-12)
    # under a wave crest: the water column above the port plus the air column down to the surface
    env = make_environment(waves=regular_wave(0.4, 2.0))
    s = make_state(position_e=(0.7, 0.0, -0.1 - float(r[2])))
    _, m = one_step(sp, sensor_init(sp, KEY), s, at_rest(s, env), env, 0.3)
    eta = float(surface_elevation(env, jnp.asarray(0.7 + r[0]), jnp.asarray(r[1]), 0.3))
    dp = -rho_a * g * eta + rho_w * g * (eta + 0.1)
    assert float(m.baro_altitude) == pytest.approx(-dp / (rho_a * g), rel=1e-12)
    # a static-port error c q lowers the reading by c V^2 / (2 g)
    c, V = 0.05, 20.0
    s = make_state(position_e=(0.0, 0.0, 10.0), velocity_b=(V, 0.0, 0.0))
    _, m = one_step(replace(sp, baro_dynamic_coefficient=jnp.asarray(c)), sensor_init(sp, KEY), s, at_rest(s), ENV, 0.0)
    assert float(m.baro_altitude) == pytest.approx(10.0 + float(r[2]) - c * V**2 / (2 * g), abs=1e-12)
    # the output steps are the resolution's (1 Pa), noise and bias as configured
    levels = [float(one_step(SP, sensor_init(SP, k), s, at_rest(s), ENV, 0.0)[1].baro_altitude)
              for k in jax.random.split(KEY, 20)]
    dp_steps = -np.asarray(levels) * rho_a * g / float(SP.baro_resolution)
    np.testing.assert_allclose(dp_steps, np.round(dp_steps), atol=1e-6)


def test_height_estimate_follows_a_climb_out_of_the_water():
    # level, climbing at a steady 1 m/s from 1 m under water to 9 m (10 s): the specific force is that at
    # rest. Shipped sensors: under water z from depth; once the depth port is out, from the barometer.
    # The estimate's error is the barometer's own offset (1.2 Pa turn-on, 0.5 Pa/sqrt(s) walk: sigma
    # 0.15 m over the climb), plus the filter's share (noise through the 2 rad/s loop 2.2 cm, the
    # accelerometer bias over w^2, 1.3 cm sigma), the 50 Hz hold (up to 2 cm old at 1 m/s) and its
    # settling after the hand-over.
    t = jnp.asarray(T)
    states = jax.vmap(lambda z: make_state(position_e=jnp.stack([0.0 * z, 0.0 * z, z]), velocity_b=(0.0, 0.0, 1.0)))(
        -1.0 + t)
    ss, m, est = simulate(SP, KEY, states, estimator_init(SP, jax.tree.map(lambda a: a[0], states)))
    z, z_est = -1.0 + T, np.asarray(est.position_e)[:, 2]
    err = z_est - z
    offset = -np.asarray(ss.baro_bias) / float(ENV.rho_air * ENV.gravity)  # the barometer's offset, m
    port_z = z + float(SP.depth_position_b[2])
    wet = port_z < -0.05
    assert np.abs(err[wet]).max() < 0.06  # depth: 1 cm offset, and its 20 Hz samples are up to 5 cm old at 1 m/s
    climb = (port_z > 0.5) & (T <= 10.0)  # 0.5 m after the hand-over (0.5 s), up to 9 m
    assert np.abs(err[climb] - offset[climb]).max() < 0.1
    assert np.abs(err[climb]).max() < 0.1 + np.abs(offset[climb]).max()
    print("max |error| under water", np.abs(err[wet]).max(), "climbing", np.abs(err[climb]).max(),
          "less the barometer offset", np.abs(err[climb] - offset[climb]).max())


# --------------------------------------------------------------------------- the switch
@dataclasses.dataclass(frozen=True)
class StateEcho:
    """A test controller whose commands are the position and body rate it is handed."""

    def init(self, inputs, state):
        return jnp.zeros((), state.position_e.dtype)

    def __call__(self, inputs, cs, t, state):
        return cs + 1, Controls(wing_angle_rad=state.position_e, throttle=state.omega_b[:2])


def run_switch(source, state, n=50, params=SP):
    ctl = Sensed(StateEcho(), source)
    inputs = sensed_inputs(None, params, ENV, 3)

    def body(cs, k):
        cs, u = ctl(inputs, cs, k / RATE, state)
        return cs, u

    return jax.lax.scan(body, ctl.init(inputs, state), jnp.arange(n, dtype=jnp.float64))


def test_sensed_true_hands_over_the_true_state_and_sensed_the_estimate():
    state = make_state(position_e=(1.0, 2.0, -0.5), euler_zxy=(0.1, 0.0, 0.3), omega_b=(0.01, -0.02, 0.0))
    cs, u = jax.jit(run_switch, static_argnums=0)("true", state)
    np.testing.assert_array_equal(u.wing_angle_rad, np.broadcast_to(state.position_e, (50, 3)))
    np.testing.assert_array_equal(u.throttle, np.broadcast_to(state.omega_b[:2], (50, 2)))
    assert int(cs.inner) == 50
    cs_s, u_s = jax.jit(run_switch, static_argnums=0)("sensed", state)
    # the same sensors ran in both modes; "sensed" hands the estimate: gyro minus the bias estimate
    np.testing.assert_array_equal(cs_s.sensors.meas.gyro_b, cs.sensors.meas.gyro_b)
    np.testing.assert_array_equal(u_s.throttle[-1], cs_s.estimate.omega_b[:2])
    assert np.all(np.asarray(u_s.throttle) != np.asarray(u.throttle))
    np.testing.assert_allclose(u_s.throttle, u.throttle, atol=0.1)  # a gyro with 1 deg/s bias
    with pytest.raises(ValueError, match="state source"):
        Sensed(StateEcho(), "ideal")


def test_sensed_runs_inside_the_rollout():
    from zspuffin.vehicle.loader import load_vehicle
    from zspuffin.sim import rollout

    p = load_vehicle()
    state = make_state(position_e=(0.0, 0.0, -1.0))
    inner = Controls(jnp.zeros(3), jnp.zeros(2))
    inputs = sensed_inputs(inner, load_sensors(vehicle=p), ENV, 0)
    tr = rollout(p, ENV, state, Sensed(Hold(), "sensed"), inputs, 0.05)
    assert int(tr.status) == 0 and tr.ctrl_states.sensors.meas.depth.shape == (6,)
    # first call (row 1): no velocity difference yet, so the accelerometer reads (0, 0, g) + bias + noise
    np.testing.assert_allclose(tr.ctrl_states.sensors.meas.accel_b[1] - tr.ctrl_states.sensors.accel_bias[1],
                               [0.0, 0.0, G], atol=0.1)


# --------------------------------------------------------------------------- jit, vmap, float32
def test_jit_vmap_and_float32():
    states = jax.vmap(lambda z: make_state(position_e=jnp.stack([0.0 * z, 0.0 * z, z])))(jnp.array([-1.0, -0.5, 2.0]))
    keys = jax.random.split(KEY, 3)
    step = lambda s, k: sensor_step(SP, sensor_init(SP, k), s, at_rest(s), ENV, 0.0)[1]
    batched = jax.jit(jax.vmap(step))(states, keys)
    one = step(jax.tree.map(lambda a: a[1], states), keys[1])
    np.testing.assert_allclose(batched.depth[1], one.depth, rtol=1e-14)
    np.testing.assert_array_equal(batched.gps_valid, [False, False, True])
    # float32 end to end (strict promotion), close to float64 for ideal sensors
    sp32, env32 = to_dtype(SP0, jnp.float32), to_dtype(ENV, jnp.float32)
    s32 = to_dtype(make_state(position_e=(0.5, 0.0, -1.2), euler_zxy=(0.2, 0.1, 0.0)), jnp.float32)
    ss, m = jax.jit(sensor_step)(sp32, sensor_init(sp32, KEY), s32, at_rest(s32, env32), env32, jnp.float32(0.0))
    est, e = jax.jit(estimate_state)(sp32, estimator_init(sp32, s32), m, env32, jnp.float32(0.01), s32)
    assert all(x.dtype in (jnp.float32, jnp.bool_, jnp.int32, jnp.uint32) for x in jax.tree.leaves((ss, m, est, e)))
    s64 = to_dtype(s32, jnp.float64)
    _, m64 = one_step(SP0, sensor_init(SP0, KEY), s64, at_rest(s64), ENV, 0.0)
    np.testing.assert_allclose(m.depth, m64.depth, rtol=1e-6)
    np.testing.assert_allclose(m.accel_b, m64.accel_b, atol=1e-5)


# --------------------------------------------------------------------------- the file
def test_sensor_file_values_and_errors():
    raw = tomllib.loads(default_sensor_path().read_text())
    sp = sensors_from_dict(raw, "s.toml")
    assert float(sp.gyro_rate) == 100.0
    for entry in (v for sec in raw.values() for v in sec.values() if isinstance(v, dict)):
        assert entry["source"] in ("datasheet", "estimate") and entry.get("note")
    cases = [
        (("gyro", "rate", "unit"), "1/s", "gyro.rate", "unit"),
        (("airspeed", "axis", "value"), [1.0, 1.0, 0.0], "airspeed.axis", "unit vector"),
        (("depth", "noise", "value"), -1.0, "depth.noise", ">= 0"),
        (("gps", "rate", "value"), 0.0, "gps.rate", "> 0"),
    ]
    for (sec, key, item), value, field, reason in cases:
        bad = copy.deepcopy(raw)
        bad[sec][key][item] = value
        with pytest.raises(SensorFileError, match=reason) as e:
            sensors_from_dict(bad, "s.toml")
        assert e.value.field == field and e.value.file == "s.toml"
    bad = copy.deepcopy(raw)
    del bad["estimator"]["innovation_gate"]
    with pytest.raises(SensorFileError, match="missing"):
        sensors_from_dict(bad, "s.toml")
    with pytest.raises(SensorFileError, match="cannot be read"):
        load_sensors("/nonexistent/sensors.toml")


# --------------------------------------------------------------------------- the sensed water exit
def test_water_exit_on_the_sensed_state_completes_into_hover():
    # the belly-sitter exit with the controller on the estimate (sensor seed 0): it reaches vertical
    # flight (nose within 15 deg of vertical, rates below 0.5 rad/s for 1 s) and holds a height near
    # that of the run on the true state. Measured: vertical from 5.29 s (true state: 2.79 s), final
    # height 2.00 m (true state 1.96 m); seeds 1-3 also reach it (3.9-5.9 s). Bounds: vertical within
    # the 8 s run; the height within 0.5 m, about three times the barometer's offset (1.2 Pa, 0.1 m)
    # plus its walk over 8 s (0.12 m)
    from zspuffin.app.runner import run_scenario

    true = run_scenario("water-exit").metrics
    r = run_scenario("water-exit", overrides=["sim.state=sensed"])
    m = r.metrics
    assert r.status == 0 and m["t_vertical_flight_s"] is not None and m["t_vertical_flight_s"] < 8.0
    assert abs(m["final_cg_height_m"] - true["final_cg_height_m"]) < 0.5
    assert m["final_nose_up_deg"] > 75.0
    est = np.asarray(r.ctrl_states.estimate.position_e)[:, 2]
    z = np.asarray(r.states.position_e)[:, 2]
    assert np.abs(est - z).max() < 0.5  # the height estimate follows the exit and the climb
    # determinism: the same sensor seed again is the same run to the last bit; another seed is another run
    again = run_scenario("water-exit", overrides=["sim.state=sensed"])
    other = run_scenario("water-exit", overrides=["sim.state=sensed", "sim.sensor_seed=1"])
    leaves = lambda run: jax.tree.leaves((run.states, run.controls, run.ctrl_states))
    for x, y in zip(leaves(r), leaves(again), strict=True):
        assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
    assert not np.array_equal(np.asarray(r.states.position_e), np.asarray(other.states.position_e))
