"""The success model against independent references (paper Sec. 3.1, eqs. prob_grasp and G6D)."""
import json
import os
import warnings

import numpy as np
import pytest

from taskpose.errors import InputError
from taskpose.success import SuccessModel, kernel
from taskpose.success.diagnostics import (calibration_table, effective_sample_size, loo_brier_score,
                                          summary)
from taskpose.tasks import AXES, load_task

PI = np.pi


# ----------------------------------------------------------------------------- brute-force reference

def ref_weights(query, theta, h):
    """Eq. G6D by brute force: every rotation summed over many 2π copies (NumPy, float64)."""
    copies = int(4 + 1.5 * np.max(h[3:]))
    d = theta[None, :, :] - query[:, None, :]
    w = np.exp(-0.5 * (d[..., :3] / h[:3]) ** 2).prod(axis=-1)
    for k in range(3, 6):
        w = w * sum(np.exp(-0.5 * ((d[..., k] + 2 * PI * j) / h[k]) ** 2) for j in range(-copies, copies + 1))
    return w


def ref_predict(query, theta, y, h):
    w = ref_weights(query, theta, h)
    return (w * y).sum(axis=1) / w.sum(axis=1)


def ref_loo(theta, y, h):
    w = ref_weights(theta, theta, h)
    np.fill_diagonal(w, 0.0)
    p = (w * y).sum(axis=1) / w.sum(axis=1)
    pc = np.clip(p, 1e-12, 1 - 1e-12)
    return p, float(np.sum(np.where(y == 1, np.log(pc), np.log1p(-pc))))


def random_data(rng, n, rot_range=PI):
    theta = np.column_stack([rng.uniform(-0.01, 0.01, (n, 3)), rng.uniform(-rot_range, rot_range, (n, 3))])
    y = (rng.random(n) < 0.5 + 0.4 * np.cos(theta[:, 5])).astype(int)
    return theta, y


FULL = np.array([[-0.01, 0.01]] * 3 + [[-PI, PI]] * 3)
BANDWIDTHS = [
    np.array([0.002, 0.003, 0.004, 0.3, 0.5, 0.8]),      # WRAP near the seam
    np.array([0.002, 0.003, 0.004, 1.5, 3.0, 5.0]),      # WRAP and FOURIER
    np.array([0.004, 0.01, 0.03, 0.2, 9.0, 20.0]),       # CONST rotations
    np.array([0.002, 0.003, 0.004, 0.26, 1.2, 1.99]),    # separable copies up to ±2
    np.array([0.002, 0.003, 0.004, 0.12, 0.5, 1.1]),     # one rotation too narrow to separate
]
# the vectorised wrapped kernel's form for each (see kernel._wrap_axis): ±1 separable, ±13 by exponentials,
# ±2 by exponentials, ±2 separable, ±2 by exponentials
FORMS = [2, 0, 3, 1, 3]


def seam_data(rng, n):
    """Rotations within 0.6 rad of ±π on both sides: most pairs straddle the seam."""
    theta, y = random_data(rng, n)
    side = np.where(rng.random((n, 3)) < 0.5, -1.0, 1.0)
    theta[:, 3:] = side * (PI - rng.uniform(0.0, 0.6, (n, 3)))
    return theta, y


@pytest.mark.parametrize("h,form", list(zip(BANDWIDTHS, FORMS)))
@pytest.mark.parametrize("data", [random_data, seam_data])
def test_predict_and_loo_match_brute_force(h, form, data):
    rng = np.random.default_rng(1)
    theta, y = data(rng, 400)
    modes = kernel.plan_axes(h, np.ptp(theta, axis=0))
    assert kernel._wrapped_args(theta, h, modes)[-1] == form
    model = SuccessModel(bandwidth=h, limits=FULL).fit(theta, y)
    query = data(rng, 300)[0]
    np.testing.assert_allclose(model.predict_proba(query), ref_predict(query, theta, y, h), rtol=1e-9, atol=0)
    p_ref, ll_ref = ref_loo(theta, y, h)
    np.testing.assert_allclose(model.loo_proba(), p_ref, rtol=1e-9, atol=0)
    assert model.loo_log_likelihood() == pytest.approx(ll_ref, rel=1e-9)


