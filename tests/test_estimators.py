"""The estimators: registry contract, rigid fits, each grouping method against truth, determinism."""
import numpy as np
import pytest

from estimator_synth import adc, correspondence_set
from taskpose.estimators import (Estimator, PoseEstimate, available_estimators, estimator_class, get_estimator,
                                 register_estimator)
from taskpose.errors import InputError
from taskpose.estimators.geometric_consistency import gc_clusters
from taskpose.estimators.kabsch import ransac_rigid, rigid_fit, rigid_fit_batch
from taskpose.estimators.search_of_inliers import otsu_threshold
from taskpose.estimators.spectral import principal_eigenvector, rigidity_affinity, spectral_select
from taskpose.se3 import is_rigid, phi

GROUPING = ["ransac", "hg", "st", "gc", "si"]
BUILTIN = ["ransac", "nnsr", "hg", "st", "gc", "si", "ppf", "fpfh", "c2f"]


# ----------------------------------------------------------------------------- registry
def test_registry_names():
    assert set(BUILTIN) <= set(available_estimators())


@pytest.mark.parametrize("name", BUILTIN)
def test_registry_contract_without_fitting(name):
    est = get_estimator(name)
    assert isinstance(est, Estimator)
    params = est.get_params()
    assert params and all(hasattr(est, k) for k in params)
    # keyword-only constructor that stores: rebuilding from the params gives the same params
    assert type(est)(**params).get_params() == params
    assert est.__doc__ and len(est.__doc__) > 200  # names its source and departures
    with pytest.raises(RuntimeError, match="not fitted"):
        est.estimate(None)
    with pytest.raises(TypeError):
        type(est)(1)


def test_module_colon_class_and_registration():
    cls = estimator_class("taskpose.estimators.ransac:RansacEstimator")
    assert cls is estimator_class("ransac")

    class Fixed(Estimator):
        def __init__(self, *, seed=None):
            self.seed = seed

    register_estimator("fixed-test", Fixed)
    assert "fixed-test" in available_estimators()
    assert isinstance(get_estimator("fixed-test"), Fixed)
    with pytest.raises(InputError, match="unknown estimator"):
        get_estimator("nope")
    with pytest.raises(InputError, match="cannot import"):
        get_estimator("no_such_module_xyz:Thing")
    with pytest.raises(InputError, match="bad parameters"):
        get_estimator("gc", not_a_parameter=1)


def test_entry_point_plugins_are_listed(monkeypatch):
    from importlib import metadata

    from taskpose.estimators import base

    ep = metadata.EntryPoint("myplugin", "taskpose.estimators.nnsr:NnsrEstimator", base.ENTRY_POINT_GROUP)
    monkeypatch.setattr(base, "_entry_points", lambda: {"myplugin": ep})
    assert "myplugin" in available_estimators()
    assert estimator_class("myplugin").__name__ == "NnsrEstimator"


# ----------------------------------------------------------------------------- rigid fits
def test_rigid_fit_recovers_transform_and_avoids_reflection():
    rng = np.random.default_rng(1)
    T = phi(np.array([0.1, -0.2, 0.5, 1.0, -2.0, 0.5]))
    src = rng.normal(size=(50, 3))
    np.testing.assert_allclose(rigid_fit(src, src @ T[:3, :3].T + T[:3, 3]), T, atol=1e-12)
    mirrored = src * np.array([1, 1, -1])  # the best orthogonal map is a reflection: must stay a rotation
    assert is_rigid(rigid_fit(src, mirrored))
    batch = rigid_fit_batch(np.stack([src[:3], src[3:6]]), np.stack([src[:3], src[3:6] + 1.0]))
    np.testing.assert_allclose(batch[1][:3, 3], 1.0, atol=1e-12)


def test_weighted_fit_ignores_zero_weights():
    rng = np.random.default_rng(2)
    T = phi(np.array([0.0, 0.1, 0.2, 0.3, 0.2, 0.1]))
    src = rng.normal(size=(20, 3))
    dst = src @ T[:3, :3].T + T[:3, 3]
    dst[:5] += 10.0
    w = np.r_[np.zeros(5), np.ones(15)]
    np.testing.assert_allclose(rigid_fit(src, dst, w), T, atol=1e-10)


def test_ransac_with_70_percent_outliers():
    rng = np.random.default_rng(3)
    T = phi(np.array([0.3, 0.0, 0.6, -0.4, 0.9, 0.2]))
    src = rng.uniform(-0.05, 0.05, size=(200, 3))
    dst = src @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=1e-4, size=(200, 3))
    dst[:140] = rng.uniform(-0.2, 0.2, size=(140, 3))
    res = ransac_rigid(src, dst, 1e-3, max_iterations=3000, rng=0)
    assert res.inliers[140:].all() and not res.inliers[:140].any()
    np.testing.assert_allclose(res.T, T, atol=1e-3)


# ----------------------------------------------------------------------------- method pieces
def test_rigidity_affinity_is_eq_rigid():
    src = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0.0]])
    dst = np.array([[0, 0, 0], [0, 1.25, 0], [0, 0, 2.0]])   # pair (0,1): 1 vs 1.25; (0,2): 2 vs 2
    M = rigidity_affinity(src, dst, descriptor_similarity=np.array([0.5, 0.6, 0.7]), min_affinity=0.5)
    assert np.isclose(M[0, 1], 0.8) and np.isclose(M[1, 0], 0.8)
    assert np.isclose(M[0, 2], 1.0)
    np.testing.assert_allclose(np.diag(M), [0.5, 0.6, 0.7])
    d12m, d12s = np.sqrt(5), np.sqrt(1.25 ** 2 + 4)
    assert np.isclose(M[1, 2], min(d12m / d12s, d12s / d12m))
    assert rigidity_affinity(src, dst, min_affinity=0.85)[0, 1] == 0.0


