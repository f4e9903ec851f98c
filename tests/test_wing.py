"""The strip model of the amphibious wings against closed forms and the polar."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import hankel2

from helpers import P, body_dict, box_item, load
from zspuffin.physics.vehicle import wing_loads
from zspuffin.sim import rk4_step
from zspuffin.environment import make_environment
from zspuffin.core.types import Controls, make_state

RHO = 998.2


def wing_vehicle(span, chord, strips, hinge_fraction, polar="thin-airfoil", downwash="none", model="unsteady",
                 core=1e-4):
    """A small box body carrying one movable wing (part W1) along y, deep under water."""
    wing = {"part": "W1", "y_root": P(-span / 2, "m"), "y_tip": P(span / 2, "m"), "chord": P(chord, "m"),
            "thickness_ratio": P(0.01, "-"), "hinge_point": P([0.0, 0.0, 0.0], "m"),
            "hinge_axis": P([0.0, -1.0, 0.0], "-"), "hinge_chord_fraction": P(hinge_fraction, "-"),
            "strips": P(strips, "-"), "flooded_fraction": P(1.0, "-")}
    d = body_dict({"body": {"shape": "box", "center": P([0.0, 0.0, -0.3], "m"), "size": P([0.2, 0.1, 0.1], "m")}},
                  (0.05, 0.05, 0.05), {"body": box_item(3.0, (0.0, 0.0, -0.3), (0.2, 0.1, 0.1))}, {"W": wing})
    d["wing_aero"] = {"model": model, "polar": polar, "downwash": downwash,
                      "le_suction_efficiency": P(1.0, "-"), "wagner_a": P([0.165, 0.335], "-"),
                      "wagner_b": P([0.0455, 0.3], "-"), "vortex_core": P(core, "m"),
                      "paper_thrust_coefficient": P(0.0, "-")}
    return d


def theodorsen_garrick(U, b, k, a, alpha0, rho=RHO):
    """Per unit span: complex lift amplitude (Theodorsen) and mean thrust (Garrick) of a plate
    pitching alpha0 e^{i w t} about x = a b (mid-chord origin, towards the trailing edge)."""
    C = hankel2(1, k) / (hankel2(1, k) + 1j * hankel2(0, k))
    w = k * U / b
    Q = alpha0 * (U + b * (0.5 - a) * 1j * w)  # upwash at the three-quarter chord
    L = np.pi * rho * b**2 * (U * 1j * w + b * a * w**2) * alpha0 + 2 * np.pi * rho * U * b * C * Q
    suction = np.pi * rho * b / 4 * abs(2 * C * Q - 1j * w * b * alpha0) ** 2
    return L, suction - 0.5 * np.real(L * np.conj(alpha0))


def integrate_prescribed(p, env, kinematics, dt, n, depth=-5.0):
    """Loads on the held vehicle while its wings follow ``kinematics(t) -> (angles, rates,
    nu_dot)``; the strips' Wagner states are integrated with RK4. Returns (times, loads (n, 9))."""

    def loads(z, t):
        angle, rate, nu_dot = kinematics(t)
        s = make_state((0.0, 0.0, depth), wing_angle=angle, wing_rate=rate)
        return wing_loads(p, env, type(s)(**{**vars(s), "wagner": z}), nu_dot, t)

    def step(z, t):
        return rk4_step(lambda zz, tt: loads(zz, tt)[1], z, t, dt), loads(z, t)[0]

    times = jnp.arange(n, dtype=jnp.float64) * dt
    _, gens = jax.jit(lambda z: jax.lax.scan(step, z, times))(jnp.zeros((p.wings.chord.shape[0], 2)))
    return np.asarray(times), np.asarray(gens)


def prescribed_pitching(p, env, alpha0, omega, periods=6, steps_per_period=400):
    """Wing W1 pitching alpha0 sin(omega t) with the body held: time, force history (N)."""
    one = lambda x: jnp.stack([x, 0.0, 0.0])
    kin = lambda t: (one(alpha0 * jnp.sin(omega * t)), one(alpha0 * omega * jnp.cos(omega * t)),
                     jnp.zeros(9).at[6].set(-alpha0 * omega**2 * jnp.sin(omega * t)))
    return integrate_prescribed(p, env, kin, 2 * np.pi / omega / steps_per_period, periods * steps_per_period)


