"""The learning curve of issue 17: validation measures against the number of attempts, per model and design.

For each task and seed, one run of the centred design and one of the active design
(``taskpose sample --design centred|active``) to the largest N; the models are fitted on
their nested prefixes (the first N attempts of a run are that design's N-attempt sample:
neither design depends on the budget), every attempt counted, the active design's warm
start included. Models: the paper's Nadaraya-Watson estimate (``SuccessModel``) and the
boundary model (``BoundaryModel``), with their defaults. Measures, each against one
experiment per task and seed that no model's samples share:

1. the paper's per-axis controlled experiments (``sampling.validate.validate``, 30 trials
   per point, 9 points per axis and 0), held against each model by
   ``evaluation.controlled.agreement``: the largest per-axis mean |p − rate| and the share
   of points whose p lies inside the rate's 95 % Clopper-Pearson interval;
2. held-out off-axis points (``evaluation.offaxis.run_offaxis``: 200 draws of the centred
   design, 10 trials each), held against each model by ``offaxis.measures_of_rows``: mean
   |p − rate| and the Brier score over every attempt, beside the constant-rate baseline.

With ``--setup scripted`` the cell is ``ScriptedSetup`` and its success is a known
synthetic function (``--truth``; ``RegionSuccess`` over the task's limits), so the error
of each model against the truth itself is reported too (``truth_axis_max_mae``: the
largest per-axis mean |p − p_true| over the controlled grid; ``truth_offaxis_mae``: mean
|p − p_true| over the off-axis points): no binomial noise. With ``--setup sim`` (or
``module:factory``) the same runs go to the task's cell; logs and experiments resume,
so an interrupted run is continued by running the same command again.

Seeds: the experiments of sample seed s use the seed s + ``EXPERIMENT_SEED_OFFSET``, so
they share no random stream with the samples.

Outputs (``--out``): ``learning_curve.csv`` (one row per task, seed, design, model and N),
``learning_curve.png`` (the measures against N, mean over tasks and seeds, the range shaded;
with a known truth a fifth panel, the error against it), ``learning_curve.json`` (whether the
active design reaches the centred design's figures at ``--reference`` attempts with
``--budget`` attempts or fewer, and for each active N the centred attempts with the same mean
figure), and the runs themselves under ``<task>/seed<s>/``. ``--replot`` summarises an
existing CSV again; ``--bound`` prints how many attempts any design could save, in the
linearised model at a product truth's own parameters (``design_bound``).

Measured (scripted cell, steep box ``--truth product``, Tasks 1-4, seeds 200 and 201, fresh:
the active design's parameters were chosen on seeds 100 and 101): the boundary model's mean
|p − p_true| at the off-axis points from 1,100 active attempts is the centred design's at
about 1,500 (0.061 against 0.073 at 1,100, 0.040 at 3,300), and from 3,300 active attempts
the centred design's at about 6,700 (0.028; 0.023 at 10,000). The measured off-axis
|p − rate| (10 trials) and Brier score: 1,100 active attempts are worth about 2,100 and 1,900
centred ones. It does not reach the centred design's 3,300-attempt figures with 1,100: at
the truth's own parameters no design needs fewer than 1 / 2.7 of the centred design's
attempts for the same mean variance (``--bound``), and a warm start of 300 and a quarter of
exploration leave at most 2.0x at 1,100 attempts. The paper's NW estimate is worse on the
active design's samples (off-axis 0.26 against 0.22 at 1,100: its kernel averages the dense
boundary samples into its neighbours); fit it on centred samples.

Usage:
    python scripts/learning_curve.py --setup scripted --truth product --tasks task1 task2 task3 task4 \
        --seeds 200 201 --out out/learning_curve [--n 1000 1100 3300 10000] [--workers 2]
    python scripts/learning_curve.py --setup sim --tasks task1 task2 task3 task4 --seeds 0 --out out/lc_sim
    python scripts/learning_curve.py --bound --truth product --tasks task1 task3 --budget 1100 --out out/lc
"""
from __future__ import annotations

import os

