"""The executed truth: every estimate's grasp run in its task's cell.

The paper could check its success model only along single axes (Fig. 1): a
robot attempt took a minute. With a simulated (or a spare real) cell the
benchmark can do what the paper could not: run the task at the very grasp
each estimate would give the robot, K times, and set the success rate the
robot achieves beside the score P(X=1 | θ̂) the benchmark gives.

For every targeted instance of every results file, ``execute``

1. matches estimates to ground truth exactly as ``evaluate`` does and takes
   the θ̂ that ``evaluate`` scores: the grasp residual resolved through the
   task's symmetries (``metrics.resolve_symmetry``);
2. runs K attempts of Algorithm 1 at exactly that θ̂ (``sampling.procedure.attempt``
   with θ given), beyond the sampling limits too, so that "the task always
   fails beyond Table 1" is measured, not assumed (``outside`` caps how many
   such rows are run per task; the rest are *assumed* to fail, and say so);
3. writes every attempt to an append-only, fsynced, locked log
   (``executions.csv``; a killed run resumes and repeats nothing) and one row
   per estimate with its rate and 95 % Clopper-Pearson interval
   (``executed.csv``, read by ``evaluate --executed``).
4. writes ``execution.json`` last: counts, speed, and the SHA-256 and size of the
   ``executed.csv`` it goes with (``truth.check_execution_set``: ``evaluate`` refuses an
   ``executed.csv`` that a killed run left without its ``execution.json``). Both are
   derived from the log and rewritten on every run, so running ``execute`` again repairs
   them. ``attempts_run``, ``seconds`` and ``attempts_per_second`` of ``execution.json``
   are those of the call that wrote it (a resumed run counts only its own attempts); the
   rest of both files is the same, byte for byte, for a resumed and an uninterrupted run.

Each row has its own seed (from the run seed and the row's key), so a row's
attempts do not depend on which other results files are executed with it,
nor on the number of workers. Invalid attempts (marker not seen, a cell
fault) are re-run, in up to ``MAX_ROUNDS`` rounds, until K are valid.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from ..files import exclusive_lock, sha256_file
from ..parallel import progress_bar
from ..sampling.plan import AttemptPlan, describe_option, log_cell, open_attempt_log
from ..sampling.runner import Job
from ..setups.registry import DEFAULT_SETUP
from ..tasks import AXES
from . import metrics

__all__ = ["EXECUTION_LOG_FORMAT", "LOG_COLUMNS", "MAX_ROUNDS", "PlannedRow", "ExecutionResult",
           "ground_truth_fingerprint", "plan_execution", "execute"]

EXECUTION_LOG_FORMAT = "taskpose-execution-log 1"
LOG_COLUMNS = ("job", "method", "scene_id", "im_id", "obj_id", "slot", "task", "trial", "tx", "ty", "tz", "rx", "ry",
               "rz", "y", "status", "reason", "f_grasp", "f_carry", "f_install", "err_t", "err_r", "seed")
#: Rounds of attempts per row: invalid attempts (no sample) are re-run until K are valid, at most this often.
MAX_ROUNDS = 3
#: Header keys that must agree for a log to be resumed.
RESUME_KEYS = ("format", "dataset_sha256", "plan_sha256", "trials", "seed", "setup", "setup_options", "outside")


class _Unscored:
    """A stand-in task model: execution needs θ̂, never p."""

    @staticmethod
    def predict_proba(theta):
        return np.zeros(len(np.atleast_2d(theta)))


@dataclass(frozen=True)
class PlannedRow:
    """One targeted instance of one method, and what ``execute`` does with it.

    Attributes
    ----------
    method, scene_id, im_id, obj_id, slot : the row's key (the key of its ``scores.csv`` row)
    task, setting : str
    symmetry, object_symmetry : int, the task and part symmetries θ̂ was resolved through (0: none);
        -1 without estimate
    theta : (6,) float, θ̂ in m and rad; NaN without estimate
    inside : bool, θ̂ within the task's sampling limits
    executed : "yes" (run K times), "assumed" (beyond the limits, over the ``outside`` cap:
        assumed to fail) or "missing" (no estimate: the robot has nothing to act on)
    seed : int, the row's own seed
    """

    method: str
    scene_id: int
    im_id: int
    obj_id: int
    slot: int
    task: str
    setting: str
    symmetry: int
    object_symmetry: int
    theta: tuple
    inside: bool
    executed: str
    seed: int

    @property
    def key(self) -> tuple:
        return (self.method, self.scene_id, self.im_id, self.obj_id, self.slot)


@dataclass(frozen=True)
class ExecutionResult:
    """What ``execute`` wrote and measured.

    Attributes
    ----------
    rows : list of dict, the rows of ``executed.csv``
    log : Path of ``executions.csv``; executed : Path of ``executed.csv``; summary : Path of ``execution.json``
    attempts_run : int, attempts run by this call (a resumed run counts only its own)
    seconds : float, wall time of those attempts
    """

    rows: list
    log: Path
    executed: Path
    summary: Path
    attempts_run: int
    seconds: float

    @property
    def attempts_per_second(self) -> float:
        return self.attempts_run / self.seconds if self.seconds > 0 else math.nan


def ground_truth_fingerprint(dataset) -> str:
    """SHA-256 of what executions depend on: the targets, every ground-truth pose, the task files.

    Works on any object with the dataset interface (``targets``, ``gt``, ``tasks``), so
    results executed on one dataset are refused on another.
    """
    h = hashlib.sha256()
    targets = sorted(dataset.targets(), key=lambda t: (t.scene_id, t.im_id, t.obj_id))
    for t in targets:
        h.update(f"{t.scene_id},{t.im_id},{t.obj_id},{t.inst_count},{t.task},{t.setting};".encode())
    for scene_id, im_id in sorted({(t.scene_id, t.im_id) for t in targets}):
        for g in dataset.gt(scene_id, im_id):
            h.update(f"{g.obj_id}:".encode() + np.round(np.asarray(g.T_sensor_model, np.float64), 12).tobytes())
    for name, task in sorted((dataset.tasks() or {}).items()):
        h.update(f"{name}={task.sha256};".encode())
    return h.hexdigest()


def _row_seed(seed: int, key: tuple) -> int:
    digest = hashlib.sha256(json.dumps([int(seed), *map(str, key)]).encode()).digest()
    return int.from_bytes(digest[:8], "little") & (2**63 - 1)


def plan_execution(dataset, results, *, outside: int | None = None, seed: int = 0) -> list[PlannedRow]:
    """The rows to execute: θ̂ of every targeted instance of every results file, as ``evaluate`` scores it.

    Parameters
    ----------
    dataset : a dataset (``taskpose.dataset.load_dataset``)
    results : list of ``Results`` (``taskpose.results.read_results``), method names unique
    outside : int or None, at most this many rows beyond the limits executed per task (a seeded
        random choice); None executes them all
    seed : int, the run seed (row seeds and the choice of outside rows)

    Returns
    -------
    list of PlannedRow, in results order, then the order of the dataset's targets
    """
    from .scoring import EvaluationContext, score_results

    ctx = EvaluationContext(dataset, models={name: _Unscored() for name in dataset.tasks() or {}})
    targets = dataset.targets()
    rows = []
    for res in results:
        scored, counts = score_results(ctx, res, targets, bop_errors=False)
        if res.estimates and counts.matched == 0:
            raise InputError(f"none of its {len(res.estimates)} estimates matches a target of this dataset "
                             f"({counts.absent_images} for images it does not have, {counts.other_objects} for "
                             "other objects): results of another dataset?", path=res.path)
        for r in scored:
            if r["status"] not in ("ok", "missing") or not r["task"]:
                continue  # no ground truth or no task: nothing a cell could run
            key = (res.method, int(r["scene_id"]), int(r["im_id"]), int(r["obj_id"]), int(r["slot"]))
            task = ctx.tasks()[r["task"]]
            if r["status"] == "missing":
                theta, sym, obj_sym, inside, what = (math.nan,) * 6, -1, -1, False, "missing"
            else:
                theta = tuple(float(r[a]) for a in AXES)
                sym, obj_sym = int(r["symmetry"]), int(r["object_symmetry"])
                inside = bool(metrics.limit_extent(theta, task.limits) <= 1.0)
                what = "yes"
            rows.append(PlannedRow(*key, task=r["task"], setting=r["setting"] or "", symmetry=sym,
                                   object_symmetry=obj_sym, theta=theta, inside=inside, executed=what,
                                   seed=_row_seed(seed, key)))
    if outside is None:
        return rows
    if outside < 0:
        raise InputError(f"--outside must be >= 0, got {outside}", field="outside")
    chosen = set()
    for task in sorted({r.task for r in rows}):
        beyond = [r for r in rows if r.task == task and r.executed == "yes" and not r.inside]
        beyond.sort(key=lambda r: r.seed)  # the row seeds are hashes: a seeded random choice
        chosen.update(r.key for r in beyond[:outside])
    return [r if r.executed != "yes" or r.inside or r.key in chosen else _replace(r, executed="assumed")
            for r in rows]


def _replace(row: PlannedRow, **kw) -> PlannedRow:
    from dataclasses import replace

    return replace(row, **kw)


def _plan_sha256(rows) -> str:
    h = hashlib.sha256()
    for r in rows:
        h.update(json.dumps([*map(str, r.key), r.task, r.symmetry, r.object_symmetry, [repr(v) for v in r.theta],
                             r.executed]).encode())
    return h.hexdigest()


def _log_line(job: int, row: PlannedRow, trial: int, a) -> str:
    f = a.forces
    cells = [job, row.method, row.scene_id, row.im_id, row.obj_id, row.slot, row.task, trial,
             *np.asarray(a.theta, dtype=np.float64), int(a.y), a.status, a.reason.replace(",", ";"),
             f.get("grasp", math.nan), f.get("carry", math.nan), f.get("install", math.nan), a.err_t, a.err_r, a.seed]
    return ",".join(log_cell(c) for c in cells) + "\n"


def _read_log(path: Path):
    """Header metadata, the complete attempt rows of an execution log and the byte length up to its
    last whole line (a torn last line is not read)."""
    from ..inputs import read_attempt_log

    meta, records, end = read_attempt_log(path, LOG_COLUMNS, EXECUTION_LOG_FORMAT, "execution log")
    rows = []
    for number, rec in records:
        try:
            rows.append({"job": int(rec["job"]), "key": (rec["method"], int(rec["scene_id"]), int(rec["im_id"]),
                                                         int(rec["obj_id"]), int(rec["slot"])),
                         "trial": int(rec["trial"]), "y": int(rec["y"]), "valid": rec["status"] == "valid"})
        except ValueError as exc:
            raise InputError(f"bad attempt row: {exc}", path=path, row=number) from None
    return meta, rows, end


def _teach_all(tasks: dict, setup: str, options: tuple, seed: int, setups) -> dict:
    """Build every task's cell and teach its marker-to-grasp offset, before any attempt is logged."""
    from ..sampling.runner import SamplingError, teach

    taught = {}
    for name, task in sorted(tasks.items()):
        try:
            cell = setups.get(task, setup, options)
            taught[name] = (teach(cell, seed), cell.name, str(cell.version))
        except InputError:
            raise
        except SamplingError as exc:
            raise InputError(f"the cell of task {name} cannot be used: {exc}", field="setup") from None
        except Exception as exc:  # any failure to build a cell is the user's to see, before attempts run
            raise InputError(f"cannot build the cell of task {name} with setup {setup!r}: "
                             f"{type(exc).__name__}: {exc}", field="setup") from None
    return taught


