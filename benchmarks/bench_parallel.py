"""Speed-up of `sample` and `estimate` with local processes and a Dask LocalCluster.

Runs, in one process, the same work in four ways: in process (the baseline),
1 and 2 local worker processes, and a 2-worker Dask LocalCluster; prints the
speed-up of each against the baseline, the per-chunk overhead (the chunk's
wall time seen by the client minus the work time measured inside the worker,
over the work time), and an extrapolation of 10^6 simulated attempts on 100
workers from the measured per-chunk costs.

Every process runs one thread (the baseline too: the SHOT and neighbour
kernels are numba-parallel and Mesa's llvmpipe renders the simulated cameras
with a thread per core, so in process they would otherwise use both cores),
so the speed-ups compare N single-threaded workers with one.

Estimation: each executor first fits the method on every object in each of
its workers (a fixed cost paid once per worker and reused by every later
chunk and run); the fit time is reported separately and the timed run is the
estimation of the images alone. The "cold" column adds the slowest worker's
fits: the wall time of a first run on fresh workers, at worst.

Usage: python benchmarks/bench_parallel.py [--samples 160] [--task task4]
       [--images 60] [--method hg]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "LP_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy / numba / the EGL renderer load: the baseline is one thread
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TASKPOSE_PROGRESS", "0")

from taskpose.runtime import configure_process  # noqa: E402

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.parallel import (DaskExecutor, InProcessExecutor, ProcessExecutor,  # noqa: E402
                               overhead_summary)


def _executors():
    yield "in-process", lambda: InProcessExecutor()
    yield "1 process", lambda: ProcessExecutor(1)
    yield "2 processes", lambda: ProcessExecutor(2)
    yield "dask local:2", lambda: DaskExecutor("local:2")


def _hold(fn, arg):
    """Run ``fn(arg)`` and keep this worker busy a moment, so the next warm-up item lands on another."""
    out = fn(arg)
    time.sleep(1.0)
    return os.getpid(), out


def _on_every_worker(ex, fn, arg) -> list:
    """``fn(arg)`` once in each worker of ``ex`` (in this process for the in-process executor)."""
    import functools

    if isinstance(ex, InProcessExecutor):
        return [fn(arg)]
    # through map, not Dask's client.run: tasks run in the worker's task thread, where
    # thread-bound state (the MuJoCo renderer's EGL context) must be made

    seen: dict = {}
    for _ in range(4):  # a worker may take two warm-up items; then warm the missing one again
        for _, (pid, out) in ex.map(functools.partial(_hold, fn), [arg] * (ex.workers - len(seen))):
            seen.setdefault(pid, out)
        if len(seen) >= ex.workers:
            break
    return list(seen.values())


def _warm_sample(task):
    import numpy as np

    from taskpose.sampling.procedure import attempt
    from taskpose.sampling.runner import worker_setups
    from taskpose.tasks import load_task

    t0 = time.perf_counter()
    attempt(worker_setups().get(load_task(task), "sim", ()), np.eye(4), 0, 0, None)  # imports, MuJoCo model, EGL
    return time.perf_counter() - t0


def _stats_since(ex, n0):
    return list(getattr(ex, "chunk_stats", []))[n0:]


def bench_sample(n_samples: int, task: str) -> dict:
    from taskpose.sampling.runner import collect_samples

    out = {}
    for name, make in _executors():
        with make() as ex, tempfile.TemporaryDirectory() as tmp:
            _on_every_worker(ex, _warm_sample, task)
            n0 = len(getattr(ex, "chunk_stats", []))
            t0 = time.perf_counter()
            log = collect_samples(task, n_samples, Path(tmp) / "s.csv", seed=0, executor=ex, progress=False)
            wall = time.perf_counter() - t0
            out[name] = {"wall": wall, "n": log.next_index, "workers": ex.workers,
                         "stats": _stats_since(ex, n0)}
    return out


def bench_estimate(n_images: int, method: str) -> dict:
    from taskpose.dataset import load_dataset
    from taskpose.dataset.build import build_dataset
    from taskpose.estimators import run_estimation
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        t0 = time.perf_counter()
        build_dataset(data, images_per_setting=max(1, -(-n_images // 12)), seed=0, workers=2, progress=False,
                      log=lambda *a, **k: None)
        print(f"(dataset of {n_images} images built in {time.perf_counter() - t0:.0f} s)")
        ds = load_dataset(data)
        targets = ds.targets()[:n_images]
        objects = sorted({t.obj_id for t in targets})
        context = {"root": str(ds.root), "split": ds.split, "method": method, "params": {}}
        for name, make in _executors():
            with make() as ex:
                fits = _on_every_worker(ex, _prefit_args, (context, objects))
                n0 = len(getattr(ex, "chunk_stats", []))
                t0 = time.perf_counter()
                run_estimation(ds, method, Path(tmp) / f"r-{name}.csv", targets=targets, executor=ex)
                wall = time.perf_counter() - t0
                out[name] = {"wall": wall, "n": len(targets), "workers": ex.workers,
                             "fit_s": [f["fit_s"] for f in fits], "fits": [f["fits"] for f in fits],
                             "stats": _stats_since(ex, n0)}
    return out


def _prefit_args(args):
    from taskpose.estimators.run import prefit

    context, objects = args
    return prefit(context, objects)


def _noop(x):
    return x


def bench_overheads() -> dict:
    """Fixed costs: Dask per no-op chunk (the client's and scheduler's rate), the log's fsynced append per row."""
    from taskpose.files import append_durably

    with DaskExecutor("local:2") as ex:
        list(ex.map(_noop, range(50)))
        t0 = time.perf_counter()
        list(ex.map(_noop, range(1000), chunksize=1))
        dask_chunk = (time.perf_counter() - t0) / 1000
    with tempfile.TemporaryDirectory() as tmp, open(Path(tmp) / "log.csv", "a") as fh:
        t0 = time.perf_counter()
        for k in range(200):
            append_durably(fh, f"{k},0.001,0.002,0.003,0.01,0.02,0.03,1,{k},valid\n")
        fsync_row = (time.perf_counter() - t0) / 200
    return {"dask_chunk_s": dask_chunk, "fsync_row_s": fsync_row}


