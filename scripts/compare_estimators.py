"""Can any estimator match the shipped controlled experiments from the shipped samples?

Issue 3's validation goal asks a model fitted on 3,300 samples to stay within
0.1 of the measured success rate (mean over each axis's grid points) and
inside its 95% interval at 90% of the points. The paper's Nadaraya-Watson
estimate misses it on every simulated task. This script asks whether that is
the estimator's fault or the data's: it fits general-purpose classifiers on
the same samples and scores them against the same measured rates
(``<task>_validation.csv``, 30 trials per point). If none of them reaches the
goal either, 3,300 samples do not pin down the single-axis behaviour that the
controlled experiments measure.

Inputs are scaled to [-1, 1] per axis by the task's limits. The classifiers
are scikit-learn's, with settings chosen once, not tuned on the validation:
gradient-boosted trees, a random forest, a multilayer perceptron (mean of three
seeds), a Gaussian-process classifier with one length scale per axis (on 1,500
of the samples, for time), logistic regression on degree-4 polynomials, and an
additive logistic model on per-axis splines (regularisation by 5-fold CV).

On the shipped samples none of them reaches the goal either. The best per task
were: task1 MLP, max MAE 0.20 with 78 % inside; task2 MLP, 0.22 / 82 %; task3
boosted trees, 0.19 / 84 %; task4 MLP, 0.16 / 89 %. The paper's estimate gave
0.42, 0.24, 0.35 and 0.25. Task 4 with 10,000 samples: the MLP 0.18 / 88 %.

Usage (needs ``pip install -e .[study]``; about 5 minutes on 2 cores):
    python scripts/compare_estimators.py [--tasks task1 task4] [--samples task4=big.csv] [--only boost MLP]
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.dataset.build import default_task_models_dir
from taskpose.evaluation.controlled import agreement
from taskpose.samples import read_samples
from taskpose.success import SuccessModel
from taskpose.tasks import AXES, load_task

# Each estimator fits on scaled samples (u, y) and returns p as a function of scaled poses.


def _hgb(u, y):
    from sklearn.ensemble import HistGradientBoostingClassifier

    c = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.05, random_state=0).fit(u, y)
    return lambda q: c.predict_proba(q)[:, 1]


def _forest(u, y):
    from sklearn.ensemble import RandomForestClassifier

    c = RandomForestClassifier(500, min_samples_leaf=3, random_state=0, n_jobs=-1).fit(u, y)
    return lambda q: c.predict_proba(q)[:, 1]


def _mlp(u, y):
    from sklearn.neural_network import MLPClassifier

    nets = [MLPClassifier((64, 64), alpha=1e-3, max_iter=2000, random_state=s).fit(u, y) for s in range(3)]
    return lambda q: np.mean([c.predict_proba(q)[:, 1] for c in nets], axis=0)


def _gp(u, y):
    from sklearn.gaussian_process import GaussianProcessClassifier
    from sklearn.gaussian_process.kernels import RBF

    keep = np.random.default_rng(0).choice(len(y), min(len(y), 1500), replace=False)
    gp = GaussianProcessClassifier(1.0 * RBF(np.full(6, 0.5)), random_state=0).fit(u[keep], y[keep])
    return lambda q: gp.predict_proba(q)[:, 1]


def _poly(u, y):
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import PolynomialFeatures

    f = PolynomialFeatures(4, include_bias=False).fit(u)
    c = LogisticRegression(C=10, max_iter=5000).fit(f.transform(u), y)
    return lambda q: c.predict_proba(f.transform(q))[:, 1]


def _additive(u, y):
    from sklearn.linear_model import LogisticRegressionCV
    from sklearn.preprocessing import SplineTransformer

    s = SplineTransformer(n_knots=12, degree=3).fit(np.vstack([u, -np.ones((1, 6)), np.ones((1, 6))]))
    c = LogisticRegressionCV(Cs=[0.3, 1, 3, 10, 30], cv=5, scoring="neg_log_loss", max_iter=5000)
    c.fit(s.transform(u), y)
    return lambda q: c.predict_proba(s.transform(q))[:, 1]


def _scale(theta, lim):
    """Poses (m, rad) to [-1, 1] per axis over the task's limits."""
    return (2.0 * np.asarray(theta) - lim.sum(axis=1)) / (lim[:, 1] - lim[:, 0])


class _Scaled:
    """A fitted estimator seen as a task model (``predict_proba`` of poses in m and rad)."""

    def __init__(self, predict, limits):
        self.predict, self.limits = predict, limits

    def predict_proba(self, theta):
        return self.predict(_scale(theta, self.limits))


ESTIMATORS = {
    "gradient-boosted trees": _hgb,
    "random forest": _forest,
    "MLP 64-64 (3 seeds)": _mlp,
    "GP classifier (ARD, 1,500)": _gp,
    "logistic, degree-4 poly": _poly,
    "additive logistic, splines": _additive,
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["task1", "task2", "task3", "task4"])
    ap.add_argument("--samples", nargs="*", default=[], metavar="TASK=CSV",
                    help="fit on this sample log instead of the shipped one (the paper's model is then refitted)")
    ap.add_argument("--only", nargs="*", default=[], help="estimators whose names contain one of these words")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")   # convergence chatter of the classifiers
    override = dict(item.split("=", 1) for item in args.samples)
    shipped = default_task_models_dir()
    print(f"{'task':6s} {'estimator':28s} {'N':>6s} {'max MAE':>8s} {'inside':>7s}  per-axis MAE "
          + " ".join(f"{a:>4s}" for a in AXES))
    for name in args.tasks:
        task = load_task(name)
        lim = np.asarray(task.limits, dtype=np.float64)
        samples = read_samples(override.get(name, shipped / f"{name}_samples.csv"))
        theta, y = np.asarray(samples.theta), np.asarray(samples.y)
        if name in override:
            paper = SuccessModel(limits=lim).fit(theta, y)
        else:
            paper = SuccessModel.load(shipped / f"{name}.npz")
        fits = {"paper: Nadaraya-Watson": paper}
        for label, fit in ESTIMATORS.items():
            if not args.only or any(w in label for w in args.only):
                fits[label] = _Scaled(fit(_scale(theta, lim), y), lim)
        for label, model in fits.items():
            a = agreement(shipped / f"{name}_validation.csv", model)
            print(f"{name:6s} {label:28s} {len(y):6d} {a['max_mae']:8.3f} {a['all']['inside_share']:7.2f}  "
                  f"{'':12s} " + " ".join(f"{a['axes'][k]['mae']:4.2f}" for k in AXES), flush=True)
    print("goal of issue 3: max MAE <= 0.1 and inside >= 0.90")


if __name__ == "__main__":
    main()
