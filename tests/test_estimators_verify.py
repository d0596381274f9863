"""Hypothesis verification (flips of near-symmetric parts), SI's voting pieces and NNSR's ratios against truth."""
import numpy as np
import pytest

from estimator_synth import adc, correspondence_set, random_rotation
from taskpose.estimators.nnsr import model_to_scene_ratios
from taskpose.estimators.search_of_inliers import (SearchOfInliersEstimator, global_votes, local_votes, lrf_poses,
                                                   otsu_threshold)
from taskpose.estimators.verify import flip_candidates, near_symmetries, rotation_about, support, verify_poses
from taskpose.se3 import phi


def _box_surface(rng, extents=(0.10, 0.06, 0.03), n=3000):
    """Points and outward normals on the faces of an axis-aligned box centred at the origin."""
    ext = np.asarray(extents) / 2
    axis = rng.integers(0, 3, n)
    sign = rng.choice([-1.0, 1.0], n)
    pts = rng.uniform(-ext, ext, size=(n, 3))
    pts[np.arange(n), axis] = sign * ext[axis]
    nrm = np.zeros((n, 3))
    nrm[np.arange(n), axis] = sign
    return pts, nrm


def test_near_symmetries_of_a_box_are_its_half_turns():
    pts, _ = _box_surface(np.random.default_rng(0))
    S = near_symmetries(pts, diameter=0.12)
    angles = sorted(np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1))) for T in S)
    assert len(S) == 3 and np.allclose(angles, 180.0, atol=1e-6)  # x != y != z: no quarter turn
    F = flip_candidates(pts, 0.12)
    assert len(F) == 3  # the half turns, not repeated


def test_verification_undoes_a_flip_of_an_asymmetric_part():
    rng = np.random.default_rng(1)
    pts, nrm = _box_surface(rng)
    # a notch on the top face breaks the symmetry; no bottom face, as a model scanned from above
    keep = ~((pts[:, 0] > 0.02) & (pts[:, 2] > 0.0149)) & (pts[:, 2] > -0.0149)
    pts, nrm = pts[keep], nrm[keep]
    T = phi(np.array([0.02, -0.01, 0.5, 0.3, -0.2, 1.0]))
    visible = pts[:, 2] > 0.0149  # the top face as a scene, 0.3 mm noise
    scene = pts[visible] @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=3e-4, size=(visible.sum(), 3))
    scene_n = nrm[visible] @ T[:3, :3].T
    flips = flip_candidates(pts, 0.12)
    wrong = T @ rotation_about([0, 0, 1], np.pi, np.zeros(3))  # the method's pose: turned by half about z
    got, info = verify_poses([wrong], flips, pts, nrm, scene, scene_n, distance=0.003)
    assert info["flip"] >= 0 and info["support"] > 1.05 * info["support_unverified"]
    assert adc(got, T, pts) < 0.002
    # the right pose is kept (no flip does better)
    got2, info2 = verify_poses([T], flips, pts, nrm, scene, scene_n, distance=0.003)
    assert info2["flip"] == -1 and adc(got2, T, pts) < 0.002


def test_verification_keeps_the_method_pose_under_an_exact_symmetry():
    rng = np.random.default_rng(2)
    pts, nrm = _box_surface(rng)
    T = phi(np.array([0.0, 0.0, 0.5, 0.1, 0.2, 0.3]))
    scene = pts @ T[:3, :3].T + T[:3, 3]
    _, info = verify_poses([T], flip_candidates(pts, 0.12), pts, nrm, scene, nrm @ T[:3, :3].T, distance=0.003)
    assert info["flip"] == -1 and info["hypothesis"] == 0


def test_support_counts_points_with_agreeing_normals():
    from scipy.spatial import cKDTree

    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    nrm = np.array([[0, 0, 1.0]] * 3)
    scene_n = np.array([[0, 0, 1.0], [1, 0, 0], [0, 0, -1.0]])  # the middle normal disagrees; sign ignored
    count, mi, sj = support(np.eye(4), pts, nrm, cKDTree(pts + [0, 0, 0.01]), scene_n, 0.05, 0.8)
    assert count == 2 and mi.tolist() == [0, 2] and sj.tolist() == [0, 2]


