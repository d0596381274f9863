"""One executor for every long command: in-process, local processes or a Dask cluster.

Work is a list of items; each item gets its own seed from (run seed, item
index), never from the worker it lands on, so a run gives the same results
in one process or many. Results stream back as they finish, as
``(index, result)`` pairs, so callers append them to crash-safe logs at once.

Items travel in chunks. With ``chunksize="auto"`` a chunk is cut when a
worker has room for it, sized from the seconds per item measured inside the
workers so far: large enough that the executor's per-chunk cost stays about
1 % of the chunk's work, smaller towards the end of the run (guided
self-scheduling: about ``remaining / (2 workers)`` items) so that the last
chunks do not leave workers idle, but never so small that the per-chunk
cost passes 5 %. Whatever a chunk needs in common with the others
(``shared=``: the task, the dataset's location, the method) is sent once per
worker on a cluster, not with every chunk.

On a Dask distributed cluster (``scheduler=``, see ``make_executor``) chunks
are Dask tasks: a chunk lost with a dying worker is recomputed by the
scheduler, and each finished chunk is delivered once, so the caller's
append-only outputs get no duplicates.

Every executor keeps ``chunk_stats``: per chunk, the items, the work time
measured inside the worker and the wall time the client saw, from which
``overhead_summary`` gives the per-chunk overhead (median and share of the
work).
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import contextvars
import math
import multiprocessing as mp
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .errors import InputError

__all__ = ["item_seed", "item_rng", "progress_bar", "Executor", "InProcessExecutor",
           "ProcessExecutor", "DaskExecutor", "make_executor", "default_workers",
           "ChunkStat", "overhead_summary", "WorkerState", "worker_state"]

# BLAS, numba and Mesa's llvmpipe (the software EGL renderer of the simulated cells) threads
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "LP_NUM_THREADS")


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


# ------------------------------------------------------------------ worker side
_NOTHING = object()  # no shared argument: ``fn(item)`` rather than ``fn(shared, item)``


class _ChunkOut(NamedTuple):
    """What a worker sends back for one chunk."""

    pairs: list            # [(index, result), ...]
    work_s: float          # time spent in ``fn`` (perf_counter, inside the worker)
    start: float           # wall clock (time.time) when the worker began the chunk
    end: float             # ... and when it finished
    worker: str            # host:pid


def _worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _run_chunk(fn: Callable[..., Any], chunk: list[tuple[int, Any]], shared: Any = _NOTHING) -> _ChunkOut:
    start = time.time()
    t0 = time.perf_counter()
    if shared is _NOTHING:
        pairs = [(index, fn(item)) for index, item in chunk]
    else:
        pairs = [(index, fn(shared, item)) for index, item in chunk]
    work = time.perf_counter() - t0
    return _ChunkOut(pairs, work, start, time.time(), _worker_id())


def _identity(x):
    return x


def _fn_key(fn) -> str:
    """A name for a work function (its measured seconds per item are kept by it)."""
    fn = getattr(fn, "func", fn)  # functools.partial
    name = getattr(fn, "__qualname__", None) or type(fn).__qualname__
    return f"{getattr(fn, '__module__', '') or type(fn).__module__}.{name}"


def _limit_threads() -> None:
    # One thread per worker process: the process count is the parallelism. Read by
    # OpenBLAS, MKL and numba when they load, so this runs before any task does.
    for var in _THREAD_VARS:
        os.environ[var] = "1"


class WorkerState:
    """What one worker keeps between the chunks and the runs it is given (loaded data, fitted models).

    A worker's start-up makes one (a local worker process, a Dask worker) and it ends with the
    worker; an ``InProcessExecutor`` owns one for the work it runs in the caller's process. Work
    functions reach it with :func:`worker_state`.
    """

    def __init__(self):
        self._objects: dict[str, Any] = {}

    def get(self, name: str, factory: Callable[[], Any]) -> Any:
        """The object kept under ``name``, made by ``factory()`` on first use."""
        if name not in self._objects:
            self._objects[name] = factory()
        return self._objects[name]

    def clear(self) -> None:
        """Forget everything kept."""
        self._objects.clear()


#: The state of this process when it is a worker: set by a worker's start-up only, never in
#: the caller's process.
_WORKER_STATE: WorkerState | None = None
#: The state of the ``InProcessExecutor`` running the current chunk in the caller's process.
_IN_PROCESS_STATE: contextvars.ContextVar = contextvars.ContextVar("taskpose_in_process_state", default=None)


def worker_state() -> WorkerState:
    """The ``WorkerState`` of the worker running the current chunk.

    Raises
    ------
    RuntimeError
        Called outside work that a taskpose executor runs.
    """
    state = _IN_PROCESS_STATE.get()
    if state is None:
        state = _WORKER_STATE
    if state is None:
        raise RuntimeError("worker_state() is only available inside work run by a taskpose executor")
    return state


def _start_worker() -> None:
    """A local worker process's start-up (its environment is its parent's: the same settings)."""
    global _WORKER_STATE
    _limit_threads()
    if _WORKER_STATE is None:
        _WORKER_STATE = WorkerState()


# ------------------------------------------------------------------ statistics
@dataclass(frozen=True)
class ChunkStat:
    """One finished chunk as the client saw it.

    Attributes
    ----------
    n : items in the chunk
    work_s : seconds spent in the work function, measured inside the worker
    wall_s : seconds from when the chunk could start (its submission, or the end of
        the worker's previous chunk, whichever is later) to when the client learnt
        it was done; ``wall_s - work_s`` is the chunk's overhead (dispatch,
        (de)serialisation, the scheduler's round trips). The worker's end of its
        previous chunk is its own clock: across machines the clock offset adds in.
    gap_s : idle seconds of the worker before this chunk (since the end of its
        previous one; NaN for its first chunk): the part of the overhead that
        costs throughput when chunks are queued ahead
    worker : host:pid of the worker
    """

    n: int
    work_s: float
    wall_s: float
    gap_s: float
    worker: str

    @property
    def overhead_s(self) -> float:
        return max(0.0, self.wall_s - self.work_s)


def overhead_summary(stats: Iterable[ChunkStat]) -> dict:
    """Per-chunk overhead of a run, from ``Executor.chunk_stats``.

    Returns
    -------
    dict with ``chunks``, ``items``, ``work_s`` (total), ``median_overhead_s``
    (per chunk), ``median_share`` (median of overhead / work over chunks),
    ``share`` (total overhead / total work), ``median_gap_s`` and ``gap_share``
    (worker idle time between chunks / work), ``median_chunk_work_s``,
    ``seconds_per_item``.
    """
    stats = list(stats)
    if not stats:
        return {"chunks": 0, "items": 0, "work_s": 0.0, "median_overhead_s": math.nan, "median_share": math.nan,
                "share": math.nan, "median_gap_s": math.nan, "gap_share": math.nan,
                "median_chunk_work_s": math.nan, "seconds_per_item": math.nan}
    work = np.array([s.work_s for s in stats])
    over = np.array([s.overhead_s for s in stats])
    gaps = np.array([s.gap_s for s in stats if np.isfinite(s.gap_s)])
    n = sum(s.n for s in stats)
    return {"chunks": len(stats), "items": n, "work_s": float(work.sum()),
            "median_overhead_s": float(np.median(over)),
            "median_share": float(np.median(over / np.maximum(work, 1e-9))),
            "share": float(over.sum() / max(work.sum(), 1e-9)),
            "median_gap_s": float(np.median(gaps)) if len(gaps) else math.nan,
            "gap_share": float(gaps.sum() / max(work.sum(), 1e-9)) if len(gaps) else math.nan,
            "median_chunk_work_s": float(np.median(work)), "seconds_per_item": float(work.sum() / max(n, 1))}


class _Cutter:
    """Cuts items into chunks lazily, each when a worker has room for it.

    ``size()`` is asked at every cut, so the size follows what has been
    measured so far; a chunk never mixes two values of ``group(item)``.
    """

    def __init__(self, items: Iterable[Any], size: Callable[[], int], group: Callable[[Any], Any] | None):
        self._items = iter(enumerate(items))
        self._size = size
        self._group = group
        self._held: tuple[int, Any] | None = None
        self.n_cut = 0

    def __iter__(self):
        return self

    def __next__(self) -> list[tuple[int, Any]]:
        size = max(1, int(self._size()))
        chunk: list[tuple[int, Any]] = []
        key = _NOTHING
        while len(chunk) < size:
            if self._held is not None:
                pair, self._held = self._held, None
            else:
                pair = next(self._items, None)
                if pair is None:
                    break
            if self._group is not None:
                k = self._group(pair[1])
                if key is _NOTHING:
                    key = k
                elif k != key:
                    self._held = pair  # starts the next chunk
                    break
            chunk.append(pair)
        if not chunk:
            raise StopIteration
        self.n_cut += len(chunk)
        return chunk


class Executor:
    """Maps a picklable function over items, yielding ``(index, result)`` as they finish.

    Subclasses implement ``_map_chunks``. Use as a context manager.
    """

    workers: int = 1
    #: Prior of the fixed cost of one chunk (seconds), until chunks have been measured.
    task_overhead_s: float = 0.0
    #: ``chunksize="auto"``: aim at this overhead share per chunk ...
    target_overhead: float = 0.01
    #: ... never let a chunk (even the last ones) exceed this share ...
    max_overhead: float = 0.05
    #: ... and never put more than this many seconds of work in one chunk.
    max_chunk_seconds: float = 10.0

    def _init_stats(self) -> None:
        self.chunk_stats: collections.deque[ChunkStat] = collections.deque(maxlen=200_000)
        self._work: dict[str, list] = {}  # work function -> [seconds, items] measured in the workers
        self._recent_overheads: collections.deque[float] = collections.deque(maxlen=50)

    def seconds_per_item(self, fn) -> float | None:
        """Work seconds per item of ``fn`` measured inside the workers so far (None before its first chunk)."""
        work = getattr(self, "_work", {}).get(_fn_key(fn))
        if not work or work[1] == 0:
            return None
        return work[0] / work[1]

    def measured_overhead_s(self) -> float:
        """Median overhead of the last chunks (seconds), else the prior ``task_overhead_s``."""
        recent = getattr(self, "_recent_overheads", ())
        if len(recent) < 5:
            return self.task_overhead_s
        return float(np.median(recent))

    def chunksize_for(self, seconds_per_item: float, remaining: int | None = None) -> int:
        """Items per chunk for work of ``seconds_per_item``.

        Aims at ``target_overhead`` (1 %) of per-chunk overhead (at most
        ``max_chunk_seconds`` of work); with ``remaining`` items left, about
        ``remaining / (2 workers)`` so that the end of a run is finely
        divided, but not below what keeps the overhead under
        ``max_overhead`` (5 %), nor above ``remaining`` itself.
        """
        overhead = self.measured_overhead_s()
        if overhead <= 0:
            return 1
        spi = max(float(seconds_per_item), 1e-9)
        hi = max(1, int(np.ceil(min(overhead / self.target_overhead, self.max_chunk_seconds) / spi)))
        lo = min(hi, max(1, int(np.ceil(overhead / (self.max_overhead * spi)))))
        if remaining is None:
            return hi
        guided = int(np.ceil(max(0, remaining) / (2 * self.workers)))
        # never more than the items still wanted: an endless run's last chunks are not padded
        return min(max(lo, min(hi, guided)), max(1, int(remaining)))

    def map(self, fn: Callable[..., Any], items: Iterable[Any], *, chunksize: int | str = 1,
            desc: str | None = None, total: int | None = None, bar=None, shared: Any = _NOTHING,
            group: Callable[[Any], Any] | None = None, seconds_per_item: float = 0.1,
            remaining: Callable[[], int] | None = None) -> Iterator[tuple[int, Any]]:
        """Apply ``fn`` to every item; order of results is completion order.

        Parameters
        ----------
        fn : callable, picklable (a module-level function or functools.partial of one);
            called as ``fn(item)``, or ``fn(shared, item)`` when ``shared`` is given
        items : iterable (may be endless: stop by closing the generator); item ``k``
            is reported with index ``k``
        chunksize : items per task sent to a worker, or ``"auto"`` (sized from the
            measured seconds per item and the measured overhead, see ``chunksize_for``)
        desc : if given, a progress bar with this label is shown
        total : number of items, for the bar and the sizing of the last chunks
            (taken from ``len(items)`` when possible)
        bar : an existing progress bar to advance instead (by items, per finished chunk)
        shared : an object every call needs (sent once per worker on a cluster)
        group : ``key(item)``; a chunk holds items of one key only (e.g. one object,
            so that a chunk's images share a fitted model)
        seconds_per_item : prior for ``"auto"`` until a chunk has been measured
        remaining : for endless ``items``, a callable giving how many more items the
            caller expects to need (for the sizing of the last chunks)
        """
        if chunksize != "auto" and (not isinstance(chunksize, (int, np.integer)) or chunksize < 1):
            raise ValueError(f"chunksize must be >= 1 or 'auto', got {chunksize!r}")
        if not hasattr(self, "chunk_stats"):
            self._init_stats()
        if total is None and hasattr(items, "__len__"):
            total = len(items)  # type: ignore[arg-type]
        in_flight = [0]  # items cut and not yet delivered
        last_end: dict[str, float] = {}  # worker -> end of its last chunk of this map
        work = self._work.setdefault(_fn_key(fn), [0.0, 0])

        def size() -> int:
            if chunksize != "auto":
                return int(chunksize)
            left = None
            if total is not None:
                left = total - cutter.n_cut
            elif remaining is not None:
                left = int(remaining()) - in_flight[0]
            return self.chunksize_for(self.seconds_per_item(fn) or seconds_per_item, remaining=left)

        cutter = _Cutter(items, size, group)
        own_bar = bar is None and desc is not None
        if own_bar:
            bar = progress_bar(total, desc)

        def counted(chunks):
            for chunk in chunks:
                in_flight[0] += len(chunk)
                yield chunk

        try:
            for out, t_submit, t_done in self._map_chunks(fn, counted(cutter), shared):
                self._record(out, t_submit, t_done, last_end, work)
                in_flight[0] -= len(out.pairs)
                for pair in out.pairs:
                    yield pair
                if bar is not None:
                    bar.update(len(out.pairs))
        finally:
            if own_bar:
                bar.close()

    def _record(self, out: _ChunkOut, t_submit: float, t_done: float, last_end: dict, work: list) -> None:
        prev = last_end.get(out.worker)
        ready = t_submit if prev is None else max(t_submit, prev)
        gap = math.nan if prev is None else max(0.0, out.start - prev)
        last_end[out.worker] = out.end
        stat = ChunkStat(len(out.pairs), out.work_s, max(out.work_s, t_done - ready), gap, out.worker)
        self.chunk_stats.append(stat)
        self._recent_overheads.append(stat.overhead_s)
        work[0] += out.work_s
        work[1] += len(out.pairs)

    def _map_chunks(self, fn, chunks, shared):  # pragma: no cover - abstract
        """Yield ``(_ChunkOut, submission time, completion time)`` per finished chunk (wall clock)."""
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

    def __init__(self):
        self.state = WorkerState()  # what the work keeps between chunks and runs, for this executor's life

    def measured_overhead_s(self) -> float:
        # No overhead to amortise: one item per chunk, so that every finished item is
        # delivered (and logged) before the next starts.
        return self.task_overhead_s

    def _map_chunks(self, fn, chunks, shared):
        for chunk in chunks:
            t = time.time()
            token = _IN_PROCESS_STATE.set(self.state)
            try:
                out = _run_chunk(fn, chunk, shared)
            finally:
                _IN_PROCESS_STATE.reset(token)
            yield out, t, time.time()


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
                max_workers=self.workers, mp_context=mp.get_context("spawn"), initializer=_start_worker)
        return self._pool

    def _map_chunks(self, fn, chunks, shared):
        pool = self._ensure_pool()
        in_flight: dict[cf.Future, float] = {}
        done_at: dict[cf.Future, float] = {}

        def stamp(future) -> None:
            # when the result reached this process, not when the caller got round to it
            done_at[future] = time.time()

        chunks = iter(chunks)
        exhausted = False
        while True:
            while not exhausted and len(in_flight) < 2 * self.workers:
                try:
                    chunk = next(chunks)
                except StopIteration:
                    exhausted = True
                    break
                args = (fn, chunk) if shared is _NOTHING else (fn, chunk, shared)  # the sentinel stays here
                future = pool.submit(_run_chunk, *args)
                in_flight[future] = time.time()
                future.add_done_callback(stamp)
            if not in_flight:
                return
            try:
                done, _ = cf.wait(in_flight, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    t_submit = in_flight.pop(future)
                    yield future.result(), t_submit, done_at.pop(future, time.time())
            except GeneratorExit:
                for future in in_flight:  # queued chunks are dropped; running ones finish unseen
                    future.cancel()
                raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


@contextlib.contextmanager
def _quiet_dask():
    """Dask settings for the cluster made (or joined) inside the block, undone after it.

    Dask's workers poll themselves many times a second (stack profiler every 10 ms,
    event-loop tick every 20 ms, system and memory monitors), each time taking the
    GIL from the task: a measurable tax on CPU-bound Python. Poll rarely. A
    LocalCluster's scheduler reads these when it starts and its nannies when they are
    made, so the block need only cover the cluster's start (a nanny restarting a worker
    later passes it ``_DASK_WORKER_CONFIG`` itself: see ``_connect``). The nannies also write
    ``pre-spawn-environ`` into *this* process's environment before each spawn (and never
    undo it). NUMBA_NUM_THREADS is left to the worker plugin: numba refuses to run once its
    threads are up and the variable changes under it.
    """
    import dask
    import distributed  # noqa: F401 - loads its defaults first, or leaving the block would remove them

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    environ.update({var: 1 for var in _THREAD_VARS if var != "NUMBA_NUM_THREADS"})
    with dask.config.set({**_DASK_WORKER_CONFIG, "distributed.nanny.pre-spawn-environ": environ}):
        yield


#: The Dask settings of a quiet worker (``_quiet_dask``).
_DASK_WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                       "distributed.admin.tick.interval": "1s",
                       "distributed.admin.system-monitor.interval": "5s",
                       "distributed.admin.system-monitor.gil.enabled": False,
                       "distributed.worker.memory.monitor-interval": "1s"}


def _start_dask_worker() -> None:
    """A Dask worker's start-up (``_dask_worker_plugin``)."""
    global _WORKER_STATE
    from .runtime import configure_process

    _limit_threads()
    configure_process()
    if _WORKER_STATE is None:  # registering the plugin again keeps what the worker holds
        _WORKER_STATE = WorkerState()


