"""A dataset's task models: which file of ``tasks/`` is the paper's and which the default.

A dataset ships every task model it has per task (``tasks/<task>.npz``, the paper's
Nadaraya-Watson, and ``tasks/<task>_boundary.npz``) and one index of them,
``tasks/task_models.json`` (format ``taskpose-task-models 1``)::

    {"format": "taskpose-task-models 1", "default_estimator": "nw",
     "tasks": {"task1": {"paper": "task1.npz", "default": "task1.npz",
                         "nw": "task1.npz", "boundary": "task1_boundary.npz"}, ...}}

Each task maps a choice (``taskpose.success.TASK_MODEL_CHOICES``: the roles ``paper`` and
``default``, and each estimator's name) to a file of ``tasks/``. ``default`` follows
``taskpose.success.DEFAULT_ESTIMATOR`` when the dataset is built (the paper's when that
model is missing). A dataset without the index (built before it existed) has one model per
task, the file its task file names: that is the paper's, and also the default.
"""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError
from ..files import atomic_write
from ..formats import check_format
from ..inputs import check_name, confined, read_json

__all__ = ["INDEX_NAME", "INDEX_FORMAT", "build_index", "write_index", "read_index", "index_file"]

INDEX_NAME = "task_models.json"
INDEX_FORMAT = "taskpose-task-models 1"


def build_index(folder, task_names) -> dict:
    """The index of the task models present in ``folder`` (a dataset's ``tasks/``).

    A task's ``<task>_<estimator>.npz`` is listed under its estimator when its ``format``
    member is that estimator's (``success.task_models.FORMATS``; a file of another format
    is an InputError naming it); ``paper`` is the nw file, ``default`` the file of
    ``DEFAULT_ESTIMATOR`` when present, else the paper's. A task without a paper's
    model file is left out.
    """
    from ..success.task_models import DEFAULT_ESTIMATOR, ESTIMATORS, FORMATS, PAPER_ESTIMATOR, model_file_name
    from ..success.task_models import model_format

    folder = Path(folder)
    tasks = {}
    for name in task_names:
        entry = {}
        for estimator in ESTIMATORS:
            path = folder / model_file_name(name, estimator)
            if not path.is_file():
                continue
            fmt = model_format(path)
            if FORMATS.get(fmt) != estimator:
                raise InputError(f"expected a {estimator} model (format of {estimator}), the file's format is "
                                 f"{fmt!r}", path=path, field="format")
            entry[estimator] = path.name
        if PAPER_ESTIMATOR not in entry:
            continue
        entry["paper"] = entry[PAPER_ESTIMATOR]
        entry["default"] = entry.get(DEFAULT_ESTIMATOR, entry["paper"])
        tasks[name] = {k: entry[k] for k in ("paper", "default", *ESTIMATORS) if k in entry}
    return {"format": INDEX_FORMAT, "default_estimator": DEFAULT_ESTIMATOR, "tasks": tasks}


def write_index(folder, task_names) -> dict:
    """Write ``folder/task_models.json`` (``build_index``) atomically; returns it."""
    doc = build_index(folder, task_names)
    with atomic_write(Path(folder) / INDEX_NAME) as fh:
        json.dump(doc, fh, indent=2)
        fh.write("\n")
    return doc


def read_index(folder) -> dict | None:
    """The index of ``folder`` (a dataset's ``tasks/``) checked: task -> {choice: file name}; None without one.

    Raises
    ------
    InputError : naming the file and field: not this format, a task or choice that is not a
        safe name, a file name that is not a string
    """
    path = Path(folder) / INDEX_NAME
    if not path.is_file():
        return None
    doc = read_json(path, "task model index")
    if not isinstance(doc, dict):
        raise InputError(f"not a task model index (expected format {INDEX_FORMAT!r})", path=path, field="format")
    check_format(doc.get("format"), INDEX_FORMAT.split()[0], path=path, what="a task model index", required=True,
                 json=True)
    tasks = doc.get("tasks")
    if not isinstance(tasks, dict):
        raise InputError("expected an object of tasks", path=path, field="tasks")
    out = {}
    for name, entry in tasks.items():
        check_name(name, path=path, field=f"tasks.{name}", what="task name")
        if not isinstance(entry, dict):
            raise InputError("expected an object of choice -> file", path=path, field=f"tasks.{name}")
        for choice, file in entry.items():
            check_name(choice, path=path, field=f"tasks.{name}", what="task model choice")
            check_name(file, path=path, field=f"tasks.{name}.{choice}", what="model file name")
        out[name] = dict(entry)
    return out


def index_file(folder, root, task_name: str, choice: str) -> Path | None:
    """The model file of ``task_name`` for ``choice`` in a dataset's ``tasks/`` folder.

    Parameters
    ----------
    folder : the dataset's ``tasks/``; root : the dataset (the file must lie inside it)
    task_name : str; choice : one of ``TASK_MODEL_CHOICES``

    Returns
    -------
    Path, or None when the dataset has no index (then the task file's model is the paper's and
    the default, and no other choice exists)

    Raises
    ------
    InputError : an unknown choice; a choice the dataset does not ship for this task, naming
        what it does ship; a task missing from the index
    """
    from ..success.task_models import TASK_MODEL_CHOICES

    if choice not in TASK_MODEL_CHOICES:
        raise InputError(f"unknown task model {choice!r}; choose one of {', '.join(TASK_MODEL_CHOICES)}",
                         field="task_model")
    index = read_index(folder)
    path = Path(folder) / INDEX_NAME
    if index is None:
        if choice in ("default", "paper", "nw"):
            return None
        raise InputError(f"this dataset ships one model per task, the paper's (no {INDEX_NAME}: built before "
                         f"datasets shipped both); task model {choice!r} is not in it", path=folder,
                         field="task_model")
    if task_name not in index:
        raise InputError(f"task {task_name} has no entry", path=path, field="tasks")
    entry = index[task_name]
    if choice not in entry:
        raise InputError(f"task {task_name} has no {choice!r} model in this dataset (it has: "
                         f"{', '.join(entry)})", path=path, field=f"tasks.{task_name}")
    return confined(entry[choice], folder, root, path=path, field=f"tasks.{task_name}.{choice}")
