import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskpose import se3


def _rodrigues(r):
    """Independent Φ rotation: Rodrigues' formula."""
    angle = np.linalg.norm(r)
    if angle == 0:
        return np.eye(3)
    k = r / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.mark.parametrize("seed", range(5))
def test_phi_matches_rodrigues_and_round_trips(seed):
    rng = np.random.default_rng(seed)
    theta = np.concatenate([rng.normal(size=(50, 3)), rng.uniform(-1, 1, (50, 3))], axis=1)
    theta[:, 3:] *= (rng.uniform(0, np.pi - 1e-6, 50) / np.linalg.norm(theta[:, 3:], axis=1))[:, None]
    T = se3.phi(theta)
    for th, Ti in zip(theta, T):
        np.testing.assert_allclose(Ti[:3, :3], _rodrigues(th[3:]), atol=1e-12)
        np.testing.assert_array_equal(Ti[:3, 3], th[:3])
        np.testing.assert_array_equal(Ti[3], [0, 0, 0, 1])
    np.testing.assert_allclose(se3.phi_inv(T), theta, atol=1e-10)


def test_batched_shapes():
    theta = np.zeros((2, 3, 6))
    theta[..., 3] = 0.1
    T = se3.phi(theta)
    assert T.shape == (2, 3, 4, 4)
    assert se3.phi_inv(T).shape == (2, 3, 6)
    assert se3.rotation_error(T, T).shape == (2, 3)
    assert se3.translation_error(T, T).shape == (2, 3)
    assert se3.phi(np.zeros(6)).shape == (4, 4)
    with pytest.raises(ValueError, match="theta"):
        se3.phi(np.zeros(5))


@pytest.mark.parametrize("eps", [0.0, 1e-12, 1e-9, 1e-6])
def test_near_pi_angle_is_exact(eps):
    axis = np.array([1.0, 2.0, -0.5])
    axis /= np.linalg.norm(axis)
    angle = np.pi - eps
    T = se3.phi(np.r_[0, 0, 0, angle * axis])
    r = se3.phi_inv(T)[3:]
    assert np.linalg.norm(r) <= np.pi
    assert abs(np.linalg.norm(r) - angle) < 1e-12
    # axis is recovered up to sign (exactly at pi both signs are the same rotation)
    assert abs(abs(r @ axis) - angle) < 1e-9
    np.testing.assert_allclose(se3.phi(np.r_[0, 0, 0, r])[:3, :3], T[:3, :3], atol=1e-12)


@pytest.mark.parametrize("angle", [1e-12, 1e-9, 1e-6, 1e-3, 1.0, np.pi - 1e-7])
def test_rotation_error_exact_near_zero_and_pi(angle):
    R1 = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    R2 = Rotation.from_rotvec(angle * np.array([0.0, 0.6, 0.8])).as_matrix() @ R1
    err = se3.rotation_error(R2, R1)
    assert abs(err - angle) <= 1e-12 + 1e-9 * angle


def test_rotation_error_equals_trace_formula_in_the_middle():
    rng = np.random.default_rng(1)
    Ra = Rotation.random(100, random_state=rng).as_matrix()
    Rb = Rotation.random(100, random_state=rng).as_matrix()
    expected = np.arccos(np.clip((np.trace(Ra @ np.swapaxes(Rb, 1, 2), axis1=1, axis2=2) - 1) / 2, -1, 1))
    np.testing.assert_allclose(se3.rotation_error(Ra, Rb), expected, atol=1e-7)


def test_invert_and_compose():
    rng = np.random.default_rng(2)
    T = se3.phi(np.c_[rng.normal(size=(20, 3)), Rotation.random(20, random_state=rng).as_rotvec()])
    np.testing.assert_allclose(se3.compose(T, se3.invert(T)), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(se3.invert(T), np.linalg.inv(T), atol=1e-12)
    assert se3.is_rigid(T).all()
    bad = T.copy()
    bad[0, 0, 0] = 2.0
    assert not se3.is_rigid(bad)[0]


def test_grasp_residual_recovers_displacement_with_offset_grasp():
    rng = np.random.default_rng(3)
    T_model_grasp = se3.phi([0.01, -0.02, 0.03, 0.2, -0.1, 0.4])
    T_gt = se3.phi([0.1, 0.0, 0.6, 1.0, 0.5, -0.3])
    theta = np.array([0.002, -0.001, 0.003, 0.01, -0.02, 0.03])
    T_est = T_gt @ T_model_grasp @ se3.phi(theta) @ se3.invert(T_model_grasp)
    np.testing.assert_allclose(se3.grasp_residual(T_gt, T_est, T_model_grasp), theta, atol=1e-12)
    np.testing.assert_allclose(se3.grasp_residual(T_gt, T_gt, T_model_grasp), np.zeros(6), atol=1e-12)
