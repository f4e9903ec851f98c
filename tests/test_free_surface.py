"""Foils near the free surface (physics/free_surface.py) against the thin plate's solution under
the surface's two limits (vehicle/surface_images.py), and that solution against what is known of
it: exact in deep water; under a phi = 0 surface half of the deep loads at the surface; far from
it the images' far field 1 -+ A (c / h)^2, A = 1/16 for the circulation (the image vortex's upwash,
linear along the chord, counts at the three-quarter chord) and 1/32 for the added mass (the image
dipole's uniform upwash, (pi c^2 / 4) / (8 pi h^2)); the sign: - for phi = 0, + for a rigid lid.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.analysis.foil import foil, wing_alone
from zspuffin.core.types import make_state
from zspuffin.environment import make_environment
from zspuffin.physics.constants import vehicle_constants
from zspuffin.physics.free_surface import image_factors
from zspuffin.physics.vehicle import added_mass_of, geometry_of, immersion_of
from zspuffin.vehicle.loader import VehicleFileError, load_vehicle, surface_image_table
from zspuffin.vehicle.surface_images import (
    added_mass_per_chord2,
    added_mass_ratio,
    circulation_ratio,
)

SOLUTIONS = {"circulation": circulation_ratio, "added_mass": added_mass_ratio}


def test_the_plate_solution_is_exact_deep_and_halves_at_a_phi0_surface():
    assert added_mass_per_chord2(None) == pytest.approx(math.pi / 4, rel=5e-3)  # pi rho c^2 / 4
    for surface in ("phi0", "rigid"):
        assert circulation_ratio(20.0, surface) == pytest.approx(1.0, abs=3e-4)
        assert added_mass_ratio(20.0, surface) == pytest.approx(1.0, abs=2e-4)
    for ratio in SOLUTIONS.values():
        near = [ratio(x) for x in (0.002, 0.01, 0.05, 0.2, 1.0)]
        assert near[0] == pytest.approx(0.5, abs=0.03)
        assert np.all(np.diff(near) > 0)  # under phi = 0 the loads recover with depth
        lid = [ratio(x, "rigid") for x in (0.05, 0.2, 1.0)]
        assert lid[0] > 2.0 and np.all(np.diff(lid) < 0)  # under a rigid lid they grow near it


@pytest.mark.parametrize("name,big_a", [("circulation", 1 / 16), ("added_mass", 1 / 32)])
@pytest.mark.parametrize("surface,sign", [("phi0", 1.0), ("rigid", -1.0)])
def test_the_plate_solution_far_from_the_surface_is_its_image_far_field(name, big_a, surface, sign):
    for x in (3.0, 5.0):
        assert sign * (1.0 - SOLUTIONS[name](x, surface)) * x * x == pytest.approx(big_a, rel=0.05)


@pytest.mark.parametrize("surface", ["phi0", "rigid"])
def test_the_shipped_table_is_the_plate_solution_and_interpolates_it_within_one_percent(surface):
    p = load_vehicle(overrides={"free_surface.model": surface})
    fs = p.free_surface
    x_nodes, table = surface_image_table()
    np.testing.assert_array_equal(np.asarray(fs.depth_chord), x_nodes)
    # between the nodes (and at some): against the solution itself
    lo = 0.05 if surface == "rigid" else 0.0
    xs = np.array([lo + 0.003, 0.07, 0.11, 0.137, 0.3, 0.61, 1.4, 2.9, 7.0])
    chi_c, chi_m, slope = (np.asarray(a) for a in image_factors(fs, jnp.asarray(xs)))
    np.testing.assert_allclose(chi_c, [circulation_ratio(x, surface) for x in xs], rtol=0.01)
    np.testing.assert_allclose(chi_m, [added_mass_ratio(x, surface) for x in xs], rtol=0.01)
    h = 1e-3  # the slope is the added mass' derivative (the entry momentum uses it)
    fd = [(added_mass_ratio(x + h, surface) - added_mass_ratio(x - h, surface)) / (2 * h) for x in xs[1:6]]
    np.testing.assert_allclose(slope[1:6], fd, rtol=0.05)
    assert float(image_factors(fs, jnp.asarray(-0.05))[0]) == float(table[surface][0][0])  # above the surface as at it


def _w1_lift_ratio(surface, depth):
    """W1 held at 3 deg in a 1 m/s stream, 2-D strips, thin-airfoil polar: lift with the surface's
    image over lift without, and the strips' lift-weighted factor 1 - |n_z| (1 - chi(h_s / c_s))."""
    over = {"wing_aero.polar": "thin-airfoil", "wing_aero.downwash": "none"}
    p = load_vehicle(overrides={**over, "free_surface.model": surface})
    q = wing_alone(p, "W1")
    chord, span = np.asarray(q.wings.chord), np.asarray(q.wings.span)
    z0 = np.mean(np.asarray(q.wings.center0_b)[:, 2])  # (foil's depth is of the zero-angle mid-chords' mean)
    g = geometry_of(q, jnp.array([math.radians(3.0), 0.0, 0.0]))  # the strips at the held angle
    z, n_z = np.asarray(g.center[2]).ravel(), np.abs(np.asarray(g.normal[2]).ravel())
    none = load_vehicle(overrides={**over, "free_surface.model": "none"})
    near = foil(p, "W1", speed=1.0, alpha_deg=3.0, depth=depth)["lift_n"]
    deep = foil(none, "W1", speed=1.0, alpha_deg=3.0, depth=depth)["lift_n"]
    h = depth - (z - z0)  # each strip's mid-chord below the surface
    chi = 1.0 - n_z * (1.0 - np.asarray(image_factors(p.free_surface, jnp.asarray(h / chord))[0]))
    return near / deep, np.sum(chi * chord * span) / np.sum(chord * span)


