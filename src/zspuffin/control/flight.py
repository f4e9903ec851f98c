"""Flight control: cascaded hover loops and the tilt-rotor allocation.

Vertical flight is flown in the tail-sitter attitude: body x (the thrust axis at zero tilt)
points up, the belly faces the heading's opposite direction. The cascade, as the paper's
flight controller (position, then velocity), with attitude and body-rate inner loops:

    v_d = sat(K_p (p_d - p), v_max)                          position -> velocity (inertial)
    a_d = K_v (v_d - v) + K_i int(v_d - v) + g e_z           velocity -> acceleration
    f_d = m a_d, tilted at most max_tilt from the vertical    thrust vector
    R_d = [x_d, y_d, z_d],  x_d = f_d / |f_d|,  z_d = heading projected normal to x_d
    omega_d = -K_R vee(R_d^T R - R^T R_d) / 2                 attitude (geometric, Lee et al.)
    M = J (K_w (omega_d - omega) + K_wi int(...)) + omega x J omega      body rates
    T = f_d . x_b                                             thrust along the current body x

Allocation. With u_i = T_i cos(gamma_i) and v_i = T_i sin(gamma_i) (rotor i's thrust along
and across body x; gamma_i the tilt of the wing it rides on), the body force along x and the
three moments about the CG are linear:

    F_x = u_1 + u_2
    M_x = y_1 v_1 + y_2 v_2 - k_Q (s_1 u_1 + s_2 u_2)
    M_y = z_h (u_1 + u_2) - x_h (v_1 + v_2)
    M_z = -(y_1 u_1 + y_2 u_2) - k_Q (s_1 v_1 + s_2 v_2)

(y_i the hub's lateral position, x_h, z_h the tilt hinge's position relative to the CG: the
thrust line of a tilted rotor passes the hinge at the same distance for every tilt; s_i the
spin direction, k_Q = C_P D / (2 pi C_T) the torque per unit thrust). The 4x4 map is inverted
once; a command beyond the limits (thrust range, tilt range) is met by scaling the moments
down until it fits (thrust first), then by clipping. Thrust becomes throttle through the
rotors' static thrust table in air (components/rotor.py).
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..analysis import trim as trim_mod
from ..analysis.trim import settled_derivative_host
from ..components.rotor import propeller, static_table
from ..core.frames import R_from_quat, cross, euler_from_quat, matTvec, matvec, quat_from_euler
from ..core.types import Controls, VehicleParams, pytree
from ..environment import make_environment
from ..physics import state_derivative
from ..vehicle.loader import _Section, check_meta, read_toml, reraise_as
from .gaits import ControllerFileError

SCALES = np.linspace(1.0, 0.0, 11)  # moment scalings tried by the allocation, largest first


def default_flight_path() -> Path:
    return Path(str(resources.files("zspuffin") / "controllers" / "zs_puffin_flight.toml"))


@dataclasses.dataclass(frozen=True)
class FlightConfig:
    """The flight controller file: loop gains and allocation limits (numpy arrays, SI units)."""

    position_gain: np.ndarray
    velocity_gain: np.ndarray
    velocity_integral: np.ndarray
    integral_limit: float
    max_tilt: float
    max_speed: float
    attitude_gain: np.ndarray
    rate_gain: np.ndarray
    rate_integral: np.ndarray
    rate_integral_limit: float
    max_rate: float
    max_tilt_deflection: float
    min_thrust: float
    thrust_margin: float
    collective_shift: float  # share of the rotors' total maximum thrust (see allocate)
    level: dict  # [level] section: forward-flight loop gains (see LEVEL_FIELDS)
    water_exit: dict  # [water_exit] section (see EXIT_FIELDS)


HOVER_FIELDS = {  # key: (unit, shape)
    "position_gain": ("1/s", (3,)), "velocity_gain": ("1/s", (3,)), "velocity_integral": ("1/s^2", (3,)),
    "integral_limit": ("m/s^2", ()), "max_tilt": ("rad", ()), "max_speed": ("m/s", ()),
    "attitude_gain": ("1/s", (3,)), "rate_gain": ("1/s", (3,)), "rate_integral": ("1/s^2", (3,)),
    "rate_integral_limit": ("rad/s^2", ()), "max_rate": ("rad/s", ()),
}
ALLOCATION_FIELDS = {"max_tilt_deflection": ("rad", ()), "min_thrust": ("N", ()), "thrust_margin": ("-", ()),
                     "collective_shift": ("-", ())}
LEVEL_FIELDS = {
    "airspeed_gain": ("1/(m/s)", ()), "airspeed_integral": ("1/m", ()), "altitude_gain": ("rad/m", ()),
    "climb_rate_gain": ("rad/(m/s)", ()), "heading_gain": ("-", ()), "max_bank": ("rad", ()),
    "max_pitch_offset": ("rad", ()), "attitude_gain": ("1/s", (3,)), "rate_gain": ("1/s", (3,)),
    "max_deflection": ("rad", ()),
}
EXIT_FIELDS = {"tilt": ("rad", ()), "throttle": ("-", ()), "ramp_time": ("s", ()), "handover_pitch": ("rad", ()),
               "pitch_time": ("s", ()), "climb": ("m", ()), "rate_gain": ("rad s", ()), "roll_gain": ("1/rad", ()),
               "roll_rate_gain": ("s/rad", ())}


def load_flight_config(path: str | Path | None = None) -> FlightConfig:
    """Read and check a flight controller file (default: the shipped one)."""
    path = Path(path) if path is not None else default_flight_path()
    return reraise_as(ControllerFileError, flight_config_from_dict, read_toml(path, ControllerFileError), str(path))


def flight_config_from_dict(raw: dict, file: str = "<flight controller>") -> FlightConfig:
    top = _Section(file, "", raw)
    check_meta(top)
    values = {}
    for name, fields in (("hover", HOVER_FIELDS), ("allocation", ALLOCATION_FIELDS), ("level", LEVEL_FIELDS),
                         ("water_exit", EXIT_FIELDS)):
        sec = top.sub(name)
        into = values.setdefault(name, {}) if name in ("level", "water_exit") else values
        for key, (unit, shape) in fields.items():
            maximum = 1.0 if key in ("thrust_margin", "throttle", "collective_shift") else None
            v = sec.param(key, unit, shape, minimum=0.0, exclusive_min=key not in ("min_thrust", "collective_shift"),
                          maximum=maximum)
            into[key] = np.asarray(v, float) if shape else float(v)
        sec.done()
    top.done()
    if values["max_tilt"] >= math.pi / 2:
        raise ControllerFileError(file, "hover.max_tilt", "must be below pi/2 (the thrust must hold the weight)")
    return FlightConfig(**values)


@pytree
class Allocation:
    """Numbers of the tilt-rotor allocation for one vehicle (``make_allocation``)."""
    inverse: jnp.ndarray  # (4, 4): [F_x, M_x, M_y, M_z] -> [u_1, u_2, v_1, v_2] at zero base tilt
    hub_y: jnp.ndarray  # (2,) m, lateral hub positions
    hinge_xz: jnp.ndarray  # (2, 2) m, [x, z] of each rotor's tilt hinge relative to the CG
    spin_kq: jnp.ndarray  # (2,) m, spin direction x torque per unit thrust
    thrust_min: jnp.ndarray  # N
    thrust_max: jnp.ndarray  # (2,) N
    tilt_max: jnp.ndarray  # rad
    collective_shift: jnp.ndarray  # N, largest change of the total thrust made to keep the moments
    table_thrust: jnp.ndarray  # (n,) N, static thrust in air at the table's throttles (increasing)
    table_duty: jnp.ndarray  # (n,) -


def check_two_rotors(p: VehicleParams, what: str):
    """ValueError unless the vehicle has the two rotors R1, R2 that ``what`` drives."""
    n = p.rotors.diameter.shape[0]
    if n != 2:
        raise ValueError(f"{what} needs exactly two rotors; the vehicle has {n}")


def effectiveness(p: VehicleParams) -> np.ndarray:
    """The 4x4 map [u_1, u_2, v_1, v_2] -> [F_x, M_x, M_y, M_z] of a two-rotor tilt-rotor."""
    r = p.rotors
    check_two_rotors(p, "the tilt-rotor allocation")
    y = np.asarray(r.hub0_b)[:, 1]
    x_h, z_h = np.asarray(r.hinge_b)[:, 0], np.asarray(r.hinge_b)[:, 2]
    s = np.asarray(r.spin)
    kq = np.asarray(r.cp0) * np.asarray(r.diameter) / (2 * math.pi * np.asarray(r.ct0))
    return np.array([
        [1.0, 1.0, 0.0, 0.0],
        [-kq[0] * s[0], -kq[1] * s[1], y[0], y[1]],
        [z_h[0], z_h[1], -x_h[0], -x_h[1]],
        [-y[0], -y[1], -kq[0] * s[0], -kq[1] * s[1]],
    ])


def make_allocation(p: VehicleParams, cfg: FlightConfig, rho_air: float = 1.204, n_table: int = 21) -> Allocation:
    """Invert the effectiveness map and tabulate static thrust against throttle in air."""
    check_two_rotors(p, "the tilt-rotor allocation")
    duties = np.linspace(0.0, 1.0, n_table)
    rows = static_table(p.rotors, p.battery, rho_air, duties)
    thrust = np.array([row["thrust_N"] for row in rows])
    thrust = np.maximum.accumulate(thrust + 1e-9 * np.arange(n_table))  # strictly increasing for the inverse
    f = lambda x: jnp.asarray(x, jnp.float64)
    r = p.rotors
    kq = np.asarray(r.cp0) * np.asarray(r.diameter) / (2 * math.pi * np.asarray(r.ct0))
    return Allocation(f(np.linalg.inv(effectiveness(p))), f(np.asarray(r.hub0_b)[:, 1]),
                      f(np.asarray(r.hinge_b)[:, [0, 2]]), f(np.asarray(r.spin) * kq), f(cfg.min_thrust),
                      f(np.full(2, cfg.thrust_margin * thrust[-1])), f(cfg.max_tilt_deflection),
                      f(cfg.collective_shift * 2 * cfg.thrust_margin * thrust[-1]), f(thrust), f(duties))


def _inverse_at(a: Allocation, base):
    """The allocation inverse in the thrust frame of a common base tilt (rotated about the hinge axis)."""
    c, s = jnp.cos(base), jnp.sin(base)
    x_h = a.hinge_xz[:, 0] * c + a.hinge_xz[:, 1] * s
    z_h = -a.hinge_xz[:, 0] * s + a.hinge_xz[:, 1] * c
    y, k = a.hub_y, a.spin_kq
    one, zero = jnp.ones_like(y), jnp.zeros_like(y)
    B = jnp.stack([jnp.concatenate([one, zero]), jnp.concatenate([-k, y]), jnp.concatenate([z_h, -x_h]),
                   jnp.concatenate([-y, -k])])
    return jnp.linalg.inv(B)


def allocate(a: Allocation, thrust, moment, base_tilt=None):
    """Rotor thrusts (2,) N and tilts (2,) rad for a thrust and moments (3,) in the thrust frame.

    The thrust frame is the body frame turned by the common ``base_tilt`` (rad) about the tilt
    hinges (none: the body frame); the tilts returned are base + deflection. Moments come
    first: where the commanded thrust leaves the rotors no room for them (a rotor below its
    least or above its most thrust, or a tilt beyond its range), the total thrust is moved, by
    at most ``a.collective_shift`` (N), to the nearest value at which they fit, as a multirotor
    mixer's desaturation does.
    Where even that does not fit, the moments are scaled by the largest of 1, 0.9, ..., 0 that
    fits (the thrust moved for that scale); if even the pure thrust does not fit, the thrusts
    and the deflections are clipped to their limits. Returns (thrusts, tilts, scale).
    """
    dt = moment.dtype
    scales = jnp.asarray(SCALES, dt)
    inverse = a.inverse if base_tilt is None else _inverse_at(a, base_tilt)
    base = jnp.zeros((), dt) if base_tilt is None else base_tilt
    moments = scales[:, None] * moment[None, :]  # (k, 3)
    # each rotor's thrust along (u) and across (v) the thrust axis is linear in the total thrust
    # T: u = g T + u_m, v = c T + v_m. Its thrust range bounds T through the quadratic
    # |(u, v)|^2 = t^2, its tilt range through lines a T <= b; the total thrust moves to the
    # nearest T within all of them
    lo, hi = -a.tilt_max, jnp.maximum(base, 0.0) + a.tilt_max
    g, c = inverse[:2, 0], inverse[2:, 0]
    u_m, v_m = moments @ inverse[:2, 1:].T, moments @ inverse[2:, 1:].T  # (k, 2)
    qa, qb, qc = g * g + c * c, g * u_m + c * v_m, u_m * u_m + v_m * v_m

    def roots(t):  # of qa T^2 + 2 qb T + qc = t^2 (nan where none)
        disc = jnp.sqrt(jnp.where(qb * qb - qa * (qc - t * t) >= 0, qb * qb - qa * (qc - t * t), jnp.nan))
        return (-qb - disc) / qa, (-qb + disc) / qa

    _, least = roots(a.thrust_min)  # at least t_min: T above the larger root (none: always)
    most_lo, most_hi = roots(a.thrust_max)  # at most t_max: T between the roots (none: never)
    tan_lo = jnp.tan(jnp.clip(lo - base, -1.5, 1.5))
    tan_hi = jnp.tan(jnp.clip(hi - base, -1.5, 1.5))
    slope = jnp.stack(jnp.broadcast_arrays(c - tan_hi * g, tan_lo * g - c), -1)  # (k, 2, 2)
    bound = jnp.stack([tan_hi * u_m - v_m, v_m - tan_lo * u_m], -1)
    small = jnp.abs(slope) < 1e-9
    ratio = bound / jnp.where(small, 1.0, slope)
    lowest = jnp.maximum(jnp.max(jnp.where(~small & (slope < 0), ratio, -jnp.inf), (-2, -1)),
                         jnp.max(jnp.maximum(jnp.nan_to_num(least, nan=-jnp.inf), most_lo), -1))
    highest = jnp.minimum(jnp.min(jnp.where(~small & (slope > 0), ratio, jnp.inf), (-2, -1)), jnp.min(most_hi, -1))
    # (nan where t_max is out of reach: those scales stay infeasible and are not chosen)
    fits = jnp.clip(thrust, lowest, jnp.maximum(highest, lowest))
    totals = thrust + jnp.clip(jnp.nan_to_num(fits - thrust), -a.collective_shift, a.collective_shift)  # (k,)
    cmd = jnp.concatenate([totals[:, None], moments], -1)
    uv = cmd @ inverse.T  # (k, 4)
    u, v = uv[:, :2], uv[:, 2:]
    t = jnp.sqrt(u * u + v * v)
    tilt = jnp.arctan2(v, u)
    # total tilt between -tilt_max and base + tilt_max (lo, hi): around zero base that is +-tilt_max;
    # from a large base tilt the rotors may come all the way back (to brake a pitch-up)
    total = base + tilt
    tol = 1e-9  # a thrust moved onto a limit sits on it up to round-off
    ok = jnp.all((t >= a.thrust_min - tol) & (t <= a.thrust_max + tol) & (total >= lo - tol) & (total <= hi + tol), -1)
    k = jnp.where(jnp.any(ok), jnp.argmax(ok), scales.shape[0] - 1)
    # infeasible even without moments: clip the tilts and keep each rotor's thrust along the
    # thrust axis (u), then the thrust range
    tilt_c = jnp.clip(total[k], lo, hi)
    t_keep = u[k] / jnp.maximum(jnp.cos(tilt_c - base), 0.1)
    t_out = jnp.where(jnp.any(ok), t[k], t_keep)
    return (jnp.clip(t_out, a.thrust_min, a.thrust_max), tilt_c, jnp.where(jnp.any(ok), scales[k], jnp.zeros((), dt)))


def wrench_of(p: VehicleParams, thrusts, tilts):
    """[F_x, M_x, M_y, M_z] of rotor thrusts and tilts through the effectiveness map (checks)."""
    uv = jnp.concatenate([thrusts * jnp.cos(tilts), thrusts * jnp.sin(tilts)])
    return jnp.asarray(effectiveness(p), uv.dtype) @ uv


def throttle_for(a: Allocation, thrust):
    """Throttle that gives ``thrust`` (N) statically in air (inverse of the rotor table)."""
    return jnp.interp(thrust, a.table_thrust, a.table_duty)


@pytree
class HoverGains:
    """The hover loop gains as arrays (from a FlightConfig)."""
    kp: jnp.ndarray
    kv: jnp.ndarray
    ki: jnp.ndarray
    i_lim: jnp.ndarray
    max_tilt: jnp.ndarray
    max_speed: jnp.ndarray
    katt: jnp.ndarray
    krate: jnp.ndarray
    krate_i: jnp.ndarray
    rate_i_lim: jnp.ndarray
    max_rate: jnp.ndarray


@pytree
class HoverInputs:
    """Inputs of the hover controller: gains, allocation, vehicle numbers and the set-points."""

    gains: HoverGains
    allocation: Allocation
    mass: jnp.ndarray  # kg
    inertia: jnp.ndarray  # (3, 3) kg m^2
    gravity: jnp.ndarray  # m/s^2
    times: jnp.ndarray  # (K,) s, set-point schedule (piecewise linear in between, held after)
    positions: jnp.ndarray  # (K, 3) m, inertial position set-points
    heading: jnp.ndarray  # rad, direction the vehicle's back faces (yaw of the nose before take-off)
    tilt_times: jnp.ndarray  # (L,) s, schedule of the common base tilt of W1, W2 (piecewise linear)
    tilts: jnp.ndarray  # (L,) rad: 0 = tail-sitter hover (thrust along body x); larger turns the thrust frame


def hover_inputs(p: VehicleParams, cfg: FlightConfig, times, positions, heading=0.0, gravity=9.80665,
                 allocation: Allocation | None = None, tilt_times=(0.0,), tilts=(0.0,)) -> HoverInputs:
    """Build the hover controller's inputs for a vehicle, a set-point schedule and a base-tilt
    schedule (the thrust frame: with base tilt b the controller holds body x turned by b about
    the hinges vertical). Only small base tilts can be held: the thrust line passes the hinge,
    whose offset from the CG along the thrust axis shrinks as cos(b), and with it the pitch
    authority (at b = pi/2 it is 2 mm for the Puffin: no belly-down hover)."""
    f = lambda x: jnp.asarray(x, jnp.float64)
    g = HoverGains(f(cfg.position_gain), f(cfg.velocity_gain), f(cfg.velocity_integral), f(cfg.integral_limit),
                   f(cfg.max_tilt), f(cfg.max_speed), f(cfg.attitude_gain), f(cfg.rate_gain), f(cfg.rate_integral),
                   f(cfg.rate_integral_limit), f(cfg.max_rate))
    a = make_allocation(p, cfg) if allocation is None else allocation
    return HoverInputs(g, a, f(p.mass), f(p.inertia_b), f(gravity), f(np.atleast_1d(times)),
                       f(np.atleast_2d(positions)), f(heading), f(np.atleast_1d(tilt_times)), f(np.atleast_1d(tilts)))


@pytree
class HoverState:
    vel_int: jnp.ndarray  # (3,) m/s^2, velocity-loop integrator
    rate_int: jnp.ndarray  # (3,) rad/s^2, rate-loop integrator
    scale: jnp.ndarray  # moment scaling the last allocation needed (1: feasible)
    thrust_axis: jnp.ndarray  # (3,) -, inertial, the thrust direction the last call asked for (vertical before any)


def _setpoint(inp: HoverInputs, t):
    ts, ps = inp.times, inp.positions
    return jnp.stack([jnp.interp(t, ts, ps[:, i]) for i in range(3)])


def _vee_skew(S):
    return 0.5 * jnp.stack([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


@dataclasses.dataclass(frozen=True)
class HoverController:
    """Cascaded hover controller (tail-sitter attitude) with the tilt-rotor allocation.

    Inputs: :class:`HoverInputs`. Runs at the rollout's ctrl_dt (``dt``, s); commands the
    rotor throttles and the W1, W2 tilts; W3 stays at ``elevator`` (rad).
    """

    dt: float = 0.01
    elevator: float = 0.0

    def check_ctrl_dt(self, ctrl_dt: float):
        if abs(ctrl_dt - self.dt) > 1e-12:
            raise ValueError(f"HoverController(dt={self.dt}) runs at ctrl_dt = {self.dt} s, not {ctrl_dt}")

    def init(self, inputs: HoverInputs, state):
        z = jnp.zeros((3,), state.velocity_b.dtype)
        return HoverState(z, z, jnp.ones((), state.velocity_b.dtype), z.at[2].set(1.0))

    def __call__(self, inputs: HoverInputs, cs: HoverState, t, state):
        g, dt = inputs.gains, self.dt
        base = jnp.interp(t, inputs.tilt_times, inputs.tilts)
        cb, sb = jnp.cos(base), jnp.sin(base)
        zero = jnp.zeros_like(cb)
        # thrust frame T in body axes: body x and z turned by the base tilt about the hinges (-y)
        R_T = jnp.stack([jnp.stack([cb, zero, -sb]), jnp.stack([zero, zero + 1.0, zero]), jnp.stack([sb, zero, cb])])
        R_b = R_from_quat(state.quat_be)
        R = R_b @ R_T  # thrust frame -> inertial
        om = state.omega_b
        v_e = matvec(R_b, state.velocity_b)
        ez = jnp.zeros((3,), om.dtype).at[2].set(1.0)
        # position -> velocity -> acceleration (inertial)
        v_d = g.kp * (_setpoint(inputs, t) - state.position_e)
        v_d = v_d * jnp.minimum(1.0, g.max_speed / jnp.maximum(jnp.linalg.norm(v_d), 1e-9))
        e_v = v_d - v_e
        vel_int = jnp.clip(cs.vel_int + g.ki * e_v * dt, -g.i_lim, g.i_lim)
        a_d = g.kv * e_v + vel_int + inputs.gravity * ez
        a_z = jnp.maximum(a_d[2], 0.2 * inputs.gravity)
        h = a_d[:2]
        h = h * jnp.minimum(1.0, a_z * jnp.tan(g.max_tilt) / jnp.maximum(jnp.linalg.norm(h), 1e-9))
        f_d = inputs.mass * jnp.concatenate([h, a_z[None]])
        # desired attitude: x along the thrust, z (belly) towards minus the heading
        x_d = f_d / jnp.linalg.norm(f_d)
        back = jnp.stack([-jnp.cos(inputs.heading), -jnp.sin(inputs.heading), jnp.zeros_like(inputs.heading)])
        z_d = back - jnp.dot(back, x_d) * x_d
        z_d = z_d / jnp.linalg.norm(z_d)
        R_d = jnp.stack([x_d, cross(z_d, x_d), z_d], 1)
        e_R = _vee_skew(R_d.T @ R - R.T @ R_d)
        w_d = matvec(R_T, -g.katt * e_R)  # body axes
        w_d = w_d * jnp.minimum(1.0, g.max_rate / jnp.maximum(jnp.linalg.norm(w_d), 1e-9))
        e_w = w_d - om
        rate_int = jnp.clip(cs.rate_int + g.krate_i * e_w * dt, -g.rate_i_lim, g.rate_i_lim)
        J = inputs.inertia
        moment = matvec(J, g.krate * e_w + rate_int) + cross(om, matvec(J, om))
        thrust = jnp.dot(f_d, R[:, 0])
        t_rot, tilt, scale = allocate(inputs.allocation, thrust, R_T.T @ moment, base)
        duty = throttle_for(inputs.allocation, t_rot)
        wings = jnp.concatenate([tilt, jnp.full((1,), self.elevator, om.dtype)])
        return HoverState(vel_int, rate_int, scale, x_d), Controls(wing_angle_rad=wings, throttle=duty)


# --------------------------------------------------------------------------- level flight
@pytree
class LevelInputs:
    """Inputs of the level-flight controller: trim, loop gains, effectiveness and set-points."""

    trim_aoa: jnp.ndarray  # rad, nose-up incidence at the trim speed
    trim_throttle: jnp.ndarray  # -
    trim_wings: jnp.ndarray  # (3,) rad, W1, W2, W3 at trim
    trim_speed: jnp.ndarray  # m/s
    allocation: jnp.ndarray  # (3, 3): body moment -> wing-angle change at the trim speed
    inertia: jnp.ndarray  # (3, 3) kg m^2
    gains: jnp.ndarray  # (7,): airspeed, airspeed integral, altitude, climb rate, heading, max bank, max pitch offset
    attitude_gain: jnp.ndarray  # (3,) 1/s
    rate_gain: jnp.ndarray  # (3,) 1/s
    max_deflection: jnp.ndarray  # rad
    yaw_throttle: jnp.ndarray  # (2,) throttle change of R1, R2 per N m of yaw moment
    speed: jnp.ndarray  # m/s, airspeed set-point
    altitude: jnp.ndarray  # m, altitude set-point
    heading: jnp.ndarray  # rad, course set-point (yaw of the nose)
    wind_e: jnp.ndarray  # (3,) m/s, the wind the loops know (inertial): zero, so ground speed, unless an
    # estimator supplies it (``Sensed`` hands its wind estimate to a controller with ``with_wind``)


def level_inputs(p: VehicleParams, cfg: FlightConfig, speed: float, altitude: float, heading: float = 0.0,
                 env=None, damping: float = 1e-3, allocation: Allocation | None = None) -> LevelInputs:
    """Trim at ``speed`` and linearise the body-rate response to the wing angles there.

    The allocation is the damped least-squares inverse of the steady d(omega')/d(wing angles)
    (ideal servos, the wings' Wagner states settled; the model's own derivative, by central
    differences) times the inertia, so a
    commanded body moment M maps to wing-angle changes B^T (B B^T + damping I)^-1 J^-1 M.
    ``allocation`` (the vehicle's :func:`make_allocation`) is made here when not given.
    """

    env = make_environment() if env is None else env
    row = trim_mod.trim_level(p, speed, env)
    if not row["trimmable"]:
        raise ValueError(f"no level-flight trim at {speed} m/s (residual {row['residual']:.3g})")
    x = np.asarray(row["x"])
    pi = dataclasses.replace(p, servo_model="ideal")
    trim_wings = np.array([0.0, 0.0, x[2]])  # W1, W2 untilted, W3 at the trim's elevator
    B = _wing_response(pi, env, speed, x)  # (3 rates, 3 wings) rad/s^2 per rad

    J = np.asarray(p.inertia_b)
    alloc = B.T @ np.linalg.inv(B @ B.T + damping * np.trace(B @ B.T) * np.eye(3)) @ np.linalg.inv(J)
    # yaw by differential thrust (the vehicle has no fin): M_z = -(y_1 T_1 + y_2 T_2), dT/d(throttle)
    # from the static table in air at the trim throttle (a stiff propeller at 24 m/s gives less)
    tab = make_allocation(p, cfg) if allocation is None else allocation
    slope = float(np.interp(row["throttle"], np.asarray(tab.table_duty)[1:], np.diff(np.asarray(tab.table_thrust))
                            / np.diff(np.asarray(tab.table_duty))))
    y = np.asarray(p.rotors.hub0_b)[:, 1]
    yaw_throttle = -y / (np.sum(y * y) * slope)  # least-norm split of the thrust difference
    lv = cfg.level
    f = lambda v: jnp.asarray(v, jnp.float64)
    gains = [lv["airspeed_gain"], lv["airspeed_integral"], lv["altitude_gain"], lv["climb_rate_gain"],
             lv["heading_gain"], lv["max_bank"], lv["max_pitch_offset"]]
    return LevelInputs(f(x[0]), f(x[1]), f(trim_wings), f(speed), f(alloc), f(J), f(gains),
                       f(lv["attitude_gain"]), f(lv["rate_gain"]), f(lv["max_deflection"]), f(yaw_throttle), f(speed),
                       f(altitude), f(heading), f(np.zeros(3)))


WING_RESPONSE_STEP = 1e-4  # rad, central-difference step of the steady wing-angle response


def _wing_response(pi, env, speed, x):
    """Steady d(omega')/d(wing angles) (3 x 3 NumPy array, rad/s^2 per rad) at the trim ``x``
    of ``speed`` (ideal servos ``pi``), by central differences of the settled derivative (the
    trim's own compiled function, called six times: a forward-mode Jacobian through the fixed
    point's Newton iterations took several times longer to compile)."""
    h = WING_RESPONSE_STEP
    x = np.asarray(x, float)
    w0 = np.array([0.0, 0.0, x[2]])  # the trim's wing angles
    omega_dot = lambda w: settled_derivative_host(pi, env, speed, x, w).omega_b
    step = lambda j, sign: w0 + sign * h * np.eye(3)[j]
    return np.stack([(omega_dot(step(j, 1)) - omega_dot(step(j, -1))) / (2 * h) for j in range(3)], axis=1)


@pytree
class LevelState:
    speed_int: jnp.ndarray  # m, airspeed-error integral


@dataclasses.dataclass(frozen=True)
class LevelController:
    """Level flight around a trim: airspeed by throttle (PI on the trim throttle), altitude by
    pitch (nose-up offset from the trim incidence, with climb-rate damping), heading by bank;
    attitude and body-rate loops give body moments, mapped to W1, W2, W3 changes from their
    trim by the linearised allocation, scaled with the dynamic pressure. Inputs:
    :class:`LevelInputs`."""

    dt: float = 0.01

    def check_ctrl_dt(self, ctrl_dt: float):
        if abs(ctrl_dt - self.dt) > 1e-12:
            raise ValueError(f"LevelController(dt={self.dt}) runs at ctrl_dt = {self.dt} s, not {ctrl_dt}")

    def init(self, inputs: LevelInputs, state):
        return LevelState(jnp.zeros((), state.velocity_b.dtype))

    @staticmethod
    def with_wind(inputs: LevelInputs, wind_e) -> LevelInputs:
        """``inputs`` whose loops know the wind ``wind_e`` (3,) m/s (``Sensed`` hands its estimate over)."""
        return dataclasses.replace(inputs, wind_e=jnp.asarray(wind_e, inputs.wind_e.dtype))

    def __call__(self, inp: LevelInputs, cs: LevelState, t, state):
        k = inp.gains
        R = R_from_quat(state.quat_be)
        om = state.omega_b
        v_e = matvec(R, state.velocity_b)
        speed = airspeed(inp, state, R)
        e_v = inp.speed - speed
        speed_int = jnp.clip(cs.speed_int + e_v * self.dt, -5.0, 5.0)
        throttle = jnp.clip(inp.trim_throttle + k[0] * e_v + k[1] * speed_int, 0.0, 1.0)
        offset = jnp.clip(k[2] * (inp.altitude - state.position_e[2]) - k[3] * v_e[2], -k[6], k[6])
        phi, theta, psi = euler_from_quat(state.quat_be)
        err_psi = jnp.arctan2(jnp.sin(inp.heading - psi), jnp.cos(inp.heading - psi))
        bank = jnp.clip(k[4] * err_psi, -k[5], k[5])
        # ZXY angles (positive pitch nose-down): the desired nose-up incidence is -theta
        yaw_d = psi + jnp.clip(err_psi, -0.3, 0.3)  # the nose is turned by differential thrust
        R_d = R_from_quat(quat_from_euler(-bank, -(inp.trim_aoa + offset), yaw_d))
        e_R = _vee_skew(R_d.T @ R - R.T @ R_d)
        w_d = -inp.attitude_gain * e_R
        moment = matvec(inp.inertia, inp.rate_gain * (w_d - om)) + cross(om, matvec(inp.inertia, om))
        q_ratio = (inp.trim_speed / jnp.maximum(speed, 0.3 * inp.trim_speed)) ** 2
        change = jnp.clip(q_ratio * matvec(inp.allocation, moment), -inp.max_deflection, inp.max_deflection)
        wings = inp.trim_wings + change
        throttles = jnp.clip(throttle + inp.yaw_throttle * moment[2], 0.0, 1.0)
        return LevelState(speed_int), Controls(wing_angle_rad=wings, throttle=throttles)


def airspeed(inp: LevelInputs, state, R=None):
    """|v_b - R^T wind| (m/s): the speed through the air the level loops know (``inp.wind_e``)."""
    R = R_from_quat(state.quat_be) if R is None else R
    return jnp.linalg.norm(state.velocity_b - matTvec(R, inp.wind_e))


# --------------------------------------------------------------------------- water exit
@pytree
class ExitInputs:
    """Inputs of the belly-sitter water exit: the hover controller's and the exit's own numbers."""

    hover: HoverInputs
    tilt: jnp.ndarray  # rad, W1, W2 tilt while leaving the water
    throttle: jnp.ndarray  # -, throttle after the ramp
    ramp_time: jnp.ndarray  # s
    handover_pitch: jnp.ndarray  # rad, nose-up pitch at which hover control takes over (if before the ramp's end)
    pitch_time: jnp.ndarray  # s, duration of the pitch-up ramp to the tail-sitter attitude
    climb: jnp.ndarray  # m, hover set-point above the hand-over point
    rate_gain: jnp.ndarray  # rad per rad/s, tilt taken off per unit of excess pitch rate
    roll_gains: jnp.ndarray  # (2,): differential throttle per rad of bank (1/rad) and per rad/s of its rate (s/rad)


def exit_inputs(p: VehicleParams, cfg: FlightConfig, heading: float = 0.0) -> ExitInputs:
    """Inputs for :class:`WaterExitController` from the flight controller file."""
    f = lambda v: jnp.asarray(v, jnp.float64)
    e = cfg.water_exit
    hover = hover_inputs(p, cfg, [0.0], [[0.0, 0.0, 0.0]], heading)
    return ExitInputs(hover, f(e["tilt"]), f(e["throttle"]), f(e["ramp_time"]), f(e["handover_pitch"]),
                      f(e["pitch_time"]), f(e["climb"]), f(e["rate_gain"]), f([e["roll_gain"], e["roll_rate_gain"]]))


@pytree
class ExitState:
    phase: jnp.ndarray  # 0: leaving the water open loop, 1: hover control
    t_start: jnp.ndarray  # s, when the throttle started to rise
    t_handover: jnp.ndarray  # s (NaN before)
    target: jnp.ndarray  # (3,) m, hover set-point (set at the hand-over)
    hover: HoverState
    side: jnp.ndarray  # +1: floating belly-down, -1: on its back (the exit mirrored); latched when the ramp starts


# a vehicle floats on its back when its belly axis points more than this far down (cosine); both
# floats are stable for the Puffin (wings and fuselage about as buoyant above the CG as below)
INVERTED_BELLY_COS = -0.5


def floating_side(state):
    """+1 for a vehicle belly-down (or in any attitude not clearly on its back), -1 on its back."""
    R = R_from_quat(state.quat_be)
    return jnp.where(R[2, 2] < INVERTED_BELLY_COS, -1.0, 1.0).astype(state.velocity_b.dtype)


def heading_after_exit(heading, side):
    """The hover heading after a water exit begun at ``heading`` from ``side``: from its back the
    belly ends facing the other way, so pi more."""
    return heading + jnp.where(side < 0, jnp.pi, 0.0)


@dataclasses.dataclass(frozen=True)
class WaterExitController:
    """Belly-sitter water exit (the paper's take-off from the surface), then hover.

    Phase 0: W1, W2 at their extreme tilt (rotors up, clear of the water), W3 neutral, the
    throttle ramps up; the thrust line, ahead of the CG, pitches the vehicle nose-up as it
    lifts out, and the tilt comes down as the nose rises so that the rotors keep pointing up. Phase 1, latched once the nose-up pitch passes ``handover_pitch``: the hover
    controller (tail-sitter attitude) holds the point ``climb`` above where it took over.

    A vehicle floating on its back (waves can capsize it, and it floats as stably that way) exits
    mirrored: the tilts the other way (rotors towards the body's -z, which then points up), the
    same nose-up pitch; it ends hovering with its belly the other way, so its hover heading is the
    inputs' plus pi. Which way is decided when the throttle ramp starts (``side`` in the state).
    In phase 0 differential thrust keeps the wings level (``roll_gains``): waves and gusts bank
    a vehicle that lifts out on its rotors alone.
    """
    dt: float = 0.01

    def check_ctrl_dt(self, ctrl_dt: float):
        HoverController(self.dt).check_ctrl_dt(ctrl_dt)

    def init(self, inputs: ExitInputs, state):
        dt = state.velocity_b.dtype
        hover = HoverController(self.dt).init(inputs.hover, state)
        return ExitState(jnp.zeros((), jnp.int32), jnp.zeros((), dt), jnp.full((), jnp.nan, dt),
                         state.position_e, hover, floating_side(state))

    def __call__(self, inputs: ExitInputs, cs: ExitState, t, state):
        R = R_from_quat(state.quat_be)
        nose_up = jnp.arcsin(jnp.clip(R[2, 0], -1.0, 1.0))
        # which way up it floats, until the throttle ramp starts (then latched)
        side = jnp.where((cs.phase == 0) & (t <= cs.t_start), floating_side(state), cs.side)
        # nose-up pitch rate: rotation about -y_b belly-down (positive q turns the nose down, z up), +y_b on its back
        q_up = -side * state.omega_b[1]
        switch = (cs.phase == 0) & (nose_up > inputs.handover_pitch)
        phase = jnp.where(switch, 1, cs.phase)
        target = jnp.where(switch, state.position_e + jnp.stack([0.0, 0.0, 1.0]) * inputs.climb, cs.target)
        t_hand = jnp.where(switch, t, cs.t_handover)
        hover_in = dataclasses.replace(inputs.hover, times=inputs.hover.times[:1], positions=target[None, :],
                                       heading=heading_after_exit(inputs.hover.heading, side))
        hs_new, u_hover = HoverController(self.dt)(hover_in, cs.hover, t, state)
        hs = jax_tree_where(phase == 1, hs_new, cs.hover)
        # phase 0: the rotors point up (tilt = pi/2 - nose-up pitch, at most the extreme tilt) and
        # the throttle ramps up: the thrust lifts the vehicle and, its line passing the tilt hinge
        # ahead of the CG, pitches it up. The pitch rate is held to a profile that falls to zero
        # at the vertical by taking tilt off (less moment) when the nose rises faster than it
        ramp = jnp.clip((t - cs.t_start) / inputs.ramp_time, 0.0, 1.0)
        to_go = jnp.clip((0.5 * jnp.pi - nose_up) / (0.5 * jnp.pi), 0.0, 1.0)
        q_ref = (0.5 * jnp.pi / inputs.pitch_time) * jnp.minimum(1.0, 2.0 * to_go)
        tilt = side * jnp.clip(0.5 * jnp.pi - nose_up - inputs.rate_gain * (q_up - q_ref), -0.6, inputs.tilt)
        # the wings kept level by differential thrust (the thrust points up, the rotors at +-y_b): the
        # bank is the wing axis' height, y_b . e_z, whose rate is w_x (z_b . e_z) - w_z (x_b . e_z)
        bank = R[2, 1]
        bank_rate = state.omega_b[0] * R[2, 2] - state.omega_b[2] * R[2, 0]
        differential = -(inputs.roll_gains[0] * bank + inputs.roll_gains[1] * bank_rate)
        side_of = jnp.sign(inputs.hover.allocation.hub_y)  # +1 for the rotor on the +y_b wing
        throttle = jnp.clip(inputs.throttle + differential * side_of, 0.0, 1.0) * ramp
        u_exit = Controls(wing_angle_rad=jnp.stack([tilt, tilt, jnp.zeros_like(tilt)]), throttle=throttle)
        u = jax_tree_where(phase == 1, u_hover, u_exit)
        return ExitState(phase, cs.t_start, t_hand, target, hs, side), u


def jax_tree_where(cond, a, b):
    """Select between two pytrees of the same structure."""
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


# --------------------------------------------------------------------------- transitions
@pytree
class TransitionInputs:
    """Inputs of the transitions hover -> level flight -> hover: both controllers' inputs and the schedule."""
    hover: HoverInputs
    level: LevelInputs
    start: jnp.ndarray  # s, when the pitch-over begins
    pitch_time: jnp.ndarray  # s, duration of the pitch ramp from vertical to the trim incidence
    level_wait: jnp.ndarray  # s after a ramp: level flight (hover) takes over then even below 80 % of the trim speed (above hover_speed)
    altitude_gains: jnp.ndarray  # (3,): P (1/s^2), D (1/s), I (1/s^3) of the thrust's altitude loop
    wing_effect: jnp.ndarray  # N/rad per Pa: lift slope x area of W1 + W2 (the tilt also turns the wings)
    back_start: jnp.ndarray  # s, when the pitch-up back to hover begins (inf: stay in level flight)
    back_time: jnp.ndarray  # s, duration of the speed ramp from the trim speed to zero of the pitch-up
    speed_pitch_gain: jnp.ndarray  # rad/(m/s), nose-up pitch added per m/s above the speed ramp
    hover_speed: jnp.ndarray  # m/s, below this speed (nose up, ramp done) hover control takes over
    observer_time: jnp.ndarray  # s, time constant of the vertical-force observer of the pitch-up
    table_alpha: jnp.ndarray  # (K,) rad, angles of attack of the pitch-up's elevator table
    table_elevator: jnp.ndarray  # (K,) rad, W3 angle that balances the pitching moment there (or comes closest)
    ramp_rate_integral: jnp.ndarray  # 1/s^2, body-rate integral gain during the pitch-up (moments beyond stall)
    ramp_moment_limit: jnp.ndarray  # N m, bound of that integral's moment (at the trim's dynamic pressure)
    ramp_max_deflection: jnp.ndarray  # rad, largest wing-angle change from the trim during the pitch-up (W3 past the tail's stall)
    trim_thrust: jnp.ndarray  # N, both rotors' static thrust at the level trim's throttle (the observer's start)
    rotors: object  # the vehicle's Rotors: the observer's thrust from the measured rotor speeds and airspeed


def transition_inputs(p: VehicleParams, cfg: FlightConfig, speed: float, altitude: float, start=1.0,
                      pitch_time=4.0, back_start=math.inf, back_time=8.0, speed_pitch_gain=0.1, hover_speed=3.0,
                      observer_time=0.1, ramp_rate_integral=60.0,
                      ramp_moment_limit=5.0, ramp_max_deflection=0.8, level_wait=2.0) -> TransitionInputs:
    """Hover at ``altitude``, pitch over into level flight at the trim of ``speed`` from ``start``
    (s) and, from ``back_start``, pitch up back into hover (times in s, speeds in m/s). Level
    flight takes over when the ramp is done and the speed (over ground: the controller knows no
    wind) is 80 % of the trim's, or ``level_wait`` s after the ramp at any speed (its airspeed
    loop then accelerates; without it a head wind could hold the pitch-over short of the speed)."""

    w = p.wings
    with ThreadPoolExecutor(max_workers=1) as pool:  # the table (a compilation of its own) beside the trim
        table = pool.submit(elevator_table, p, 0.75 * speed)
        alloc = make_allocation(p, cfg)
        level = level_inputs(p, cfg, speed, altitude, allocation=alloc)
        alphas, elevators = table.result()
    n = p.rotors.diameter.shape[0]
    trim_thrust = n * float(np.interp(float(level.trim_throttle), np.asarray(alloc.table_duty), np.asarray(alloc.table_thrust)))
    moving = np.asarray(w.part) < 2
    wing_effect = 4.0 * float(np.sum(np.asarray(w.chord * w.span)[moving]))  # lift slope ~4/rad (finite wing)
    f = lambda v: jnp.asarray(v, jnp.float64)
    return TransitionInputs(hover_inputs(p, cfg, [0.0], [[0.0, 0.0, altitude]], allocation=alloc), level,
                            f(start), f(pitch_time), f(level_wait), f([4.0, 3.0, 1.0]), f(wing_effect), f(back_start), f(back_time),
                            f(speed_pitch_gain),                            f(hover_speed), f(observer_time), f(alphas), f(elevators), f(ramp_rate_integral),
                            f(ramp_moment_limit), f(ramp_max_deflection), f(trim_thrust), p.rotors)


@jax.jit
def _pitch_acc_grid(pq: VehicleParams, env, speed, alphas, w3s):
    """q' (rad/s^2) of steady flight at ``speed`` at each (angle of attack, W3 angle): rotors
    off, W1 and W2 untilted (``pq``: ideal servos, quasi-steady wings). One point after the
    other (``lax.map``): this compiles in about 60% of the time of a vmapped grid."""
    n = pq.rotors.diameter.shape[0]

    def pitch_acc(point):
        alpha, w3 = point
        s, _ = trim_mod._trim_state(pq, speed, jnp.stack([alpha, 0.0 * alpha, w3, 0.0 * alpha]))
        u = Controls(wing_angle_rad=jnp.stack([0.0 * w3, 0.0 * w3, w3]), throttle=jnp.zeros((n,), w3.dtype))
        return state_derivative(pq, env, s, u, 0.0).omega_b[1]

    a, w = jnp.meshgrid(alphas, w3s, indexing="ij")
    return jax.lax.map(pitch_acc, (a.reshape(-1), w.reshape(-1))).reshape(a.shape)


def elevator_table(p: VehicleParams, speed: float, alphas_deg=tuple(range(-10, 95, 5)), env=None):
    """W3 angle (rad) that balances the pitching moment at each angle of attack (deg) in steady
    flight at ``speed`` (m/s), W1, W2 untilted, rotors off, quasi-steady wings;
    where no W3 angle within +-70 deg balances it, the one that comes closest. Aerodynamic
    moments scale together with the dynamic pressure, so the table holds at other speeds too
    (Reynolds-number effects aside). Returns (angles of attack rad, W3 angles rad)."""
    env = make_environment() if env is None else env
    pq = dataclasses.replace(p, servo_model="ideal", wing_model="quasi-steady")  # steady: no Wagner lag
    grid = np.radians(np.linspace(-70.0, 70.0, 71))
    alphas = np.radians(np.asarray(alphas_deg, float))
    m = np.asarray(_pitch_acc_grid(pq, env, jnp.asarray(float(speed)), jnp.asarray(alphas), jnp.asarray(grid)))
    # follow the balancing branch from alpha = 0 (where W3 = 0 balances by symmetry), taking at
    # each angle the crossing on the stable side (the sign of d(q')/dW3 near zero) nearest the last
    slope = np.sign(np.gradient(m[np.argmin(np.abs(alphas))], grid)[np.argmin(np.abs(grid))])
    order = np.argsort(np.abs(alphas))
    out = np.zeros_like(alphas)
    last = {1: 0.0, -1: 0.0}
    for k in order:
        row, side = m[k], 1 if alphas[k] >= 0 else -1
        i = np.nonzero((np.diff(np.sign(row)) != 0) & (np.sign(np.diff(row)) == slope))[0]
        if i.size:
            roots = grid[i] - row[i] * (grid[i + 1] - grid[i]) / (row[i + 1] - row[i])
            out[k] = roots[np.argmin(np.abs(roots - last[side]))]
        else:  # no balance: the angle that comes closest
            out[k] = grid[np.argmin(np.abs(row))]
        last[side] = out[k]
    return alphas, out


HOVER_PHASE, PITCH_OVER, LEVEL_PHASE, PITCH_UP, HOVER_AGAIN = range(5)
LEVEL_FADE_S = 1.0  # s, over which the throttle difference at the hand-over to level flight fades out
TRANSITION_PHASES = ("hover", "pitch-over", "level-flight", "pitch-up", "hover")


@pytree
class TransitionState:
    phase: jnp.ndarray  # index into TRANSITION_PHASES
    t_phase: jnp.ndarray  # s
    nose0: jnp.ndarray  # rad, nose-up pitch when the current pitch ramp began (the ramp starts there)
    z_int: jnp.ndarray  # m s, altitude-error integral of the thrust loop
    v_z: jnp.ndarray  # m/s, vertical velocity at the previous step (the observer's acceleration)
    f_ext: jnp.ndarray  # N, observed vertical force other than the thrust (wings, body, ... minus the weight)
    m_int: jnp.ndarray  # (3,) N m, body-rate integral of the pitch-up
    throttle: jnp.ndarray  # (n,) -, throttles commanded at the previous step
    level_offset: jnp.ndarray  # (n,) -, throttle difference at the hand-over to level flight (fades out)
    target: jnp.ndarray  # (3,) m, hover set-point after the pitch-up
    hover: HoverState
    level: LevelState


@dataclasses.dataclass(frozen=True)
class TransitionController:
    """Hover -> level flight -> hover for the tail-sitter.

    Pitch-over: the nose-up pitch follows a smooth ramp from where it was (about 90 deg) to the
    trim incidence, flown by the attitude and body-rate loops of hover control (whose rate
    integrator carries on, so the hand-over is bumpless). The moments are shared between the
    wings (the level-flight allocation, scaled with the dynamic pressure) and the rotors (the
    tilt-rotor allocation, divided by 1 + q S a / T since at speed a tilt also turns the wings)
    in proportion to the share of the weight the wings carry, (V/V_trim)^2. The thrust along
    body x holds the altitude: the weight the wings do not carry over sin(pitch), plus a PID on
    the altitude. After the ramp, with at least 80 % of the trim speed, the level-flight
    controller takes over.

    Pitch-up (from ``back_start``): the same loops with the ramp from the current incidence to
    vertical. The wings stall on the way, so the share of the weight they carry is not known
    from the speed: a first-order observer (time constant ``observer_time``) estimates the
    vertical force other than the thrust from the measured vertical acceleration, m a_z - T sin(pitch)
    (as an accelerometer-based autopilot would), and the thrust makes up the rest. Once the nose
    is within 0.2 rad of vertical and the speed below ``hover_speed`` (or, ``level_wait`` after the
    speed ramp, whatever the speed with the nose within the hover loop's largest lean ``max_tilt``
    of vertical: in a wind the speed over ground need not fall below it, and holding a point takes
    a lean into it), hover control takes over at the point reached (rate and velocity integrators carried on).
    """

    dt: float = 0.01

    def check_ctrl_dt(self, ctrl_dt: float):
        HoverController(self.dt).check_ctrl_dt(ctrl_dt)

    @staticmethod
    def with_wind(inputs: TransitionInputs, wind_e) -> TransitionInputs:
        """``inputs`` whose loops know the wind ``wind_e`` (3,) m/s (``Sensed`` hands its estimate over)."""
        return dataclasses.replace(inputs, level=LevelController.with_wind(inputs.level, wind_e))

    def init(self, inputs: TransitionInputs, state):
        dt = state.velocity_b.dtype
        z = jnp.zeros((), dt)
        n = state.rotor_speed.shape[0]
        return TransitionState(jnp.zeros((), jnp.int32), z, jnp.full((), 0.5 * jnp.pi, dt), z, z, z,
                               jnp.zeros((3,), dt), jnp.zeros((n,), dt), jnp.zeros((n,), dt), state.position_e,
                               HoverController(self.dt).init(inputs.hover, state),
                               LevelController(self.dt).init(inputs.level, state))

    def _pitch_ramp(self, inputs: TransitionInputs, cs: TransitionState, state, nose_up_d, observed):
        """Controls of a pitch ramp to ``nose_up_d``; the wings' share of the weight from the
        speed (``observed`` False) or from the observer (True)."""
        g = inputs.hover.gains
        R = R_from_quat(state.quat_be)
        om = state.omega_b
        v_e = matvec(R, state.velocity_b)
        e_z = inputs.level.altitude - state.position_e[2]
        z_int = jnp.clip(cs.z_int + e_z * self.dt, -2.0, 2.0)
        k = inputs.altitude_gains
        mass, grav = inputs.hover.mass, inputs.hover.gravity
        a_z = k[0] * e_z - k[1] * v_e[2] + k[2] * z_int
        nose_up = jnp.arcsin(jnp.clip(R[2, 0], -1.0, 1.0))
        speed = airspeed(inputs.level, state, R)  # (the wings' share, dynamic pressure: through the air)
        lv = inputs.level
        lift_share = jnp.clip((speed / lv.trim_speed) ** 2, 0.0, 1.0)  # share of the weight the wings carry
        # observer: vertical force other than the thrust (last step's thrust along body x)
        # (the thrust from the rotor speeds, as ESC telemetry gives them, and the airspeed along body x)

        t_meas = jnp.sum(propeller(inputs.rotors, state.rotor_speed, 1.204, state.velocity_b[0])[0])
        f_meas = mass * ((v_e[2] - cs.v_z) / self.dt + grav) - t_meas * R[2, 0]
        f_ext = cs.f_ext + jnp.minimum(self.dt / inputs.observer_time, 1.0) * (f_meas - cs.f_ext)
        carried = jnp.where(observed, f_ext, mass * grav * lift_share)
        thrust = (mass * (grav + a_z) - carried) / jnp.maximum(jnp.sin(nose_up), 0.2)
        a = inputs.hover.allocation
        thrust = jnp.clip(thrust, 2 * a.thrust_min, 2 * a.thrust_max[0])
        yaw = jnp.zeros_like(nose_up_d) + lv.heading  # the ramps keep the level flight's heading
        R_d = R_from_quat(quat_from_euler(jnp.zeros_like(nose_up_d), -nose_up_d, yaw))
        e_R = _vee_skew(R_d.T @ R - R.T @ R_d)
        # the loop gains blend from level flight's (the wings hold the attitude) to hover's (the rotors do)
        katt = lift_share * lv.attitude_gain + (1.0 - lift_share) * g.katt
        krate = lift_share * lv.rate_gain + (1.0 - lift_share) * g.krate
        w_d = -katt * e_R
        w_d = w_d * jnp.minimum(1.0, g.max_rate / jnp.maximum(jnp.linalg.norm(w_d), 1e-9))
        J = inputs.hover.inertia
        # the hover loop's rate integrator carries on (bumpless hand-over from hover)
        m_int = jnp.where(observed, jnp.clip(cs.m_int + inputs.ramp_rate_integral * matvec(J, w_d - om) * self.dt,
                                             -inputs.ramp_moment_limit, inputs.ramp_moment_limit), 0.0)
        moment = matvec(J, krate * (w_d - om) + cs.hover.rate_int) + cross(om, matvec(J, om))
        q_ratio = (lv.trim_speed / jnp.maximum(speed, 0.3 * lv.trim_speed)) ** 2
        # pitch-up: W3 from the elevator table at the commanded angle of attack, the
        # rate integral on the wings through the level allocation (trim dynamic pressure)
        # the angle of attack the commanded pitch gives on the current flight path
        alpha = nose_up_d - jnp.arctan2(v_e[2], jnp.linalg.norm(v_e[:2]))
        w3 = jnp.interp(alpha, inputs.table_alpha, inputs.table_elevator) - lv.trim_wings[2]
        # fading out where the rotors hold the pitch, gone at the hand-over to hover (bumpless)
        fade = jnp.clip((speed - inputs.hover_speed) / (0.4 * lv.trim_speed - inputs.hover_speed), 0.0, 1.0)
        ff = jnp.where(observed, fade * (jnp.stack([0.0 * w3, 0.0 * w3, w3]) + matvec(lv.allocation, m_int)), 0.0)
        max_def = jnp.where(observed, inputs.ramp_max_deflection, lv.max_deflection)
        aero = jnp.clip(lift_share * q_ratio * matvec(lv.allocation, moment) + ff, -max_def, max_def)
        q = 0.5 * 1.204 * speed * speed
        # (a tilt also turns the wings: at speed their lift change outweighs the rotor's, for a common
        # tilt (pitch) and for a differential one (roll about body x) alike)
        rotor_moment = ((1.0 - lift_share) * moment).at[:2].divide(1.0 + q * inputs.wing_effect / thrust)
        # pitch-up: a tilted wing stalls at the high incidence: the rotors' pitch share fades faster
        rotor_moment = rotor_moment.at[1].multiply(jnp.where(observed, jnp.clip(1.0 - lift_share / 0.3, 0.0, 1.0), 1.0))
        t_rot, tilt, _ = allocate(a, thrust, rotor_moment)
        wings = lift_share * lv.trim_wings + aero + jnp.concatenate([tilt, jnp.zeros((1,), om.dtype)])
        return z_int, f_ext, m_int, Controls(wing_angle_rad=wings, throttle=throttle_for(a, t_rot))

    def __call__(self, inputs: TransitionInputs, cs: TransitionState, t, state):
        trim = inputs.level.trim_aoa
        R = R_from_quat(state.quat_be)
        speed = airspeed(inputs.level, state, R)  # through the air the loops know (ground speed without a wind estimate)
        nose_up = jnp.arcsin(jnp.clip(R[2, 0], -1.0, 1.0))
        v_z = matvec(R, state.velocity_b)[2]
        ph = cs.phase
        ramp_done = t - cs.t_phase >= inputs.pitch_time
        over_done = (ph == PITCH_OVER) & ramp_done & ((speed > 0.8 * inputs.level.trim_speed)
                                                      | (t - cs.t_phase >= inputs.pitch_time + inputs.level_wait))
        # (or, level_wait after the speed ramp, at any speed with the nose within the hover loop's largest
        # lean of vertical: in a wind the speed over ground need not fall below hover_speed, holding a point
        # takes a lean into it, and the pitch-up has no authority across the path; the hover's position loop has)
        up_done = (ph == PITCH_UP) & (
            ((nose_up > 0.5 * jnp.pi - 0.2) & (speed < inputs.hover_speed))
            | ((nose_up > 0.5 * jnp.pi - inputs.hover.gains.max_tilt)
               & (t - cs.t_phase >= inputs.back_time + inputs.level_wait)))
        nxt = jnp.where((ph == HOVER_PHASE) & (t >= inputs.start), PITCH_OVER,
                        jnp.where(over_done, LEVEL_PHASE,
                                  jnp.where((ph == LEVEL_PHASE) & (t >= inputs.back_start), PITCH_UP,
                                            jnp.where(up_done, HOVER_AGAIN, ph))))
        changed = nxt != ph
        t_phase = jnp.where(changed, t, cs.t_phase)
        nose0 = jnp.where(changed & (nxt == PITCH_OVER), nose_up, cs.nose0)
        # the observer starts from the level trim: the thrust at the trim throttle, the wings carrying the rest
        start_up = changed & (nxt == PITCH_UP)
        # (with the thrust law's floor on sin(pitch), so that the first command is the trim's thrust)
        f_ext0 = inputs.hover.mass * inputs.hover.gravity - inputs.trim_thrust * jnp.maximum(R[2, 0], 0.2)
        cs_r = dataclasses.replace(cs, f_ext=jnp.where(start_up, f_ext0, cs.f_ext), v_z=jnp.where(start_up, v_z, cs.v_z))
        # pitch-over: a smooth ramp in time from where it was to the trim incidence
        x = jnp.clip((t - t_phase) / inputs.pitch_time, 0.0, 1.0)
        nose_over = nose0 - (nose0 - trim) * x * x * (3.0 - 2.0 * x)
        # pitch-up: the speed follows a ramp down to zero; the nose-up pitch is the one at which the
        # wings carry the share (V_d / V_trim)^2 of the weight, plus the speed error's correction
        v_trim = inputs.level.trim_speed
        v_d = v_trim * jnp.clip(1.0 - (t - t_phase) / inputs.back_time, 0.0, 1.0)
        nose_ff = trim + (0.5 * jnp.pi - trim) * (1.0 - (v_d / v_trim) ** 2)
        nose_up_d = jnp.clip(nose_ff + inputs.speed_pitch_gain * (speed - v_d), trim, 0.5 * jnp.pi)
        nose_d = jnp.where(nxt == PITCH_UP, nose_up_d, nose_over)
        z_int, f_ext, m_int, u_ramp = self._pitch_ramp(inputs, cs_r, state, nose_d, nxt == PITCH_UP)
        level_cs = jax_tree_where(changed & (nxt == LEVEL_PHASE), LevelController(self.dt).init(inputs.level, state),
                                  cs.level)  # each level leg starts its airspeed integral afresh
        ls_new, u_level = LevelController(self.dt)(inputs.level, level_cs, t, state)
        # bumpless throttle at the hand-over to level flight: the difference fades out over LEVEL_FADE_S
        to_level = changed & (nxt == LEVEL_PHASE)
        offset = jnp.where(to_level, cs.throttle - u_level.throttle, cs.level_offset)
        fade = jnp.clip(1.0 - (t - t_phase) / LEVEL_FADE_S, 0.0, 1.0)
        u_level = dataclasses.replace(u_level, throttle=jnp.clip(u_level.throttle + fade * offset, 0.0, 1.0))
        # hover set-point ahead of the hand-over point, where the position loop asks for the velocity
        # the vehicle has (bumpless), so that it stops there
        v_now = matvec(R, state.velocity_b)
        target = jnp.where(changed & (nxt == HOVER_AGAIN), state.position_e + v_now / inputs.hover.gains.kp, cs.target)
        hover_sp = jnp.where(nxt == HOVER_AGAIN, target, inputs.hover.positions[0])
        hover_in = dataclasses.replace(inputs.hover, times=inputs.hover.times[:1], positions=hover_sp[None, :])
        hs_new, u_hover = HoverController(self.dt)(hover_in, cs.hover, t, state)
        hovering = (nxt == HOVER_PHASE) | (nxt == HOVER_AGAIN)
        hs = jax_tree_where(hovering, hs_new, cs.hover)
        ls = jax_tree_where(nxt == LEVEL_PHASE, ls_new, level_cs)
        u = jax_tree_where(hovering, u_hover, jax_tree_where(nxt == LEVEL_PHASE, u_level, u_ramp))
        ramping = (nxt == PITCH_OVER) | (nxt == PITCH_UP)
        return TransitionState(nxt.astype(jnp.int32), t_phase, nose0, jnp.where(ramping, z_int, 0.0), v_z,
                               jnp.where(nxt == PITCH_UP, f_ext, 0.0), m_int,
                               u.throttle, offset, target, hs, ls), u
