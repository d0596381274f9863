"""Run one estimator over a dataset's targets and write the BOP results CSV, resumably.

The files (results CSV, failures sidecar) are read and written by
:mod:`taskpose.results`; this module decides what a run appends.

Rows are appended (and fsynced) as images finish, so an interrupted run
resumes where it stopped: targets already in the results CSV or in its
failures sidecar are not redone. The sidecar ``<out>.failures.csv`` keeps
every image that got no pose, with the reason (too few model points, no
valid depth, a plugin that raised or returned a non-rigid matrix, ...).

Both files begin with ``#`` lines naming what they hold (BOP readers skip
them)::

    # format: taskpose-results 1
    # method: gc
    # params: {"gc_threshold": 8}
    # dataset: <dataset_fingerprint>
    scene_id,im_id,obj_id,score,R,t,time

and a resumed run must match them: results of another method, other
parameters or another dataset are refused, not mixed in. A file written
before these lines existed is resumed with a warning. While a run appends,
it holds an advisory lock on each file (``taskpose.files.exclusive_lock``):
a second run on the same output fails at once, naming the first.
"""
from __future__ import annotations

import collections
import hashlib
import json
import os
import time
import warnings
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..results import (FAILURES_HEADER, RESULTS_FORMAT, RESULTS_HEADER, canonical_params, failures_path,
                                  format_failure_row, format_result_row, open_append, read_run_file)
from ..files import append_durably, exclusive_lock
from ..inputs import parse_json
from ..parallel import make_executor, worker_state
from ..se3 import is_rigid
from .base import PoseEstimate, get_estimator

__all__ = ["run_estimation", "RunSummary", "estimate_target", "estimator_cache_info", "EstimatorCache",
           "prefit", "results_meta", "dataset_fingerprint"]

#: The ``#`` metadata a resumed run must match.
RESUME_KEYS = ("method", "params", "dataset")


@dataclass(frozen=True)
class RunSummary:
    """What ``run_estimation`` did: ``estimated`` new poses, ``failed`` new failures, ``skipped`` done before."""

    # a record of fields, alike in shape to other frozen records (dataset.types.Target), no logic

    out: Path
    failures: Path
    estimated: int
    failed: int
    skipped: int


def dataset_fingerprint(dataset) -> str:
    """SHA-256 of what identifies a dataset's test set: its objects, its targets and, for BOP, models_info.json.

    Not of its path: a moved dataset keeps its fingerprint.
    """
    h = hashlib.sha256()
    targets = sorted((int(t.scene_id), int(t.im_id), int(t.obj_id)) for t in dataset.targets())
    h.update(json.dumps({"objects": [int(o) for o in dataset.obj_ids], "targets": targets}).encode())
    root = getattr(dataset, "root", None)
    if root is not None and (Path(root) / "models" / "models_info.json").is_file():
        h.update((Path(root) / "models" / "models_info.json").read_bytes())
    return h.hexdigest()


def results_meta(method: str, params: dict, dataset) -> dict[str, str]:
    """The ``#`` lines of a new results file, in order."""
    return {"format": RESULTS_FORMAT, "method": str(method), "params": canonical_params(params),
            "dataset": dataset_fingerprint(dataset)}


def _check_resume(path: Path, header: list[str], want: dict) -> set:
    """The keys done in ``path``; InputError when its metadata is of another method, parameters or dataset."""
    have, keys = read_run_file(path, header)
    if not path.is_file() or path.stat().st_size == 0:
        return keys
    if not have:
        warnings.warn(f"{path}: no method, parameters or dataset recorded (written by an older taskpose); "
                      f"resuming it as method {want['method']!r}", UserWarning, stacklevel=3)
        return keys
    if have.get("params") is not None:
        try:
            have = {**have, "params": canonical_params(parse_json(have["params"], path))}
        except InputError:
            raise InputError(f"the params line is not JSON: {have['params'][:200]!r}", path=path,
                             field="params") from None
    for key in RESUME_KEYS:
        if have.get(key) != want[key]:
            raise InputError(f"holds the results of method {have.get('method')!r} with params {have.get('params')} "
                             f"on dataset {str(have.get('dataset'))[:12]}; this run is method {want['method']!r} "
                             f"with params {want['params']} on dataset {want['dataset'][:12]} (they differ in "
                             f"{key}): give another output file", path=path, field=key)
    return keys


