"""Held-out off-axis points: the task model against attempts where pose estimates land (issue 17, measure 2).

The controlled experiments (``taskpose.sampling.validate``, paper Fig. 1) test a
model on the six axes only, where one displacement is non-zero; pose estimates
are wrong on every axis at once. This measure draws displacements from where
estimates land, runs each in the task's cell, and holds the model's p against
the rates measured there:

- ``centred`` points: ``points`` draws of the centred design (half uniform in the
  limits, half a normal around the canonical grasp: ``procedure.sample_displacement``),
  each from its own stream seeded by a hash of ("offaxis", seed, point key), apart
  from every stream of ``taskpose sample`` (its attempts use ``item_rng(seed, k)``,
  its design ``SeedSequence(seed, spawn_key=(k, 1))``), so no sample of the fit shares
  a displacement or an attempt's randomness with the held-out points;
- ``executed`` points (optional): the θ̂ of every estimate that ``taskpose execute``
  ran inside the sampling limits (its ``executed.csv``), the grasps the benchmark scores.

Every point gets ``trials`` valid attempts (invalid ones re-run, at most ``MAX_ROUNDS``
rounds), each from ``item_rng(point seed, trial)``. The measures (``offaxis_measures``):

- mean |p − rate| over the points;
- the Brier score over every attempt, (1/N) Σ (p_i − y_ij)², against the baseline that
  predicts the pooled success rate r̄ everywhere, r̄ (1 − r̄); skill 1 − Brier / baseline;
- the reliability diagram: per tenth of p, the points' mean p against their mean rate,
  and |mean p − mean rate| in each bin holding at least ``BIN_MIN_POINTS`` points (the goal:
  at most ``GOAL_BIN_GAP`` in every such bin).

Files (``run_offaxis`` writes them into its folder)::

    offaxis_attempts.csv   every attempt (format taskpose-offaxis-log 1): append-only,
                           fsynced, locked; a killed run resumes and repeats nothing
    offaxis.csv            one row per point (format taskpose-offaxis 1): θ, trials,
                           successes, rate, 95 % interval, p of the model (``read_offaxis``)
    offaxis.json           the measures
    offaxis.png, .pdf      the reliability diagram and the distribution of p

The attempts do not depend on the model: running again into the same folder with
another model replays every attempt from the log and writes that model's files.
The rounds, the seeds and the resumption are those of ``taskpose.sampling.plan.AttemptPlan``,
as ``taskpose execute``'s. The measure lives in ``evaluation`` (not in ``sampling``,
beside the controlled experiments) because it reads the executed truth (``truth``) and
the benchmark and report read its files.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from ..files import atomic_write, exclusive_lock
from ..formats import check_format, format_header, read_header
from ..inputs import decode_text
from ..parallel import progress_bar
from ..sampling.plan import AttemptPlan, describe_option, log_cell, open_attempt_log
from ..setups.registry import DEFAULT_SETUP
from ..stats import BIN_MIN_POINTS, GOAL_BIN_GAP
from ..tasks import AXES, Task, load_task

__all__ = ["OFFAXIS_FORMAT", "LOG_FORMAT", "POINT_COLUMNS", "DEFAULT_POINTS", "DEFAULT_TRIALS", "BIN_MIN_POINTS",
           "GOAL_BIN_GAP", "OffAxisPoint", "OffAxisResult", "centred_points", "executed_points", "run_offaxis",
           "offaxis_measures", "read_offaxis", "write_offaxis_csv", "plot_reliability"]

OFFAXIS_FORMAT = "taskpose-offaxis 1"
LOG_FORMAT = "taskpose-offaxis-log 1"
POINT_COLUMNS = ("point", "source", "key", "tx", "ty", "tz", "rx", "ry", "rz", "trials", "successes", "invalid",
                 "rate", "ci_low", "ci_high", "p_model")
LOG_COLUMNS = ("job", "point", "trial", "tx", "ty", "tz", "rx", "ry", "rz", "y", "status", "reason", "seed")
#: Header keys that must agree for a log to be resumed (the model is not one: attempts do not depend on it).
RESUME_KEYS = ("format", "task", "sampling_sha256", "setup_kind", "setup_options", "setup", "setup_version", "seed",
               "trials", "plan_sha256")
#: Centred points per run (issue 17: at least 200) and valid attempts per point.
DEFAULT_POINTS = 200
DEFAULT_TRIALS = 10
#: Rounds of attempts: invalid attempts are re-run until every point has its trials, at most this often.
MAX_ROUNDS = 5
N_BINS = 10


@dataclass(frozen=True)
class OffAxisPoint:
    """One held-out displacement.

    Attributes
    ----------
    index : int, position in the plan (0-based)
    source : "centred" or "executed"
    key : str, what the point is: ``centred:<j>`` or ``executed:<method>/<scene>/<image>/<obj>/<slot>``
    theta : (6,) tuple of float, m and rad
    seed : int, the point's own seed (its attempts use ``item_rng(seed, trial)``)
    """

    index: int
    source: str
    key: str
    theta: tuple
    seed: int


@dataclass(frozen=True)
class OffAxisResult:
    """What ``run_offaxis`` measured and wrote.

    Attributes
    ----------
    rows : list of dict, one per point, the keys ``POINT_COLUMNS``
    measures : dict, ``offaxis_measures`` of the points
    info : dict, what the plan held: centred points, executed points used, and those left out (and why)
    paths : dict name -> Path of every file written
    attempts_run : int, attempts run by this call (a resumed run counts only its own)
    seconds : float, their wall time
    T_marker_grasp : (4, 4) float, the taught marker-to-grasp offset
    """

    rows: list
    measures: dict
    info: dict
    paths: dict
    attempts_run: int
    seconds: float
    T_marker_grasp: np.ndarray


def _point_seed(seed: int, key: str) -> int:
    digest = hashlib.sha256(json.dumps(["offaxis", int(seed), key]).encode()).digest()
    return int.from_bytes(digest[:8], "little") & (2**63 - 1)


def centred_points(task: Task, n: int, seed: int) -> list[OffAxisPoint]:
    """``n`` displacements of the centred design, each from its own stream (see the module docstring).

    Returns
    -------
    list of OffAxisPoint, source "centred", indices 0..n-1
    """
    from ..sampling.procedure import sample_displacement

    out = []
    for j in range(int(n)):
        key = f"centred:{j}"
        s = _point_seed(seed, key)
        theta = sample_displacement(task.limits, np.random.default_rng(s), "centred")
        out.append(OffAxisPoint(j, "centred", key, tuple(float(v) for v in theta), s))
    return out


def executed_points(task: Task, executed, seed: int, start: int = 0) -> tuple[list[OffAxisPoint], dict]:
    """The θ̂ that ``taskpose execute`` ran inside the sampling limits for ``task``, as held-out points.

    Parameters
    ----------
    task : Task
    executed : a path (an ``executed.csv`` or the ``execute`` folder holding one) or a list of them
    seed : int, the run seed (each point's seed is a hash of it and the estimate's key)
    start : int, index of the first point

    Returns
    -------
    points : list of OffAxisPoint, source "executed", in file and row order (a key seen twice once)
    info : dict, rows of the task used, and those left out: ``outside`` (θ̂ beyond the limits),
        ``not_executed`` (assumed or missing), ``duplicates``, ``other_tasks``
    """
    from .truth import check_execution_set, read_executed

    items = [executed] if isinstance(executed, (str, Path)) else list(executed)
    points, seen = [], set()
    info = {"files": [], "used": 0, "outside": 0, "not_executed": 0, "duplicates": 0, "other_tasks": 0}
    lim = np.asarray(task.limits, dtype=np.float64)
    for item in items:
        path = Path(item) / "executed.csv" if Path(item).is_dir() else Path(item)
        rows = read_executed(path)
        check_execution_set(path)
        info["files"].append(path.name)
        for r in rows:
            if r["task"] != task.name:
                info["other_tasks"] += 1
                continue
            theta = np.array([r[a] for a in AXES], dtype=np.float64)
            if r["executed"] != "yes" or not np.isfinite(theta).all():
                info["not_executed"] += 1
                continue
            if not np.all((theta >= lim[:, 0]) & (theta <= lim[:, 1])):
                info["outside"] += 1  # p = 0 there by definition: nothing of the model's form to test
                continue
            key = "executed:" + "/".join(str(r[k]) for k in ("method", "scene_id", "im_id", "obj_id", "slot"))
            if key in seen:
                info["duplicates"] += 1
                continue
            seen.add(key)
            points.append(OffAxisPoint(start + len(points), "executed", key, tuple(float(v) for v in theta),
                                       _point_seed(seed, key)))
    info["used"] = len(points)
    return points, info


def _plan_sha256(points, trials: int) -> str:
    h = hashlib.sha256(f"{int(trials)};".encode())
    for p in points:
        h.update(json.dumps([p.index, p.source, p.key, [repr(v) for v in p.theta], p.seed]).encode())
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------- the log
def _read_log(path: Path):
    """Header and complete attempt rows of an off-axis log; the byte length up to its last whole line."""
    from ..inputs import read_attempt_log

    meta, records, end = read_attempt_log(path, LOG_COLUMNS, LOG_FORMAT, "off-axis log")
    rows = []
    for number, rec in records:
        try:
            rows.append({"job": int(rec["job"]), "point": int(rec["point"]), "trial": int(rec["trial"]),
                         "y": int(rec["y"]), "valid": rec["status"] == "valid"})
        except ValueError as exc:
            raise InputError(f"bad attempt row: {exc}", path=path, row=number) from None
        if rows[-1]["y"] not in (0, 1) or rec["status"] not in ("valid", "invalid"):
            raise InputError("y must be 0 or 1 and status valid or invalid", path=path, row=number)
    return meta, rows, end


def _open_log(path: Path, meta: dict, teach_fn):
    """Resume the log at ``path`` if it holds this run (a torn last line cut), else teach and write a header.

    Returns (meta, logged rows, T_marker_grasp (4, 4)).
    """
    def start(meta):
        T = teach_fn()
        return {**meta, "T_marker_grasp": " ".join(repr(float(v)) for v in T.ravel())}

    meta, logged = open_attempt_log(path, meta, _read_log, RESUME_KEYS, LOG_COLUMNS, start,
                                    "holds the off-axis attempts of another run")
    try:
        T = np.array([float(v) for v in meta["T_marker_grasp"].split()], dtype=np.float64).reshape(4, 4)
    except (KeyError, ValueError):
        raise InputError("expected 16 numbers", path=path, field="T_marker_grasp") from None
    return meta, logged, T


def _point_index(p: OffAxisPoint) -> int:
    return p.index


def _describe_point(p: OffAxisPoint) -> str:
    return f"point {p.index}"


def _log_line(job: int, p: OffAxisPoint, trial: int, a) -> str:
    cells = [job, p.index, trial, *np.asarray(a.theta, dtype=np.float64), int(a.y), a.status,
             a.reason.replace(",", ";"), a.seed]
    return ",".join(log_cell(c) for c in cells) + "\n"


# ---------------------------------------------------------------------------------------------- the run
def run_offaxis(task, model, out, *, points: int = DEFAULT_POINTS, trials: int = DEFAULT_TRIALS, seed: int = 0,
                setup: str = DEFAULT_SETUP, setup_options=None, executed=None, executor=None, workers: int | None = 1,
                progress: bool = True, figure: bool = True) -> OffAxisResult:
    """Run the held-out off-axis points against ``model``; write the log, the points, the measures, the figure.

    Parameters
    ----------
    task : Task or name / path
    model : a fitted model with ``predict_proba((M, 6)) -> (M,)``, or its .npz path (any task model)
    out : output folder (``offaxis_attempts.csv`` in it is resumed when it holds this run)
    points : int, centred points (issue 17: at least 200)
    trials : int, valid attempts per point
    seed : int, run seed (points' seeds are hashes of it; the canonical grasp is taught with it,
        as the controlled experiments do)
    setup, setup_options : the cell ("sim-ur5", the default; "sim", "scripted", "module:factory"), as
        ``collect_samples``
    executed : None, or a path / list of paths of ``taskpose execute`` outputs (``executed.csv`` or
        its folder): their θ̂ inside the limits are held-out points too
    executor / workers : where attempts run
    progress : show a progress bar; figure : draw ``offaxis.png`` / ``.pdf``

    Returns
    -------
    OffAxisResult
    """
    from ..sampling.runner import Job, SetupCache, options_key, teach

    task = task if isinstance(task, Task) else load_task(task)
    if int(trials) < 1:
        raise InputError(f"need at least 1 trial per point, got {trials}", field="offaxis_trials")
    if int(points) < 0:
        raise InputError(f"the number of points must be >= 0, got {points}", field="offaxis_points")
    if isinstance(model, (str, Path)):
        from ..success import load_task_model

        model = load_task_model(model)
    plan = centred_points(task, int(points), seed)
    info = {"centred": len(plan), "executed": None}
    if executed:
        more, info["executed"] = executed_points(task, executed, seed, start=len(plan))
        plan = plan + more
    if not plan:
        raise InputError("no off-axis points: give --offaxis-points > 0 or executed estimates inside the limits",
                         field="offaxis_points")
    options = options_key(setup_options)
    setups = SetupCache()
    local = setups.get(task, setup, options)
    meta = {"format": LOG_FORMAT, "task": task.name, "task_sha256": task.sha256,
            "sampling_sha256": task.sampling_sha256, "setup_kind": setup,
            "setup_options": json.dumps([list(o) for o in options], default=describe_option), "setup": local.name,
            "setup_version": str(local.version), "seed": str(int(seed)), "trials": str(int(trials)),
            "points": str(len(plan)), "centred_points": str(info["centred"]),
            "executed_files": ";".join((info["executed"] or {}).get("files", [])) or "-",
            "plan_sha256": _plan_sha256(plan, int(trials)), "taskpose_version": __version__}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "offaxis_attempts.csv"
    with exclusive_lock(log_path):
        meta, logged, T = _open_log(log_path, meta, lambda: teach(local, seed))
        T_flat = tuple(float(v) for v in T.ravel())

        def job(p, trial):
            return Job(task, setup, options, T_flat, p.seed, trial, p.theta)

        attempts = AttemptPlan(plan, int(trials), MAX_ROUNDS, key=_point_index, describe=_describe_point)
        bar = progress_bar(total=attempts.first_round, desc=f"off-axis {task.name}", unit="attempt") \
            if progress else None
        try:
            with open(log_path, "a", encoding="utf-8") as fh:
                done = attempts.run(logged, job=job, line=_log_line, fh=fh, log_path=log_path, logged_key="point",
                                    executor=executor, workers=workers, setups=setups, bar=bar)
        finally:
            if bar is not None:
                bar.close()
    outcomes, run, seconds = done.outcomes, done.run, done.seconds
    rows = _point_rows(plan, outcomes, model)
    measures = measures_of_rows(rows)
    paths = {"log": log_path}
    header = {k: meta[k] for k in ("task", "task_sha256", "sampling_sha256", "setup", "setup_version", "seed",
                                   "trials", "centred_points", "executed_files", "plan_sha256")}
    header["model"] = _describe_model(model)
    paths["csv"] = write_offaxis_csv(out / "offaxis.csv", rows, header)
    paths["json"] = out / "offaxis.json"
    with atomic_write(paths["json"]) as fh:
        json.dump(_jsonable({"format": "taskpose-offaxis-summary 1", "task": task.name, "model": header["model"],
                             "plan": info, "parameters": {k: meta[k] for k in ("seed", "trials", "setup",
                                                                             "setup_version", "setup_kind")},
                             "measures": measures}), fh, indent=1)
        fh.write("\n")
    if figure:
        paths["png"], paths["pdf"] = out / "offaxis.png", out / "offaxis.pdf"
        plot_reliability(measures, paths["png"], paths["pdf"], title=f"{task.name}: held-out off-axis points, "
                         f"{header['model']}", p=[r["p_model"] for r in rows if r["trials"] > 0])
    return OffAxisResult(rows=rows, measures=measures, info=info, paths=paths, attempts_run=run, seconds=seconds,
                         T_marker_grasp=T)


def _describe_model(model) -> str:
    from ..success.task_models import estimator_of

    meta = getattr(model, "metadata_", None) or {}
    name = estimator_of(model) or type(model).__name__
    return f"{name} ({meta['format']})" if meta.get("format") else name


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _point_rows(plan, outcomes, model) -> list[dict]:
    """One row per point: valid trials, successes, rate and its 95 % interval, the model's p."""
    from ..stats import clopper_pearson

    theta = np.array([p.theta for p in plan], dtype=np.float64).reshape(-1, 6)
    p_model = np.asarray(model.predict_proba(theta), dtype=np.float64).reshape(-1)
    rows = []
    for p, pm in zip(plan, p_model):
        got = outcomes.get(p.index, [])
        n = sum(v for _, v in got)
        s = sum(y for y, v in got if v)
        lo, hi = clopper_pearson(s, n) if n else (math.nan, math.nan)
        rows.append({"point": p.index, "source": p.source, "key": p.key, **dict(zip(AXES, p.theta)),
                     "trials": n, "successes": s, "invalid": len(got) - n, "rate": s / n if n else math.nan,
                     "ci_low": lo, "ci_high": hi, "p_model": float(pm)})
    return rows


