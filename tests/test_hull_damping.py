"""The hull's water damping: viscous at any depth, wave radiation only near the surface."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.core.types import Controls, complete_state, make_state
from zspuffin.environment import make_environment
from zspuffin.physics import state_derivative
from zspuffin.physics.hull_damping import hull_damping
from zspuffin.physics.vehicle import added_mass_of, body_mass_matrix, immersion_of
from zspuffin.vehicle.loader import load_vehicle

P = dataclasses.replace(load_vehicle(), servo_model="ideal")
ENV = make_environment()


def test_radiation_fades_by_e_per_radiation_depth_and_is_whole_at_and_above_the_surface():
    d = P.damping
    L = float(d.radiation_depth)
    lin, rad, quad = (np.asarray(x) for x in (d.linear, d.radiation, d.quadratic))
    nu = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6]
    for depth, fade in [(-0.05, 1.0), (0.0, 1.0), (L, math.exp(-1.0)), (3 * L, math.exp(-3.0)), (50 * L, 0.0)]:
        tau = np.asarray(hull_damping(P, jnp.asarray(0.8), jnp.asarray(depth), tuple(jnp.asarray(x) for x in nu)))
        expected = [-0.8 * (lin[i] + rad[i] * fade + quad[i] * abs(nu[i])) * nu[i] for i in range(6)]
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("depths", [(0.4, 0.8), (0.5, 1.5)])
def test_deep_in_the_water_only_the_radiation_changes_with_depth(depths):
    """Fully submerged and heaving, the vehicle's generalised force M nu' differs between two depths
    by the radiation damping's fade alone (buoyancy, added mass, drag and the trapped water are the
    same there): -d_rad,z (exp(-d1/L) - exp(-d2/L)) w along the heave axis, nothing elsewhere."""
    w = 0.4  # m/s, heave
    n = P.rotors.diameter.shape[0]
    u = Controls(wing_angle_rad=jnp.zeros(3), throttle=jnp.zeros(n))
    forces = []
    for depth in depths:
        s = complete_state(P, make_state((0.0, 0.0, -depth), velocity_b=(0.0, 0.0, w), rotor_speed=jnp.zeros(n),
                                         wing_angle=jnp.zeros(3)))
        s = dataclasses.replace(s, trapped_water=jnp.asarray(1000.0 * np.asarray(P.wings.flooded_volume)))  # flooded
        assert float(immersion_of(P, ENV, s).hull_fraction) == pytest.approx(1.0, abs=1e-12)  # all of it in water
        ds = state_derivative(P, ENV, s, u)
        M = body_mass_matrix(P, s.wing_angle, s.trapped_water) + added_mass_of(P, ENV, s)
        forces.append(np.asarray(M @ jnp.concatenate([ds.velocity_b, ds.omega_b])))
    L = float(P.damping.radiation_depth)
    d_rad = float(P.damping.radiation[2])
    expected = np.zeros(6)
    expected[2] = -d_rad * (math.exp(-depths[0] / L) - math.exp(-depths[1] / L)) * w
    assert abs(expected[2]) > 0.01  # a difference worth testing
    np.testing.assert_allclose(forces[0] - forces[1], expected, atol=1e-9)