def test_principal_eigenvector_matches_eigh():
    rng = np.random.default_rng(4)
    A = rng.uniform(0, 1, size=(40, 40))
    M = (A + A.T).astype(np.float32)
    w, V = np.linalg.eigh(M.astype(np.float64))
    np.testing.assert_allclose(principal_eigenvector(M), np.abs(V[:, -1]), atol=1e-5)


def test_spectral_select_removes_conflicts():
    M = np.ones((4, 4), dtype=np.float32)
    M[0, 3] = M[3, 0] = 0.0                       # 3 is incompatible with 0
    v = np.array([0.9, 0.5, 0.4, 0.8])
    scene = np.array([0, 1, 1, 2])                # 1 and 2 share a scene point
    model = np.array([0, 1, 2, 3])
    assert spectral_select(M, v, scene, model).tolist() == [0, 1]


def test_otsu_matches_brute_force():
    rng = np.random.default_rng(5)
    x = np.r_[rng.normal(0.2, 0.03, 300), rng.normal(0.7, 0.05, 100)]
    thr = otsu_threshold(x, bins=256)
    edges = np.linspace(x.min(), x.max(), 257)
    def between(t):
        a, b = x[x <= t], x[x > t]
        return len(a) * len(b) * (a.mean() - b.mean()) ** 2 if len(a) and len(b) else -1
    best = max(edges[1:-1], key=between)
    assert abs(thr - best) <= 2 * (edges[1] - edges[0])
    assert 0.2 < thr < 0.7  # between the two modes


def _gc_reference(src, dst, size, threshold):
    taken, clusters = np.zeros(len(src), bool), []
    for i in range(len(src)):
        if taken[i]:
            continue
        members = [i]
        for j in range(len(src)):
            if j != i and not taken[j] and all(
                    abs(np.linalg.norm(dst[k] - dst[j]) - np.linalg.norm(src[k] - src[j])) <= size for k in members):
                members.append(j)
        if len(members) > threshold:
            taken[members] = True
            clusters.append(sorted(members))
    return clusters


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gc_clusters_match_a_plain_reference(seed):
    s = correspondence_set(np.random.default_rng(seed), n_inliers=25, n_outliers=40)
    got = [c.tolist() for c in gc_clusters(s.src, s.dst, 0.004, 3)]
    assert got == _gc_reference(s.src, s.dst, 0.004, 3)


# ----------------------------------------------------------------------------- grouping on known truth
DIAMETER = 0.17  # of the synthetic object: a 0.1 m cube of keypoints


def _group(name, s, **params):
    est = get_estimator(name, **params)
    est.diameter_ = DIAMETER
    return est.group(s.src, s.dst, s.corr, s.model, s.scene)


@pytest.mark.parametrize("name", GROUPING)
def test_grouping_finds_the_pose_in_most_trials(name):
    ok = 0
    for trial in range(8):
        s = correspondence_set(np.random.default_rng(100 + trial), n_inliers=50, n_outliers=200, noise=0.001,
                               lrf_noise=0.03)
        T, score, _ = _group(name, s)
        ok += T is not None and adc(T, s.T, s.model.keypoints) < 0.05 * DIAMETER
    assert ok >= 7


def test_nnsr_finds_the_pose_when_distinctiveness_separates():
    ok = 0
    for trial in range(8):
        s = correspondence_set(np.random.default_rng(200 + trial), n_inliers=50, n_outliers=200, noise=0.001)
        ratio = np.where(s.inlier, 0.3 + 0.4 * np.random.default_rng(trial).random(len(s.inlier)), 0.9)
        s.corr = type(s.corr)(s.corr.scene, s.corr.model, s.corr.distance, ratio)
        T, _, ex = _group("nnsr", s)
        assert ex["n_selected"] == 50
        ok += adc(T, s.T, s.model.keypoints) < 0.05 * DIAMETER
    assert ok == 8


@pytest.mark.parametrize("name", GROUPING + ["nnsr"])
def test_scene_without_the_object_scores_low(name):
    with_obj, without = [], []
    for trial in range(4):
        rng = np.random.default_rng(300 + trial)
        with_obj.append(_group(name, correspondence_set(rng, n_inliers=50, n_outliers=150, noise=0.001))[1])
        without.append(_group(name, correspondence_set(rng, n_inliers=0, n_outliers=200, noise=0.001))[1])
    assert max(without) < 0.5 * min(with_obj)


@pytest.mark.parametrize("name", GROUPING + ["nnsr"])
def test_deterministic_with_a_seed(name):
    s = correspondence_set(np.random.default_rng(7), n_inliers=30, n_outliers=150, noise=0.001)
    T1, sc1, _ = _group(name, s, seed=11)
    T2, sc2, _ = _group(name, s, seed=11)
    assert sc1 == sc2 and np.array_equal(T1, T2)


def test_pose_estimate_failed():
    r = PoseEstimate.failed("no depth", 0.1)
    assert not r.ok and r.T_sensor_model is None and r.failure == "no depth"