def test_lrf_poses_recover_the_transform():
    rng = np.random.default_rng(3)
    T = phi(np.array([0.1, 0.2, 0.6, -0.5, 0.4, 1.2]))
    src = rng.normal(size=(5, 3))
    lm = np.stack([random_rotation(rng) for _ in range(5)])
    ls = np.einsum("kij,lj->kil", lm, T[:3, :3])  # scene axes: the model axes rotated with the object
    poses = lrf_poses(src, src @ T[:3, :3].T + T[:3, 3], lm, ls)
    np.testing.assert_allclose(poses, np.broadcast_to(T, poses.shape), atol=1e-12)


def test_local_and_global_votes_count_consistent_pairs():
    # three correspondences consistent with the identity, one far outlier
    src = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.005, 0.005, 0.0]])
    dst = src.copy()
    dst[3] = [0.05, 0.05, 0.05]
    acc, pol = local_votes(src, dst, np.ones(4, bool), k=3, similarity=0.9, max_edge=1.0)
    assert pol.tolist() == [3, 3, 3, 3] and acc.tolist() == [2, 2, 2, 0]
    poses = np.tile(np.eye(4), (4, 1, 1))
    acc_g, pol_g = global_votes(src, dst, poses, [0, 1, 2], 1e-3, 0.9, 1.0)
    assert pol_g.tolist() == [2, 2, 2, 3] and acc_g.tolist() == [2, 2, 2, 0]


def test_si_scores_separate_inliers():
    s = correspondence_set(np.random.default_rng(4), n_inliers=40, n_outliers=300, noise=0.0005, lrf_noise=0.02)
    est = SearchOfInliersEstimator()
    est.diameter_ = 0.17
    sc = est.scores(s.src, s.dst, s.corr, s.model, s.scene)
    assert np.median(sc[s.inlier]) > 3 * np.median(sc[~s.inlier])
    cut = otsu_threshold(sc, bins=int(np.sqrt(len(sc)) + 0.5), value_range=(0.0, 1.0))
    sel = sc > cut
    assert s.inlier[sel].mean() > 0.5  # the Otsu set is mostly inliers (11 % in the input)


def test_model_to_scene_ratio_is_lowe_for_each_model_keypoint():
    from types import SimpleNamespace

    rng = np.random.default_rng(5)
    md, sd = rng.normal(size=(30, 8)), rng.normal(size=(50, 8))
    m, s, ratio = model_to_scene_ratios(SimpleNamespace(descriptors=md), SimpleNamespace(descriptors=sd))
    d = np.linalg.norm(md[:, None] - sd[None], axis=2)
    order = np.argsort(d, axis=1)
    assert m.tolist() == list(range(30)) and s.tolist() == order[:, 0].tolist()
    np.testing.assert_allclose(ratio, d[np.arange(30), order[:, 0]] / d[np.arange(30), order[:, 1]], rtol=1e-9)


def _correspondence_methods():
    from taskpose.estimators import estimator_class
    from taskpose.estimators.base import builtin_estimators
    from taskpose.estimators.stage import CorrespondenceEstimator

    return [n for n in builtin_estimators() if issubclass(estimator_class(n), CorrespondenceEstimator)]


@pytest.mark.parametrize("name", _correspondence_methods())
def test_verify_is_a_constructor_switch(name):
    from taskpose.estimators import get_estimator

    assert get_estimator(name).verify is True and get_estimator(name, verify=False).verify is False


def test_ransac_offers_the_second_structure_as_an_alternative():
    from taskpose.estimators.kabsch import ransac_rigid

    rng = np.random.default_rng(6)
    T1 = phi(np.array([0.0, 0.0, 0.5, 0.2, 0.1, 0.0]))
    T2 = T1 @ rotation_about([0, 0, 1], np.pi, np.zeros(3))  # the same part turned by half: a flip
    src = rng.uniform(-0.05, 0.05, size=(300, 3))
    dst = rng.uniform(-0.2, 0.2, size=(300, 3)) + [0, 0, 0.5]
    dst[:60] = src[:60] @ T1[:3, :3].T + T1[:3, 3]
    dst[60:100] = src[60:100] @ T2[:3, :3].T + T2[:3, 3]
    res = ransac_rigid(src, dst, 1e-3, max_iterations=20000, rng=0, confidence=None, keep=2)
    np.testing.assert_allclose(res.T, T1, atol=1e-6)
    assert any(np.abs(A - T2).max() < 1e-6 for A in res.alternatives)
    assert ransac_rigid(src, dst, 1e-3, max_iterations=500, rng=0).alternatives == ()
