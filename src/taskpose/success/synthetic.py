"""A built-in synthetic success function over a task's sampling limits, and its sampler.

Stands in for a physical or simulated setup (the first demo, tests): success
depends smoothly on a couple of axes and is certain near the canonical grasp
θ = 0, like the paper's tasks, where a few displacement directions decide the
outcome and the rest hardly matter.

p(θ) = 1 / (1 + exp((r - radius) / softness)),  r = |(θ_A - c_A) / (scale · range_A)|

over the relevant axes A, with c the centre (θ = 0 by default, or the middle
of the limits) and range_A the width of the limits.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..samples import Samples
from ..tasks import AXES, Task, load_task

__all__ = ["SyntheticSuccess", "sample_synthetic", "plot_slices"]


@dataclass(frozen=True)
class SyntheticSuccess:
    """A smooth success probability over sampling limits.

    Parameters
    ----------
    limits : (6, 2) float, m and rad
    axes : tuple of axis names, the relevant axes (default ty and rz)
    radius, softness : float, the logistic edge in units of ``scale · range``
    scale : float
    centre : "zero" (θ = 0) or "middle" (of the limits)
    """

    limits: np.ndarray
    axes: tuple = ("ty", "rz")
    radius: float = 0.9
    softness: float = 0.05
    scale: float = 0.45
    centre: str = "zero"

    def __call__(self, theta) -> np.ndarray:
        """p(θ), (M,) for θ (M, 6); 0 outside the limits (the task always fails there)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        lim = np.asarray(self.limits, dtype=np.float64)
        idx = [AXES.index(a) for a in self.axes]
        c = np.zeros(6) if self.centre == "zero" else lim.mean(axis=1)
        width = lim[:, 1] - lim[:, 0]
        r = np.sqrt(np.sum(((theta[:, idx] - c[idx]) / (self.scale * width[idx])) ** 2, axis=1))
        p = 1.0 / (1.0 + np.exp((r - self.radius) / self.softness))
        inside = np.all((theta >= lim[:, 0]) & (theta <= lim[:, 1]), axis=1)
        return np.where(inside, p, 0.0)


def _limits(task):
    if isinstance(task, Task):
        return task.limits, task.name
    if isinstance(task, str):
        t = load_task(task)
        return t.limits, t.name
    return np.asarray(task, dtype=np.float64), "synthetic"


def sample_synthetic(task, n: int, rng=None, success: SyntheticSuccess | None = None) -> Samples:
    """Draw ``n`` samples uniformly within a task's limits, outcomes from the synthetic p.

    Parameters
    ----------
    task : Task, built-in task name, or (6, 2) limits
    n : int
    rng : Generator, int or None
    success : SyntheticSuccess, optional (default: ty and rz relevant, centred at θ = 0)

    Returns
    -------
    Samples with meta (task, setup) and extra column ``p_true``
    """
    rng = np.random.default_rng(rng)
    limits, name = _limits(task)
    success = success or SyntheticSuccess(limits)
    theta = rng.uniform(limits[:, 0], limits[:, 1], (int(n), 6))
    p = success(theta)
    y = (rng.random(int(n)) < p).astype(np.int8)
    meta = {"task": name, "setup": "synthetic", "relevant_axes": ",".join(success.axes)}
    return Samples(theta, y, meta, {"p_true": p})


def plot_slices(model, path, truth=None, n: int = 201) -> None:
    """p̂ along each axis through θ = 0 within the limits, one panel per axis (PNG).

    Parameters
    ----------
    model : fitted SuccessModel
    path : output image path
    truth : callable θ (M, 6) -> (M,), optional, drawn for comparison
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..files import atomic_write

    lim = model.limits_
    fig, axs = plt.subplots(2, 3, figsize=(10, 5.5), sharey=True)
    for k, ax in enumerate(axs.ravel()):
        grid = np.linspace(lim[k, 0], lim[k, 1], n)
        theta = np.zeros((n, 6))
        theta[:, k] = grid
        unit, factor = ("mm", 1e3) if k < 3 else ("deg", np.degrees(1.0))
        ax.plot(grid * factor, model.predict_proba(theta), label="model")
        if truth is not None:
            ax.plot(grid * factor, truth(theta), "--", label="true")
        ax.set_xlabel(f"{AXES[k]} ({unit})")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axs[0, 0].set_ylabel("P(success)")
    axs[1, 0].set_ylabel("P(success)")
    axs[0, 0].legend(loc="lower center", fontsize=8)
    fig.suptitle("success probability along each axis through the canonical grasp")
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