def test_plain_fast_path_matches_brute_force():
    # small rotation range: every axis on the vectorised PLAIN kernel
    rng = np.random.default_rng(2)
    theta, y = random_data(rng, 500, rot_range=0.05)
    h = np.array([0.002, 0.003, 0.004, 0.01, 0.02, 0.03])
    assert np.all(kernel.plan_axes(h, np.ptp(theta, axis=0)) == kernel.PLAIN)
    model = SuccessModel(bandwidth=h, limits=FULL).fit(theta, y)
    query = random_data(rng, 200, rot_range=0.05)[0]
    np.testing.assert_allclose(model.predict_proba(query), ref_predict(query, theta, y, h), rtol=1e-9)
    p_ref, ll_ref = ref_loo(theta, y, h)
    assert model.loo_log_likelihood() == pytest.approx(ll_ref, rel=1e-9)


@pytest.mark.parametrize("h", [BANDWIDTHS[0], BANDWIDTHS[1], BANDWIDTHS[3], np.array([0.002, 0.003, 0.004, 0.01, 0.02, 0.03])])
def test_loo_gradient_matches_finite_differences(h):
    rng = np.random.default_rng(3)
    theta, y = random_data(rng, 200, rot_range=PI if h[3] > 0.1 else 0.05)
    model = SuccessModel(bandwidth=h, limits=FULL).fit(theta, y)
    _, grad, *_ = model._loo_terms(h)
    eps = 1e-6
    for k in range(6):
        up, dn = h.copy(), h.copy()
        up[k] *= np.exp(eps)
        dn[k] *= np.exp(-eps)
        fd = (ref_loo(theta, y, up)[1] - ref_loo(theta, y, dn)[1]) / (2 * eps)
        assert grad[k] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_wrapped_gaussian_forms_agree_at_the_switch():
    d = np.linspace(-PI, PI, 101)
    for h in (kernel.H_FOURIER, kernel.H_CONST):
        lo = kernel.wrapped_gaussian(d, h * (1 - 1e-9))
        hi = kernel.wrapped_gaussian(d, h * (1 + 1e-9))
        direct = sum(np.exp(-0.5 * ((d + 2 * PI * j) / h) ** 2) for j in range(-40, 41))
        scale_lo = direct if h == kernel.H_FOURIER else direct * np.sqrt(2 * PI) / h
        np.testing.assert_allclose(lo, scale_lo, rtol=1e-8)
        np.testing.assert_allclose(hi, direct * np.sqrt(2 * PI) / h, rtol=1e-8)


def test_matches_statsmodels_kernelreg_far_from_the_seam():
    from statsmodels.nonparametric.kernel_regression import KernelReg

    rng = np.random.default_rng(4)
    theta, y = random_data(rng, 300, rot_range=0.3)
    h = np.array([0.003, 0.004, 0.005, 0.08, 0.1, 0.12])
    query = random_data(rng, 100, rot_range=0.3)[0]
    ours = SuccessModel(bandwidth=h, limits=FULL).fit(theta, y).predict_proba(query)
    kr = KernelReg(y.astype(float), theta, var_type="cccccc", reg_type="lc", bw=h)
    theirs = kr.fit(query)[0]
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12)


# ----------------------------------------------------------------------------- local cut-off

def test_local_cutoff_equals_exact_with_a_wide_radius_and_stays_close_at_6():
    rng = np.random.default_rng(5)
    lim = load_task("task3").limits
    theta = rng.uniform(lim[:, 0], lim[:, 1], (3000, 6))
    y = (rng.random(3000) < 0.5).astype(int)
    order = np.argsort(1 - y, kind="stable")
    ts, npos = theta[order], int(y.sum())
    h = (lim[:, 1] - lim[:, 0]) * np.array([0.05, 0.08, 0.1, 0.2, 0.3, 0.06])
    exact = kernel.loo_sums(ts, npos, h)[0]
    wide = kernel.loo_sums_local(ts, npos, h, radius=40.0)
    np.testing.assert_allclose(wide, exact, rtol=1e-10, atol=1e-300)
    near = kernel.loo_sums_local(ts, npos, h, radius=6.0)
    p_exact = exact[:, 0] / (exact[:, 0] + exact[:, 7])
    p_near = near[:, 0] / (near[:, 0] + near[:, 7])
    assert np.max(np.abs(p_near - p_exact)) < 1e-3
    q = rng.uniform(lim[:, 0], lim[:, 1], (500, 6))
    pe = kernel.predict_sums(q, ts, npos, h)
    pl = kernel.predict_sums_local(q, ts, npos, h, radius=40.0)
    np.testing.assert_allclose(pl, pe, rtol=1e-10)


