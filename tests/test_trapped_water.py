"""Water trapped in the flooded parts of the wings: it fills, rides along as mass, and drains."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.core.types import Controls, complete_state, make_state
from zspuffin.environment import make_environment
from zspuffin.physics import state_derivative
from zspuffin.physics.vehicle import immersion_of, rotor_outputs
from zspuffin.scenarios import _floating_state
from zspuffin.sim import Hold, rollout
from zspuffin.vehicle.loader import load_vehicle


@pytest.fixture(scope="module")
def bare():
    """The shipped vehicle without the strips' added mass in air (its thousandth of the wet one)."""
    return load_vehicle(overrides={"added_mass.wing_3d_factor": 0.0})


def full(p):
    return jnp.asarray(1000.0 * np.asarray(p.wings.flooded_volume))  # kg, every flooded part full (rho 1000)


def test_the_shipped_wings_hold_about_a_fifth_of_the_vehicle_in_water():
    p = load_vehicle()
    water = float(np.sum(np.asarray(p.wings.flooded_volume))) * 998.2
    assert 0.2 < water < 0.5 and 0.15 < water / float(p.mass) < 0.3  # the 0.36 kg, 22 %


def test_trapped_water_is_carried_as_mass(bare):
    # nose up in still air, both rotors spinning at a throttle: the thrust along x_b accelerates the
    # vehicle and its water together (Newton for the whole: the CG of vehicle and water, which the
    # water moves aft, accelerates by the thrust and weight over the total mass)
    bare = dataclasses.replace(bare, servo_model="ideal")  # rigid wings: no hinge accelerations in the CG's
    env = make_environment(rho_air=1.2)
    u = Controls(wing_angle_rad=jnp.zeros(3), throttle=jnp.full(2, 0.6))
    s = complete_state(bare, make_state([0.0, 0.0, 50.0], euler_zxy=(0.0, -np.pi / 2, 0.0), rotor_speed=(1500.0, 1500.0)))
    water = full(bare)
    s = dataclasses.replace(s, trapped_water=water)
    _, _, out = rotor_outputs(bare, env, s, u)
    thrust = float(jnp.sum(out.thrust))
    m = float(bare.mass) + float(jnp.sum(water))
    r_cg = np.asarray(water) @ np.asarray(bare.wings.center0_b) / m  # the body's own CG is the origin
    for w, mass, r in ((water, m, r_cg), (0 * water, float(bare.mass), np.zeros(3))):
        d = state_derivative(bare, env, dataclasses.replace(s, trapped_water=w), u)  # at rest: no omega terms
        a_cg = np.asarray(d.velocity_b) + np.cross(np.asarray(d.omega_b), r)
        assert a_cg[0] == pytest.approx(thrust / mass - float(env.gravity), rel=1e-9)
        np.testing.assert_allclose(a_cg[1:], 0.0, atol=1e-9)
    d = state_derivative(bare, env, s, u)
    # out of the water it drains, and what drains is gone: at the drain time constant
    np.testing.assert_allclose(np.asarray(d.trapped_water), -np.asarray(water) / float(bare.flooding.drain_time),
                               rtol=1e-12)


def test_it_drains_out_of_the_water_and_fills_in_it_at_its_time_constants(bare):
    env = make_environment()
    u = Controls(wing_angle_rad=jnp.zeros(3), throttle=jnp.zeros(2))
    fixed = dataclasses.replace(bare, mount="fixed")  # on a stand: only the water's state moves
    t = 0.8
    # high in the air, full: exponential drainage, the vehicle's mass falls by what drains
    s = dataclasses.replace(complete_state(fixed, make_state([0.0, 0.0, 20.0])), trapped_water=full(fixed))
    traj = rollout(fixed, env, s, Hold(), u, t)
    m0 = float(jnp.sum(full(fixed)))
    m1 = float(jnp.sum(traj.state.trapped_water[-1]))
    assert m1 == pytest.approx(m0 * np.exp(-t / float(fixed.flooding.drain_time)), rel=1e-6)
    # deep under water, dry: fills towards every flooded part's volume of water
    s = complete_state(fixed, make_state([0.0, 0.0, -2.0]))
    traj = rollout(fixed, env, s, Hold(), u, t)
    target = float(env.rho_water) * float(np.sum(np.asarray(fixed.wings.flooded_volume)))
    got = float(jnp.sum(traj.state.trapped_water[-1]))
    assert got == pytest.approx(target * (1 - np.exp(-t / float(fixed.flooding.fill_time))), rel=1e-6)


def test_settled_water_leaves_the_floating_equilibrium_where_it_was(bare):
    # floating with its flooded parts settled, the trapped water's weight and the buoyancy of its
    # flooded volume cancel: the CG of vehicle and water stays where the dry hull's buoyancy holds
    # the vehicle's weight (ideal servos: rigid wings, so the CG is the body's and the water's)
    p = dataclasses.replace(bare, servo_model="ideal")
    env = make_environment()
    s = _floating_state(p, env)
    assert float(jnp.sum(s.trapped_water)) > 0.05  # the wings at the waterline are partly full
    assert float(immersion_of(p, env, s).volume) == pytest.approx(float(p.mass / env.rho_water), rel=1e-6)
    u = Controls(wing_angle_rad=jnp.zeros(3), throttle=jnp.zeros(2))

    def cg_accel(state):
        d = state_derivative(p, env, state, u)
        m = float(p.mass) + float(jnp.sum(state.trapped_water))
        r = np.asarray(state.trapped_water) @ np.asarray(p.wings.center0_b) / m
        return d, np.asarray(d.velocity_b) + np.cross(np.asarray(d.omega_b), r)

    d, a = cg_accel(s)
    np.testing.assert_allclose(np.asarray(d.trapped_water), 0.0, atol=1e-12)
    # with its flooded parts still empty (air pockets under the waterline) it would rise
    _, a_dry = cg_accel(dataclasses.replace(s, trapped_water=0 * s.trapped_water))
    assert a_dry[2] > 1e-2
    # settled, what is left is the level floating state's own small pitch torque, which the added
    # mass turns partly into heave: a few percent of the empty pockets' lift
    assert abs(a[2]) < 0.05 * a_dry[2]
