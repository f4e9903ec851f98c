"""The physics' numerical kernels against independent answers.

Each kernel is written in vector arithmetic for speed (no C library calls, no pivoting search);
here each is checked against NumPy's own routine on random or edge-case inputs:

* ``core.linalg.solve_mass_blocks`` (the 9x9 body-and-hinges mass matrix by block elimination)
  and ``solve_spd_ldl`` (6x6 LDL^T) against ``numpy.linalg.solve``;
* ``components.wing.atan2`` against ``numpy.arctan2`` (every octant, signed zeros, 16 decades);
* ``components.polar.polar_coefficients`` (bilinear in angle of attack and log10 Re, wrapped
  angles) against ``numpy.interp`` along each axis;
* ``components.polar.log10`` against ``numpy.log10`` (60 decades);
* ``physics.vehicle.geometry_of`` (strips and rotors turning with their wings) against a
  Rodrigues rotation (``core.frames.rotate_about_axis``, itself checked in test_frames.py) of the
  vehicle file's zero-angle vectors about each strip's and rotor's hinge.
"""

import jax
import jax.numpy as jnp
import numpy as np

from zspuffin.components.polar import log10, polar_coefficients
from zspuffin.components.wing import atan2
from zspuffin.core.frames import rotate_about_axis
from zspuffin.core.linalg import solve_mass_blocks, solve_spd_ldl
from zspuffin.physics.vehicle import geometry_of
from zspuffin.vehicle.loader import load_vehicle

FULL = load_vehicle()