def test_radius_for_budget_is_the_gaussian_tail_by_quadrature():
    from scipy.integrate import quad

    for dims, budget in ((6, 1e-3), (2, 1e-3), (6, 1e-5)):
        r = kernel.radius_for_budget(budget, dims)
        # kernel mass beyond r / within r for a uniform density: radial integrals of ρ^(d-1) exp(-ρ²/2)
        out = quad(lambda s: s ** (dims - 1) * np.exp(-0.5 * s * s), r, np.inf)[0]
        inside = quad(lambda s: s ** (dims - 1) * np.exp(-0.5 * s * s), 0, r)[0]
        assert out / inside == pytest.approx(budget, rel=1e-6)
    assert kernel.radius_for_budget(1e-3) == pytest.approx(4.739, abs=1e-3)


def test_local_cutoff_drops_about_its_budget_on_uniform_samples():
    # dense uniform samples around a query: the measured dropped share of kernel mass is the 6-D tail
    rng = np.random.default_rng(20)
    h = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])          # rotations within ±0.9 rad: no copies
    theta = rng.uniform(-9, 9, (400_000, 6)) * h
    q = rng.uniform(-0.3, 0.3, (40, 6)) * h
    r = kernel.radius_for_budget(1e-3)
    local = kernel.predict_sums_local(q, theta, 200_000, h, r)
    exact = kernel.predict_sums(q, theta, 200_000, h)
    share = 1 - (local[:, 0] + local[:, 1]) / (exact[:, 0] + exact[:, 1])
    print("dropped share", share.mean(), share.max())
    assert 0.5e-3 < share.mean() < 1.5e-3


def test_local_model_reports_the_cutoff_effect():
    rng = np.random.default_rng(6)
    lim = load_task("task3").limits
    theta = rng.uniform(lim[:, 0], lim[:, 1], (2000, 6))
    y = (np.abs(theta[:, 1]) < 0.003).astype(int)
    h = (lim[:, 1] - lim[:, 0]) * 0.1
    model = SuccessModel(bandwidth=h, limits=lim, neighbors="local", random_state=0).fit(theta, y)
    eff = model.cutoff_effect_
    assert eff["radius"] == pytest.approx(kernel.radius_for_budget(1e-5)) and eff["budget"] == 1e-3
    # the tail bounds the dropped share where the samples' density is locally uniform; with 2,000
    # samples in 6-D a query sees a handful of neighbours, so single queries scatter around it
    assert eff["max_abs_dp"] <= eff["max_dropped_share"] and eff["mean_dropped_share"] <= 1e-4
    assert eff["max_abs_dp"] <= 1e-3 and eff["n_checked"] == 500
    exact = SuccessModel(bandwidth=h, limits=lim, neighbors="exact").fit(theta, y)
    q = rng.uniform(lim[:, 0], lim[:, 1], (300, 6))
    assert np.max(np.abs(model.predict_proba(q) - exact.predict_proba(q))) <= 1e-3


# ----------------------------------------------------------------------------- recovering p

def logistic_disc(theta, lim, axes, radius=0.9, softness=0.05, scale=0.45):
    centre = lim.mean(axis=1)
    width = lim[:, 1] - lim[:, 0]
    r = np.sqrt(sum(((theta[:, a] - centre[a]) / (scale * width[a])) ** 2 for a in axes))
    return 1.0 / (1.0 + np.exp((r - radius) / softness))


def grid_in(lim, per_axis):
    axes = [lo + (np.arange(per_axis) + 0.5) * (hi - lo) / per_axis for lo, hi in lim]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 6)


def _irrelevant_axes_fit(seed, one_se=True):
    lim = load_task("task3").limits
    rng = np.random.default_rng(seed)
    theta = rng.uniform(lim[:, 0], lim[:, 1], (3300, 6))
    truth = lambda t: logistic_disc(t, lim, (1, 5))  # noqa: E731  ty and rz decide
    y = (rng.random(3300) < truth(theta)).astype(int)
    model = SuccessModel(limits=lim, neighbors="exact", one_se=one_se).fit(theta, y)
    grid = grid_in(lim, 5)
    mae = float(np.mean(np.abs(model.predict_proba(grid) - truth(grid))))
    return model, mae, model.bandwidth_ / (lim[:, 1] - lim[:, 0])


