"""A task model against controlled experiments: agreement figures and which file is used."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import binomtest

from taskpose.evaluation.controlled import agreement, controlled_experiments, file_sampling_sha256
from _evaluation_fakes import make_task


class LinearP:
    """p(θ) = 0.5 + 40 θ_tx, clipped: a known model to hold against measured rates."""

    def predict_proba(self, theta):
        return np.clip(0.5 + 40.0 * np.asarray(theta)[:, 0], 0.0, 1.0)


def _write(path, rows, header="# sampling_sha256: abc\n"):
    path.write_text(header + "axis,value,successes,trials\n"
                    + "".join(f"{a},{v!r},{s},{n}\n" for a, v, s, n in rows))
    return path


def test_agreement_against_brute_force(tmp_path):
    rows = [("tx", -0.01, 0, 30), ("tx", 0.0, 14, 30), ("tx", 0.005, 30, 30), ("tx", 0.01, 27, 30),
            ("rz", -0.1, 2, 10), ("rz", 0.1, 9, 10)]
    ctl = agreement(_write(tmp_path / "v.csv", rows), LinearP())
    model = LinearP()
    errs, hits = {}, {}
    for axis, v, s, n in rows:
        theta = np.zeros((1, 6))
        theta[0, ("tx", "ty", "tz", "rx", "ry", "rz").index(axis)] = v
        p = float(model.predict_proba(theta)[0])
        ci = binomtest(s, n).proportion_ci(0.95, method="exact")   # an independent Clopper-Pearson
        errs.setdefault(axis, []).append(abs(p - s / n))
        hits.setdefault(axis, []).append(ci.low <= p <= ci.high)
    for axis in errs:
        assert ctl["axes"][axis]["mae"] == pytest.approx(np.mean(errs[axis]))
        assert ctl["axes"][axis]["inside_share"] == pytest.approx(np.mean(hits[axis]))
    assert ctl["max_mae"] == pytest.approx(max(np.mean(e) for e in errs.values()))
    assert ctl["all"]["points"] == len(rows)
    assert ctl["all"]["inside_share"] == pytest.approx(np.mean(sum(hits.values(), [])))
    assert ctl["goal_met"] is False          # rz: p = 0.5 against 0.2 and 0.9, a mean error of 0.35
    assert set(ctl["axes"]) == {"tx", "rz"}


def test_rates_without_counts_have_no_interval(tmp_path):
    path = tmp_path / "rates.csv"
    path.write_text("axis,value,rate\ntx,0.0,0.5\ntx,0.01,0.9\n")
    ctl = agreement(path, LinearP())
    assert ctl["axes"]["tx"]["mae"] == pytest.approx(0.0)
    assert ctl["axes"]["tx"]["inside_share"] is None and ctl["goal_met"] is None


def test_controlled_experiments_check_the_sampling_hash(tmp_path):
    task = make_task("task1")
    ds, tasks = SimpleNamespace(root=tmp_path), {"task1": task}
    assert controlled_experiments(ds, tasks) == ({}, [])
    (tmp_path / "tasks").mkdir()
    path = _write(tmp_path / "tasks" / "task1_validation.csv", [("tx", 0.0, 5, 10)],
                  header=f"# task: task1\n# sampling_sha256: {task.sampling_sha256}\n")
    assert file_sampling_sha256(path) == task.sampling_sha256
    assert controlled_experiments(ds, tasks) == ({"task1": path}, [])
    _write(path, [("tx", 0.0, 5, 10)], header="# sampling_sha256: 0123456789abcdef\n")
    found, notes = controlled_experiments(ds, tasks)
    assert found == {} and len(notes) == 1 and "another version of task1" in notes[0] and "not used" in notes[0]
    # given explicitly: used as given, with a note; one given for an unknown task is reported
    found, notes = controlled_experiments(ds, tasks, {"task1": path, "task7": path})
    assert found == {"task1": path}
    assert any("used as given" in n for n in notes) and any("task7, which is not a task" in n for n in notes)
    _write(path, [("tx", 0.0, 5, 10)], header="")      # no hash recorded: trusted by its name
    assert controlled_experiments(ds, tasks) == ({"task1": path}, [])
    assert controlled_experiments(SimpleNamespace(), tasks) == ({}, [])   # a dataset with no folder


def test_points_without_valid_trials_are_left_out(tmp_path):
    # `taskpose validate` writes a point whose attempts were all invalid with 0 trials
    path = _write(tmp_path / "v.csv", [("tx", 0.0, 15, 30), ("tx", 0.01, 0, 0), ("ry", 0.01, 0, 0)])
    ctl = agreement(path, LinearP())
    assert ctl["axes"]["tx"]["points"] == 1 and ctl["axes"]["tx"]["mae"] == pytest.approx(0.0)
    assert "ry" not in ctl["axes"] and ctl["all"]["points"] == 1
