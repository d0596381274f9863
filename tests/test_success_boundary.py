"""BoundaryModel (issue 17): against known synthetic success functions and the paper's estimator."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from taskpose.errors import InputError
from taskpose.sampling.procedure import sample_displacement
from taskpose.success import BoundaryModel, SuccessModel
from taskpose.success import boundary as bd
from taskpose.success.synthetic import region_success
from taskpose.tasks import limit_units

LIM = np.tile([-1.0, 1.0], (6, 1))


shape = region_success  # the study's shapes (scripts/study_validation.py) over the box ±1


def draw(p, n, rng):
    theta = np.array([sample_displacement(LIM, rng, "centred") for _ in range(n)])
    return theta, (rng.random(n) < p(theta)).astype(np.int8)


def axis_grid(points=9):
    g = np.linspace(-1, 1, points)
    q = np.zeros((6 * points, 6))
    for k in range(6):
        q[points * k:points * (k + 1), k] = g
    return q


def fast_model(**kw):
    opts = dict(limits=LIM, faces=12, stars=1, n_starts=1, max_iter=300, limit_trials=0.0, random_state=0)
    opts.update(kw)
    return BoundaryModel(**opts)


@pytest.fixture(scope="module")
def ellipsoid_fit():
    p = shape("ellipsoid", [0.75] * 6, 0.05)
    rng = np.random.default_rng(11)
    theta, y = draw(p, 1200, rng)
    return p, fast_model().fit(theta, y, provenance={"task": "synthetic", "task_sampling_sha256": "ab" * 32}), rng


STEEP = {"product steep": ("product", [0.85] * 6, 0.05), "ellipsoid steep": ("ellipsoid", [0.75] * 6, 0.05)}
SOFT = {"ellipsoid soft": ("ellipsoid", [1.0] * 6, 0.15),
        "few-axes soft": ("ellipsoid", [3.0, 0.6, 0.8, 3.0, 3.0, 0.6], 0.2)}
SLOW = {"few-axes steep": ("ellipsoid", [3.0, 0.45, 3.0, 3.0, 3.0, 0.45], 0.05),
        "product soft": ("product", [0.6] * 6, 0.15)}


def _errors(name, spec, n=1200, seed=5):
    p = shape(*spec)
    rng = np.random.default_rng(seed)
    theta, y = draw(p, n, rng)
    q = np.vstack([draw(p, 3000, rng)[0], axis_grid()])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        nw = SuccessModel(limits=LIM).fit(theta, y)
        e_nw = np.mean(np.abs(nw.predict_proba(q) - p(q)))
    e_b = np.mean(np.abs(fast_model().fit(theta, y).predict_proba(q) - p(q)))
    return e_b, e_nw


@pytest.mark.parametrize("name", sorted(STEEP))
def test_steep_shapes_beat_the_paper_estimator(name):
    e_b, e_nw = _errors(name, STEEP[name])
    assert e_b < 0.8 * e_nw, (name, e_b, e_nw)


@pytest.mark.parametrize("name", sorted(SOFT))
def test_soft_shapes_no_worse_than_the_paper_estimator(name):
    e_b, e_nw = _errors(name, SOFT[name])
    assert e_b <= e_nw + 0.01, (name, e_b, e_nw)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SLOW))
def test_more_shapes(name):
    e_b, e_nw = _errors(name, SLOW[name])
    if "steep" in name:
        assert e_b < e_nw, (name, e_b, e_nw)
    else:
        assert e_b <= e_nw + 0.01, (name, e_b, e_nw)


def test_calibrated_on_held_out_draws(ellipsoid_fit):
    p, model, rng = ellipsoid_fit
    theta, y = draw(p, 6000, rng)
    ph = model.predict_proba(theta)
    edges = np.linspace(0, 1, 11)
    idx = np.clip(np.digitize(ph, edges) - 1, 0, 9)
    checked = 0
    for b in range(10):
        m = idx == b
        if m.sum() >= 60:
            checked += 1
            rate = y[m].mean()
            tol = 0.05 + 2.0 * np.sqrt(max(rate * (1 - rate), 0.01) / m.sum())
            assert abs(ph[m].mean() - rate) <= tol, (b, ph[m].mean(), rate, m.sum())
    assert checked >= 3
    assert abs(ph.mean() - y.mean()) <= 0.02


def test_canonical_grasp_and_limits(ellipsoid_fit):
    _, model, _ = ellipsoid_fit
    assert model.predict_proba(np.zeros((1, 6)))[0] >= 0.95
    out = np.zeros((3, 6))
    out[0, 0], out[1, 4], out[2] = 1.0001, -1.01, 2.0
    assert np.all(model.predict_proba(out) == 0.0)
    before = set(vars(model))
    p, why = model.predict_proba(np.r_[out, np.zeros((1, 6))], return_diagnostics=True)
    assert why == {"outside": 3} and p[3] >= 0.95 and set(vars(model)) == before  # the model is not changed
    q = np.random.default_rng(0).uniform(-1, 1, (500, 6))
    p = model.predict_proba(q)
    assert np.all((p >= 0) & (p <= 1))


def test_star_shaped_about_the_canonical_grasp(ellipsoid_fit):
    """p(t·v) does not rise with t by more than the faces' margin 1 − σ(min α); stars are monotone per axis."""
    _, model, _ = ellipsoid_fit
    rng = np.random.default_rng(1)
    slack = float(model.faces * (1.0 - 1.0 / (1.0 + np.exp(-model.alpha_.min()))) if model.faces else 0.0)
    t = np.linspace(0, 1, 60)
    for _ in range(30):
        v = rng.uniform(-1, 1, 6)
        p = model.predict_proba(t[:, None] * v[None, :])
        assert np.all(np.diff(p) <= slack + 1e-12)
    star_only = BoundaryModel(limits=LIM, faces=0, stars=1)
    star_only._set_params(np.concatenate([np.log(rng.uniform(0.3, 1.5, 12)), [np.log(1.5)], [np.log(0.1)], [5.0]]))
    star_only.limits_ = LIM
    for _ in range(30):
        base = rng.uniform(-0.5, 0.5, 6)
        k = rng.integers(6)
        q = np.repeat(base[None], 40, axis=0)
        q[:, k] = np.sign(base[k]) * np.linspace(abs(base[k]), 1, 40)
        assert np.all(np.diff(star_only.predict_proba(q)) <= 1e-12)


