"""Fit a task model to a sample file, with the provenance every model file records.

``fit_sample_file`` is what ``taskpose fit`` does: read the samples, find their task (given,
or named in the file), fit the chosen estimator (``task_models.ESTIMATORS``) within the
task's sampling limits, and record where the model came from (``model.PROVENANCE_KEYS``)
and its quality measures (``metadata_["diagnostics"]``). The caller saves it.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["fit_sample_file", "sample_provenance", "NW_ONLY_OPTIONS"]

#: Options of the nw estimator alone (the boundary model refuses them).
NW_ONLY_OPTIONS = ("bandwidth", "neighbors", "radius", "loo_subsample")


def _quiet(*_args, **_kwargs) -> None:
    pass


def sample_provenance(path, samples, task=None) -> dict:
    """Where a model fitted on the sample file ``path`` (read as ``samples``) comes from.

    ``task`` is the ``Task`` whose limits bound the model, or None (then what the file's
    ``#`` header says of its task, if anything).
    """
    from ..files import sha256_file

    meta = samples.meta
    return {
        "sample_file": str(path), "sample_sha256": sha256_file(path),
        "task": task.name if task else meta.get("task"), "task_sha256": task.sha256 if task else None,
        # what evaluate compares with the dataset's task file: a changed grasp or limit is a different task
        "task_sampling_sha256": task.sampling_sha256 if task else meta.get("sampling_sha256"),
        "setup": meta.get("setup"),
        "simulator_version": meta.get("setup_version", meta.get("simulator_version")),
        "seed": meta.get("seed"),
        # a log of a setup that names no design was drawn before the design was recorded: uniformly then
        "design": meta.get("design", "uniform" if meta.get("setup") else None),
    }


def fit_sample_file(path, *, estimator: str = "nw", task=None, limits=None, bandwidth=None, neighbors=None,
                    radius=None, max_iter=None, loo_subsample=None, seed=None, log=_quiet, callback=None):
    """Fit a task model to the sample file ``path``; returns the fitted model (not saved).

    Parameters
    ----------
    path : sample file (``taskpose.samples.read_samples``)
    estimator : "nw" (the paper's Nadaraya-Watson, ``SuccessModel``) or "boundary" (``BoundaryModel``)
    task : ``Task``, task name or file, or None; its sampling limits bound the model. Without
        ``task`` and ``limits``, the task named in the file's header (when it is known)
    limits : (6, 2) float, sampling limits (m, rad) instead of a task's
    bandwidth : nw: fixed bandwidth (one value or (6,), m and rad); skips the search
    neighbors, radius, loo_subsample : nw: see ``SuccessModel``
    max_iter : iterations of the search (default: nw 100, the boundary model's own)
    seed : seed of the random checks (default: the file's ``seed``); recorded as provenance
    log : callable(str) told what was read and inferred
    callback : nw: ``callback(iteration, bandwidth, loo_log_likelihood)`` during the search

    Returns
    -------
    SuccessModel or BoundaryModel, fitted; ``metadata_`` holds the provenance and
    ``metadata_["diagnostics"]`` its quality measures (``diagnostics.summary`` for nw; for the
    boundary model ``p_at_canonical``, ``in_sample_brier`` and ``brier_of_base_rate``)

    Raises
    ------
    InputError
        Unknown estimator, an nw option given to the boundary model, samples outside the limits.
    """
    from ..samples import read_samples
    from ..tasks import load_task

    if estimator not in ("nw", "boundary"):
        raise InputError(f"unknown estimator {estimator!r}; available: nw, boundary", field="estimator")
    if estimator != "nw":
        given = [name for name, v in zip(NW_ONLY_OPTIONS, (bandwidth, neighbors, radius, loo_subsample))
                 if v is not None]
        if given:
            raise InputError(f"{', '.join(given)}: options of the nw estimator, not of {estimator}", field=given[0])
    samples = read_samples(path)
    if task is not None and not hasattr(task, "limits"):
        task = load_task(task)
    if task is not None:
        limits = task.limits
    elif limits is None and samples.meta.get("task"):
        try:
            task = load_task(samples.meta["task"])
            limits = task.limits
            log(f"limits of task {task.name!r}, named in the sample file")
        except InputError:
            task = None
    log(f"{len(samples)} samples ({int(samples.y.sum())} successes) from {path}")
    provenance = sample_provenance(path, samples, task)
    if seed is not None:
        provenance["seed"] = seed
    if estimator == "boundary":
        return _fit_boundary(samples, limits, provenance, max_iter, seed, str(path))

    from .diagnostics import summary
    from .model import SuccessModel

    model = SuccessModel(bandwidth=bandwidth, limits=limits, neighbors=neighbors or "auto", radius=radius,
                         max_iter=100 if max_iter is None else max_iter, loo_subsample=loo_subsample,
                         random_state=seed)
    model.fit(samples.theta, samples.y, provenance=provenance, callback=callback)
    model.metadata_["diagnostics"] = summary(model)
    return model


def _fit_boundary(samples, limits, provenance, max_iter, seed, source):
    from .boundary import BoundaryModel
    from ..tasks import check_limits
    from .model import _inside_only

    theta, y = samples.theta, samples.y
    if limits is not None:  # refused as nw refuses them: samples of another task, most likely
        theta, y, _ = _inside_only(theta, y, check_limits(limits), False, source)
    kw = {} if max_iter is None else {"max_iter": max_iter}
    model = BoundaryModel(limits=limits, random_state=0 if seed is None else seed, **kw)
    model.fit(theta, y, provenance=provenance)
    p0 = float(model.predict_proba(np.zeros((1, 6)))[0])
    p = model.predict_proba(theta)
    rate = float(np.mean(y))
    model.metadata_["diagnostics"] = {"p_at_canonical": p0, "in_sample_brier": float(np.mean((p - y) ** 2)),
                                      "brier_of_base_rate": rate * (1 - rate)}
    return model