# Many small fits in this process: a threaded BLAS only waits for its threads (measured: a boundary-model
# fit 2.5-7x slower on a loaded 2-core machine). Set before numpy loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import csv
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.errors import InputError
from taskpose.evaluation.controlled import agreement
from taskpose.evaluation.figures import read_controlled
from taskpose.files import atomic_write
from taskpose.parallel import make_executor
from taskpose.sampling.active import ActiveDesign
from taskpose.sampling.log import read_log
from taskpose.evaluation.offaxis import measures_of_rows, run_offaxis
from taskpose.sampling.runner import collect_samples
from taskpose.sampling.validate import validate, write_validation
from taskpose.success import BoundaryModel, SuccessModel
from taskpose.success.synthetic import RegionSuccess
from taskpose.tasks import AXES, load_task

#: Steep synthetic truths (kind, widths in limit units, softness): the validation study's steep shapes
#: (``scripts/study_validation.py``), p(0) ≈ 1 and p < 0.05 at each single-axis limit.
TRUTHS = {
    "product": ("product", [0.85] * 6, 0.05),
    "product-0.6": ("product", [0.6] * 6, 0.05),
    "product-mixed": ("product", [0.9, 0.5, 0.9, 0.9, 0.5, 0.5], 0.05),
    "ellipsoid": ("ellipsoid", [0.75] * 6, 0.05),
    "few-axes": ("ellipsoid", [3.0, 0.45, 3.0, 3.0, 3.0, 0.45], 0.05),
}
MODELS = {"nw": SuccessModel, "boundary": BoundaryModel}
DESIGNS = ("centred", "active")
EXPERIMENT_SEED_OFFSET = 1_000_003
FIELDS = ("task", "truth", "seed", "design", "model", "n_attempts", "n_valid", "n_success", "axis_max_mae",
          "axis_inside_share", "offaxis_mean_abs_error", "offaxis_brier", "offaxis_brier_baseline",
          "offaxis_brier_skill", "truth_axis_max_mae", "truth_offaxis_mae", "fit_seconds")
#: The measures compared between the designs, and whether lower is better.
MEASURES = {"axis_max_mae": True, "axis_inside_share": False, "offaxis_mean_abs_error": True, "offaxis_brier": True,
            "truth_axis_max_mae": True, "truth_offaxis_mae": True}


def fit(kind, task, attempts):
    """The ``kind`` model fitted on the valid attempts of ``attempts``, and its fit time (s)."""
    valid = [a for a in attempts if a.valid]
    theta = np.array([a.theta for a in valid], dtype=np.float64)
    y = np.array([a.y for a in valid], dtype=np.int8)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model = MODELS[kind](limits=task.limits).fit(theta, y)
    return model, time.perf_counter() - t0


class _Constant:
    """p = 0.5 everywhere: the model the experiments are first run with (their attempts do not depend on it)."""

    def predict_proba(self, theta):
        return np.full(np.asarray(theta).reshape(-1, 6).shape[0], 0.5)


def experiments(task, folder: Path, seed: int, setup: str, options: dict, executor, trials: int, points: int):
    """The controlled experiments and the off-axis points of one task and seed, run once (then read back).

    Returns
    -------
    controlled : {axis: (values, rate, trials)} (``figures.read_controlled``)
    offaxis_rows : list of dict (``offaxis`` point rows: θ, trials, successes, ...)
    """
    vdir = folder / "controlled"
    if not (vdir / "validation.csv").is_file():
        result = validate(task, _Constant(), trials=trials, points=9, seed=seed, setup=setup, setup_options=options,
                          executor=executor)
        write_validation(result, vdir, task, None, seed=seed)
    result = run_offaxis(task, _Constant(), folder / "offaxis", points=points, trials=10, seed=seed, setup=setup,
                         setup_options=options, executor=executor, progress=False, figure=False)
    return read_controlled(vdir), result.rows


