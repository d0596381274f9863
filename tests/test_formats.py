"""Every file format: written then read back, its version checked, files of before the version still read."""
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from taskpose.errors import InputError
from taskpose.formats import check_format, format_header, header_entry, read_header

SHIPPED = Path(str(resources.files("taskpose") / "data" / "models"))


def _bump(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def _refused_as_newer(call, path):
    with pytest.raises(InputError, match="version '2'") as err:
        call()
    assert err.value.field == "format" and Path(err.value.path) == Path(path)


# ---------------------------------------------------------------------------------------------- the header

def test_header_lines_round_trip_in_order():
    meta = {"format": "taskpose-x 1", "params": '{"a": 1, "b": "c:d"}', "empty": "", "T": "1.0 0.0"}
    text = format_header(meta) + "a,b\n1,2\n"
    got, n = read_header(text.splitlines())
    assert got == meta and list(got) == list(meta) and n == 4
    assert header_entry("# a comment without a colon") is None and header_entry("a: b") is None


@pytest.mark.parametrize("meta", [{"a:b": "1"}, {"": "1"}, {"a": "x\ny"}, {"a\rb": "1"}])
def test_header_lines_refuse_what_would_not_read_back(meta):
    with pytest.raises(ValueError, match="cannot be a '# key: value' line"):
        format_header(meta)


def test_check_format_versions():
    assert check_format(None, "taskpose-x") == 1  # written before the format named itself
    assert check_format("taskpose-x", "taskpose-x") == 1
    assert check_format("taskpose-x 1", "taskpose-x") == 1
    assert check_format("taskpose-x 2", "taskpose-x", versions=(1, 2)) == 2
    with pytest.raises(InputError, match="not a thing: expected '# format: taskpose-x 1', got 'taskpose-y 1'") as e:
        check_format("taskpose-y 1", "taskpose-x", path="f.csv", what="a thing")
    assert e.value.field == "format" and e.value.path == "f.csv"
    with pytest.raises(InputError, match="version '2'"):
        check_format("taskpose-x 2", "taskpose-x")
    with pytest.raises(InputError, match="version 'one'"):
        check_format("taskpose-x one", "taskpose-x")
    with pytest.raises(InputError, match="got None"):
        check_format(None, "taskpose-x", required=True)


# ---------------------------------------------------------------------------------------------- results

def _pose(k):
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.1 * k, -0.2, 0.3]).as_matrix()
    T[:3, 3] = [0.01 * k, -0.02, 0.5]
    return T


def test_results_and_failures_round_trip(tmp_path):
    from taskpose.results import (FAILURES_HEADER, RESULTS_FORMAT, RESULTS_HEADER, failures_path,
                                             format_failure_row, format_result_row, open_append, read_bop_csv,
                                             read_done, read_failures, read_meta)

    out = tmp_path / "gc_tiny-test.csv"
    meta = {"format": RESULTS_FORMAT, "method": "gc", "params": '{"k": 1}', "dataset": "abc"}
    with open_append(out, RESULTS_HEADER, meta) as fh:
        for k in range(3):
            fh.write(format_result_row(1, k, 2, 0.5 + k, _pose(k), 0.25 * k))
    with open_append(failures_path(out), FAILURES_HEADER, meta) as fh:
        fh.write(format_failure_row(1, 7, 2, "too few points, 3 < 4\nsecond line", 1.5))
    res = read_bop_csv(out)
    assert res.method == "gc" and not res.defects and len(res.estimates) == 3
    for k, e in enumerate(res.estimates):
        assert (e.scene_id, e.im_id, e.obj_id) == (1, k, 2) and e.score == 0.5 + k and e.time_s == 0.25 * k
        assert np.allclose(e.T_sensor_model, _pose(k), atol=1e-8)  # 9 digits of R, t to the nanometre
    assert read_meta(out) == meta
    assert read_done(out) == {(1, 0, 2), (1, 1, 2), (1, 2, 2), (1, 7, 2)}
    assert read_failures(failures_path(out)) == [{"scene_id": "1", "im_id": "7", "obj_id": "2",
                                                 "reason": "too few points; 3 < 4 second line", "time": "1.5000"}]
    # appending again continues the file: the header is not repeated
    with open_append(out, RESULTS_HEADER, meta) as fh:
        fh.write(format_result_row(2, 0, 2, 0.1, _pose(0), 0.0))
    assert out.read_text().count("# format:") == 1 and len(read_bop_csv(out).estimates) == 4