@pytest.mark.parametrize("seed", [7, 8, 9])
def test_irrelevant_axes_get_bandwidths_beyond_their_range_and_p_is_recovered(seed):
    model, mae, rel = _irrelevant_axes_fit(seed)
    print(f"seed {seed}: MAE {mae:.4f}; bandwidth / range {np.round(rel, 3)}")
    assert mae < 0.05
    assert np.all(rel[[1, 5]] < 0.1)
    assert np.all(rel[[0, 2, 3, 4]] >= 1.0)          # the bound: at least the range
    rule = model.fit_info_["one_se"]
    assert sorted(rule["smoothed"]) == ["rx", "ry", "tx", "tz"]
    assert model.fit_info_["searched"] and model.fit_info_["n_iter"] > 0


@pytest.mark.slow
def test_irrelevant_axes_over_six_seeds():
    # Measured (seeds 7..12): the default rule smooths all four irrelevant axes in 5 of 6 seeds; in
    # seed 11 the data prefer tx at 0.58 x its range by 1.5 nats (1.07 SE), where "widen" takes it
    # to 2.1 x. MAE 0.039, 0.043, 0.046, 0.055, 0.028, 0.031 (the same without the rule).
    full, maes = 0, []
    for seed in range(7, 13):
        _, mae, rel = _irrelevant_axes_fit(seed)
        full += bool(np.all(rel[[0, 2, 3, 4]] >= 1.0))
        assert np.all(rel[[0, 2, 3, 4]] >= 0.4)
        maes.append(mae)
        _, _, rel_w = _irrelevant_axes_fit(seed, one_se="widen")
        assert np.all(rel_w[[0, 2, 3, 4]] >= 1.0)
    print("MAE per seed", np.round(maes, 4), "all four >= range in", full, "of 6")
    assert full >= 5
    assert np.mean(maes) < 0.05


def test_one_se_rule_losses_match_brute_force():
    # the recorded paired loss and standard error of each axis, recomputed from the brute-force LOO terms
    rng = np.random.default_rng(19)
    lim = load_task("task3").limits
    theta = rng.uniform(lim[:, 0], lim[:, 1], (400, 6))
    y = (rng.random(400) < logistic_disc(theta, lim, (1, 5), softness=0.1)).astype(int)
    model = SuccessModel(limits=lim, neighbors="exact").fit(theta, y)
    rule = model.fit_info_["one_se"]
    h_best = np.array(rule["joint_bandwidth"])
    p_best, _ = ref_loo(theta, y, h_best)

    def terms(p):
        pc = np.clip(p, 1e-12, 1 - 1e-12)
        return np.where(y == 1, np.log(pc), np.log1p(-pc))

    smoothed = []
    flat = model._flat()
    for step in rule["steps"]:
        for tried in step["tried"]:
            h = h_best.copy()
            for a in smoothed + [tried["axis"]]:
                h[AXES.index(a)] = flat[AXES.index(a)]
            diff = terms(p_best) - terms(ref_loo(theta, y, h)[0])
            assert tried["loss"] == pytest.approx(diff.sum(), rel=1e-6, abs=1e-9)
            assert tried["se"] == pytest.approx(np.sqrt(400) * diff.std(ddof=1), rel=1e-6, abs=1e-9)
        assert step["accepted"] == (step["loss"] <= step["se"])
        if step["accepted"]:
            smoothed.append(step["axis"])
    assert rule["smoothed"] == smoothed
    for a in smoothed:
        assert model.bandwidth_[AXES.index(a)] == flat[AXES.index(a)]
    # the final model stays within one SE of the joint optimum, and never below it by more
    assert model.fit_info_["objective"] >= rule["joint_objective"] - max([s["se"] for s in rule["steps"]] + [0])
    off = SuccessModel(limits=lim, neighbors="exact", one_se=False).fit(theta, y)
    assert off.fit_info_["one_se"] is None
    np.testing.assert_allclose(off.bandwidth_, h_best, rtol=1e-9)


def _six_d_error(n, seed):
    lim = load_task("task3").limits
    rng = np.random.default_rng(seed)
    truth = lambda t: logistic_disc(t, lim, range(6), radius=1.2, softness=0.1)  # noqa: E731
    theta = rng.uniform(lim[:, 0], lim[:, 1], (n, 6))
    y = (rng.random(n) < truth(theta)).astype(int)
    model = SuccessModel(limits=lim, neighbors="exact").fit(theta, y)
    q = rng.uniform(lim[:, 0], lim[:, 1], (4000, 6))
    return float(np.mean(np.abs(model.predict_proba(q) - truth(q))))


