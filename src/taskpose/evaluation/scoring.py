"""Per-image scores and their aggregates per method, task and setting (paper Sec. 4).

``score_results`` turns one method's estimates into one row per targeted
ground-truth instance: θ̂, the task's success probability p, ADC, ADI and
the BOP errors. ``summarize`` aggregates rows per (method, task, setting)
for the settings single, multi, occ and all: average p, share of p >= 0.9,
average ADC, best-25% ADC, each with a seeded bootstrap 95% interval, and
Spearman's correlation between ADC and p.

A row that cannot be scored (no ground truth, no task model, a metric
raising) is kept with its status and reason: one bad row never stops the
others.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import stats

from . import metrics
from .matching import match_estimates

__all__ = ["SETTINGS", "SCORE_COLUMNS", "EvaluationContext", "score_results", "summarize", "unique_names",
           "bootstrap_ci", "best_fraction_mean", "symmetries_from_model_info"]

SETTINGS = ("single", "multi", "occ")
P_SUCCESS = 0.9  # the paper's threshold for %{p >= 0.9}
#: ``symmetry`` and ``object_symmetry`` name the task and part symmetries θ̂ was resolved through
#: (0: none, k: the k-th of the task file's / of models_info's, continuous ones discretised as
#: ``symmetries_from_model_info``), so that p is ``predict_proba`` of the row's (tx, ..., rz).
SCORE_COLUMNS = ("method", "scene_id", "im_id", "obj_id", "slot", "gt_index", "task", "setting", "status",
                 "reason", "row", "score", "time_s", "symmetry", "object_symmetry", "tx", "ty", "tz", "rx", "ry", "rz", "p", "adc_m",
                 "adi_m", "re_deg", "te_m", "mssd_m", "mspd_px")


def symmetries_from_model_info(info, max_sym_disc_step=0.01) -> np.ndarray:
    """Model-frame symmetries (S, 4, 4), metres, from ``BopDataset.model_info`` (metres).

    ``symmetries_discrete`` (S, 4, 4) are used as they are; each
    ``symmetries_continuous`` entry (``axis``, ``offset``) is discretised as
    the BOP toolkit does (``misc.get_symmetry_transformations``: ceil(π / step)
    rotations about the axis through the offset), combined with every
    discrete one. The identity is not included.
    """
    from scipy.spatial.transform import Rotation

    info = info or {}
    disc = [np.eye(4)] + list(np.asarray(info.get("symmetries_discrete", np.zeros((0, 4, 4))),
                                         dtype=np.float64).reshape(-1, 4, 4))
    cont = [np.eye(4)]
    for c in info.get("symmetries_continuous", []) or []:
        axis = np.asarray(c["axis"], dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        offset = np.asarray(c.get("offset", [0, 0, 0]), dtype=np.float64)
        n = int(math.ceil(math.pi / max_sym_disc_step))
        for k in range(1, n):
            T = np.eye(4)
            T[:3, :3] = Rotation.from_rotvec(axis * 2 * math.pi * k / n).as_matrix()
            T[:3, 3] = offset - T[:3, :3] @ offset
            cont.append(T)
    out = [d @ c for d in disc for c in cont]
    return np.asarray(out[1:], dtype=np.float64).reshape(-1, 4, 4)


@dataclass
class EvaluationContext:
    """What scoring needs from a dataset, cached per object and task.

    Parameters
    ----------
    dataset : a ``BopDataset`` (``targets``, ``gt``, ``camera``, ``model_mesh``,
        ``model_cloud``, ``model_info``, ``tasks``, ``task_model``)
    models : dict task name -> object with ``predict_proba``, optional; missing
        ones are loaded with ``load_task_model(dataset.task_model(name, which=task_model))``
    model_points : "cloud" or "vertices"
        The model points M of ADC and the BOP errors: the model cloud (the
        paper's M: the fused reconstruction, or points sampled evenly on the
        mesh), or the mesh vertices (what the BOP toolkit uses; gives its
        numbers on BOP datasets whose meshes are dense).
    max_points : int or None, at most this many points (a seeded subsample; None: all)
    task_model : which of the dataset's task models scores: "default" (the dataset's default),
        "paper" (the paper's Nadaraya-Watson) or an estimator's name ("nw", "boundary"); see
        ``taskpose.success.TASK_MODEL_CHOICES``
    """

    dataset: object
    models: dict | None = None
    model_points: str = "cloud"
    max_points: int | None = 5000
    seed: int = 0
    task_model: str = "default"

    def __post_init__(self):
        from ..errors import InputError
        from ..success import TASK_MODEL_CHOICES

        if self.model_points not in ("cloud", "vertices"):
            raise ValueError(f"model_points must be 'cloud' or 'vertices', got {self.model_points!r}")
        if self.task_model not in TASK_MODEL_CHOICES:
            raise InputError(f"unknown task model {self.task_model!r}; choose one of {', '.join(TASK_MODEL_CHOICES)}",
                             field="task_model")
        self._points, self._syms, self._models, self._tasks = {}, {}, dict(self.models or {}), None
        self._given = set(self._models)
        self._paths = {}
        self.model_errors, self.model_notes = {}, {}

    def tasks(self) -> dict:
        if self._tasks is None:
            self._tasks = dict(self.dataset.tasks() or {})
        return self._tasks

    def points(self, obj_id) -> np.ndarray:
        if obj_id not in self._points:
            mesh = self.dataset.model_mesh(obj_id) if self.model_points == "vertices" else None
            pts = np.asarray(mesh.vertices if mesh is not None else self.dataset.model_cloud(obj_id).points,
                             dtype=np.float64)
            if self.max_points is not None and len(pts) > self.max_points:
                idx = np.random.default_rng(self.seed).choice(len(pts), self.max_points, replace=False)
                pts = pts[np.sort(idx)]
            self._points[obj_id] = pts
        return self._points[obj_id]

    def symmetries(self, obj_id) -> np.ndarray:
        if obj_id not in self._syms:
            try:
                info = self.dataset.model_info(obj_id)
            except (KeyError, LookupError):
                info = {}
            self._syms[obj_id] = symmetries_from_model_info(info)
        return self._syms[obj_id]

    def task_of(self, target):
        """The Task of a target: its named task, else the only task of its object, else None."""
        tasks = self.tasks()
        if target.task:
            return tasks.get(target.task)
        same = [t for t in tasks.values() if int(t.obj_id) == int(target.obj_id)]
        return same[0] if len(same) == 1 else None

    def model_path(self, task_name):
        """The file of the task model chosen by ``task_model`` (the dataset's ``task_model``), cached."""
        from pathlib import Path

        if task_name not in self._paths:
            # "default" asks as every dataset-like object can answer: by name alone
            path = (self.dataset.task_model(task_name) if self.task_model == "default"
                    else self.dataset.task_model(task_name, which=self.task_model))
            self._paths[task_name] = Path(path)
        return self._paths[task_name]

    def scored_with(self) -> dict:
        """Per task whose model was used: the choice, the estimator, its format and file.

        {task: {"choice", "estimator" ("nw", "boundary"; a given object's class name otherwise),
        "format", "file", "sha256"}}; "file" and "sha256" are None for a model given as an object.
        """
        from ..files import sha256_file
        from ..success.task_models import estimator_of

        out = {}
        for name, model in sorted(self._models.items()):
            if model is None:
                continue
            meta = getattr(model, "metadata_", None) or {}
            rec = {"choice": "given" if name in self._given else self.task_model,
                   "estimator": estimator_of(model) or type(model).__name__, "format": meta.get("format"),
                   "file": None, "sha256": None}
            if name not in self._given and name in self._paths:
                rec["file"], rec["sha256"] = self._paths[name].name, sha256_file(self._paths[name])
            out[name] = rec
        return out

    def model(self, task_name):
        """The task model (``predict_proba``), or None with the reason kept in ``model_errors``."""
        if task_name not in self._models:
            try:
                from ..success import load_task_model

                self._models[task_name] = load_task_model(self.model_path(task_name))
            except Exception as exc:  # reported per row, never fatal
                self._models[task_name] = None
                self.model_errors[task_name] = f"{type(exc).__name__}: {exc}"
            else:
                self._check_task_version(task_name)
        return self._models[task_name]

    def _check_task_version(self, task_name) -> None:
        """Note a model fitted on another version of its task (a changed grasp, limits, cell, ...)."""
        task = self.tasks().get(task_name)
        meta = getattr(self._models[task_name], "metadata_", None) or {}
        fitted = meta.get("task_sampling_sha256")
        if task is None:
            return
        if not fitted:
            self.model_notes[task_name] = (f"task model {task_name}: the model does not record the sampling hash of "
                                           "its task; cannot check that it was fitted on this task's version")
        elif fitted != task.sampling_sha256:
            self.model_notes[task_name] = (
                f"task model {task_name} was fitted on another version of the task (sampling hash "
                f"{fitted[:12]}, the dataset's task file has {task.sampling_sha256[:12]}): its grasp, limits or "
                "cell changed since; its p describes the old task")

    def error(self, T_est, T_gt, obj_id) -> float:
        return metrics.adc(T_est, T_gt, self.points(obj_id))


def unique_names(results) -> list:
    """The results with unique method names: two files naming the same method become ``name`` and ``name-2``.

    Parameters
    ----------
    results : list of ``Results`` (``taskpose.results.read_results``)

    Returns
    -------
    list of ``Results``, in the same order
    """
    seen, out = {}, []
    for res in results:
        n = seen.get(res.method, 0)
        seen[res.method] = n + 1
        out.append(replace(res, method=f"{res.method}-{n + 1}") if n else res)
    return out


def _empty_row(method, a):
    t = a.target
    row = dict.fromkeys(SCORE_COLUMNS, float("nan"))
    row.update(method=method, scene_id=t.scene_id, im_id=t.im_id, obj_id=t.obj_id, slot=a.slot,
               gt_index=-1 if a.gt_index is None else a.gt_index, task=t.task or "", setting=t.setting or "",
               status="", reason="", row=-1, score=float("nan"), time_s=float("nan"))
    return row


def _score_one(ctx, method, a, bop_errors):
    row = _empty_row(method, a)
    est, gt = a.estimate, a.gt
    if gt is None:
        row.update(status="no_gt", reason="the image's ground truth has fewer instances than targeted")
        return row
    task = ctx.task_of(a.target)
    if task is not None and not row["task"]:
        row["task"] = task.name
    if est is not None:
        row.update(row=est.row, score=est.score, time_s=est.time_s)
    T_gt = np.asarray(gt.T_sensor_model, dtype=np.float64)
    model = ctx.model(task.name) if task is not None else None
    if est is None:
        row.update(status="missing", reason="no estimate", p=0.0 if model is not None else float("nan"))
        return row
    T_est = est.T_sensor_model
    pts = ctx.points(a.target.obj_id)
    if task is not None:  # the equivalent grasp the robot executes (and ``execute`` runs), p recomputable from it
        res = metrics.resolve_symmetry(T_est, T_gt, task.T_model_grasp, task.symmetries, task.limits,
                                       ctx.symmetries(a.target.obj_id))
        row.update(zip(("tx", "ty", "tz", "rx", "ry", "rz"), map(float, res.theta)), symmetry=res.symmetry,
                   object_symmetry=res.object_symmetry)
    row.update(adc_m=metrics.adc(T_est, T_gt, pts), adi_m=metrics.adi(T_est, T_gt, pts),
               re_deg=metrics.re(T_est, T_gt), te_m=metrics.te(T_est, T_gt))
    if bop_errors:
        syms = ctx.symmetries(a.target.obj_id)
        row["mssd_m"] = metrics.mssd(T_est, T_gt, pts, syms)
        K = np.asarray(ctx.dataset.camera(a.target.scene_id, a.target.im_id).K, dtype=np.float64)
        row["mspd_px"] = metrics.mspd(T_est, T_gt, K, pts, syms)
    if task is None:
        row.update(status="no_task", reason=f"no task for object {a.target.obj_id}")
    elif model is None:
        row.update(status="no_model", reason=ctx.model_errors.get(task.name, "no task model"))
    else:
        row.update(status="ok", p=metrics.success_probability(T_est, T_gt, model, task.T_model_grasp,
                                                             task.symmetries, task.limits,
                                                             ctx.symmetries(a.target.obj_id)))
    return row


def score_results(ctx: EvaluationContext, results, targets=None, bop_errors=True, bar=None):
    """Score one method's results against the dataset's ground truth.

    Parameters
    ----------
    ctx : EvaluationContext
    results : ``Results`` (from ``read_results``)
    targets : list of Target, default ``ctx.dataset.targets()``
    bop_errors : bool, also compute MSSD and MSPD
    bar : optional progress bar advanced once per row

    Returns
    -------
    rows : list of dict with the keys ``SCORE_COLUMNS``
    counts : MatchCounts
    """
    targets = ctx.dataset.targets() if targets is None else targets

    def error(T_est, T_gt, obj_id):
        try:
            return ctx.error(T_est, T_gt, obj_id)
        except Exception:  # a broken model only loses its own rows
            return float("inf")

    assignments, counts = match_estimates(targets, results.estimates, ctx.dataset.gt, error)
    rows = []
    for a in assignments:
        try:
            rows.append(_score_one(ctx, results.method, a, bop_errors))
        except Exception as exc:  # counted and reported; never lose the rows already scored
            row = _empty_row(results.method, a)
            row.update(status="error", reason=f"{type(exc).__name__}: {exc}")
            rows.append(row)
        if bar is not None:
            bar.update(1)
    return rows, counts


def best_fraction_mean(values, fraction=0.25, axis=-1):
    """Mean of the smallest ceil(fraction · n) values (the paper's best-25% ADC)."""
    v = np.sort(np.asarray(values, dtype=np.float64), axis=axis)
    n = v.shape[axis]
    if n == 0:
        return float("nan")
    k = max(1, int(math.ceil(fraction * n)))
    return np.take(v, np.arange(k), axis=axis).mean(axis=axis)


def bootstrap_ci(values, statistic, n_boot=1000, seed=0, level=0.95):
    """Percentile bootstrap interval of ``statistic`` (a function reducing the last axis).

    Returns (low, high), NaN for fewer than two values. Seeded: same input, same interval.
    """
    v = np.asarray(values, dtype=np.float64)
    if len(v) < 2 or n_boot < 1:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(v), size=(int(n_boot), len(v)))
    boots = np.asarray(statistic(v[idx]), dtype=np.float64)
    lo, hi = np.quantile(boots, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def _finite(rows, key):
    return np.array([r[key] for r in rows if isinstance(r[key], (int, float)) and np.isfinite(r[key])])


def _aggregate(rows, n_boot, seed):
    scored = [r for r in rows if r["status"] in ("ok", "missing") and np.isfinite(r["p"])]
    p = np.array([r["p"] for r in scored], dtype=np.float64)
    adc = _finite([r for r in rows if r["status"] in ("ok", "no_task", "no_model")], "adc_m")
    paired = [(r["adc_m"], r["p"]) for r in scored if r["status"] == "ok" and np.isfinite(r["adc_m"])]
    estimated = sum(r["status"] in ("ok", "no_task", "no_model") for r in rows)
    out = {"n": len(rows), "n_scored": len(scored), "n_estimated": int(estimated),
           "n_missing": int(sum(r["status"] == "missing" for r in rows)),
           "n_unscored": len(rows) - len(scored)}
    mean = lambda a: a.mean(axis=-1)  # noqa: E731
    share = lambda a: (a >= P_SUCCESS).mean(axis=-1)  # noqa: E731
    for name, values, fn in (("avg_p", p, mean), ("share_p90", p, share), ("avg_adc", adc, mean),
                             ("best25_adc", adc, lambda a: best_fraction_mean(a, 0.25))):
        out[name] = float(fn(values)) if len(values) else float("nan")
        out[name + "_lo"], out[name + "_hi"] = bootstrap_ci(values, fn, n_boot, seed)
    if len(paired) >= 3:
        a, b = np.array(paired).T
        if np.ptp(a) > 0 and np.ptp(b) > 0:
            res = stats.spearmanr(a, b)
            out["spearman_rho"], out["spearman_p"] = float(res.statistic), float(res.pvalue)
        else:
            out["spearman_rho"] = out["spearman_p"] = float("nan")
    else:
        out["spearman_rho"] = out["spearman_p"] = float("nan")
    return out


def summarize(rows, n_boot=1000, seed=0, settings=SETTINGS):
    """Aggregates per (method, task, setting) for each setting and ``all``.

    Parameters
    ----------
    rows : list of score rows (``score_results``)
    n_boot : bootstrap resamples per interval
    seed : int, the bootstrap's seed (each aggregate gets its own stream)

    Returns
    -------
    list of dict: method, task (``obj_<id>`` for rows without a task), setting,
    n, n_scored, n_missing, avg_p (+ _lo,
    _hi), share_p90, avg_adc, best25_adc (each with a 95% interval), and
    spearman_rho / spearman_p between ADC and p. ADC averages go over the
    instances that received an estimate; p over all (missing = 0).
    """
    methods = list(dict.fromkeys(r["method"] for r in rows))
    group = {id(r): r["task"] or f"obj_{int(r['obj_id'])}" for r in rows}  # plain BOP data: per object
    tasks = sorted(set(group.values()))
    out = []
    k = 0
    for method in methods:
        for task in tasks:
            sel = [r for r in rows if r["method"] == method and group[id(r)] == task]
            if not sel:
                continue
            for setting in tuple(settings) + ("all",):
                part = sel if setting == "all" else [r for r in sel if r["setting"] == setting]
                agg = {"method": method, "task": task, "setting": setting}
                agg.update(_aggregate(part, n_boot, int(np.random.SeedSequence([seed, k]).generate_state(1)[0])))
                out.append(agg)
                k += 1
    return out
