"""`taskpose evaluate` end to end on a hand-written BOP folder with a task and a fitted model."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from taskpose.cli import main
from taskpose.se3 import phi
from taskpose.success import SuccessModel
from taskpose.tasks import load_task, save_task

TINY = Path(__file__).parent / "fixtures" / "bop_tiny"


@pytest.fixture
def bop_with_task(tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(TINY, root)
    task = load_task("task1")
    rng = np.random.default_rng(0)
    lim = task.limits
    theta = rng.uniform(lim[:, 0], lim[:, 1], (400, 6))
    y = (np.abs(theta[:, 0]) < 0.004).astype(int)  # succeeds while |tx| < 4 mm
    model = SuccessModel(bandwidth=[0.001, 0.001, 0.001, 0.02, 0.002, 0.002], limits=lim).fit(theta, y)
    (root / "tasks").mkdir()
    model.save(root / "tasks" / "task1.npz")
    from dataclasses import replace

    save_task(replace(task, model="task1.npz", path=None), root / "tasks" / "task1.json")
    return root, model


def _row(im_id, obj_id, T, score=1.0):
    R = " ".join(f"{v:.9f}" for v in T[:3, :3].ravel())
    t = " ".join(f"{v:.6f}" for v in T[:3, 3] * 1000)
    return f"1,{im_id},{obj_id},{score},{R},{t},0.2"


def test_evaluate_on_a_bop_folder(bop_with_task, tmp_path):
    root, model = bop_with_task
    T0 = np.eye(4)
    T0[:3, 3] = [0, 0, 0.49]  # scene_gt of both images, object 1
    shifted = T0 @ phi([0.002, 0, 0, 0, 0, 0])
    far = T0 @ phi([0.008, 0, 0, 0, 0, 0])
    res = tmp_path / "shift_bop-test.csv"
    res.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + _row(0, 1, shifted) + "\n" + _row(1, 1, far) + "\n"
                   + _row(1, 2, T0) + "\n")  # object 2 is no target of image 1
    out = tmp_path / "out"
    assert main(["evaluate", "--dataset", str(root), "--results", str(res), "-o", str(out), "--n-boot", "50",
                 "--no-figures"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["results"][0]["method"] == "shift"
    assert doc["results"][0]["matching"]["other_objects"] == 1
    import csv

    rows = list(csv.DictReader(open(out / "scores.csv")))
    by_im = {int(r["im_id"]): r for r in rows}
    p_near = model.predict_proba(np.array([[0.002, 0, 0, 0, 0, 0]]))[0]
    p_far = model.predict_proba(np.array([[0.008, 0, 0, 0, 0, 0]]))[0]
    assert float(by_im[0]["p"]) == pytest.approx(p_near, rel=1e-6)
    assert float(by_im[1]["p"]) == pytest.approx(p_far, rel=1e-6, abs=1e-9)
    assert float(by_im[0]["adc_m"]) == pytest.approx(0.002, rel=1e-6)  # a pure translation
    assert float(by_im[0]["te_m"]) == pytest.approx(0.002, rel=1e-6)
    # image 0 has no task in the targets: it gets the only task of its object
    assert by_im[0]["task"] == "task1" and by_im[1]["setting"] == "multi"
