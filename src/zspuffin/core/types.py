"""Typed pytrees of the simulator: parameters, environment, state and controls.

Numbers are arrays (so that gradients flow through them for calibration); counts and
names are static metadata. Every field carries its unit in the comment beside it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .frames import quat_from_euler


def _static(default=None):
    return dataclasses.field(metadata=dict(static=True), default=default)


def pytree(cls):
    """Frozen dataclass registered as a JAX pytree (fields marked static are metadata)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)


def replace(obj, **changes):
    return dataclasses.replace(obj, **changes)


# --------------------------------------------------------------------------- vehicle
@pytree
class HullCells:
    """Box-shaped volume elements fixed to the body: the cells of the box hull primitives."""
    center_b: jax.Array  # (N, 3) m, cell centre relative to the CG, body axes
    size: jax.Array  # (N, 3) m, cell edge lengths along x_b, y_b, z_b
    volume: jax.Array  # (N,) m^3, displacing volume of the cell


@pytree
class Ellipsoids:
    """Ellipsoidal hull primitives (axes along the body axes), sliced analytically."""

    center_b: jax.Array  # (E, 3) m, centre relative to the CG
    semi_axes: jax.Array  # (E, 3) m, along x_b, y_b, z_b
    volume: jax.Array  # (E,) m^3
    added_mass: jax.Array  # (E, 6, 6) kg, kg m, kg m^2: fully submerged in water of 1000 kg/m^3,
    # about the CG (Lamb's prolate-spheroid factors on the equivalent spheroid)


@pytree
class WingStrips:
    """Spanwise strips of all lifting surfaces; movable ones pitch about their hinge.

    Each strip is also a volume element (a box chord x span x equivalent thickness).
    """

    part: jax.Array  # (S,) int, index into the wing-angle vector [W1, W2, W3, fixed=0]
    hinge_b: jax.Array  # (S, 3) m, a point of the hinge axis relative to the CG
    hinge_axis_b: jax.Array  # (S, 3) -, unit hinge axis; positive angle raises the leading edge
    center0_b: jax.Array  # (S, 3) m, strip mid-chord point at zero wing angle
    chord_axis0_b: jax.Array  # (S, 3) -, unit vector trailing edge -> leading edge at zero angle
    normal_axis0_b: jax.Array  # (S, 3) -, unit strip normal (suction side up) at zero angle
    span_axis_b: jax.Array  # (S, 3) -, unit spanwise vector
    chord: jax.Array  # (S,) m
    span: jax.Array  # (S,) m, strip width
    thickness_eq: jax.Array  # (S,) m, equivalent box thickness (volume / (chord * span))
    volume: jax.Array  # (S,) m^3, displacing volume (flooded part excluded)
    flooded_volume: jax.Array  # (S,) m^3, the flooded part: water fills it while wetted (physics/trapped_water.py)
    added_mass_normal: jax.Array  # (S,) kg, fully wetted, normal to the chord at mid-chord
    added_inertia_pitch: jax.Array  # (S,) kg m^2, fully wetted, about the mid-chord span axis
    cd_normal: jax.Array  # (S,) -, flat-plate normal drag coefficient (wing model "potential")
    cf_chord: jax.Array  # (S,) -, skin-friction coefficient along the chord (wing model "potential")
    pitch_axis_b: jax.Array  # (S, 3) -, chord x normal: the nose-up rotation axis of the strip
    te_arm: jax.Array  # (S,) m, distance from the hinge to the trailing edge
    induced: jax.Array  # (S, S) 1/m, lifting line: velocity along strip i's normal per unit circulation of j


@pytree
class Polar:
    """A 360-degree section polar on a uniform angle grid and a few Reynolds numbers."""

    alpha_start: jax.Array  # rad, first grid angle (-pi)
    alpha_step: jax.Array  # rad
    log10_re: jax.Array  # (m,) Reynolds-number grid, log10
    # (C_L, C_D, C_M (quarter chord, nose-up)), each (m * n,) Re-major: separate arrays, so that a
    # lookup gathers single numbers from each (vectorized loops; rows of three were not)
    table: tuple[jax.Array, jax.Array, jax.Array]

    @property
    def cl(self):
        """(m, n) lift coefficient."""
        return self.table[0].reshape(self.log10_re.shape[0], -1)

    @property
    def cd(self):
        """(m, n) drag coefficient."""
        return self.table[1].reshape(self.log10_re.shape[0], -1)

    @property
    def cm(self):
        """(m, n) quarter-chord pitching moment coefficient (nose-up positive)."""
        return self.table[2].reshape(self.log10_re.shape[0], -1)


