"""Metrics against hand-computed cases and independent formulas."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskpose.evaluation import metrics
from taskpose.se3 import grasp_residual, phi


class AsymmetricP:
    """An analytic success function, asymmetric in every axis: p(θ) = exp(−Σ (θ − c)² / (2 s²))."""

    c = np.array([0.001, -0.002, 0.0005, 0.01, -0.02, 0.03])
    s = np.array([0.004, 0.003, 0.002, 0.05, 0.04, 0.06])

    def __call__(self, theta):
        theta = np.atleast_2d(theta)
        return np.exp(-0.5 * (((theta - self.c) / self.s) ** 2).sum(axis=1))

    predict_proba = __call__


def random_pose(rng, scale=0.5):
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.normal(size=3) * scale
    return T


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_ground_truth_estimate_scores_p_at_zero(rng):
    p = AsymmetricP()
    T_gt = random_pose(rng)
    G = random_pose(rng, 0.05)
    assert metrics.success_probability(T_gt, T_gt, p, G) == pytest.approx(p(np.zeros(6))[0], abs=1e-12)
    assert np.allclose(grasp_residual(T_gt, T_gt, G), 0.0, atol=1e-12)


def test_displaced_estimate_scores_p_of_theta(rng):
    p = AsymmetricP()
    for _ in range(20):
        T_gt = random_pose(rng)
        G = random_pose(rng, 0.05)  # T_model_grasp ≠ I
        theta = rng.uniform(-1, 1, 6) * np.r_[0.005, 0.005, 0.005, 0.1, 0.1, 0.1]
        T_est = T_gt @ G @ phi(theta) @ np.linalg.inv(G)
        assert np.allclose(grasp_residual(T_gt, T_est, G), theta, atol=1e-10)
        assert metrics.success_probability(T_est, T_gt, p, G) == pytest.approx(p(theta)[0], rel=1e-9)


def test_wrong_grasp_frame_changes_p(rng):
    # With G ≠ I the grasp frame matters: using identity gives another θ̂.
    p = AsymmetricP()
    T_gt = random_pose(rng)
    G = phi([0.05, 0.0, 0.02, 0.3, 0.0, 0.0])
    theta = np.r_[0.002, 0, 0, 0, 0.05, 0]
    T_est = T_gt @ G @ phi(theta) @ np.linalg.inv(G)
    assert not np.allclose(grasp_residual(T_gt, T_est), theta, atol=1e-4)


def test_missing_estimate_scores_zero():
    assert metrics.success_probability(None, np.eye(4), AsymmetricP()) == 0.0
    assert metrics.success_probability(np.full((4, 4), np.nan), np.eye(4), AsymmetricP()) == 0.0


def test_symmetry_gives_best_p(rng):
    p = AsymmetricP()
    T_gt = random_pose(rng)
    G = random_pose(rng, 0.05)
    flip = phi([0, 0, 0, 0, 0, np.pi])  # a 180° turn about the grasp z axis is the same task
    theta = np.r_[0.001, 0.0, 0.0, 0.0, 0.0, 0.02]
    # the estimate is near the flipped grasp: G S Φ(θ) in the grasp frame
    T_est = T_gt @ G @ flip @ phi(theta) @ np.linalg.inv(G)
    assert metrics.success_probability(T_est, T_gt, p, G) < 1e-6
    assert metrics.success_probability(T_est, T_gt, p, G, symmetries=[flip]) == pytest.approx(p(theta)[0], rel=1e-9)


def test_resolve_symmetry_takes_the_equivalent_grasp_nearest_the_canonical_one(rng):
    T_gt, G = random_pose(rng), random_pose(rng, 0.05)
    flip = phi([0, 0, 0, 0, 0, np.pi])
    quarter = phi([0, 0, 0, 0, 0, np.pi / 2])
    limits = np.array([[-0.01, 0.01]] * 3 + [[-0.2, 0.2]] * 3)
    theta = np.r_[0.003, -0.002, 0.001, 0.05, -0.04, 0.1]
    for k, S in enumerate([quarter, flip], start=1):
        T_est = T_gt @ G @ S @ phi(theta) @ np.linalg.inv(G)
        for lim in (limits, None):  # inside the limits, and by the smallest angle without them
            resolved, index, part = metrics.resolve_symmetry(T_est, T_gt, G, [quarter, flip], lim)
            assert (index, part) == (k, 0)
            np.testing.assert_allclose(resolved, theta, atol=1e-10)
        # the identity's residual is the raw one
        raw, index, _ = metrics.resolve_symmetry(T_est, T_gt, G, None, limits)
        assert index == 0 and np.allclose(raw, grasp_residual(T_gt, T_est, G))
    # extent: 1 on the boundary, per side
    assert metrics.limit_extent([0.01, 0, 0, 0, 0, 0], limits) == pytest.approx(1.0)
    assert metrics.limit_extent([0, 0, -0.005, 0, 0, -0.3], limits) == pytest.approx(1.5)


def test_a_part_symmetry_resolves_on_the_estimates_side(rng):
    """A flip of a symmetric part: the program grasps at T_est · S_m · G, which is the residual executed."""
    T_gt, G = random_pose(rng), random_pose(rng, 0.05)
    S_m = phi([0.0, 0.0, 0.0, 0.0, np.pi, 0.0])          # the part is itself after a half turn about its y
    E = phi([0.002, -0.001, 0.001, 0.03, -0.02, 0.05])   # the estimate's own small error, model frame
    T_est = T_gt @ S_m @ E
    resolved, task_sym, part_sym = metrics.resolve_symmetry(T_est, T_gt, G, None, None, [S_m])
    assert (task_sym, part_sym) == (0, 1)
    expected = np.linalg.inv(G) @ np.linalg.inv(T_gt) @ T_est @ S_m @ G   # the grasp the robot executes
    np.testing.assert_allclose(phi(resolved), expected, atol=1e-10)
    # not the truth-side (task symmetry) residual, which would be S_m⁻¹ · D
    D = np.linalg.inv(T_gt @ G) @ T_est @ G
    assert not np.allclose(phi(resolved), np.linalg.inv(np.linalg.inv(G) @ S_m @ G) @ D, atol=1e-4)


def test_adc_adi_re_te_against_independent_formulas(rng):
    pts = rng.normal(size=(300, 3)) * 0.05
    for _ in range(10):
        T_est, T_gt = random_pose(rng), random_pose(rng)
        Re, te_, Rg, tg = T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3]
        # ADC by a loop over points
        d = [np.sqrt(np.sum((Re @ x + te_ - Rg @ x - tg) ** 2)) for x in pts]
        assert metrics.adc(T_est, T_gt, pts) == pytest.approx(np.mean(d), rel=1e-12)
        # ADI by brute-force nearest neighbours
        est = pts @ Re.T + te_
        gt = pts @ Rg.T + tg
        nn = np.sqrt(((gt[:, None, :] - est[None, :, :]) ** 2).sum(-1)).min(axis=1)
        assert metrics.adi(T_est, T_gt, pts) == pytest.approx(nn.mean(), rel=1e-12)
        assert metrics.adi(T_est, T_gt, pts) <= metrics.adc(T_est, T_gt, pts) + 1e-15
        # rotation error: arccos of the trace, in degrees (BOP)
        c = np.clip((np.trace(Re @ np.linalg.inv(Rg)) - 1) / 2, -1, 1)
        assert metrics.re(Re, Rg) == pytest.approx(math.degrees(math.acos(c)), abs=1e-6)
        assert metrics.re(T_est, T_gt) == pytest.approx(metrics.re(Re, Rg))
        assert metrics.te(te_, tg) == pytest.approx(math.dist(te_, tg), rel=1e-12)
        assert metrics.te(T_est, T_gt) == pytest.approx(math.dist(te_, tg), rel=1e-12)


def test_adi_is_zero_under_a_symmetry_adc_is_not():
    # a square of points turned 90° about z: ADI sees no error, ADC does
    pts = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float) * 0.1
    T = phi([0, 0, 0, 0, 0, np.pi / 2])
    assert metrics.adi(T, np.eye(4), pts) == pytest.approx(0.0, abs=1e-12)
    assert metrics.adc(T, np.eye(4), pts) == pytest.approx(0.1 * math.sqrt(2))


def test_mssd_hand_computed():
    pts = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, 0.05, 0]])
    T_est = np.eye(4)
    T_est[:3, 3] = [0.0, 0.0, 0.01]
    # pure translation: every point moves 0.01
    assert metrics.mssd(T_est, np.eye(4), pts) == pytest.approx(0.01)
    # 180° about z: points go to (-0.1,0,0), (0.1,0,0), (0,-0.05,0): max distance 0.2
    Rz = phi([0, 0, 0, 0, 0, np.pi])
    assert metrics.mssd(Rz, np.eye(4), pts) == pytest.approx(0.2)
    # with the turn declared a symmetry, the ground truth turned the same way matches exactly
    assert metrics.mssd(Rz, np.eye(4), pts, symmetries=[Rz]) == pytest.approx(0.0, abs=1e-12)


def test_mspd_hand_computed():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pts = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    T_gt = np.eye(4)
    T_gt[:3, 3] = [0, 0, 1.0]
    T_est = T_gt.copy()
    T_est[0, 3] = 0.01  # 1 cm sideways at 1 m: 500 * 0.01 = 5 px for every point
    assert metrics.mspd(T_est, T_gt, K, pts) == pytest.approx(5.0)
    T_est = T_gt.copy()
    T_est[2, 3] = 2.0  # twice as far: (0.1,0,0) projects at 320 + 25 instead of 320 + 50
    assert metrics.mspd(T_est, T_gt, K, pts) == pytest.approx(25.0)


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        metrics.adc(np.eye(3), np.eye(4), np.zeros((3, 3)))
    with pytest.raises(ValueError):
        metrics.adc(np.eye(4), np.eye(4), np.zeros((0, 3)))
