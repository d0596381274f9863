import json

import numpy as np
import pytest

from taskpose.errors import InputError
from taskpose.tasks import builtin_task_names, load_task, save_task


def test_builtin_tasks_hold_table1_in_si():
    tables = json.loads(open(__import__("taskpose").__path__[0] + "/data/paper_tables.json").read())
    assert builtin_task_names() == ["task1", "task2", "task3", "task4"]
    for name in builtin_task_names():
        task = load_task(name)
        lim = np.array(tables["tasks"][name]["limits"])
        np.testing.assert_allclose(task.limits[:3], lim[:3])
        np.testing.assert_allclose(np.rad2deg(task.limits[3:]), lim[3:])


def test_round_trip(tmp_path):
    task = load_task("task2")
    save_task(task, tmp_path / "t.json")
    again = load_task(tmp_path / "t.json")
    assert again.sha256 == task.sha256


@pytest.mark.parametrize("edit,field", [
    (lambda d: d.pop("tau_t"), "tau_t"),
    (lambda d: d["limits"].__setitem__("tx", [0.01, -0.01]), "limits.tx"),
    (lambda d: d["limits"].__setitem__("rx", [-15, 15]), "limits.rx"),
    (lambda d: d["f_max"].pop("carry"), "f_max"),
    (lambda d: d.__setitem__("T_model_grasp", [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "T_model_grasp"),
])
def test_bad_task_files_name_the_field(tmp_path, edit, field):
    doc = load_task("task1").to_json()
    edit(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as info:
        load_task(path)
    assert str(path) in str(info.value) and field in str(info.value)


def test_unknown_task():
    with pytest.raises(InputError, match="unknown task"):
        load_task("task9")
