"""Sensors (IMU, depth, GPS, airspeed, barometer), an error-state Kalman filter of the attitude
and position, and the switch that lets a controller run on the sensed or the true state
(docs/sensors.md).

Everything here is pure JAX with explicit PRNG keys (legacy ``uint32 (2,)`` keys, so that logged
controller states stay plain arrays): :func:`sensor_step` and :func:`estimate_state` jit and vmap,
and run in float32 when their parameters, state and environment are cast (``sim.to_dtype``).

Each sensor is sampled at its own rate: sample ``k`` is taken at ``k / rate`` (a call within
0.1 % of a period before it counts as reached) and held until the next (zero-order hold). A call
that skips samples draws one fresh sample and advances the random-walk biases by the whole elapsed
time, so their statistics do not depend on the call rate.

The sensor file (``controllers/zs_puffin_sensors.toml``) gives every value as
``{value, unit, source[, note]}``; positions are in the vehicle file's datum frame and move to
the body frame (about the CG) when :func:`load_sensors` is given the vehicle.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from ..environment import surface_elevation, wind_at
from ..core.frames import R_from_quat, cross, matTvec, matvec, quat_derivative, quat_mul, quat_normalize, skew
from ..vehicle.loader import VehicleFileError, _Section, check_meta, read_toml, reraise_as
from ..core.types import Environment, State, pytree, replace

SAMPLE_TOLERANCE = 1e-3  # of a sample period: a call this early still takes the sample
SENSORS = ("gyro", "accelerometer", "depth", "gps", "airspeed", "baro")  # order of SensorState.last_sample
StateSource = Literal["true", "sensed"]
STATE_SOURCES = ("true", "sensed")


class SensorFileError(VehicleFileError):
    """A sensor file is broken; the message names the file, the field and the reason."""


def default_sensor_path() -> Path:
    return Path(str(resources.files("zspuffin") / "controllers" / "zs_puffin_sensors.toml"))


# --------------------------------------------------------------------------- pytrees
@pytree
class EstimatorParams:
    """The error-state Kalman filter of :func:`estimate_state`: what it assumes of its sensors
    (one standard deviation each) and its gates."""

    gyro_noise_density: jax.Array  # rad/s/sqrt(Hz), attitude process noise
    gyro_bias_walk: jax.Array  # rad/s/sqrt(s), gyro-bias process noise
    accel_noise_density: jax.Array  # m/s^2/sqrt(Hz), velocity process noise
    accel_bias_walk: jax.Array  # m/s^2/sqrt(s), accelerometer-bias process noise
    gps_horizontal_noise: jax.Array  # m, GPS position x, y
    gps_vertical_noise: jax.Array  # m, GPS position z
    gps_velocity_noise: jax.Array  # m/s, GPS velocity per axis
    baro_noise: jax.Array  # m, pressure altitude per sample
    depth_noise: jax.Array  # m, height from the depth sensor per sample (the waves it does not know included)
    gravity_noise: jax.Array  # m/s^2, per axis: the accelerometer as the gravity direction (no GPS)
    accel_gate: jax.Array  # -, that row is used only while ||f| - g| < gate * g
    innovation_gate: jax.Array  # -, a row whose innovation exceeds this many of its standard deviations is skipped
    dead_reckoning_tau: jax.Array  # s, horizontal velocity decays with this time constant without GPS
    dead_reckoning_speed: jax.Array  # m/s, per axis: the spread of the horizontal velocity it decays to zero from
    depth_wet_depth: jax.Array  # m, a depth reading above this is taken as the depth port under water
    baro_wet_altitude: jax.Array  # m, a pressure altitude below -this is taken as the port under water
    initial_position: jax.Array  # m, standard deviations of the estimate at launch (per axis)
    initial_velocity: jax.Array  # m/s
    initial_attitude: jax.Array  # rad
    initial_gyro_bias: jax.Array  # rad/s
    initial_accel_bias: jax.Array  # m/s^2
    wind_random_walk: jax.Array  # m/s/sqrt(s), process noise of the horizontal wind
    initial_wind: jax.Array  # m/s, per axis: the wind's spread at launch (estimated from zero)
    airspeed_noise: jax.Array  # m/s, the pitot row
    sideslip_noise: jax.Array  # rad, the synthetic zero-sideslip row (as a velocity: times the airspeed)
    wind_min_airspeed: jax.Array  # m/s, the air rows are used above this pitot airspeed ...
    wind_max_pitch: jax.Array  # rad, ... and the zero-sideslip row only with the nose within this of the horizontal
    wind_rows: jax.Array  # 1: the air rows are fused (the wind estimated), 0: not (the wind estimate stays zero)


@pytree
class SensorParams:
    """Noise, bias, rate and placement of every sensor (built by :func:`load_sensors`)."""

    gyro_noise_density: jax.Array  # rad/s/sqrt(Hz), white noise; per-sample std = density * sqrt(rate)
    gyro_bias_std: jax.Array  # rad/s, turn-on bias per axis (drawn by sensor_init)
    gyro_bias_walk: jax.Array  # rad/s/sqrt(s), bias random walk: Var[b(t) - b(0)] = walk^2 t
    gyro_rate: jax.Array  # Hz
    accel_noise_density: jax.Array  # m/s^2/sqrt(Hz)
    accel_bias_std: jax.Array  # m/s^2
    accel_bias_walk: jax.Array  # m/s^2/sqrt(s)
    accel_rate: jax.Array  # Hz
    depth_noise: jax.Array  # m, per-sample std
    depth_bias_std: jax.Array  # m, offset left after taring at the surface
    depth_rate: jax.Array  # Hz
    depth_position_b: jax.Array  # (3,) m, pressure port relative to the CG, body axes
    gps_horizontal_noise: jax.Array  # m, per-axis std of x, y
    gps_vertical_noise: jax.Array  # m, std of z
    gps_velocity_noise: jax.Array  # m/s, per-axis std
    gps_rate: jax.Array  # Hz
    gps_reacquisition: jax.Array  # s, antenna above water this long before the first fix
    gps_antenna_b: jax.Array  # (3,) m, antenna relative to the CG, body axes
    pitot_pressure_noise: jax.Array  # Pa, per-sample std of the differential pressure
    pitot_pressure_bias_std: jax.Array  # Pa, zero offset
    pitot_rate: jax.Array  # Hz
    pitot_drain_time: jax.Array  # s, above water this long before the tube reads again
    pitot_axis_b: jax.Array  # (3,) -, unit axis: airspeed = axis . (v - wind) at the probe
    pitot_position_b: jax.Array  # (3,) m, probe relative to the CG, body axes
    baro_pressure_noise: jax.Array  # Pa, per-sample std
    baro_resolution: jax.Array  # Pa, output step (0: not quantised)
    baro_bias_std: jax.Array  # Pa, offset left after zeroing on the water (drawn by sensor_init)
    baro_bias_walk: jax.Array  # Pa/sqrt(s), offset random walk: Var[b(t) - b(0)] = walk^2 t
    baro_rate: jax.Array  # Hz
    baro_dynamic_coefficient: jax.Array  # -, static-port error: reads p + c q, q = rho_air |u|^2 / 2 at the port
    baro_position_b: jax.Array  # (3,) m, static port relative to the CG, body axes
    estimator: EstimatorParams

    @property
    def rates(self):
        """(6,) Hz, in the order of :data:`SENSORS`."""
        return jnp.stack([self.gyro_rate, self.accel_rate, self.depth_rate, self.gps_rate, self.pitot_rate,
                          self.baro_rate])


@pytree
class Measurements:
    """What the sensors report (the held samples)."""

    gyro_b: jax.Array  # (3,) rad/s, body rate + bias + noise
    accel_b: jax.Array  # (3,) m/s^2, specific force a - g in body axes (level at rest: (0, 0, +g))
    depth: jax.Array  # m below the local surface at the port (above water: the air column, < 0)
    gps_position_e: jax.Array  # (3,) m, antenna position, inertial (last fix)
    gps_velocity_e: jax.Array  # (3,) m/s, antenna velocity, inertial (last fix)
    gps_valid: jax.Array  # bool, antenna above water for at least the reacquisition time
    gps_time: jax.Array  # s, time of the last fix (-inf before the first)
    airspeed: jax.Array  # m/s, signed, along the pitot axis (last valid sample)
    airspeed_valid: jax.Array  # bool, probe above water for at least the drain time
    baro_altitude: jax.Array  # m, pressure altitude of the port above the mean surface (under water: hydrostatic, << 0)


@pytree
class SensorState:
    """Biases, held samples, sample counters and the PRNG key of the sensors."""

    key: jax.Array  # uint32 (2,), legacy PRNG key
    gyro_bias: jax.Array  # (3,) rad/s
    accel_bias: jax.Array  # (3,) m/s^2
    depth_bias: jax.Array  # m
    pitot_bias: jax.Array  # Pa
    baro_bias: jax.Array  # Pa
    last_sample: jax.Array  # (6,) int32, index k of the last sample taken (time k / rate; -1: none yet), SENSORS order
    dry_since: jax.Array  # (2,) s, when the GPS antenna and the pitot last came out of the water
    wet: jax.Array  # (2,) bool, GPS antenna and pitot under water at the last call
    meas: Measurements


@pytree
class EstimatorState:
    """The estimate carried between calls of :func:`estimate_state`."""

    quat_be: jax.Array  # (4,) -, attitude estimate, body -> inertial
    gyro_bias: jax.Array  # (3,) rad/s, gyro-bias estimate
    accel_bias: jax.Array  # (3,) m/s^2, accelerometer-bias estimate
    position_e: jax.Array  # (3,) m, CG
    velocity_e: jax.Array  # (3,) m/s, CG, inertial axes
    covariance: jax.Array  # (17, 17), of the error state (position, velocity, attitude, gyro bias, accel bias, wind)
    gps_time: jax.Array  # s, time of the last GPS fix used (-inf: none)
    wind_e: jax.Array  # (3,) m/s, wind estimate, inertial axes (horizontal: the third stays 0)


# --------------------------------------------------------------------------- the sensors
def _sample_index(t, rate):
    return jnp.floor(t * rate + SAMPLE_TOLERANCE).astype(jnp.int32)


def sensor_init(params: SensorParams, key) -> SensorState:
    """Sensor state before the first call: turn-on biases drawn from ``key``, nothing sampled yet.

    The first :func:`sensor_step` (at any time) takes every sensor's sample. The GPS and the
    pitot count as long dry (a fix at the first call if the antenna is above water).
    """
    dtype = params.gyro_rate.dtype
    key, k_bias = jax.random.split(jnp.asarray(key, jnp.uint32))
    z = jax.random.normal(k_bias, (8,), dtype)
    zero3 = jnp.zeros(3, dtype)
    z_baro = jax.random.normal(jax.random.fold_in(k_bias, 1), (), dtype)  # its own stream: the others unchanged
    meas = Measurements(zero3, zero3, jnp.zeros((), dtype), zero3, zero3, jnp.asarray(False),
                        jnp.asarray(-jnp.inf, dtype), jnp.zeros((), dtype), jnp.asarray(False), jnp.zeros((), dtype))
    return SensorState(
        key=key, gyro_bias=params.gyro_bias_std * z[0:3], accel_bias=params.accel_bias_std * z[3:6],
        depth_bias=params.depth_bias_std * z[6], pitot_bias=params.pitot_pressure_bias_std * z[7],
        baro_bias=params.baro_bias_std * z_baro, last_sample=jnp.full(len(SENSORS), -1, jnp.int32), dry_since=jnp.full(2, -jnp.inf, dtype),
        wet=jnp.zeros(2, bool), meas=meas)


def specific_force(state: State, derivative: State, env: Environment):
    """Specific force at the CG in body axes, f_b = a_b - g_b, from the state and its derivative.

    The inertial acceleration in body axes is a_b = v_dot_b + omega_b x v_b (``derivative.velocity_b``
    is the rate of the body components); g_b = R^T (0, 0, -g) since z is up.
    """
    a_b = derivative.velocity_b + cross(state.omega_b, state.velocity_b)
    return a_b - gravity_b(state.quat_be, env.gravity)


def gravity_b(quat_be, g):
    """Gravity (0, 0, -g) in body axes."""
    down = jnp.stack([jnp.zeros_like(g), jnp.zeros_like(g), -g])
    return matTvec(R_from_quat(quat_be), down)


def _hold(take, new, old):
    return jax.tree.map(lambda a, b: jnp.where(take, a, b), new, old)


def sensor_step(params: SensorParams, ss: SensorState, state: State, accel, env: Environment, t):
    """Sample the sensors at time t; returns (new sensor state, the held measurements).

    ``accel`` is either the state's derivative (a :class:`~zspuffin.core.types.State`, see
    :func:`specific_force`) or the specific force f_b (3,) itself. The IMU sits at the CG.
    """
    dtype = params.gyro_rate.dtype
    f_true = specific_force(state, accel, env) if isinstance(accel, State) else accel
    key, k_noise = jax.random.split(ss.key)
    w = jax.random.normal(k_noise, (20,), dtype)
    w_baro = jax.random.normal(jax.random.fold_in(k_noise, 1), (2,), dtype)  # own stream: the others unchanged
    rates = params.rates
    index = _sample_index(t, rates)
    take = index > ss.last_sample
    periods = jnp.where(ss.last_sample < 0, 1, index - ss.last_sample)
    elapsed = periods.astype(dtype) / rates  # s since the last sample (one period at the first)
    R = R_from_quat(state.quat_be)
    p, v_b, om = state.position_e, state.velocity_b, state.omega_b
    m = ss.meas

    # IMU: the bias walks over the elapsed time, then one noisy sample
    gyro_bias = jnp.where(take[0], ss.gyro_bias + params.gyro_bias_walk * jnp.sqrt(elapsed[0]) * w[0:3], ss.gyro_bias)
    accel_bias = jnp.where(take[1], ss.accel_bias + params.accel_bias_walk * jnp.sqrt(elapsed[1]) * w[3:6], ss.accel_bias)
    gyro = om + gyro_bias + params.gyro_noise_density * jnp.sqrt(params.gyro_rate) * w[6:9]
    acc = f_true + accel_bias + params.accel_noise_density * jnp.sqrt(params.accel_rate) * w[9:12]

    # sensor points in the inertial frame and the local surface above them
    points_b = jnp.stack([params.depth_position_b, params.gps_antenna_b, params.pitot_position_b,
                          params.baro_position_b])
    points_e = p + matvec(R[None], points_b)
    eta = surface_elevation(env, points_e[:, 0], points_e[:, 1], t)
    below = eta - points_e[:, 2]  # m under the surface (negative above)

    # depth: hydrostatic reading relative to the surface; above water the air column (p_atm - rho_air g h)
    depth_true = jnp.where(below[0] >= 0, below[0], below[0] * env.rho_air / env.rho_water)
    depth = depth_true + ss.depth_bias + params.depth_noise * w[12]

    # GPS and pitot: usable after being dry for the reacquisition / drain time
    wet = below[1:3] > 0
    dry_since = jnp.where(ss.wet & ~wet, t, ss.dry_since)
    ready = ~wet & (t - dry_since >= jnp.stack([params.gps_reacquisition, params.pitot_drain_time]))
    v_ant_e = matvec(R, v_b + cross(om, params.gps_antenna_b))
    sig_p = jnp.stack([params.gps_horizontal_noise, params.gps_horizontal_noise, params.gps_vertical_noise])
    gps_p = points_e[1] + sig_p * w[13:16]
    gps_v = v_ant_e + params.gps_velocity_noise * w[16:19]
    fix = take[3] & ready[0]

    wind_e = jnp.stack(wind_at(env, p[0], p[1], t))  # at the CG (the gusts are uniform over the vehicle)
    u = v_b + cross(om, params.pitot_position_b) - matTvec(R, wind_e)
    v_axis = jnp.sum(params.pitot_axis_b * u)
    q = 0.5 * env.rho_air * v_axis * jnp.abs(v_axis) + ss.pitot_bias + params.pitot_pressure_noise * w[19]
    airspeed = jnp.sign(q) * jnp.sqrt(2 * jnp.abs(q) / env.rho_air)
    pitot_new = take[4] & ready[1]

    # barometer: static pressure at the port relative to the zero (mean surface, still atmosphere), as a
    # pressure altitude -dp / (rho_air g). In air dp = -rho_air g z; under the local surface eta the
    # water column is added to the air pressure there: dp = -rho_air g eta + rho_water g (eta - z).
    # An optional static-port error c q at the port's airspeed; the offset walks over the elapsed time.
    g = env.gravity
    z_b, eta_b = points_e[3, 2], eta[3]
    dp = jnp.where(below[3] > 0, -env.rho_air * g * eta_b + env.rho_water * g * below[3], -env.rho_air * g * z_b)
    u_baro = v_b + cross(om, params.baro_position_b) - matTvec(R, wind_e)
    dp = dp + jnp.where(below[3] > 0, 0.0, params.baro_dynamic_coefficient * 0.5 * env.rho_air * jnp.sum(u_baro * u_baro))
    baro_bias = jnp.where(take[5], ss.baro_bias + params.baro_bias_walk * jnp.sqrt(elapsed[5]) * w_baro[0], ss.baro_bias)
    dp = dp + baro_bias + params.baro_pressure_noise * w_baro[1]
    res = params.baro_resolution
    dp = jnp.where(res > 0, jnp.round(dp / jnp.where(res > 0, res, 1.0)) * res, dp)
    baro = -dp / (env.rho_air * g)

    meas = Measurements(
        gyro_b=jnp.where(take[0], gyro, m.gyro_b), accel_b=jnp.where(take[1], acc, m.accel_b),
        depth=jnp.where(take[2], depth, m.depth),
        gps_position_e=jnp.where(fix, gps_p, m.gps_position_e), gps_velocity_e=jnp.where(fix, gps_v, m.gps_velocity_e),
        gps_valid=ready[0], gps_time=jnp.where(fix, index[3].astype(dtype) / params.gps_rate, m.gps_time),
        airspeed=jnp.where(pitot_new, airspeed, m.airspeed), airspeed_valid=ready[1],
        baro_altitude=jnp.where(take[5], baro, m.baro_altitude))
    new = SensorState(key=key, gyro_bias=gyro_bias, accel_bias=accel_bias, depth_bias=ss.depth_bias,
                      pitot_bias=ss.pitot_bias, baro_bias=baro_bias, last_sample=jnp.where(take, index, ss.last_sample),
                      dry_since=dry_since, wet=wet, meas=meas)
    return new, meas


# --------------------------------------------------------------------------- the estimator
N_ERROR = 17  # error state: position, velocity, attitude (inertial axes), gyro bias, accelerometer bias, wind (x, y)
N_ROWS = 12  # rows per call: GPS position (3) and velocity (3), airspeed and zero sideslip (2), height (1), gravity (3)
N_GATED = 8  # the GPS and air rows pass the innovation gate; the height row is not gated (a height estimate that the gate
# once refused would never be corrected again: seen over waves, where the depth row's error from the unknown surface
# passed 5 sigma, the estimate drifted and was 200 m off after the exit), the gravity rows by the accelerometer's magnitude
_P, _V, _TH, _BG, _BA = (slice(3 * i, 3 * i + 3) for i in range(5))
_W = slice(15, 17)


def estimator_init(params: SensorParams, state: State) -> EstimatorState:
    """Estimate started at a known state (aligned at launch), the bias estimates at zero, the
    covariance diagonal from the ``initial_*`` standard deviations of the estimator section."""
    ep = params.estimator
    R = R_from_quat(state.quat_be)
    zero3 = jnp.zeros_like(state.omega_b)
    sig = jnp.concatenate([jnp.broadcast_to(s, (3,)) for s in (ep.initial_position, ep.initial_velocity,
                                                                 ep.initial_attitude, ep.initial_gyro_bias,
                                                                 ep.initial_accel_bias)]
                          + [jnp.broadcast_to(ep.initial_wind, (2,))]).astype(zero3.dtype)
    return EstimatorState(state.quat_be, zero3, zero3, state.position_e, matvec(R, state.velocity_b),
                          jnp.diag(sig * sig), jnp.asarray(-jnp.inf, zero3.dtype), zero3)


def _held_variance(sigma, rate, dt):
    """Variance given to a held sample fused at every call: sigma^2 times the calls per sample
    (a sample seen n times carries the information of one)."""
    calls = jnp.where(dt > 0, 1.0 / jnp.where(dt > 0, rate * dt, 1.0), 1.0)
    return sigma * sigma * jnp.maximum(calls, 1.0)


def estimate_state(params: SensorParams, est: EstimatorState, meas: Measurements, env: Environment, dt,
                   actuators: State):
    """Advance the estimate by dt with the held measurements; returns (estimator state, State).

    An error-state (multiplicative) extended Kalman filter of 17 states (docs/sensors.md):
    position, velocity, attitude error (inertial axes), gyro bias, accelerometer bias and the
    horizontal wind (a random walk; observed only by the air rows, with ``wind_rows`` = 1).
    Prediction: strapdown integration of the bias-corrected gyro and accelerometer, covariance
    ``P = F P F^T + Q`` with the estimator section's noise densities. Corrections, one scalar row
    at a time (the GPS's and the air rows gated at ``innovation_gate`` standard deviations of
    their innovation): the GPS position (antenna lever arm) and velocity at each new fix; with
    ``wind_rows`` = 1 and the pitot above ``wind_min_airspeed``, its airspeed and (the nose within
    ``wind_max_pitch`` of level) zero sideslip; the height from the depth
    sensor while it reads more than ``depth_wet_depth`` (the mean surface taken at 0), else from
    the barometer while it reads above ``-baro_wet_altitude`` (not innovation-gated: a refused
    height would never be corrected again); and, only while the GPS is not
    valid (under water, on the water, just out of it), the accelerometer as the gravity
    direction, while its magnitude is within ``accel_gate * g`` of g (not innovation-gated: a
    large tilt error must still be corrected). With the GPS the tilt is
    observed through the velocity (the specific force couples the two), so that sustained
    accelerations (the pitch-over, a hover's tilt) do not pull the attitude as a gravity
    reference would. Without the GPS the horizontal velocity is modelled as decaying to zero
    with ``dead_reckoning_tau`` from a spread of ``dead_reckoning_speed`` (mean and covariance
    alike, so that the position's uncertainty grows under water and the first fix after it
    passes the gate).

    ``actuators`` supplies the rotor speeds, wing angles and rates and Wagner states of the
    returned State, taken as measured exactly (ESC and servo feedback).
    """
    ep = params.estimator
    dtype = est.position_e.dtype
    g = env.gravity
    zero = jnp.zeros_like(g)
    up_g = jnp.stack([zero, zero, g])
    eye3 = jnp.eye(3, dtype=dtype)

    # prediction: the nominal state by the bias-corrected IMU, the covariance by F = I + A dt
    R = R_from_quat(est.quat_be)
    f = meas.accel_b - est.accel_bias
    omega = meas.gyro_b - est.gyro_bias
    a_e = matvec(R, f) - up_g
    pos = est.position_e + est.velocity_e * dt + 0.5 * a_e * dt * dt
    vel = est.velocity_e + a_e * dt
    q = quat_normalize(est.quat_be + dt * quat_derivative(est.quat_be, omega))
    # without the GPS the horizontal velocity is a first-order (Ornstein-Uhlenbeck) process about zero:
    # decay 1/tau, driven so that its spread settles at dead_reckoning_speed (the mean decays below)
    lost = ~meas.gps_valid
    horizontal = jnp.stack([jnp.ones_like(g), jnp.ones_like(g), zero])
    decay = jnp.where(lost, dt / ep.dead_reckoning_tau, 0.0) * horizontal
    F = jnp.eye(N_ERROR, dtype=dtype)
    F = F.at[_P, _V].set(eye3 * dt)
    F = F.at[_V, _V].add(-jnp.diag(decay))
    F = F.at[_V, _TH].set(-skew(matvec(R, f)) * dt)
    F = F.at[_V, _BA].set(-R * dt)
    F = F.at[_TH, _BG].set(-R * dt)
    q_diag = jnp.concatenate([jnp.broadcast_to(s * s, (3,)) for s in (
        zero, ep.accel_noise_density, ep.gyro_noise_density, ep.gyro_bias_walk, ep.accel_bias_walk)]
        + [jnp.broadcast_to(ep.wind_random_walk ** 2, (2,))])
    q_diag = q_diag.at[3:6].add(jnp.where(lost, 2 * ep.dead_reckoning_speed ** 2 / ep.dead_reckoning_tau, 0.0)
                                * horizontal)
    P = F @ est.covariance @ F.T + jnp.diag(q_diag * dt)
    R = R_from_quat(q)

    # measurement rows: y (innovation), H (row), r (variance), m (present)
    new_fix = meas.gps_valid & (meas.gps_time != est.gps_time)
    r_ant = matvec(R, params.gps_antenna_b)
    y_gps_p = meas.gps_position_e - (pos + r_ant)
    y_gps_v = meas.gps_velocity_e - (vel + matvec(R, cross(omega, params.gps_antenna_b)))
    h_gps_p = jnp.zeros((3, N_ERROR), dtype).at[:, _P].set(eye3).at[:, _TH].set(-skew(r_ant))
    h_gps_v = jnp.zeros((3, N_ERROR), dtype).at[:, _V].set(eye3)
    r_gps_p = jnp.stack([ep.gps_horizontal_noise, ep.gps_horizontal_noise, ep.gps_vertical_noise]) ** 2
    r_gps_v = jnp.broadcast_to(ep.gps_velocity_noise ** 2, (3,))

    wet = meas.depth > ep.depth_wet_depth
    baro_dry = meas.baro_altitude > -ep.baro_wet_altitude
    z_depth = -meas.depth - matvec(R, params.depth_position_b)[2]
    z_baro = meas.baro_altitude - matvec(R, params.baro_position_b)[2]
    y_z = jnp.where(wet, z_depth, z_baro) - pos[2]
    h_z = jnp.zeros((1, N_ERROR), dtype).at[0, 2].set(1.0)
    r_z = jnp.where(wet, _held_variance(ep.depth_noise, params.depth_rate, dt),
                    _held_variance(ep.baro_noise, params.baro_rate, dt))

    f_norm = jnp.sqrt(jnp.sum(meas.accel_b * meas.accel_b))
    gravity_ok = ~meas.gps_valid & (jnp.abs(f_norm - g) < ep.accel_gate * g)
    y_grav = f - matTvec(R, up_g)
    h_grav = jnp.zeros((3, N_ERROR), dtype).at[:, _TH].set(R.T @ skew(up_g)).at[:, _BA].set(eye3)
    r_grav = jnp.broadcast_to(_held_variance(ep.gravity_noise, params.accel_rate, dt), (3,))

    # the air: the pitot's airspeed along its axis a (the probe's own motion omega x r included) and, in
    # wing-borne flight, zero sideslip at the CG (a fixed wing flies into the wind: EKF2's synthetic
    # sideslip row), h = axis . (v - w); perturbed, axis -> axis + dtheta x axis: d h / d theta = axis x (v - w)
    wind3 = jnp.concatenate([est.wind_e[:2], zero[None]])
    v_air = vel - wind3
    a_pitot, a_side = matvec(R, params.pitot_axis_b), R[:, 1]
    probe = jnp.sum(params.pitot_axis_b * cross(omega, params.pitot_position_b))
    y_air = jnp.stack([meas.airspeed - (jnp.dot(a_pitot, v_air) + probe), -jnp.dot(a_side, v_air)])
    h_air = jnp.zeros((2, N_ERROR), dtype).at[:, _V].set(jnp.stack([a_pitot, a_side]))
    h_air = h_air.at[:, _TH].set(jnp.stack([cross(a_pitot, v_air), cross(a_side, v_air)]))
    h_air = h_air.at[:, _W].set(-jnp.stack([a_pitot[:2], a_side[:2]]))
    flying = (ep.wind_rows > 0.5) & meas.airspeed_valid & (meas.airspeed > ep.wind_min_airspeed)
    nose_level = jnp.abs(R[2, 0]) < jnp.sin(ep.wind_max_pitch)
    r_air = jnp.stack([_held_variance(ep.airspeed_noise, params.pitot_rate, dt),
                       (ep.sideslip_noise * jnp.maximum(meas.airspeed, ep.wind_min_airspeed)) ** 2])

    y = jnp.concatenate([y_gps_p, y_gps_v, y_air, y_z[None], y_grav])
    H = jnp.concatenate([h_gps_p, h_gps_v, h_air, h_z, h_grav])
    r = jnp.concatenate([r_gps_p, r_gps_v, r_air, r_z[None], r_grav])
    present = jnp.concatenate([jnp.broadcast_to(new_fix, (6,)), jnp.stack([flying, flying & nose_level]),
                               (wet | baro_dry)[None], jnp.broadcast_to(gravity_ok, (3,))]) & (dt > 0)

    def fuse(i, carry):
        dx, P = carry
        h = H[i]
        Ph = P @ h
        s = h @ Ph + r[i]
        nu = y[i] - h @ dx
        use = present[i] & ((nu * nu <= ep.innovation_gate ** 2 * s) | (i >= N_GATED))
        k = jnp.where(use, Ph / s, 0.0)
        A = jnp.eye(N_ERROR, dtype=dtype) - jnp.outer(k, h)
        return dx + k * nu, A @ P @ A.T + r[i] * jnp.outer(k, k)

    dx, P = jax.lax.fori_loop(0, N_ROWS, fuse, (jnp.zeros(N_ERROR, dtype), P))
    P = 0.5 * (P + P.T)

    # injection: the error estimate moves the nominal state (the attitude by a small rotation in inertial axes)
    pos, vel = pos + dx[_P], vel + dx[_V]
    dq = jnp.concatenate([jnp.ones((1,), dtype), 0.5 * dx[_TH]])
    q = quat_normalize(quat_mul(dq, q))
    gyro_bias, accel_bias = est.gyro_bias + dx[_BG], est.accel_bias + dx[_BA]
    wind_e = wind3 + jnp.concatenate([dx[_W], zero[None]])
    vel = vel * (1 - decay)
    gps_time = jnp.where(new_fix, meas.gps_time, est.gps_time)

    R = R_from_quat(q)
    new = EstimatorState(q, gyro_bias, accel_bias, pos, vel, P, gps_time, wind_e)
    estimate = replace(actuators, position_e=pos, quat_be=q, velocity_b=matTvec(R, vel),
                       omega_b=meas.gyro_b - gyro_bias)
    return new, estimate


# --------------------------------------------------------------------------- the switch
@pytree
class SensedInputs:
    """Inputs of :class:`Sensed`: the wrapped controller's, the sensors, the environment they see, a key."""

    inner: Any
    sensors: SensorParams
    env: Environment
    key: jax.Array  # uint32 (2,)


@pytree
class SensedState:
    """Controller state of :class:`Sensed`: the wrapped controller's and everything sensed (logged)."""

    inner: Any
    sensors: SensorState
    estimator: EstimatorState
    estimate: State  # what a "sensed" controller is handed
    velocity_e: jax.Array  # (3,) m/s, true CG velocity at the previous call (for the acceleration)
    time: jax.Array  # s, time of the previous call (-inf before the first)


def sensed_inputs(inner, sensors: SensorParams, env: Environment, key=0) -> SensedInputs:
    """Inputs for :class:`Sensed`; ``key`` is a seed or a legacy uint32 (2,) key."""
    key = jax.random.PRNGKey(key) if isinstance(key, int) else jnp.asarray(key, jnp.uint32)
    return SensedInputs(inner, sensors, env, key)


@dataclasses.dataclass(frozen=True)
class Sensed:
    """Runs the sensors and the estimator at every call and hands the wrapped controller either
    the true state (``source="true"``) or the estimate (``"sensed"``).

    Inside a controller only the state is known, so the accelerometer's acceleration is the
    backward difference of the true inertial velocity between calls (lagging by half a call
    period; zero at the first call). Sensors and estimate run in both modes and are logged in
    the controller state, so that a "true" run shows what the sensors would have said.
    The sensor parameters live in the inputs (:func:`sensed_inputs`), keeping this hashable.
    """

    controller: Any
    source: str = "sensed"

    def __post_init__(self):
        if self.source not in STATE_SOURCES:
            raise ValueError(f"state source {self.source!r}: expected one of {', '.join(STATE_SOURCES)}")

    def check_ctrl_dt(self, ctrl_dt: float):
        check = getattr(self.controller, "check_ctrl_dt", None)
        if check is not None:
            check(ctrl_dt)

    def init(self, inputs: SensedInputs, state: State) -> SensedState:
        dtype = state.position_e.dtype
        return SensedState(self.controller.init(inputs.inner, state), sensor_init(inputs.sensors, inputs.key),
                           estimator_init(inputs.sensors, state), state, jnp.zeros(3, dtype), jnp.asarray(-jnp.inf, dtype))

    def __call__(self, inputs: SensedInputs, cs: SensedState, t, state: State):
        R = R_from_quat(state.quat_be)
        v_e = matvec(R, state.velocity_b)
        dt = t - cs.time
        started = jnp.isfinite(dt) & (dt > 0)
        dt_safe = jnp.where(started, dt, 1.0)
        a_e = jnp.where(started, (v_e - cs.velocity_e) / dt_safe, 0.0)
        f_b = matTvec(R, a_e) - gravity_b(state.quat_be, inputs.env.gravity)
        ss, meas = sensor_step(inputs.sensors, cs.sensors, state, f_b, inputs.env, t)
        est, estimate = estimate_state(inputs.sensors, cs.estimator, meas, inputs.env, jnp.where(started, dt, 0.0),
                                       state)
        seen = state if self.source == "true" else estimate
        # a controller that can fly through the air (``with_wind``) is told the estimated wind on the estimate
        told = getattr(self.controller, "with_wind", None)
        inner_inputs = told(inputs.inner, est.wind_e) if told is not None and self.source == "sensed" else inputs.inner
        inner, controls = self.controller(inner_inputs, cs.inner, t, seen)
        return SensedState(inner, ss, est, estimate, v_e, jnp.asarray(t, v_e.dtype)), controls


# --------------------------------------------------------------------------- the file
def load_sensors(path: str | Path | None = None, vehicle=None, dtype=jnp.float64) -> SensorParams:
    """Load and check a sensor file (default: the shipped one) as arrays of dtype.

    Positions in the file are in the vehicle datum frame; given ``vehicle`` (VehicleParams) they
    are moved to be relative to its CG, otherwise the datum is taken as the CG.
    """
    path = Path(path) if path is not None else default_sensor_path()
    return sensors_from_dict(read_toml(path, SensorFileError), str(path),
                             None if vehicle is None else np.asarray(vehicle.cg_datum), dtype)


def sensors_from_dict(raw: dict, file: str = "<sensors>", cg_datum=None, dtype=jnp.float64) -> SensorParams:
    """Check a parsed sensor file and convert it (``file`` names it in the errors)."""
    return reraise_as(SensorFileError, _sensors_from_dict, raw, file, cg_datum, dtype)


def _sensors_from_dict(raw, file, cg_datum, dtype):
    cg = np.zeros(3) if cg_datum is None else np.asarray(cg_datum, float)
    top = _Section(file, "", raw)
    check_meta(top)
    out = {}

    def section(name, spec):
        sec = top.sub(name)
        for key, field, unit, kind in spec:
            if kind == "positive":
                v = sec.param(key, unit, minimum=0.0, exclusive_min=True)
            elif kind == "real":
                v = sec.param(key, unit)
            elif kind == "switch":
                v = float(sec.param(key, unit, integer=True, minimum=0, maximum=1))
            elif kind == "position":
                v = sec.param(key, unit, (3,)) - cg
            elif kind == "axis":
                v = sec.param(key, unit, (3,))
                n = float(np.linalg.norm(v))
                if abs(n - 1.0) > 1e-6:
                    sec.fail(f"{name}.{key}", f"must be a unit vector, has length {n:g}")
            else:
                v = sec.param(key, unit, minimum=0.0)
            out[field] = v
        sec.done()

    noise = "nonnegative"
    section("gyro", [("noise_density", "gyro_noise_density", "rad/s/sqrt(Hz)", noise),
                     ("bias", "gyro_bias_std", "rad/s", noise),
                     ("bias_random_walk", "gyro_bias_walk", "rad/s/sqrt(s)", noise),
                     ("rate", "gyro_rate", "Hz", "positive")])
    section("accelerometer", [("noise_density", "accel_noise_density", "m/s^2/sqrt(Hz)", noise),
                              ("bias", "accel_bias_std", "m/s^2", noise),
                              ("bias_random_walk", "accel_bias_walk", "m/s^2/sqrt(s)", noise),
                              ("rate", "accel_rate", "Hz", "positive")])
    section("depth", [("noise", "depth_noise", "m", noise), ("bias", "depth_bias_std", "m", noise),
                      ("rate", "depth_rate", "Hz", "positive"), ("position", "depth_position_b", "m", "position")])
    section("gps", [("horizontal_noise", "gps_horizontal_noise", "m", noise),
                    ("vertical_noise", "gps_vertical_noise", "m", noise),
                    ("velocity_noise", "gps_velocity_noise", "m/s", noise), ("rate", "gps_rate", "Hz", "positive"),
                    ("reacquisition_time", "gps_reacquisition", "s", noise),
                    ("antenna_position", "gps_antenna_b", "m", "position")])
    section("barometer", [("pressure_noise", "baro_pressure_noise", "Pa", noise),
                          ("resolution", "baro_resolution", "Pa", noise),
                          ("bias", "baro_bias_std", "Pa", noise),
                          ("bias_random_walk", "baro_bias_walk", "Pa/sqrt(s)", noise),
                          ("rate", "baro_rate", "Hz", "positive"),
                          ("dynamic_pressure_coefficient", "baro_dynamic_coefficient", "-", "real"),
                          ("position", "baro_position_b", "m", "position")])
    section("airspeed", [("pressure_noise", "pitot_pressure_noise", "Pa", noise),
                         ("pressure_bias", "pitot_pressure_bias_std", "Pa", noise),
                         ("rate", "pitot_rate", "Hz", "positive"), ("drain_time", "pitot_drain_time", "s", noise),
                         ("axis", "pitot_axis_b", "-", "axis"), ("position", "pitot_position_b", "m", "position")])
    sensor_fields = dict(out)
    out.clear()
    section("estimator", [("gyro_noise_density", "gyro_noise_density", "rad/s/sqrt(Hz)", "positive"),
                          ("gyro_bias_random_walk", "gyro_bias_walk", "rad/s/sqrt(s)", "positive"),
                          ("accel_noise_density", "accel_noise_density", "m/s^2/sqrt(Hz)", "positive"),
                          ("accel_bias_random_walk", "accel_bias_walk", "m/s^2/sqrt(s)", "positive"),
                          ("gps_horizontal_noise", "gps_horizontal_noise", "m", "positive"),
                          ("gps_vertical_noise", "gps_vertical_noise", "m", "positive"),
                          ("gps_velocity_noise", "gps_velocity_noise", "m/s", "positive"),
                          ("baro_noise", "baro_noise", "m", "positive"),
                          ("depth_noise", "depth_noise", "m", "positive"),
                          ("gravity_noise", "gravity_noise", "m/s^2", "positive"),
                          ("accel_gate", "accel_gate", "-", "positive"),
                          ("innovation_gate", "innovation_gate", "-", "positive"),
                          ("dead_reckoning_tau", "dead_reckoning_tau", "s", "positive"),
                          ("dead_reckoning_speed", "dead_reckoning_speed", "m/s", "positive"),
                          ("depth_wet_depth", "depth_wet_depth", "m", noise),
                          ("baro_wet_altitude", "baro_wet_altitude", "m", "positive"),
                          ("initial_position", "initial_position", "m", "positive"),
                          ("initial_velocity", "initial_velocity", "m/s", "positive"),
                          ("initial_attitude", "initial_attitude", "rad", "positive"),
                          ("initial_gyro_bias", "initial_gyro_bias", "rad/s", "positive"),
                          ("initial_accel_bias", "initial_accel_bias", "m/s^2", "positive"),
                          ("wind_random_walk", "wind_random_walk", "m/s/sqrt(s)", "positive"),
                          ("initial_wind", "initial_wind", "m/s", "positive"),
                          ("airspeed_noise", "airspeed_noise", "m/s", "positive"),
                          ("sideslip_noise", "sideslip_noise", "rad", "positive"),
                          ("wind_min_airspeed", "wind_min_airspeed", "m/s", "positive"),
                          ("wind_max_pitch", "wind_max_pitch", "rad", "positive"),
                          ("wind_rows", "wind_rows", "-", "switch")])
    top.done()
    a = lambda x: jnp.asarray(x, dtype)
    est = EstimatorParams(**{k: a(v) for k, v in out.items()})
    return SensorParams(**{k: a(v) for k, v in sensor_fields.items()}, estimator=est)


def noise_free(params: SensorParams) -> SensorParams:
    """The same sensors without noise or bias (rates, placement, delays, resolution and gains kept)."""
    zero = lambda x: jnp.zeros_like(x)
    fields = ("gyro_noise_density", "gyro_bias_std", "gyro_bias_walk", "accel_noise_density", "accel_bias_std",
              "accel_bias_walk", "depth_noise", "depth_bias_std", "gps_horizontal_noise", "gps_vertical_noise",
              "gps_velocity_noise", "pitot_pressure_noise", "pitot_pressure_bias_std", "baro_pressure_noise",
              "baro_bias_std", "baro_bias_walk")
    return replace(params, **{k: zero(getattr(params, k)) for k in fields})


__all__ = ["EstimatorParams", "EstimatorState", "Measurements", "SENSORS", "STATE_SOURCES", "Sensed", "SensedInputs",
           "SensedState", "SensorFileError", "SensorParams", "SensorState", "StateSource", "estimate_state",
           "estimator_init", "gravity_b", "load_sensors", "noise_free", "sensed_inputs", "sensor_init", "sensor_step",
           "sensors_from_dict", "specific_force"]
