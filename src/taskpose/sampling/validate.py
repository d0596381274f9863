"""Controlled experiments: the task model against attempts along each axis (paper Fig. 1).

For each of the six axes, grid points through the sampling limits (the
other axes at 0) get ``trials`` valid attempts each at exactly that single-axis
displacement; the empirical success rate, with its 95 % Clopper-Pearson
interval, is set beside the model's p at the same θ. The paper ran 10
attempts per point ("controlled experiments", Sec. 4, Fig. 1).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import atomic_write
from ..parallel import make_executor
from ..stats import clopper_pearson, goal_verdict
from ..tasks import AXES, Task, load_task
from .log import run_metadata, write_log
from ..setups.registry import DEFAULT_SETUP
from .runner import Job, SetupCache, options_key, run_jobs, teach
from .validation_file import write_validation_csv

__all__ = ["axis_grid", "ValidationResult", "validate", "write_validation", "plot_validation"]

#: Attempts at a point are re-run until ``trials`` are valid, at most this many rounds.
MAX_ROUNDS = 5


def axis_grid(limits, points: int) -> list[np.ndarray]:
    """Per axis, ``points`` values evenly through [low, high], with 0 (the canonical grasp) added.

    Returns
    -------
    list of 6 arrays of increasing values, m or rad
    """
    if points < 2:
        raise InputError(f"need at least 2 grid points per axis, got {points}", field="points")
    lim = np.asarray(limits, dtype=np.float64)
    return [np.unique(np.r_[np.linspace(lo, hi, points), 0.0]) for lo, hi in lim]


@dataclass(frozen=True)
class ValidationResult:
    """Rows of the controlled experiments and their summary.

    Attributes
    ----------
    rows : list of dict, one per grid point (axis, value, trials, successes, rate,
        ci_low, ci_high, p_model, inside, invalid, ess: Kish's effective number
        of samples behind p_model, NaN for a model that is not a ``SuccessModel``)
    summary : dict, per axis MAE |rate − p| and share of points with p inside the
        interval, and the same over all points
    attempts : list of Attempt, every attempt run (valid and invalid), by index
    T_marker_grasp : (4, 4) float, the taught marker-to-grasp offset used
    setup_name, setup_version : str, the setup the attempts ran in (its ``name`` and ``version``)
    goal : dict, ``goal_verdict`` of the summary
    """

    rows: list
    summary: dict
    attempts: list
    T_marker_grasp: np.ndarray
    setup_name: str = ""
    setup_version: str = ""

    @property
    def goal(self) -> dict:
        return goal_verdict([s["mae"] for axis, s in self.summary.items() if axis != "all"],
                            self.summary["all"]["inside_share"])


def _summary(rows) -> dict:
    out = {}
    for axis in AXES + ("all",):
        sel = [r for r in rows if axis == "all" or r["axis"] == axis]
        out[axis] = {"points": len(sel),
                     "mae": float(np.mean([abs(r["rate"] - r["p_model"]) for r in sel])),
                     "inside_share": float(np.mean([r["inside"] for r in sel]))}
    return out


def validate(task, model, *, trials: int = 10, points: int = 9, seed: int = 0, setup: str = DEFAULT_SETUP,
             setup_options=None, executor=None, workers: int | None = 1, confidence: float = 0.95) -> ValidationResult:
    """Run the controlled per-axis experiments of Fig. 1 against ``model``.

    Parameters
    ----------
    task : Task or name / path
    model : a fitted model with ``predict_proba((M, 6)) -> (M,)``, or its .npz path (any task model:
        ``taskpose.success.load_task_model``)
    trials : int, valid attempts per grid point (the paper: 10)
    points : int, grid points per axis through the limits (0 is added when missing)
    seed : int; setup, setup_options : as ``collect_samples``
    executor / workers : where attempts run

    Returns
    -------
    ValidationResult
    """
    task = task if isinstance(task, Task) else load_task(task)
    if trials < 1:
        raise InputError(f"need at least 1 trial per point, got {trials}", field="trials")
    if isinstance(model, (str, Path)):
        from ..success import load_task_model

        model = load_task_model(model)
    options = options_key(setup_options)
    setups = SetupCache()
    local = setups.get(task, setup, options)
    T = tuple(float(v) for v in teach(local, seed).ravel())
    grid = axis_grid(task.limits, points)
    targets = []                                   # (axis, value) per grid point
    for k, values in enumerate(grid):
        targets.extend((k, float(v)) for v in values)
    valid_count = [0] * len(targets)
    successes = [0] * len(targets)
    invalid = [0] * len(targets)
    attempts = []
    next_index = 0
    own = executor is None
    executor = make_executor(workers) if own else executor
    try:
        for _ in range(MAX_ROUNDS):
            jobs, owner = [], {}
            for j, (k, v) in enumerate(targets):
                for _ in range(trials - valid_count[j]):
                    theta = np.zeros(6)
                    theta[k] = v
                    jobs.append(Job(task, setup, options, T, int(seed), next_index, tuple(theta)))
                    owner[next_index] = j
                    next_index += 1
            if not jobs:
                break
            for a in run_jobs(executor, jobs, setups=setups):
                j = owner[a.index]
                attempts.append(a)
                if a.valid:
                    valid_count[j] += 1
                    successes[j] += a.y
                else:
                    invalid[j] += 1
    finally:
        if own:
            executor.close()
    thetas = np.zeros((len(targets), 6))
    for j, (k, v) in enumerate(targets):
        thetas[j, k] = v
    p = np.asarray(model.predict_proba(thetas), dtype=np.float64)
    ess = _effective_samples(model, thetas)
    rows = []
    for j, (k, v) in enumerate(targets):
        n = valid_count[j]
        if n == 0:
            lo, hi, rate = 0.0, 1.0, math.nan
        else:
            lo, hi = clopper_pearson(successes[j], n, confidence)
            rate = successes[j] / n
        rows.append({"axis": AXES[k], "value": v, "trials": n, "successes": successes[j], "rate": rate,
                     "ci_low": lo, "ci_high": hi, "p_model": float(p[j]),
                     "inside": bool(lo <= p[j] <= hi), "invalid": invalid[j], "ess": float(ess[j])})
    attempts.sort(key=lambda a: a.index)
    return ValidationResult(rows=rows, summary=_summary([r for r in rows if r["trials"] > 0]), attempts=attempts,
                            T_marker_grasp=np.array(T).reshape(4, 4), setup_name=local.name,
                            setup_version=local.version)


def _effective_samples(model, thetas) -> np.ndarray:
    """How many samples p_model rests on at each point: where it disagrees with the rates, few often do."""
    from ..success import SuccessModel
    from ..success.diagnostics import effective_sample_size

    if isinstance(model, SuccessModel):
        return np.asarray(effective_sample_size(model, thetas), dtype=np.float64)
    return np.full(len(thetas), np.nan)


def write_validation(result: ValidationResult, out_dir, task: Task, model=None, *, setup_name=None,
                     setup_version=None, seed: int = 0) -> dict:
    """Write ``validation.csv``, ``summary.json``, ``attempts.csv`` and the figure (PNG, PDF) into ``out_dir``.

    ``setup_name`` and ``setup_version`` (in ``attempts.csv``'s header) default to the result's.

    Returns
    -------
    dict name -> path of every file written
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "validation.csv", "summary": out / "summary.json", "attempts": out / "attempts.csv",
             "png": out / "validation.png", "pdf": out / "validation.pdf"}
    write_validation_csv(paths["csv"], result.rows, task)
    with atomic_write(paths["summary"]) as fh:
        json.dump({"task": task.name, "summary": result.summary, "goal": result.goal}, fh, indent=2)
        fh.write("\n")
    # a finished run: one atomic write, in the format of a sample log
    meta = run_metadata(task, result.setup_name if setup_name is None else setup_name,
                        result.setup_version if setup_version is None else setup_version, seed, result.T_marker_grasp)
    write_log(paths["attempts"], meta, result.attempts)
    plot_validation(result, task, model, paths["png"], paths["pdf"])
    return paths


