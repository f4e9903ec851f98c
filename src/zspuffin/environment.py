"""Media (air, water), the free surface and its waves, wind, its turbulence and current.

The surface elevation is a sum of linear (Airy) components; flat water has none. Every force
element asks :func:`wetted_fraction` for its share under water: a linear ramp over the
element's vertical extent, continuous across the surface (exact for level box layers).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .core.types import Environment, Turbulence, WaveField

# Fresh water and air at 20 C, 1 atm (ITTC 2011 fresh-water table; ISA-like air).
RHO_WATER_FRESH = 998.2  # kg/m^3
RHO_WATER_SEA = 1025.0  # kg/m^3
RHO_AIR = 1.204  # kg/m^3
MU_WATER = 1.002e-3  # Pa s
MU_AIR = 1.81e-5  # Pa s
GRAVITY = 9.80665  # m/s^2


def no_waves(depth=10.0, dtype=jnp.float64) -> WaveField:
    z = jnp.zeros((0,), dtype)
    return WaveField(amplitude=z, wavenumber=z, omega=z, cos_dir=z, sin_dir=z, phase=z, depth=jnp.asarray(depth, dtype))


def wavenumber_from_omega(omega, depth, g=GRAVITY, iters=50):
    """Solve the dispersion relation w^2 = g k tanh(k h) for k (Newton, NumPy, offline)."""
    omega = np.asarray(omega, float)
    k = omega**2 / g  # deep-water guess
    for _ in range(iters):
        th = np.tanh(k * depth)
        f = g * k * th - omega**2
        df = g * th + g * k * depth * (1 - th**2)
        k = k - f / df
    return k


def regular_wave(height, period, direction_rad=0.0, depth=10.0, phase=0.0, g=GRAVITY) -> WaveField:
    """One Airy component of crest-to-trough height H and period T travelling along direction."""
    omega = 2 * np.pi / period
    k = wavenumber_from_omega(omega, depth, g)
    a = jnp.asarray([height / 2.0])
    return WaveField(
        amplitude=a, wavenumber=jnp.asarray([k]).reshape(1), omega=jnp.asarray([omega]),
        cos_dir=jnp.asarray([np.cos(direction_rad)]), sin_dir=jnp.asarray([np.sin(direction_rad)]),
        phase=jnp.asarray([phase], float), depth=jnp.asarray(depth, float),
    )


def jonswap_spectrum(omega, hs, tp, gamma=3.3, sigma_a=0.07, sigma_b=0.09):
    """JONSWAP spectral density S(w) (m^2 s/rad), scaled so that 4 sqrt(m0) = Hs."""
    omega = np.asarray(omega, float)
    wp = 2 * np.pi / tp
    sigma = np.where(omega <= wp, sigma_a, sigma_b)
    r = np.exp(-((omega - wp) ** 2) / (2 * sigma**2 * wp**2))
    shape = omega**-5.0 * np.exp(-1.25 * (wp / omega) ** 4) * gamma**r
    # normalise on a fine grid so the significant height is exact whatever the components
    w_fine = np.linspace(0.2 * wp, 6 * wp, 20000)
    sig_f = np.where(w_fine <= wp, sigma_a, sigma_b)
    s_f = w_fine**-5.0 * np.exp(-1.25 * (wp / w_fine) ** 4) * gamma ** np.exp(-((w_fine - wp) ** 2) / (2 * sig_f**2 * wp**2))
    m0 = np.trapezoid(s_f, w_fine)
    return shape * (hs / 4.0) ** 2 / m0


def jonswap_sea(key, hs, tp, direction_rad=0.0, n_components=32, depth=10.0, gamma=3.3,
                w_min_factor=0.5, w_max_factor=3.0, g=GRAVITY) -> WaveField:
    """Irregular long-crested sea from a JONSWAP spectrum; phases and frequency jitter from key.

    Components sit at random frequencies inside equal bands of [w_min, w_max] * w_p (so that
    the record does not repeat) with a_i = sqrt(2 S(w_i) dw).
    """
    wp = 2 * np.pi / tp
    edges = np.linspace(w_min_factor * wp, w_max_factor * wp, n_components + 1)
    dw = np.diff(edges)
    k1, k2 = jax.random.split(key)
    jitter = np.asarray(jax.random.uniform(k1, (n_components,), minval=0.0, maxval=1.0))
    omega = edges[:-1] + jitter * dw
    phase = np.asarray(jax.random.uniform(k2, (n_components,), minval=0.0, maxval=2 * np.pi))
    amp = np.sqrt(2 * jonswap_spectrum(omega, hs, tp, gamma) * dw)
    k = wavenumber_from_omega(omega, depth, g)
    n = n_components
    return WaveField(
        amplitude=jnp.asarray(amp), wavenumber=jnp.asarray(k), omega=jnp.asarray(omega),
        cos_dir=jnp.full(n, np.cos(direction_rad)), sin_dir=jnp.full(n, np.sin(direction_rad)),
        phase=jnp.asarray(phase), depth=jnp.asarray(depth, float),
    )


def no_turbulence(dtype=jnp.float64) -> Turbulence:
    z = jnp.zeros((0,), dtype)
    z3 = jnp.zeros((0, 3), dtype)
    one, zero = jnp.ones((), dtype), jnp.zeros((), dtype)
    return Turbulence(wavenumber=z, amplitude=z3, phase=z3, cos_dir=one, sin_dir=zero, speed=zero)


FT = 0.3048  # m
DRYDEN_MIN_ALTITUDE_M = 10 * FT  # the low-altitude model's lowest height
DRYDEN_MAX_ALTITUDE_M = 1000 * FT  # and its highest


def dryden_scales(wind_20ft, altitude):
    """Standard deviations (sigma_u, sigma_v, sigma_w, m/s) and scale lengths (L_u, L_v, L_w, m)
    of MIL-F-8785C's low-altitude Dryden model (below 1000 ft): sigma_w = 0.1 W20,
    sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, L_w = h, L_u = L_v = h / (0.177 +
    0.000823 h)^1.2, with h in feet (at least 10 ft) and W20 the mean wind 20 ft above ground."""
    h = max(float(altitude), DRYDEN_MIN_ALTITUDE_M) / FT
    c = 0.177 + 0.000823 * h
    s_w = 0.1 * float(wind_20ft)
    s_u = s_w / c**0.4
    L_u = h / c**1.2 * FT
    return (s_u, s_u, s_w), (L_u, L_u, h * FT)


def dryden_spectra(wavenumber, sigmas, lengths):
    """One-sided Dryden spectra Phi (m^2/s^2 per rad/m) of the along-wind (u), cross-wind (v)
    and vertical (w) gusts at spatial frequencies ``wavenumber`` (rad/m), (..., 3):
    Phi_u = s^2 (2 L / pi) / (1 + (L k)^2), Phi_v,w = s^2 (L / pi) (1 + 3 (L k)^2) / (1 + (L k)^2)^2.
    Each integrates to s^2 over k in [0, inf)."""
    k = np.asarray(wavenumber, float)[..., None]
    s2, L = np.asarray(sigmas, float) ** 2, np.asarray(lengths, float)
    x2 = (L * k) ** 2
    long = s2 * 2 * L / np.pi / (1 + x2)
    lat = s2 * L / np.pi * (1 + 3 * x2) / (1 + x2) ** 2
    return np.concatenate([long[..., :1], lat[..., 1:]], axis=-1)


def dryden_turbulence(key, wind_e, altitude=10.0, n_components=64, k_min_factor=0.01, k_max=10.0,
                      dtype=jnp.float64) -> Turbulence:
    """Frozen Dryden turbulence in the mean wind ``wind_e`` (its speed taken as W20; the scale
    lengths and intensities of ``dryden_scales`` at ``altitude``, one height for the whole field).
    Wavenumbers log-spaced from ``k_min_factor / L_u`` to ``k_max`` rad/m (0.6 m waves: the
    vehicle's size; the spectra's tails beyond lose under 1 % of the variance), a_i = sqrt(2
    Phi(k_i) dk_i), phases from ``key``. No mean wind: no turbulence."""
    wind = np.asarray(wind_e, float)
    speed = float(np.linalg.norm(wind[:2]))
    if speed == 0.0:
        return no_turbulence(dtype)
    sigmas, lengths = dryden_scales(speed, altitude)
    edges = np.geomspace(k_min_factor / lengths[0], k_max, n_components + 1)
    k = np.sqrt(edges[:-1] * edges[1:])
    amp = np.sqrt(2 * dryden_spectra(k, sigmas, lengths) * np.diff(edges)[:, None])
    phase = np.asarray(jax.random.uniform(key, (n_components, 3), minval=0.0, maxval=2 * np.pi))
    f = lambda x: jnp.asarray(x, dtype)
    return Turbulence(wavenumber=f(k), amplitude=f(amp), phase=f(phase), cos_dir=f(wind[0] / speed),
                      sin_dir=f(wind[1] / speed), speed=f(speed))


def make_environment(*, waves: WaveField | None = None, rho_water=RHO_WATER_FRESH, rho_air=RHO_AIR,
                     wind_e=(0.0, 0.0, 0.0), current_e=(0.0, 0.0, 0.0), turbulence: Turbulence | None = None,
                     gravity=GRAVITY, bounds_xy=1.0e4, bounds_z=(-500.0, 5000.0)) -> Environment:
    """Media, surface, wind (mean and turbulence) and current; the water depth belongs to the wave field."""
    f = lambda x: jnp.asarray(x, jnp.float64)
    return Environment(
        gravity=f(gravity), rho_air=f(rho_air), rho_water=f(rho_water), mu_air=f(MU_AIR), mu_water=f(MU_WATER),
        wind_e=f(wind_e), current_e=f(current_e),
        waves=waves if waves is not None else no_waves(),
        turbulence=turbulence if turbulence is not None else no_turbulence(),
        bounds_xy=f(bounds_xy), bounds_z=f(bounds_z),
    )


# --------------------------------------------------------------------------- fields (JAX)
def _wave_arg(w: WaveField, x, y, t):
    """Phase of each component at points (...,): shape (..., K)."""
    return w.wavenumber * (x[..., None] * w.cos_dir + y[..., None] * w.sin_dir) - w.omega * t + w.phase


def wind_at(env: Environment, x, y, t):
    """Air velocity (3-tuple of inertial components, each of x's shape) at horizontal positions
    (x, y) and time t: the mean wind plus the frozen gusts passing there (no turbulence: the mean)."""
    tb = env.turbulence
    if tb.wavenumber.shape[0] == 0:  # static: no gusts, the mean wind everywhere
        shape = jnp.broadcast_shapes(jnp.shape(x), jnp.shape(y))
        return tuple(jnp.broadcast_to(env.wind_e[j], shape) for j in range(3))
    s = x * tb.cos_dir + y * tb.sin_dir - tb.speed * t
    c = tb.amplitude * jnp.cos(tb.wavenumber[:, None] * s[..., None, None] + tb.phase)  # (..., K, 3)
    g = jnp.sum(c, axis=-2)
    u, v, w = g[..., 0], g[..., 1], g[..., 2]
    return (env.wind_e[0] + u * tb.cos_dir - v * tb.sin_dir, env.wind_e[1] + u * tb.sin_dir + v * tb.cos_dir,
            env.wind_e[2] + w)


def surface_elevation(env: Environment, x, y, t):
    """eta(x, y, t) in m (z up, 0 = mean level)."""
    w = env.waves
    return jnp.sum(w.amplitude * jnp.cos(_wave_arg(w, x, y, t)), axis=-1)


def orbital_velocity(env: Environment, p_e, t):
    """Linear wave particle velocity (m/s, inertial) at points p_e (..., 3).

    Finite-depth Airy kinematics with Wheeler stretching: z is mapped from [-h, eta] onto
    [-h, 0] before the depth decay, so the velocity stays bounded up to the crest. Above the
    surface the value at the surface is returned (the caller weights it by the wetted fraction).
    """
    w = env.waves
    x, y, z = p_e[..., 0], p_e[..., 1], p_e[..., 2]
    arg = _wave_arg(w, x, y, t)
    eta = jnp.sum(w.amplitude * jnp.cos(arg), axis=-1)
    h = w.depth
    zs = jnp.clip(h * (z - eta) / (h + eta), -h, 0.0)[..., None]
    k = w.wavenumber
    # cosh(k(z+h))/sinh(kh) and sinh(k(z+h))/sinh(kh), written with decaying exponentials
    e2 = jnp.exp(-2 * k * h)
    ch = (jnp.exp(k * zs) + jnp.exp(-k * (zs + 2 * h))) / (1 - e2)
    sh = (jnp.exp(k * zs) - jnp.exp(-k * (zs + 2 * h))) / (1 - e2)
    aw = w.amplitude * w.omega
    u_h = jnp.sum(aw * ch * jnp.cos(arg) * w.cos_dir, -1)
    v_h = jnp.sum(aw * ch * jnp.cos(arg) * w.sin_dir, -1)
    w_v = jnp.sum(aw * sh * jnp.sin(arg), -1)
    return jnp.stack([u_h, v_h, w_v], -1)


def surface_elevation_rate(env: Environment, x, y, t):
    """d(eta)/dt at fixed (x, y), in m/s."""
    w = env.waves
    return jnp.sum(w.amplitude * w.omega * jnp.sin(_wave_arg(w, x, y, t)), axis=-1)


def blend_density(env: Environment, frac):
    return env.rho_air + frac * (env.rho_water - env.rho_air)