@pytree
class WingAero:
    """Section model of the lifting strips (components/wing.py)."""
    polar: Polar
    le_suction: jax.Array  # -, efficiency of the unsteady leading-edge suction (1 = Garrick's)
    wagner_a: jax.Array  # (2,) -, Wagner-function coefficients A_1, A_2 (Jones)
    wagner_b: jax.Array  # (2,) -, their exponents b_1, b_2 per half-chord of travel
    paper_thrust_coefficient: jax.Array  # -, time-averaged C_fx of wing model "paper-averaged"


FREE_SURFACE_MODELS = ("none", "phi0", "rigid")  # [free_surface] model (physics/free_surface.py)


@pytree
class FreeSurface:
    """The factors of the free surface's image on a strip's circulation and added mass against its
    depth/chord (physics/free_surface.py), tabulated (vehicles/surface_images.csv)."""

    depth_chord: jax.Array  # (n,) -, the table's nodes
    circulation: jax.Array  # (n,) -, circulation over its deep value
    added_mass: jax.Array  # (n,) -, heave added mass over its deep value
    added_mass_slope: jax.Array  # (n,) -, d(added_mass)/d(depth_chord) at the nodes
    model: str = _static("none")  # "none" (deep-water strips), "phi0" or "rigid": the surface's limit


@pytree
class Flooding:
    """How the flooded parts of the wings take in and lose their water (physics/trapped_water.py)."""

    fill_time: jax.Array  # s, time constant of filling a wetted flooded part
    drain_time: jax.Array  # s, time constant of draining it when it leaves the water


@pytree
class MovingMasses:
    """Mass items riding on a wing (motor, propeller, ESC, wing shell): point masses that turn with
    their wing's angle. They are part of ``VehicleParams.mass`` and ``inertia_b`` (at zero wing
    angles, about that CG); their own inertia about their centres stays body-fixed."""

    mass: jax.Array  # (P,) kg
    part: jax.Array  # (P,) int, the wing it rides on [W1, W2, W3]
    hinge_b: jax.Array  # (P, 3) m, a point of that wing's hinge axis, relative to the CG
    hinge_axis_b: jax.Array  # (P, 3) -, that wing's unit hinge axis
    position0_b: jax.Array  # (P, 3) m, at zero wing angle, relative to the CG


@pytree
class Rotors:
    """Propeller rotors with their BLDC motors and ESCs; each rides on a wing and tilts with it."""

    part: jax.Array  # (R,) int, index into the wing-angle vector [W1, W2, W3, fixed=0]
    hinge_b: jax.Array  # (R, 3) m, a point of the carrying wing's hinge axis, relative to the CG
    hinge_axis_b: jax.Array  # (R, 3) -, that wing's unit hinge axis
    hub0_b: jax.Array  # (R, 3) m, propeller hub at zero wing angle, relative to the CG
    axis0_b: jax.Array  # (R, 3) -, unit thrust direction at zero wing angle
    spin: jax.Array  # (R,) -, +1: the rotor turns right-handed about its thrust axis, -1: left
    diameter: jax.Array  # (R,) m
    ct0: jax.Array  # (R,) -, static thrust coefficient, T = C_T rho n^2 D^4
    cp0: jax.Array  # (R,) -, static power coefficient, P = C_P rho n^3 D^5
    j_zero_thrust: jax.Array  # (R,) -, advance ratio where C_T reaches zero
    j_zero_power: jax.Array  # (R,) -, advance ratio where C_P reaches zero
    kv_rad: jax.Array  # (R,) rad/s/V, motor speed constant (K_t = 1 / kv_rad in N m/A)
    resistance: jax.Array  # (R,) ohm, winding (and ESC) resistance
    no_load_current: jax.Array  # (R,) A
    inertia: jax.Array  # (R,) kg m^2, rotor bell + propeller about the spin axis
    current_limit: jax.Array  # (R,) A, ESC current limit


@pytree
class Servos:
    """The wing servos of W1, W2, W3 (see components/servo.py)."""

    natural_frequency: jax.Array  # (3,) rad/s, position-loop bandwidth
    damping_ratio: jax.Array  # (3,) -
    stall_torque: jax.Array  # (3,) N m
    no_load_speed: jax.Array  # (3,) rad/s, also the rate limit
    inertia: jax.Array  # (3,) kg m^2, output side: gear-reflected motor + wing about its hinge
    travel: jax.Array  # (3,) rad, |angle| limit of the command


