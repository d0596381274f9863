"""How well a task model agrees with controlled experiments along each axis (paper Fig. 1).

A controlled experiment measures the task's success rate at grid points on
each axis through the canonical grasp (``taskpose validate``). Its rates are
facts of the task, not of a model, so any model of the same task can be held
against them: the mean |p − rate| per axis, and the share of points where p
lies inside the rate's 95 % Clopper-Pearson interval, judged against the goal
of a validated model (``taskpose.stats.goal_verdict``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..formats import read_header
from ..stats import clopper_pearson, goal_verdict
from ..tasks import AXES
from .figures import read_controlled

__all__ = ["agreement", "controlled_experiments", "file_sampling_sha256"]


def file_sampling_sha256(path) -> str | None:
    """The ``# sampling_sha256:`` header value of a controlled-experiment (or off-axis) CSV, or None."""
    with open(path, newline="") as fh:
        return read_header(fh)[0].get("sampling_sha256")


def _other_version(path, task) -> bool:
    """The file records a sampling hash, and it is not the task's: measured on other limits or physics."""
    recorded = file_sampling_sha256(path)
    return recorded is not None and recorded != task.sampling_sha256


def controlled_experiments(dataset, tasks, given=None, *, suffix: str = "_validation.csv",
                           what: str = "controlled experiment") -> tuple[dict, list]:
    """The controlled experiment to hold each task's model against, and notes on what was left out.

    A task's experiment is the one ``given`` for it (used even if measured on another version of
    the task, with a note), else the dataset's ``tasks/<task>_validation.csv`` when that was
    measured on the task as it is now (same ``sampling_sha256``, or none recorded).

    Parameters
    ----------
    dataset : object with ``root`` (a dataset folder), or None
    tasks : dict name -> Task
    given : dict name -> path, optional
    suffix, what : the dataset's file of each task is ``tasks/<task><suffix>``; ``what`` names it
        in the notes (the held-out off-axis points: ``_offaxis.csv``, "off-axis points")

    Returns
    -------
    ({task name: Path}, [note, ...])
    """
    given = given or {}
    found, notes = {}, []
    for name in sorted(set(given) - set(tasks)):
        notes.append(f"{what} given for {name}, which is not a task of the dataset: not used")
    root = getattr(dataset, "root", None)
    for name, task in sorted(tasks.items()):
        if name in given:
            path = Path(given[name])
            if path.is_file() and _other_version(path, task):
                notes.append(f"{what} {path.name} was measured on another version of {name}; "
                             "used as given")
            found[name] = path
            continue
        path = Path(root) / "tasks" / f"{name}{suffix}" if root is not None else None
        if path is None or not path.is_file():
            continue
        if _other_version(path, task):
            notes.append(f"{path.name} was measured on another version of {name} (its sampling_sha256 is not the "
                         "task's): not used")
            continue
        found[name] = path
    return found, notes


def agreement(controlled, model, confidence: float = 0.95) -> dict:
    """Per axis and over all points: mean |p − rate| and the share of p inside the rate's interval.

    Parameters
    ----------
    controlled : dict from ``figures.read_controlled`` (or a path to read)
    model : object with ``predict_proba((M, 6)) -> (M,)``
    confidence : of the Clopper-Pearson interval

    Returns
    -------
    {"axes": {axis: {"points", "trials", "mae", "inside_share"}}, "all": {...},
     "max_mae", "goal_met"}; ``inside_share`` (and ``goal_met``) is None where
    the file gives rates without trial counts.
    """
    if not isinstance(controlled, dict):
        controlled = read_controlled(controlled)
    axes, err, inside = {}, [], []
    for k, axis in enumerate(AXES):
        if axis not in controlled:
            continue
        values, rate, trials = controlled[axis]
        theta = np.zeros((len(values), 6))
        theta[:, k] = values
        p = np.asarray(model.predict_proba(theta), dtype=np.float64).reshape(-1)
        e = np.abs(p - rate)
        counted = bool(np.all(trials >= 2))   # rates alone (one "trial" per row) have no interval
        share = None
        if counted:
            lo, hi = clopper_pearson(np.rint(rate * trials), trials, confidence)
            hit = (p >= lo) & (p <= hi)
            share = float(hit.mean())
            inside.extend(hit.tolist())
        axes[axis] = {"points": int(len(values)), "trials": float(np.median(trials)), "mae": float(e.mean()),
                      "inside_share": share}
        err.extend(e.tolist())
    if not axes:
        return {"axes": {}, "all": None, "max_mae": None, "goal_met": None}
    complete = all(a["inside_share"] is not None for a in axes.values())
    overall = {"points": len(err), "mae": float(np.mean(err)),
               "inside_share": float(np.mean(inside)) if complete else None}
    max_mae = max(a["mae"] for a in axes.values())
    goal = goal_verdict([a["mae"] for a in axes.values()], overall["inside_share"])["met"] if complete else None
    return {"axes": axes, "all": overall, "max_mae": max_mae, "goal_met": goal}