@pytest.mark.parametrize("hinge_fraction,k", [(0.0, 1.0), (0.25, 0.5), (0.25, 1.0)])
def test_small_pitching_foil_matches_theodorsen_and_garrick(hinge_fraction, k):
    span, chord, U, alpha0 = 1.0, 0.1, 1.0, np.radians(2.0)
    p = load(wing_vehicle(span, chord, 4, hinge_fraction))
    env = make_environment(current_e=(-U, 0.0, 0.0))  # the body holds still in a stream of U
    b = chord / 2
    omega = k * U / b
    t, gen = prescribed_pitching(p, env, alpha0, omega)
    last = t >= t[-1] - 2 * (2 * np.pi / omega) + 1e-12  # two periods after the start-up
    lift, thrust = gen[last, 2], gen[last, 0]
    ph = np.exp(1j * omega * t[last])
    lift_c = 2 * np.mean(lift * np.conj(ph))  # complex amplitude at the pitching frequency
    L_ref, T_ref = theodorsen_garrick(U, b, k, 2 * hinge_fraction - 1, alpha0)
    # the closed form pitches as Re(alpha0 e^{iwt}) = alpha0 cos(wt); here alpha0 sin(wt)
    assert abs(lift_c - (-1j) * L_ref * span) < 0.10 * abs(L_ref) * span  # amplitude and phase
    if hinge_fraction == 0.0:  # pitching about the leading edge at k = 1 makes thrust
        assert T_ref > 0
        assert np.mean(thrust) == pytest.approx(T_ref * span, rel=0.10)
    else:  # otherwise the mean is small: within 10 % of the suction force it is made of
        L_s, _ = theodorsen_garrick(U, b, k, 2 * hinge_fraction - 1, alpha0)
        scale = 0.5 * np.real(L_s * np.conj(alpha0)) * span
        assert abs(np.mean(thrust) - T_ref * span) < 0.10 * abs(scale)


def steady_wing_force(p, env, alpha, beta=0.0, speed=15.0, duration=1.5, dt=1e-3):
    """Force on a fixed wing (W1 at zero angle) in a stream at incidence alpha and sideslip beta,
    after its Wagner states have settled; and the stream direction (the relative wind)."""
    stream = speed * jnp.stack([-jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta) + 0 * alpha, jnp.sin(alpha) * jnp.cos(beta)])
    env = type(env)(**{**vars(env), "wind_e": stream})
    base = make_state((0.0, 0.0, 50.0))

    def step(z, _):
        s = type(base)(**{**vars(base), "wagner": z})
        gen, zd = wing_loads(p, env, s, jnp.zeros(9))
        return z + dt * zd, gen

    z0 = jnp.zeros((p.wings.chord.shape[0], 2))
    _, gens = jax.lax.scan(step, z0, None, length=int(duration / dt))
    return gens[-1, :3], stream / speed


def helmbold(a0, aspect):
    x = a0 / (np.pi * aspect)
    return a0 / (np.sqrt(1 + x * x) + x)


@pytest.fixture(scope="module")
def finite_wing():
    # aspect ratio 6, chord 1 m: Re = 1e6 at 15 m/s, where the NACA 0015 polar is linear at small
    # incidence (at the Puffin's Re of 1e5 it is not, and linear theory would not apply)
    span, chord = 6.0, 1.0
    p = load(wing_vehicle(span, chord, 16, 0.25, polar="naca0015", downwash="lifting-line"))
    return p, make_environment(), span * chord, span / chord


def test_static_wing_lift_slope_matches_finite_wing_theory(finite_wing):
    from zspuffin.components.polar import polar_coefficients
    p, env, area, aspect = finite_wing
    speed, da = 15.0, np.radians(2.0)
    q = 0.5 * float(env.rho_air) * speed**2 * area
    f = jax.jit(lambda a: steady_wing_force(p, env, a, speed=speed)[0])
    lift = lambda a: float(np.dot(np.asarray(f(jnp.asarray(a))), [np.sin(a), 0.0, np.cos(a)]))
    slope = (lift(da) - lift(-da)) / (2 * da) / q
    re = float(env.rho_air) * speed * 1.0 / float(env.mu_air)
    cl2d = lambda a: float(polar_coefficients(p.wing_aero.polar, jnp.asarray(a), jnp.asarray(re))[0])
    a0 = (cl2d(da) - cl2d(-da)) / (2 * da)
    assert slope == pytest.approx(helmbold(a0, aspect), rel=0.05)
    assert slope < 0.8 * a0  # the finite span matters


