"""One executor for every long command: in-process or local processes.

Work is a list of items; each item gets its own seed from (run seed, item
index), never from the worker it lands on, so a run gives the same results
in one process or many. Results stream back as they finish, as
``(index, result)`` pairs, so callers append them to crash-safe logs at once.

The same interface runs on a Dask distributed cluster (``scheduler=``, see
``make_executor``): chunks become Dask tasks, a chunk lost with a dying worker
is recomputed by the scheduler, and each finished chunk is delivered once, so
the caller's append-only outputs get no duplicates.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

__all__ = ["item_seed", "item_rng", "progress_bar", "Executor", "InProcessExecutor",
           "ProcessExecutor", "DaskExecutor", "make_executor", "default_workers", "auto_chunksize"]

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def item_seed(seed: int | None, index: int) -> int:
    """A 63-bit seed for item ``index`` of a run seeded with ``seed``.

    Derived with NumPy's SeedSequence spawn key, so items are independent
    streams and the value does not depend on chunking or worker count.
    """
    if index < 0:
        raise ValueError(f"item index must be >= 0, got {index}")
    ss = np.random.SeedSequence(0 if seed is None else int(seed), spawn_key=(int(index),))
    return int(ss.generate_state(2, dtype=np.uint32).astype(np.uint64) @ np.array([1, 2**32], dtype=np.uint64)) >> 1


def item_rng(seed: int | None, index: int) -> np.random.Generator:
    """The random generator of item ``index`` (see ``item_seed``)."""
    return np.random.default_rng(item_seed(seed, index))


def default_workers() -> int:
    """Usable cores (respecting CPU affinity)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def progress_bar(total: int | None = None, desc: str = "", unit: str = "it", initial: int = 0):
    """A tqdm bar on stderr; silenced by ``TASKPOSE_PROGRESS=0``."""
    from tqdm.auto import tqdm

    disable = os.environ.get("TASKPOSE_PROGRESS", "1") == "0"
    return tqdm(total=total, desc=desc, unit=unit, initial=initial, file=sys.stderr,
                disable=disable, dynamic_ncols=True, smoothing=0.1)


def _chunks(items: Iterable[Any], size: int) -> Iterator[list[tuple[int, Any]]]:
    chunk: list[tuple[int, Any]] = []
    for index, item in enumerate(items):
        chunk.append((index, item))
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _run_chunk(fn: Callable[[Any], Any], chunk: list[tuple[int, Any]]) -> list[tuple[int, Any]]:
    return [(index, fn(item)) for index, item in chunk]


def _limit_threads() -> None:
    # One thread per worker process: the process count is the parallelism.
    for var in _THREAD_VARS:
        os.environ[var] = "1"


class Executor:
    """Maps a picklable function over items, yielding ``(index, result)`` as they finish.

    Subclasses implement ``_map_chunks``. Use as a context manager.
    """

    workers: int = 1
    #: Fixed cost of sending one chunk to a worker and back (seconds, measured order of magnitude).
    task_overhead_s: float = 0.0

    def chunksize_for(self, seconds_per_item: float, max_overhead: float = 0.02) -> int:
        """Items per chunk that keep the per-chunk overhead below ``max_overhead`` of the work."""
        if self.task_overhead_s <= 0:
            return 1
        return max(1, int(np.ceil(self.task_overhead_s / (max_overhead * max(seconds_per_item, 1e-9)))))

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], *, chunksize: int = 1,
            desc: str | None = None, total: int | None = None, bar=None) -> Iterator[tuple[int, Any]]:
        """Apply ``fn`` to every item; order of results is completion order.

        Parameters
        ----------
        fn : callable, picklable (a module-level function or functools.partial of one)
        items : iterable; item ``k`` is reported with index ``k``
        chunksize : items per task sent to a worker (aim for seconds of work per chunk)
        desc : if given, a progress bar with this label is shown
        total : number of items, for the bar (taken from ``len(items)`` when possible)
        bar : an existing progress bar to advance instead
        """
        if chunksize < 1:
            raise ValueError(f"chunksize must be >= 1, got {chunksize}")
        if total is None and hasattr(items, "__len__"):
            total = len(items)  # type: ignore[arg-type]
        own_bar = bar is None and desc is not None
        if own_bar:
            bar = progress_bar(total, desc)
        try:
            for chunk_result in self._map_chunks(fn, _chunks(items, chunksize)):
                for pair in chunk_result:
                    yield pair
                if bar is not None:
                    bar.update(len(chunk_result))
        finally:
            if own_bar:
                bar.close()

    def _map_chunks(self, fn, chunks):  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class InProcessExecutor(Executor):
    """Runs everything in the calling process (debuggable, no pickling)."""

    workers = 1

    def _map_chunks(self, fn, chunks):
        for chunk in chunks:
            yield _run_chunk(fn, chunk)