# ---------------------------------------------------------------------------------------------- measures
def offaxis_measures(p, trials, successes, sources=None) -> dict:
    """The off-axis measures of a model's p against measured outcomes (points without a valid trial left out).

    Parameters
    ----------
    p : (M,) float, the model's p at each point
    trials : (M,) int, valid attempts per point; successes : (M,) int
    sources : (M,) str, optional: each point's source; the headline measures per source too

    Returns
    -------
    dict
        points, attempts, rate (pooled successes / attempts), mean_abs_error (mean |p − rate|
        over points), mean_abs_error_if_true (what a model whose p were the truth would expect of
        it: the trials' binomial scatter, ``_expected_abs_error``), brier ((1/N) Σ_i [s_i (1 − p_i)²
        + (n_i − s_i) p_i²] over every attempt),
        brier_baseline (the pooled rate predicted everywhere: r̄ (1 − r̄)), brier_skill
        (1 − brier / baseline; None when the baseline is 0), bins (per tenth of p: lo, hi,
        points, mean_p, mean_rate, gap = |mean p − mean rate|, judged = points >= BIN_MIN_POINTS),
        max_bin_gap (over judged bins, None without one), goal ({bin_gap, min_points, met: every
        judged bin within GOAL_BIN_GAP; None without a judged bin}), by_source
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1)
    n = np.asarray(trials, dtype=np.float64).reshape(-1)
    s = np.asarray(successes, dtype=np.float64).reshape(-1)
    if not (p.shape == n.shape == s.shape):
        raise ValueError(f"p, trials and successes must have one value per point, got {p.shape}, {n.shape}, {s.shape}")
    keep = n > 0
    out = _headline(p[keep], n[keep], s[keep])
    out["points_without_trials"] = int((~keep).sum())
    p, n, s = p[keep], n[keep], s[keep]
    rate = s / np.where(n > 0, n, 1.0)
    bins = []
    idx = np.minimum((np.clip(p, 0.0, 1.0) * N_BINS).astype(int), N_BINS - 1)
    for b in range(N_BINS):
        sel = idx == b
        k = int(sel.sum())
        rec = {"lo": b / N_BINS, "hi": (b + 1) / N_BINS, "points": k, "mean_p": None, "mean_rate": None, "gap": None,
               "rate_se": None, "judged": k >= BIN_MIN_POINTS}
        if k:
            mp, mr = float(p[sel].mean()), float(rate[sel].mean())
            rec.update(mean_p=mp, mean_rate=mr, gap=abs(mp - mr),
                       rate_se=float(rate[sel].std(ddof=1) / math.sqrt(k)) if k > 1 else None)
        bins.append(rec)
    judged = [b["gap"] for b in bins if b["judged"]]
    out["bins"] = bins
    out["max_bin_gap"] = max(judged) if judged else None
    out["goal"] = {"bin_gap": GOAL_BIN_GAP, "min_points": BIN_MIN_POINTS, "bins_judged": len(judged),
                   "met": (max(judged) <= GOAL_BIN_GAP) if judged else None}
    if sources is not None:
        src = np.asarray(sources, dtype=object).reshape(-1)[keep]
        out["by_source"] = {str(k): _headline(p[src == k], n[src == k], s[src == k]) for k in dict.fromkeys(src)}
    return out


def _headline(p, n, s) -> dict:
    N = float(n.sum())
    if N == 0:
        return {"points": int(len(p)), "attempts": 0, "rate": None, "mean_abs_error": None,
                "mean_abs_error_if_true": None, "brier": None, "brier_baseline": None, "brier_skill": None}
    rbar = float(s.sum() / N)
    brier = float(np.sum(s * (1.0 - p) ** 2 + (n - s) * p ** 2) / N)
    base = rbar * (1.0 - rbar)
    return {"points": int(len(p)), "attempts": int(N), "rate": rbar,
            "mean_abs_error": float(np.mean(np.abs(p - s / n))),
            "mean_abs_error_if_true": _expected_abs_error(p, n), "brier": brier, "brier_baseline": base,
            "brier_skill": (1.0 - brier / base) if base > 0 else None}


def _expected_abs_error(p, n) -> float:
    """Mean over points of E|K/n − p|, K ~ Binomial(n, p): the mean |p − rate| of a model whose p is the truth.

    A rate of n trials scatters around the true p (by about sqrt(p (1 − p) / n)), so even a
    perfect model's mean |p − rate| is not 0; this is the value it would expect on these points.
    """
    from scipy.stats import binom

    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0)
    n = np.asarray(n, dtype=np.int64)
    k = np.arange(int(n.max()) + 1)[None, :]
    pmf = binom.pmf(k, n[:, None], p[:, None])      # 0 for k > n
    return float(np.mean(np.sum(np.abs(k / n[:, None] - p[:, None]) * pmf, axis=1)))


def measures_of_rows(rows, p=None) -> dict:
    """``offaxis_measures`` of point rows (``read_offaxis`` or ``run_offaxis``), with p of the rows or given."""
    p = [r["p_model"] for r in rows] if p is None else p
    return offaxis_measures(p, [r["trials"] for r in rows], [r["successes"] for r in rows],
                            sources=[r["source"] for r in rows])


# ---------------------------------------------------------------------------------------------- the file
_INT = ("point", "trials", "successes", "invalid")
_FLOAT = ("tx", "ty", "tz", "rx", "ry", "rz", "rate", "ci_low", "ci_high", "p_model")


def write_offaxis_csv(path, rows, meta) -> Path:
    """Write ``offaxis.csv`` atomically: ``# format: taskpose-offaxis 1``, the ``meta`` lines, one row per point."""
    head = format_header({"format": OFFAXIS_FORMAT, **{k: v for k, v in meta.items() if str(k).strip() != "format"}})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(POINT_COLUMNS)
    for r in rows:
        w.writerow(["" if c in _FLOAT and not math.isfinite(float(r[c])) else
                    (repr(float(r[c])) if c in _FLOAT else str(r[c])) for c in POINT_COLUMNS])
    path = Path(path)
    with atomic_write(path, newline="") as fh:
        fh.write(head + buf.getvalue())
    return path


