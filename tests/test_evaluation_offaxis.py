"""Held-out off-axis points (validation measure 2) on the scripted cell, whose success function is known:
the measures against values computed here from the attempt log, streams apart from sampling's, executed
θ̂s, resume, the command, and the evaluation's use of the file."""
import csv
import json
import math

import numpy as np
import pytest

import _evaluation_fakes as fakes
from taskpose.cli import main
from taskpose.errors import InputError
from taskpose.evaluation import benchmark as bench
from taskpose.evaluation.benchmark import evaluate
from taskpose.evaluation.report import render_report
from taskpose.evaluation.truth import write_executed
from taskpose.evaluation.offaxis import (BIN_MIN_POINTS, LOG_COLUMNS, centred_points, executed_points,
                                       measures_of_rows, offaxis_measures, read_offaxis, run_offaxis,
                                       write_offaxis_csv)
from taskpose.sampling.runner import design_theta
from taskpose.success.synthetic import gaussian_success
from taskpose.tasks import AXES, load_task

TASK1 = load_task("task1")
#: The scripted cell's success function: broad enough that p spreads over [0, 0.9] on the centred design.
TRUTH = gaussian_success(TASK1, width=0.9, peak=0.9)
OPTIONS = {"success": TRUTH}


class Exact:
    """The cell's own p(θ): a model without estimation error."""

    def predict_proba(self, theta):
        return TRUTH(np.asarray(theta, dtype=np.float64))


class Constant:
    def __init__(self, value):
        self.value = value

    def predict_proba(self, theta):
        return np.full(len(np.atleast_2d(theta)), float(self.value))


def _log_attempts(path):
    """(point, y) of every valid attempt of an off-axis log, read here with the csv module."""
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    rows = list(csv.DictReader(lines))
    assert tuple(rows[0].keys()) == LOG_COLUMNS
    return [(int(r["point"]), int(r["y"])) for r in rows if r["status"] == "valid"]


@pytest.fixture(scope="module")
def exact_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("offaxis")
    result = run_offaxis(TASK1, Exact(), out, points=150, trials=10, seed=4, setup="scripted", setup_options=OPTIONS,
                         progress=False)
    return out, result


def test_the_measures_are_those_of_the_attempts(exact_run):
    out, result = exact_run
    m = result.measures
    attempts = _log_attempts(out / "offaxis_attempts.csv")
    theta = np.array([[r[a] for a in AXES] for r in result.rows])
    p_point = TRUTH(theta)
    point, y = (np.array(v) for v in zip(*attempts))
    p = p_point[point]
    assert m["points"] == 150 and m["attempts"] == len(y) == 1500
    assert all(r["trials"] == 10 for r in result.rows)
    # Brier over every attempt, and the constant-rate baseline, from the log
    rbar = y.mean()
    assert m["rate"] == pytest.approx(rbar, abs=1e-15)
    assert m["brier"] == pytest.approx(np.mean((p - y) ** 2), rel=1e-12)
    assert m["brier_baseline"] == pytest.approx(np.mean((rbar - y) ** 2), rel=1e-12)
    rate = np.array([y[point == j].mean() for j in range(150)])
    assert m["mean_abs_error"] == pytest.approx(np.mean(np.abs(p_point - rate)), rel=1e-12)
    # the bins: tenths of p, brute force
    for b, rec in enumerate(m["bins"]):
        sel = (p_point >= b / 10) & ((p_point < (b + 1) / 10) if b < 9 else (p_point <= 1.0))
        assert rec["points"] == sel.sum() and rec["judged"] == (sel.sum() >= BIN_MIN_POINTS)
        if sel.any():
            assert rec["gap"] == pytest.approx(abs(p_point[sel].mean() - rate[sel].mean()), abs=1e-12)
    assert sum(b["judged"] for b in m["bins"]) >= 2  # the test exercises more than one judged bin
    # a perfect model: its Brier is the outcomes' own variance, mean p(1 - p), within its sampling error
    var = np.mean(p * (1 - p))
    se = math.sqrt(np.sum(p * (1 - p) * (1 - 2 * p) ** 2)) / len(p)
    assert abs(m["brier"] - var) < 4 * se
    assert m["brier"] < m["brier_baseline"]
    # its mean |p - rate| is the trials' scatter alone: near what a true p expects, and that is far from 0
    assert m["mean_abs_error_if_true"] > 0.05
    floor = np.array([offaxis_measures([q], [10], [0])["mean_abs_error_if_true"] for q in p_point])
    assert floor.mean() == pytest.approx(m["mean_abs_error_if_true"], rel=1e-12)
    excess = np.abs(p_point - rate) - floor       # mean 0 for a true p, point by point
    assert abs(excess.mean()) < 4 * excess.std(ddof=1) / math.sqrt(len(excess))
    # and it is calibrated: every judged bin within 4 standard errors of its mean rate
    for b in m["bins"]:
        if b["judged"]:
            assert b["gap"] < 4 * b["rate_se"] + 1e-9


