"""The statistics a task model is judged by: the exact binomial interval and the goals.

Used by the experiments that run attempts (``taskpose.sampling.validate``, the
off-axis points) and by what reads their files (``taskpose.evaluation``: the
report, the controlled-experiment figures, the executed truth), so that both
judge by the same numbers.

- the controlled experiments (paper Fig. 1): a validated model has a mean
  |p − rate| of at most ``GOAL_MAE`` on every axis and p inside the rate's 95 %
  Clopper-Pearson interval at ``GOAL_INSIDE`` of the points or more
  (``goal_verdict``);
- the held-out off-axis points: in every tenth of p holding ``BIN_MIN_POINTS``
  points or more, |mean p − mean rate| at most ``GOAL_BIN_GAP``.
"""
from __future__ import annotations

import numpy as np
from scipy.stats import beta

__all__ = ["clopper_pearson", "GOAL_MAE", "GOAL_INSIDE", "goal_verdict", "BIN_MIN_POINTS", "GOAL_BIN_GAP"]

#: The goal of a validated model: mean |p − rate| at most this on every axis ...
GOAL_MAE = 0.1
#: ... and p inside the rate's 95 % interval at this share of the points or more.
GOAL_INSIDE = 0.9

#: A bin of p (tenths) is judged when it holds this many points or more ...
BIN_MIN_POINTS = 20
#: ... and its |mean p − mean rate| must then be at most this (issue 17's goal).
GOAL_BIN_GAP = 0.05


def clopper_pearson(successes, trials, confidence: float = 0.95):
    """Exact (Clopper-Pearson) binomial interval.

    low = B⁻¹(α/2; s, n − s + 1) (0 when s = 0), high = B⁻¹(1 − α/2; s + 1, n − s) (1 when s = n),
    with B⁻¹ the beta quantile and α = 1 − confidence (Clopper & Pearson 1934).

    Parameters
    ----------
    successes, trials : int or array of int
    confidence : float

    Returns
    -------
    low, high : float or arrays
    """
    s = np.asarray(successes, dtype=np.float64)
    n = np.asarray(trials, dtype=np.float64)
    if np.any(n < 1) or np.any(s < 0) or np.any(s > n):
        raise ValueError("need 0 <= successes <= trials and trials >= 1")
    a = 1.0 - confidence
    with np.errstate(invalid="ignore"):
        low = np.where(s > 0, beta.ppf(a / 2, s, n - s + 1), 0.0)
        high = np.where(s < n, beta.ppf(1 - a / 2, s + 1, n - s), 1.0)
    if low.ndim == 0:
        return float(low), float(high)
    return low, high


def goal_verdict(per_axis_mae, inside_share) -> dict:
    """The validation goal judged on the per-axis mean errors and the share of points inside.

    An axis without a measured point has a NaN error and fails the goal."""
    worst = float(np.max(per_axis_mae))
    return {"max_mae": worst, "inside_share": float(inside_share), "goal_mae": GOAL_MAE, "goal_inside": GOAL_INSIDE,
            "met": bool(worst <= GOAL_MAE and inside_share >= GOAL_INSIDE)}
