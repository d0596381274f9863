"""How well can the paper's estimator validate a success region of a given shape?

The controlled experiments of issue 3 (Fig. 1 of the paper) compare the fitted
model's p along each axis through θ = 0 with the empirical success rate of
``trials`` attempts per grid point. This study runs the same comparison on
known synthetic success functions over a normalised 6-D box (limits ±1), so
the only error is the estimator's: N uniform samples, LOO bandwidths, a
binomial draw per grid point, the Clopper-Pearson interval.

Shapes (u = θ / limit per axis):
- ``product``: p = Π_i σ((|u_i| − w_i) / s), independent failure modes, one per axis;
- ``ellipsoid``: p = σ((‖u / w‖ − 1) / s), displacements that add up (pins in holes);
- ``few-axes``: as ellipsoid over 2-3 axes, the others tolerant up to their limit.

Why the edges must be steep: take the product shape with one logistic edge
per axis, p = Π σ((w − |u_i|) / s). 100 successes in 100 attempts at θ = 0 are
likely only if p(0) >= 0.99, so σ(w / s)^6 >= 0.99 and w / s >= 6.4; success
below 5 % at a single-axis limit needs σ((w − 1) / s) < 0.05, so (1 − w) / s
>= 2.95. Together 1 / s >= 9.3: every edge is at most 0.11 half-widths soft,
as steep as issue 3 requires of the tasks.

With ``--admissible`` the study sweeps every product and ellipsoid shape that
meets those constraints (widths 0.4-0.9, s = 0.05 and 0.1). With the centred
design at N = 3,300 none meets the goal: max MAE 0.12-0.33, 56-81 % inside.
At N = 10,000 and 30,000 (one seed) the errors fall to 0.08-0.19, but the
share inside stays at 59-89 %, except for one shape at 10,000 (94 %). With the
paper's 10 trials per point (``--trials 10``) the intervals widen and 5 of the
12 shapes have 90 % or more inside, but the MAE stays at 0.12-0.33.

Usage: python scripts/study_validation.py [--n 3300 10000] [--seeds 2] [--design centred] [--admissible]
       [--trials 10]
"""
from __future__ import annotations

import argparse

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.sampling.procedure import DESIGNS, sample_displacement
from taskpose.stats import clopper_pearson
from taskpose.success import SuccessModel
from taskpose.success.synthetic import region_success

SHAPES = {
    # name: (kind, w per axis, softness)
    "product, all axes at 0.85": ("product", [0.85] * 6, 0.05),
    "product, 3 axes at 0.5, 3 at 0.9": ("product", [0.9, 0.5, 0.9, 0.9, 0.5, 0.5], 0.05),
    "ellipsoid, all axes at 1.0": ("ellipsoid", [1.0] * 6, 0.15),
    "few-axes (ty, tz, rz)": ("ellipsoid", [3.0, 0.6, 0.8, 3.0, 3.0, 0.6], 0.1),
    "few-axes (ty, rz)": ("ellipsoid", [3.0, 0.45, 3.0, 3.0, 3.0, 0.45], 0.1),
    # the tasks' own constraints, p(0) ~ 1 and p < 0.05 at every single-axis limit, with soft edges
    "ellipsoid, all axes at 0.75, soft": ("ellipsoid", [0.75] * 6, 0.1),
    "product, all axes at 0.6, soft": ("product", [0.6] * 6, 0.1),
}


success = region_success


def study(p, n, seed, trials=30, points=9, design="uniform"):
    rng = np.random.default_rng(seed)
    limits = np.tile([-1.0, 1.0], (6, 1))
    u = np.array([sample_displacement(limits, rng, design) for _ in range(n)])
    y = (rng.random(n) < p(u)).astype(np.int8)
    model = SuccessModel(limits=limits).fit(u, y)
    grid = np.linspace(-1, 1, points)
    mae, inside = [], []
    for axis in range(6):
        q = np.zeros((points, 6))
        q[:, axis] = grid
        k = rng.binomial(trials, p(q))
        lo, hi = clopper_pearson(k, trials)
        pm = model.predict_proba(q)
        mae.append(np.mean(np.abs(k / trials - pm)))
        inside.extend((lo <= pm) & (pm <= hi))
    return y.mean(), model.predict_proba(np.zeros((1, 6)))[0], max(mae), np.mean(inside)


def admissible_shapes(widths=(0.4, 0.55, 0.7, 0.8, 0.9), softness=(0.05, 0.1)):
    """Every product and ellipsoid shape of these widths and softnesses that meets the tasks'
    constraints: p(0) >= 0.99 (100 of 100 at the canonical grasp) and p < 0.05 at each single-axis limit."""
    shapes = {}
    for kind in ("product", "ellipsoid"):
        for s in softness:
            for w in widths:
                p = success(kind, [w] * 6, s)
                at_limit = np.zeros((1, 6))
                at_limit[0, 0] = 1.0
                if p(np.zeros((1, 6)))[0] >= 0.99 and p(at_limit)[0] < 0.05:
                    shapes[f"{kind}, all axes at {w:g}, s = {s:g}"] = (kind, [w] * 6, s)
    return shapes


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[3300])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--design", default="uniform", choices=DESIGNS, help="the samples' design (as taskpose sample)")
    ap.add_argument("--trials", type=int, default=30, help="attempts per grid point (the paper: 10)")
    ap.add_argument("--admissible", action="store_true",
                    help="instead of the named shapes, sweep every admissible product and ellipsoid shape")
    args = ap.parse_args()
    shapes = admissible_shapes() if args.admissible else SHAPES
    print(f"{'shape':36s} {'N':>6s} {'success':>8s} {'p(0)':>5s} {'max MAE':>8s} {'inside':>7s}")
    for name, (kind, w, s) in shapes.items():
        for n in args.n:
            rows = np.array([study(success(kind, w, s), n, seed, trials=args.trials, design=args.design)
                             for seed in range(args.seeds)])
            m = rows.mean(axis=0)
            print(f"{name:36s} {n:6d} {m[0]:8.3f} {m[1]:5.2f} {m[2]:8.3f} {m[3]:7.2f}", flush=True)
    print("goal of issue 3: max MAE <= 0.1 and inside >= 0.90")


if __name__ == "__main__":
    main()
