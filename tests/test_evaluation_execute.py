"""The executed truth: each estimate's θ̂ run in a cell whose outcome is a known function of θ."""
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import _evaluation_fakes as fakes
from taskpose.errors import InputError
from taskpose.evaluation.execute import LOG_COLUMNS, execute, plan_execution
from taskpose.results import read_results
from taskpose.evaluation.truth import read_executed
from taskpose.se3 import invert, phi

CELL = "execute_cells:box_cell"
TESTS = Path(__file__).parent


def _write_results(path, ds, estimate):
    """A results file with ``estimate(k, T_gt, task) -> T_est or None`` for object 1 of every image."""
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for t in ds.targets():
        if t.obj_id != 1:
            continue
        T_gt = ds.gt(t.scene_id, t.im_id)[0].T_sensor_model
        T = estimate(t.im_id, T_gt, ds.tasks()["task1"])
        if T is not None:
            lines.append(fakes.bop_row(t.scene_id, t.im_id, 1, 1.0, T))
    path.write_text("\n".join(lines) + "\n")
    return path


def _displaced(T_gt, task, theta):
    """The estimate whose grasp residual is θ: T_gt · G · Φ(θ) · G⁻¹."""
    G = task.T_model_grasp
    return T_gt @ G @ phi(theta) @ invert(G)


def _attempts(log):
    with open(log, newline="") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


def _task1_only(ds):
    ds._targets = [t for t in ds._targets if t.obj_id == 1]
    return ds


def test_ground_truth_executes_at_the_canonical_grasp_and_succeeds(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=6, seed=1))
    res = _write_results(tmp_path / "gt.csv", ds, lambda k, T, task: T)
    out = execute(ds, [("truth", res)], tmp_path / "ex", trials=5, setup=CELL, progress=False)
    rows = out.rows
    assert len(rows) == 6 and {r["executed"] for r in rows} == {"yes"}
    assert all(r["trials"] == 5 and r["successes"] == 5 and r["rate"] == 1.0 for r in rows)
    # exact Clopper-Pearson bound of 5/5: (α/2)^(1/n)
    assert rows[0]["ci_low"] == pytest.approx(0.025 ** (1 / 5), rel=1e-9) and rows[0]["ci_high"] == 1.0
    attempts = _attempts(out.log)
    assert len(attempts) == 30
    assert max(abs(float(a[ax])) for a in attempts for ax in ("tx", "ty", "tz", "rx", "ry", "rz")) < 1e-9
    assert out.attempts_run == 30 and out.attempts_per_second > 0
    assert read_executed(out.executed) == read_executed(out.executed)  # the file reads back
    assert [r["rate"] for r in read_executed(out.executed)] == [1.0] * 6


def test_a_displaced_estimate_runs_at_exactly_its_theta_and_fails_beyond_the_limits(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=6, seed=2))
    inside = np.array([0.002, -0.001, 0.001, 0.05, -0.03, 0.04])
    beyond = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])   # rz limit 0.2 rad
    thetas = {k: (inside if k % 2 == 0 else beyond) for k in range(6)}
    res = _write_results(tmp_path / "m.csv", ds, lambda k, T, task: _displaced(T, task, thetas[k]))
    out = execute(ds, [res], tmp_path / "ex", trials=3, setup=CELL, progress=False)
    by_im = {r["im_id"]: r for r in out.rows}
    for k, r in by_im.items():
        np.testing.assert_allclose([r[a] for a in ("tx", "ty", "tz", "rx", "ry", "rz")], thetas[k], atol=2e-6)
        assert r["inside"] == int(k % 2 == 0) and r["executed"] == "yes"
        assert r["rate"] == (1.0 if k % 2 == 0 else 0.0)
    for a in _attempts(out.log):  # every attempt logged at the row's θ̂
        k = int(a["im_id"])
        np.testing.assert_allclose([float(a[ax]) for ax in ("tx", "ty", "tz", "rx", "ry", "rz")],
                                   [by_im[k][ax] for ax in ("tx", "ty", "tz", "rx", "ry", "rz")], atol=0, rtol=0)


