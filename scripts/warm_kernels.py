"""Compile taskpose's numba kernels once, at install time (they are cached on disk).

Runs each compiled stage on tiny inputs: the success model (fit, predict, the
large-N path), SHOT and the neighbour grid, and the estimators' scoring kernels.
"""
import time

import numpy as np


def main():
    from taskpose.runtime import configure_process

    configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load
    t0 = time.time()
    from taskpose.success import SuccessModel
    from taskpose.tasks import load_task

    rng = np.random.default_rng(0)
    task = load_task("task4")
    lo, hi = task.limits[:, 0], task.limits[:, 1]
    theta = rng.uniform(lo, hi, (400, 6))
    y = (np.linalg.norm((theta - (lo + hi) / 2) / (hi - lo), axis=1) < 0.4).astype(int)
    model = SuccessModel(limits=task.limits, max_iter=3).fit(theta, y)
    model.predict_proba(theta[:10])
    SuccessModel(limits=task.limits, bandwidth=model.bandwidth_, neighbors="local").fit(theta, y).predict_proba(theta[:5])

    from taskpose.features import estimate_normals, shot

    pts = rng.normal(size=(2000, 3)) * 0.01
    nrm = estimate_normals(pts, k=16, viewpoint=np.zeros(3))
    shot(pts, nrm, np.arange(0, 2000, 50), 0.01, return_lrf=True)

    from taskpose.estimators import get_estimator  # noqa: F401  (imports the jit modules)
    print(f"kernels compiled and cached in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