@pytest.mark.parametrize("surface,depth", [("phi0", 0.02), ("phi0", 0.06), ("rigid", 0.03)])
def test_a_towed_wing_near_the_surface_changes_its_lift_by_the_image_of_its_circulation(surface, depth):
    got, expected = _w1_lift_ratio(surface, depth)
    assert got == pytest.approx(expected, rel=0.01)  # (linear theory: to order alpha^2)
    assert abs(expected - 1.0) > 0.03  # (near enough to matter)


@pytest.mark.parametrize("surface", ["phi0", "rigid"])
def test_the_added_mass_of_strips_near_the_surface_changes_by_the_image_of_their_added_mass(surface):
    """W1 alone, level, its mid-chords 20 mm under the surface (fully wetted): the heave entry of
    the 6x6 added mass with the image less without it is sum m_n w (chi_mass(h/c) - 1) n_z^2."""
    env = make_environment()
    q = wing_alone(load_vehicle(overrides={"free_surface.model": surface}), "W1")
    none = wing_alone(load_vehicle(overrides={"free_surface.model": "none"}), "W1")
    z0 = np.mean(np.asarray(q.wings.center0_b)[:, 2])
    state = make_state((0.0, 0.0, -0.02 - z0))
    assert np.all(np.asarray(immersion_of(q, env, state).strip_fraction) == 1.0)
    chord, n_z = np.asarray(q.wings.chord), np.asarray(q.wings.normal_axis0_b)[:, 2]
    h = 0.02 - (np.asarray(q.wings.center0_b)[:, 2] - z0)
    m_n = np.asarray(vehicle_constants(q).m_n).ravel() * float(env.rho_water - env.rho_air) / 1000.0
    chi = np.asarray(image_factors(q.free_surface, jnp.asarray(h / chord))[1])
    change = np.sum(m_n * np.abs(n_z) * (chi - 1.0) * n_z * n_z)
    diff = np.asarray(added_mass_of(q, env, state) - added_mass_of(none, env, state))
    assert diff[2, 2] == pytest.approx(change, rel=1e-9)
    assert abs(change) > 0.1 * np.sum(m_n * n_z * n_z)  # (an order-one share at a fifth of a chord)


def test_an_unknown_free_surface_model_is_named():
    with pytest.raises(VehicleFileError, match="free_surface.model"):
        load_vehicle(overrides={"free_surface.model": "wavy"})
