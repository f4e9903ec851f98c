"""Hydrostatics from volume elements against hand formulas and exact polyhedron slicing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial import ConvexHull, HalfspaceIntersection

from helpers import P, body_dict, box_item, load, make_state
from zspuffin.physics.vehicle import immersion_of
from zspuffin.environment import make_environment, regular_wave, surface_elevation
from zspuffin.physics.wetted_share import sphere_wetted_fraction, wetted_fraction
from zspuffin.core.frames import R_from_quat

L, B, H = 0.4, 0.2, 0.1  # box hull, m
RHO = 998.2
G = 9.80665


def box_vehicle(mass, z_item, cell=(0.02, 0.01, 0.01), cell_model="box-exact"):
    hull = {"box": {"shape": "box", "center": P([0.0, 0.0, 0.0], "m"), "size": P([L, B, H], "m")}}
    d = body_dict(hull, cell, {"ballast": box_item(mass, [0.0, 0.0, z_item], [0.3, 0.15, 0.02])})
    d["hull"]["cell_model"] = cell_model
    return load(d)


def _immersion(p, state, env=None, t=0.0):
    env = env or make_environment()
    return immersion_of(p, env, state, t)


def equilibrium_z(p, euler=(0.0, 0.0, 0.0)):
    f = lambda z: RHO * float(_immersion(p, make_state([0, 0, z], euler)).volume) - float(p.mass)
    return brentq(f, -0.2, 0.2, xtol=1e-13)


def test_floating_box_draft_matches_archimedes():
    mass, z_item = 3.0, -0.02
    p = box_vehicle(mass, z_item)
    z = equilibrium_z(p)
    keel = z - z_item - H / 2  # the box centre sits at -z_item from the CG
    draft = -keel
    assert draft == pytest.approx(mass / (RHO * L * B), rel=1e-9)


@pytest.mark.parametrize("heel_deg", [1.0, 3.0])
def test_floating_box_metacentric_restoring_moment(heel_deg):
    mass, z_item = 3.0, -0.02
    p = box_vehicle(mass, z_item)
    z0 = equilibrium_z(p)
    T = mass / (RHO * L * B)
    KG = H / 2 + z_item  # the box centre is at -z_item from the CG, the keel H/2 below it
    KB, BM = T / 2, B**2 / (12 * T)
    GM = KB + BM - KG
    phi = np.radians(heel_deg)
    # heel at constant displacement (a wall-sided box keeps its volume when heeled about the waterline centre)
    z = brentq(lambda zz: RHO * float(_immersion(p, make_state([0, 0, zz], (phi, 0, 0))).volume) - mass, z0 - 0.02, z0 + 0.02, xtol=1e-13)
    im = _immersion(p, make_state([0, 0, z], (phi, 0, 0)))
    R = np.asarray(R_from_quat(make_state([0, 0, z], (phi, 0, 0)).quat_be))
    moment_b = RHO * G * np.cross(np.asarray(jnp.stack(im.volume_moment)), R[2])
    # wall-sided formula: GZ = sin(phi) (GM + BM tan^2(phi) / 2)
    expected = -mass * G * np.sin(phi) * (GM + 0.5 * BM * np.tan(phi) ** 2)
    assert moment_b[0] == pytest.approx(expected, rel=1e-3)
    assert abs(moment_b[1]) < 1e-9 and abs(moment_b[2]) < 1e-9


def exact_box_slice(center_e, R, size):
    """Volume and centroid (body axes, about the box centre) of the box part below z_e = 0."""
    half = np.asarray(size) / 2
    A = np.vstack([np.eye(3), -np.eye(3)])
    b = -np.concatenate([half, half])
    # water: z_e = cz + R[2] . r <= 0
    A = np.vstack([A, R[2]])
    b = np.append(b, center_e[2])
    halfspaces = np.hstack([A, b[:, None]])
    # interior point: the deepest corner pulled towards the centre
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    deep = corners[np.argmin(corners @ R[2])]
    interior = 0.5 * deep + 0.0 * half
    for s in np.linspace(0.99, 0.5, 50):
        trial = deep * s
        if center_e[2] + R[2] @ trial < -1e-6:
            interior = trial
            break
    hs = HalfspaceIntersection(halfspaces, interior)
    hull = ConvexHull(hs.intersections)
    pts = hs.intersections
    c0 = pts.mean(0)
    vol, mom = 0.0, np.zeros(3)
    for simplex in hull.simplices:
        tet = np.vstack([c0, pts[simplex]])
        v = abs(np.linalg.det(tet[1:] - tet[0])) / 6
        vol += v
        mom += v * tet.mean(0)
    return vol, mom / vol


@pytest.mark.parametrize("euler,depth", [((0.4, 0.6, 0.3), 0.0), ((-0.9, 0.2, 1.2), 0.02), ((0.3, -1.1, 0.0), -0.03)])
def test_tilted_box_is_sliced_like_the_exact_polyhedron(euler, depth):
    p = box_vehicle(3.0, 0.0, cell=(0.01, 0.01, 0.005))
    state = make_state([0, 0, depth], euler)
    R = np.asarray(R_from_quat(state.quat_be))
    vol_exact, cen_exact = exact_box_slice(np.asarray(state.position_e), R, (L, B, H))
    im = _immersion(p, state)
    vol = float(im.volume)
    cen = np.asarray(jnp.stack(im.volume_moment)) / vol
    # each cell's share is exact and the cells tile the box: the volume is exact
    assert vol == pytest.approx(vol_exact, rel=1e-9)
    # buoyancy acts at the cells' centres: the centroid is right to a fraction of a cell
    np.testing.assert_allclose(cen, cen_exact, atol=1.5e-3)


def test_slicing_converges_with_cell_size():
    euler, depth = (0.5, 0.7, 0.2), 0.01
    state = make_state([0, 0, depth], euler)
    R = np.asarray(R_from_quat(state.quat_be))
    vol_exact, cen_exact = exact_box_slice(np.asarray(state.position_e), R, (L, B, H))
    vol_err, cen_err = {"box-exact": [], "linear": []}, []
    for cell in [(0.08, 0.04, 0.04), (0.04, 0.02, 0.02), (0.02, 0.01, 0.01)]:
        for model in vol_err:
            im = _immersion(box_vehicle(3.0, 0.0, cell=cell, cell_model=model), state)
            vol_err[model].append(abs(float(im.volume) - vol_exact) / vol_exact)
            if model == "box-exact":
                cen_err.append(np.linalg.norm(np.asarray(jnp.stack(im.volume_moment)) / float(im.volume) - cen_exact))
    assert max(vol_err["box-exact"]) < 1e-9
    assert vol_err["linear"][2] < vol_err["linear"][0] and vol_err["linear"][2] < 0.01
    assert cen_err[2] < cen_err[1] < cen_err[0]


def test_wetted_fraction_is_continuous_and_bounded():
    z = np.linspace(-0.2, 0.2, 4001)
    f = np.asarray(wetted_fraction(z, 0.0, 0.1))
    assert f.min() == 0.0 and f.max() == 1.0
    assert np.max(np.abs(np.diff(f))) <= (z[1] - z[0]) / 0.1 + 1e-12
    assert f[np.argmin(np.abs(z))] == pytest.approx(0.5)


def test_a_box_follows_the_wave_surface():
    p = box_vehicle(3.0, 0.0)
    env = make_environment(waves=regular_wave(0.06, 1.5, 0.0, depth=10.0))
    for x in (0.0, 0.7, 1.3):
        for t in (0.0, 0.4):
            eta = float(surface_elevation(env, np.array(x), np.array(0.0), t))
            im = _immersion(p, make_state([x, 0, eta], (0, 0, 0)), env, t)
            # the surface is nearly flat over the box (wavelength 3.5 m): about half submerged
            assert float(im.volume) == pytest.approx(0.5 * L * B * H, rel=0.03)


@pytest.mark.parametrize("euler,depth", [((0.3, 0.5, 0.2), 0.01), ((1.0, -0.4, 0.0), -0.02), ((0.0, 1.3, 0.7), 0.05)])
def test_tilted_ellipsoid_slice_matches_numerical_integration(euler, depth):
    semi = np.array([0.26, 0.045, 0.025])
    hull = {"fus": {"shape": "ellipsoid", "center": P([0.0, 0.0, 0.0], "m"), "semi_axes": P(list(semi), "m")}}
    p = load(body_dict(hull, (0.05, 0.05, 0.05), {"m": box_item(1.0, [0.0, 0.0, 0.0], [0.3, 0.05, 0.03])}))
    state = make_state([0, 0, depth], euler)
    im = _immersion(p, state)
    # independent answer: midpoint quadrature on a fine grid of the ellipsoid
    n = 161
    g = [(np.arange(n) + 0.5) / n * 2 - 1 for _ in range(3)]
    u = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
    u = u[np.sum(u * u, -1) <= 1]
    x = u * semi
    R = np.asarray(R_from_quat(state.quat_be))
    wet = (depth + x @ R[2]) <= 0
    dv = np.prod(2 * semi / n)
    vol = wet.sum() * dv
    cen = x[wet].mean(0)
    assert float(im.volume) == pytest.approx(vol, rel=3e-3)
    np.testing.assert_allclose(np.asarray(jnp.stack(im.volume_moment)) / float(im.volume), cen, atol=3e-4)


def test_sphere_fraction_is_the_spherical_cap_volume():
    r = 0.03
    for d in (-0.03, -0.01, 0.0, 0.02, 0.03):
        h = r + d  # cap height under a surface d above the centre
        cap = np.pi * h * h * (3 * r - h) / 3
        assert float(sphere_wetted_fraction(0.0, d, r)) == pytest.approx(cap / (4 / 3 * np.pi * r**3), abs=1e-15)
    assert float(sphere_wetted_fraction(0.0, -1.0, r)) == 0.0 and float(sphere_wetted_fraction(0.0, 1.0, r)) == 1.0


def _box_share_truncated_powers(x, w):
    """Independent answer for boxes that are not thin: P(U_a + U_b + U_c <= x) by inclusion-exclusion."""
    total = 0.0
    for mask in range(8):
        shift = sum(w[i] for i in range(3) if mask >> i & 1)
        total += (-1) ** bin(mask).count("1") * max(x - shift, 0.0) ** 3
    return total / (6 * w[0] * w[1] * w[2])


def test_fast_box_fraction_equals_the_reference_and_inclusion_exclusion():
    from zspuffin.physics.wetted_share import box_wetted_fraction3, box_wetted_fraction_fast

    rng = np.random.default_rng(3)
    n = 4000
    w = rng.uniform(0.0, 0.2, (n, 3)) * (rng.uniform(size=(n, 3)) < 0.85)
    w[:, 0] += 1e-3
    w[:200, 1:] = 0.0  # level boxes
    w[200:400, 2] = 1e-7  # a thin plate
    z = rng.uniform(-0.3, 0.3, n)
    f_ref, d_ref = box_wetted_fraction3(z, 0.0, w[:, 0], w[:, 1], w[:, 2], True)
    f, d = box_wetted_fraction_fast(z, 0.0, w[:, 0], w[:, 1], w[:, 2])
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(d, d_ref, rtol=1e-11, atol=1e-9)
    thick = np.all(w > 0.02, axis=1)
    s = w.sum(1)
    exact = [_box_share_truncated_powers(float(np.clip(-zi + si / 2, 0, si)), wi)
             for zi, si, wi in zip(z[thick], s[thick], w[thick])]
    np.testing.assert_allclose(np.asarray(f)[thick], exact, rtol=0, atol=1e-12)
    # the density is d(share)/d(eta): central differences of the share
    h = 1e-6
    fp = box_wetted_fraction_fast(z, h, w[:, 0], w[:, 1], w[:, 2])[0]
    fm = box_wetted_fraction_fast(z, -h, w[:, 0], w[:, 1], w[:, 2])[0]
    ok = thick & (np.abs(np.abs(z) - s / 2) > 1e-4)
    np.testing.assert_allclose(np.asarray(d)[ok], ((np.asarray(fp) - np.asarray(fm)) / (2 * h))[ok], rtol=1e-5, atol=1e-5)
    # automatic differentiation (trim's Newton steps use it) gives the density too, including
    # with the centre exactly on the surface, where the lower and upper halves meet
    zs = np.concatenate([[0.0, 0.0, 0.0], z[thick][:50]])
    ws = np.concatenate([[[0.1, 0.05, 0.02], [0.02, 0.1, 0.05], [0.3, 0.0, 0.0]], w[thick][:50]])
    share = lambda zz, ww: box_wetted_fraction_fast(zz, 0.0, ww[0], ww[1], ww[2])[0]
    grad = jax.vmap(jax.grad(share))(jnp.asarray(zs), jnp.asarray(ws))  # d/dz = -d/d(eta)
    dens = box_wetted_fraction_fast(zs, 0.0, ws[:, 0], ws[:, 1], ws[:, 2])[1]
    np.testing.assert_allclose(-np.asarray(grad), dens, rtol=1e-12, atol=1e-12)
    assert float(dens[0]) == pytest.approx(10.0)  # a 0.1 x 0.05 x 0.02 box at mid-height: 1 / 0.1
    # float32: bounded by its precision, including the thin plates
    f32, d32 = box_wetted_fraction_fast(*(jnp.asarray(a, jnp.float32) for a in (z, 0.0, w[:, 0], w[:, 1], w[:, 2])))
    assert np.max(np.abs(np.asarray(f32) - np.asarray(f_ref))) < 1e-6
    assert np.max(np.abs(np.asarray(d32) - np.asarray(d_ref)) / (1 + np.abs(np.asarray(d_ref)))) < 1e-4