def test_error_falls_with_n_in_6d():
    e1, e2 = _six_d_error(1000, 8), _six_d_error(3300, 8)
    print(f"6-D MAE: N=1000 {e1:.4f}, N=3300 {e2:.4f}")
    assert e2 < e1


@pytest.mark.slow
def test_error_falls_with_n_in_6d_up_to_10000():
    errors = [_six_d_error(n, 9) for n in (1000, 3300, 10000)]
    print("6-D MAE at N = 1000, 3300, 10000:", np.round(errors, 4))
    assert errors[0] > errors[1] > errors[2]


def test_wrap_around_recovers_one_region_across_the_seam():
    rng = np.random.default_rng(10)
    n = 600
    theta = np.zeros((n, 6))
    theta[:, 5] = rng.uniform(-PI, PI, n)
    truth = lambda rz: 1.0 / (1.0 + np.exp((np.abs(np.angle(np.exp(1j * (rz - PI)))) - 0.8) / 0.1))  # noqa: E731
    y = (rng.random(n) < truth(theta[:, 5])).astype(int)
    lim = np.zeros((6, 2))
    lim[5] = [-PI, PI]
    model = SuccessModel(limits=lim).fit(theta, y)
    rz = np.array([-PI, -PI + 0.05, -PI + 0.3, PI - 0.3, PI - 0.05, PI, 0.0, 1.5, -1.5])
    q = np.zeros((rz.size, 6))
    q[:, 5] = rz
    p = model.predict_proba(q)
    assert np.all(p[:6] > 0.8), p
    assert np.all(p[6:] < 0.1), p
    assert p[0] == pytest.approx(p[5], abs=1e-9)       # -π and π are the same rotation
    assert p[1] == pytest.approx(p[4], abs=0.05)       # symmetric across the seam
    # without the copies the region would split: p at the seam would fall towards the far side
    assert model.bandwidth_[5] < 1.0


# ----------------------------------------------------------------------------- limits, underflow, diagnostics

def test_zero_outside_limits_and_where_weights_underflow():
    rng = np.random.default_rng(11)
    lim = load_task("task3").limits
    theta = rng.uniform(lim[:, 0] * 0.5, lim[:, 1] * 0.5, (200, 6))
    y = np.arange(200) % 2
    h = (lim[:, 1] - lim[:, 0]) * 0.002
    model = SuccessModel(bandwidth=h, limits=lim).fit(theta, y)
    q = np.zeros((3, 6))
    q[0, 0] = lim[0, 1] * 1.01       # outside
    q[1] = lim[:, 1] * 0.99          # inside, far from every sample at this tiny bandwidth
    q[2] = theta[0]
    before = dict(vars(model))
    with pytest.warns(RuntimeWarning, match="underflow"):
        p, why = model.predict_proba(q, return_diagnostics=True)
    assert p[0] == 0 and p[1] == 0 and p[2] == pytest.approx(y[0])
    assert why == {"outside": 1, "underflow": 1}
    assert vars(model).keys() == before.keys()  # prediction leaves the model as it was
    with pytest.warns(RuntimeWarning, match="underflow"):
        assert np.array_equal(model.predict_proba(q), p)


def test_bounding_box_limits_are_announced():
    rng = np.random.default_rng(12)
    theta = rng.uniform(-0.01, 0.01, (100, 6))
    y = np.arange(100) % 2
    with pytest.warns(UserWarning, match="bounding box"):
        model = SuccessModel(bandwidth=0.005).fit(theta, y)
    assert model.limits_from_data_ and model.metadata_["limits_from_data"]
    np.testing.assert_allclose(model.limits_[:, 0], theta.min(axis=0))


