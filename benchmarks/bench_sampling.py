"""Attempts per second per core of the simulated cells, against the bare physics in the same run.

For each task: Algorithm 1 attempts (``run_attempt``: marker rendering and
ArUco detection twice, the scripted close/lift/carry/descend/release
program, the checks) at displacements drawn uniformly within the task's
limits, on one core; and, as the baseline, the bare ``mj_step`` loop of the
same model for the same number of physics steps, with no contacts worth
speaking of (the gripper hanging in the air). The ratio says what the
contacts, the Python program and the camera cost on top of the integrator.

The default cell is the slides cell (the shipped data's); ``--arm ur5`` runs the UR5 cell
(its hand-eye calibrated at construction, outside the timing; ``--parts-version``: its parts).

``--baseline-options JSON`` runs the same attempts (the same displacements and attempt seeds)
in a second cell with those options, in the same process, and prints the ratio: e.g.
``'{"stop_at_force_limit": false}'`` measures what the stop at the force limit saves.

Usage: python benchmarks/bench_sampling.py [--attempts N] [--tasks task1,task2,...] [--arm ur5] [--parts-version 2]
The machine is shared: compare the ratios, not the absolute figures.
"""
import argparse
import json
import time

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.sampling.procedure import run_attempt, sample_displacement, teach_marker_grasp
from taskpose.sim import make_setup
from taskpose.tasks import load_task


def bare_steps(cell, steps):
    """Seconds for ``steps`` plain mj_step calls of the cell's model, the gripper in free space."""
    import mujoco

    m, d = cell.model, cell.data
    cell.reset(np.random.default_rng(0))
    t = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--attempts", type=int, default=20)
    ap.add_argument("--tasks", default="task1,task2,task3,task4")
    ap.add_argument("--arm", default="slides", choices=("slides", "ur5"))
    ap.add_argument("--parts-version", type=int, default=None,
                    help="the UR5 cell's parts (default: the package's; the slides have version 1 only)")
    ap.add_argument("--baseline-options", default=None,
                    help="JSON cell options of a baseline run in the same process on the same attempts, "
                         "e.g. '{\"stop_at_force_limit\": false}'")
    args = ap.parse_args(argv)
    options = {"arm": args.arm}
    if args.arm == "ur5" and args.parts_version is not None:
        options["parts_version"] = args.parts_version
    print(f"cell: {args.arm}" + (f", parts version {args.parts_version}" if "parts_version" in options else ""))
    print(f"{'task':15} {'att/s':>7} {'s/att':>7} {'steps/att':>9} {'render+detect s':>15} "
          f"{'bare steps/s':>12} {'ratio':>6} {'success':>8}")
    baseline = json.loads(args.baseline_options) if args.baseline_options else None
    if baseline is not None:
        print(f"baseline in the same run: the same attempts with {baseline}")
    for name in args.tasks.split(","):
        task = load_task(name)
        rng = np.random.default_rng(1)
        thetas = [sample_displacement(task.limits, rng) for _ in range(args.attempts)]
        runs = [("", options)] + ([("baseline", {**options, **baseline})] if baseline is not None else [])
        rates = {}
        for label, opts in runs:
            cell = make_setup(task, **opts)
            rate, row = _run(cell, thetas)
            rates[label] = rate
            print(f"{name + (' ' + label if label else ''):15} {row}")
        if baseline is not None:
            print(f"{name:15} att/s ratio to the baseline: {rates[''] / rates['baseline']:.2f}")


def _run(cell, thetas):
    """(attempts/s, the printed row) of ``thetas`` in ``cell``; attempt k draws from seed 1000 + k."""
    T_mg = teach_marker_grasp(cell, np.random.default_rng(0))
    steps = 0
    t_cam = 0.0
    detect = cell.observe_marker  # both DetectMarker and the installed-pose measurement

    def timed_detect():
        nonlocal t_cam
        t0 = time.perf_counter()
        out = detect()
        t_cam += time.perf_counter() - t0
        return out

    cell.observe_marker = timed_detect
    ok = 0
    t = time.perf_counter()
    for k, theta in enumerate(thetas):
        a = run_attempt(cell, T_mg, theta, np.random.default_rng(1000 + k))
        ok += a.y
        steps += int(round(cell.data.time / cell.model.opt.timestep))
    wall = time.perf_counter() - t
    cell.observe_marker = detect
    n = len(thetas)
    per = wall / n
    n_steps = steps // n
    bare = bare_steps(cell, n_steps * 3)
    bare_rate = 3 * n_steps / bare
    # the ratio: one attempt's wall time against its steps integrated bare
    ratio = per / (n_steps / bare_rate)
    return 1 / per, (f"{1 / per:7.2f} {per:7.3f} {n_steps:9d} {t_cam / n:15.3f} "
                     f"{bare_rate:12.0f} {ratio:6.1f} {ok:4d}/{n}")


if __name__ == "__main__":
    main()