def read_offaxis(path) -> tuple[list[dict], dict]:
    """The points of an ``offaxis.csv`` (format ``taskpose-offaxis 1``; a folder: its ``offaxis.csv``), checked.

    Returns
    -------
    rows : list of dict with the keys ``POINT_COLUMNS``: ints for point, trials, successes,
        invalid; floats for tx ... rz (m, rad), rate, ci_low, ci_high, p_model (NaN when empty)
    meta : dict of the ``# key: value`` lines

    Raises
    ------
    InputError : naming the file, line and field: another format, a missing column, a cell that
        is not a number, successes outside [0, trials], a rate that is not successes / trials
    """
    path = Path(path)
    if path.is_dir():
        path = path / "offaxis.csv"
    if not path.is_file():
        raise InputError("off-axis file not found", path=path)
    lines = decode_text(path.read_bytes(), path).splitlines()
    meta, n_meta = read_header(lines)
    check_format(meta.get("format"), OFFAXIS_FORMAT.split()[0], path=path, what="an off-axis file", row=1,
                 required=True)
    reader = csv.reader(lines[n_meta:])
    header = next(reader, None)
    if header is None or [c.strip() for c in header][:len(POINT_COLUMNS)] != list(POINT_COLUMNS):
        raise InputError(f"expected the header {','.join(POINT_COLUMNS)}", path=path, row=n_meta + 1)
    rows = []
    for number, cells in enumerate(reader, n_meta + 2):
        if not any(c.strip() for c in cells):
            continue
        if len(cells) < len(POINT_COLUMNS):
            raise InputError(f"expected {len(POINT_COLUMNS)} cells, got {len(cells)}", path=path, row=number)
        rec = {}
        for c, text in zip(POINT_COLUMNS, cells):
            text = text.strip()
            if c in _INT:
                try:
                    rec[c] = int(text)
                except ValueError:
                    raise InputError(f"not an integer: {text[:40]!r}", path=path, row=number, field=c) from None
            elif c in _FLOAT:
                try:
                    rec[c] = float(text) if text else math.nan
                except ValueError:
                    raise InputError(f"not a number: {text[:40]!r}", path=path, row=number, field=c) from None
            else:
                rec[c] = text
        if not all(math.isfinite(rec[a]) for a in AXES):
            raise InputError("the displacement must be finite", path=path, row=number, field="tx")
        if rec["trials"] < 0 or not 0 <= rec["successes"] <= rec["trials"] or rec["invalid"] < 0:
            raise InputError(f"need 0 <= successes <= trials, got {rec['successes']} of {rec['trials']}",
                             path=path, row=number, field="successes")
        if rec["trials"] and not abs(rec["rate"] - rec["successes"] / rec["trials"]) <= 1e-9:
            raise InputError(f"rate {rec['rate']!r} is not successes / trials", path=path, row=number, field="rate")
        rows.append(rec)
    return rows, meta


