"""The seabed (z = -water depth) holds the hull: against the closed-form resting penetration,
and no load above it."""

import jax.numpy as jnp
import numpy as np
import pytest

from helpers import P, body_dict, load, make_state
from zspuffin.environment import make_environment, no_waves
from zspuffin.physics.constants import vehicle_constants
from zspuffin.physics.seabed_contact import seabed_contact
from zspuffin.sim import Hold, rollout
from zspuffin.core.rows import rotation_rows
from zspuffin.core.types import zero_controls

RHO, G = 998.2, 9.80665
DEPTH, R_BALL = 1.0, 0.05


def _ball(mass):
    hull = {"ball": {"shape": "ellipsoid", "center": P([0.0, 0.0, 0.0], "m"), "semi_axes": P([R_BALL] * 3, "m")}}
    J = 0.4 * mass * R_BALL**2
    item = {"mass": P(mass, "kg"), "position": P([0.0, 0.0, 0.0], "m"),
            "inertia": P([[J, 0, 0], [0, J, 0], [0, 0, J]], "kg m^2")}
    return load(body_dict(hull, (0.01, 0.01, 0.01), {"ball": item}))


def test_a_sinking_ball_comes_to_rest_on_the_bed_pressed_in_by_its_weight_in_water():
    V = 4 / 3 * np.pi * R_BALL**3
    mass = 1.3 * RHO * V
    p = _ball(mass)
    env = make_environment(waves=no_waves(DEPTH))
    s = make_state([0.0, 0.0, -DEPTH + R_BALL + 0.03], rotor_speed=())
    tr = rollout(p, env, s, Hold(), zero_controls(0), 3.0)
    # at rest the bed carries the weight less the buoyancy: k d = (m - rho V) g
    sink = (mass - RHO * V) * G / float(p.seabed.stiffness)
    assert sink > 1e-4  # a visible penetration, not zero
    np.testing.assert_allclose(float(tr.final_state.position_e[2]), -DEPTH + R_BALL - sink, atol=2e-7)
    assert float(jnp.max(jnp.abs(tr.final_state.velocity_b))) < 1e-5
    # it fell onto the bed on the way (the run is not trivially at rest)
    assert float(jnp.min(tr.state.velocity_b[:, 2])) < -0.1


@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (0.3, -0.7, 1.1)])
def test_no_load_above_the_bed_and_the_load_of_a_point_below_it(euler):
    item = {"mass": P(1.0, "kg"), "position": P([0.0, 0.0, 0.0], "m"),
            "inertia": P([[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]], "kg m^2")}
    p = load(body_dict({"hull": {"shape": "ellipsoid", "center": P([0.1, 0.0, 0.0], "m"),
                                 "semi_axes": P([0.2, 0.05, 0.03], "m")}}, (0.01, 0.01, 0.01), {"m": item}))
    k = vehicle_constants(p, nb=0)
    env = make_environment(waves=no_waves(DEPTH))
    s = make_state([0.0, 0.0, -DEPTH + 0.4], euler)  # every point of the hull is within 0.3 m of the CG
    R = rotation_rows(s.quat_be)
    zero = tuple(jnp.zeros(()) for _ in range(3))
    np.testing.assert_array_equal(np.asarray(seabed_contact(p, env, k, s.position_e, R, zero, zero)), 0.0)
    # level, at rest, 1 mm in: the force is k * 1 mm upwards at the lowest point (0.1, 0, -0.03)
    if euler == (0.0, 0.0, 0.0):
        s = make_state([0.0, 0.0, -DEPTH + 0.03 - 1e-3])
        w = np.asarray(seabed_contact(p, env, k, s.position_e, rotation_rows(s.quat_be), zero, zero))
        f = float(p.seabed.stiffness) * 1e-3
        np.testing.assert_allclose(w, [0, 0, f, 0, -0.1 * f, 0], rtol=1e-9, atol=1e-12)
