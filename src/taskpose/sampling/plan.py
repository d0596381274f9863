"""Rounds of seeded attempts over points, resumed from an append-only log: ``AttemptPlan``.

Two experiments run a number of *valid* attempts of Algorithm 1 at each of a
list of fixed displacements θ and log every attempt as it finishes: the
executed truth (``taskpose.evaluation.execute``: each estimate's θ̂) and the
held-out off-axis points (``taskpose.evaluation.offaxis``). Both follow one plan:

- round 0 runs ``trials`` attempts at every point; each later round re-runs, at
  each point, as many attempts as it still lacks valid ones (a marker not seen,
  a cell fault), for at most ``max_rounds`` rounds;
- attempt ``t`` of a point draws from ``item_rng(point.seed, t)``, so it does not
  depend on the other points, the round it runs in or the number of workers;
- attempts are logged in the plan's order, whatever order they finish in, so the
  log of a resumed run is that of an uninterrupted one: on resuming, the log's
  rows are replayed (and checked against the plan) and only what is missing runs.

The log's format (header, columns, row) belongs to the experiment; the plan only
asks for a function that formats a row. ``log_cell`` formats the cells of both
experiments' logs and ``open_attempt_log`` resumes or starts one.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import append_durably, atomic_write
from ..formats import format_header
from ..parallel import item_seed, make_executor
from .runner import SetupCache, run_jobs

__all__ = ["AttemptPlan", "PlanRun", "log_cell", "describe_option", "open_attempt_log"]


@dataclass(frozen=True)
class PlanRun:
    """What ``AttemptPlan.run`` replayed and ran.

    Attributes
    ----------
    outcomes : dict point key -> list of (y, valid), in trial order (replayed and run)
    run : int, attempts run by this call (a resumed run counts only its own)
    seconds : float, wall time of those attempts
    """

    outcomes: dict
    run: int
    seconds: float


@dataclass(frozen=True)
class AttemptPlan:
    """``trials`` valid attempts at each point, in rounds (see the module docstring).

    Parameters
    ----------
    points : sequence of objects with ``seed`` (int, the point's own seed) and ``theta`` ((6,), m and rad)
    trials : int, valid attempts wanted per point
    max_rounds : int, rounds at most (invalid attempts are re-run in the rounds after the first)
    key : callable point -> hashable, how outcomes and the log name a point
    describe : callable point -> str, the point in an error message
    """

    points: Sequence
    trials: int
    max_rounds: int
    key: Callable[[object], Hashable]
    describe: Callable[[object], str]

    @property
    def first_round(self) -> int:
        """Attempts of round 0: ``trials`` per point."""
        return len(self.points) * self.trials

    def round(self, outcomes: dict, round_index: int) -> list[tuple]:
        """The (point, trial) pairs of one round: every trial in round 0, then the missing valid ones again."""
        jobs = []
        for p in self.points:
            got = outcomes.get(self.key(p), [])
            valid = sum(v for _, v in got)
            if round_index == 0:
                jobs.extend((p, t) for t in range(self.trials))
            elif valid < self.trials:
                jobs.extend((p, len(got) + t) for t in range(self.trials - valid))
        return jobs

    def run(self, logged, *, job: Callable, line: Callable, fh, log_path, logged_key: str = "key",
            executor=None, workers: int | None = 1, setups: SetupCache | None = None, bar=None) -> PlanRun:
        """Every round's attempts: those ``logged`` already holds are replayed (and checked), the rest run and logged.

        Parameters
        ----------
        logged : list of dict with ``job`` (the row's position in the log), ``logged_key`` (the point's
            key), ``trial``, ``y``, ``valid``: the log's complete rows, in order
        job : callable (point, trial) -> ``taskpose.sampling.runner.Job``
        line : callable (position, point, trial, Attempt) -> str, the log row (ending in a newline)
        fh : the log, open for appending; each row is appended durably (``files.append_durably``)
        log_path : the log's path (error messages)
        executor : a ``taskpose.parallel`` Executor, else one is made with ``workers`` when the first
            attempt must run (and closed here)
        setups : the run's ``SetupCache`` (its in-process attempts use its cells)
        bar : a progress bar, advanced by the attempts of round 0

        Returns
        -------
        PlanRun

        Raises
        ------
        InputError : a logged row that is not the plan's next attempt (the log of another run), or two
            attempts of the plan with one seed
        """
        outcomes, n_done, run, seconds, made = {}, 0, 0, 0.0, None
        try:
            for round_index in range(self.max_rounds):
                todo = self.round(outcomes, round_index)
                if not todo:
                    break
                replayed = 0
                while n_done < len(logged) and replayed < len(todo):
                    (p, trial), rec = todo[replayed], logged[n_done]
                    if rec["job"] != n_done or rec[logged_key] != self.key(p) or rec["trial"] != trial:
                        raise InputError(f"attempt {n_done} does not match the plan (expected {self.describe(p)} "
                                         f"trial {trial}); the log was written by another run", path=log_path)
                    outcomes.setdefault(self.key(p), []).append((rec["y"], rec["valid"]))
                    n_done, replayed = n_done + 1, replayed + 1
                    if bar is not None and round_index == 0:
                        bar.update(1)
                todo = todo[replayed:]
                if not todo:
                    continue
                position = {item_seed(p.seed, trial): k for k, (p, trial) in enumerate(todo)}
                if len(position) != len(todo):
                    raise InputError("two attempts of this run share a seed; choose another seed", field="seed")
                if executor is None:
                    executor = made = make_executor(workers)
                pending, next_pos, t0 = {}, 0, time.perf_counter()
                for a in run_jobs(executor, [job(p, trial) for p, trial in todo], setups=setups):
                    pending[position[a.seed]] = a
                    while next_pos in pending:
                        (p, trial), a = todo[next_pos], pending.pop(next_pos)
                        append_durably(fh, line(n_done, p, trial, a))
                        outcomes.setdefault(self.key(p), []).append((int(a.y), a.valid))
                        n_done, next_pos, run = n_done + 1, next_pos + 1, run + 1
                        if bar is not None and round_index == 0:
                            bar.update(1)
                seconds += time.perf_counter() - t0
        finally:
            if made is not None:
                made.close()
        return PlanRun(outcomes, run, seconds)


def log_cell(v) -> str:
    """One cell of an attempt log: booleans as 0/1, floats by ``repr`` (round-trip exact), NaN as ``nan``."""
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "nan" if math.isnan(v) else repr(float(v))
    return str(v)


def describe_option(obj) -> str:
    """A setup option in a log's header: a function by its import name (the same in every run), else ``repr``."""
    name = getattr(obj, "__qualname__", None)
    return f"{obj.__module__}:{name}" if name and hasattr(obj, "__module__") else repr(obj)


def open_attempt_log(path: Path, meta: dict, read: Callable, resume_keys: Sequence[str], columns: Sequence[str],
                     start: Callable[[dict], dict], holds: str):
    """Resume the attempt log at ``path`` if it holds this run (a torn last row cut), else start it.

    Parameters
    ----------
    path : the log
    meta : dict, the header this run would write
    read : callable path -> (header dict, complete rows, byte length up to the last whole row)
    resume_keys : header keys that must agree for the log to be resumed
    columns : the log's column names (written after the header of a new log)
    start : callable meta -> meta, the header of a new log (what is taught before the first attempt
        added); called only when the log is new
    holds : what a log of another run holds, for the error ("already holds an execution of ...")

    Returns
    -------
    meta : the log's header (read back, or the one written); logged : its complete rows
    """
    if path.is_file() and path.stat().st_size > 0:
        old, logged, end = read(path)
        differ = [k for k in resume_keys if old.get(k) != meta[k]]
        if differ:
            raise InputError(f"{holds} ("
                             + ", ".join(f"{k}: {old.get(k)!r} there, {meta[k]!r} now" for k in differ)
                             + "); choose another output folder", path=path)
        if end < path.stat().st_size:
            with open(path, "r+b") as fh:  # the partial row of a killed run: cut, it is run again
                fh.truncate(end)
        return old, logged
    meta = start(dict(meta))
    with atomic_write(path) as fh:
        fh.write(format_header(meta) + ",".join(columns) + "\n")
    return meta, []
