"""The whole chain with the real modules: build a tiny dataset, estimate, evaluate, report (~10 s)."""
import csv
import json

import numpy as np
import pytest

from taskpose.cli import main


def test_benchmark_on_a_tiny_built_dataset(tmp_path, capsys):
    from taskpose.dataset.build import build_dataset

    root = tmp_path / "ds"
    build_dataset(root, images_per_setting=1, parts=("faceplate",), workers=1, model_views=12, progress=False,
                  log=lambda *a, **k: None)
    out = tmp_path / "bench"
    assert main(["benchmark", "--dataset", str(root), "--methods", "ppf,fpfh", "-o", str(out), "--workers", "1",
                 "--crop-to-mask", "--n-boot", "100", "--no-figures"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert [f["method"] for f in doc["results"]] == ["ppf", "fpfh"]
    for f in doc["results"]:
        m = f["matching"]
        # every target got an estimate or a failure with a reason; nothing vanished
        assert m["matched"] + m["missing"] == doc["dataset"]["instances"]
        assert f["estimates_read"] + f["estimator_failures"]["n"] == doc["dataset"]["targets"]
    rows = [a for a in doc["aggregates"] if a["setting"] == "all"]
    assert {a["task"] for a in rows} == {"task4"}
    assert all(0.0 <= a["avg_p"] <= 1.0 for a in rows)
    html = (out / "report.html").read_text()
    assert "<table class='paper'>" in html and "<td class='l'>fpfh</td>" in html
    # the dataset's shipped controlled experiment, held against the same model: the evaluation's
    # agreement equals what `taskpose validate` wrote beside each point
    with open(root / "tasks" / "task4_validation.csv", newline="") as fh:
        points = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    ctl = doc["controlled"]["task4"]
    assert ctl["file"] == "task4_validation.csv"
    for axis in ("tx", "ty", "tz", "rx", "ry", "rz"):
        mine = [r for r in points if r["axis"] == axis]
        assert ctl["axes"][axis]["mae"] == pytest.approx(
            np.mean([abs(float(r["rate"]) - float(r["p_model"])) for r in mine]), abs=1e-9)
        assert ctl["axes"][axis]["inside_share"] == pytest.approx(np.mean([r["inside"] == "True" for r in mine]))
    assert ctl["goal_met"] == (ctl["max_mae"] <= 0.1 and ctl["all"]["inside_share"] >= 0.9)
    assert "Task models against controlled experiments" in html and "task4_validation.csv" in html
    err = capsys.readouterr().err
    assert f"task4 model against task4_validation.csv: largest per-axis mean |p - rate| {ctl['max_mae']:.2f}" in err
    assert f"(validation goal {'met' if ctl['goal_met'] else 'not met'})" in err
