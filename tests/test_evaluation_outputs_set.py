"""evaluate's and execute's outputs are one set: a run killed between two writes is refused by report."""
import json
import shutil
import sys
from pathlib import Path

import pytest

import _evaluation_fakes as fakes
from taskpose.errors import InputError
from taskpose.evaluation import benchmark as bench
from taskpose.evaluation import execute as ex
from taskpose.evaluation import manifest
from taskpose.evaluation.benchmark import evaluate
from taskpose.evaluation.report import render_report
from taskpose.evaluation.truth import check_execution_set

TESTS = Path(__file__).parent


class Killed(BaseException):
    """What a kill -9 between two writes leaves, simulated in process (not an Exception: nothing catches it)."""


@pytest.fixture
def ds():
    return fakes.FakeDataset(n_images=6, seed=3)


@pytest.fixture
def results(tmp_path, ds):
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for t in ds.targets():
        g = [g for g in ds.gt(1, t.im_id) if g.obj_id == t.obj_id][0]
        lines.append(fakes.bop_row(1, t.im_id, t.obj_id, 0.9, g.T_sensor_model))
    path = tmp_path / "m.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _evaluate(ds, results, out, **kw):
    return evaluate(ds, [results], out, **{"models": fakes.models(), "n_boot": 20, "progress": False, **kw})


def _kill_after(monkeypatch, n):
    """Make the table writers (``write_csv``, ``write_defects``) raise Killed at their (n+1)-th call
    in all: n files written, the rest not."""
    calls = []

    def killing(real):
        def writer(*a, **k):
            if len(calls) == n:
                raise Killed
            calls.append(a[0])
            return real(*a, **k)
        return writer

    monkeypatch.setattr(bench, "write_csv", killing(bench.write_csv))
    monkeypatch.setattr(bench, "write_defects", killing(bench.write_defects))
    return calls


def test_a_complete_run_lists_every_file_and_renders(tmp_path, ds, results):
    out = tmp_path / "out"
    doc = _evaluate(ds, results, out)
    m = json.loads((out / "manifest.json").read_text())
    assert m["complete"] and m["run"] == doc["run"] == json.loads((out / "summary.json").read_text())["run"]
    assert {"scores.csv", "summary.csv", "defects.csv", "table.md", "table.tex", "table.txt",
            "summary.json"} <= set(m["files"])
    assert doc["figures"] and set(doc["figures"]) <= set(m["files"])  # the figures are in the set
    for rel, want in m["files"].items():
        assert (out / rel).stat().st_size == want["size"]
    html = render_report(out)
    assert "written before taskpose wrote manifests" not in html


@pytest.mark.parametrize("n_written", [0, 1, 2])
def test_a_run_killed_between_two_writes_is_refused_over_an_old_run(tmp_path, ds, results, monkeypatch, n_written):
    out = tmp_path / "out"
    _evaluate(ds, results, out, figures=False)
    render_report(out)
    _kill_after(monkeypatch, n_written)
    with pytest.raises(Killed):
        _evaluate(ds, results, out, figures=False, n_boot=30)
    with pytest.raises(InputError, match="interrupted before it finished"):
        render_report(out)
    monkeypatch.undo()
    _evaluate(ds, results, out, figures=False, n_boot=30)  # the next run repairs the folder
    assert "n_boot" in render_report(out)


def test_a_first_run_killed_midway_is_refused(tmp_path, ds, results, monkeypatch):
    out = tmp_path / "out"
    _kill_after(monkeypatch, 1)
    with pytest.raises(Killed):
        _evaluate(ds, results, out, figures=False)
    with pytest.raises(InputError):  # no summary.json yet, or an incomplete manifest
        render_report(out)


def test_killed_between_summary_and_manifest_is_refused(tmp_path, ds, results, monkeypatch):
    out = tmp_path / "out"
    _evaluate(ds, results, out, figures=False)
    monkeypatch.setattr(manifest, "finish", lambda *a, **k: (_ for _ in ()).throw(Killed()))
    with pytest.raises(Killed):
        _evaluate(ds, results, out, figures=False, n_boot=30)
    with pytest.raises(InputError, match="interrupted"):
        render_report(out)


