"""A wing section's lift and moment against Theodorsen's closed forms, in water and in air.

One 2-D wing (four strips, no downwash, a thin flat plate) on a held body moving at U through
still fluid, pitching about its hinge or heaving with the body, at reduced frequencies 0.1-3.
Theodorsen's lift and moment (about the pitch axis x = a b, mid-chord origin, towards the
trailing edge; h downwards, alpha nose-up; Bisplinghoff, Ashley & Halfman 1955, eqs. 5-308/309):

    L   = pi rho b^2 (h'' + U a' - b a alpha'') + 2 pi rho U b C(k) Q
    M_a = pi rho b^2 (b a h'' - U b (1/2 - a) alpha' - b^2 (1/8 + a^2) alpha'') + 2 pi rho U b^2 (a + 1/2) C(k) Q
    Q   = h' + U alpha + b (1/2 - a) alpha'

with C(k) = H1(k) / (H1(k) + i H0(k)) (Hankel functions of the second kind). The model's Wagner
states (Jones's two exponentials) approximate C(k) within about 2 %.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import hankel2

from helpers import load
from test_wing import wing_vehicle
from zspuffin.core.types import make_state
from zspuffin.environment import make_environment
from zspuffin.physics.vehicle import wing_loads
from zspuffin.sim import rk4_step

SPAN, CHORD, U = 1.0, 0.1, 1.0
B = CHORD / 2
WATER_DEPTH, AIR_HEIGHT = -5.0, 50.0  # m: deep in water, high in air (the strip's medium)


def theodorsen(rho, k, a, alpha0, h0):
    """Complex amplitudes per unit span of L and M_a for alpha0 e^{iwt}, h0 e^{iwt}."""
    C = hankel2(1, k) / (hankel2(1, k) + 1j * hankel2(0, k))
    w = k * U / B
    al, al_d, al_dd = alpha0, 1j * w * alpha0, -w * w * alpha0
    h_d, h_dd = 1j * w * h0, -w * w * h0
    Q = h_d + U * al + B * (0.5 - a) * al_d
    L = np.pi * rho * B**2 * (h_dd + U * al_d - B * a * al_dd) + 2 * np.pi * rho * U * B * C * Q
    M = (np.pi * rho * B**2 * (B * a * h_dd - U * B * (0.5 - a) * al_d - B**2 * (0.125 + a * a) * al_dd)
         + 2 * np.pi * rho * U * B**2 * (a + 0.5) * C * Q)
    return L, M


def harmonic_loads(p, height, k, alpha0, h0, periods=6, steps=400):
    """Phase w t and the lift (body z) and moment about the hinge over the last two periods, for pitch alpha0 sin(wt) about the hinge and heave
    h0 sin(wt) (downwards): the body moves at U along +x through still fluid."""
    w = k * U / B
    dt = 2 * jnp.pi / w / steps
    one = lambda x: jnp.stack([x, 0.0, 0.0])

    def loads(z, t):
        s, c = jnp.sin(w * t), jnp.cos(w * t)
        st = make_state((0.0, 0.0, height), velocity_b=jnp.stack([U + 0.0 * c, 0.0 * c, -h0 * w * c]), wing_angle=one(alpha0 * s),
                        wing_rate=one(alpha0 * w * c))
        nu_dot = jnp.zeros(9).at[2].set(h0 * w * w * s).at[6].set(-alpha0 * w * w * s)
        return wing_loads(p, env, type(st)(**{**vars(st), "wagner": z}), nu_dot, t)

    def step(z, t):
        return rk4_step(lambda zz, tt: loads(zz, tt)[1], z, t, dt), loads(z, t)[0]

    times = jnp.arange(periods * steps, dtype=jnp.float64) * dt
    _, gen = jax.lax.scan(step, jnp.zeros((p.wings.chord.shape[0], 2)), times)
    last = slice((periods - 2) * steps, None)
    return w * times[last], gen[last][:, jnp.array([2, 6])]


def amplitudes(phase, x):
    """Complex amplitudes at the motion's frequency of the columns of x over whole periods of the
    phase w t. The closed forms move as Re(x0 e^{iwt}) = x0 cos(wt); here x0 sin(wt) = Re(-i x0 e^{iwt})."""
    return 2j * np.mean(x * np.exp(-1j * phase)[:, None], axis=0)


env = make_environment()
CASES = [(medium, k, motion) for medium in ("water", "air") for k in (0.1, 0.5, 1.0, 2.0, 3.0)
         for motion in ("pitch", "heave")]


HINGES = (0.0, 0.25, 0.5)  # hinge positions (chords behind the leading edge)


@pytest.fixture(scope="module")
def section_cases():
    """All CASES at every hinge position, in one compilation: the three vehicles (which differ
    only in their numbers) and the cases are a batch."""
    ps = [load(wing_vehicle(SPAN, CHORD, 4, h, polar="thin-airfoil")) for h in HINGES]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *ps)
    alpha0, h0 = np.radians(1.0), 0.002  # small: linear theory
    height = jnp.array([WATER_DEPTH if m == "water" else AIR_HEIGHT for m, _, _ in CASES])
    ks = jnp.array([k for _, k, _ in CASES])
    pitch = jnp.array([m == "pitch" for _, _, m in CASES])
    cases = jax.vmap(lambda p, z, k, is_p: harmonic_loads(p, z, k, jnp.where(is_p, alpha0, 0.0), jnp.where(is_p, 0.0, h0)),
                     in_axes=(None, 0, 0, 0))
    phase, loads = (np.asarray(x) for x in jax.jit(jax.vmap(cases, in_axes=(0, None, None, None)))(stacked, height, ks,
                                                                                                     pitch))
    L, M = np.array([[amplitudes(ph, x) for ph, x in zip(phase[i], loads[i], strict=True)]
                     for i in range(len(HINGES))]).transpose(2, 0, 1)
    return alpha0, h0, L, M


@pytest.mark.parametrize("hinge", range(len(HINGES)), ids=[f"hinge{h:g}c" for h in HINGES])
@pytest.mark.parametrize("case", range(len(CASES)), ids=[f"{m}-k{k:g}-{x}" for m, k, x in CASES])
def test_lift_and_moment_match_theodorsen(section_cases, hinge, case):
    alpha0, h0, L, M = section_cases
    medium, k, motion = CASES[case]
    rho = float(env.rho_water if medium == "water" else env.rho_air)
    a = 2 * HINGES[hinge] - 1
    L_ref, M_ref = theodorsen(rho, k, a, alpha0 if motion == "pitch" else 0.0, h0 if motion == "heave" else 0.0)
    L_ref, M_ref = L_ref * SPAN, M_ref * SPAN
    assert abs(L[hinge, case] - L_ref) < 0.05 * abs(L_ref)  # amplitude and phase
    # the moment about a pitch axis can pass through zero where the lift does not (a = -1/2 in
    # heave: only the non-circulatory part is left): compare on the scale of the lift's moment arm
    scale = max(abs(M_ref), B * abs(L_ref) / 4)
    assert abs(M[hinge, case] - M_ref) < 0.05 * scale


def steady_center_of_pressure(height, alpha, hinge=0.5, duration=3.0, dt=1e-3):
    """Centre of pressure (from the leading edge, in chords) of the wing held at ``alpha`` in a
    stream of U, after its Wagner states have settled: from the hinge moment and normal force."""
    p = load(wing_vehicle(SPAN, CHORD, 4, hinge, polar="thin-airfoil"))
    one = jnp.array([alpha, 0.0, 0.0])
    st = make_state((0.0, 0.0, height), velocity_b=(U, 0.0, 0.0), wing_angle=one)

    def step(z, _):
        gen, zd = wing_loads(p, env, type(st)(**{**vars(st), "wagner": z}), jnp.zeros(9))
        return z + dt * zd, gen

    _, gens = jax.lax.scan(step, jnp.zeros((4, 2)), None, length=int(duration / dt))
    gen = np.asarray(gens[-1])
    normal = np.array([-np.sin(alpha), 0.0, np.cos(alpha)])  # of the chord pitched nose-up by alpha
    N = gen[:3] @ normal
    return hinge - gen[6] / (CHORD * N)


@pytest.mark.parametrize("medium", ["water", "air"])
def test_steady_center_of_pressure_is_at_the_quarter_chord(medium):
    height = WATER_DEPTH if medium == "water" else AIR_HEIGHT
    cp = steady_center_of_pressure(height, np.radians(3.0))
    assert abs(float(cp) - 0.25) < 0.01
