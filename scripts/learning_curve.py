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
2. held-out off-axis points (``sampling.offaxis.run_offaxis``: 200 draws of the centred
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
``learning_curve.png`` (the four measures against N, mean over tasks and seeds, the range
shaded), ``learning_curve.json`` (whether the active design reaches the centred design's
figures at ``--reference`` attempts with ``--budget`` attempts or fewer), and the runs
themselves under ``<task>/seed<s>/``.

Usage:
    python scripts/learning_curve.py --setup scripted --truth product --tasks task1 task3 --seeds 200 201 \\
        --out out/learning_curve [--n 1000 1100 3300 10000] [--workers 2]
    python scripts/learning_curve.py --setup sim --tasks task1 task2 task3 task4 --seeds 0 --out out/lc_sim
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

from taskpose.evaluation.controlled import agreement
from taskpose.evaluation.figures import read_controlled
from taskpose.files import atomic_write
from taskpose.parallel import make_executor
from taskpose.sampling.active import ActiveDesign
from taskpose.sampling.log import read_log
from taskpose.sampling.offaxis import measures_of_rows, run_offaxis
from taskpose.sampling.runner import collect_samples, make_setup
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
        local = make_setup(task, setup, **options)
        write_validation(result, vdir, task, None, setup_name=local.name, setup_version=local.version, seed=seed)
    result = run_offaxis(task, _Constant(), folder / "offaxis", points=points, trials=10, seed=seed, setup=setup,
                         setup_options=options, executor=executor, progress=False, figure=False)
    return read_controlled(vdir), result.rows


def measure(model, controlled, rows, truth) -> dict:
    """The validation measures of one model (and its error against the truth, when known)."""
    a = agreement(controlled, model)
    theta = np.array([[r[k] for k in AXES] for r in rows], dtype=np.float64)
    m = measures_of_rows(rows, p=np.asarray(model.predict_proba(theta), dtype=np.float64))
    out = {"axis_max_mae": a["max_mae"], "axis_inside_share": a["all"]["inside_share"],
           "offaxis_mean_abs_error": m["mean_abs_error"], "offaxis_brier": m["brier"],
           "offaxis_brier_baseline": m["brier_baseline"], "offaxis_brier_skill": m["brier_skill"],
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
                model, seconds = fit(kind, task, attempts)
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
                for n in sorted({r["n_attempts"] for r in sel if r["design"] == "active" and r["n_attempts"] <= budget}):
                    v = float(np.mean([r[name] for r in sel if r["design"] == "active" and r["n_attempts"] == n]))
                    figures[n] = v
                    if found is None and (v <= target if lower else v >= target):
                        found = n
                out[f"{task}/{model}/{name}"] = {"centred_at_reference": target, "active": figures,
                                                 "reached_at": found}
    return out


def plot(rows, path, title, trials=30) -> None:
    """The four validation measures against N (log scale): mean over tasks and seeds, min-max shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    panels = [("axis_max_mae", f"per-axis: max MAE ({trials} trials per point)", 0.1),
              ("axis_inside_share", "per-axis: share of p inside the 95% interval", 0.9),
              ("offaxis_mean_abs_error", "off-axis: mean |p - rate|", None),
              ("offaxis_brier", "off-axis: Brier score", None)]
    style = {("nw", "centred"): ("C0", "--", "o"), ("nw", "active"): ("C0", "-", "s"),
             ("boundary", "centred"): ("C1", "--", "o"), ("boundary", "active"): ("C1", "-", "s")}
    label = {"nw": "paper NW", "boundary": "boundary model"}
    ns_all = sorted({r["n_attempts"] for r in rows})
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.9), constrained_layout=True)
    for ax, (name, text, goal) in zip(axes, panels):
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
            ax.plot(ns_all, base, ":", color="grey", label="constant rate (baseline)")
            ax.legend(handles=ax.get_lines()[-1:], fontsize=7, loc="upper right")
        if goal is not None:
            ax.axhline(goal, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_xticks(ns_all, [f"{n:,}" for n in ns_all], fontsize=7)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("attempts (warm start included)")
        ax.set_title(text, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=9)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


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
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    active = ActiveDesign(warm_start=args.warm_start, batch=args.batch, explore=args.explore)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with make_executor(args.workers) as executor:
        for name in args.tasks:
            task = load_task(name)
            for seed in args.seeds:
                rows.extend(run_task_seed(task, seed, args, active, executor))
    with atomic_write(out / "learning_curve.csv") as fh:
        fh.write(f"# setup: {args.setup}\n# truth: {args.truth if args.setup == 'scripted' else ''}\n"
                 f"# active: warm_start={active.warm_start} batch={active.batch} explore={active.explore} "
                 f"pool={active.pool}\n")
        w = csv.DictWriter(fh, FIELDS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in r.items()})
    verdict = reach(rows, args.reference, args.budget)
    with atomic_write(out / "learning_curve.json") as fh:
        json.dump({"setup": args.setup, "truth": args.truth, "tasks": args.tasks, "seeds": args.seeds,
                   "active": vars(active), "reference": args.reference, "budget": args.budget, "reach": verdict},
                  fh, indent=1)
        fh.write("\n")
    truth = f", truth {args.truth} (steep)" if args.setup == "scripted" else ""
    plot(rows, out / "learning_curve.png",
         f"learning curve: setup {args.setup}{truth}; tasks {', '.join(args.tasks)}; seeds "
         f"{', '.join(map(str, args.seeds))}; mean over tasks and seeds, range shaded", trials=args.trials)
    print(f"\nDoes the active design reach the centred design's {args.reference}-attempt figure with <= {args.budget}?")
    for key, v in verdict.items():
        act = ", ".join(f"{n}: {x:.4f}" for n, x in v["active"].items())
        print(f"  {key:45s} centred@{args.reference} {v['centred_at_reference']:.4f}; active {act} -> "
              + (f"yes, at {v['reached_at']}" if v["reached_at"] else "no"))
    print(f"wrote {out / 'learning_curve.csv'}, {out / 'learning_curve.png'}, {out / 'learning_curve.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