# ---------------------------------------------------------------- worker side
def _stat(path: Path) -> tuple:
    try:
        st = path.stat()
        return st.st_mtime_ns, st.st_size
    except OSError:
        return ()


class EstimatorCache:
    """Loaded datasets and fitted estimators, kept for the life of a worker or a run.

    A worker (a local process, a Dask worker: ``worker_cache()``) loads each dataset once
    and fits each (method, parameters, model) once, then reuses them for every chunk and
    every run it is given; an in-process run uses the cache it is given, or one of its own.

    Parameters
    ----------
    size : fitted estimators kept (least recently used dropped first); they hold the
        model's descriptors (a few MB each)
    """

    def __init__(self, size: int = 32):
        self.size = int(size)
        self._datasets: dict = {}
        self._estimators: collections.OrderedDict = collections.OrderedDict()  # key -> (estimator | None, error | None)
        self._model_keys: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # dataset -> {obj_id: model hash}
        self._fits: collections.Counter = collections.Counter()  # "method:obj_id" -> fits
        self._stats = {"fits": 0, "hits": 0, "fit_s": 0.0}

    def dataset(self, root, split):
        """The dataset at ``root``, loaded once (reloaded when its files were rewritten)."""
        root = Path(root)
        key = (str(root), split, _stat(root / "models" / "models_info.json"), _stat(root / "test_targets_bop19.json"))
        if key not in self._datasets:
            from ..dataset import load_dataset
            for old in [k for k in self._datasets if k[:2] == key[:2]]:
                del self._datasets[old]
            self._datasets[key] = load_dataset(root, split) if split else load_dataset(root)
        return self._datasets[key]

    def model_key(self, dataset, obj_id: int) -> str:
        """A hash of what a fit sees of object ``obj_id``: the model cloud, its diameter and symmetries.

        Fits are keyed by it, not by the dataset object, so two loads of one dataset share
        fits and a rewritten model is refitted. Computed once per dataset object and object.
        """
        try:
            memo = self._model_keys.setdefault(dataset, {})
        except TypeError:  # a dataset class without weak references
            memo = {}
        if obj_id not in memo:
            h = hashlib.sha256()
            try:
                cloud = dataset.model_cloud(obj_id)
                info = dataset.model_info(obj_id)
                for arr in (cloud.points, cloud.normals, info.get("symmetries_discrete")):
                    if arr is not None:
                        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
                    h.update(b"|")
                h.update(repr(info.get("diameter")).encode())
            except Exception as exc:  # noqa: BLE001 - the fit meets (and records) the same error
                h.update(f"unreadable {getattr(dataset, 'root', '')} {type(exc).__name__}: {exc}".encode())
            memo[obj_id] = h.hexdigest()
        return memo[obj_id]

    def fitted(self, dataset, method: str, params: dict, obj_id: int):
        """The estimator fitted on ``obj_id``, fitted once; an exception is cached too.

        Returns ``(estimator, None)`` or ``(None, reason)``.
        """
        obj_id = int(obj_id)
        key = (method, json.dumps(params, sort_keys=True, default=repr), self.model_key(dataset, obj_id))
        if key in self._estimators:
            self._estimators.move_to_end(key)
            self._stats["hits"] += 1
            return self._estimators[key]
        t0 = time.perf_counter()
        try:
            est = get_estimator(method, **params)
            info = dataset.model_info(obj_id)
            est.fit(dataset.model_cloud(obj_id), diameter=info.get("diameter"), obj_id=obj_id,
                    symmetries=info.get("symmetries_discrete"))
            entry = (est, None)
        except Exception as exc:  # noqa: BLE001 - any failure of a method or plugin is recorded
            entry = (None, f"fit failed: {type(exc).__name__}: {exc}")
        self._stats["fits"] += 1
        self._stats["fit_s"] += time.perf_counter() - t0
        self._fits[f"{method}:{obj_id}"] += 1
        self._estimators[key] = entry
        while len(self._estimators) > self.size:
            self._estimators.popitem(last=False)
        return entry

    def info(self) -> dict:
        """What the cache did: ``fits`` (and ``fit_s`` seconds), ``hits``, ``cached`` (entries
        held), ``fits_by`` ({"method:obj_id": fits}), ``pid`` (of the process holding it)."""
        return {**self._stats, "cached": len(self._estimators), "fits_by": dict(self._fits), "pid": os.getpid()}

    def clear(self) -> None:
        """Forget the fitted estimators, loaded datasets and counters."""
        self._estimators.clear()
        self._datasets.clear()
        self._model_keys.clear()
        self._fits.clear()
        self._stats.update(fits=0, hits=0, fit_s=0.0)