def test_solve_mass_blocks_and_ldl_match_linalg_solve():
    rng = np.random.default_rng(3)
    solved = 0
    for _ in range(20):
        a = rng.normal(size=(9, 9))
        m = a @ a.T + 9 * np.eye(9)
        m[6:, 6:] = np.diag(np.diag(m[6:, 6:]))  # the hinge block is diagonal
        if np.min(np.linalg.eigvalsh(m)) <= 0:
            continue
        b = rng.normal(size=9)
        x = solve_mass_blocks(jnp.asarray(m[:6, :6]), jnp.asarray(m[:6, 6:]), jnp.asarray(np.diag(m)[6:]),
                              jnp.asarray(b[:6]), jnp.asarray(b[6:]))
        np.testing.assert_allclose(x, np.linalg.solve(m, b), rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(solve_spd_ldl(jnp.asarray(m[:6, :6]), jnp.asarray(b[:6])),
                                   np.linalg.solve(m[:6, :6], b[:6]), rtol=1e-11, atol=1e-13)
        solved += 1
    assert solved >= 10  # (not every random matrix skipped)


def test_solves_take_a_batch_on_trailing_axes():
    """Entries with a batch of rows (the engine's layout): each column solved on its own."""
    rng = np.random.default_rng(7)
    n = 5
    a = rng.normal(size=(n, 6, 6))
    m = a @ np.swapaxes(a, 1, 2) + 6 * np.eye(6)
    b = rng.normal(size=(n, 6))
    x = solve_spd_ldl(jnp.asarray(np.moveaxis(m, 0, -1)), jnp.asarray(b.T))
    np.testing.assert_allclose(np.asarray(x).T, np.linalg.solve(m, b[..., None])[..., 0], rtol=1e-11, atol=1e-13)


def test_atan2_matches_arctan2():
    rng = np.random.default_rng(4)
    y = np.concatenate([rng.normal(size=20000) * 10.0 ** rng.integers(-8, 8, 20000), [0.0, -0.0, 1.0, -1.0, 0.0, -0.0]])
    x = np.concatenate([rng.normal(size=20000) * 10.0 ** rng.integers(-8, 8, 20000), [1.0, -1.0, 0.0, 0.0, -1.0, 1.0]])
    got = np.asarray(jax.jit(atan2)(jnp.asarray(y), jnp.asarray(x)))
    ref = np.arctan2(y, x)
    np.testing.assert_allclose(got, ref, rtol=5e-16, atol=5e-16)
    np.testing.assert_array_equal(np.signbit(got[-6:]), np.signbit(ref[-6:]))  # atan2(-0, 1) = -0, atan2(-0, -1) = -pi


def test_polar_lookup_matches_interp():
    """Bilinear (alpha, log10 Re) lookup against numpy.interp along alpha on each Reynolds-number
    row, then along log10 Re; angles of attack anywhere (wrapped to the table's period)."""
    pol = FULL.wing_aero.polar
    m = pol.log10_re.shape[0]
    n = pol.table[0].shape[0] // m
    start, step = float(pol.alpha_start), float(pol.alpha_step)
    grid = start + step * np.arange(n)
    log_re = np.asarray(pol.log10_re)
    rng = np.random.default_rng(5)
    alpha = np.concatenate([rng.uniform(-7.0, 7.0, 300), [-np.pi, np.pi, 0.0]])
    re = 10.0 ** rng.uniform(3.5, 6.5, alpha.shape[0])  # (outside the table's range too: held at its ends)
    got = polar_coefficients(pol, jnp.asarray(alpha), jnp.asarray(re))
    wrapped = np.mod(alpha - start, 2 * np.pi) + start
    lr = np.clip(np.log10(re), log_re[0], log_re[-1])
    for c in range(3):
        table = np.asarray(pol.table[c])
        rows = np.stack([np.interp(wrapped, grid, table[j * n:(j + 1) * n]) for j in range(m)], -1)  # (A, m)
        ref = np.array([np.interp(lr[i], log_re, rows[i]) for i in range(alpha.shape[0])])
        np.testing.assert_allclose(got[c], ref, rtol=1e-12, atol=1e-13)
    assert np.ptp(np.asarray(got[0])) > 0.5  # (the lift coefficient varies over these angles)


def test_log10_matches_numpy_log10():
    x = np.concatenate([10.0 ** np.random.default_rng(6).uniform(-30, 30, 20000), [1.0, 0.5, 2.0, 10.0, np.sqrt(0.5)]])
    np.testing.assert_allclose(np.asarray(jax.jit(log10)(jnp.asarray(x))), np.log10(x), rtol=1e-15, atol=1e-15)


def test_wing_geometry_matches_rotations_per_strip_and_rotor():
    """Each strip's mid-chord, chord and normal and each rotor's hub and thrust axis turn about
    their wing's hinge by that wing's angle (the fixed part by none); a point's velocity per unit
    wing rate is the hinge axis x its lever."""
    angle = jnp.array([0.4, -0.7, 1.1])
    g = geometry_of(FULL, angle)
    rows = lambda t: np.stack([np.asarray(a) for a in t], -1)  # 3 rows (S,) -> (S, 3)
    for w, turned in ((FULL.wings, {"center": "center0_b", "chord_dir": "chord_axis0_b", "normal": "normal_axis0_b"}),
                      (FULL.rotors, {"hub": "hub0_b", "rotor_axis": "axis0_b"})):
        part = np.asarray(w.part)
        assert len(set(part.tolist()) & {0, 1, 2}) >= 2  # on more than one wing (a wrong pick would show)
        by_part = jnp.asarray(np.where(part < 3, np.asarray(angle)[np.minimum(part, 2)], 0.0))
        for name, zero in turned.items():
            v0 = getattr(w, zero)
            if name in ("center", "hub"):  # a point: turned about the hinge point
                want = w.hinge_b + rotate_about_axis(v0 - w.hinge_b, w.hinge_axis_b, by_part)
            else:  # a direction
                want = rotate_about_axis(v0, w.hinge_axis_b, by_part)
            np.testing.assert_allclose(rows(getattr(g, name)), want, rtol=0, atol=1e-15, err_msg=name)
            assert np.abs(np.asarray(want - v0))[part < 3].max() > 1e-2  # (they did turn)
        point = rows(g.center if w is FULL.wings else g.hub)
        arm = rows(g.arm if w is FULL.wings else g.rotor_arm)
        want_arm = np.cross(np.asarray(w.hinge_axis_b), point - np.asarray(w.hinge_b)) * (part < 3)[:, None]
        np.testing.assert_allclose(arm, want_arm, rtol=0, atol=1e-15)
