import csv
import json

import numpy as np
import pytest

from taskpose.cli import main
from taskpose.sampling.log import read_log
from taskpose.success.synthetic import gaussian_success
from taskpose.sampling.validate import axis_grid, validate, write_validation
from taskpose.stats import clopper_pearson
from taskpose.tasks import load_task

TASK1 = load_task("task1")


def test_clopper_pearson_known_values():
    # 0 of 10: upper = 1 - 0.025**(1/10); 10 of 10 mirrors it
    assert clopper_pearson(0, 10) == pytest.approx((0.0, 1 - 0.025 ** 0.1), abs=1e-12)
    assert clopper_pearson(10, 10) == pytest.approx((0.025 ** 0.1, 1.0), abs=1e-12)
    assert clopper_pearson(5, 10) == pytest.approx((0.18708603, 0.81291397), abs=1e-7)
    # 1 of 1 at 95 %: lower bound is 0.025
    assert clopper_pearson(1, 1) == pytest.approx((0.025, 1.0), abs=1e-12)


def test_clopper_pearson_matches_statsmodels():
    proportion = pytest.importorskip("statsmodels.stats.proportion")
    s = np.array([0, 1, 3, 7, 15, 29, 30])
    lo, hi = clopper_pearson(s, 30)
    ref_lo, ref_hi = proportion.proportion_confint(s, 30, alpha=0.05, method="beta")
    np.testing.assert_allclose(lo, np.nan_to_num(ref_lo), atol=1e-10)
    np.testing.assert_allclose(hi, np.nan_to_num(ref_hi, nan=1.0), atol=1e-10)


def test_axis_grid_spans_the_limits_and_holds_zero():
    grid = axis_grid(TASK1.limits, 4)
    for (lo, hi), values in zip(TASK1.limits, grid):
        assert values[0] == lo and values[-1] == hi and 0.0 in values and np.all(np.diff(values) > 0)


class ExactModel:
    """The scripted cell's own p(θ): a model without estimation error."""

    def __init__(self, task):
        self.p = gaussian_success(task)

    def predict_proba(self, theta):
        return self.p(theta)


def test_validate_against_the_exact_model(tmp_path):
    model = ExactModel(TASK1)
    result = validate(TASK1, model, trials=30, points=5, setup="scripted", seed=2)
    n_points = sum(len(g) for g in axis_grid(TASK1.limits, 5))  # 5 per axis, and 0 where not among them
    assert len(result.rows) == n_points == 31
    assert all(r["trials"] == 30 for r in result.rows)
    for axis in ("tx", "ty", "tz", "rx", "ry", "rz"):
        assert result.summary[axis]["mae"] < 0.12
    assert result.summary["all"]["mae"] < 0.07
    assert result.summary["all"]["inside_share"] >= 0.85
    assert (result.setup_name, result.setup_version) == ("scripted", "1")  # the setup the attempts ran in
    paths = write_validation(result, tmp_path / "v", TASK1, model, seed=2)
    for key in ("csv", "summary", "attempts", "png", "pdf"):
        assert paths[key].stat().st_size > 0
    with open(paths["csv"]) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    assert len(rows) == n_points and float(rows[0]["ci_low"]) <= float(rows[0]["ci_high"])
    assert json.loads(paths["summary"].read_text())["summary"]["all"]["points"] == n_points
    assert read_log(paths["attempts"]).n_valid == n_points * 30
    assert "# setup: scripted\n" in paths["attempts"].read_text() and "# setup_version: 1\n" in paths["attempts"].read_text()


def test_validate_against_a_wrong_model_is_caught():
    class Always(ExactModel):
        def predict_proba(self, theta):
            return np.ones(len(theta))

    result = validate(TASK1, Always(TASK1), trials=10, points=3, setup="scripted")
    assert result.summary["all"]["mae"] > 0.4 and result.summary["all"]["inside_share"] < 0.6


def test_invalid_trials_are_rerun_until_each_point_has_its_trials():
    def flaky(rng):
        return "marker_not_seen" if rng.random() < 0.3 else "success"

    result = validate(TASK1, ExactModel(TASK1), trials=5, points=2, setup="scripted",
                      setup_options={"script": flaky})
    assert all(r["trials"] == 5 for r in result.rows) and sum(r["invalid"] for r in result.rows) > 0


def test_validate_command(tmp_path, capsys):
    import taskpose.success as success  # an ImportError here is a failure, not a skip
    rng = np.random.default_rng(0)
    theta = rng.uniform(TASK1.limits[:, 0], TASK1.limits[:, 1], (400, 6))
    y = (rng.random(400) < gaussian_success(TASK1)(theta)).astype(int)
    half = (TASK1.limits[:, 1] - TASK1.limits[:, 0]) / 2
    model = success.SuccessModel(bandwidth=0.3 * half, limits=TASK1.limits).fit(theta, y)
    model.save(tmp_path / "m.npz")
    out = tmp_path / "val"
    assert main(["validate", "--task", "task1", "--model", str(tmp_path / "m.npz"), "--trials", "4",
                 "--points", "3", "--setup", "scripted", "--workers", "1", "-o", str(out),
                 "--offaxis-points", "20", "--offaxis-trials", "2"]) == 0
    text = capsys.readouterr().out
    assert "MAE" in text and (out / "validation.png").exists() and (out / "validation.pdf").exists()
    # both measures by default: the off-axis points too
    assert "off-axis: 20 points" in text and (out / "offaxis.csv").exists() and (out / "offaxis.png").exists()
    written = json.loads((out / "summary.json").read_text())
    summary = written["summary"]
    worst = max(v["mae"] for k, v in summary.items() if k != "all")
    met = worst <= 0.1 and summary["all"]["inside_share"] >= 0.9
    assert written["goal"]["met"] == met and written["goal"]["max_mae"] == pytest.approx(worst)
    assert ("goal (MAE <= 0.1 on every axis, p inside at >= 90% of the points): "
            + ("met" if met else f"not met (largest axis MAE {worst:.3f})")) in text
    # the ess column is the model's own effective sample size at each grid point
    import csv

    from taskpose.success.diagnostics import effective_sample_size

    rows = list(csv.DictReader(line for line in (out / "validation.csv").open() if not line.startswith("#")))
    q = np.zeros((len(rows), 6))
    q[np.arange(len(rows)), ["tx ty tz rx ry rz".split().index(r["axis"]) for r in rows]] = \
        [float(r["value"]) for r in rows]
    np.testing.assert_allclose([float(r["ess"]) for r in rows], effective_sample_size(model, q), rtol=1e-12)
    assert main(["validate", "--task", "task1", "--model", str(tmp_path / "none.npz"), "--setup", "scripted",
                 "-o", str(out)]) == 2


def test_goal_verdict_fails_an_axis_without_points():
    from taskpose.stats import goal_verdict

    assert goal_verdict([0.05, 0.08], 0.95)["met"] and not goal_verdict([0.05, 0.12], 0.95)["met"]
    assert not goal_verdict([0.05, 0.08], 0.85)["met"]
    for order in ([float("nan"), 0.05], [0.05, float("nan")]):   # whatever the order
        assert not goal_verdict(order, 0.95)["met"]
