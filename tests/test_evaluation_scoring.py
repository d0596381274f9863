"""Matching, per-image scores and aggregates on a small synthetic dataset."""
import numpy as np
import pytest
from scipy import stats

from _evaluation_fakes import LIMITS, AnalyticP, FakeDataset, FakeGt, FakeTarget, G1, bop_row, make_task, models
from taskpose.evaluation import metrics
from taskpose.evaluation.matching import match_estimates
from taskpose.results import Estimate, Results, read_bop_csv
from taskpose.evaluation.scoring import (EvaluationContext, best_fraction_mean, bootstrap_ci, score_results,
                                         summarize, symmetries_from_model_info)
from taskpose.se3 import phi


def displaced(T_gt, G, theta):
    return T_gt @ G @ phi(theta) @ np.linalg.inv(G)


def test_results_file_with_every_defect_is_counted(tmp_path):
    ds = FakeDataset(n_images=6)
    gt = ds.gt(1, 0)[0].T_sensor_model
    gt3 = ds.gt(1, 3)[0].T_sensor_model
    gt1 = ds.gt(1, 1)
    R = " ".join(f"{v:.9f}" for v in gt[:3, :3].ravel())
    lines = ["scene_id,im_id,obj_id,score,R,t,time",
             bop_row(1, 0, 1, 0.9, gt),                       # 2 matched
             bop_row(1, 0, 1, 0.9, gt),                       # 3 duplicate
             bop_row(1, 0, 1, 0.5, displaced(gt, G1, [0.001] * 6)),  # 4 extra (inst_count 1)
             bop_row(1, 0, 3, 0.9, gt),                       # 5 other object (3 is no target)
             bop_row(1, 0, 2, 0.9, gt),                       # 6 other object (2 is no target of image 0)
             bop_row(7, 0, 1, 0.9, gt),                       # 7 absent image (scene 7)
             bop_row(1, 99, 1, 0.9, gt),                      # 8 absent image
             f"1,3,1,0.8,{R},{' '.join(str(v) for v in gt3[:3, 3])},0.1",  # 9 t in metres
             f"1,3,1,0.8,{R}",                                # 10 wrong column count
             f"1,3,1,0.8,{' '.join(['0.5'] * 9)},1 2 300,0.1",  # 11 not a rotation
             f"1,3,1,nan,{R},1 2 300,0.1",                    # 12 NaN
             bop_row(1, 1, 2, 0.9, gt1[2].T_sensor_model),    # 13 matched (instance 2 of obj 2)
             bop_row(1, 1, 2, 0.8, gt1[2].T_sensor_model @ phi([0.001, 0, 0, 0, 0, 0])),  # 14 matched to inst 1
             ]
    path = tmp_path / "m.csv"
    path.write_text("\n".join(lines) + "\n")
    res = read_bop_csv(path)
    assert res.defect_counts() == {"columns": 1, "id": 0, "number": 0, "nan": 1, "rotation": 1, "t_units": 1,
                                   "parse": 0}
    ctx = EvaluationContext(ds, models=models())
    rows, counts = score_results(ctx, res)
    assert (counts.estimates, counts.duplicates, counts.extras, counts.other_objects, counts.absent_images) == \
        (9, 1, 1, 2, 2)
    assert counts.matched == 3
    n_slots = sum(t.inst_count for t in ds.targets())
    assert len(rows) == n_slots
    assert counts.missing == n_slots - 3
    r0 = [r for r in rows if (r["im_id"], r["obj_id"]) == (0, 1)][0]
    assert r0["status"] == "ok" and r0["row"] == 2 and r0["p"] == pytest.approx(AnalyticP.predict_proba(
        AnalyticP(LIMITS), np.zeros(6))[0])
    assert r0["adc_m"] == pytest.approx(0.0, abs=1e-9)
    # greedy by score: row 13 (score 0.9) takes the instance it equals; row 14 takes the one left
    r1 = sorted((r for r in rows if (r["im_id"], r["obj_id"]) == (1, 2)), key=lambda r: r["slot"])
    assert [(r["row"], r["gt_index"]) for r in r1] == [(13, 2), (14, 1)]
    # every row of image 3 was bad: the target counts as missing, p = 0
    r3 = [r for r in rows if (r["im_id"], r["obj_id"]) == (3, 1)][0]
    assert r3["status"] == "missing" and r3["p"] == 0.0


