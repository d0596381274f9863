"""How well a task model agrees with controlled experiments along each axis (paper Fig. 1).

A controlled experiment measures the task's success rate at grid points on
each axis through the canonical grasp (``taskpose validate``). Its rates are
facts of the task, not of a model, so any model of the same task can be held
against them: the mean |p − rate| per axis, and the share of points where p
lies inside the rate's 95 % Clopper-Pearson interval, judged against the goal
of a validated model (``taskpose.sampling.validate.goal_verdict``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sampling.validate import clopper_pearson, goal_verdict
from ..tasks import AXES
from .figures import read_controlled

__all__ = ["agreement", "dataset_controlled", "file_sampling_sha256"]



def file_sampling_sha256(path) -> str | None:
    """The ``# sampling_sha256:`` header value of a controlled-experiment CSV, or None."""
    with open(path, newline="") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].partition(":")
            if key.strip() == "sampling_sha256":
                return value.strip()
    return None


def dataset_controlled(dataset, task) -> tuple[Path | None, str | None]:
    """The controlled experiment shipped with ``task`` in the dataset (``tasks/<task>_validation.csv``).

    Returns (path, None) when it exists and was run on the task as it is now
    (same ``sampling_sha256``, or no hash recorded), (None, reason) when it was
    run on other limits or physics, (None, None) when there is none.
    """
    root = getattr(dataset, "root", None)
    if root is None:
        return None, None
    path = Path(root) / "tasks" / f"{task.name}_validation.csv"
    if not path.is_file():
        return None, None
    recorded = file_sampling_sha256(path)
    if recorded is not None and recorded != task.sampling_sha256:
        return None, (f"{path.name} was measured on another version of {task.name} (sampling_sha256 "
                      f"{recorded[:12]}..., the task's is {task.sampling_sha256[:12]}...): not used")
    return path, None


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