def execute(dataset, results, out, *, trials: int = 10, seed: int = 0, outside: int | None = None,
            setup: str = DEFAULT_SETUP, setup_options=None, executor=None, workers: int | None = 1,
            progress: bool = True) -> ExecutionResult:
    """Run every estimate's θ̂ ``trials`` times in its task's cell; write the log and ``executed.csv``.

    Parameters
    ----------
    dataset : a dataset or its path
    results : list of results paths, or ``(name, path)`` pairs (as ``evaluate``)
    out : output folder: ``executions.csv`` (every attempt), ``executed.csv`` (one row per
        estimate), ``execution.json`` (counts and speed)
    trials : int, valid attempts per estimate (K)
    seed : int, run seed; each row's attempts use ``item_rng(row seed, trial)``
    outside : int or None, cap on rows beyond the limits executed per task (see ``plan_execution``)
    setup : a setup name ("sim-ur5", the default; "sim", "scripted", a plugin's) or "package.module:factory" (a real cell;
        ``taskpose.setups.make_setup``)
    setup_options : dict of keyword arguments of the setup factory
    executor / workers : where attempts run (``taskpose.parallel``)
    progress : show a progress bar

    Returns
    -------
    ExecutionResult
    """
    from ..sampling.runner import SetupCache, options_key
    from ..results import read_results
    from .scoring import unique_names
    from .truth import write_executed, write_execution_summary

    if int(trials) < 1:
        raise InputError(f"need at least 1 trial per estimate, got {trials}", field="trials")
    if isinstance(dataset, (str, Path)):
        from ..dataset import load_dataset

        dataset = load_dataset(dataset)
    loaded = []
    for item in results:
        name, path = item if isinstance(item, tuple) else (None, item)
        loaded.append(read_results(path, method=name))
    loaded = unique_names(loaded)
    rows = plan_execution(dataset, loaded, outside=outside, seed=seed)
    tasks = {name: t for name, t in (dataset.tasks() or {}).items() if any(r.task == name for r in rows)}
    options = options_key(setup_options)
    meta = {"format": EXECUTION_LOG_FORMAT, "dataset": str(getattr(dataset, "root", "")),
            "dataset_sha256": ground_truth_fingerprint(dataset), "plan_sha256": _plan_sha256(rows),
            "results": ";".join(f"{r.method}={Path(r.path).name}:"
                                f"{sha256_file(r.path) if Path(r.path).is_file() else '-'}" for r in loaded),
            "trials": str(int(trials)), "seed": str(int(seed)), "setup": setup,
            "setup_options": json.dumps([list(o) for o in options], default=describe_option),
            "outside": "all" if outside is None else str(int(outside)), "taskpose_version": __version__}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path, executed_path, summary_path = out / "executions.csv", out / "executed.csv", out / "execution.json"
    setups = SetupCache()
    with exclusive_lock(log_path):
        meta, logged, T_flat = _open_log(log_path, meta, tasks, setup, options, seed, setups)
        plan = AttemptPlan([r for r in rows if r.executed == "yes"], int(trials), MAX_ROUNDS, key=_row_key,
                           describe=_row_key)

        def job(row, trial):
            return Job(tasks[row.task], setup, options, T_flat[row.task], row.seed, trial, row.theta)

        bar = progress_bar(total=plan.first_round, desc="execute", unit="attempt") if progress else None
        try:
            with open(log_path, "a", encoding="utf-8") as fh:
                done = plan.run(logged, job=job, line=_log_line, fh=fh, log_path=log_path, executor=executor,
                                workers=workers, setups=setups, bar=bar)
        finally:
            if bar is not None:
                bar.close()
    outcomes, run, seconds = done.outcomes, done.run, done.seconds
    table = _executed_rows(rows, outcomes)
    write_executed(executed_path, table, meta)
    summary = _summary(table, meta, run, seconds)
    summary["executed"] = {"file": executed_path.name, "sha256": sha256_file(executed_path),
                           "size": executed_path.stat().st_size}
    write_execution_summary(summary_path, summary)
    return ExecutionResult(rows=table, log=log_path, executed=executed_path, summary=summary_path,
                           attempts_run=run, seconds=seconds)


