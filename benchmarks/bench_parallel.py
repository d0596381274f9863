"""Speed-up of `sample` and `estimate` with local processes and a Dask LocalCluster.

Runs, in one process, the same work in four ways: in process (the baseline),
1 and 2 local worker processes, and a 2-worker Dask LocalCluster; prints the
speed-up of each against the baseline, the cluster's overhead per chunk, and
an extrapolation of 10^6 simulated attempts on 100 workers.

Usage: python benchmarks/bench_parallel.py [--attempts 24] [--images 8]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TASKPOSE_PROGRESS", "0")

from taskpose.parallel import DaskExecutor, InProcessExecutor, ProcessExecutor  # noqa: E402


def _executors():
    yield "in-process", lambda: InProcessExecutor()
    yield "1 process", lambda: ProcessExecutor(1)
    yield "2 processes", lambda: ProcessExecutor(2)
    yield "dask local:2", lambda: DaskExecutor("local:2")


def _warm_sample(task):
    import time as _time

    import numpy as np

    from taskpose.sampling.procedure import attempt
    from taskpose.sampling.runner import _cached_setup
    from taskpose.tasks import load_task

    attempt(_cached_setup(load_task(task), "sim", ()), np.eye(4), 0, 0, None)
    _time.sleep(0.5)  # hold this worker so that the next warm-up item lands on another one


def bench_sample(n_attempts: int, task: str) -> dict:
    from taskpose.sampling.runner import collect_samples

    times = {}
    for name, make in _executors():
        with make() as ex, tempfile.TemporaryDirectory() as tmp:
            # warm the workers (imports, MuJoCo model) outside the timed part
            # warm every worker (imports, MuJoCo model, EGL context) with exactly one attempt each
            list(ex.map(_warm_sample, [task] * ex.workers))
            t0 = time.perf_counter()
            log = collect_samples(task, n_attempts, Path(tmp) / "s.csv", seed=0, executor=ex, progress=False)
            times[name] = (time.perf_counter() - t0, log.next_index)
    return times


def bench_estimate(n_images: int, method: str) -> dict:
    from taskpose.dataset.build import build_dataset
    from taskpose.estimators import run_estimation
    from taskpose.dataset import load_dataset

    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        build_dataset(data, images_per_setting=max(1, n_images // 12 + 1), seed=0, workers=2, progress=False,
                      log=lambda *a, **k: None)
        ds = load_dataset(data)
        targets = ds.targets()[:n_images]
        for name, make in _executors():
            with make() as ex:
                run_estimation(ds, method, Path(tmp) / f"warm-{name}.csv", targets=targets[:2], executor=ex)
                t0 = time.perf_counter()
                run_estimation(ds, method, Path(tmp) / f"r-{name}.csv", targets=targets, executor=ex)
                times[name] = (time.perf_counter() - t0, len(targets))
    return times


def _noop(x):
    return x


def bench_overheads() -> dict:
    """Measured fixed costs: Dask per chunk (no-op tasks) and the log's fsynced append per row."""
    from taskpose.files import append_durably

    with DaskExecutor("local:2") as ex:
        list(ex.map(_noop, range(50)))
        t0 = time.perf_counter()
        list(ex.map(_noop, range(1000)))
        dask_chunk = (time.perf_counter() - t0) / 1000
    with tempfile.TemporaryDirectory() as tmp, open(Path(tmp) / "log.csv", "a") as fh:
        t0 = time.perf_counter()
        for k in range(200):
            append_durably(fh, f"{k},0.001,0.002,0.003,0.01,0.02,0.03,1,{k},valid\n")
        fsync_row = (time.perf_counter() - t0) / 200
    return {"dask_chunk_s": dask_chunk, "fsync_row_s": fsync_row}


def _print(title, times, unit):
    base = times["in-process"][0]
    print(f"\n{title}")
    print(f"{'executor':<14} {'seconds':>8} {unit + '/s':>12} {'speed-up':>9}")
    for name, (sec, n) in times.items():
        print(f"{name:<14} {sec:8.2f} {n / sec:12.2f} {base / sec:8.2f}x")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--attempts", type=int, default=24)
    ap.add_argument("--images", type=int, default=8)
    ap.add_argument("--task", default="task3")
    ap.add_argument("--method", default="gc")
    ap.add_argument("--skip-estimate", action="store_true")
    args = ap.parse_args()

    s = bench_sample(args.attempts, args.task)
    _print(f"sample --task {args.task}: {args.attempts} valid samples", s, "attempts")
    per_attempt = s["in-process"][0] / s["in-process"][1]
    dask_overhead = s["dask local:2"][0] - s["2 processes"][0]
    chunks = s["dask local:2"][1]
    print(f"dask overhead per attempt: {1000 * dask_overhead / chunks:+.1f} ms "
          f"= {100 * dask_overhead / chunks / per_attempt:+.1f}% of its work "
          f"(against 2 local processes, same work)")
    o = bench_overheads()
    print(f"measured fixed costs: dask {1000 * o['dask_chunk_s']:.2f} ms per chunk (no-op, 2 workers), "
          f"log append+fsync {1000 * o['fsync_row_s']:.2f} ms per row")
    n, workers = 1_000_000, 100
    for chunk in (1, 10):
        compute = n * per_attempt / workers
        scheduler = n / chunk * o["dask_chunk_s"] / 2  # measured with 2 workers sharing one scheduler
        writer = n * o["fsync_row_s"]
        wall = max(compute, scheduler, writer)
        limit = {compute: "simulation", scheduler: "scheduler task rate", writer: "the single fsynced log writer"}[wall]
        print(f"extrapolated 10^6 attempts on {workers} workers, {chunk} attempt(s)/chunk: "
              f"simulation {compute / 3600:.2f} h, scheduler {scheduler / 3600:.2f} h, log writer "
              f"{writer / 3600:.2f} h -> about {wall / 3600:.2f} h, limited by {limit}")
    if not args.skip_estimate:
        e = bench_estimate(args.images, args.method)
        _print(f"estimate --method {args.method}: {args.images} images", e, "images")


if __name__ == "__main__":
    main()
