"""Where each single-axis displacement stops succeeding in a cell, and how sharply.

For every task, axis and side, ``--trials`` attempts at each fraction of Table 1's limit
(``--fractions``), in the cell given by ``--setup-options``; written as one CSV row per point
(``scan.csv``) and summarised per side (``scan_summary.csv``):

- ``f50``: the fraction of the limit where the success rate falls below 50 % (linear between the
  points, walking out from the canonical grasp; ``>max`` when it never does);
- ``width``: the distance from 90 % to 10 % success (the transition's width), in the axis' units
  (mm or degrees), and as a fraction of the limit;
- with ``--canonical N``, N attempts at the canonical grasp per task (axis ``canonical``).

Usage::

    python scripts/scan_axes.py -o scan_ur5/ --setup-options '{"arm": "ur5", "parts_version": 2}'
    python scripts/scan_axes.py -o scan_slides/ --setup-options '{}'
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.parallel import make_executor
from taskpose.tasks import AXES
from taskpose.sampling.runner import Job, SetupCache, options_key, run_jobs, teach
from taskpose.tasks import load_task


def crossing(fractions, rates, level):
    """First fraction, walking outwards, where the rate falls below ``level`` (linear between points)."""
    f = [0.0] + list(fractions)
    r = [1.0] + list(rates)
    for k in range(1, len(f)):
        if r[k] < level:
            if r[k - 1] == r[k]:
                return f[k]
            return f[k - 1] + (r[k - 1] - level) / (r[k - 1] - r[k]) * (f[k] - f[k - 1])
    return math.nan


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--out", required=True)
    p.add_argument("--tasks", default="task1,task2,task3,task4")
    p.add_argument("--fractions", default="0.5,0.8,1.0,1.2")
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--setup-options", default="{}")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--canonical", type=int, default=0,
                   help="attempts at the canonical grasp per task, all noise on (Table 1's check: all succeed)")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    fractions = [float(v) for v in a.fractions.split(",")]
    options = options_key(json.loads(a.setup_options))
    setups = SetupCache()
    rows = []
    t0 = time.perf_counter()
    with make_executor(a.workers) as executor:
        for name in a.tasks.split(","):
            task = load_task(name)
            T = tuple(float(v) for v in teach(setups.get(task, "sim", options), a.seed).ravel())
            jobs, owner, index = [], {}, 0
            for k, axis in enumerate(AXES):
                for side, bound in (("-", task.limits[k, 0]), ("+", task.limits[k, 1])):
                    for f in fractions:
                        theta = np.zeros(6)
                        theta[k] = f * bound
                        for _ in range(a.trials):
                            jobs.append(Job(task, "sim", options, T, a.seed, index, tuple(theta)))
                            owner[index] = (axis, side, f, float(theta[k]))
                            index += 1
            for _ in range(a.canonical):
                jobs.append(Job(task, "sim", options, T, a.seed, index, (0.0,) * 6))
                owner[index] = ("canonical", "", 0.0, 0.0)
                index += 1
            tally = {}
            for att in run_jobs(executor, jobs, setups=setups):
                key = owner[att.index]
                n, s, inv = tally.get(key, (0, 0, 0))
                tally[key] = (n + att.valid, s + (att.y if att.valid else 0), inv + (not att.valid))
            for key, (n, s, inv) in sorted(tally.items()):
                rows.append({"task": name, "axis": key[0], "side": key[1], "fraction": key[2], "value": key[3],
                             "trials": n, "successes": s, "invalid": inv, "rate": s / n if n else math.nan})
            print(f"{name}: {index} attempts, {time.perf_counter() - t0:.0f} s", flush=True)
            with open(out / "scan.csv", "w", newline="") as fh:  # after every task: a long scan keeps its tasks
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
    summary = []
    for name in a.tasks.split(","):
        task = load_task(name)
        for k, axis in enumerate(AXES):
            for side, bound in (("-", task.limits[k, 0]), ("+", task.limits[k, 1])):
                sel = sorted((r for r in rows if r["task"] == name and r["axis"] == axis and r["side"] == side),
                             key=lambda r: r["fraction"])
                fr, rt = [r["fraction"] for r in sel], [r["rate"] for r in sel]
                f50, f90, f10 = crossing(fr, rt, 0.5), crossing(fr, rt, 0.9), crossing(fr, rt, 0.1)
                scale = 1e3 if k < 3 else math.degrees(1.0)
                summary.append({"task": name, "axis": axis, "side": side, "limit": abs(bound) * scale,
                                "f50": f50, "width_fraction": f10 - f90, "width": (f10 - f90) * abs(bound) * scale,
                                "rates": " ".join(f"{v:.2f}" for v in rt)})
    with open(out / "scan_summary.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    for r in rows:
        if r["axis"] == "canonical":
            print(f"{r['task']} canonical grasp: {r['successes']}/{r['trials']} succeed ({r['invalid']} invalid)")
    for s in summary:
        print(f"{s['task']} {s['axis']}{s['side']} limit {s['limit']:.2f}  f50 {s['f50']:.2f}  "
              f"width {s['width']:.3f} ({s['width_fraction']:.2f})  rates {s['rates']}")


if __name__ == "__main__":
    main()
