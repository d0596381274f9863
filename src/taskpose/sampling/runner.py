"""Running Algorithm 1 many times: setups per process, parallel attempts, the durable log.

``collect_samples`` is what ``taskpose sample`` calls. Attempts run in the
executor's processes (``taskpose.parallel``); each process builds a setup once
(its ``SetupCache``: the run's own in the parent, the worker's in a worker
process) and every attempt draws from its own stream ``item_rng(seed, index)``,
so the result of attempt k does not depend on the process it ran in. The
parent writes attempts in index order (holding back those that finish early),
so the log is the same for any number of workers, and stops after the attempt
that brings the valid samples to ``n``.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..parallel import item_rng, make_executor, progress_bar
from ..setups.protocol import Setup
from ..setups.registry import DEFAULT_SETUP, make_setup
from ..tasks import Task, load_task
from .active import ActiveDesign, ActiveSampler
from .log import SampleLog, open_log, run_metadata
from .procedure import DESIGNS, TEACH_INDEX, Attempt, MarkerNotSeen, attempt, sample_displacement, teach_marker_grasp

__all__ = ["make_setup", "SetupCache", "worker_setups", "options_key", "SamplingError", "teach", "collect_samples",
           "run_jobs", "Job"]

#: Stop a run when this many attempts in a row were invalid: the cell is not working.
MAX_CONSECUTIVE_INVALID = 200
_TEACH_TRIES = 10


class SamplingError(RuntimeError):
    """The cell cannot produce samples (the marker never seen, every attempt faulting)."""


def options_key(options) -> tuple:
    """A setup's keyword options as a hashable, picklable key: sorted ``(name, value)`` pairs."""
    return tuple(sorted((options or {}).items()))


class SetupCache:
    """The setups one process has built, by (task, setup, options), kept for the cache's lifetime.

    A run (``collect_samples``, ``validate``, ``run_offaxis``, ``evaluation.execute``)
    owns one: the cell it teaches and names in its log is the one its in-process
    attempts use. A worker process owns one for as long as it lives: a cache sent
    to a worker (pickled with ``run_jobs``' shared context) arrives there as that
    worker's own, so each worker builds a cell once, not once per chunk of attempts.
    """

    def __init__(self):
        self._setups: dict = {}

    def get(self, task: Task, kind: str, options: tuple = ()) -> Setup:
        """The setup ``make_setup(task, kind, **dict(options))``, built on the first call with these arguments."""
        key = (task.sha256, kind, options)
        if key not in self._setups:
            self._setups[key] = make_setup(task, kind, **dict(options))
        return self._setups[key]

    def __len__(self) -> int:
        return len(self._setups)

    def __reduce__(self):
        # the setups stay in the process that built them; the receiving process uses its own cache
        return (worker_setups, ())


_WORKER_CACHE: SetupCache | None = None


def worker_setups() -> SetupCache:
    """This process's cache as a worker: made when the first chunk of attempts arrives, kept until the process ends."""
    global _WORKER_CACHE
    if _WORKER_CACHE is None:
        _WORKER_CACHE = SetupCache()
    return _WORKER_CACHE


@dataclass(frozen=True)
class Job:
    """One attempt to run somewhere: picklable, self-contained."""

    task: Task
    kind: str
    options: tuple
    T_marker_grasp: tuple
    seed: int
    index: int
    theta: tuple | None = None


def _run_job(setups: SetupCache, job: Job) -> Attempt:
    setup = setups.get(job.task, job.kind, job.options)
    T = np.array(job.T_marker_grasp, dtype=np.float64).reshape(4, 4)
    return attempt(setup, T, job.seed, job.index, None if job.theta is None else np.array(job.theta))


def _run_item(context: tuple, item) -> Attempt:
    """One attempt from the run's shared ``(setups, task, kind, options, T_marker_grasp, seed)`` and
    ``(index, theta)``, or a whole ``Job``."""
    setups = context[0]
    if isinstance(item, Job):
        return _run_job(setups, item)
    _, task, kind, options, T_marker_grasp, seed = context
    index, theta = item
    return _run_job(setups, Job(task, kind, options, T_marker_grasp, seed, index, theta))


