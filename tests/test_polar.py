"""The shipped NACA 0015 polar and its JAX interpolation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.components.polar import load_polar, polar_coefficients

POL = load_polar("naca0015")
RES = 10 ** np.asarray(POL.log10_re)


def test_grid_nodes_are_reproduced_exactly():
    alphas = np.radians(np.arange(-180.0, 181.0, 1.0))
    for k, re in enumerate(RES):
        cl, cd, cm = polar_coefficients(POL, jnp.asarray(alphas[:-1]), jnp.full(360, re))
        np.testing.assert_allclose(cl, POL.cl[k, :-1], atol=1e-12)
        np.testing.assert_allclose(cd, POL.cd[k, :-1], atol=1e-12)
        np.testing.assert_allclose(cm, POL.cm[k, :-1], atol=1e-12)


def test_interpolation_is_linear_between_nodes_and_wraps_around():
    a0, a1 = np.radians(4.0), np.radians(5.0)
    re = RES[3]
    mid = polar_coefficients(POL, jnp.asarray(0.5 * (a0 + a1)), re)[0]
    ends = [polar_coefficients(POL, jnp.asarray(a), re)[0] for a in (a0, a1)]
    assert float(mid) == pytest.approx(0.5 * float(ends[0] + ends[1]), abs=1e-12)
    # log-linear in Re between grid values
    lr = 0.5 * (np.log10(RES[2]) + np.log10(RES[3]))
    m = polar_coefficients(POL, jnp.asarray(a1), 10**lr)[0]
    e2 = [polar_coefficients(POL, jnp.asarray(a1), r)[0] for r in RES[2:4]]
    assert float(m) == pytest.approx(0.5 * float(e2[0] + e2[1]), abs=1e-12)
    np.testing.assert_allclose(polar_coefficients(POL, jnp.asarray(a1 + 2 * np.pi), re)[0], ends[1], atol=1e-12)


def test_symmetric_section_gives_odd_lift_and_moment_and_even_drag():
    a = np.radians(np.arange(0.0, 181.0, 1.0))
    for re in RES:
        cp = polar_coefficients(POL, jnp.asarray(a), re)
        cm_ = polar_coefficients(POL, jnp.asarray(-a), re)
        np.testing.assert_allclose(cp[0], -cm_[0], atol=2e-3)
        np.testing.assert_allclose(cp[1], cm_[1], atol=2e-3)
        np.testing.assert_allclose(cp[2], -cm_[2], atol=2e-3)


def test_polar_is_physical_over_360_degrees():
    a = jnp.radians(jnp.arange(-180.0, 180.0, 0.5))
    for re in RES:
        cl, cd, cm = polar_coefficients(POL, a, re)
        assert float(jnp.min(cd)) >= 0.0049
        assert float(jnp.min(cd[jnp.abs(a) > np.radians(170)])) >= 0.0199  # the reversed-flow floor
        cd90 = float(polar_coefficients(POL, jnp.asarray(np.pi / 2), re)[1])
        assert 1.5 < cd90 < 2.3  # a flat plate broadside: about 2 in 2D


@pytest.mark.parametrize("re", [3e4, 1e5, 2e5])
def test_lift_rises_monotonically_through_zero_with_a_thin_airfoil_like_slope(re):
    a = jnp.radians(jnp.linspace(-6.0, 6.0, 25))
    cl = polar_coefficients(POL, a, re)[0]
    assert bool(jnp.all(jnp.diff(cl) > 0))  # forced transition keeps Re = 3e4 monotonic
    slope = float((cl[-1] - cl[0]) / (a[-1] - a[0]))
    assert 4.5 < slope < 8.5  # per rad; thin-airfoil theory gives 2 pi


def test_lookup_jits_and_vmaps():
    f = jax.jit(jax.vmap(lambda a, r: polar_coefficients(POL, a, r)[0]))
    out = f(jnp.linspace(-3, 3, 7), jnp.full(7, 5e4))
    assert out.shape == (7,) and bool(jnp.all(jnp.isfinite(out)))