def worker_cache() -> EstimatorCache:
    """The ``EstimatorCache`` of the worker running this (``taskpose.parallel.worker_state``)."""
    return worker_state().get(__name__, EstimatorCache)


def estimator_cache_info() -> dict:
    """``EstimatorCache.info()`` of the worker running this.

    Call it in the workers with ``client.run(estimator_cache_info)`` on a Dask cluster
    (a worker that has run nothing yet reports an empty cache).
    """
    return worker_cache().info()


def prefit(context: dict, obj_ids) -> dict:
    """Fit (or find fitted) ``context["method"]`` on each of ``obj_ids`` in this worker.

    ``context`` has ``root``, ``split``, ``method``, ``params`` (as the shared part of a run).
    Returns ``{"pid", "fit_s", "fits"}`` of this call: the fixed cost a worker pays once.
    """
    cache = worker_cache()
    ds = cache.dataset(context["root"], context["split"])
    before = cache.info()
    for obj_id in obj_ids:
        cache.fitted(ds, context["method"], context["params"], int(obj_id))
    after = cache.info()
    return {"pid": os.getpid(), "fit_s": after["fit_s"] - before["fit_s"], "fits": after["fits"] - before["fits"]}


def _scene(dataset, scene_id: int, im_id: int, obj_id: int, crop_to_mask: bool, scene_prep: str = "table"):
    """The cloud the estimator sees (the image or its crop to the object's mask, prepared) and the
    preparation time in seconds."""
    from .scene import prepare_scene

    cloud, full = _raw_scene(dataset, scene_id, im_id, obj_id, crop_to_mask)
    t0 = time.perf_counter()
    # for a crop the plane is fitted on the whole image: in the crop the largest plane may be a face of the part
    return prepare_scene(cloud, scene_prep, plane_from=full).cloud, time.perf_counter() - t0


def _raw_scene(dataset, scene_id: int, im_id: int, obj_id: int, crop_to_mask: bool):
    """The raw cloud of the image (or of its crop to the object's visible mask) and, for a crop,
    the whole image's cloud to fit the support plane on (``scene.prepare_scene``'s ``plane_from``;
    None for the whole image)."""
    full = dataset.scene_cloud(scene_id, im_id)
    if not crop_to_mask:
        return full, None
    mask = None
    for k, g in enumerate(dataset.gt(scene_id, im_id)):
        if g.obj_id == obj_id:
            m = dataset.mask_visib(scene_id, im_id, k)
            mask = m if mask is None else (mask | m)
    if mask is None:
        raise InputError(f"crop_to_mask: no ground truth of object {obj_id} in image {im_id} of scene {scene_id}")
    return dataset.scene_cloud(scene_id, im_id, mask=mask), full


def _cached_features(est, scene, cache_dir, scene_id, im_id, obj_id, crop_to_mask, scene_prep="table"):
    """Scene features from ``cache_dir`` (computed and saved when missing) and the time they took."""
    import hashlib

    from ..features import load_features, save_features

    stage = {k: round(float(v), 9) for k, v in sorted(est.stage_.items())}
    crop = f"crop{obj_id}" if crop_to_mask else "full"
    parts = [stage, crop] if scene_prep == "none" else [stage, crop, scene_prep]  # old caches stay valid
    key = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]
    path = Path(cache_dir) / f"{int(scene_id):06d}_{int(im_id):06d}_{key}.npz"
    if path.is_file():
        try:
            return load_features(path), 0.0
        except InputError:
            pass  # a damaged cache entry is recomputed
    t0 = time.perf_counter()
    feats = est.describe_scene(scene)
    elapsed = time.perf_counter() - t0
    save_features(path, feats)
    return feats, elapsed


