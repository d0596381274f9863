"""``taskpose validate``: a task model against attempts in its cell.

Two measures (issue 17): (1) the paper's controlled per-axis experiments (Fig. 1), and
(2) held-out off-axis points where pose estimates land (``taskpose.evaluation.offaxis``):
the centred design and, with ``--executed``, the θ̂ that ``taskpose execute`` ran.
"""
from __future__ import annotations

import sys

from ..setups.registry import DEFAULT_SETUP
from ._common import add_executor_args, executor_from_args

MEASURES = ("controlled", "offaxis")


def register(subparsers) -> None:
    from ..evaluation.offaxis import DEFAULT_POINTS, DEFAULT_TRIALS

    p = subparsers.add_parser(
        "validate", help="a task model against attempts: controlled per-axis experiments (Fig. 1), off-axis points",
        description="(1) controlled: for each axis, attempts at grid points through the task's limits (other axes "
                    "at 0); the empirical success rate with its 95%% Clopper-Pearson interval beside the model's "
                    "p. (2) offaxis: held-out displacements where estimates land (the centred design on a seed "
                    "stream of its own, and the executed estimates of --executed), each run --offaxis-trials "
                    "times: mean |p - rate|, Brier score against a constant rate, reliability diagram. The "
                    "off-axis attempts are logged and resumed (OUT/offaxis_attempts.csv).")
    p.add_argument("--task", required=True, help="built-in task name (task1..task4) or a task file")
    p.add_argument("--model", required=True, metavar="MODEL.npz", help="the fitted task model (any --estimator)")
    p.add_argument("--measures", default=",".join(MEASURES), metavar="LIST",
                   help="comma-separated: controlled, offaxis (default both)")
    p.add_argument("--trials", type=int, default=10,
                   help="controlled: valid attempts per grid point (default 10, as the paper)")
    p.add_argument("--points", type=int, default=9, help="controlled: grid points per axis through the limits "
                                                         "(default 9)")
    p.add_argument("--offaxis-points", type=int, default=DEFAULT_POINTS, metavar="N",
                   help=f"offaxis: points of the centred design (default {DEFAULT_POINTS})")
    p.add_argument("--offaxis-trials", type=int, default=DEFAULT_TRIALS, metavar="K",
                   help=f"offaxis: valid attempts per point (default {DEFAULT_TRIALS})")
    p.add_argument("--executed", action="append", default=[], metavar="PATH",
                   help="offaxis: an execution folder of `taskpose execute` (or its executed.csv); its estimates "
                        "inside the limits are held-out points too; repeatable")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--setup", default=DEFAULT_SETUP, metavar="KIND",
                   help=f"{DEFAULT_SETUP} (the UR5 cells, default), sim (the slides cells of the earlier data), scripted "
                        "(no physics), or module:factory for a real cell")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    add_executor_args(p)
    p.set_defaults(func=run)


def _measures(text: str) -> list[str]:
    from ..errors import InputError

    chosen = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in chosen if m not in MEASURES]
    if unknown or not chosen:
        raise InputError(f"unknown measure(s) {unknown or [text]}; choose from {', '.join(MEASURES)}",
                         field="--measures")
    return chosen


def run(args) -> int:
    from ..errors import InputError
    from ..sampling.runner import SamplingError
    from ..success import load_task_model
    from ..tasks import load_task

    measures = _measures(args.measures)
    if args.executed and "offaxis" not in measures:
        raise InputError("--executed gives off-axis points; add offaxis to --measures", field="--executed")
    task = load_task(args.task)
    try:
        model = load_task_model(args.model)
    except (OSError, ValueError, KeyError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"cannot load the model: {exc}", path=args.model) from None
    try:
        with executor_from_args(args) as executor:
            if "controlled" in measures:
                _controlled(args, task, model, executor)
            if "offaxis" in measures:
                _offaxis(args, task, model, executor)
    except SamplingError as exc:
        print(f"taskpose validate: error: {exc}", file=sys.stderr)
        return 1
    return 0


def _controlled(args, task, model, executor) -> None:
    from ..sampling.validate import validate, write_validation

    result = validate(task, model, trials=args.trials, points=args.points, seed=args.seed, setup=args.setup,
                      executor=executor)
    paths = write_validation(result, args.out, task, model, seed=args.seed)
    for axis, s in result.summary.items():
        print(f"{axis:>4}: points {s['points']:3d}  MAE {s['mae']:.3f}  p inside 95% CI {s['inside_share']:.0%}")
    g = result.goal
    print(f"validation goal (MAE <= {g['goal_mae']:g} on every axis, p inside at >= {g['goal_inside']:.0%} of the "
          "points): " + ("met" if g["met"] else f"not met (largest axis MAE {g['max_mae']:.3f})"))
    print(f"wrote {paths['csv']}, {paths['png']}, {paths['pdf']}")


def _offaxis(args, task, model, executor) -> None:
    from ..evaluation.offaxis import BIN_MIN_POINTS, GOAL_BIN_GAP, run_offaxis

    result = run_offaxis(task, model, args.out, points=args.offaxis_points, trials=args.offaxis_trials,
                         seed=args.seed, setup=args.setup, executed=args.executed or None, executor=executor,
                         progress=True)
    m = result.measures
    ex = result.info.get("executed")
    print(f"off-axis: {m['points']} points ({result.info['centred']} centred"
          + ("" if ex is None else f", {ex['used']} executed estimates; left out {ex['outside']} beyond the limits, "
                                   f"{ex['not_executed']} not executed, {ex['duplicates']} duplicates")
          + f"), {m['attempts']} attempts ({result.attempts_run} run now), success rate {m['rate']:.3f}")
    skill = "" if m["brier_skill"] is None else f", skill {m['brier_skill']:.3f}"
    print(f"off-axis: mean |p - rate| {m['mean_abs_error']:.3f} (a model whose p were the truth would expect "
          f"{m['mean_abs_error_if_true']:.3f} from {args.offaxis_trials} trials per point); "
          f"Brier {m['brier']:.4f} against a constant rate "
          f"{m['brier_baseline']:.4f}{skill}")
    for b in m["bins"]:
        if b["points"]:
            print(f"  p in [{b['lo']:.1f}, {b['hi']:.1f}): {b['points']:4d} points, mean p {b['mean_p']:.3f}, "
                  f"mean rate {b['mean_rate']:.3f}, gap {b['gap']:.3f}" + ("" if b["judged"] else "  (not judged)"))
    g = m["goal"]
    verdict = ("no bin holds enough points" if g["met"] is None else "met" if g["met"]
               else f"not met (largest gap {m['max_bin_gap']:.3f})")
    print(f"off-axis goal (|mean p - mean rate| <= {GOAL_BIN_GAP:g} in every bin of >= {BIN_MIN_POINTS} points): "
          + verdict)
    print(f"wrote {result.paths['csv']}, {result.paths['json']}" + (f", {result.paths['png']}"
                                                                     if "png" in result.paths else ""))