def _dask_worker_plugin():
    from distributed.diagnostics.plugin import WorkerPlugin

    class OneThread(WorkerPlugin):
        """A Dask worker's start-up, also of those that join (or restart) later: the thread limits,
        the settings of taskpose's entry points (``runtime.configure_process``: a worker may be a
        ``dask worker`` process that no taskpose command started) and the worker's state."""

        name = "taskpose-one-thread"

        def setup(self, worker):
            _start_dask_worker()  # a module function: this local class travels by value, its globals copied

    return OneThread()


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

    task_overhead_s = 0.01  # prior: a few scheduler round trips (benchmarks/bench_parallel.py measures them)

    def __init__(self, scheduler: str, retries: int = 2):
        with _quiet_dask():
            self._connect(scheduler, retries)

    def _connect(self, scheduler: str, retries: int) -> None:
        from dask.distributed import Client, LocalCluster

        self.scheduler = scheduler
        self.retries = int(retries)
        self._cluster = None
        if scheduler.startswith("local:"):
            try:
                n = int(scheduler.split(":", 1)[1])
            except ValueError:
                raise InputError(f"local:N needs a worker count, got {scheduler!r}", field="--scheduler") from None
            if n < 1:
                raise InputError(f"local:N needs N >= 1, got {n}", field="--scheduler")
            before = {var: os.environ.get(var) for var in _THREAD_VARS}
            # config=: a nanny's snapshot of the configuration shares the block's settings, which
            # are undone after it; a worker it restarts gets these explicitly
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         dashboard_address=":0", silence_logs=40,
                                         config=dict(_DASK_WORKER_CONFIG))
            self._client = Client(self._cluster)
            for var, value in before.items():  # the caller keeps its own thread settings
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value
        elif scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            try:
                self._client = Client(scheduler, timeout=30)
            except OSError as exc:  # refused, timed out, unknown host: say which address
                raise ConnectionError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        else:
            raise InputError(f"unknown scheduler {scheduler!r}: give tcp://HOST:PORT or local:N", field="--scheduler")
        self._client.register_plugin(_dask_worker_plugin())
        self.workers = max(1, sum(w.get("nthreads", 1) for w in self._client.scheduler_info()["workers"].values()))
        print(f"dask: {self.workers} worker threads, dashboard {self._client.dashboard_link}", file=sys.stderr)

    @property
    def client(self):
        return self._client

    def _map_chunks(self, fn, chunks, shared):
        from dask.distributed import as_completed

        client = self._client
        extra = ()
        if shared is not _NOTHING:
            # A task that returns it: each chunk refers to its result, which a worker fetches
            # once and keeps, and which the scheduler can recompute (unlike scattered data)
            # should every worker holding it die.
            extra = (client.submit(_identity, shared, pure=False),)
        # A bounded window of submitted chunks keeps memory flat for huge runs
        # while keeping every worker busy.
        window = 2 * self.workers
        chunks = iter(chunks)
        submitted: dict[str, float] = {}
        done_at: dict[str, float] = {}
        pending = as_completed(with_results=True)

        def stamp(future) -> None:
            # when the scheduler told the client the chunk was done, not when the
            # caller (busy writing earlier results) got round to it
            done_at[future.key] = time.time()

        def submit() -> bool:
            chunk = next(chunks, None)
            if chunk is None:
                return False
            future = client.submit(_run_chunk, fn, chunk, *extra, pure=False, retries=self.retries)
            submitted[future.key] = time.time()
            future.add_done_callback(stamp)
            pending.add(future)
            return True

        for _ in range(window):
            if not submit():
                break
        try:
            for future, result in pending:
                t_submit = submitted.pop(future.key)
                t_done = done_at.pop(future.key, time.time())
                future.release()
                submit()
                yield result, t_submit, t_done
        finally:
            # A caller that stops early (enough samples) must not leave chunks running on the cluster.
            leftover = list(pending.futures)
            if leftover:
                client.cancel(leftover)
            for f in extra:
                f.release()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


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
