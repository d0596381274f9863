"""The paper's figures (matplotlib, Agg; each written as PNG and PDF).

- ``fig_adc_vs_gp``: ADC (green) and success probability (red) of every test
  image of a task, sorted by ADC, one panel per method (paper Fig. adc_vs_gp).
- ``fig_controlled_adc_vs_gp``: ADC and p under a controlled displacement
  along each axis of the grasp frame, from the task model and the part
  model; rotations left, translations right (Fig. controlled_adc_vs_gp).
- ``fig_succ_adc_xyplot``: p against ADC, one panel per task (Fig. succ_adc_xyplot).
- ``fig_model_slices``: the task model along each of the six axes through the
  canonical grasp, with the validated success rate of a controlled
  experiment beside it when given (Fig. 1, pull_figure).
- ``fig_calibration``: the executed success rate against p in bins of p (a
  reliability diagram), one panel per task and all tasks pooled.
- ``fig_truth_vs_p``: per task, each method's average p against the rate at
  which the robot succeeded executing its estimates, with both intervals.

Figures are built on ``matplotlib.figure.Figure`` (no pyplot state), so
they can be drawn from any thread or process.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..errors import InputError
from ..files import atomic_write
from ..se3 import phi
from . import metrics

__all__ = ["AXES", "save_figure", "controlled_curves", "fig_adc_vs_gp", "fig_controlled_adc_vs_gp",
           "fig_succ_adc_xyplot", "fig_model_slices", "read_controlled", "fig_calibration", "fig_truth_vs_p"]

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")
ADC_COLOR, P_COLOR = "tab:green", "tab:red"


def save_figure(fig: Figure, stem) -> list[Path]:
    """Write ``fig`` to ``stem.png`` (120 dpi) and ``stem.pdf`` (``files.atomic_write``); returns both paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    # no creation date in the PDF: the same figure gives the same bytes (a resumed run equals a whole one)
    for ext, kw in ((".png", {"dpi": 120}), (".pdf", {"metadata": {"CreationDate": None}})):
        path = stem.with_suffix(ext)
        with atomic_write(path, "wb") as fh:
            fig.savefig(fh, format=ext[1:], **kw)
        out.append(path)
        # the layout is solved now: keep it for the PDF instead of solving it again
        fig.set_layout_engine("none")
    return out


