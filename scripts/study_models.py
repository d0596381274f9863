"""The boundary model (issue 17) against the paper's Nadaraya-Watson, per task, on the shipped data.

Three measures per task and model:
(1) the shipped controlled experiments (``<task>_validation.csv``, 30 trials
    per point): max per-axis MAE and share of points with p inside the 95 %
    Clopper-Pearson interval (``evaluation.controlled.agreement``), for the
    models fitted on all shipped samples (the paper's: its shipped ``.npz``);
(2) p at θ = 0;
(3) held-out mean log-likelihood and Brier score per sample.

Splits for (3): a test fold (a fifth of the samples, permutation seed
``--test-seed``) that no choice sees; the rest is split into 4 folds
(``--cv-seed``) on which each candidate form (faces, stars) is scored by
mean held-out log-likelihood, summed over the tasks; the form with the best
total is refitted on the four folds and scored on the test fold, as is the
paper's estimator (LOO bandwidths on the same four folds). Held-out
log-likelihoods clip p to [1e-6, 1 − 1e-6] (the paper's model gives p = 0
far from every success).

Usage: nice -n 10 python scripts/study_models.py [--tasks task1 task2] [--forms 12,0 16,0 16,1] [--select 16,0]
(about 15-25 minutes for all candidates on 2 busy cores; ``--select`` skips the selection)
"""
from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.dataset.build import default_task_models_dir
from taskpose.evaluation.controlled import agreement
from taskpose.samples import read_samples
from taskpose.success import SuccessModel
from taskpose.success.boundary import BoundaryModel
from taskpose.tasks import AXES, load_task

P_HELD = 1e-6


def folds(n, k, seed):
    perm = np.random.default_rng(seed).permutation(n)
    return [np.sort(perm[i::k]) for i in range(k)]


def held_out(p, y):
    """Mean log-likelihood and Brier score per sample."""
    pc = np.clip(p, P_HELD, 1 - P_HELD)
    return float(np.mean(np.where(y == 1, np.log(pc), np.log1p(-pc)))), float(np.mean((p - y) ** 2))


def boundary(form, limits, limit_trials):
    return BoundaryModel(limits=limits, faces=form[0], stars=form[1], limit_trials=limit_trials)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["task1", "task2", "task3", "task4"])
    ap.add_argument("--forms", nargs="+", default=["12,0", "12,1", "20,1"], help="candidates faces,stars")
    ap.add_argument("--select", default=None, help="use this form, skip the selection")
    ap.add_argument("--limit-trials", type=float, default=10.0)
    ap.add_argument("--test-seed", type=int, default=2024)
    ap.add_argument("--cv-seed", type=int, default=0)
    args = ap.parse_args()
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    shipped = default_task_models_dir()
    data = {}
    for name in args.tasks:
        s = read_samples(shipped / f"{name}_samples.csv")
        theta, y = np.asarray(s.theta), np.asarray(s.y).astype(int)
        test = folds(len(y), 5, args.test_seed)[0]
        dev = np.setdiff1d(np.arange(len(y)), test)
        data[name] = (theta, y, np.asarray(load_task(name).limits, dtype=np.float64), dev, test)
    forms = [tuple(int(v) for v in f.split(",")) for f in args.forms]
    if args.select:
        chosen = tuple(int(v) for v in args.select.split(","))
        print(f"form given: faces={chosen[0]}, stars={chosen[1]} (no selection)")
    else:
        print(f"selection: 4-fold CV on the dev samples (cv seed {args.cv_seed}; test fold, seed {args.test_seed}, "
              "left out)")
        total = {f: 0.0 for f in forms}
        for name, (theta, y, lim, dev, _) in data.items():
            fl = folds(dev.size, 4, args.cv_seed)
            for form in forms:
                lls, t0 = [], time.perf_counter()
                for f in fl:
                    tr, te = dev[np.setdiff1d(np.arange(dev.size), f)], dev[f]
                    m = boundary(form, lim, args.limit_trials).fit(theta[tr], y[tr])
                    lls.append(held_out(m.predict_proba(theta[te]), y[te])[0])
                total[form] += float(np.mean(lls))
                print(f"  {name} faces={form[0]:2d} stars={form[1]}  CV log-lik {np.mean(lls):.4f} "
                      f"(fold sd {np.std(lls):.4f})  {(time.perf_counter() - t0) / 4:.1f} s per fit", flush=True)
        chosen = max(forms, key=lambda f: total[f])
        print("  total over tasks: " + ", ".join(f"{f[0]},{f[1]}: {v:.4f}" for f, v in total.items())
              + f"  -> faces={chosen[0]}, stars={chosen[1]}")
    print()
    head = (f"{'task':6s} {'model':9s} {'max MAE':>7s} {'inside':>6s} {'p(0)':>6s} {'test ll':>8s} {'Brier':>6s}  "
            "per-axis MAE " + " ".join(f"{a:>4s}" for a in AXES))
    print(head)
    for name, (theta, y, lim, dev, test) in data.items():
        nw_dev = SuccessModel(limits=lim).fit(theta[dev], y[dev])
        b_dev = boundary(chosen, lim, args.limit_trials).fit(theta[dev], y[dev])
        nw_all = SuccessModel.load(shipped / f"{name}.npz")
        t0 = time.perf_counter()
        b_all = boundary(chosen, lim, args.limit_trials).fit(theta, y)
        t_fit = time.perf_counter() - t0
        for label, full, part in (("paper NW", nw_all, nw_dev), ("boundary", b_all, b_dev)):
            a = agreement(shipped / f"{name}_validation.csv", full)
            ll, br = held_out(part.predict_proba(theta[test]), y[test])
            p0 = float(full.predict_proba(np.zeros((1, 6)))[0])
            print(f"{name:6s} {label:9s} {a['max_mae']:7.3f} {a['all']['inside_share']:6.2f} {p0:6.3f} {ll:8.4f} "
                  f"{br:6.4f}  {'':12s} " + " ".join(f"{a['axes'][k]['mae']:4.2f}" for k in AXES), flush=True)
        print(f"{'':6s} boundary fit on {len(y)} samples: {t_fit:.1f} s, {b_all!r}")
    print("goal of issue 17: max MAE <= 0.1, inside >= 0.90, p(0) >= 0.95 where the cell succeeds 100/100")


if __name__ == "__main__":
    main()