def _row_key(row: PlannedRow) -> tuple:
    return row.key


def _open_log(log_path: Path, meta: dict, tasks: dict, setup: str, options: tuple, seed: int, setups):
    """Resume the log at ``log_path`` if it holds this run, else teach every cell and write a new header.

    Returns
    -------
    meta : the log's header; logged : its attempt rows; T_flat : task -> T_marker_grasp (16 floats)
    """
    def start(meta):
        for name, (T, cell_name, version) in _teach_all(tasks, setup, options, seed, setups).items():
            meta[f"T_marker_grasp.{name}"] = " ".join(repr(float(v)) for v in T.ravel())
            meta[f"cell.{name}"] = f"{cell_name} {version}"
        return meta

    meta, logged = open_attempt_log(log_path, meta, _read_log, RESUME_KEYS, LOG_COLUMNS, start,
                                    "already holds an execution of other results or parameters")
    return meta, logged, {name: tuple(float(v) for v in meta[f"T_marker_grasp.{name}"].split()) for name in tasks}


def _executed_rows(rows, outcomes) -> list[dict]:
    """The rows of ``executed.csv``: each estimate's valid trials, successes, rate and 95 % interval."""
    from ..stats import clopper_pearson

    table = []
    for r in rows:
        got = outcomes.get(r.key, [])
        n_valid = sum(v for _, v in got)
        s = sum(y for y, v in got if v)
        rec = {"method": r.method, "scene_id": r.scene_id, "im_id": r.im_id, "obj_id": r.obj_id, "slot": r.slot,
               "task": r.task, "setting": r.setting, "symmetry": r.symmetry, "object_symmetry": r.object_symmetry,
               **dict(zip(AXES, r.theta)), "inside": int(r.inside), "executed": r.executed,
               "trials": n_valid, "successes": s, "invalid": len(got) - n_valid,
               # a row beyond the cap, or without estimate, fails by assumption; one with no valid trial is unknown
               "rate": s / n_valid if n_valid else (0.0 if r.executed in ("assumed", "missing") else math.nan),
               "ci_low": math.nan, "ci_high": math.nan}
        if n_valid:
            rec["ci_low"], rec["ci_high"] = clopper_pearson(s, n_valid)
        table.append(rec)
    return table


def _summary(table, meta, run, seconds) -> dict:
    """Counts per task and method: rows executed, assumed, missing; rates inside and beyond the limits."""
    per = {}
    for r in table:
        d = per.setdefault(r["task"], {}).setdefault(r["method"], {
            "rows": 0, "executed": 0, "assumed": 0, "missing": 0, "inside": 0, "attempts": 0, "successes": 0,
            "outside_executed": 0, "outside_successes": 0})
        d["rows"] += 1
        d["inside"] += int(r["inside"])
        if r["executed"] != "yes":
            d[r["executed"]] += 1
        else:
            d["executed"] += 1
            d["attempts"] += r["trials"]
            d["successes"] += r["successes"]
            if not r["inside"]:
                d["outside_executed"] += r["trials"]
                d["outside_successes"] += r["successes"]
    return {"parameters": {k: v for k, v in meta.items()
                                                           if not k.startswith(("T_marker_grasp.",))},
            "attempts_run": run, "seconds": seconds,
            "attempts_per_second": run / seconds if seconds > 0 else None, "per_task": per}
