"""The masses riding on the wings (motors, propellers, ESCs, wing shells) turn with them."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from zspuffin.core.frames import R_from_quat
from zspuffin.core.types import Controls, make_state
from zspuffin.environment import make_environment
from zspuffin.physics import state_derivative
from zspuffin.physics.vehicle import center_of_mass_b, energy, momentum_e
from zspuffin.sim import Hold, rollout
from zspuffin.vehicle.loader import load_vehicle, read_vehicle_toml


def test_tilting_w1_by_90_deg_moves_the_cg_by_the_mass_breakdown():
    # by hand from the vehicle file: the items marked wing = "W1" turn by 90 deg about W1's hinge
    raw = read_vehicle_toml()
    w1 = next(w for w in raw["wings"].values() if w["part"] == "W1")
    hinge, axis = np.array(w1["hinge_point"]["value"]), np.array(w1["hinge_axis"]["value"], float)
    turn = Rotation.from_rotvec(np.pi / 2 * axis / np.linalg.norm(axis))
    items = raw["mass"].values()
    total = sum(it["mass"]["value"] for it in items)
    shift = sum(it["mass"]["value"] * (turn.apply(np.array(it["position"]["value"]) - hinge) + hinge
                                       - np.array(it["position"]["value"]))
                for it in items if it.get("wing") == "W1") / total
    p = load_vehicle()
    got = np.asarray(center_of_mass_b(p, jnp.array([np.pi / 2, 0.0, 0.0])))
    np.testing.assert_allclose(got, shift, atol=1e-12)
    assert shift[2] > 2e-3 and shift[0] < -2e-3  # about 2.5 mm up and aft: more than the submerged BG
    np.testing.assert_allclose(np.asarray(center_of_mass_b(p, jnp.zeros(3))), 0.0, atol=1e-15)


def _vacuum():
    """No gravity and (almost) no air: nothing outside the vehicle acts on it."""
    return make_environment(gravity=0.0, rho_air=1e-12)


@pytest.fixture(scope="module")
def bare():
    """The shipped vehicle without the strips' added mass in air (its thousandth of the wet one)."""
    return load_vehicle(overrides={"added_mass.wing_3d_factor": 0.0})


def test_free_fall_with_tilted_wings_does_not_rotate(bare):
    # in uniform gravity every particle falls alike: the offset CG must not turn the vehicle
    env = make_environment(rho_air=1e-12)
    u = Controls(wing_angle_rad=jnp.array([np.pi / 2, 0.3, -0.4]), throttle=jnp.zeros(2))
    s = make_state([0.0, 0.0, 50.0], euler_zxy=(0.2, -0.5, 0.1), wing_angle=u.wing_angle_rad)
    d = state_derivative(bare, env, s, u)
    g_b = np.asarray(R_from_quat(s.quat_be)).T @ np.array([0.0, 0.0, -float(env.gravity)])
    np.testing.assert_allclose(np.asarray(d.velocity_b), g_b, atol=1e-9)
    np.testing.assert_allclose(np.asarray(d.omega_b), 0.0, atol=1e-9)


def test_swinging_a_wing_in_free_space_leaves_the_cg_at_rest(bare):
    # the servo's torque is internal: whatever the wing does, the vehicle's CG does not accelerate
    # (with the moving masses' coupling missing, the body would not recoil and the CG would move)
    env = _vacuum()
    s = make_state([0.0, 0.0, 50.0], omega_b=(0.0, 0.3, 0.0))
    u = Controls(wing_angle_rad=jnp.array([1.2, -0.6, 0.3]), throttle=jnp.zeros(2))
    traj = rollout(bare, env, s, Hold(), u, 0.6)
    assert int(traj.status) == 0
    ang = np.asarray(traj.state.wing_angle)
    assert ang[-1, 0] > 1.0  # the wing did swing (dynamic servo)
    cg = np.asarray(traj.state.position_e) + np.einsum(
        "nij,nj->ni", np.asarray(jax.vmap(R_from_quat)(traj.state.quat_be)),
        np.asarray(jax.vmap(lambda a: center_of_mass_b(bare, a))(traj.state.wing_angle)))
    body = np.asarray(traj.state.position_e)
    assert np.max(np.linalg.norm(body - body[0], axis=1)) > 1e-3  # the body recoils by millimetres
    assert np.max(np.linalg.norm(cg - cg[0], axis=1)) < 1e-7  # while the CG stays put (RK4 round-off)


def test_tumbling_with_held_tilted_wings_keeps_its_energy_and_angular_momentum(bare):
    # ideal servos hold the wings at 90 / -50 / 20 deg: a rigid body whose CG is off the body origin
    p = dataclasses.replace(bare, servo_model="ideal")
    env = _vacuum()
    u = Controls(wing_angle_rad=jnp.array([np.pi / 2, -0.9, 0.35]), throttle=jnp.zeros(2))
    s = make_state([0.0, 0.0, 50.0], velocity_b=(0.3, -0.2, 0.1), omega_b=(1.5, -2.0, 0.8), wing_angle=u.wing_angle_rad)
    traj = rollout(p, env, s, Hold(), u, 2.0)
    states = [jax.tree.map(lambda a, i=i: a[i], traj.state) for i in (0, -1)]
    e0, e1 = (float(energy(p, env, x)) for x in states)
    assert e1 == pytest.approx(e0, rel=1e-8)
    (l0, h0), (l1, h1) = (momentum_e(p, env, x) for x in states)
    np.testing.assert_allclose(np.asarray(l1), np.asarray(l0), atol=1e-10)
    np.testing.assert_allclose(np.asarray(h1), np.asarray(h0), atol=1e-8)