def estimate_target(dataset, method: str, params: dict, scene_id: int, im_id: int, obj_id: int, *,
                    refine=None, crop_to_mask: bool = False, feature_cache=None,
                    scene_prep: str = "table", cache: EstimatorCache | None = None) -> tuple[str, tuple]:
    """Estimate one target; returns ``("ok", (score, T, time_s))`` or ``("failed", (reason, time_s))``.

    The time counts the scene preparation (``scene.prepare_scene``), not the loading of the image.
    ``cache`` (an ``EstimatorCache``) keeps the fitted estimator for the next targets; without
    one the estimator is fitted for this target only.
    An estimator with an ``estimate_raw(cloud, scene_prep, plane_from=None)`` method gets the raw
    cloud and prepares the scene itself (``coarse_to_fine``: it verifies against the raw depth).
    """
    t0 = time.perf_counter()
    est, err = (cache if cache is not None else EstimatorCache(size=1)).fitted(dataset, method, params, obj_id)
    if est is None:
        return "failed", (err, 0.0)
    try:
        if hasattr(est, "estimate_raw"):
            # a method that prepares the scene itself (it verifies against the raw depth, table included)
            raw, plane_from = _raw_scene(dataset, scene_id, im_id, obj_id, crop_to_mask)
            t0 = time.perf_counter()
            result = est.estimate_raw(raw, scene_prep, plane_from=plane_from)
            t_prep = 0.0
            scene = None
        else:
            scene, t_prep = _scene(dataset, scene_id, im_id, obj_id, crop_to_mask, scene_prep)
            t0 = time.perf_counter() - t_prep
            if len(scene) == 0:
                return "failed", ("scene has no valid depth", time.perf_counter() - t0)
            if feature_cache is not None and hasattr(est, "describe_scene") and hasattr(est, "stage_"):
                feats, t_feat = _cached_features(est, scene, feature_cache, scene_id, im_id, obj_id, crop_to_mask,
                                                 scene_prep)
                result = est.estimate_features(feats)
                result = PoseEstimate(result.T_sensor_model, result.score, result.time_s + t_feat, result.extras,
                                      result.failure)
            else:
                result = est.estimate(scene)
    except Exception as exc:  # noqa: BLE001
        return "failed", (f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
    if not isinstance(result, PoseEstimate):  # a plugin may return a bare (4, 4) matrix
        try:
            result = PoseEstimate(np.asarray(result, dtype=np.float64), 1.0, time.perf_counter() - t0)
        except (TypeError, ValueError) as exc:
            return "failed", (f"estimator returned {type(result).__name__}: {exc}", time.perf_counter() - t0)
    elapsed = result.time_s + t_prep if result.time_s > 0 else time.perf_counter() - t0
    if result.T_sensor_model is None or result.failure:
        return "failed", (result.failure or "no pose", elapsed)
    T = np.asarray(result.T_sensor_model, dtype=np.float64)
    if T.shape != (4, 4) or not bool(is_rigid(T, atol=1e-4)):
        return "failed", (f"estimator returned a non-rigid matrix (shape {T.shape})", elapsed)
    if refine is not None:
        from .refine import get_refiner
        t1 = time.perf_counter()
        try:
            voxel = getattr(est, "stage_", {}).get("voxel") or float(dataset.model_info(obj_id)["diameter"]) / 100.0
            if scene is None:
                scene = _scene(dataset, scene_id, im_id, obj_id, crop_to_mask, scene_prep)[0]
            T, _, _ = get_refiner(refine)(T, dataset.model_cloud(obj_id), scene, voxel=voxel)
        except Exception as exc:  # noqa: BLE001
            return "failed", (f"refinement failed: {type(exc).__name__}: {exc}", elapsed)
        elapsed += time.perf_counter() - t1
    return "ok", (float(result.score), T, float(elapsed))


def _work(job: dict):
    cache = worker_cache()
    ds = cache.dataset(job["root"], job["split"])
    return estimate_target(ds, job["method"], job["params"], job["scene_id"], job["im_id"], job["obj_id"],
                           refine=job["refine"], crop_to_mask=job["crop_to_mask"],
                           feature_cache=job["feature_cache"], scene_prep=job.get("scene_prep", "table"),
                           cache=cache)


def _work_target(context: dict, target: tuple):
    """One image of a run: ``context`` is what every image shares (sent once per worker),
    ``target`` is ``(scene_id, im_id, obj_id)``."""
    scene_id, im_id, obj_id = target
    return _work({**context, "scene_id": scene_id, "im_id": im_id, "obj_id": obj_id})


# ---------------------------------------------------------------- driver
def _targets(dataset, targets):
    if targets is None:
        return dataset.targets()
    if isinstance(targets, (str, Path)):
        from ..dataset.bop import read_targets
        images = {(int(s), int(i)) for s in dataset.scene_ids for i in dataset.image_ids(s)}
        return read_targets(targets, set(dataset.obj_ids), images)
    return list(targets)


def run_estimation(dataset, method: str, out_csv, targets=None, workers: int | None = None, refine=None,
                   crop_to_mask: bool = False, params: dict | None = None, feature_cache=None,
                   scene_prep: str = "table", executor=None, cache: EstimatorCache | None = None) -> RunSummary:
    """Estimate every target with one method; write the BOP results CSV (resumable).

    Parameters
    ----------
    dataset : BopDataset (or the authors' layout) or a path to one
    method : registry name (``ransac nnsr hg st gc si ppf fpfh``, plugins) or ``module:Class``
    out_csv : path of the results CSV ``scene_id,im_id,obj_id,score,R,t,time``
        (R row-major, t in mm, time in s); failures go to ``failures_path(out_csv)``
    targets : None (the dataset's targets), a list of ``Target``, or a BOP targets JSON path
    workers : processes (None = every core, 1 = in process)
    refine : None or "icp" (ICP after the method, any method)
    crop_to_mask : restrict the scene to the visible ground-truth mask of the object
        (factors detection out; the paper uses the whole image)
    params : estimator constructor parameters
    feature_cache : folder or None; the correspondence methods keep each image's scene
        features there (keyed by image, crop and stage parameters), so the six methods
        and reruns describe each image once. The ``time`` column then counts the feature
        stage only for the run that computed it.
    scene_prep : "table" (default) or "none"; the scene preparation of every image before
        the method (``taskpose.estimators.scene.prepare_scene``: working range, the support
        plane and a thin band above it removed, 1 mm voxels); "none" gives the methods the
        raw cloud of the whole image. Counted in the ``time`` column.
    executor : a ``taskpose.parallel`` Executor to run on (local processes or a Dask
        cluster; the caller closes it); overrides ``workers``
    cache : an ``EstimatorCache`` for a run in this process, to share its fits with later
        runs (default: one of this run's own); workers keep their own (``worker_cache``)

    One pose per target (the method's best), also when ``inst_count > 1``.
    Each worker process fits the estimator once per object and keeps it for later
    chunks and runs (keyed by method, parameters and a hash of the model); chunks
    hold images of one object.

    Returns
    -------
    RunSummary

    Raises
    ------
    InputError
        ``out_csv`` (or its sidecar) holds results of another method, other
        parameters or another dataset (its ``#`` lines).
    OutputLocked
        Another run is appending to ``out_csv``.
    """
    params = dict(params or {})
    from .scene import SCENE_PREPS
    if scene_prep not in SCENE_PREPS:
        raise InputError(f"unknown scene preparation {scene_prep!r}; available: {', '.join(SCENE_PREPS)}",
                         field="scene_prep")
    if refine is not None:
        from .refine import get_refiner
        get_refiner(refine)  # fail early on an unknown name
    from .base import estimator_class
    estimator_class(method)  # fail early on an unknown method
    if isinstance(dataset, (str, Path)):
        from ..dataset import load_dataset
        dataset = load_dataset(dataset)
    out = Path(out_csv)
    fail_path = failures_path(out)
    meta = results_meta(method, params, dataset)
    with exclusive_lock(out), exclusive_lock(fail_path):  # held while appending: one writer per file
        todo_all = _targets(dataset, targets)
        done = _check_resume(out, RESULTS_HEADER, meta) | _check_resume(fail_path, FAILURES_HEADER, meta)
        return _run_locked(dataset, method, params, out, fail_path, meta, todo_all, done, workers, refine,
                           crop_to_mask, feature_cache, scene_prep, executor, cache)


def _run_locked(dataset, method, params, out, fail_path, meta, todo_all, done, workers, refine, crop_to_mask,
                feature_cache, scene_prep, executor, cache=None) -> RunSummary:
    todo = [t for t in todo_all if (t.scene_id, t.im_id, t.obj_id) not in done]
    todo.sort(key=lambda t: (t.obj_id, t.scene_id, t.im_id))  # a worker meets each object in a run of images
    skipped = len(todo_all) - len(todo)
    n_ok = n_failed = 0
    res_fh = open_append(out, RESULTS_HEADER, meta)
    fail_fh = open_append(fail_path, FAILURES_HEADER, meta)
    try:
        if executor is None and (workers is not None and int(workers) <= 1 or len(todo) <= 1):
            ex = make_executor(1)
            fn = _InProcess(dataset, method, params, refine, crop_to_mask, feature_cache, scene_prep,
                            cache if cache is not None else EstimatorCache())
            items, shared = [(t.scene_id, t.im_id, t.obj_id) for t in todo], {}
        else:
            ex = _Borrowed(executor) if executor is not None else make_executor(workers)
            fn = _work_target
            items = [(t.scene_id, t.im_id, t.obj_id) for t in todo]
            shared = {"shared": {"root": str(getattr(dataset, "root", None)), "split": getattr(dataset, "split", None),
                                 "method": method, "params": params, "refine": refine,
                                 "crop_to_mask": crop_to_mask, "scene_prep": scene_prep,
                                 "feature_cache": None if feature_cache is None else str(feature_cache)}}
        with ex:
            # Chunks of one object each (its images share the worker's fitted model), sized from
            # the measured seconds per image (0.5 s until measured): one image per chunk on
            # local processes, more on a cluster when images are fast.
            for index, (status, payload) in ex.map(fn, items, chunksize="auto", group=lambda item: item[2],
                                                    seconds_per_item=0.5, desc=f"estimate {method}",
                                                    total=len(items), **shared):
                t = todo[index]
                if status == "ok":
                    score, T, elapsed = payload
                    append_durably(res_fh, format_result_row(t.scene_id, t.im_id, t.obj_id, score, T, elapsed))
                    n_ok += 1
                else:
                    reason, elapsed = payload
                    append_durably(fail_fh, format_failure_row(t.scene_id, t.im_id, t.obj_id, reason, elapsed))
                    n_failed += 1
    finally:
        res_fh.close()
        fail_fh.close()
    return RunSummary(out, fail_path, n_ok, n_failed, skipped)


class _Borrowed:
    """A caller's executor, used as a context manager that does not close it."""

    def __init__(self, executor):
        self._executor = executor

    def __enter__(self):
        return self._executor

    def __exit__(self, *exc):
        return False

    def __getattr__(self, name):
        return getattr(self._executor, name)


class _InProcess:
    """The work function of an in-process run: uses the caller's dataset object."""

    def __init__(self, dataset, method, params, refine, crop_to_mask, feature_cache=None, scene_prep="table",
                 cache=None):
        self.dataset, self.method, self.params = dataset, method, params
        self.refine, self.crop_to_mask, self.feature_cache = refine, crop_to_mask, feature_cache
        self.scene_prep = scene_prep
        self.cache = cache if cache is not None else EstimatorCache()

    def __call__(self, target):
        scene_id, im_id, obj_id = target
        return estimate_target(self.dataset, self.method, self.params, scene_id, im_id, obj_id,
                               refine=self.refine, crop_to_mask=self.crop_to_mask, feature_cache=self.feature_cache,
                               scene_prep=self.scene_prep, cache=self.cache)