def run_jobs(executor, jobs, remaining=None, setups: SetupCache | None = None):
    """Run jobs on ``executor``; yields Attempts in completion order (a generator; close it to stop).

    What the jobs have in common (task, setup, grasp, seed: those of the first job) is
    sent once per worker; each chunk carries only indices and displacements. Chunks
    are sized from the measured seconds per attempt (``chunksize="auto"``);
    ``remaining()``, when given, is the number of attempts still expected to be
    needed, so that the last chunks are small. ``setups``: the run's ``SetupCache``,
    whose cells in-process attempts use (default: a new one); worker processes use their own.
    """
    total = len(jobs) if hasattr(jobs, "__len__") else None
    jobs = iter(jobs)
    first = next(jobs, None)
    if first is None:
        return
    setups = SetupCache() if setups is None else setups
    context = (setups, first.task, first.kind, first.options, first.T_marker_grasp, first.seed)

    def items():
        for job in itertools.chain([first], jobs):
            same = (job.task is context[1] and (job.kind, job.options, job.T_marker_grasp, job.seed) == context[2:])
            yield (job.index, job.theta) if same else job

    # ~0.1 s per simulated attempt until measured
    for _, result in executor.map(_run_item, items(), chunksize="auto", shared=context, seconds_per_item=0.1,
                                  total=total,
                                  remaining=remaining):
        yield result


def teach(setup: Setup, seed: int) -> np.ndarray:
    """T_marker_grasp for a run seeded ``seed`` (``teach_marker_grasp`` on its own random streams).

    A cell taught once for all its runs declares ``teach_seed`` (``setups.protocol``): its teaching
    is then that seed's, whatever the run's, so that the samples, the validations and the executed
    estimates of the cell share one taught grasp, as on a real cell.
    """
    own = getattr(setup, "teach_seed", None)
    seed = int(seed if own is None else own)
    for k in range(_TEACH_TRIES):
        try:
            return teach_marker_grasp(setup, item_rng(seed, TEACH_INDEX + k))
        except MarkerNotSeen:
            continue
    raise SamplingError(f"the marker was not seen in {_TEACH_TRIES} tries; cannot teach the canonical grasp")


def design_theta(limits, seed: int, index: int, design: str):
    """θ of attempt ``index`` under ``design``; None for the uniform design, which the attempt
    draws from its own stream. Other designs draw from a stream of their own, so the rest of
    the attempt (its setup's randomness) is the same under any design."""
    if design == "uniform":
        return None
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index), _DESIGN_STREAM)))
    return tuple(float(v) for v in sample_displacement(limits, rng, design))


#: Spawn-key suffix of the design streams (apart from the attempts' own).
_DESIGN_STREAM = 1


