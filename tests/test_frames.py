import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from zspuffin.core import frames as F

rng = np.random.default_rng(7)
ANGLES = [(rng.uniform(-1.4, 1.4), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)) for _ in range(20)]


@pytest.mark.parametrize("phi,theta,psi", ANGLES)
def test_paper_R_matches_scipy_intrinsic_zxy(phi, theta, psi):
    # Rz(psi) Rx(phi) Ry(theta): scipy's intrinsic 'ZXY' with angles in that order
    expected = Rotation.from_euler("ZXY", [psi, phi, theta]).as_matrix()
    np.testing.assert_allclose(F.R_zxy(phi, theta, psi), expected, atol=1e-14)


@pytest.mark.parametrize("phi,theta,psi", ANGLES)
def test_quaternion_euler_round_trips(phi, theta, psi):
    q = F.quat_from_euler(phi, theta, psi)
    sq = Rotation.from_euler("ZXY", [psi, phi, theta]).as_quat()  # scalar last
    sq = np.roll(sq, 1) * np.sign(np.roll(sq, 1)[0])
    np.testing.assert_allclose(q * jnp.sign(q[0]), sq, atol=1e-14)
    np.testing.assert_allclose(F.R_from_quat(q), F.R_zxy(phi, theta, psi), atol=1e-14)
    np.testing.assert_allclose(F.euler_from_quat(q), [phi, theta, psi], atol=1e-12)
    np.testing.assert_allclose(jnp.abs(F.quat_from_R(F.R_from_quat(q)) @ q), 1.0, atol=1e-14)


def test_quat_from_R_covers_all_pivots():
    for q in Rotation.random(200, random_state=3).as_quat():
        q = np.roll(q, 1)
        back = F.quat_from_R(F.R_from_quat(jnp.asarray(q)))
        np.testing.assert_allclose(abs(float(back @ q)), 1.0, atol=1e-13)


@pytest.mark.parametrize("phi,theta,psi", ANGLES[:8])
def test_paper_W_maps_body_rates_to_euler_rates(phi, theta, psi):
    # Independent check: move the attitude by R(t) = R0 exp(S(omega) t) and difference the angles.
    omega = np.array([0.3, -0.7, 0.5])
    R0 = F.R_zxy(phi, theta, psi)
    h = 1e-6
    dR = Rotation.from_rotvec(omega * h).as_matrix()
    e_plus = F.euler_from_R(R0 @ dR)
    e_minus = F.euler_from_R(R0 @ dR.T)
    rates = (np.asarray(e_plus) - np.asarray(e_minus)) / (2 * h)
    np.testing.assert_allclose(F.W_zxy(phi, theta) @ omega, rates, rtol=1e-6, atol=1e-7)


def test_quaternion_derivative_matches_rotation_of_body_rate():
    q = F.quat_from_euler(0.2, -0.4, 1.1)
    omega = jnp.array([0.4, 0.1, -0.9])
    h = 1e-6
    q_next = F.quat_mul(q, jnp.concatenate([jnp.array([np.cos(np.linalg.norm(omega) * h / 2)]),
                                            np.sin(np.linalg.norm(omega) * h / 2) * omega / np.linalg.norm(omega)]))
    np.testing.assert_allclose((q_next - q) / h, F.quat_derivative(q, omega), atol=1e-6)


def test_positive_pitch_is_nose_down_in_the_z_up_frame():
    R = F.R_zxy(0.0, np.radians(10.0), 0.0)
    assert R[2, 0] < 0  # the nose (body x) points below the horizon


def test_rotate_about_axis_is_rodrigues():
    axis = np.array([0.0, -1.0, 0.0])
    v = np.array([1.0, 0.0, 0.0])
    out = F.rotate_about_axis(jnp.asarray(v), jnp.asarray(axis), jnp.asarray(np.pi / 2))
    np.testing.assert_allclose(out, Rotation.from_rotvec(axis * np.pi / 2).apply(v), atol=1e-15)
    np.testing.assert_allclose(out, [0.0, 0.0, 1.0], atol=1e-15)  # positive wing angle turns +x to +z


def test_frames_vmap():
    eul = jnp.asarray(ANGLES)
    q = jax.vmap(lambda e: F.quat_from_euler(*e))(eul)
    np.testing.assert_allclose(jax.vmap(F.euler_from_quat)(q), eul, atol=1e-12)


def test_skew_is_the_cross_product_matrix():
    rng = np.random.default_rng(4)
    for a, b in rng.normal(size=(5, 2, 3)):
        np.testing.assert_allclose(F.skew(jnp.asarray(a)) @ b, np.cross(a, b), atol=1e-14)
        np.testing.assert_allclose(F.skew(jnp.asarray(a)).T, -F.skew(jnp.asarray(a)), atol=0)
