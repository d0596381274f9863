"""The evaluate, report and benchmark commands, in process, on a tiny BOP-like folder."""
import json

import numpy as np
import pytest

from _evaluation_fakes import FakeDataset, bop_row, models
from taskpose.cli import main
from taskpose.evaluation import benchmark as bench


@pytest.fixture
def fake_env(tmp_path, monkeypatch):
    ds = FakeDataset(n_images=6)
    # the CLI loads a dataset by path; hand it the fake one and the analytic models instead
    import taskpose.dataset as dataset_pkg

    monkeypatch.setitem(vars(dataset_pkg), "load_dataset", lambda root, *a, **k: ds)
    real = bench.evaluate
    monkeypatch.setattr(bench, "evaluate", lambda d, r, o, **kw: real(d, r, o, models=models(), **kw))
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for t in ds.targets():
        g = [g for g in ds.gt(1, t.im_id) if g.obj_id == t.obj_id][0]
        lines.append(bop_row(1, t.im_id, t.obj_id, 0.9, g.T_sensor_model))
    lines.append("1,0,1,0.1,1 0 0")  # a bad row: counted, not fatal
    csv_path = tmp_path / "gt_method.csv"
    csv_path.write_text("\n".join(lines) + "\n")
    return ds, csv_path


def test_evaluate_and_report_commands(tmp_path, fake_env, capsys):
    ds, csv_path = fake_env
    out = tmp_path / "out"
    rc = main(["evaluate", "--dataset", str(tmp_path), "--results", f"<script>x={csv_path}", str(csv_path),
               "-o", str(out), "--n-boot", "50", "--no-figures"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "%{p>=0.9}" in captured.out and "1 rows rejected" in captured.err
    doc = json.loads((out / "summary.json").read_text())
    assert [f["method"] for f in doc["results"]] == ["<script>x", "gt_method"]
    assert doc["results"][0]["defects"]["columns"] == 1
    all_t1 = [a for a in doc["aggregates"] if a["task"] == "task1" and a["setting"] == "all"]
    assert all_t1[0]["avg_p"] == pytest.approx(models()["task1"].predict_proba(np.zeros(6))[0])
    for name in ("scores.csv", "summary.csv", "defects.csv", "table.md", "table.tex", "table.txt"):
        assert (out / name).stat().st_size > 0
    rc = main(["report", str(out), "-o", str(tmp_path / "r.html")])
    assert rc == 0
    html = (tmp_path / "r.html").read_text()
    assert "<script>" not in html and "&lt;script&gt;x" in html


def test_evaluate_holds_models_against_given_controlled_experiments(tmp_path, fake_env, capsys):
    ds, csv_path = fake_env
    ctl = tmp_path / "ctl.csv"
    ctl.write_text("axis,value,successes,trials\ntx,0.0,10,10\ntx,0.004,2,10\n")
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(tmp_path), "--results", str(csv_path), "-o", str(out),
                 "--n-boot", "20", "--no-figures", "--controlled", f"task1={ctl}", "--controlled",
                 f"task9={ctl}"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    model = models()["task1"]
    theta = np.zeros((2, 6))
    theta[1, 0] = 0.004
    expected = np.mean(np.abs(model.predict_proba(theta) - [1.0, 0.2]))
    assert doc["controlled"]["task1"]["axes"]["tx"]["mae"] == pytest.approx(expected)
    assert set(doc["controlled"]) == {"task1"}
    assert any("task9, which is not a task of the dataset" in n for n in doc["log"])
    assert "task1 model against ctl.csv" in capsys.readouterr().err


def test_report_of_a_folder_without_summary_is_a_clean_error(tmp_path, capsys):
    assert main(["report", str(tmp_path), "-o", str(tmp_path / "r.html")]) == 2
    assert "summary.json" in capsys.readouterr().err


def test_benchmark_calls_estimation_then_evaluates(tmp_path, fake_env, monkeypatch):
    ds, csv_path = fake_env
    calls = []

    def fake_run_estimation(dataset, method, out_csv, targets=None, workers=None, refine=None, crop_to_mask=False):
        calls.append((method, workers))
        out_csv.parent.mkdir(parents=True, exist_ok=True)
        out_csv.write_text(csv_path.read_text())
        out_csv.with_name(out_csv.stem + ".failures.csv").write_text(
            "scene_id,im_id,obj_id,reason,time\n1,5,1,too few correspondences (2 < 3),0.4\n")

    import taskpose.estimators as est_pkg

    monkeypatch.setitem(vars(est_pkg), "run_estimation", fake_run_estimation)  # no lazy import
    out = tmp_path / "bench"
    rc = main(["benchmark", "--dataset", str(tmp_path), "--methods", "gc,hg", "-o", str(out), "--workers", "1",
               "--n-boot", "20", "--no-figures"])
    assert rc == 0 and calls == [("gc", 1), ("hg", 1)]
    doc = json.loads((out / "summary.json").read_text())
    assert doc["benchmark"]["methods"] == ["gc", "hg"] and (out / "report.html").is_file()
    assert doc["results"][0]["estimator_failures"] == {"n": 1, "reasons": {"too few correspondences (2 < 3)": 1}}
    assert doc["results"][0]["mean_time_s"] == pytest.approx(0.5)  # bop_row writes 0.5 s
    assert "too few correspondences (2 &lt; 3)" in (out / "report.html").read_text()
