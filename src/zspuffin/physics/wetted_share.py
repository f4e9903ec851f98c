"""Wetted-share laws: the share of a box, a sphere or an ellipsoid cap under a flat surface,
and its derivative with respect to the surface height (for the entry rates)."""

from __future__ import annotations

import jax.numpy as jnp


def wetted_fraction(z_center, eta, vertical_extent):
    """Share of an element under water: linear in (eta - z) over its vertical extent, in [0, 1]."""
    return jnp.clip((eta - z_center) / vertical_extent + 0.5, 0.0, 1.0)


def ball_cap(s):
    """Unit ball cut by a plane at signed distance s above its centre (wet below the plane).

    Returns (volume fraction h^2 (3 - h) / 4, depth of the wet part's centroid below the
    centre 3 (2 - h)^2 / (4 (3 - h)), d(fraction)/ds = 3 h (2 - h) / 4) with
    h = clip(1 + s, 0, 2) the wet cap's height.
    """
    h = jnp.clip(1.0 + s, 0.0, 2.0)
    return h * h * (3.0 - h) / 4.0, 3.0 * (2.0 - h) ** 2 / (4.0 * (3.0 - h)), 0.75 * h * (2.0 - h)


def sphere_wetted_fraction(z_center, eta, radius):
    """Exact share of a sphere (e.g. a rotor hub's swept region) under a flat surface."""
    return ball_cap((eta - z_center) / radius)[0]


def box_wetted_fraction(z_center, eta, widths, with_density=False):
    """Exact share of a box under a flat surface: the CDF of a sum of three uniforms.

    A box cell whose edges project onto the vertical with lengths ``widths`` (..., 3)
    (w_i = s_i |e_z . a_i|) has the fraction P(X_1 + X_2 + X_3 <= eta - z_center) of its
    volume below the surface, X_i uniform on [-w_i/2, w_i/2]. Written piecewise (widths
    sorted, a >= b >= c) so that it stays well conditioned when edges are level (b, c -> 0);
    boxes tiling a body then give its exact submerged volume at any attitude.
    With ``with_density`` also returns d(share)/d(eta), the PDF of that sum (1/m).
    """
    return box_wetted_fraction3(z_center, eta, widths[..., 0], widths[..., 1], widths[..., 2], with_density)


def box_wetted_fraction3(z_center, eta, w0, w1, w2, with_density=False):
    """``box_wetted_fraction`` with the three projected edge lengths as separate arrays."""
    a = jnp.maximum(jnp.maximum(w0, w1), w2)
    c = jnp.minimum(jnp.minimum(w0, w1), w2)
    b = w0 + w1 + w2 - a - c
    tiny = 1e-6 * a  # the largest projected edge is >= size/sqrt(3) > 0
    b = jnp.maximum(b, tiny)
    c = jnp.maximum(c, tiny)
    x = jnp.clip(eta - z_center + 0.5 * (a + b + c), 0.0, a + b + c)

    def K(y):  # integral of the CDF of U(0, b) + U(0, c)
        y = jnp.clip(y, 0.0, None)
        k_c = y**3 / (6 * b * c)
        k_mid = c * c / (6 * b) + (y * y - c * y) / (2 * b)
        k_b = c * c / (6 * b) + 0.5 * (b - c)
        r = jnp.clip(b + c - y, 0.0, None)
        k_top = k_b + (y - b) - (c**3 - r**3) / (6 * b * c)
        k_end = 0.5 * (b + c) + (y - b - c)
        return jnp.where(y <= c, k_c, jnp.where(y <= b, k_mid, jnp.where(y <= b + c, k_top, k_end)))

    frac = jnp.clip((K(x) - K(x - a)) / a, 0.0, 1.0)
    if not with_density:
        return frac

    def G(y):  # CDF of U(0, b) + U(0, c)
        y = jnp.clip(y, 0.0, b + c)
        r = b + c - y
        return jnp.where(y <= c, y * y / (2 * b * c), jnp.where(y <= b, (y - 0.5 * c) / b, 1.0 - r * r / (2 * b * c)))

    return frac, (G(x) - G(x - a)) / a


def box_wetted_fraction_fast(z_center, eta, w0, w1, w2):
    """(share, d(share)/d(eta)) as ``box_wetted_fraction3(..., with_density=True)``, equal to
    it to round-off and about a third of its operations in vectorized code.

    The sum of the three uniforms is symmetric about its mean, so the share at depth x is one
    minus the share at s - x (s = a + b + c) and the density is the same at both: only the
    lower half, x' = min(x, s - x) <= s / 2, is evaluated. There x' - a <= c / 2, so K(x' - a)
    and G(x' - a) need only their first piece, and the two upper pieces of K merge into
    K(y) = y - (b + c) / 2 + K_c(b + c - y) (G's reflection). Three divisions.
    """
    a = jnp.maximum(jnp.maximum(w0, w1), w2)
    c = jnp.minimum(jnp.minimum(w0, w1), w2)
    b = w0 + w1 + w2 - a - c
    tiny = 1e-6 * a
    b = jnp.maximum(b, tiny)
    c = jnp.maximum(c, tiny)
    bc = b + c
    half = 0.5 * (a + bc)
    d = eta - z_center  # the surface above the centre: x = d + s/2, s - x = s/2 - d
    lower = d <= 0.0
    # x' (the lower half; 0 once dry or fully wet): a select, not half - |d|, and no upper clip
    # (y <= half already), so that the derivative is right at d = 0 too (JAX splits the
    # derivative of a min, max or clip between the arguments where they tie)
    y = jnp.maximum(jnp.where(lower, half + d, half - d), 0.0)
    ibc = 1.0 / (b * c)
    ib = c * ibc
    ibc6 = ibc / 6.0
    y2 = y * y
    r = jnp.maximum(bc - y, 0.0)
    r2 = r * r
    y0 = jnp.maximum(y - a, 0.0)
    y02 = y0 * y0
    low, mid = y <= c, y <= b
    # K(x') - K(x' - a) (integral of the CDF of U(0, b) + U(0, c))
    k1 = jnp.where(low, y2 * y * ibc6,
                   jnp.where(mid, c * c * (ib / 6.0) + (y2 - c * y) * (0.5 * ib), y - 0.5 * bc + r2 * r * ibc6))
    k = k1 - y02 * y0 * ibc6
    # G(x') - G(x' - a) (CDF of U(0, b) + U(0, c))
    g = jnp.where(low, 0.5 * y2 * ibc, jnp.where(mid, (y - 0.5 * c) * ib, 1.0 - 0.5 * r2 * ibc)) - 0.5 * y02 * ibc
    # two results, not one stacked (2, ...) array sliced: XLA:CPU ran the loop over the stacked
    # array as scalar code, a branch per row (a fifth of the single vehicle's step)
    return jnp.clip(jnp.where(lower, k, a - k) / a, 0.0, 1.0), g / a
