"""Benchmark of the active design's work between two batches, against a BoundaryModel fit, in one process.

Between batches the active design (``taskpose.sampling.active``) refits its model on every
sample so far (``MODEL_OPTIONS``: one start) and chooses the next batch's model slots from
a pool (``variance_reducing_batch``). Both are timed here at N samples of a steep synthetic
truth on a task's limits, beside the fit of ``taskpose fit --estimator boundary`` (the
model's defaults, three starts) on the same samples, the baseline; and the whole active
run's fitting time summed over its batches, which bounds what the design adds to a run.
The load average is printed: the machine may be shared.

    nice -n 10 python benchmarks/bench_active.py [--task task3] [--n 1000 3300 10000]
"""
from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.sampling.active import MODEL_OPTIONS, ActiveDesign, variance_reducing_batch
from taskpose.sampling.procedure import sample_displacement
from taskpose.success import BoundaryModel
from taskpose.success.synthetic import RegionSuccess
from taskpose.tasks import load_task


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="task3")
    ap.add_argument("--n", type=int, nargs="+", default=[1000, 3300, 10000])
    args = ap.parse_args()
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    task = load_task(args.task)
    design = ActiveDesign()
    truth = RegionSuccess.over(task, "product", [0.85] * 6, 0.05)
    rng = np.random.default_rng(0)
    n_max = max(args.n)
    theta = np.array([sample_displacement(task.limits, rng, "centred") for _ in range(n_max)])
    y = (rng.random(n_max) < truth(theta)).astype(np.int8)
    m = design.batch - sum(design.exploring(j) for j in range(design.batch))
    pool = np.array([sample_displacement(task.limits, rng, "centred") for _ in range(m * design.pool)])
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; batch {design.batch} "
          f"({m} chosen from {len(pool)} candidates)")
    print(f"{'N':>6s} {'fit default':>12s} {'refit':>8s} {'propose':>8s} {'between batches':>16s} {'ratio':>6s}")
    for n in sorted(args.n):
        t_base, _ = timed(lambda: BoundaryModel(limits=task.limits).fit(theta[:n], y[:n]))
        t_fit, model = timed(lambda: BoundaryModel(limits=task.limits, **MODEL_OPTIONS).fit(theta[:n], y[:n]))
        t_prop, _ = timed(lambda: variance_reducing_batch(model, theta[:n], pool, m))
        between = t_fit + t_prop
        print(f"{n:6d} {t_base:11.2f}s {t_fit:7.2f}s {t_prop:7.2f}s {between:15.2f}s {between / t_base:6.2f}",
              flush=True)
    print("ratio: the active design's work between two batches / one default boundary-model fit")


if __name__ == "__main__":
    main()