def test_diagnostics_against_direct_formulas():
    rng = np.random.default_rng(13)
    theta, y = random_data(rng, 300, rot_range=0.2)
    h = np.array([0.004, 0.004, 0.004, 0.1, 0.1, 0.1])
    model = SuccessModel(bandwidth=h, limits=FULL).fit(theta, y)
    p_ref, _ = ref_loo(theta, y, h)
    assert loo_brier_score(model) == pytest.approx(np.mean((p_ref - y) ** 2), rel=1e-9)
    table = calibration_table(model, 5)
    assert table.count.sum() == 300
    ok = table.count > 0
    assert np.all((table.mean_predicted[ok] >= table.edges[:-1][ok]) & (table.mean_predicted[ok] <= table.edges[1:][ok]))
    q = random_data(rng, 20, rot_range=0.2)[0]
    w = ref_weights(q, theta, h)
    np.testing.assert_allclose(effective_sample_size(model, q), w.sum(1) ** 2 / (w ** 2).sum(1), rtol=1e-9)
    # flat kernel: every sample counts fully
    flat = SuccessModel(bandwidth=[1e3, 1e3, 1e3, 50, 50, 50], limits=FULL).fit(theta, y)
    assert effective_sample_size(flat, q) == pytest.approx(np.full(20, 300.0), rel=1e-6)
    s = summary(model)
    assert s["loo_brier"] == pytest.approx(loo_brier_score(model))


# ----------------------------------------------------------------------------- files

def fitted(rng=None):
    rng = np.random.default_rng(14 if rng is None else rng)
    theta, y = random_data(rng, 150, rot_range=0.2)
    return SuccessModel(bandwidth=[0.004, 0.004, 0.004, 0.1, 0.1, 0.1], limits=FULL).fit(
        theta, y, provenance={"task": "task3", "seed": 4, "sample_sha256": "ab" * 32})


def test_save_load_round_trip(tmp_path):
    model = fitted()
    path = tmp_path / "m.npz"
    model.save(path)
    again = SuccessModel.load(path)
    q = random_data(np.random.default_rng(15), 50, rot_range=0.2)[0]
    np.testing.assert_array_equal(again.predict_proba(q), model.predict_proba(q))
    np.testing.assert_array_equal(again.bandwidth_, model.bandwidth_)
    for key in ("sample_sha256", "task", "seed", "taskpose_version", "created", "n_samples", "task_sha256",
                "setup", "simulator_version"):
        assert key in again.metadata_
    assert again.metadata_["task"] == "task3" and again.metadata_["n_samples"] == 150
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]      # no temporary left behind
    with np.load(path, allow_pickle=False) as z:                 # readable without pickles
        assert json.loads(str(z["metadata"]))["format"] == "taskpose.success_model"


def _rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    for k, v in list(arrays.items()):
        if v is None:
            del arrays[k]
    np.savez(path, **arrays)


@pytest.mark.parametrize("change,match", [
    (dict(format=np.array("someone.else")), "format"),
    (dict(format_version=np.array(99)), "version"),
    (dict(theta=np.zeros((150, 5))), "expected Nx6"),
    (dict(y=np.full(150, 2)), "0 or 1"),
    (dict(bandwidth=np.array([0.1, 0.1, 0.1, 0.1, 0.1, -1.0])), "positive"),
    (dict(metadata=np.array("{not json")), "JSON"),
    (dict(limits=None), "missing"),
])
def test_load_rejects_foreign_and_damaged_files(tmp_path, change, match):
    path = tmp_path / "m.npz"
    fitted().save(path)
    _rewrite(path, **change)
    with pytest.raises(InputError, match=match):
        SuccessModel.load(path)


def test_load_rejects_garbage(tmp_path):
    path = tmp_path / "m.npz"
    path.write_bytes(b"this is not a zip file")
    with pytest.raises(InputError, match="not a readable taskpose model"):
        SuccessModel.load(path)
    fitted().save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])       # truncated
    with pytest.raises(InputError):
        SuccessModel.load(path)
    with pytest.raises(InputError, match="not found"):
        SuccessModel.load(tmp_path / "missing.npz")


# ----------------------------------------------------------------------------- bad input

GOOD = np.random.default_rng(16).uniform(-0.01, 0.01, (20, 6))
LABELS = np.arange(20) % 2


@pytest.mark.parametrize("theta,y,kwargs,match", [
    (np.where(np.arange(120).reshape(20, 6) == 13, np.nan, GOOD), LABELS, {}, r"row 2: field 'ty'.*not finite"),
    (np.where(np.arange(120).reshape(20, 6) == 5, np.inf, GOOD), LABELS, {}, "not finite"),
    (GOOD[:, :5], LABELS, {}, r"shape \(N, 6\)"),
    (GOOD, LABELS[:19], {}, "shape"),
    (GOOD, np.where(np.arange(20) == 3, 2, LABELS), {}, r"row 3: field 'y'.*0 or 1"),
    (GOOD[:1], LABELS[:1], {}, "at least 2"),
    (GOOD, np.ones(20), {}, "both outcomes"),
    (GOOD, LABELS, {"bandwidth": [0.1, 0.1, 0, 0.1, 0.1, 0.1]}, r"bandwidth.tz.*positive"),
    (GOOD, LABELS, {"bandwidth": -1.0}, "positive"),
    (GOOD, LABELS, {"bandwidth": [0.1, 0.1]}, "6 values"),
    (GOOD, LABELS, {"limits": np.zeros((6, 3))}, r"\(6, 2\)"),
])
def test_bad_input_is_a_clear_error(theta, y, kwargs, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InputError, match=match):
            SuccessModel(**kwargs).fit(theta, y)


