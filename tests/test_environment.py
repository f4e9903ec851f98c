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


# --------------------------------------------------------------------------- turbulence
def test_dryden_low_altitude_scales_are_the_military_specification_s():
    # MIL-F-8785C below 1000 ft, by hand at 10 m (32.81 ft) in a 5 m/s wind: c = 0.177 + 0.000823 h
    # = 0.20400, sigma_w = 0.1 W20 = 0.5, sigma_u = sigma_w / c^0.4 = 0.9443, L_u = h / c^1.2 =
    # 221.0 ft = 67.37 m, L_w = h
    from zspuffin.environment import dryden_scales

    (su, sv, sw), (lu, lv, lw) = dryden_scales(5.0, 10.0)
    assert sw == pytest.approx(0.5) and su == sv == pytest.approx(0.9443, abs=1e-4)
    assert lu == lv == pytest.approx(67.37, abs=0.01) and lw == pytest.approx(10.0)
    assert dryden_scales(5.0, 1.0) == dryden_scales(5.0, 10 * 0.3048)  # the model's lowest height, 10 ft


def test_dryden_field_carries_the_spectra_variance_and_is_frozen_in_the_mean_wind():
    from zspuffin.environment import dryden_scales, dryden_spectra, dryden_turbulence, wind_at

    wind = (3.0, 4.0, 0.0)  # 5 m/s towards 53 deg
    tb = dryden_turbulence(jax.random.PRNGKey(3), wind, altitude=10.0)
    env = E.make_environment(wind_e=wind, turbulence=tb)
    (sigmas, lengths), k = dryden_scales(5.0, 10.0), np.asarray(tb.wavenumber)
    # the components' variance is the spectra's integral over the band they cover: the closed forms
    # (2/pi) atan(L k) (along wind) and (1/pi) (2 atan(L k) - L k / (1 + (L k)^2)) (across, vertical)
    edges = np.geomspace(0.01 / lengths[0], 10.0, k.size + 1)
    def share(x, along):
        return (2 / np.pi) * np.arctan(x) if along else (2 * np.arctan(x) - x / (1 + x * x)) / np.pi
    for j in range(3):
        band = share(lengths[j] * edges[-1], j == 0) - share(lengths[j] * edges[0], j == 0)
        var = float(np.sum(np.asarray(tb.amplitude)[:, j] ** 2) / 2)
        assert var == pytest.approx(sigmas[j] ** 2 * band, rel=0.02)
        assert band > 0.98  # the band holds nearly all of the variance
        cut = int(np.argmin(np.abs(edges - 1 / lengths[j])))  # and the split at the band edge nearest 1/L
        part = float(np.sum(np.asarray(tb.amplitude)[:cut, j] ** 2) / 2)
        want = sigmas[j] ** 2 * (share(lengths[j] * edges[cut], j == 0) - share(lengths[j] * edges[0], j == 0))
        assert part == pytest.approx(want, rel=0.03), j
        assert np.all(dryden_spectra(k, sigmas, lengths)[:, j] > 0)
    # sampled at one point for 4000 s the gusts have that variance about the mean wind, the along-wind
    # gust along the wind, the cross gust horizontal across it
    t = jnp.linspace(0.0, 4000.0, 200001)
    u = np.stack(wind_at(env, 0.0 * t, 0.0 * t, t), -1) - np.asarray(wind)
    d = np.array([0.6, 0.8, 0.0])
    along, across, up = u @ d, u @ np.array([-0.8, 0.6, 0.0]), u[:, 2]
    for series, j in ((along, 0), (across, 1), (up, 2)):
        assert np.std(series) == pytest.approx(sigmas[j], rel=0.1)
        assert abs(np.mean(series)) < 0.1 * sigmas[j]
    # frozen: the gust met at (x, y, t) is the one met U dt downwind at t + dt
    x, y, dt = jnp.asarray([1.0, -20.0]), jnp.asarray([2.0, 7.0]), 3.7
    a = np.stack(wind_at(env, x, y, 0.5), -1)
    b = np.stack(wind_at(env, x + 3.0 * dt, y + 4.0 * dt, 0.5 + dt), -1)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_no_turbulence_is_the_mean_wind_exactly():
    from zspuffin.environment import dryden_turbulence, wind_at

    env = E.make_environment(wind_e=(2.0, -1.0, 0.5))
    got = wind_at(env, jnp.asarray([0.0, 30.0]), jnp.asarray([1.0, 2.0]), 12.0)
    for j, w in enumerate((2.0, -1.0, 0.5)):
        assert np.all(np.asarray(got[j]) == w)
    assert dryden_turbulence(jax.random.PRNGKey(0), (0.0, 0.0, 1.0)).wavenumber.shape == (0,)  # no horizontal wind


def test_the_vehicle_feels_the_gust_at_its_cg_as_if_it_were_the_mean_wind():
    # in flight (10 m up, 20 m/s, rotors turning), the state derivative in a turbulent wind equals the
    # one in a steady wind of the gust-laden value at the CG at that instant: the gust is one uniform
    # air velocity over the vehicle, and enters every force that the mean wind does
    from zspuffin.core.types import Controls, complete_state, make_state
    from zspuffin.physics import state_derivative
    from zspuffin.vehicle.loader import load_vehicle
    from zspuffin.environment import dryden_turbulence, wind_at

    p = load_vehicle()
    n = p.rotors.diameter.shape[0]
    s = complete_state(p, make_state((40.0, -3.0, 10.0), (0.0, -0.1, 0.0), velocity_b=(20.0, 0.5, -1.0),
                                     rotor_speed=jnp.full(n, 600.0)))
    u = Controls(wing_angle_rad=jnp.asarray([0.05, -0.05, 0.1]), throttle=jnp.full(n, 0.5))
    wind = (4.0, -3.0, 0.0)
    turbulent = E.make_environment(wind_e=wind, turbulence=dryden_turbulence(jax.random.PRNGKey(1), wind, 10.0))
    t = 7.3
    local = [float(c) for c in wind_at(turbulent, jnp.asarray(40.0), jnp.asarray(-3.0), t)]
    assert np.linalg.norm(np.subtract(local, wind)) > 0.2  # a gust worth testing
    a = state_derivative(p, turbulent, s, u, t)
    b = state_derivative(p, E.make_environment(wind_e=local), s, u, t)
    c = state_derivative(p, E.make_environment(wind_e=wind), s, u, t)
    for x, y, z in zip(jax.tree.leaves(a), jax.tree.leaves(b), jax.tree.leaves(c)):
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-10)
    assert not np.allclose(a.velocity_b, c.velocity_b, atol=1e-3)  # and it is not the mean wind's