def test_a_symmetric_flip_runs_the_resolved_grasp(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=3, seed=3))
    flip = phi([0, 0, 0, 0, 0, np.pi])  # half turn about the grasp's z: the same task
    ds._tasks["task1"] = fakes.make_task("task1", 1, symmetries=[flip])
    small = np.array([0.001, 0.0, 0.0, 0.0, 0.02, 0.0])
    res = _write_results(tmp_path / "f.csv", ds, lambda k, T, task: _displaced(T, task, small) @ (
        task.T_model_grasp @ flip @ invert(task.T_model_grasp)))
    out = execute(ds, [res], tmp_path / "ex", trials=2, setup=CELL, progress=False)
    for r in out.rows:
        assert r["symmetry"] == 1 and r["inside"] == 1 and r["rate"] == 1.0
        # θ̂ resolved: S⁻¹ Φ(small) S with S a half turn about z flips the signs of x and y components
        np.testing.assert_allclose([r[a] for a in ("tx", "ty", "tz", "rx", "ry", "rz")],
                                   [-0.001, 0, 0, 0, -0.02, 0], atol=2e-6)


def test_missing_estimates_and_the_outside_cap(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=9, seed=4))
    beyond = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    res = _write_results(tmp_path / "m.csv", ds,
                         lambda k, T, task: None if k < 3 else _displaced(T, task, beyond))
    planned = plan_execution(ds, [read_results(res)], outside=2, seed=0)
    assert [r.executed for r in planned].count("missing") == 3
    assert [r.executed for r in planned].count("yes") == 2 and [r.executed for r in planned].count("assumed") == 4
    out = execute(ds, [res], tmp_path / "ex", trials=2, outside=2, setup=CELL, progress=False)
    assert {r["executed"] for r in out.rows} == {"missing", "yes", "assumed"}
    assert all(r["rate"] == 0.0 for r in out.rows)
    assert sum(r["trials"] for r in out.rows) == 4 and len(_attempts(out.log)) == 4


def test_row_seeds_do_not_depend_on_the_other_results(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=4, seed=5))
    a = _write_results(tmp_path / "a.csv", ds, lambda k, T, task: T)
    b = _write_results(tmp_path / "b.csv", ds, lambda k, T, task: _displaced(T, task, [0.001] * 3 + [0.01] * 3))
    alone = plan_execution(ds, [read_results(a, method="a")], seed=7)
    both = plan_execution(ds, [read_results(b, method="b"), read_results(a, method="a")], seed=7)
    assert [r.seed for r in alone] == [r.seed for r in both if r.method == "a"]
    assert len({r.seed for r in both}) == len(both)


def test_bad_input_is_refused_before_any_attempt(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=3, seed=6))
    other = tmp_path / "other.csv"
    other.write_text("scene_id,im_id,obj_id,score,R,t,time\n"
                     + fakes.bop_row(99, 0, 1, 1.0, fakes.random_pose(np.random.default_rng(0))) + "\n")
    with pytest.raises(InputError, match="another dataset"):
        execute(ds, [other], tmp_path / "ex1", trials=1, setup=CELL, progress=False)
    assert not (tmp_path / "ex1" / "executions.csv").exists()
    res = _write_results(tmp_path / "gt.csv", ds, lambda k, T, task: T)
    with pytest.raises(InputError, match="cannot build the cell of task task1.*no robot cell"):
        execute(ds, [res], tmp_path / "ex2", trials=1, setup="execute_cells:no_cell", progress=False)
    assert not (tmp_path / "ex2" / "executions.csv").exists()
    execute(ds, [res], tmp_path / "ex3", trials=2, setup=CELL, progress=False)
    with pytest.raises(InputError, match="trials: '2' there, '3' now"):
        execute(ds, [res], tmp_path / "ex3", trials=3, setup=CELL, progress=False)


_CHILD = """
import sys
sys.path.insert(0, {tests!r})
import _evaluation_fakes as fakes
from taskpose.evaluation.execute import execute
ds = fakes.FakeDataset(n_images=12, seed=8)
ds._targets = [t for t in ds._targets if t.obj_id == 1]
execute(ds, [{res!r}], {out!r}, trials=20, setup="execute_cells:slow_box_cell", outside=None, progress=False)
"""