def _panels(n, ncols, width, height):
    """A figure of ``n`` panels in rows of ``ncols``, each ``width`` x ``height`` inches; the grid's
    spare panels hidden. Returns (figure, the n axes)."""
    ncols = max(1, min(ncols, n))
    nr = (n + ncols - 1) // ncols
    fig = Figure(figsize=(width * ncols, height * nr), layout="constrained")
    axes = fig.subplots(nr, ncols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def fig_adc_vs_gp(rows, task, stem, methods=None, ncols=3):
    """ADC and p of all images of ``task``, sorted by ADC, one panel per method.

    Parameters
    ----------
    rows : score rows (``scoring.score_results``); those with an estimate are drawn
    task : str, the task to draw
    stem : output path without extension
    methods : order of the panels (default: order of appearance)

    Returns
    -------
    list of written paths (PNG, PDF)
    """
    sel = [r for r in rows if r["task"] == task and r["status"] == "ok"]
    methods = methods or list(dict.fromkeys(r["method"] for r in rows if r["task"] == task))
    if not methods:
        raise ValueError(f"no scored rows for task {task!r}")
    fig, axes = _panels(len(methods), ncols, 4.2, 2.8)
    for ax, method in zip(axes, methods):
        mine = sorted((r for r in sel if r["method"] == method), key=lambda r: r["adc_m"])
        x = np.arange(len(mine))
        ax.plot(x, [r["adc_m"] for r in mine], ".", color=ADC_COLOR, ms=4, label="ADC")
        ax.set_ylabel("ADC (m)", color=ADC_COLOR)
        ax.set_xlabel("image (sorted by ADC)")
        ax.set_title(str(method))
        ax2 = ax.twinx()
        ax2.plot(x, [r["p"] for r in mine], ".", color=P_COLOR, ms=4, label="p")
        ax2.set_ylim(-0.05, 1.05)
        ax2.set_ylabel("success probability", color=P_COLOR)
        if not mine:
            ax.text(0.5, 0.5, "no estimates", transform=ax.transAxes, ha="center", va="center")
    fig.suptitle(f"ADC (green) and success probability (red), {task}")
    return save_figure(fig, stem)


def controlled_curves(task, model, points, n=61, span=1.0):
    """p and ADC under a displacement along each grasp-frame axis alone.

    The estimate is ``T_est = G · Φ(v e_k) · G⁻¹`` (ground truth = identity),
    v over ``span`` times the task's sampling limits on axis k.

    Returns
    -------
    dict axis -> (values (n,) m or rad, p (n,), adc (n,) m)
    """
    G = np.asarray(task.T_model_grasp, dtype=np.float64)
    Ginv = np.linalg.inv(G)
    out = {}
    for k, axis in enumerate(AXES):
        lo, hi = np.asarray(task.limits, dtype=np.float64)[k] * span
        values = np.linspace(lo, hi, n)
        theta = np.zeros((n, 6))
        theta[:, k] = values
        p = np.asarray(model.predict_proba(theta), dtype=np.float64).reshape(-1)
        adc = np.array([metrics.adc(G @ phi(th) @ Ginv, np.eye(4), points) for th in theta])
        out[axis] = (values, p, adc)
    return out


def fig_controlled_adc_vs_gp(curves_by_task, stem):
    """ADC and p under controlled single-axis displacement; one row per task.

    Parameters
    ----------
    curves_by_task : dict task name -> ``controlled_curves`` output
    stem : output path without extension
    """
    if not curves_by_task:
        raise ValueError("no task curves to draw")
    names = list(curves_by_task)
    fig = Figure(figsize=(9, 2.6 * len(names)), layout="constrained")
    axes = fig.subplots(len(names), 2, squeeze=False)
    for i, name in enumerate(names):
        curves = curves_by_task[name]
        for j, (group, scale, unit) in enumerate(((("rx", "ry", "rz"), np.degrees(1.0), "deg"),
                                                  (("tx", "ty", "tz"), 1000.0, "mm"))):
            ax = axes[i, j]
            ax2 = ax.twinx()
            for axis, color in zip(group, AXIS_COLORS):
                if axis not in curves:
                    continue
                v, p, adc = curves[axis]
                ax.plot(np.asarray(v) * scale, p, "-", color=color, label=f"p, {axis}")
                ax2.plot(np.asarray(v) * scale, adc, "--", color=color, lw=1, label=f"ADC, {axis}")
            ax.set_ylim(-0.05, 1.05)
            ax.set_ylabel("success probability")
            ax2.set_ylabel("ADC (m), dashed")
            ax.set_xlabel(f"displacement ({unit})")
            ax.set_title(f"{name}: {'rotation' if j == 0 else 'translation'}")
            ax.legend(fontsize=7, loc="lower left")
    return save_figure(fig, stem)


def fig_succ_adc_xyplot(series_by_task, stem, ncols=2):
    """Success probability against ADC, one panel per task.

    Parameters
    ----------
    series_by_task : dict task -> list of (label, adc (n,) m, p (n,)); the label
        "controlled" marks the single-axis sweeps, drawn grey underneath
    stem : output path without extension
    """
    if not series_by_task:
        raise ValueError("no series to draw")
    names = list(series_by_task)
    fig, axes = _panels(len(names), ncols, 4.2, 3.2)
    for ax, name in zip(axes, names):
        for label, adc, p in series_by_task[name]:
            if label == "controlled":  # the single-axis sweeps: background for the images' points
                ax.scatter(adc, p, s=5, color="0.7", zorder=0, label="controlled, one axis")
            else:
                ax.scatter(adc, p, s=10, alpha=0.7, label=str(label))
        ax.set_xscale("symlog", linthresh=1e-3)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("ADC (m)")
        ax.set_ylabel("success probability")
        ax.set_title(str(name))
        ax.legend(fontsize=7)
    return save_figure(fig, stem)


def read_controlled(path):
    """A controlled per-axis experiment as {axis: (values (n,), success rate (n,), trials (n,))}.

    CSV (``taskpose validate``'s ``validation.csv``, or its folder; read by
    ``sampling.validation_file.read_validation_csv``) with ``#``
    comment lines and a header holding ``axis`` (tx ... rz or
    0-5) and ``value`` (m or rad), and either ``rate`` (or ``p``), or
    ``successes`` and ``trials``, or ``y`` (one row per trial, 0/1).
    """
    from ..sampling.validation_file import read_validation_csv

    path = Path(path)
    if path.is_dir():  # the output folder of `taskpose validate`
        path = path / "validation.csv"
    _, columns, records = read_validation_csv(path)
    cols = set(columns)
    acc = {}
    for i, rec in records:
        axis = rec["axis"].strip()
        if axis.isdigit() and int(axis) < 6:
            axis = AXES[int(axis)]
        if axis not in AXES:
            raise InputError(f"unknown axis {axis!r}; expected one of {list(AXES)}", path=path, row=i, field="axis")
        try:
            value = float(rec["value"])
            if "successes" in cols and "trials" in cols:
                s, n = float(rec["successes"]), float(rec["trials"])
            elif "rate" in cols or "p" in cols:
                s, n = float(rec.get("rate", rec.get("p"))), 1.0
            elif "y" in cols:
                s, n = float(rec["y"]), 1.0
            else:
                raise InputError("expected rate, p, successes+trials or y columns", path=path)
        except ValueError as exc:
            raise InputError(f"not a number: {exc}", path=path, row=i) from None
        a = acc.setdefault(axis, {})
        cur = a.setdefault(value, [0.0, 0.0])
        cur[0] += s
        cur[1] += n
    out = {}
    for axis, a in acc.items():
        v = np.array(sorted(x for x in a if a[x][1] > 0))  # a point with no valid trial measured nothing
        if not v.size:
            continue
        out[axis] = (v, np.array([a[x][0] / a[x][1] for x in v]), np.array([a[x][1] for x in v]))
    return out


def fig_model_slices(model, task, stem, controlled=None, n=201, title=None):
    """The task model along each axis through the canonical grasp (paper Fig. 1).

    Parameters
    ----------
    model : object with ``predict_proba``
    task : Task (its ``limits`` set the range of each slice)
    stem : output path without extension
    controlled : dict from ``read_controlled`` (or a path to read), optional:
        the measured success rate, drawn in yellow beside the model's curve (with its 95%
        interval when the file counts trials)
    """
    if controlled is not None and not isinstance(controlled, dict):
        controlled = read_controlled(controlled)
    lim = np.asarray(task.limits, dtype=np.float64)
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    for k, (ax, axis) in enumerate(zip(axes, AXES)):
        lo, hi = lim[k]
        pad = 0.15 * (hi - lo)
        v = np.linspace(lo - pad, hi + pad, n)
        theta = np.zeros((n, 6))
        theta[:, k] = v
        p = np.asarray(model.predict_proba(theta), dtype=np.float64).reshape(-1)
        scale, unit = (1000.0, "mm") if k < 3 else (np.degrees(1.0), "deg")
        ax.plot(v * scale, p, color=AXIS_COLORS[k % 3], label="model")
        if controlled and axis in controlled:
            cv, rate, trials = controlled[axis]
            x = np.asarray(cv) * scale
            ax.plot(x, rate, "o-", color="gold", ms=4, label="measured")
            if np.all(trials >= 2):  # counted trials: the rate's 95% Clopper-Pearson interval
                from ..stats import clopper_pearson

                lo_ci, hi_ci = clopper_pearson(np.rint(rate * trials), trials)
                ax.errorbar(x, rate, yerr=np.clip([rate - lo_ci, hi_ci - rate], 0, None), fmt="none",
                            ecolor="goldenrod", capsize=2, lw=0.8)
        ax.axvspan(lo * scale, hi * scale, color="0.92", zorder=0)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(f"{axis} ({unit})")
        ax.set_ylabel("P(X=1 | θ)")
        ax.legend(fontsize=7)
    fig.suptitle(title or f"{task.name}: success probability along each axis (grey: sampling limits)")
    return save_figure(fig, stem)


def _label(x) -> str:
    """A name as matplotlib text: a '$' in a method name would start mathtext (and may not parse)."""
    return str(x).replace("$", r"\$")


def _num(x) -> float:
    """A float from a summary value (None, as JSON writes NaN, is NaN)."""
    return float("nan") if x is None else float(x)


def _rate_square(ax, xlabel, name) -> None:
    """A panel of p (x) against the executed success rate (y), both in [0, 1] at the same scale."""
    ax.set_xlim(-0.03, 1.03)
    ax.set_ylim(-0.03, 1.03)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("executed success rate")
    ax.set_title(_label(name))


def fig_calibration(calibration, stem, ncols=3):
    """Reliability diagram: mean executed success rate against mean p per bin of p.

    Parameters
    ----------
    calibration : dict panel name (a task, or "all") -> bins of ``truth.calibration_bins``
    stem : output path without extension

    Each non-empty bin is a point whose area grows with its count (written beside it); a
    model that predicts the robot puts the points on the diagonal.
    """
    if not calibration:
        raise ValueError("no calibration bins to draw")
    names = list(calibration)
    fig, axes = _panels(len(names), ncols, 3.4, 3.3)
    for ax, name in zip(axes, names):
        bins = [b for b in calibration[name] if b.get("count")]
        x = np.array([_num(b["mean_p"]) for b in bins])
        y = np.array([_num(b["mean_rate"]) for b in bins])
        n = np.array([int(b["count"]) for b in bins])
        ax.plot([0, 1], [0, 1], "--", color="0.6", lw=1)
        if len(bins):
            ax.scatter(x, y, s=15 + 185 * np.sqrt(n / n.max()), color=P_COLOR, alpha=0.7, zorder=3)
            for xi, yi, ni in zip(x, y, n):
                ax.annotate(str(ni), (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=7)
        else:
            ax.text(0.5, 0.5, "no executed estimates", transform=ax.transAxes, ha="center", va="center")
        _rate_square(ax, "mean p in the bin", name)
    fig.suptitle("Calibration: what the robot achieved against P(X=1 | θ̂) (numbers: estimates per bin)")
    return save_figure(fig, stem)


def fig_truth_vs_p(aggregates, stem, ncols=3, band=0.05):
    """Per task, each method's average p against its executed success rate (setting all).

    Parameters
    ----------
    aggregates : rows of ``truth.truth_aggregates`` (those of setting "all" are drawn)
    stem : output path without extension
    band : half-width of the grey band around the diagonal (the goal |gap| <= band)

    Both 95 % bootstrap intervals are drawn as error bars.
    """
    rows = [a for a in aggregates if a["setting"] == "all"
            and np.isfinite(_num(a["avg_p"])) and np.isfinite(_num(a["executed_rate"]))]
    if not rows:
        raise ValueError("no method with both an average p and an executed rate")
    names = sorted({a["task"] for a in rows})
    fig, axes = _panels(len(names), ncols, 3.8, 3.6)
    for ax, name in zip(axes, names):
        ax.fill_between([0, 1], [-band, 1 - band], [band, 1 + band], color="0.92", zorder=0)
        ax.plot([0, 1], [0, 1], "--", color="0.6", lw=1)
        for a in (a for a in rows if a["task"] == name):
            x, y = _num(a["avg_p"]), _num(a["executed_rate"])
            # an interval that could not be computed (one row) is drawn as none
            xerr = np.nan_to_num([[x - _num(a["avg_p_lo"])], [_num(a["avg_p_hi"]) - x]]).clip(0)
            yerr = np.nan_to_num([[y - _num(a["executed_rate_lo"])], [_num(a["executed_rate_hi"]) - y]]).clip(0)
            ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt="o", ms=5, capsize=3, label=_label(a["method"]))
        _rate_square(ax, "average p", name)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Average p against what the robot achieved (grey: |gap| <= {band:g})")
    return save_figure(fig, stem)
