"""``taskpose evaluate``: score results files against a dataset; write scores, tables, figures."""
from __future__ import annotations

import sys

from ..errors import InputError


def add_evaluation_args(parser) -> None:
    """Options shared by ``evaluate`` and ``benchmark``."""
    g = parser.add_argument_group("evaluation")
    g.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples per 95%% interval (default 1000)")
    g.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")
    g.add_argument("--no-figures", action="store_true", help="skip the figures")
    g.add_argument("--no-bop-errors", action="store_true", help="skip MSSD and MSPD")
    g.add_argument("--model-points", choices=("cloud", "vertices"), default="cloud",
                   help="model points M of ADC: the model cloud (paper) or the mesh vertices (BOP toolkit)")
    g.add_argument("--max-points", type=int, default=5000, help="at most this many model points (0: all)")
    g.add_argument("--controlled", action="append", default=[], metavar="TASK=CSV",
                   help="a controlled per-axis experiment of TASK, drawn beside its model (Fig. 1)")
    g.add_argument("--offaxis", action="append", default=[], metavar="TASK=CSV",
                   help="held-out off-axis points of TASK (`taskpose validate`'s offaxis.csv), scored with the "
                        "task's model (default: the dataset's tasks/<task>_offaxis.csv)")
    g.add_argument("--task-model", choices=("default", "paper", "nw", "boundary"), default="default",
                   help="which of the dataset's task models scores: its default (the paper's until the new model "
                        "validates), the paper's Nadaraya-Watson (paper = nw), or the boundary model")
    g.add_argument("--executed", action="append", default=[], metavar="PATH",
                   help="the executed truth (`taskpose execute`'s executed.csv, or its folder); repeatable, "
                        "rows concatenated: avg p against what the robot achieved")


def _task_files(items, flag) -> dict:
    out = {}
    for item in items:
        task, sep, path = item.partition("=")
        if not sep or not task or not path:
            raise InputError(f"{flag} expects TASK=CSV, got {item!r}")
        out[task] = path
    return out


def evaluation_kwargs(args) -> dict:
    controlled = _task_files(args.controlled, "--controlled")
    return {"n_boot": args.n_boot, "seed": args.seed, "figures": not args.no_figures,
            "bop_errors": not args.no_bop_errors, "model_points": args.model_points,
            "max_points": args.max_points or None, "controlled": controlled,
            "offaxis": _task_files(args.offaxis, "--offaxis"),
            "executed": list(args.executed) or None, "task_model": args.task_model}


