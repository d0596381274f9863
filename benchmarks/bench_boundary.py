"""Benchmark of BoundaryModel (issue 17) against the paper's Nadaraya-Watson, in the same process.

Goals: fit <= 1 min at N = 3,300; predict 100k poses <= 1 s. Fits run on the
shipped samples of each task (``--tasks``), with the model's defaults; predict
times on 100k poses drawn uniformly within the task's limits. Each figure is
printed with its ratio to the paper's model measured in the same run, and the
load average, since the machine is shared.

    nice -n 10 python benchmarks/bench_boundary.py [--tasks task3] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.dataset.build import default_task_models_dir
from taskpose.samples import read_samples
from taskpose.success import BoundaryModel, SuccessModel
from taskpose.tasks import load_task


def best_of(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["task1", "task3"])
    ap.add_argument("--repeat", type=int, default=2, help="runs per figure; the fastest counts")
    ap.add_argument("--n-predict", type=int, default=100_000)
    args = ap.parse_args()
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    shipped = default_task_models_dir()
    rng = np.random.default_rng(0)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'task':6s} {'N':>5s} {'fit NW':>8s} {'fit B':>8s} {'ratio':>6s} "
          f"{'pred NW':>8s} {'pred B':>8s} {'ratio':>6s}")
    warm = SuccessModel(limits=np.tile([-1.0, 1.0], (6, 1)), bandwidth=0.5)     # numba compiles outside the timings
    warm.fit(rng.uniform(-1, 1, (50, 6)), np.r_[np.ones(25), np.zeros(25)]).predict_proba(np.zeros((2, 6)))
    for name in args.tasks:
        s = read_samples(shipped / f"{name}_samples.csv")
        theta, y = np.asarray(s.theta), np.asarray(s.y)
        lim = np.asarray(load_task(name).limits, dtype=np.float64)
        q = rng.uniform(lim[:, 0], lim[:, 1], (args.n_predict, 6))
        t_nw, nw = best_of(lambda: SuccessModel(limits=lim).fit(theta, y), args.repeat)
        t_b, bm = best_of(lambda: BoundaryModel(limits=lim).fit(theta, y), args.repeat)
        p_nw, _ = best_of(lambda: nw.predict_proba(q), args.repeat)
        p_b, _ = best_of(lambda: bm.predict_proba(q), args.repeat)
        print(f"{name:6s} {len(y):5d} {t_nw:7.2f}s {t_b:7.2f}s {t_b / t_nw:6.1f} {p_nw:7.3f}s {p_b:7.3f}s "
              f"{p_b / p_nw:6.2f}", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}; goals: fit <= 60 s at N = 3,300, predict {args.n_predict} <= 1 s")


if __name__ == "__main__":
    main()
