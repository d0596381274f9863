"""The whole chain with the real modules: build a tiny dataset, estimate, evaluate, report (~10 s)."""
import json

from taskpose.cli import main


def test_benchmark_on_a_tiny_built_dataset(tmp_path):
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
