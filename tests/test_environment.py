import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin import environment as E


def test_dispersion_relation_is_solved():
    omega = np.array([0.5, 2.0, 6.0])
    for h in (0.5, 5.0, 100.0):
        k = E.wavenumber_from_omega(omega, h)
        np.testing.assert_allclose(9.80665 * k * np.tanh(k * h), omega**2, rtol=1e-12)


def test_jonswap_sea_has_the_requested_significant_height_and_is_seeded():
    key = jax.random.PRNGKey(3)
    w = E.jonswap_sea(key, hs=0.3, tp=2.5, n_components=200)
    m0 = float(jnp.sum(w.amplitude**2) / 2)
    # the components cover [0.5, 3] w_p, which holds almost all of the spectrum's energy
    assert 4 * np.sqrt(m0) == pytest.approx(0.3, rel=0.03)
    again = E.jonswap_sea(key, hs=0.3, tp=2.5, n_components=200)
    assert np.array_equal(np.asarray(w.phase), np.asarray(again.phase))
    other = E.jonswap_sea(jax.random.PRNGKey(4), hs=0.3, tp=2.5, n_components=200)
    assert not np.array_equal(np.asarray(w.phase), np.asarray(other.phase))


def test_jonswap_peak_is_at_the_peak_period():
    w = np.linspace(0.5, 10, 20000)
    S = E.jonswap_spectrum(w, 0.3, 2.0)
    assert w[np.argmax(S)] == pytest.approx(2 * np.pi / 2.0, rel=1e-3)


def test_regular_wave_elevation_and_deep_water_orbital_speed():
    env = E.make_environment(waves=E.regular_wave(0.01, 1.2, np.radians(30), depth=50.0))
    w = env.waves
    x = jnp.linspace(0, 5, 11)
    eta = E.surface_elevation(env, x, jnp.zeros_like(x), 0.7)
    np.testing.assert_allclose(eta, 0.005 * np.cos(float(w.wavenumber[0]) * np.asarray(x) * np.cos(np.radians(30)) - 2 * np.pi / 1.2 * 0.7), atol=1e-14)
    # deep water: speed a * omega * exp(k z) below the surface, constant along the orbit
    z = -0.3
    k = float(w.wavenumber[0])
    speeds = []
    for t in np.linspace(0, 1.2, 7):
        # a point well below the surface so that stretching does not matter much
        v = E.orbital_velocity(env, jnp.array([0.0, 0.0, z]), t)
        speeds.append(float(jnp.linalg.norm(v)))
    eta_amp = 0.005
    assert np.ptp(speeds) / np.mean(speeds) < 0.03  # circular orbits (stretching is small: k a = 0.014)
    assert np.mean(speeds) == pytest.approx(eta_amp * 2 * np.pi / 1.2 * np.exp(k * z), rel=0.01)


def test_orbital_velocity_is_divergence_free_below_the_surface():
    env = E.make_environment(waves=E.regular_wave(0.02, 2.0, 0.4, depth=3.0))
    p = jnp.array([0.3, -0.2, -1.0])
    h = 1e-5
    div = 0.0
    for i in range(3):
        dp = jnp.zeros(3).at[i].set(h)
        div += float((E.orbital_velocity(env, p + dp, 0.3)[i] - E.orbital_velocity(env, p - dp, 0.3)[i]) / (2 * h))
    assert abs(div) < 1e-3 * 0.01 * np.pi  # small against a*omega*k ~ 1e-2


def test_orbital_velocity_vanishes_at_the_bottom_vertically():
    env = E.make_environment(waves=E.regular_wave(0.1, 2.0, 0.0, depth=2.0))
    v = E.orbital_velocity(env, jnp.array([0.1, 0.0, -2.0]), 0.2)
    assert abs(float(v[2])) < 1e-12


def test_density_blends_between_the_media():
    env = E.make_environment()
    assert float(E.blend_density(env, 0.0)) == pytest.approx(E.RHO_AIR)
    assert float(E.blend_density(env, 1.0)) == pytest.approx(E.RHO_WATER_FRESH)