def test_a_summary_of_another_run_a_missing_or_a_changed_file_is_refused(tmp_path, ds, results):
    out = tmp_path / "out"
    _evaluate(ds, results, out, figures=False)
    old = (out / "summary.json").read_bytes()
    _evaluate(ds, results, out, figures=False, n_boot=30)
    good = (out / "summary.json").read_bytes()
    (out / "summary.json").write_bytes(old)
    with pytest.raises(InputError, match="summary.json is from run"):
        render_report(out)
    (out / "summary.json").write_bytes(good)
    render_report(out)
    scores = (out / "scores.csv").read_bytes()
    (out / "scores.csv").write_bytes(scores.replace(b"\n", b"\r\n", 1))
    with pytest.raises(InputError, match="scores.csv changed after run"):
        render_report(out)
    (out / "scores.csv").write_bytes(scores)
    (out / "table.md").unlink()
    with pytest.raises(InputError, match="table.md is missing"):
        render_report(out)


def test_a_folder_from_before_manifests_renders_with_a_note(tmp_path, ds, results):
    out = tmp_path / "out"
    _evaluate(ds, results, out, figures=False)
    (out / "manifest.json").unlink()
    with pytest.raises(InputError, match="no manifest.json"):  # a run id but no manifest: not finished
        render_report(out)
    doc = json.loads((out / "summary.json").read_text())
    del doc["run"]
    (out / "summary.json").write_text(json.dumps(doc))
    assert "written before taskpose wrote manifests" in render_report(out)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["files"].update({"../outside.txt": m["files"]["scores.csv"]}), "outside the dataset"),
    (lambda m: m["files"].update({"/etc/passwd": m["files"]["scores.csv"]}), "absolute path"),
    (lambda m: m["files"]["scores.csv"].update(sha256="abc"), "64 hex digits"),
    (lambda m: m["files"]["scores.csv"].update(size=True), "64 hex digits"),
    (lambda m: m.update(files=[]), "expected 'run'"),
    (lambda m: m.update(format="x"), "not a taskpose manifest"),
    (lambda m: m["files"].pop("summary.json"), "does not list summary.json"),
])
def test_a_hostile_manifest_is_refused_with_an_input_error(tmp_path, ds, results, edit, message):
    out = tmp_path / "out"
    _evaluate(ds, results, out, figures=False)
    (tmp_path / "outside.txt").write_bytes((out / "scores.csv").read_bytes())
    m = json.loads((out / "manifest.json").read_text())
    edit(m)
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match=message):
        render_report(out)


def test_a_refused_input_leaves_the_previous_set_as_it_was(tmp_path, ds, results):
    out = tmp_path / "out"
    _evaluate(ds, results, out, figures=False)
    with pytest.raises(InputError):
        _evaluate(ds, tmp_path / "no such file.csv", out, figures=False)
    render_report(out)


# ------------------------------------------------------------------ execute: executed.csv and execution.json
def _task1_results(tmp_path, ds):
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for t in ds.targets():
        if t.obj_id == 1:
            lines.append(fakes.bop_row(t.scene_id, t.im_id, 1, 1.0, ds.gt(t.scene_id, t.im_id)[0].T_sensor_model))
    path = tmp_path / "gt.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_executed_csv_without_its_execution_json_is_refused_until_execute_runs_again(tmp_path, ds, monkeypatch):
    sys.path.insert(0, str(TESTS))
    ds._targets = [t for t in ds._targets if t.obj_id == 1]
    res = _task1_results(tmp_path, ds)
    folder = tmp_path / "ex"
    real = ex._summary
    monkeypatch.setattr(ex, "_summary", lambda *a: (_ for _ in ()).throw(Killed()))
    with pytest.raises(Killed):  # killed after executed.csv, before execution.json
        ex.execute(ds, [res], folder, trials=2, setup="execute_cells:box_cell", progress=False)
    assert (folder / "executed.csv").is_file() and not (folder / "execution.json").exists()
    with pytest.raises(InputError, match="no execution.json"):
        _evaluate(ds, res, tmp_path / "out", figures=False, executed=folder)
    monkeypatch.setattr(ex, "_summary", real)
    done = ex.execute(ds, [res], folder, trials=2, setup="execute_cells:box_cell", progress=False)
    assert done.attempts_run == 0  # everything came from the log
    recorded = json.loads(done.summary.read_text())["executed"]
    assert recorded["size"] == done.executed.stat().st_size
    _evaluate(ds, res, tmp_path / "out", figures=False, executed=folder)
    render_report(tmp_path / "out")
    # an executed.csv from elsewhere in the folder of another execution
    text = done.executed.read_text()
    done.executed.write_text(text.replace(",1,", ",0,", 1) if ",1," in text else text + "\n")
    with pytest.raises(InputError, match="not the one execution.json describes"):
        _evaluate(ds, res, tmp_path / "out2", figures=False, executed=folder)
    # a standalone copy (no log beside it) is read as it is
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(folder / "executed.csv", alone / "executed.csv")
    check_execution_set(alone / "executed.csv")