def test_results_of_another_version_are_refused_and_plain_bop_files_read(tmp_path):
    from taskpose.results import (RESULTS_FORMAT, RESULTS_HEADER, format_result_row, open_append,
                                             read_bop_csv, read_done, read_meta)

    out = tmp_path / "r.csv"
    with open_append(out, RESULTS_HEADER, {"format": RESULTS_FORMAT}) as fh:
        fh.write(format_result_row(1, 0, 2, 1.0, _pose(1), 0.0))
    _bump(out, "taskpose-results 1", "taskpose-results 2")
    for call in (lambda: read_bop_csv(out), lambda: read_meta(out), lambda: read_done(out)):
        _refused_as_newer(call, out)
    plain = tmp_path / "plain.csv"  # a BOP results file of another program: no '#' lines, version 1
    plain.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + format_result_row(1, 0, 2, 1.0, _pose(1), 0.0))
    assert len(read_bop_csv(plain).estimates) == 1 and read_meta(plain) == {}


# ---------------------------------------------------------------------------------------------- validation.csv

def _task():
    from taskpose.tasks import load_task

    return load_task("task1")


def test_validation_csv_round_trip_and_version(tmp_path):
    from taskpose.evaluation.figures import read_controlled
    from taskpose.sampling.validation_file import (ROW_FIELDS, VALIDATION_FORMAT, read_validation_csv,
                                                   read_validation_meta, write_validation_csv)

    task = _task()
    rows = [{"axis": "tx", "value": 0.1 / 3, "trials": 10, "successes": 3, "rate": 0.3, "ci_low": 1 / 15,
             "ci_high": 2 / 3, "p_model": math.pi / 10, "inside": True, "invalid": 1, "ess": float("nan")},
            {"axis": "rz", "value": -0.2, "trials": 10, "successes": 10, "rate": 1.0, "ci_low": 0.7,
             "ci_high": 1.0, "p_model": 0.95, "inside": False, "invalid": 0, "ess": 12.5}]
    path = tmp_path / "validation.csv"
    write_validation_csv(path, rows, task)
    meta, columns, records = read_validation_csv(path)
    assert meta == {"format": VALIDATION_FORMAT, "task": task.name, "task_sha256": task.sha256,
                    "sampling_sha256": task.sampling_sha256}
    assert columns == list(ROW_FIELDS) and [n for n, _ in records] == [6, 7]
    for want, (_, got) in zip(rows, records):
        for f in ROW_FIELDS:
            v = want[f]
            if isinstance(v, float):
                assert float(got[f]) == v or (math.isnan(v) and math.isnan(float(got[f])))  # bit for bit
            else:
                assert got[f] == str(v)
    ctl = read_controlled(path)
    assert np.array_equal(ctl["tx"][0], [0.1 / 3]) and np.allclose(ctl["tx"][1], [0.3])
    assert read_validation_meta(path)["sampling_sha256"] == task.sampling_sha256
    _bump(path, VALIDATION_FORMAT, "taskpose-validation 2")
    _refused_as_newer(lambda: read_controlled(path), path)
    _refused_as_newer(lambda: read_validation_meta(path), path)


def test_validation_files_without_a_format_line_still_read(tmp_path):
    """The shipped files carry their format line; a file written before validation.csv had one
    (the shipped files of earlier releases: the same file without that line) still reads."""
    from taskpose.evaluation.figures import read_controlled
    from taskpose.sampling.validation_file import read_validation_meta

    files = sorted(SHIPPED.glob("task*_validation.csv"))
    assert files
    for path in files:
        assert read_validation_meta(path)["format"] == "taskpose-validation 1"
        old = tmp_path / path.name
        old.write_text("".join(line for line in path.read_text().splitlines(keepends=True)
                               if not line.startswith("# format:")))
        assert "format" not in read_validation_meta(old)
        assert set(read_controlled(old)) == {"tx", "ty", "tz", "rx", "ry", "rz"}
        a, b = read_controlled(old), read_controlled(path)
        assert all(np.array_equal(x, y) for axis in a for x, y in zip(a[axis], b[axis]))