@pytree
class Battery:
    voltage: jax.Array  # V, open-circuit voltage
    resistance: jax.Array  # ohm, internal resistance


@pytree
class BodyAero:
    """Fuselage force coefficients (paper Eq. F_f), the same law in both media."""

    s_ref: jax.Array  # m^2, reference area
    c_ref: jax.Array  # m, reference length
    cd0: jax.Array  # -, zero-incidence drag
    cd_cross: jax.Array  # -, extra drag at 90 deg incidence (cross-flow), times sin^2
    cl_alpha: jax.Array  # 1/rad, lift slope of the body alone
    cy_beta: jax.Array  # 1/rad, side-force slope
    cl_beta: jax.Array  # 1/rad, rolling moment due to sideslip
    cm_alpha: jax.Array  # 1/rad, pitching moment due to incidence
    cn_beta: jax.Array  # 1/rad, yawing moment due to sideslip
    cl_p: jax.Array  # -, roll damping derivative (per p c / 2V)
    cm_q: jax.Array  # -, pitch damping derivative
    cn_r: jax.Array  # -, yaw damping derivative


@pytree
class HydroDamping:
    """Diagonal body damping in water (Fossen's D(nu) = D_lin + D_quad |nu|), the linear part
    viscous plus wave radiation, which fades with the CG's depth (physics/hull_damping.py)."""

    linear: jax.Array  # (6,) N s/m (surge, sway, heave) and N m s (roll, pitch, yaw), viscous
    quadratic: jax.Array  # (6,) N s^2/m^2 and N m s^2
    radiation: jax.Array  # (6,) N s/m and N m s, wave radiation with the hull at the surface
    radiation_depth: jax.Array  # m, CG depth over which the radiation falls by 1/e


@pytree
class SeabedContact:
    """Penalty contact of the hull with the seabed (the plane z = -water depth), at each hull
    element's lowest point that is below it: a spring-damper normal force that only pushes, and
    viscous friction along the bed (physics/seabed_contact.py)."""

    stiffness: jax.Array  # N/m, per contact point
    damping: jax.Array  # N s/m, per contact point, on the normal speed
    friction: jax.Array  # N s/m, per contact point, on the speed along the bed


@pytree
class VehicleParams:
    """Everything about one vehicle, in body axes about its CG (built by ``load_vehicle``)."""

    mass: jax.Array  # kg
    inertia_b: jax.Array  # (3, 3) kg m^2 about the CG, body axes
    cg_datum: jax.Array  # (3,) m, CG in the vehicle file's datum frame (reporting only)
    hull: HullCells
    ellipsoids: Ellipsoids
    wings: WingStrips
    aero: BodyAero
    damping: HydroDamping
    entry_momentum: jax.Array  # -, share of entering added-mass momentum taken from the body
    rotors: Rotors
    battery: Battery
    servos: Servos
    wing_aero: WingAero
    vectored_throttle: jax.Array  # -, pilot's throttle stick over the timed part of the vectored run ([calibration])
    seabed: SeabedContact
    moving_masses: MovingMasses
    flooding: Flooding
    free_surface: FreeSurface
    name: str = _static("vehicle")
    cell_model: str = _static("box-exact")  # wetted fraction of a box cell: "box-exact" or "linear" ramp
    water_entry: bool = _static(True)  # compute the entry momentum term (False when entry_momentum = 0)
    wing_model: str = _static("unsteady")  # "unsteady", "quasi-steady", "paper-averaged" or "potential"
    servo_model: str = _static("dynamic")  # "dynamic": wing angles are servo states; "ideal": follow commands
    mount: str = _static("free")  # "free"; "fixed": body velocities held (test stand, towing carriage), wings move


# --------------------------------------------------------------------------- environment
@pytree
class WaveField:
    """Linear (Airy) wave components eta = sum a cos(k (x cos d + y sin d) - w t + e)."""

    amplitude: jax.Array  # (K,) m
    wavenumber: jax.Array  # (K,) rad/m
    omega: jax.Array  # (K,) rad/s
    cos_dir: jax.Array  # (K,) -, direction the component travels towards
    sin_dir: jax.Array  # (K,)
    phase: jax.Array  # (K,) rad
    depth: jax.Array  # m, water depth used by the dispersion relation and the kinematics