# ---------------------------------------------------------------------------------------------- the figure
def plot_reliability(measures, *out_paths, title: str = "", p=None) -> None:
    """The reliability diagram (per tenth of p: mean rate against mean p) and, given ``p``, its distribution.

    Bins with fewer than ``BIN_MIN_POINTS`` points are drawn hollow; the error bars are
    ±1.96 standard errors of the bin's mean rate; the grey band is the goal, ±``GOAL_BIN_GAP``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if p is None:
        fig, ax = plt.subplots(figsize=(5.8, 4.8), constrained_layout=True)
        hx = None
    else:
        fig, (ax, hx) = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True,
                                     gridspec_kw={"width_ratios": [1.25, 1]})
    grid = np.linspace(0, 1, 2)
    ax.fill_between(grid, grid - GOAL_BIN_GAP, grid + GOAL_BIN_GAP, color="0.9", label=f"±{GOAL_BIN_GAP:g}")
    ax.plot(grid, grid, color="0.5", lw=1)
    for b in measures.get("bins", []):
        if not b["points"]:
            continue
        err = 1.96 * b["rate_se"] if b.get("rate_se") is not None else 0.0
        ax.errorbar(b["mean_p"], b["mean_rate"], yerr=err, fmt="o", color="C0",
                    mfc="C0" if b["judged"] else "white", capsize=3)
        ax.annotate(str(b["points"]), (b["mean_p"], b["mean_rate"]), textcoords="offset points", xytext=(5, -10),
                    fontsize=8)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("mean p of the model (bin: a tenth of p)")
    ax.set_ylabel("mean measured success rate")
    brier, base = measures.get("brier"), measures.get("brier_baseline")
    gap = measures.get("max_bin_gap")
    ax.set_title(f"mean |p - rate| {measures.get('mean_abs_error') or 0:.3f}; Brier {brier or 0:.4f} "
                 f"(constant rate {base or 0:.4f})" + ("" if gap is None else f"\nlargest gap in bins with >= "
                                                       f"{BIN_MIN_POINTS} points: {gap:.3f}"), fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    if hx is not None:
        if len(p):
            hx.hist(np.clip(p, 0, 1), bins=np.linspace(0, 1, N_BINS + 1), color="C0", alpha=0.8)
        hx.set_xlabel("p of the model")
        hx.set_ylabel("points")
        hx.set_title(f"{measures.get('points', 0)} points, {measures.get('attempts', 0)} attempts", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    for path in out_paths:
        fig.savefig(path, dpi=120)
    plt.close(fig)