# ---------------------------------------------------------------------------------------------- sample log, samples

def _attempts(n):
    from taskpose.sampling.procedure import Attempt

    return [Attempt(index=k, seed=100 + k, theta=np.array([1e-3 * k, 0.1 / 3, 0.0, -0.01, 0.0, 0.02]),
                    status="valid" if k % 3 else "invalid", y=k % 2, reason="" if k % 3 else "marker",
                    forces={"grasp": 1.5, "carry": float("nan"), "install": 2.0}, err_t=1e-4, err_r=2e-3,
                    diag="") for k in range(n)]


def test_sample_log_round_trip_and_version(tmp_path):
    from taskpose.samples import read_samples
    from taskpose.sampling.log import LOG_FORMAT, read_log, run_metadata, write_log

    task = _task()
    meta = run_metadata(task, "scripted", "1", 3, np.eye(4))
    path = tmp_path / "attempts.csv"
    write_log(path, meta, _attempts(5))
    got = read_log(path)
    assert got.meta == meta and not got.torn and len(got.attempts) == 5
    for a, b in zip(got.attempts, _attempts(5)):
        assert (a.index, a.seed, a.status, a.y, a.reason) == (b.index, b.seed, b.status, b.y, b.reason)
        assert np.array_equal(a.theta, b.theta) and a.err_t == b.err_t and math.isnan(a.forces["carry"])
    s = read_samples(path)  # the valid rows are the samples
    assert len(s) == 3 and np.array_equal(s.theta[0], _attempts(5)[1].theta) and s.meta["format"] == LOG_FORMAT
    _bump(path, LOG_FORMAT, "taskpose-sample-log 2")
    _refused_as_newer(lambda: read_log(path), path)
    _refused_as_newer(lambda: read_samples(path), path)


def test_samples_round_trip_and_version(tmp_path):
    from taskpose.samples import Samples, read_samples, write_samples

    rng = np.random.default_rng(0)
    s = Samples(rng.normal(0, 0.01, (6, 6)), rng.integers(0, 2, 6).astype(np.int8), {"task": "task1"},
                {"attempt": np.arange(6.0)})
    path = tmp_path / "s.csv"
    write_samples(path, s)
    back = read_samples(path)
    assert np.array_equal(back.theta, s.theta) and np.array_equal(back.y, s.y) and back.meta == s.meta
    assert np.array_equal(back.extra["attempt"], s.extra["attempt"])
    write_samples(path, Samples(s.theta, s.y, {"format": "taskpose-sample-log 2"}))
    _refused_as_newer(lambda: read_samples(path), path)
    with pytest.raises(InputError, match="not a sample file") as e:
        write_samples(path, Samples(s.theta, s.y, {"format": "taskpose-executed 1"}))
        read_samples(path)
    assert e.value.field == "format"


# ---------------------------------------------------------------------------------------------- the other CSVs

def test_executed_and_offaxis_files_refuse_a_newer_version(tmp_path):
    from taskpose.evaluation import truth as tr
    from taskpose.evaluation.offaxis import POINT_COLUMNS, read_offaxis, write_offaxis_csv

    row = {"method": "m", "scene_id": 1, "im_id": 0, "obj_id": 1, "slot": 0, "task": "task1", "setting": "single",
           "symmetry": 0, "object_symmetry": 0, "tx": 0.001, "ty": 0.0, "tz": 0.0, "rx": 0.0, "ry": 0.0, "rz": 0.0,
           "inside": 1, "executed": "yes", "trials": 4, "successes": 3, "invalid": 0, "rate": 0.75,
           "ci_low": 0.2, "ci_high": 0.99}
    path = tmp_path / "executed.csv"
    tr.write_executed(path, [row], {"seed": 1, "format": "ignored: the module writes its own"})
    assert tr.read_executed(path)[0]["rate"] == 0.75 and tr.read_executed_meta(path)["format"] == tr.EXECUTED_FORMAT
    _bump(path, tr.EXECUTED_FORMAT, "taskpose-executed 2")
    _refused_as_newer(lambda: tr.read_executed(path), path)

    point = {c: 0.0 for c in POINT_COLUMNS}
    point.update(point=0, source="centred", key="centred:0", trials=4, successes=1, invalid=0, rate=0.25)
    path = tmp_path / "offaxis.csv"
    write_offaxis_csv(path, [point], {"task": "task1", "format": "ignored"})
    rows, meta = read_offaxis(path)
    assert rows[0]["rate"] == 0.25 and meta["format"] == "taskpose-offaxis 1" and meta["task"] == "task1"
    assert path.read_text().count("# format") == 1
    _bump(path, "taskpose-offaxis 1", "taskpose-offaxis 2")
    _refused_as_newer(lambda: read_offaxis(path), path)