@pytest.mark.parametrize("faces,stars", [(3, 0), (0, 1), (4, 2)])
def test_objective_gradient_matches_finite_differences(faces, stars):
    rng = np.random.default_rng(3)
    lim = LIM.copy()
    lim[2] = [-0.5, 2.0]
    theta = rng.uniform(-1, 1, (200, 6))
    theta[:3] = 0.0
    theta[5, 2] = 0.0
    y = (rng.random(200) < 0.5).astype(float)
    wt = np.ones(200)
    wt[:5] = 7.0
    u = limit_units(theta, lim)
    lay = bd._Layout(faces, stars)
    x = bd._start(lay, rng, first=False) + rng.normal(0, 0.1, lay.n)
    f, g = bd._objective(x, lay, u, y, wt, 1e-2)
    num = approx_fprime(x, lambda z: bd._objective(z, lay, u, y, wt, 1e-2)[0], 1e-6)
    assert np.max(np.abs(g - num)) <= 1e-5 * max(1.0, np.max(np.abs(g)))


def test_save_load_round_trip(ellipsoid_fit, tmp_path):
    _, model, _ = ellipsoid_fit
    path = tmp_path / "m.npz"
    model.save(path)
    with np.load(path, allow_pickle=False) as z:
        assert "theta" not in z.files
    back = BoundaryModel.load(path)
    q = np.random.default_rng(2).uniform(-1, 1, (300, 6))
    assert np.array_equal(back.predict_proba(q), model.predict_proba(q))
    assert back.metadata_["task_sampling_sha256"] == "ab" * 32
    assert back.metadata_["format"] == bd.FORMAT and back.p0_ == model.p0_
    assert np.array_equal(back.limits_, model.limits_)


def test_load_rejects_other_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        BoundaryModel.load(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable taskpose model"):
        BoundaryModel.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("taskpose.success_model"), format_version=np.array(1), params=np.zeros(3),
             structure=np.array([0, 0]), limits=LIM, metadata=np.array("{}"))
    with pytest.raises(InputError, match="format"):
        BoundaryModel.load(other)


def test_fit_checks_its_input():
    with pytest.raises(RuntimeError, match="not fitted"):
        BoundaryModel(limits=LIM).predict_proba(np.zeros((1, 6)))
    theta = np.zeros((10, 6))
    with pytest.raises(InputError, match="both outcomes"):
        BoundaryModel(limits=LIM).fit(theta, np.ones(10))
    with pytest.raises(InputError):
        BoundaryModel(limits=LIM, faces=0, stars=0).fit(theta, np.r_[np.ones(5), np.zeros(5)])
    with pytest.raises(InputError):
        BoundaryModel(limits=LIM, penalty=-1.0).fit(theta, np.r_[np.ones(5), np.zeros(5)])


def test_limit_trials_pull_the_single_axis_limits_down():
    """With the paper's definition of the limits (the task always fails there), p at each single-axis limit is low."""
    p = shape("ellipsoid", [3.0, 0.5, 3.0, 3.0, 3.0, 0.5], 0.05)      # succeeds up to the tx limit in the truth
    rng = np.random.default_rng(4)
    theta, y = draw(p, 800, rng)
    at_limits = np.zeros((12, 6))
    for k in range(6):
        at_limits[2 * k, k], at_limits[2 * k + 1, k] = -1.0, 1.0
    with_lim = fast_model(limit_trials=10.0, stars=0).fit(theta, y)
    without = fast_model(limit_trials=0.0, stars=0).fit(theta, y)
    assert with_lim.fit_info_["limit_points"] == 12 and without.fit_info_["limit_points"] == 0
    assert with_lim.predict_proba(at_limits).max() < 0.31     # the 95 % upper bound of 0 successes in 10
    assert without.predict_proba(at_limits).max() > with_lim.predict_proba(at_limits).max()