def measure(model, controlled, rows, truth) -> dict:
    """The validation measures of one model (and its error against the truth, when known)."""
    a = agreement(controlled, model)
    theta = np.array([[r[k] for k in AXES] for r in rows], dtype=np.float64)
    m = measures_of_rows(rows, p=np.asarray(model.predict_proba(theta), dtype=np.float64))
    def num(v):  # None where a measure is undefined (one trial per point: no interval; a rate of 0 or 1)
        return math.nan if v is None else float(v)

    out = {"axis_max_mae": num(a["max_mae"]), "axis_inside_share": num(a["all"]["inside_share"]),
           "offaxis_mean_abs_error": num(m["mean_abs_error"]), "offaxis_brier": num(m["brier"]),
           "offaxis_brier_baseline": num(m["brier_baseline"]), "offaxis_brier_skill": num(m["brier_skill"]),
           "truth_axis_max_mae": math.nan, "truth_offaxis_mae": math.nan}
    if truth is not None:
        worst = 0.0
        for k, axis in enumerate(AXES):
            values = controlled[axis][0]
            q = np.zeros((len(values), 6))
            q[:, k] = values
            worst = max(worst, float(np.mean(np.abs(model.predict_proba(q) - truth(q)))))
        out["truth_axis_max_mae"] = worst
        out["truth_offaxis_mae"] = float(np.mean(np.abs(model.predict_proba(theta) - truth(theta))))
    return out


def run_task_seed(task, seed, args, active, executor, log=print) -> list[dict]:
    truth = RegionSuccess.over(task, *TRUTHS[args.truth]) if args.setup == "scripted" else None
    options = {"success": truth} if truth is not None else {}
    folder = Path(args.out) / task.name / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    n_max = max(args.n)
    runs = {}
    for design in DESIGNS:
        path = folder / f"{design}.csv"
        t0 = time.perf_counter()
        # the budget is in attempts; valid samples are asked for until the log holds n_max attempts
        while not path.exists() or len(read_log(path).attempts) < n_max:
            have = read_log(path) if path.exists() else None
            missing = n_max - (len(have.attempts) if have else 0)
            collect_samples(task, (have.n_valid if have else 0) + missing, path, seed=seed, setup=args.setup,
                            setup_options=options, design=design, active=active if design == "active" else None,
                            resume=True, executor=executor, progress=False)
        runs[design] = read_log(path).attempts[:n_max]
        log(f"{task.name} seed {seed}: {design} run of {n_max} attempts ready ({time.perf_counter() - t0:.0f} s)")
    controlled, rows = experiments(task, folder, seed + EXPERIMENT_SEED_OFFSET, args.setup, options, executor,
                                   args.trials, args.offaxis_points)
    out = []
    for design in DESIGNS:
        for n in sorted(args.n):
            attempts = runs[design][:n]
            for kind in MODELS:
                try:
                    model, seconds = fit(kind, task, attempts)
                except InputError as exc:  # e.g. no success yet among the first attempts of a cell
                    log(f"  {design:7s} N={n:5d} {kind:8s} not fitted: {exc}")
                    continue
                rec = {"task": task.name, "truth": args.truth if truth is not None else "", "seed": seed,
                       "design": design, "model": kind, "n_attempts": len(attempts),
                       "n_valid": sum(a.valid for a in attempts), "n_success": sum(a.valid and a.y for a in attempts),
                       "fit_seconds": seconds, **measure(model, controlled, rows, truth)}
                out.append(rec)
                log(f"  {design:7s} N={n:5d} {kind:8s} axis max MAE {rec['axis_max_mae']:.3f} inside "
                    f"{rec['axis_inside_share']:.0%}  off-axis |p-rate| {rec['offaxis_mean_abs_error']:.3f} Brier "
                    f"{rec['offaxis_brier']:.4f} (baseline {rec['offaxis_brier_baseline']:.4f})"
                    + (f"  truth: axis {rec['truth_axis_max_mae']:.3f} off-axis {rec['truth_offaxis_mae']:.3f}"
                       if truth is not None else ""))
    return out


def reach(rows, reference: int, budget: int) -> dict:
    """Per task, model and measure: the centred design's figure at ``reference`` attempts (mean over seeds)
    and the fewest attempts <= ``budget`` at which the active design's mean is as good, or None."""
    out = {}
    for task in sorted({r["task"] for r in rows}):
        for model in MODELS:
            sel = [r for r in rows if r["task"] == task and r["model"] == model]
            for name, lower in MEASURES.items():
                ref = [r[name] for r in sel if r["design"] == "centred" and r["n_attempts"] == reference]
                if not ref or not np.all(np.isfinite(ref)):
                    continue
                target = float(np.mean(ref))
                found, figures = None, {}
                budgets = {r["n_attempts"] for r in sel if r["design"] == "active" and r["n_attempts"] <= budget}
                for n in sorted(budgets):
                    v = float(np.mean([r[name] for r in sel if r["design"] == "active" and r["n_attempts"] == n]))
                    figures[n] = v
                    if found is None and (v <= target if lower else v >= target):
                        found = n
                out[f"{task}/{model}/{name}"] = {"centred_at_reference": target, "active": figures,
                                                 "reached_at": found}
    return out


