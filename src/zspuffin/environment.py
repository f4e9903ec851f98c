"""Media (air, water), the free surface and its waves, wind and current.

The surface elevation is a sum of linear (Airy) components; flat water has none. Every force
element asks :func:`wetted_fraction` for its share under water: a linear ramp over the
element's vertical extent, continuous across the surface (exact for level box layers).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .core.types import Environment, WaveField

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


def make_environment(*, waves: WaveField | None = None, rho_water=RHO_WATER_FRESH, rho_air=RHO_AIR,
                     wind_e=(0.0, 0.0, 0.0), current_e=(0.0, 0.0, 0.0),
                     gravity=GRAVITY, bounds_xy=1.0e4, bounds_z=(-500.0, 5000.0)) -> Environment:
    """Media, surface, wind and current; the water depth belongs to the wave field."""
    f = lambda x: jnp.asarray(x, jnp.float64)
    return Environment(
        gravity=f(gravity), rho_air=f(rho_air), rho_water=f(rho_water), mu_air=f(MU_AIR), mu_water=f(MU_WATER),
        wind_e=f(wind_e), current_e=f(current_e),
        waves=waves if waves is not None else no_waves(), bounds_xy=f(bounds_xy), bounds_z=f(bounds_z),
    )


# --------------------------------------------------------------------------- fields (JAX)
def _wave_arg(w: WaveField, x, y, t):
    """Phase of each component at points (...,): shape (..., K)."""
    return w.wavenumber * (x[..., None] * w.cos_dir + y[..., None] * w.sin_dir) - w.omega * t + w.phase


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
