"""``taskpose execute``: run every estimate's grasp in its task's cell, the benchmark's own truth."""
from __future__ import annotations

import json
import sys

from ..setups.registry import DEFAULT_SETUP
from ._common import add_executor_args, executor_from_args


def add_execution_args(parser, *, flag: str = "--trials") -> None:
    """Options shared by ``execute`` and ``benchmark --execute``."""
    g = parser.add_argument_group("execution")
    if flag == "--trials":
        g.add_argument("--trials", type=int, default=10, metavar="K",
                       help="valid attempts per estimate (default 10, as the paper's controlled experiments)")
    g.add_argument("--outside", type=int, default=None, metavar="N",
                   help="execute at most N estimates beyond the sampling limits per task (a seeded random choice; "
                        "the others are assumed to fail and marked so); default: all")
    g.add_argument("--setup", default=DEFAULT_SETUP, metavar="KIND",
                   help=f"{DEFAULT_SETUP} (the UR5 cells, default), sim (the slides cells of the earlier data), scripted "
                        "(no physics), or module:factory for a real cell")
    g.add_argument("--setup-options", default=None, metavar="JSON",
                   help="keyword arguments of the setup factory, as a JSON object")
    g.add_argument("--execute-seed", type=int, default=0, metavar="S", help="seed of the attempts (default 0)")


def execution_kwargs(args) -> dict:
    from ..errors import InputError

    options = None
    if args.setup_options:
        try:
            options = json.loads(args.setup_options)
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON: {exc}", field="--setup-options") from None
        if not isinstance(options, dict):
            raise InputError("expected a JSON object of keyword arguments", field="--setup-options")
    return {"outside": args.outside, "setup": args.setup, "setup_options": options, "seed": args.execute_seed}


def register(subparsers) -> None:
    # a parser with its help prose: alike in shape to the other commands' (validate's), no logic
    p = subparsers.add_parser(
        "execute", help="run each estimate's grasp in the task's cell (the executed truth)",
        description="For every estimate of the results files, the grasp residual that `evaluate` scores is run "
                    "K times in its task's cell; writes every attempt (OUT/executions.csv, resumable), one row per "
                    "estimate with its success rate and 95%% interval (OUT/executed.csv, for `evaluate "
                    "--executed`) and OUT/execution.json.")
    p.add_argument("--dataset", required=True, help="dataset folder")
    p.add_argument("--results", required=True, nargs="+", metavar="[NAME=]PATH",
                   help="BOP results CSV files or folders of 4x4 matrices; NAME= names the method")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    add_execution_args(p)
    add_executor_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..evaluation.execute import execute
    from .evaluate import _named

    with executor_from_args(args) as executor:
        result = execute(args.dataset, [_named(r) for r in args.results], args.out, trials=args.trials,
                         executor=executor, **execution_kwargs(args))
    print_execution(result)
    return 0


def print_execution(result) -> None:
    """One line per task and method: estimates executed, the executed rate, and beyond-limit outcomes."""
    summary = json.loads(result.summary.read_text())
    for task, methods in sorted(summary["per_task"].items()):
        for method, d in methods.items():
            rows = [r for r in result.rows if r["task"] == task and r["method"] == method]
            rate = sum(r["rate"] for r in rows if r["rate"] == r["rate"]) / max(len(rows), 1)
            beyond = (f"; beyond the limits {d['outside_successes']}/{d['outside_executed']} attempts succeeded"
                      if d["outside_executed"] else "")
            print(f"{task} {method}: {d['rows']} estimates, {d['executed']} executed ({d['inside']} inside the "
                  f"limits), {d['assumed']} assumed, {d['missing']} missing; executed success rate {rate:.3f}"
                  + beyond, file=sys.stderr)
    speed = summary.get("attempts_per_second")
    print(f"{result.attempts_run} attempts run" + (f" at {speed:.2f} attempts/s" if speed else "")
          + f"; wrote {result.executed}, {result.log}", file=sys.stderr)