def test_static_wing_stalls_near_the_polar_and_drag_opposes_the_wind(finite_wing):
    from zspuffin.components.polar import polar_coefficients
    p, env, area, aspect = finite_wing
    speed = 15.0
    q = 0.5 * float(env.rho_air) * speed**2 * area
    re = float(env.rho_air) * speed * 1.0 / float(env.mu_air)
    alphas = np.radians(np.arange(0.0, 30.0, 1.0))
    f = jax.jit(jax.vmap(lambda a: steady_wing_force(p, env, a, speed=speed)[0]))
    F = np.asarray(f(jnp.asarray(alphas)))
    cl = (F[:, 2] * np.cos(alphas) + F[:, 0] * np.sin(alphas)) / q
    cl2d = np.asarray(polar_coefficients(p.wing_aero.polar, jnp.asarray(alphas), jnp.full(alphas.shape, re))[0])
    stall_3d, stall_2d = alphas[np.argmax(cl)], alphas[np.argmax(cl2d)]
    induced = cl.max() / (np.pi * aspect)  # the wing sees its downwash on top of the section's angle
    assert stall_2d - np.radians(1.0) <= stall_3d <= stall_2d + induced + np.radians(2.0)
    assert 0.7 * cl2d.max() <= cl.max() <= cl2d.max()


def test_drag_opposes_the_relative_wind_and_lift_is_perpendicular_to_it_for_any_alpha_and_beta(finite_wing):
    p, env, _, _ = finite_wing
    a, b = np.meshgrid(np.radians(np.arange(-180.0, 180.0, 30.0) + 7.0), np.radians([-60.0, -20.0, 0.0, 35.0, 80.0]))
    f = jax.jit(jax.vmap(lambda x, y: steady_wing_force(p, env, x, y, duration=0.5)))
    F, wind_dir = (np.asarray(x) for x in f(jnp.asarray(a.ravel()), jnp.asarray(b.ravel())))
    along = np.sum(F * wind_dir, -1)  # component along the relative wind (the direction the air moves)
    assert np.all(along > 0)  # drag pushes the wing downstream, never upstream
    # strip forces lie in the chord-normal plane: spanwise flow makes no lift
    assert np.all(np.abs(F[:, 1]) <= 1e-9 * np.abs(F).max())
    # the lift (force across the wind) turns with the incidence below the stall: up for a > 0
    small = (np.abs(a.ravel()) < np.radians(10.0)) & (np.abs(b.ravel()) < np.radians(40.0))
    lift = F - along[:, None] * wind_dir
    assert np.all(np.sign(lift[small, 2]) == np.sign(a.ravel()[small]))


# --------------------------------------------------------------------------- flapping in still water
OMEGA_PAPER, AMPLITUDE_PAPER = 15.0, 0.5  # rad/s (2 pi f), rad: the paper's flapping tests


def flapping_loads_held(p, env, offset, omega=OMEGA_PAPER, amplitude=AMPLITUDE_PAPER, periods=5, n=400):
    """Loads on the held vehicle with all three wings flapping offset + A sin(w t) (prescribed),
    over the last two periods."""
    kin = lambda t: (jnp.full(3, offset + amplitude * jnp.sin(omega * t)),
                     jnp.full(3, amplitude * omega * jnp.cos(omega * t)),
                     jnp.zeros(9).at[6:].set(-amplitude * omega**2 * jnp.sin(omega * t)))
    t, gens = integrate_prescribed(p, env, kin, 2 * np.pi / omega / n, periods * n, depth=-2.0)
    return t[-2 * n:], gens[-2 * n:]


def harmonics(t, x, omega, n=5):
    """Amplitudes of x at 0, f, 2f, ... (n of them)."""
    return np.array([abs(np.mean(x * np.exp(-1j * k * omega * t))) * (1 if k == 0 else 2) for k in range(n)])


@pytest.fixture(scope="module")
def puffin_in_water():
    from zspuffin.vehicle.loader import load_vehicle
    return load_vehicle(), make_environment()


def test_flapping_at_rest_thrusts_with_even_harmonics_and_lifts_with_odd_ones(puffin_in_water):
    p, env = puffin_in_water
    t, gen = flapping_loads_held(p, env, 0.0)
    fx, fz = harmonics(t, gen[:, 0], OMEGA_PAPER), harmonics(t, gen[:, 2], OMEGA_PAPER)
    assert np.mean(gen[:, 0]) > 0.5  # N: forward thrust at zero speed
    assert fx[0] > 0 and fx[2] > 0.05 * fx[0] and fx[4] > 0.01 * fx[0]
    assert max(fx[1], fx[3]) < 1e-3 * fx[0]  # no odd harmonics in the thrust (start-up transient aside)
    assert fz[1] > fx[0] and fz[3] > 0.01 * fz[1]
    assert max(fz[0], fz[2], fz[4]) < 1e-3 * fz[1]  # vertical force at f and 3f, zero mean