def test_unfitted_model_says_so():
    with pytest.raises(RuntimeError, match="not fitted"):
        SuccessModel().predict_proba(np.zeros((1, 6)))


def test_local_cutoff_with_wrapped_rotations_matches_exact():
    # the grid's scalar branch (WRAP and FOURIER axes) against the exact vectorised kernels
    rng = np.random.default_rng(17)
    theta, y = random_data(rng, 1500)
    order = np.argsort(1 - y, kind="stable")
    ts, npos = theta[order], int(y.sum())
    for h in (np.array([0.002, 0.003, 0.004, 0.5, 1.0, 3.0]), np.array([0.002, 0.003, 0.004, 0.5, 0.3, 12.0])):
        # the two forms differ by constant factors per axis, which cancel in p and ∂p/∂log h
        exact = _p_and_dp(kernel.loo_sums(ts, npos, h)[0])
        wide = _p_and_dp(kernel.loo_sums_local(ts, npos, h, radius=40.0))
        np.testing.assert_allclose(wide[0], exact[0], rtol=1e-9)
        np.testing.assert_allclose(wide[1], exact[1], rtol=1e-7, atol=1e-12)
        q = random_data(rng, 200)[0]
        a = kernel.predict_sums_local(q, ts, npos, h, radius=40.0)
        b = kernel.predict_sums(q, ts, npos, h)
        np.testing.assert_allclose(a[:, 0] / (a[:, 0] + a[:, 1]), b[:, 0] / (b[:, 0] + b[:, 1]), rtol=1e-9)


def _p_and_dp(sums):
    b = sums[:, 0] + sums[:, 7]
    p = sums[:, 0] / b
    return p, (sums[:, 1:7] - p[:, None] * (sums[:, 1:7] + sums[:, 8:14])) / b[:, None]


@pytest.mark.parametrize("neighbors", ["exact", "local"])
def test_loo_subsample_scales_the_chosen_terms(neighbors):
    rng = np.random.default_rng(18)
    theta, y = random_data(rng, 300, rot_range=0.2)
    h = np.array([0.004, 0.004, 0.004, 0.1, 0.1, 0.1])
    model = SuccessModel(bandwidth=h, limits=FULL, neighbors=neighbors, radius=40.0, loo_subsample=120,
                         random_state=1).fit(theta, y)
    p_ref, _ = ref_loo(theta, y, h)
    rows = model._loo_rows
    pc = np.clip(p_ref[rows], 1e-12, 1 - 1e-12)
    expected = 300 / 120 * np.sum(np.where(y[rows] == 1, np.log(pc), np.log1p(-pc)))
    assert model.fit_info_["objective"] == pytest.approx(expected, rel=1e-9)
    assert model.fit_info_["loo_rows"] == 120


@pytest.mark.parametrize("env,expect", [({}, "host"), ({"TASKPOSE_VECTOR_WIDTH": "256"}, None),
                                        ({"NUMBA_CPU_FEATURES": "+avx2"}, "+avx2")])
def test_full_width_vectors_only_where_the_cpu_has_them_and_the_user_did_not_choose(env, expect):
    import subprocess
    import sys

    import llvmlite.binding as ll

    base = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "TASKPOSE_VECTOR_WIDTH")}
    out = subprocess.run([sys.executable, "-c", "import os, taskpose.runtime as r; r.configure_process(); "
                          "print(os.environ.get('NUMBA_CPU_FEATURES'))"],
                         env={**base, **env}, capture_output=True, text=True, check=True).stdout.strip()
    if expect == "host":
        host = ll.get_host_cpu_features()
        assert out == (host.flatten() + ",-prefer-256-bit" if host.get("avx512f") else "None")
    else:
        assert out == str(expect)
