import json

from taskpose.evaluation.report import render_report


def _summary(tmp_path, provisional):
    doc = {"format": "taskpose-evaluation", "created": "now", "aggregates": [], "results": [],
           "tasks": {"task1": {"part": "motor_cap_1", "model_provisional": provisional},
                     "task2": {"part": "motor_frame", "model_provisional": False}}}
    (tmp_path / "summary.json").write_text(json.dumps(doc))
    return render_report(tmp_path)


def test_provisional_task_models_are_flagged(tmp_path):
    html = _summary(tmp_path, True)
    assert "Provisional task models" in html
    banner = html.split("Provisional task models", 1)[1].split("</p>", 1)[0]
    assert "task1" in banner and "task2" not in banner


def test_no_banner_for_sampled_models(tmp_path):
    assert "Provisional task models" not in _summary(tmp_path, False)