def equivalents(rows) -> dict:
    """Per model and measure: the centred design's attempts for the active design's figure at each N.

    The mean over tasks and seeds of each curve, and for each active N the number of centred
    attempts with the same mean, interpolated linearly in log N and log figure between the
    centred curve's points (a string ">N" or "<N" beyond its ends; None where it is not monotone).
    """
    out = {}
    for model in MODELS:
        for name, lower in MEASURES.items():
            curves = {}
            for design in DESIGNS:
                sel = [r for r in rows if r["model"] == model and r["design"] == design]
                ns = sorted({r["n_attempts"] for r in sel})
                curves[design] = [(n, float(np.mean([r[name] for r in sel if r["n_attempts"] == n]))) for n in ns]
            cn = np.array([n for n, _ in curves["centred"]], dtype=float)
            cv = np.array([v for _, v in curves["centred"]], dtype=float)
            if not len(cn) or not np.all(np.isfinite(cv)) or np.any(cv <= 0):
                continue
            key = -np.log(cv) if lower else np.log(cv)           # rising with N where the curve improves
            monotone = bool(np.all(np.diff(key) > 0))
            res = {}
            for n, v in curves["active"]:
                if not (np.isfinite(v) and v > 0):
                    continue
                k = -np.log(v) if lower else np.log(v)
                if not monotone:
                    res[n] = None
                elif k < key[0]:
                    res[n] = f"<{int(cn[0])}"
                elif k > key[-1]:
                    res[n] = f">{int(cn[-1])}"
                else:
                    res[n] = int(round(float(np.exp(np.interp(k, key, np.log(cn))))))
            out[f"{model}/{name}"] = {"active": dict(curves["active"]), "centred": dict(curves["centred"]),
                                      "centred_attempts_for_active": res}
    return out