def test_exact_identities_of_the_brier_score(exact_run):
    _, result = exact_run
    rows = result.rows
    n = np.array([r["trials"] for r in rows], dtype=float)
    s = np.array([r["successes"] for r in rows], dtype=float)
    rate = s / n
    # a model predicting each point's measured rate: Brier = the within-point variance, mean |p - rate| = 0
    oracle = measures_of_rows(rows, p=rate)
    assert oracle["brier"] == pytest.approx(np.sum(n * rate * (1 - rate)) / n.sum(), rel=1e-12)
    assert oracle["mean_abs_error"] == 0.0
    # a constant model at the pooled rate: exactly the baseline, skill 0
    rbar = s.sum() / n.sum()
    const = measures_of_rows(rows, p=np.full(len(rows), rbar))
    assert const["brier"] == pytest.approx(const["brier_baseline"], rel=1e-12) and abs(const["brier_skill"]) < 1e-12
    # any other constant is worse than the baseline
    assert measures_of_rows(rows, p=np.full(len(rows), rbar + 0.1))["brier"] > const["brier_baseline"]
    # what a model whose p is the truth expects of mean |p - rate|: E|K/n - p|, K ~ Binomial(n, p)
    assert offaxis_measures([0.3], [1], [0])["mean_abs_error_if_true"] == pytest.approx(2 * 0.3 * 0.7)
    assert offaxis_measures([0.5], [2], [1])["mean_abs_error_if_true"] == pytest.approx(0.25)
    assert offaxis_measures([0.0, 1.0], [10, 10], [0, 10])["mean_abs_error_if_true"] == 0.0
    # a point without a valid trial is left out, counted
    m = offaxis_measures([0.5, 0.2], [0, 4], [0, 1])
    assert m["points"] == 1 and m["points_without_trials"] == 1 and m["brier"] == pytest.approx(
        (1 * 0.8 ** 2 + 3 * 0.2 ** 2) / 4)


def test_the_file_reads_back_and_is_versioned(exact_run, tmp_path):
    out, result = exact_run
    rows, meta = read_offaxis(out / "offaxis.csv")
    assert meta["format"] == "taskpose-offaxis 1" and meta["sampling_sha256"] == TASK1.sampling_sha256
    assert [(r["trials"], r["successes"], r["p_model"]) for r in rows] == \
        [(r["trials"], r["successes"], r["p_model"]) for r in result.rows]
    assert measures_of_rows(rows)["brier"] == result.measures["brier"]
    summary = json.loads((out / "offaxis.json").read_text())
    assert summary["measures"]["brier"] == pytest.approx(result.measures["brier"])
    assert (out / "offaxis.png").stat().st_size > 0 and (out / "offaxis.pdf").stat().st_size > 0
    text = (out / "offaxis.csv").read_text()
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("# format: taskpose-offaxis 1", "# format: taskpose-offaxis 9"))
    with pytest.raises(InputError) as err:
        read_offaxis(bad)
    assert err.value.field == "format"
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("0,"))
    cells = lines[k].split(",")
    cells[10] = "11"  # more successes than trials
    bad.write_text("\n".join(lines[:k] + [",".join(cells)] + lines[k + 1:]) + "\n")
    with pytest.raises(InputError) as err:
        read_offaxis(bad)
    assert err.value.field == "successes" and err.value.row == k + 1