def plot_validation(result: ValidationResult, task: Task, model, *out_paths) -> None:
    """Fig. 1 of the paper: one panel per axis, empirical rates with their intervals and the model's p."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(11, 6.5), constrained_layout=True)
    for k, (axis, ax) in enumerate(zip(AXES, axes.ravel())):
        scale, unit = (1e3, "mm") if k < 3 else (180.0 / np.pi, "deg")
        rows = [r for r in result.rows if r["axis"] == axis and r["trials"] > 0]
        x = np.array([r["value"] for r in rows]) * scale
        rate = np.array([r["rate"] for r in rows])
        err = np.array([[r["rate"] - r["ci_low"], r["ci_high"] - r["rate"]] for r in rows]).T
        lo, hi = task.limits[k]
        if model is not None and hasattr(model, "predict_proba"):
            dense = np.linspace(lo, hi, 201)
            th = np.zeros((len(dense), 6))
            th[:, k] = dense
            ax.plot(dense * scale, model.predict_proba(th), color="C0", label="model p")
        else:
            ax.plot(x, [r["p_model"] for r in rows], color="C0", label="model p")
        ax.errorbar(x, rate, yerr=np.clip(err, 0, None) if len(rows) else None, fmt="o", color="C1", capsize=3,
                    label=f"empirical ({rows[0]['trials'] if rows else 0} trials, 95% CI)")
        s = result.summary.get(axis)
        ax.set_title(f"{axis}: MAE {s['mae']:.2f}, inside {s['inside_share']:.0%}" if s else axis)
        ax.set_xlabel(f"{axis} ({unit})")
        ax.set_ylim(-0.05, 1.05)
        margin = 0.04 * (hi - lo) * scale
        ax.set_xlim(lo * scale - margin, hi * scale + margin)
        if k % 3 == 0:
            ax.set_ylabel("P(success)")
    axes.ravel()[0].legend(loc="lower left", fontsize=8)
    fig.suptitle(f"{task.name}: controlled experiments against the task model")
    for path in out_paths:
        fig.savefig(path, dpi=120)
    plt.close(fig)