def _print_runs(title, runs, unit, extra=None):
    base = runs["in-process"]["wall"]
    print(f"\n{title}")
    head = f"{'executor':<14} {'seconds':>8} {unit + '/s':>12} {'speed-up':>9} {'chunks':>7} {'items/chunk':>11} " \
           f"{'overhead/chunk':>14} {'median':>7} {'total':>7} {'idle gaps':>9} {'busy':>6}"
    print(head + (f" {extra[0]:>22}" if extra else ""))
    for name, r in runs.items():
        s = overhead_summary(r["stats"])
        sizes = [c.n for c in r["stats"]]
        busy = s["work_s"] / (r["workers"] * r["wall"]) if r["wall"] > 0 else float("nan")
        line = (f"{name:<14} {r['wall']:8.2f} {r['n'] / r['wall']:12.2f} {base / r['wall']:8.2f}x "
                f"{s['chunks']:7d} {statistics.median(sizes) if sizes else 0:11.1f} "
                f"{1000 * s['median_overhead_s']:11.1f} ms {100 * s['median_share']:6.1f}% {100 * s['share']:6.1f}% "
                f"{100 * s['gap_share']:8.1f}% {100 * busy:5.0f}%")
        print(line + (f" {extra[1](name, r, base)}" if extra else ""))
    print("  overhead/chunk: median over chunks of (wall seen by the client - work timed in the worker); "
          "median / total: that overhead as a share of the chunk's work (median over chunks; sum over sum); "
          "idle gaps: worker time between chunks / work; busy: work / (workers x wall)")


