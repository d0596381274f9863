"""Quality measures of a fitted success model.

All but the effective sample size use the leave-one-out predictions
p̂_LOO(θ_i, i) (paper Sec. 3.1), so they judge the model on samples it did not
see: the LOO log-likelihood, the LOO Brier score (Brier 1950, mean squared
error of a probability forecast), a reliability table (predicted against
observed success rate per bin), and Kish's effective sample size
(Σw)²/Σw² of the kernel weights at a query.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import P_CLIP, SuccessModel, check_theta

__all__ = ["CalibrationTable", "loo_log_likelihood", "loo_brier_score", "calibration_table",
           "effective_sample_size", "summary"]


@dataclass(frozen=True)
class CalibrationTable:
    """Reliability bins of LOO predictions.

    Attributes
    ----------
    edges : (B+1,) float, bin edges in [0, 1]
    count : (B,) int, samples per bin
    mean_predicted : (B,) float, mean p̂_LOO per bin (NaN when empty)
    observed : (B,) float, success rate per bin (NaN when empty)
    """

    edges: np.ndarray
    count: np.ndarray
    mean_predicted: np.ndarray
    observed: np.ndarray

    @property
    def expected_calibration_error(self) -> float:
        """Σ_b (n_b / N) |observed_b - predicted_b| over non-empty bins."""
        ok = self.count > 0
        return float(np.sum(self.count[ok] * np.abs(self.observed[ok] - self.mean_predicted[ok])) / self.count.sum())

    def to_text(self) -> str:
        lines = ["  bin            n   predicted  observed"]
        for k in range(len(self.count)):
            pred = "-" if self.count[k] == 0 else f"{self.mean_predicted[k]:.3f}"
            obs = "-" if self.count[k] == 0 else f"{self.observed[k]:.3f}"
            lines.append(f"  [{self.edges[k]:.1f}, {self.edges[k + 1]:.1f})  {self.count[k]:6d}   {pred:>9}  {obs:>8}")
        return "\n".join(lines)


def loo_log_likelihood(model: SuccessModel) -> float:
    """Total LOO log-likelihood at the fitted bandwidth (p clipped to [1e-12, 1-1e-12])."""
    return model.loo_log_likelihood()


def loo_brier_score(model: SuccessModel) -> float:
    """Mean of (p̂_LOO(θ_i, i) - y_i)² over the samples; 0 is perfect, 0.25 is a coin."""
    p = model.loo_proba()
    return float(np.mean((p - model.y_) ** 2))


def calibration_table(model: SuccessModel, n_bins: int = 10) -> CalibrationTable:
    """Reliability table of the LOO predictions in ``n_bins`` equal bins of [0, 1]."""
    p = model.loo_proba()
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, n_bins - 1)
    count = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        pred = np.bincount(idx, weights=p, minlength=n_bins) / count
        obs = np.bincount(idx, weights=model.y_.astype(float), minlength=n_bins) / count
    return CalibrationTable(edges, count, pred, obs)


def effective_sample_size(model: SuccessModel, theta) -> np.ndarray:
    """Kish's effective number of samples behind p̂ at each query, (Σw)²/Σw².

    Parameters
    ----------
    theta : (M, 6) float, m and rad

    Returns
    -------
    (M,) float; 0 where every weight underflows. Limits are not applied.
    """
    sums = model.kernel_sums(check_theta(theta))
    s = sums[:, 0] + sums[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sums[:, 2] > 0, s * s / np.where(sums[:, 2] > 0, sums[:, 2], 1.0), 0.0)


def summary(model: SuccessModel, n_bins: int = 10) -> dict:
    """The diagnostics in one dict (for printing and for the model file)."""
    p = model.loo_proba()
    y = model.y_
    pc = np.clip(p, P_CLIP, 1 - P_CLIP)
    ll = float(np.sum(np.where(y == 1, np.log(pc), np.log1p(-pc))))
    table = calibration_table(model, n_bins)
    return {
        "loo_log_likelihood": ll,
        "loo_log_likelihood_per_sample": ll / len(y),
        "loo_brier": float(np.mean((p - y) ** 2)),
        "base_rate": float(y.mean()),
        "brier_of_base_rate": float(y.mean() * (1 - y.mean())),
        "expected_calibration_error": table.expected_calibration_error,
        "ess_at_canonical": float(effective_sample_size(model, np.zeros((1, 6)))[0]),
        "p_at_canonical": float(model.predict_proba(np.zeros((1, 6)))[0]),
    }