class ProcessExecutor(Executor):
    """Local worker processes (``spawn``, one thread each), a bounded queue of chunks."""

    task_overhead_s = 0.001

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self._pool: cf.ProcessPoolExecutor | None = None

    def _ensure_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=mp.get_context("spawn"), initializer=_limit_threads)
        return self._pool

    def _map_chunks(self, fn, chunks):
        pool = self._ensure_pool()
        in_flight: set[cf.Future] = set()
        chunks = iter(chunks)
        exhausted = False
        while True:
            while not exhausted and len(in_flight) < 2 * self.workers:
                try:
                    in_flight.add(pool.submit(_run_chunk, fn, next(chunks)))
                except StopIteration:
                    exhausted = True
            if not in_flight:
                return
            try:
                done, in_flight = cf.wait(in_flight, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    yield future.result()
            except GeneratorExit:
                for future in in_flight:  # queued chunks are dropped; running ones finish unseen
                    future.cancel()
                raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Chunks as tasks on a Dask distributed cluster.

    Parameters
    ----------
    scheduler : ``"tcp://HOST:8786"`` (an existing cluster: ``dask scheduler`` and
        ``dask worker`` on each node) or ``"local:N"`` (start a LocalCluster of N
        single-threaded worker processes on this machine)
    retries : times a chunk whose function raised is retried; chunks lost with a
        dead worker are recomputed by the scheduler itself
    """

    task_overhead_s = 0.02  # measured 7-25 ms per chunk on a 2-worker LocalCluster

    def __init__(self, scheduler: str, retries: int = 2):
        import dask
        from dask.distributed import Client, LocalCluster

        # Dask's workers poll themselves many times a second (stack profiler every 10 ms,
        # event-loop tick every 20 ms, system and memory monitors), each time taking the
        # GIL from the task: a measurable tax on CPU-bound Python. Poll rarely.
        dask.config.set({"distributed.worker.profile.enabled": False,
                         "distributed.admin.tick.interval": "1s",
                         "distributed.admin.system-monitor.interval": "5s",
                         "distributed.admin.system-monitor.gil.enabled": False,
                         "distributed.worker.memory.monitor-interval": "1s"})

        self.scheduler = scheduler
        self.retries = int(retries)
        self._cluster = None
        if scheduler.startswith("local:"):
            try:
                n = int(scheduler.split(":", 1)[1])
            except ValueError:
                raise ValueError(f"--scheduler local:N needs a worker count, got {scheduler!r}") from None
            if n < 1:
                raise ValueError(f"--scheduler local:N needs N >= 1, got {n}")
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         dashboard_address=":0", silence_logs=40)
            self._client = Client(self._cluster)
        elif scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            self._client = Client(scheduler, timeout=30)
        else:
            raise ValueError(f"unknown scheduler {scheduler!r}: give tcp://HOST:PORT or local:N")
        self._client.run(_limit_threads)
        self.workers = max(1, sum(w.get("nthreads", 1) for w in self._client.scheduler_info()["workers"].values()))
        print(f"dask: {self.workers} worker threads, dashboard {self._client.dashboard_link}", file=sys.stderr)

    @property
    def client(self):
        return self._client

    def _map_chunks(self, fn, chunks):
        from dask.distributed import as_completed

        # A bounded window of submitted chunks keeps memory flat for huge runs
        # while keeping every worker busy.
        window = 2 * self.workers
        chunks = iter(chunks)
        pending = as_completed()
        n_pending = 0
        for chunk in chunks:
            pending.add(self._client.submit(_run_chunk, fn, chunk, pure=False, retries=self.retries))
            n_pending += 1
            if n_pending >= window:
                break
        try:
            for future in pending:
                n_pending -= 1
                result = future.result()
                future.release()
                chunk = next(chunks, None)
                if chunk is not None:
                    pending.add(self._client.submit(_run_chunk, fn, chunk, pure=False, retries=self.retries))
                    n_pending += 1
                yield result
        finally:
            # A caller that stops early (enough samples) must not leave chunks running on the cluster.
            leftover = list(pending.futures)
            if leftover:
                self._client.cancel(leftover)

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def auto_chunksize(n_items: int, workers: int, seconds_per_item: float, target_seconds: float = 5.0) -> int:
    """Items per chunk: about ``target_seconds`` of work each, but at least 4 chunks per worker.

    Seconds of work per task keep a scheduler's per-task overhead (milliseconds)
    negligible; several chunks per worker keep the load balanced.
    """
    per_chunk = max(1, int(target_seconds / max(seconds_per_item, 1e-9)))
    balanced = max(1, n_items // max(1, 4 * workers))
    return max(1, min(per_chunk, balanced))


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The executor for ``--workers N`` / ``--scheduler ADDRESS``.

    ``scheduler`` (``tcp://HOST:8786`` or ``local:N``) selects Dask and takes
    precedence; otherwise ``workers=None`` uses every core and ``workers <= 1``
    runs in process.
    """
    if scheduler:
        return DaskExecutor(scheduler)
    n = default_workers() if workers is None else int(workers)
    if n <= 1:
        return InProcessExecutor()
    return ProcessExecutor(n)
