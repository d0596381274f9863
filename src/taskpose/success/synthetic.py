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
from ..tasks import AXES, Task, limit_units, load_task

__all__ = ["SyntheticSuccess", "region_success", "RegionSuccess", "GaussianSuccess", "gaussian_success",
           "sample_synthetic", "plot_slices", "demo"]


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


def region_success(kind: str, widths, softness: float):
    """A known success region over the box ±1 of limit-scaled displacements u (the validation study's shapes).

    ``"product"``: p(u) = Π_k σ((w_k − |u_k|) / s), a soft box; ``"ellipsoid"``:
    p(u) = σ((1 − ‖u / w‖) / s), a soft ellipsoid; σ the logistic function.

    Returns
    -------
    p : callable, (N, 6) -> (N,) float in [0, 1]
    """
    w = np.asarray(widths, dtype=np.float64)
    if kind not in ("product", "ellipsoid"):
        raise ValueError(f"kind must be 'product' or 'ellipsoid', got {kind!r}")

    def p(u):
        if kind == "product":
            return np.prod(1.0 / (1.0 + np.exp((np.abs(u) - w) / softness)), axis=1)
        r = np.sqrt(np.sum((u / w) ** 2, axis=1))
        return 1.0 / (1.0 + np.exp((r - 1.0) / softness))

    return p


@dataclass(frozen=True)
class RegionSuccess:
    """``region_success`` over a task's limits: p(θ) with u = θ in units of the limits on its side of 0.

    u_k = θ_k / hi_k for θ_k >= 0, θ_k / |lo_k| below (as the boundary model scales θ), so a width
    of 0.85 puts an edge at 0.85 of each limit; p = 0 beyond the limits. Picklable and hashable
    (tuples only), so a ``ScriptedSetup`` can take it as its ``success`` in worker processes.

    Parameters
    ----------
    kind : "product" or "ellipsoid"
    widths : (6,) float, limit units
    softness : float, limit units
    limits : (6, 2) float, m and rad, as nested tuples (``RegionSuccess.over`` converts an array)
    """

    kind: str
    widths: tuple
    softness: float
    limits: tuple

    @classmethod
    def over(cls, limits, kind: str, widths, softness: float) -> "RegionSuccess":
        """The region ``kind`` of ``widths`` and ``softness`` over ``limits`` ((6, 2), or a Task)."""
        lim = np.asarray(getattr(limits, "limits", limits), dtype=np.float64).reshape(6, 2)
        region_success(kind, widths, softness)  # checks the kind
        return cls(kind, tuple(float(w) for w in np.broadcast_to(widths, 6)), float(softness),
                   tuple(tuple(float(v) for v in row) for row in lim))

    def __call__(self, theta) -> np.ndarray:
        """p(θ): (..., 6) float (m, rad) -> (...,) float in [0, 1]."""
        th = np.asarray(theta, dtype=np.float64)
        flat = th.reshape(-1, 6)
        lim = np.asarray(self.limits, dtype=np.float64)
        u = limit_units(flat, lim)
        inside = np.all((flat >= lim[:, 0]) & (flat <= lim[:, 1]), axis=1)
        p = np.where(inside, region_success(self.kind, self.widths, self.softness)(u), 0.0)
        return p.reshape(th.shape[:-1])


@dataclass(frozen=True)
class GaussianSuccess:
    """A Gaussian bump at θ = 0 over a task's limits (the scripted cell's default p(θ)).

    p(θ) = peak · exp(−½ Σ_k (u_k / width)²), u = θ in units of the limits on its side of 0
    (``tasks.limit_units``, as ``RegionSuccess``); so at a single-axis limit
    p = peak · exp(−1 / (2 width²)) (0.044 for width 0.4), and p = 0 outside the limits (as
    the success model). Picklable (tuples only).

    Parameters
    ----------
    limits : (6, 2) float, m and rad, as nested tuples (``gaussian_success`` converts a task's)
    width : float, limit units
    peak : float in [0, 1], p at θ = 0
    """

    limits: tuple
    width: float = 0.4
    peak: float = 1.0

    def __call__(self, theta) -> np.ndarray:
        """p(θ): (..., 6) float (m, rad) -> (...,) float in [0, 1]."""
        th = np.asarray(theta, dtype=np.float64)
        lim = np.asarray(self.limits, dtype=np.float64)
        u = limit_units(th, lim)
        inside = ((th >= lim[:, 0]) & (th <= lim[:, 1])).all(axis=-1)
        return np.where(inside, self.peak * np.exp(-0.5 * np.sum((u / self.width) ** 2, axis=-1)), 0.0)


def gaussian_success(task: Task, width: float = 0.4, peak: float = 1.0) -> GaussianSuccess:
    """``GaussianSuccess`` over the limits of ``task`` (a ``Task``, or anything with ``limits``)."""
    lim = np.asarray(task.limits, dtype=np.float64).reshape(6, 2)
    return GaussianSuccess(tuple(tuple(float(v) for v in row) for row in lim), width, peak)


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


def demo(out_dir, n: int = 3300, task="task3", seed: int = 0, log=print) -> dict:
    """The first demo: synthetic samples -> fit -> diagnostics -> model file and slice plot.

    Writes ``samples_synthetic.csv``, ``success_model.npz`` and
    ``success_slices.png`` to ``out_dir``; reports progress through ``log``.

    Returns
    -------
    dict with the paths written, the bandwidth (6,) and the diagnostics
    """
    import time
    from pathlib import Path

    from ..files import sha256_file
    from ..samples import write_samples
    from .diagnostics import calibration_table, summary
    from .model import SuccessModel

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_task = load_task(task) if isinstance(task, str) else task
    truth = SyntheticSuccess(t_task.limits)
    log(f"drawing {n} samples of the synthetic success function within {t_task.name}'s limits (seed {seed})")
    samples = sample_synthetic(t_task, n, rng=seed, success=truth)
    samples.meta["seed"] = str(seed)
    samples_path = out / "samples_synthetic.csv"
    write_samples(samples_path, samples)
    log(f"fitting the success model ({int(samples.y.sum())} successes of {n})")
    t0 = time.perf_counter()
    model = SuccessModel(limits=t_task.limits, random_state=seed).fit(
        samples.theta, samples.y, callback=lambda it, h, ll: log(f"  iteration {it:3d}  LOO log-likelihood {ll:.3f}"),
        provenance={"sample_file": samples_path.name, "sample_sha256": sha256_file(samples_path),
                    "task": t_task.name, "task_sha256": t_task.sha256, "setup": "synthetic", "seed": seed})
    diag = summary(model)
    model.metadata_["diagnostics"] = diag
    log(f"fit in {time.perf_counter() - t0:.2f} s; bandwidth (m, rad): "
        + " ".join(f"{a}={v:.4g}" for a, v in zip(AXES, model.bandwidth_)))
    log(f"LOO log-likelihood {diag['loo_log_likelihood']:.2f}, LOO Brier {diag['loo_brier']:.4f}, "
        f"calibration error {diag['expected_calibration_error']:.4f}, p(0) = {diag['p_at_canonical']:.3f}")
    log(calibration_table(model).to_text())
    model_path = out / "success_model.npz"
    model.save(model_path)
    plot_path = out / "success_slices.png"
    plot_slices(model, plot_path, truth=truth)
    log(f"wrote {samples_path}, {model_path}, {plot_path}")
    return {"samples": samples_path, "model": model_path, "plot": plot_path,
            "bandwidth": model.bandwidth_, "diagnostics": diag}