def collect_samples(task, n: int, out, *, seed: int = 0, setup: str = DEFAULT_SETUP, setup_options=None,
                    design: str = "centred", active=None, resume: bool = False, executor=None,
                    workers: int | None = 1, progress: bool = True) -> SampleLog:
    """Algorithm 1 until ``n`` valid samples are in the log ``out``.

    Parameters
    ----------
    task : Task or name / path
    n : int, valid samples wanted (invalid attempts are logged but not counted)
    out : path of the sample log
    seed : int, run seed; attempt k uses ``item_rng(seed, k)``
    setup : a setup name ("sim-ur5", the default; "sim", "scripted", a plugin's) or "module:factory"
        (``taskpose.setups.make_setup``)
    setup_options : dict of keyword arguments for the setup factory (must be picklable with workers)
    design : SampleRandomDisplacement's design, "centred" (half uniform in the limits, half a
        normal around the canonical grasp), "uniform" (see ``sample_displacement``) or "active"
        (centred draws, then batches where the current task model is least certain; see
        ``taskpose.sampling.active``)
    active : ActiveDesign, the active design's parameters (default ``ActiveDesign()``); only with
        ``design="active"``; recorded in the log as ``design_*`` lines
    resume : bool, continue an existing log of the same task, seed and setup
    executor : a ``taskpose.parallel`` Executor, else one is made with ``workers``
    progress : bool, show a progress bar (stderr)

    Returns
    -------
    SampleLog, closed: its counts, and ``.attempts`` reads every attempt back from the log.
    """
    task = task if isinstance(task, Task) else load_task(task)
    if int(n) < 1:
        raise InputError(f"the number of samples must be >= 1, got {n}", field="n")
    if design not in DESIGNS + ("active",):
        raise InputError(f"unknown sampling design {design!r}; known: {', '.join(DESIGNS + ('active',))}",
                         field="design")
    if active is not None and design != "active":
        raise InputError(f"active design parameters given for the {design} design", field="design")
    if design == "active":
        active = active if active is not None else ActiveDesign()
    options = options_key(setup_options)
    setups = SetupCache()
    local = setups.get(task, setup, options)
    meta = run_metadata(task, local.name, local.version, seed, np.eye(4))
    meta["design"] = design
    if design == "active":
        meta.update(active.metadata())
    path = Path(out)
    if resume and path.exists():
        log = open_log(path, meta, resume=True)
        T_marker_grasp = np.array([float(v) for v in log.meta["T_marker_grasp"].split()]).reshape(4, 4)
    else:
        T_marker_grasp = teach(local, seed)
        meta["T_marker_grasp"] = run_metadata(task, "", "", seed, T_marker_grasp)["T_marker_grasp"]
        log = open_log(path, meta, resume=resume)
    with log:
        if log.n_valid >= n:
            return log
        own = executor is None
        executor = make_executor(workers) if own else executor
        T_flat = tuple(float(v) for v in T_marker_grasp.ravel())
        bar = progress_bar(total=n, desc=f"sample {task.name}", unit="sample", initial=log.n_valid) \
            if progress else None
        pending: dict[int, Attempt] = {}
        start, done_here, invalid_run = time.perf_counter(), 0, 0
        sampler = None
        if design == "active":
            sampler = ActiveSampler(task.limits, seed, active,
                                    lambda k: design_theta(task.limits, seed, k, "centred"))
            for a in log.attempts:  # a resumed run's batch is recomputed from the logged outcomes
                sampler.record(a)

        def remaining(cap=None) -> int:
            # attempts still needed at the valid rate seen so far (those finished early excluded)
            rate = log.n_valid / log.next_index if log.next_index else 1.0
            left = int(np.ceil((n - log.n_valid) / max(rate, 0.05))) - len(pending)
            return left if cap is None else min(left, cap - log.next_index - len(pending))

        def write(results) -> None:
            nonlocal done_here, invalid_run
            try:
                for result in results:
                    pending[result.index] = result
                    while log.next_index in pending and log.n_valid < n:
                        a = pending.pop(log.next_index)
                        log.append(a)
                        if sampler is not None:
                            sampler.record(a)
                        done_here += 1
                        invalid_run = 0 if a.valid else invalid_run + 1
                        if bar is not None:
                            if a.valid:
                                bar.update(1)
                            rate = log.n_success / max(log.n_valid, 1)
                            bar.set_postfix_str(f"success {rate:.1%}, {done_here / (time.perf_counter() - start):.2f} "
                                                f"attempts/s, invalid {log.next_index - log.n_valid}", refresh=False)
                        if invalid_run >= MAX_CONSECUTIVE_INVALID:
                            raise SamplingError(f"{invalid_run} attempts in a row were invalid (last: {a.reason}); "
                                                "the cell is not working")
                    if log.n_valid >= n:
                        break
            finally:
                results.close()
                pending.clear()

        try:
            if sampler is None:
                jobs = (Job(task, setup, options, T_flat, int(seed), k, design_theta(task.limits, seed, k, design))
                        for k in itertools.count(log.next_index))
                write(run_jobs(executor, jobs, remaining=remaining, setups=setups))
            while sampler is not None and log.n_valid < n:
                # one block at a time: its displacements need the outcomes of every attempt before it
                k0 = log.next_index
                _, first, stop = active.block(k0)
                thetas = sampler.thetas(first, stop)[k0 - first:]
                jobs = (Job(task, setup, options, T_flat, int(seed), k0 + j, theta) for j, theta in enumerate(thetas))
                write(run_jobs(executor, jobs, remaining=lambda: remaining(stop), setups=setups))
        finally:
            if bar is not None:
                bar.close()
            if own:
                executor.close()
    return log
