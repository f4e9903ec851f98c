"""Sensors (IMU, depth, GPS, airspeed, barometer), an attitude and position estimator, and the switch that
lets a controller run on the sensed or the true state (docs/sensors.md).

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

from ..environment import surface_elevation
from ..core.frames import R_from_quat, cross, matTvec, matvec, quat_derivative, quat_normalize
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
    """Gains of :func:`estimate_state` (Mahony attitude filter, complementary position filter)."""

    attitude_kp: jax.Array  # 1/s, proportional gain of the gravity-direction correction
    attitude_ki: jax.Array  # 1/s^2, integral gain (gyro-bias estimate)
    accel_gate: jax.Array  # -, the accelerometer corrects attitude only while ||f - a| - g| < gate * g
    accel_fix_gap: jax.Array  # s, two GPS fixes at most this far apart give the acceleration a
    position_bandwidth: jax.Array  # rad/s, natural frequency of the z loop on depth (damping ratio 1)
    velocity_gain: jax.Array  # 1/s, pull of the velocity estimate towards the GPS velocity
    dead_reckoning_tau: jax.Array  # s, horizontal velocity decays with this time constant without GPS
    gps_bandwidth: jax.Array  # rad/s, natural frequency of the loops on the GPS position (damping ratio 1)
    depth_wet_depth: jax.Array  # m, a depth reading above this is taken as the depth port under water
    baro_bandwidth: jax.Array  # rad/s, natural frequency of the z loop on the barometer (damping ratio 1)
    baro_wet_altitude: jax.Array  # m, a pressure altitude below -this is taken as the port under water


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
    position_e: jax.Array  # (3,) m, CG
    velocity_e: jax.Array  # (3,) m/s, CG, inertial axes
    gps_time: jax.Array  # s, time of the last GPS fix used (-inf: none)
    gps_velocity_e: jax.Array  # (3,) m/s, CG velocity of that fix
    accel_e: jax.Array  # (3,) m/s^2, inertial CG acceleration between the last two consecutive fixes
    accel_valid: jax.Array  # bool, accel_e is from two consecutive fixes and the GPS is still valid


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

    u = v_b + cross(om, params.pitot_position_b) - matTvec(R, env.wind_e)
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
    u_baro = v_b + cross(om, params.baro_position_b) - matTvec(R, env.wind_e)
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
def estimator_init(state: State) -> EstimatorState:
    """Estimate started at a known state (aligned at launch); the gyro-bias estimate at zero."""
    R = R_from_quat(state.quat_be)
    zero3 = jnp.zeros_like(state.omega_b)
    return EstimatorState(state.quat_be, zero3, state.position_e, matvec(R, state.velocity_b),
                          jnp.asarray(-jnp.inf, zero3.dtype), zero3, zero3, jnp.asarray(False))


def estimate_state(params: SensorParams, est: EstimatorState, meas: Measurements, env: Environment, dt,
                   actuators: State):
    """Advance the estimate by dt with the held measurements; returns (estimator state, State).

    Attitude: Mahony's explicit complementary filter. With the measured up direction
    a = f / |f| and the estimated one v = R^T e_z, the error e = a x v turns the estimate
    towards the measurement: omega = gyro - b + k_p e, b' = -k_i e, q' = q (0, omega) / 2.
    The correction is gated off while |f| differs from g by more than ``accel_gate * g``.
    Heading is gyro-integrated only (nothing here observes it).

    Position and velocity (inertial): strapdown prediction with a = R f + (0, 0, -g), corrected
    towards the position measurements with gains 2 w, w^2 (a critically damped loop of
    ``position_bandwidth`` w) and, at each new fix, towards the GPS velocity by the share
    ``1 - exp(-velocity_gain / gps_rate)``. Measurements:
    z from depth while it reads more than ``depth_wet_depth`` (its port under water; the mean
    surface taken at 0); else from the barometer
    while its reading is above ``-baro_wet_altitude`` (its port dry; loop bandwidth
    ``baro_bandwidth``); else from the GPS. x, y from the GPS. Without a fix the horizontal
    velocity decays with ``dead_reckoning_tau``.

    ``actuators`` supplies the rotor speeds, wing angles and rates and Wagner states of the
    returned State, taken as measured exactly (ESC and servo feedback).
    """
    ep = params.estimator
    g = env.gravity
    R = R_from_quat(est.quat_be)

    # the CG acceleration from two consecutive GPS velocity fixes (lever arm removed)
    new_fix = meas.gps_valid & (meas.gps_time != est.gps_time)
    v_fix = meas.gps_velocity_e - matvec(R, cross(meas.gyro_b - est.gyro_bias, params.gps_antenna_b))
    interval = meas.gps_time - est.gps_time
    consecutive = interval <= ep.accel_fix_gap
    a_fix = (v_fix - est.gps_velocity_e) / jnp.where(consecutive, interval, 1.0)
    accel_e = jnp.where(new_fix & consecutive, a_fix, est.accel_e)
    accel_valid = jnp.where(new_fix, consecutive, est.accel_valid) & meas.gps_valid
    gps_time = jnp.where(new_fix, meas.gps_time, est.gps_time)
    gps_velocity = jnp.where(new_fix, v_fix, est.gps_velocity_e)

    # gravity reference: the specific force less the GPS acceleration (in body axes) where known
    f = meas.accel_b - jnp.where(accel_valid, matTvec(R, accel_e), 0.0)
    f_norm = jnp.sqrt(jnp.sum(f * f))
    up_est = R[2]  # R^T e_z
    trust = jnp.abs(f_norm - g) < ep.accel_gate * g
    e = jnp.where(trust, cross(f / jnp.where(f_norm > 0, f_norm, 1.0), up_est), 0.0)
    f = meas.accel_b
    bias = est.gyro_bias - ep.attitude_ki * e * dt
    omega = meas.gyro_b - bias
    q = quat_normalize(est.quat_be + dt * quat_derivative(est.quat_be, omega + ep.attitude_kp * e))
    R = R_from_quat(q)

    a_e = matvec(R, f) + jnp.stack([jnp.zeros_like(g), jnp.zeros_like(g), -g])
    vel = est.velocity_e + a_e * dt
    pos = est.position_e + vel * dt
    wet = meas.depth > ep.depth_wet_depth
    z_depth = -meas.depth - matvec(R, params.depth_position_b)[2]
    baro_dry = meas.baro_altitude > -ep.baro_wet_altitude
    z_baro = meas.baro_altitude - matvec(R, params.baro_position_b)[2]
    gps_cg = meas.gps_position_e - matvec(R, params.gps_antenna_b)
    z_meas = jnp.where(wet, z_depth, jnp.where(baro_dry, z_baro, gps_cg[2]))
    y = jnp.stack([gps_cg[0], gps_cg[1], z_meas])
    mask = jnp.stack([meas.gps_valid, meas.gps_valid, wet | baro_dry | meas.gps_valid])
    err = jnp.where(mask, y - pos, 0.0)
    w_z = jnp.where(wet, ep.position_bandwidth, jnp.where(baro_dry, ep.baro_bandwidth, ep.gps_bandwidth))
    wn = jnp.stack([ep.gps_bandwidth, ep.gps_bandwidth, w_z])
    pos = pos + 2 * wn * dt * err
    vel = vel + wn * wn * dt * err
    # the GPS velocity corrects at its fixes only (a held fix is up to a period old): per fix the share
    # 1 - exp(-velocity_gain / gps_rate), the same time constant as a continuous pull
    k_fix = 1 - jnp.exp(-ep.velocity_gain / params.gps_rate)
    vel = jnp.where(new_fix, vel + k_fix * (v_fix - vel), vel)
    leak = jnp.stack([dt / ep.dead_reckoning_tau, dt / ep.dead_reckoning_tau, jnp.zeros_like(dt)])
    vel = jnp.where(meas.gps_valid, vel, vel * (1 - leak))

    new = EstimatorState(q, bias, pos, vel, gps_time, gps_velocity, accel_e, accel_valid)
    estimate = replace(actuators, position_e=pos, quat_be=q, velocity_b=matTvec(R, vel), omega_b=omega)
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
                           estimator_init(state), state, jnp.zeros(3, dtype), jnp.asarray(-jnp.inf, dtype))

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
        inner, controls = self.controller(inputs.inner, cs.inner, t, seen)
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
    section("estimator", [("attitude_kp", "attitude_kp", "1/s", noise), ("attitude_ki", "attitude_ki", "1/s^2", noise),
                          ("accel_gate", "accel_gate", "-", "positive"),
                          ("accel_fix_gap", "accel_fix_gap", "s", "positive"),
                          ("position_bandwidth", "position_bandwidth", "rad/s", noise),
                          ("velocity_gain", "velocity_gain", "1/s", noise),
                          ("dead_reckoning_tau", "dead_reckoning_tau", "s", "positive"),
                          ("gps_bandwidth", "gps_bandwidth", "rad/s", noise),
                          ("depth_wet_depth", "depth_wet_depth", "m", noise),
                          ("baro_bandwidth", "baro_bandwidth", "rad/s", noise),
                          ("baro_wet_altitude", "baro_wet_altitude", "m", "positive")])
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