def _f(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def print_truth(doc) -> None:
    """One line per task: avg p against the executed rate per method, and whether the rankings agree."""
    truth = doc.get("truth")
    if not truth:
        return
    ranking = {r["task"]: r for r in truth.get("ranking", [])}
    for task in sorted({a["task"] for a in truth.get("aggregates", [])}):
        mine = sorted((a for a in truth["aggregates"] if a["task"] == task and a["setting"] == "all"),
                      key=lambda a: -(a["avg_p"] if a["avg_p"] is not None else -1.0))
        r = ranking.get(task)
        verdict = "" if r is None else (" ranking equal" if r["equal"] else
                                        f" ranking differs (by rate: {', '.join(r['by_rate'])}; "
                                        f"{len(r.get('discordant', []))} pairs in the other order, "
                                        f"{len(r.get('discordant_separated', []))} of them separated by the "
                                        "executed intervals)")
        print(f"{task} executed: " + ", ".join(f"{a['method']} avg p {_f(a['avg_p'])} vs rate "
                                                f"{_f(a['executed_rate'])}" for a in mine)
              + ";" + verdict, file=sys.stderr)


def scored_with_line(doc) -> str:
    """One line: which task model scored each task (``summary.json``'s ``scored_with``)."""
    from ..success.task_models import describe_estimator

    used = doc.get("scored_with") or {}
    choice = (doc.get("parameters") or {}).get("task_model", "default")
    if not used:
        return f"scored with: no task model was used (--task-model {choice})"
    return f"scored with the {choice} task models: " + "; ".join(
        f"{task} {describe_estimator(u.get('estimator'))}" + (f" {u['file']}" if u.get("file") else "")
        for task, u in sorted(used.items()))


def print_outcome(doc, out) -> None:
    from ..evaluation.tables import terminal_table

    heading = {k: {"part": v.get("part")} for k, v in doc.get("tasks", {}).items()}
    print(terminal_table(doc.get("aggregates", []), heading))
    print(scored_with_line(doc), file=sys.stderr)
    for f in doc.get("results", []):
        bad = {k: v for k, v in f["defects"].items() if v}
        m = f["matching"]
        print(f"{f['method']}: {f['estimates_read']} estimates read, {f['rows_rejected']} rows rejected"
              + (f" {bad}" if bad else "") + f"; matched {m['matched']}, missing {m['missing']}, "
              f"duplicates {m['duplicates']}, extras {m['extras']}, other objects {m['other_objects']}, "
              f"absent images {m['absent_images']}", file=sys.stderr)
    for task, c in sorted((doc.get("controlled") or {}).items()):
        inside = (c.get("all") or {}).get("inside_share")
        if c.get("max_mae") is not None:
            verdict = "" if c.get("goal_met") is None else f" (validation goal {'met' if c['goal_met'] else 'not met'})"
            print(f"{task} model against {c['file']}: largest per-axis mean |p - rate| {c['max_mae']:.2f}"
                  + ("" if inside is None else f", p inside the 95% interval at {inside:.0%} of the points")
                  + verdict, file=sys.stderr)
    for task, m in sorted((doc.get("offaxis") or {}).items()):
        paper = m.get("paper") or {}
        beside = "" if paper.get("brier") is None else f" (the paper's model: {paper['brier']:.4f})"
        gap = m.get("max_bin_gap")
        f4 = lambda x: "-" if x is None else f"{x:.4f}"  # noqa: E731
        print(f"{task} model against off-axis points {m['file']}: mean |p - rate| {_f(m.get('mean_abs_error'))}, "
              f"Brier {f4(m.get('brier'))}{beside} against a constant rate {f4(m.get('brier_baseline'))}"
              + ("" if gap is None else f", largest bin gap {gap:.3f}"), file=sys.stderr)
    print_truth(doc)
    for note in doc.get("log", []):
        print(f"note: {note}", file=sys.stderr)
    for task, err in doc.get("model_errors", {}).items():
        print(f"note: task model {task}: {err}", file=sys.stderr)
    print(f"wrote {out}/scores.csv, summary.csv, summary.json, table.md, table.tex"
          + (", truth.csv" if doc.get("truth") else "") + (", figures/" if doc.get("figures") else ""),
          file=sys.stderr)


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="score results files (BOP CSV or 4x4 matrix folders)",
                              description="Score pose estimates by task success probability and ADC; write "
                                          "per-image scores, the summary, the paper's table and figures.")
    p.add_argument("--dataset", required=True, help="dataset folder (BOP layout with tasks/)")
    p.add_argument("--results", required=True, nargs="+", metavar="[NAME=]PATH",
                   help="BOP results CSV files or folders of 4x4 matrices (metres); NAME= names the method")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.add_argument("--obj-id", type=int, default=None, help="object of matrix files whose names give none")
    add_evaluation_args(p)
    p.set_defaults(func=run)


def _named(item):
    name, sep, path = item.partition("=")
    if sep and name and "/" not in name and path:
        return (name, path)
    return item


def run(args) -> int:
    from ..evaluation.benchmark import evaluate

    doc = evaluate(args.dataset, [_named(r) for r in args.results], args.out, obj_id=args.obj_id,
                   **evaluation_kwargs(args))
    print_outcome(doc, args.out)
    return 0