def plot(rows, path, title, trials=30) -> None:
    """The validation measures against N (log scales): mean over tasks and seeds, min-max shaded;
    with a known truth (scripted) a fifth panel, the error against it at the off-axis points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    panels = [("axis_max_mae", f"per-axis: max MAE ({trials} trials per point)", 0.1, True),
              ("axis_inside_share", "per-axis: share of p inside the 95% interval", 0.9, False),
              ("offaxis_mean_abs_error", "off-axis: mean |p - rate| (10 trials per point)", None, True),
              ("offaxis_brier", "off-axis: Brier score (dotted: a constant rate)", None, False)]
    if all(np.isfinite(r["truth_offaxis_mae"]) for r in rows):
        panels.append(("truth_offaxis_mae", "off-axis: mean |p - p_true| (the truth)", None, True))
    style = {("nw", "centred"): ("C0", "--", "o"), ("nw", "active"): ("C0", "-", "s"),
             ("boundary", "centred"): ("C1", "--", "o"), ("boundary", "active"): ("C1", "-", "s")}
    label = {"nw": "paper NW", "boundary": "boundary model"}
    ns_all = sorted({r["n_attempts"] for r in rows})
    ticks = [n for k, n in enumerate(ns_all) if k == 0 or n > 1.25 * ns_all[k - 1]]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.7 * len(panels), 3.9), constrained_layout=True)
    for ax, (name, text, goal, logy) in zip(axes, panels):
        for (model, design), (color, ls, marker) in style.items():
            sel = [r for r in rows if r["model"] == model and r["design"] == design]
            ns = sorted({r["n_attempts"] for r in sel})
            vals = [[r[name] for r in sel if r["n_attempts"] == n] for n in ns]
            ax.plot(ns, [np.mean(v) for v in vals], ls=ls, color=color, marker=marker, ms=4,
                    mfc="white" if design == "centred" else color, label=f"{label[model]}, {design}")
            ax.fill_between(ns, [np.min(v) for v in vals], [np.max(v) for v in vals], color=color,
                            alpha=0.07 if design == "centred" else 0.15, lw=0)
        if name == "offaxis_brier":
            base = [np.mean([r["offaxis_brier_baseline"] for r in rows if r["n_attempts"] == n]) for n in ns_all]
            ax.plot(ns_all, base, ":", color="grey")
        if goal is not None:
            ax.axhline(goal, color="k", lw=0.8, ls=":")
        ax.axvline(1100, color="grey", lw=0.6, alpha=0.5)   # the paper's robot: 1,100 attempts a day
        ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
            ax.yaxis.set_minor_formatter(NullFormatter())
            ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.set_yticks([v for v in (0.01, 0.02, 0.05, 0.1, 0.2, 0.3) if ax.get_ylim()[0] <= v <= ax.get_ylim()[1]])
        ax.set_xticks(ticks, [f"{n:,}" for n in ticks], fontsize=7)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("attempts (warm start included)", fontsize=8)
        ax.set_title(text, fontsize=8.5)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=9)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


def summarise(rows, args, active, out: Path, log=print) -> None:
    """Write the CSV, the JSON of the comparisons and the figure of ``rows``; print the comparisons."""
    with atomic_write(out / "learning_curve.csv") as fh:
        fh.write(f"# setup: {args.setup}\n# truth: {args.truth if args.setup == 'scripted' else ''}\n"
                 f"# active: warm_start={active.warm_start} batch={active.batch} explore={active.explore} "
                 f"pool={active.pool}\n")
        w = csv.DictWriter(fh, FIELDS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in r.items()})
    verdict = reach(rows, args.reference, args.budget)
    equal = equivalents(rows)
    with atomic_write(out / "learning_curve.json") as fh:
        json.dump({"setup": args.setup, "truth": args.truth, "tasks": args.tasks, "seeds": args.seeds,
                   "active": vars(active), "reference": args.reference, "budget": args.budget, "reach": verdict,
                   "equivalent_centred_attempts": equal}, fh, indent=1)
        fh.write("\n")
    truth = f", truth {args.truth} (steep)" if args.setup == "scripted" else ""
    plot(rows, out / "learning_curve.png",
         f"learning curve: setup {args.setup}{truth}; tasks {', '.join(args.tasks)}; seeds "
         f"{', '.join(map(str, args.seeds))}; mean over tasks and seeds, range shaded", trials=args.trials)
    log(f"\nDoes the active design reach the centred design's {args.reference}-attempt figure with "
        f"<= {args.budget}? (mean over seeds, per task)")
    for key, v in verdict.items():
        act = ", ".join(f"{n}: {x:.4f}" for n, x in v["active"].items())
        log(f"  {key:45s} centred@{args.reference} {v['centred_at_reference']:.4f}; active {act} -> "
            + (f"yes, at {v['reached_at']}" if v["reached_at"] else "no"))
    log("\nCentred attempts with the active design's figure (mean over tasks and seeds; log-log interpolation):")
    for key, v in equal.items():
        log(f"  {key:36s} " + ", ".join(f"active {n}: {c}" for n, c in v["centred_attempts_for_active"].items()))
    log(f"wrote {out / 'learning_curve.csv'}, {out / 'learning_curve.png'}, {out / 'learning_curve.json'}")


def design_bound(task, spec, n: int, design: ActiveDesign, pool_size: int = 8000, iterations: int = 300) -> dict:
    """How many attempts any design could save, in the linearised model at the truth's own parameters.

    For a product truth the boundary model holds the truth exactly (one face per side of each
    axis, α = w / s, β = ±1 / s on its axis, p0 → 1). At those parameters the mean variance of
    p̂ over the active design's target (``sampling.active.target_matrix``: the centred design and
    the six axes) from n attempts of design w (weights over a pool of centred draws) is
    tr((I0 + n Σ w_i v_i v_iᵀ)⁻¹ A), I0 the fit's limit points and penalty. The efficiency of a
    design is the centred design's variance over its own: how many times fewer attempts it needs,
    asymptotically. Designs: the centred one; weights p(1 − p) (attempts at the boundary);
    the optimal weights (I-optimal, the multiplicative algorithm); the active design's best case
    (its warm start and exploration share, the rest optimal).

    Returns
    -------
    dict name -> efficiency (float)
    """
    from taskpose.sampling import active as act
    from taskpose.sampling.procedure import sample_displacement

    kind, widths, soft = spec
    if kind != "product":
        raise SystemExit(f"--bound needs a product truth (the boundary model holds it exactly), not {kind}")
    F = 12
    x = np.zeros(7 * F + 1)
    beta = np.zeros((F, 6))
    for m in range(F):
        k, side = divmod(m, 2)
        beta[m, k] = (1.0 if side else -1.0) / soft
        x[m] = widths[k] / soft
    x[F:7 * F], x[-1] = beta.ravel(), 14.0
    model = BoundaryModel(limits=task.limits, **act.MODEL_OPTIONS)
    model.limits_, model.limits_from_data_ = np.asarray(task.limits, dtype=np.float64), False
    model._set_params(x)
    rng = np.random.default_rng(0)
    pool = np.array([sample_displacement(task.limits, rng, "centred") for _ in range(pool_size)])
    p, g = act.log_p_gradient(model, pool)
    V = act.information_rows(p, g)
    A = act.target_matrix(model, pool)
    prior = act.information_matrix(model, np.zeros((0, 6))) + 1e-12 * np.eye(x.size)

    def variance(w, attempts=n):
        return float(np.trace(np.linalg.solve(prior + attempts * (V.T * w) @ V, A)))

    centred = np.full(pool_size, 1.0 / pool_size)
    w = centred.copy()
    for _ in range(iterations):
        C = np.linalg.inv((V.T * w) @ V + 1e-12 * np.eye(x.size))
        d = np.einsum("ij,jk,ik->i", V, C @ A @ C, V)
        w = w * d / np.sum(w * d)
    edge = p * (1.0 - p) / np.sum(p * (1.0 - p))
    warm = min(design.warm_start, n) / n
    best_active = warm * centred + (1 - warm) * (design.explore * centred + (1 - design.explore) * w)
    base = variance(centred)
    return {"centred": 1.0, "boundary p(1-p)": base / variance(edge), "optimal": base / variance(w),
            "active, best case": base / variance(best_active)}


def read_rows(path) -> list[dict]:
    """The rows of a ``learning_curve.csv`` (numbers as numbers)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    for r in rows:
        for k in FIELDS:
            if k in ("seed", "n_attempts", "n_valid", "n_success"):
                r[k] = int(r[k])
            elif k not in ("task", "truth", "design", "model"):
                r[k] = float(r[k])
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setup", default="scripted", help="scripted (a known synthetic truth), sim, or module:factory")
    ap.add_argument("--truth", default="product", choices=sorted(TRUTHS), help="the scripted cell's success (steep)")
    ap.add_argument("--tasks", nargs="+", default=["task1", "task3"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[200, 201])
    ap.add_argument("--n", nargs="+", type=int, default=[1000, 1100, 3300, 10000], help="attempts per model")
    ap.add_argument("--trials", type=int, default=30, help="trials per point of the controlled experiments")
    ap.add_argument("--offaxis-points", type=int, default=200)
    ap.add_argument("--warm-start", type=int, default=ActiveDesign.warm_start)
    ap.add_argument("--batch", type=int, default=ActiveDesign.batch)
    ap.add_argument("--explore", type=float, default=ActiveDesign.explore)
    ap.add_argument("--reference", type=int, default=3300, help="the centred design's budget to be reached ...")
    ap.add_argument("--budget", type=int, default=1100, help="... by the active design with this many attempts")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--replot", action="store_true", help="only summarise the learning_curve.csv in --out again")
    ap.add_argument("--bound", action="store_true",
                    help="only print how many attempts any design could save at --budget attempts (product truths)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    active = ActiveDesign(warm_start=args.warm_start, batch=args.batch, explore=args.explore)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.bound:
        for name in args.tasks:
            eff = design_bound(load_task(name), TRUTHS[args.truth], args.budget, active)
            print(f"{name}, truth {args.truth}, {args.budget} attempts: efficiency (centred attempts / design's, "
                  "same mean variance of p) " + ", ".join(f"{k} {v:.2f}" for k, v in eff.items()))
        return 0
    if args.replot:
        summarise(read_rows(out / "learning_curve.csv"), args, active, out)
        return 0
    rows = []
    with make_executor(args.workers) as executor:
        for name in args.tasks:
            task = load_task(name)
            for seed in args.seeds:
                rows.extend(run_task_seed(task, seed, args, active, executor))
    summarise(rows, args, active, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