def test_displaced_estimates_score_p_of_theta_through_the_whole_chain():
    ds = FakeDataset(n_images=9, with_obj2=False)
    rng = np.random.default_rng(5)
    p = AnalyticP(LIMITS)
    ests, want = [], {}
    for k, target in enumerate(ds.targets()):
        theta = rng.uniform(-0.5, 0.5, 6) * (LIMITS[:, 1] - LIMITS[:, 0])
        T_gt = ds.gt(1, target.im_id)[0].T_sensor_model
        ests.append(Estimate(1, target.im_id, 1, 1.0, displaced(T_gt, G1, theta), 0.1, k + 2))
        want[target.im_id] = (theta, p.predict_proba(theta)[0], metrics.adc(displaced(T_gt, G1, theta), T_gt,
                                                                            ds.model_cloud(1).points))
    rows, _ = score_results(EvaluationContext(ds, models=models()), Results("x", "m", ests, []))
    for r in rows:
        theta, pk, adck = want[r["im_id"]]
        assert np.allclose([r[a] for a in ("tx", "ty", "tz", "rx", "ry", "rz")], theta, atol=1e-10)
        assert r["p"] == pytest.approx(pk, rel=1e-9)
        assert r["adc_m"] == pytest.approx(adck, rel=1e-9)
        assert np.isfinite(r["mssd_m"]) and np.isfinite(r["mspd_px"]) and r["mssd_m"] >= r["adc_m"]


def test_task_symmetry_gives_best_p():
    ds = FakeDataset(n_images=3, with_obj2=False)
    flip = phi([0, 0, 0, 0, 0, np.pi])
    ds._tasks["task1"] = make_task("task1", 1, G1, symmetries=[flip])
    T_gt = ds.gt(1, 0)[0].T_sensor_model
    T_est = T_gt @ G1 @ flip @ np.linalg.inv(G1)  # the other, equivalent grasp
    res = Results("x", "m", [Estimate(1, 0, 1, 1, T_est)], [])
    rows, _ = score_results(EvaluationContext(ds, models=models()), res)
    assert rows[0]["p"] == pytest.approx(AnalyticP(LIMITS).predict_proba(np.zeros(6))[0])


def test_bad_rows_and_failing_models_are_reported_not_fatal():
    ds = FakeDataset(n_images=3, with_obj2=False)

    class Broken:
        def predict_proba(self, theta):
            raise RuntimeError("model exploded")

    ctx = EvaluationContext(ds, models={"task1": Broken()})
    T_gt = ds.gt(1, 0)[0].T_sensor_model
    rows, _ = score_results(ctx, Results("x", "m", [Estimate(1, 0, 1, 1, T_gt), Estimate(1, 1, 1, 1, T_gt)], []))
    assert [r["status"] for r in rows] == ["error", "error", "missing"]
    assert "model exploded" in rows[0]["reason"]
    # a task without a loadable model: rows say so, ADC still computed
    ctx = EvaluationContext(ds)
    rows, _ = score_results(ctx, Results("x", "m", [Estimate(1, 0, 1, 1, T_gt)], []))
    assert rows[0]["status"] == "no_model" and "no model file" in rows[0]["reason"]
    assert rows[0]["adc_m"] == pytest.approx(0.0, abs=1e-12) and np.isnan(rows[0]["p"])


def test_matching_prefers_lower_error_among_equal_scores():
    T_a, T_b = np.eye(4), phi([0.1, 0, 0, 0, 0, 0])
    gts = [FakeGt(1, T_a), FakeGt(1, T_b)]
    target = FakeTarget(1, 0, 1, inst_count=2)
    ests = [Estimate(1, 0, 1, 0.5, T_b @ phi([0.001, 0, 0, 0, 0, 0]), row=1), Estimate(1, 0, 1, 0.9, T_a, row=2)]
    err = lambda e, g, o: float(np.linalg.norm(e[:3, 3] - g[:3, 3]))  # noqa: E731
    assignments, counts = match_estimates([target], ests, lambda s, i: gts, err)
    assert [(a.estimate.row, a.gt_index) for a in assignments] == [(2, 0), (1, 1)]
    assert counts.matched == 2 and counts.missing == 0


def test_aggregates_against_hand_computation():
    rows = []
    ps = [1.0, 0.95, 0.5, 0.0, 0.0, 0.92]
    adcs = [0.001, 0.002, 0.01, 0.05, np.nan, 0.003]
    for k, (p, adc) in enumerate(zip(ps, adcs)):
        rows.append({"method": "m", "task": "t", "setting": ("single", "multi", "occ")[k % 3],
                     "status": "missing" if np.isnan(adc) else "ok", "p": p, "adc_m": adc})
    summ = summarize(rows, n_boot=200, seed=3)
    by = {a["setting"]: a for a in summ}
    a = by["all"]
    assert a["avg_p"] == pytest.approx(np.mean(ps))
    assert a["share_p90"] == pytest.approx(3 / 6)
    finite = [x for x in adcs if np.isfinite(x)]
    assert a["avg_adc"] == pytest.approx(np.mean(finite))
    assert a["best25_adc"] == pytest.approx(np.mean(sorted(finite)[:2]))  # ceil(0.25 * 5) = 2
    assert a["n_missing"] == 1 and a["n"] == 6
    assert by["single"]["avg_p"] == pytest.approx(np.mean([ps[0], ps[3]]))
    assert by["multi"]["avg_p"] == pytest.approx(np.mean([ps[1], ps[4]]))
    paired = [(x, p) for x, p in zip(adcs, ps) if np.isfinite(x)]
    rho = stats.spearmanr(*np.array(paired).T).statistic
    assert a["spearman_rho"] == pytest.approx(rho)
    assert a["avg_p_lo"] <= a["avg_p"] <= a["avg_p_hi"]
    assert repr(summarize(rows, n_boot=200, seed=3)) == repr(summ)  # seeded (repr: NaN == NaN)