@pytree
class Turbulence:
    """Frozen gusts carried by the mean wind (Taylor's hypothesis): with s = x cos d + y sin d - U t
    the along-wind coordinate of the air, each gust axis is sum_i a_i cos(k_i s + e_i)
    (``environment.dryden_turbulence``; no components: no gusts)."""

    wavenumber: jax.Array  # (K,) rad/m, along the mean wind
    amplitude: jax.Array  # (K, 3) m/s, of the along-wind, cross-wind (horizontal) and vertical gust
    phase: jax.Array  # (K, 3) rad
    cos_dir: jax.Array  # -, direction d the mean wind blows towards
    sin_dir: jax.Array
    speed: jax.Array  # m/s, U: the field moves with the mean wind


@pytree
class Environment:
    """Media, gravity, wind, current, the wave field and the world bounds (``make_environment``)."""

    gravity: jax.Array  # m/s^2
    rho_air: jax.Array  # kg/m^3
    rho_water: jax.Array  # kg/m^3
    mu_air: jax.Array  # Pa s
    mu_water: jax.Array  # Pa s
    wind_e: jax.Array  # (3,) m/s, mean air velocity, inertial axes (gusts: turbulence)
    current_e: jax.Array  # (3,) m/s, uniform water velocity, inertial axes
    waves: WaveField
    turbulence: Turbulence
    bounds_xy: jax.Array  # m, |x|, |y| beyond this the run stops (left the world)
    bounds_z: jax.Array  # (2,) m, [lowest, highest] z of the CG allowed


# --------------------------------------------------------------------------- state, controls
@pytree
class State:
    """The integrated state of one vehicle (see ``make_state``); a batch stacks each field."""

    position_e: jax.Array  # (3,) m, CG in the inertial frame
    quat_be: jax.Array  # (4,) -, unit quaternion [w, x, y, z], body -> inertial
    velocity_b: jax.Array  # (3,) m/s, CG velocity in body axes
    omega_b: jax.Array  # (3,) rad/s, body angular rate
    rotor_speed: jax.Array  # (R,) rad/s, rotor speeds (positive: thrust along the rotor axis)
    wing_angle: jax.Array | None = None  # (3,) rad, W1, W2, W3 about their hinges (None: zeros)
    wing_rate: jax.Array | None = None  # (3,) rad/s
    wagner: jax.Array | None = None  # (S, 2) m/s, Wagner lag states of each strip's upwash (None: zeros)
    trapped_water: jax.Array | None = None  # (S,) kg, water in each strip's flooded part (None: dry)


@pytree
class Controls:
    """Actuator commands held by the zero-order hold between controller calls."""

    wing_angle_rad: jax.Array  # (3,) rad, W1, W2 tilt (gamma_1, gamma_2) and W3 angle
    throttle: jax.Array  # (R,) -, ESC duty in [0, 1]


def zero_controls(n_rotors: int = 2, dtype=jnp.float64) -> Controls:
    """Wings at zero angle, rotors off."""
    return Controls(wing_angle_rad=jnp.zeros(3, dtype), throttle=jnp.zeros(n_rotors, dtype))


def make_state(position_e=(0.0, 0.0, 0.0), euler_zxy=(0.0, 0.0, 0.0), velocity_b=(0.0, 0.0, 0.0),
               omega_b=(0.0, 0.0, 0.0), rotor_speed=(0.0, 0.0), dtype=jnp.float64, wing_angle=None,
               wing_rate=None) -> State:
    """A state from the inertial position, ZXY Euler angles [phi, theta, psi] (rad) and rates.

    Wing angles and rates default to zero; the strips' Wagner states are filled in (zeros) by
    ``complete_state`` once the vehicle is known.
    """
    phi, theta, psi = (jnp.asarray(a, dtype) for a in euler_zxy)
    opt = lambda x: None if x is None else jnp.asarray(x, dtype)
    return State(jnp.asarray(position_e, dtype), quat_from_euler(phi, theta, psi), jnp.asarray(velocity_b, dtype),
                 jnp.asarray(omega_b, dtype), jnp.asarray(rotor_speed, dtype), opt(wing_angle), opt(wing_rate))


def complete_state(p: VehicleParams, s: State) -> State:
    """Fill the optional wing fields of a state (zero angles, rates and Wagner states, dry wings)."""
    dt = s.velocity_b.dtype
    batch = s.velocity_b.shape[:-1]
    z = lambda *shape: jnp.zeros(batch + shape, dt)
    return dataclasses.replace(
        s, wing_angle=z(3) if s.wing_angle is None else s.wing_angle,
        wing_rate=z(3) if s.wing_rate is None else s.wing_rate,
        wagner=z(p.wings.chord.shape[0], 2) if s.wagner is None else s.wagner,
        trapped_water=z(p.wings.chord.shape[0]) if s.trapped_water is None else s.trapped_water)