def _extrapolate(sample_runs, o):
    r = sample_runs["dask local:2"]
    s = overhead_summary(r["stats"])
    spa = s["seconds_per_item"]                  # seconds per attempt, timed inside the cluster's workers
    n, workers = 1_000_000, 100
    ex = object.__new__(DaskExecutor)  # the sizing rule alone (no cluster), with the measured overhead
    ex.workers, ex.task_overhead_s = workers, s["median_overhead_s"]
    chunk = ex.chunksize_for(spa)
    chunks = n / chunk
    compute = n * spa / workers
    gaps = chunks * (s["median_gap_s"] if s["median_gap_s"] == s["median_gap_s"] else 0.0) / workers
    client = chunks * o["dask_chunk_s"]          # one client and scheduler handle every chunk in turn
    writer = n * o["fsync_row_s"]                # one fsynced row per attempt, by the submitting process
    tail = chunk * spa
    wall = max(compute + gaps, client, writer) + tail
    limit = max(("simulation on the workers", compute + gaps), ("the client's and scheduler's chunk rate", client),
                ("the single fsynced log writer", writer), key=lambda kv: kv[1])[0]
    print(f"\nextrapolated: 10^6 attempts on {workers} workers, {spa * 1000:.0f} ms per attempt (measured in the "
          f"cluster's workers), {chunk} attempts per chunk ({chunk * spa:.2f} s of work; the sizing rule with the "
          f"measured overhead {1000 * ex.measured_overhead_s():.0f} ms), {chunks:.0f} chunks:")
    print(f"  simulation {compute / 3600:.2f} h + idle gaps between chunks {gaps / 3600:.3f} h; client/scheduler "
          f"{o['dask_chunk_s'] * 1000:.1f} ms per chunk -> {client / 3600:.2f} h ({chunks / max(compute, 1e-9):.0f} "
          f"chunks/s needed of {1 / o['dask_chunk_s']:.0f}/s measured); log writer {o['fsync_row_s'] * 1000:.2f} ms "
          f"per row -> {writer / 3600:.2f} h ({n / max(compute, 1e-9):.0f} rows/s needed of "
          f"{1 / o['fsync_row_s']:.0f}/s)")
    print(f"  -> about {wall / 3600:.2f} h, limited by {limit}; the writer (one fsync per attempt) caps any run "
          f"at {1 / o['fsync_row_s']:.0f} attempts/s ({spa / o['fsync_row_s']:.0f} workers of this speed), the "
          f"client at {chunk / o['dask_chunk_s']:.0f} attempts/s ({chunk * spa / o['dask_chunk_s']:.0f} workers)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=160, help="valid samples of the sampling run")
    ap.add_argument("--task", default="task4")
    ap.add_argument("--images", type=int, default=60, help="images of the estimation run (12 per image/setting)")
    ap.add_argument("--method", default="hg")
    ap.add_argument("--skip-estimate", action="store_true")
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (2 cores)")

    s = bench_sample(args.samples, args.task)
    _print_runs(f"sample --task {args.task}: {args.samples} valid samples", s, "attempts",
                extra=("attempts run / logged", lambda name, r, base: f"{sum(c.n for c in r['stats'])} / {r['n']}"))
    o = bench_overheads()
    print(f"measured fixed costs: dask {1000 * o['dask_chunk_s']:.2f} ms per no-op chunk (one after the other, "
          f"2 workers), log append+fsync {1000 * o['fsync_row_s']:.2f} ms per row")
    _extrapolate(s, o)
    if not args.skip_estimate:
        e = bench_estimate(args.images, args.method)

        def cold(name, r, base):
            fit = max(r["fit_s"]) if r["fit_s"] else 0.0
            cold_base = e["in-process"]["wall"] + max(e["in-process"]["fit_s"])
            return f"fits {sum(r['fits'])} x, {fit:5.2f} s/worker; cold {cold_base / (r['wall'] + fit):.2f}x"

        _print_runs(f"estimate --method {args.method}: {e['in-process']['n']} images (the fits done before, in "
                    f"every worker)", e, "images", extra=("fits (fixed cost)", cold))
    print(f"\nload average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