def test_the_points_are_held_out_from_sampling_and_do_not_depend_on_their_number():
    pts = centred_points(TASK1, 50, seed=3)
    again = centred_points(TASK1, 80, seed=3)
    assert [p.theta for p in pts] == [p.theta for p in again[:50]]
    assert {p.theta for p in pts}.isdisjoint(p.theta for p in centred_points(TASK1, 50, seed=4))
    # none is a displacement the centred sampling design draws with the same seed
    sampled = {design_theta(TASK1.limits, 3, k, "centred") for k in range(2000)}
    assert sampled.isdisjoint(p.theta for p in pts)
    theta = np.array([p.theta for p in pts])
    assert np.all((theta >= TASK1.limits[:, 0]) & (theta <= TASK1.limits[:, 1]))


def _executed(path):
    base = {"scene_id": 1, "im_id": 0, "obj_id": 1, "setting": "single", "symmetry": 0, "object_symmetry": 0,
            "invalid": 0, "ci_low": None, "ci_high": None}
    inside = dict(zip(AXES, [0.001, 0.0, 0.0, 0.01, 0.0, 0.0]))
    outside = dict(zip(AXES, [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]))
    rows = [{**base, "method": "a", "slot": 0, "task": "task1", **inside, "inside": 1, "executed": "yes",
             "trials": 4, "successes": 3, "rate": 0.75},
            {**base, "method": "a", "slot": 1, "task": "task1", **outside, "inside": 0, "executed": "yes",
             "trials": 4, "successes": 0, "rate": 0.0},
            {**base, "method": "b", "slot": 0, "task": "task1", **outside, "inside": 0, "executed": "assumed",
             "trials": 0, "successes": 0, "rate": 0.0},
            {**base, "method": "c", "slot": 0, "task": "task2", **inside, "inside": 1, "executed": "yes",
             "trials": 4, "successes": 4, "rate": 1.0}]
    write_executed(path, rows, {"trials": 4})
    return inside


def test_executed_estimates_inside_the_limits_are_points_too(tmp_path):
    inside = _executed(tmp_path / "executed.csv")
    pts, info = executed_points(TASK1, [tmp_path / "executed.csv", tmp_path], seed=0, start=7)
    assert [p.theta for p in pts] == [tuple(inside[a] for a in AXES)] and pts[0].index == 7
    assert info == {"files": ["executed.csv", "executed.csv"], "used": 1, "outside": 2, "not_executed": 2,
                    "duplicates": 1, "other_tasks": 2}
    result = run_offaxis(TASK1, Exact(), tmp_path / "o", points=6, trials=3, setup="scripted",
                         setup_options=OPTIONS, executed=tmp_path, progress=False, figure=False)
    assert [r["source"] for r in result.rows] == ["centred"] * 6 + ["executed"]
    assert result.rows[-1]["key"] == "executed:a/1/0/1/0" and result.rows[-1]["trials"] == 3
    assert set(result.measures["by_source"]) == {"centred", "executed"}


def test_a_killed_run_resumes_to_the_same_files(tmp_path):
    kw = dict(points=30, trials=4, seed=9, setup="scripted", setup_options=OPTIONS, progress=False, figure=False)
    ref = run_offaxis(TASK1, Exact(), tmp_path / "ref", **kw)
    assert ref.attempts_run == 120
    log_ref = (tmp_path / "ref" / "offaxis_attempts.csv").read_bytes()
    for k in (0, 37, 119):
        d = tmp_path / f"killed{k}"
        d.mkdir()
        lines = log_ref.split(b"\n")
        n_head = next(i for i, line in enumerate(lines) if line.startswith(b"job,")) + 1
        # what a kill leaves: the header, k whole rows and part of the next one
        (d / "offaxis_attempts.csv").write_bytes(b"\n".join(lines[:n_head + k]) + b"\n" + lines[n_head + k][:11])
        again = run_offaxis(TASK1, Exact(), d, **kw)
        assert again.attempts_run == 120 - k
        assert (d / "offaxis_attempts.csv").read_bytes() == log_ref
        assert (d / "offaxis.csv").read_bytes() == (tmp_path / "ref" / "offaxis.csv").read_bytes()
    # another model on the same folder replays every attempt and scores them with that model
    other = run_offaxis(TASK1, Constant(0.2), tmp_path / "ref", **kw)
    assert other.attempts_run == 0 and {r["p_model"] for r in other.rows} == {0.2}
    assert [r["successes"] for r in other.rows] == [r["successes"] for r in ref.rows]
    # a folder holding another run's attempts is refused, naming what differs
    with pytest.raises(InputError) as err:
        run_offaxis(TASK1, Exact(), tmp_path / "ref", **{**kw, "trials": 5})
    assert "trials" in str(err.value)


