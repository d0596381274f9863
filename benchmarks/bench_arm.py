"""Attempts per second per core of the UR5 cells (``arm="ur5"``) against today's slides cells, same run.

For each task: Algorithm 1 attempts (``run_attempt``: the marker rendered and
detected at DetectMarker and at the installed pose, the whole program, the
checks) at displacements drawn uniformly within the task's limits, on one
core, first in the slides cell (the baseline, ``arm="slides"``), then in the
UR5 cell (cell 3: the D415 at 1280 x 720, its hand-eye calibrated at construction, outside
the timing; version-2 parts unless ``--parts-version 1``) with the same displacements and attempt seeds. Printed per task:
attempts per second of each, the ratio UR5 / slides, the simulated seconds
per attempt of each (the UR5's program is longer: its moves are capped at
the joint acceleration), the wall time per simulated second, and successes.
Issue 15's goal is at least 3 attempts per second per core, median over the
tasks.

Usage: python benchmarks/bench_arm.py [--attempts N] [--tasks task1,task2,...] [--no-render]
The machine is shared: compare the ratios, not the absolute figures.
"""
import argparse
import time

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.sampling.procedure import run_attempt, sample_displacement, teach_marker_grasp
from taskpose.sim import make_setup
from taskpose.tasks import load_task


def run(name, arm, thetas, render, parts_version=1):
    """(attempts/s, simulated s per attempt, successes) of ``len(thetas)`` attempts on one core."""
    extra = {"parts_version": parts_version} if arm == "ur5" else {}
    cell = make_setup(load_task(name), arm=arm, render=render, **extra)
    T_mg = teach_marker_grasp(cell, np.random.default_rng(0))
    ok, sim = 0, 0.0
    t = time.perf_counter()
    for k, theta in enumerate(thetas):
        a = run_attempt(cell, T_mg, theta, np.random.default_rng(1000 + k))
        ok += a.y
        sim += cell.data.time
    wall = time.perf_counter() - t
    cell.close()
    return len(thetas) / wall, sim / len(thetas), ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--attempts", type=int, default=10)
    ap.add_argument("--tasks", default="task1,task2,task3,task4")
    ap.add_argument("--no-render", action="store_true", help="exact marker poses (the physics and program only)")
    ap.add_argument("--parts-version", type=int, default=2, help="the UR5 cell's parts (the slides have version 1)")
    args = ap.parse_args(argv)
    render = not args.no_render
    print(f"{'task':6} {'slides att/s':>12} {'ur5 att/s':>10} {'ratio':>6} {'slides sim s':>12} {'ur5 sim s':>10} "
          f"{'ur5 wall/sim':>12} {'slides ok':>9} {'ur5 ok':>7}")
    rates = {"slides": [], "ur5": []}
    for name in args.tasks.split(","):
        rng = np.random.default_rng(1)
        limits = load_task(name).limits
        thetas = [sample_displacement(limits, rng) for _ in range(args.attempts)]
        res = {arm: run(name, arm, thetas, render, args.parts_version) for arm in ("slides", "ur5")}
        for arm in rates:
            rates[arm].append(res[arm][0])
        (rs, ss, oks), (ru, su, oku) = res["slides"], res["ur5"]
        print(f"{name:6} {rs:12.2f} {ru:10.2f} {ru / rs:6.2f} {ss:12.2f} {su:10.2f} {1 / (ru * su):12.3f} "
              f"{oks:4d}/{args.attempts:<4d} {oku:3d}/{args.attempts}")
    med = {arm: float(np.median(v)) for arm, v in rates.items()}
    print(f"median attempts/s per core: slides {med['slides']:.2f}, ur5 {med['ur5']:.2f} "
          f"(ratio {med['ur5'] / med['slides']:.2f}; issue 15's goal: >= 3)")


if __name__ == "__main__":
    main()