@pytest.mark.parametrize("module, fmt", [("taskpose.evaluation.execute", "EXECUTION_LOG_FORMAT"),
                                         ("taskpose.evaluation.offaxis", "LOG_FORMAT")])
def test_attempt_logs_refuse_a_newer_version(tmp_path, module, fmt):
    import importlib

    mod = importlib.import_module(module)
    name = getattr(mod, fmt)
    path = tmp_path / "log.csv"
    path.write_text(format_header({"format": name}) + ",".join(mod.LOG_COLUMNS) + "\n")
    assert mod._read_log(path)[1] == []
    _bump(path, name, name.split()[0] + " 2")
    _refused_as_newer(lambda: mod._read_log(path), path)


def test_evaluation_summary_of_a_newer_version_is_refused(tmp_path):
    import json

    from taskpose.evaluation.report import render_report

    (tmp_path / "summary.json").write_text(json.dumps({"format": "taskpose-evaluation 2"}))
    _refused_as_newer(lambda: render_report(tmp_path), tmp_path / "summary.json")


def test_evaluation_summary_round_trip_and_version(tmp_path):
    import json

    from taskpose.evaluation.outputs import SUMMARY_FORMAT, SUMMARY_VERSION, read_summary, write_summary

    doc = {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "aggregates": [{"avg_p": 0.5}], "log": []}
    write_summary(tmp_path / "summary.json", doc)
    assert read_summary(tmp_path) == doc
    assert (tmp_path / "summary.json").read_text() == json.dumps(doc, indent=1)  # the bytes evaluate wrote before
    with pytest.raises(ValueError):
        write_summary(tmp_path / "summary.json", {"aggregates": []})
    (tmp_path / "summary.json").write_text(json.dumps({**doc, "version": 2}))
    _refused_as_newer(lambda: read_summary(tmp_path), tmp_path / "summary.json")


def test_defects_round_trip_version_and_an_older_file(tmp_path):
    from taskpose.evaluation.outputs import DEFECTS_FORMAT, read_defects, write_defects

    rows = [{"method": "gc", "file": "gc.csv", "row": 7, "kind": "not_rigid", "message": "R is not a rotation, a, b"}]
    path = write_defects(tmp_path / "defects.csv", rows)
    back = read_defects(path)
    assert back == [{k: str(v) for k, v in rows[0].items()}]
    assert read_defects(tmp_path / "none.csv") == []
    old = tmp_path / "old.csv"  # written before defects.csv named its format: version 1
    old.write_text("method,file,row,kind,message\r\ngc,gc.csv,7,not_rigid,bad\r\n")
    assert read_defects(old)[0]["kind"] == "not_rigid"
    _bump(path, DEFECTS_FORMAT, "taskpose-defects 2")
    _refused_as_newer(lambda: read_defects(path), path)


def test_execution_summary_round_trip_and_version(tmp_path):
    import json

    from taskpose.evaluation.truth import read_execution_summary, write_execution_summary

    path = write_execution_summary(tmp_path / "execution.json", {"attempts_run": 3, "per_task": {"task1": {}}})
    doc = read_execution_summary(path)
    assert doc["format"] == "taskpose-execution" and doc["version"] == 1 and doc["attempts_run"] == 3
    path.write_text(json.dumps({"format": "taskpose-execution", "attempts_run": 3}))  # before it had a version
    assert read_execution_summary(path)["attempts_run"] == 3
    path.write_text(json.dumps({"format": "taskpose-execution", "version": 2}))
    _refused_as_newer(lambda: read_execution_summary(path), path)