def test_the_validate_command_runs_the_offaxis_measure(tmp_path, capsys):
    from taskpose.success import BoundaryModel

    rng = np.random.default_rng(0)
    theta = rng.uniform(TASK1.limits[:, 0], TASK1.limits[:, 1], (300, 6))
    y = (rng.random(300) < gaussian_success(TASK1)(theta)).astype(int)
    BoundaryModel(limits=TASK1.limits, n_starts=1).fit(theta, y).save(tmp_path / "b.npz")
    out = tmp_path / "v"
    argv = ["validate", "--task", "task1", "--model", str(tmp_path / "b.npz"), "--measures", "offaxis",
            "--offaxis-points", "25", "--offaxis-trials", "2", "--setup", "scripted", "--workers", "1", "-o", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "off-axis: 25 points (25 centred), 50 attempts (50 run now)" in text and "Brier" in text
    assert not (out / "validation.csv").exists() and (out / "offaxis.png").exists()
    summary = json.loads((out / "offaxis.json").read_text())
    assert summary["model"].startswith("boundary") and summary["measures"]["attempts"] == 50
    assert main(argv) == 0 and "(0 run now)" in capsys.readouterr().out  # resumed: nothing left to run
    assert main(argv[:5] + ["--measures", "bogus", "-o", str(out)]) == 2
    assert main(argv[:5] + ["--measures", "controlled", "--executed", str(tmp_path), "-o", str(out)]) == 2


def test_evaluate_scores_the_offaxis_points_with_its_task_model(tmp_path):
    ds = fakes.FakeDataset(n_images=6, seed=3)
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for t in ds.targets():
        g = [g for g in ds.gt(1, t.im_id) if g.obj_id == t.obj_id][0]
        lines.append(fakes.bop_row(1, t.im_id, t.obj_id, 0.9, g.T_sensor_model))
    res = tmp_path / "m.csv"
    res.write_text("\n".join(lines) + "\n")
    task = ds.tasks()["task1"]
    rng = np.random.default_rng(5)
    theta = rng.uniform(-0.5, 0.5, (60, 6)) * (fakes.LIMITS[:, 1] - fakes.LIMITS[:, 0]) * 0.5
    n = np.full(60, 10)
    s = rng.integers(0, 11, 60)
    rows = [{"point": j, "source": "centred", "key": f"centred:{j}", **dict(zip(AXES, theta[j])), "trials": int(n[j]),
             "successes": int(s[j]), "invalid": 0, "rate": s[j] / n[j], "ci_low": math.nan, "ci_high": math.nan,
             "p_model": 0.5} for j in range(60)]
    path = write_offaxis_csv(tmp_path / "off.csv", rows, {"task": "task1", "sampling_sha256": task.sampling_sha256})
    out = tmp_path / "out"
    doc = evaluate(ds, [res], out, models=fakes.models(), n_boot=20, figures=False, progress=False,
                   offaxis={"task1": path})
    p = fakes.models()["task1"].predict_proba(theta)  # the scoring model's p, not the file's 0.5
    got = doc["offaxis"]["task1"]
    assert got["brier"] == pytest.approx(np.sum(s * (1 - p) ** 2 + (n - s) * p ** 2) / n.sum(), rel=1e-12)
    assert got["mean_abs_error"] == pytest.approx(np.mean(np.abs(p - s / n)), rel=1e-12)
    assert got["paper"] is None  # a model given as an object: nothing to compare with
    drawn = bench._offaxis_figure(got, "task1", tmp_path / "figures" / "offaxis_task1")  # what evaluate draws
    assert all(p.stat().st_size > 0 for p in drawn)
    html = render_report(out)
    assert "Task models against held-out off-axis points" in html and f"{got['brier']:.4f}" in html