def test_kill_and_resume_loses_and_repeats_nothing(tmp_path):
    ds = _task1_only(fakes.FakeDataset(n_images=12, seed=8))
    shifts = [np.r_[np.full(3, 0.001 * (k % 4)), np.full(3, 0.05 * (k % 5))] for k in range(12)]
    res = _write_results(tmp_path / "m.csv", ds, lambda k, T, task: _displaced(T, task, shifts[k]))
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(TESTS) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    child = subprocess.Popen([sys.executable, "-c", _CHILD.format(tests=str(TESTS), res=str(res), out=str(killed))],
                             env=env)
    log = killed / "executions.csv"
    deadline = time.time() + 60
    while time.time() < deadline:
        if log.is_file() and log.read_text().count("\n") > len(LOG_COLUMNS) + 60:
            break
        time.sleep(0.02)
    child.send_signal(signal.SIGKILL)
    child.wait()
    n_before = len(_attempts(log))
    assert 0 < n_before < 240, "the run must be killed midway"
    sys.path.insert(0, str(TESTS))
    resumed = execute(ds, [res], killed, trials=20, setup="execute_cells:slow_box_cell", progress=False)
    whole = execute(ds, [res], tmp_path / "whole", trials=20, setup="execute_cells:slow_box_cell", progress=False)
    assert resumed.attempts_run == 240 - n_before
    assert log.read_bytes() == whole.log.read_bytes()
    assert resumed.executed.read_bytes() == whole.executed.read_bytes()
    jobs = [int(a["job"]) for a in _attempts(log)]
    assert jobs == list(range(240))
    assert not list(killed.glob(".*.tmp"))


def test_in_the_mujoco_cell_the_ground_truth_succeeds_and_benchmark_executes(tmp_path, capsys):
    """The real cell (Task 4, faceplate): the canonical grasp succeeds, as the paper's 100-of-100 check."""
    import json

    from taskpose.cli import main
    from taskpose.dataset import load_dataset
    from taskpose.dataset.build import build_dataset
    from taskpose.results import format_result_row

    root = tmp_path / "ds"
    build_dataset(root, images_per_setting=1, parts=("faceplate",), workers=1, model_views=12, progress=False,
                  log=lambda *a, **k: None)
    ds = load_dataset(root)
    gt = tmp_path / "gt.csv"
    gt.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + "".join(
        format_result_row(t.scene_id, t.im_id, t.obj_id, 1.0, ds.gt(t.scene_id, t.im_id)[0].T_sensor_model, 0.0)
        for t in ds.targets()))
    out = execute(ds, [("truth", gt)], tmp_path / "ex", trials=4, setup="sim", progress=False)
    assert len(out.rows) == 3 and all(r["executed"] == "yes" and r["inside"] == 1 for r in out.rows)
    assert [r["successes"] for r in out.rows] == [4, 4, 4]
    bench = tmp_path / "bench"
    assert main(["benchmark", "--dataset", str(root), "--methods", "ppf", "-o", str(bench), "--workers", "1",
                 "--crop-to-mask", "--n-boot", "50", "--no-figures", "--execute", "2", "--outside", "1"]) == 0
    doc = json.loads((bench / "summary.json").read_text())
    truth = {(a["method"], a["setting"]): a for a in doc["truth"]["aggregates"]}
    summary = {(a["method"], a["setting"]): a for a in doc["aggregates"] if a["task"] == "task4"}
    assert truth[("ppf", "all")]["avg_p"] == pytest.approx(summary[("ppf", "all")]["avg_p"], abs=1e-12)
    executed = read_executed(bench / "execution" / "executed.csv")
    assert len(executed) == 3
    assert sum(r["executed"] == "yes" and not r["inside"] for r in executed) <= 1  # the outside cap
    assert "What the robot achieves" in (bench / "report.html").read_text()
    assert "task4 executed: ppf avg p" in capsys.readouterr().err


def test_a_second_writer_of_the_execution_log_is_refused_and_nothing_is_duplicated(tmp_path):
    from taskpose.files import OutputLocked

    ds = _task1_only(fakes.FakeDataset(n_images=12, seed=8))
    res = _write_results(tmp_path / "m.csv", ds, lambda k, T, task: T)
    out = tmp_path / "ex"
    env = {**os.environ, "PYTHONPATH": str(TESTS) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    first = subprocess.Popen([sys.executable, "-c", _CHILD.format(tests=str(TESTS), res=str(res), out=str(out))],
                             env=env)
    log = out / "executions.csv"
    deadline = time.time() + 60
    while time.time() < deadline and not (log.is_file() and log.read_text().count("\n") > len(LOG_COLUMNS) + 5):
        time.sleep(0.02)
    with pytest.raises(OutputLocked, match=f"pid {first.pid}"):
        execute(ds, [res], out, trials=20, setup="execute_cells:slow_box_cell", progress=False)
    assert first.wait(timeout=300) == 0
    sys.path.insert(0, str(TESTS))
    again = execute(ds, [res], out, trials=20, setup="execute_cells:slow_box_cell", progress=False)
    assert again.attempts_run == 0  # the first writer finished everything; the second repeats nothing
    assert [int(a["job"]) for a in _attempts(log)] == list(range(240))