def test_flapping_offset_breaks_the_symmetry(puffin_in_water):
    p, env = puffin_in_water
    t, gen = flapping_loads_held(p, env, 0.3)
    fx, fz = harmonics(t, gen[:, 0], OMEGA_PAPER), harmonics(t, gen[:, 2], OMEGA_PAPER)
    assert fx[1] > 0.05 * fx[0]  # the thrust now pulses once per stroke
    assert np.mean(gen[:, 2]) > 0.05 * fz[1]  # and the offset tilts the mean force upwards


# --------------------------------------------------------------------------- servos under load
@dataclasses.dataclass(frozen=True)
class SineCommand:
    """Wing commands A sin(w t) on all three servos."""

    amplitude: float
    omega: float

    def init(self, inputs, state):
        return jnp.zeros(())

    def __call__(self, inputs, cs, t, state):
        th = self.amplitude * jnp.sin(self.omega * t)
        return cs, Controls(wing_angle_rad=jnp.full(3, th), throttle=jnp.zeros(2))


def servo_response(p, env, amplitude, omega, duration=4.0, z=-2.0):
    """Amplitude ratio and lag of W1 on the held vehicle (CG at height z) for a sine command."""
    from zspuffin.sim import rollout
    held = dataclasses.replace(p, mount="fixed")
    tr = rollout(held, env, make_state((0.0, 0.0, z)), SineCommand(amplitude, omega), None, duration,
                 1e-3, 1e-3)
    t = np.asarray(tr.time)
    keep = t > duration - 4 * np.pi / omega
    angle = np.asarray(tr.state.wing_angle)[keep, 0]
    c = 2 * np.mean(angle * np.exp(-1j * omega * t[keep]))  # vs the command's -i A
    return abs(c) / amplitude, -np.angle(c / (-1j))  # amplitude ratio, lag (rad)


def test_servo_tracks_within_its_limits_and_loses_amplitude_and_lags_beyond_them(puffin_in_water):
    p, env = puffin_in_water
    ratio_easy, lag_easy = servo_response(p, env, 0.1, 3.0)
    assert ratio_easy == pytest.approx(1.0, abs=0.05) and lag_easy < np.radians(15.0)
    # a servo with a tenth of the stall torque, at the paper's flapping settings: under water the
    # hinge moments exceed what it can give, it loses amplitude and lags; in air it keeps up
    weak = dataclasses.replace(p, servos=dataclasses.replace(p.servos, stall_torque=0.1 * p.servos.stall_torque))
    ratio_water, lag_water = servo_response(weak, env, AMPLITUDE_PAPER, OMEGA_PAPER)
    assert ratio_water < 0.8 and lag_water > np.radians(45.0)
    ratio_air, lag_air = servo_response(weak, env, AMPLITUDE_PAPER, OMEGA_PAPER, z=3.0)
    assert ratio_air > ratio_water + 0.15 and lag_air < lag_water


def test_potential_flow_flapping_makes_no_mean_force_and_the_paper_model_adds_its_thrust():
    from zspuffin.vehicle.loader import load_vehicle
    env = make_environment()
    # potential flow: the fluid impulse is periodic, so its mean rate (the mean force) is zero
    pot = load_vehicle(overrides={"wing_aero.model": "potential", "added_mass.flat_plate_normal_drag": 0.0,
                                  "added_mass.skin_friction": 0.0})
    t, gen = flapping_loads_held(pot, env, 0.0, periods=3)
    assert abs(np.mean(gen[:, 0])) < 1e-6 * np.abs(gen[:, 0]).max()
    # paper-averaged: the same plus 1/2 rho C_fx S (l_TE theta')^2 along each chord
    cfx = 0.4
    pap = load_vehicle(overrides={"wing_aero.model": "paper-averaged", "wing_aero.paper_thrust_coefficient": cfx})
    t, gen = flapping_loads_held(pap, env, 0.0, periods=3)
    w = pap.wings
    moving = np.asarray(w.part) < 3
    rate = AMPLITUDE_PAPER * OMEGA_PAPER * np.cos(OMEGA_PAPER * t)
    angle = AMPLITUDE_PAPER * np.sin(OMEGA_PAPER * t)
    per_strip = 0.5 * float(env.rho_water) * cfx * np.asarray(w.chord * w.span * w.te_arm**2)[moving].sum()
    expected = np.mean(per_strip * rate**2 * np.cos(angle))  # along the chord, projected on x
    assert np.mean(gen[:, 0]) == pytest.approx(expected, rel=1e-3)