def test_bootstrap_ci_covers_the_mean():
    rng = np.random.default_rng(0)
    x = rng.normal(1.0, 1.0, 400)
    lo, hi = bootstrap_ci(x, lambda a: a.mean(axis=-1), n_boot=2000, seed=1)
    se = x.std(ddof=1) / np.sqrt(len(x))
    assert lo == pytest.approx(x.mean() - 1.96 * se, abs=0.3 * se)
    assert hi == pytest.approx(x.mean() + 1.96 * se, abs=0.3 * se)
    assert np.isnan(bootstrap_ci([1.0], np.mean)[0])
    assert best_fraction_mean([4, 3, 2, 1]) == 1.0


def test_symmetries_from_model_info():
    flip = phi([0, 0, 0.0, 0, 0, np.pi])
    syms = symmetries_from_model_info({"symmetries_discrete": flip[None]})
    assert syms.shape == (1, 4, 4) and np.allclose(syms[0], flip)
    cont = symmetries_from_model_info({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0.01, 0, 0]}]})
    assert len(cont) == int(np.ceil(np.pi / 0.01)) - 1
    # each one keeps the axis point (offset) fixed
    assert np.allclose(cont[:, :3, :3] @ [0.01, 0, 0] + cont[:, :3, 3], [0.01, 0, 0])
    assert symmetries_from_model_info({}).shape == (0, 4, 4)


def test_plain_bop_dataset_without_tasks_gets_bop_errors_per_object():
    ds = FakeDataset(n_images=6, with_obj2=False)
    ds._tasks = {}
    ds._targets = [FakeTarget(t.scene_id, t.im_id, t.obj_id, 1, None, None) for t in ds._targets]
    T = ds.gt(1, 0)[0].T_sensor_model
    res = Results("x", "m", [Estimate(1, 0, 1, 1, T @ phi([0.002, 0, 0, 0, 0, 0]))], [])
    rows, _ = score_results(EvaluationContext(ds), res)
    assert rows[0]["status"] == "no_task" and rows[0]["adc_m"] == pytest.approx(0.002)
    assert rows[0]["te_m"] == pytest.approx(0.002) and np.isnan(rows[0]["p"])
    summ = [a for a in summarize(rows, n_boot=10) if a["setting"] == "all"]
    assert [a["task"] for a in summ] == ["obj_1"]
    assert summ[0]["avg_adc"] == pytest.approx(0.002) and np.isnan(summ[0]["avg_p"])


def test_scored_theta_is_the_resolved_one_and_p_recomputes_from_the_row(tmp_path):
    ds = FakeDataset(n_images=6, seed=11)
    flip = phi([0, 0, 0, np.pi, 0, 0])
    ds._tasks["task1"] = make_task("task1", 1, symmetries=[flip])
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for t in ds.targets():
        if t.obj_id == 1:
            T = displaced(ds.gt(1, t.im_id)[0].T_sensor_model, G1, [0.001, 0, 0, 0.02, 0, 0])
            lines.append(bop_row(1, t.im_id, 1, 0.9, T @ G1 @ flip @ np.linalg.inv(G1) if t.im_id % 2 else T))
    path = tmp_path / "r.csv"
    path.write_text("\n".join(lines) + "\n")
    model = AnalyticP(LIMITS)
    rows, _ = score_results(EvaluationContext(ds, models={"task1": model, "task2": model}), read_bop_csv(path))
    mine = [r for r in rows if r["task"] == "task1"]
    assert [r["symmetry"] for r in mine] == [int(r["im_id"] % 2) for r in mine]
    for r in mine:
        theta = np.array([r[a] for a in ("tx", "ty", "tz", "rx", "ry", "rz")])
        assert abs(theta[3]) < 0.03  # the half turn is resolved away
        assert r["p"] == pytest.approx(model.predict_proba(theta[None])[0], rel=1e-12)


def test_a_model_of_another_task_version_is_noted(tmp_path):
    from taskpose.success import SuccessModel

    ds = FakeDataset(n_images=3, seed=12)
    rng = np.random.default_rng(0)
    theta = rng.uniform(LIMITS[:, 0], LIMITS[:, 1], size=(40, 6))
    path = tmp_path / "task1.npz"
    fitted = SuccessModel(bandwidth=[0.004] * 3 + [0.1] * 3, limits=LIMITS).fit(
        theta, (rng.random(40) < 0.5).astype(int), provenance={"task_sampling_sha256": "0" * 64})
    fitted.save(path)
    ds.task_model = lambda name: path
    ctx = EvaluationContext(ds)
    assert ctx.model("task1") is not None
    assert "fitted on another version of the task" in ctx.model_notes["task1"]
    fitted.metadata_["task_sampling_sha256"] = ds.tasks()["task1"].sampling_sha256
    fitted.save(path)
    ctx = EvaluationContext(ds)
    ctx.model("task1")
    assert "task1" not in ctx.model_notes
