"""Evaluation speed: metrics against obvious references measured in the same run.

Prints ratios (reference time / taskpose time); machine load cancels out.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from taskpose.evaluation import metrics


def _pose(rng):
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 0.1
    return T


def _best(fn, repeat=5):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5000, 3)) * 0.05
    T_est, T_gt = _pose(rng), _pose(rng)

    def adc_loop():
        R1, t1, R2, t2 = T_est[:3, :3], T_est[:3, 3], T_gt[:3, :3], T_gt[:3, 3]
        return sum(float(np.linalg.norm(R1 @ x + t1 - R2 @ x - t2)) for x in pts) / len(pts)

    t_adc = _best(lambda: metrics.adc(T_est, T_gt, pts))
    t_loop = _best(adc_loop, repeat=2)
    t_adi = _best(lambda: metrics.adi(T_est, T_gt, pts))
    small = pts[:1500]

    def adi_small_brute():
        a = small @ T_est[:3, :3].T + T_est[:3, 3]
        b = small @ T_gt[:3, :3].T + T_gt[:3, 3]
        return np.sqrt(((b[:, None] - a[None]) ** 2).sum(-1)).min(1).mean()

    t_adi_small = _best(lambda: metrics.adi(T_est, T_gt, small))
    t_brute_small = _best(adi_small_brute, repeat=2)
    print(f"ADC, 5000 points: {t_adc * 1e3:.2f} ms; per-point loop / taskpose = {t_loop / t_adc:.0f}x")
    print(f"ADI, 5000 points: {t_adi * 1e3:.2f} ms")
    print(f"ADI, 1500 points: k-d tree {t_adi_small * 1e3:.2f} ms; brute force / taskpose = "
          f"{t_brute_small / t_adi_small:.0f}x")


if __name__ == "__main__":
    main()