def test_derivative_has_finite_gradients_at_rest():
    # linearising at rest (hover, floating) must not meet 0/0 in the strips' angles and speeds
    from zspuffin.vehicle.loader import load_vehicle
    from zspuffin.physics import state_derivative
    p = load_vehicle()
    u = Controls(wing_angle_rad=jnp.zeros(3), throttle=jnp.zeros(2))
    for z in (5.0, -1.0):  # in air and under water
        f = lambda v: state_derivative(p, make_environment(), make_state((0.0, 0.0, z), velocity_b=v), u, 0.0).omega_b
        J = jax.jacfwd(f)(jnp.zeros(3))
        assert np.all(np.isfinite(np.asarray(J)))


def _strips(ys, chord=0.1, x=0.0):
    """A strips dict (params' layout) of edges ys[k]..ys[k+1] along y at x, normals up."""
    ys = np.asarray(ys, float)
    n = len(ys) - 1
    mid = 0.5 * (ys[:-1] + ys[1:])
    return {"chord": np.full(n, chord), "span": np.abs(np.diff(ys)),
            "center0_b": np.stack([np.full(n, x), mid, np.zeros(n)], -1),
            "chord_axis0_b": np.tile([1.0, 0.0, 0.0], (n, 1)), "pitch_axis_b": np.tile([0.0, -1.0, 0.0], (n, 1)),
            "normal_axis0_b": np.tile([0.0, 0.0, 1.0], (n, 1))}


def _join(*parts):
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_carry_through_joins_the_wing_roots_across_the_fuselage():
    """'lifting-line-carry-through': the two roots at the fuselage's sides (y = +-0.05) continue
    their bound vortices to y = 0, so a symmetric root load induces what one horseshoe spanning
    both root strips does (Biot-Savart superposition, the legs at y = 0 cancel); nothing else
    changes, and a wing that crosses the plane of symmetry has no root to join."""
    from zspuffin.vehicle.wings import free_root_edges, lifting_line_matrix

    left, right = _strips([-0.3, -0.2, -0.1, -0.05]), _strips([0.05, 0.1, 0.2, 0.3])
    tail = _strips([-0.1, -0.03, 0.03, 0.1], chord=0.06, x=-0.3)
    s = _join(left, right, tail)
    root_a, root_b = free_root_edges(s)
    assert np.flatnonzero(root_a | root_b).tolist() == [2, 3]  # the strips at -0.1..-0.05 and 0.05..0.1
    K, Kc = lifting_line_matrix(s, 0.005), lifting_line_matrix(s, 0.005, carry_through=True)
    np.testing.assert_allclose(np.delete(Kc, [2, 3], 1), np.delete(K, [2, 3], 1), rtol=0, atol=0)
    span = _strips([-0.1, 0.1])  # one horseshoe over both root strips and the fuselage
    ref = lifting_line_matrix(_join(s, span), 0.005)[:-1, -1]
    np.testing.assert_allclose(Kc[:, 2] + Kc[:, 3], ref, rtol=1e-12, atol=1e-12)
    assert np.abs(K[:, 2] + K[:, 3] - ref).max() > 1.0  # separate roots shed their whole circulation
    whole = _join(_strips([-0.3, -0.1, 0.1, 0.3]), tail)
    assert not np.any(np.concatenate(free_root_edges(whole)))
    np.testing.assert_array_equal(lifting_line_matrix(whole, 0.005, carry_through=True),
                                  lifting_line_matrix(whole, 0.005))


def test_carried_through_wing_sends_downwash_onto_every_tail_strip():
    """The shipped vehicle's layout: with separate roots ("lifting-line") the inner wings' root
    vortices (y = +-0.045 m) put upwash on the tail's middle strips for an even load on the
    wings; carried through (the shipped "lifting-line-carry-through"), the whole tail sees
    downwash."""
    from zspuffin.vehicle.loader import load_vehicle

    p = load_vehicle(overrides={"wing_aero.downwash": "lifting-line"})
    pc = load_vehicle()
    tail = np.asarray(p.wings.part) == 2  # W3 (index 2 of the wing angles)
    for q, upwash_in_the_middle in ((p, True), (pc, False)):
        K = np.asarray(q.wings.induced)
        even = K[np.ix_(tail, ~tail)].sum(1)  # unit circulation on every wing strip
        assert np.all(even < 0) != upwash_in_the_middle
