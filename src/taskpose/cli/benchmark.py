"""``taskpose benchmark``: estimate with several methods, evaluate, report, in one go."""
from __future__ import annotations

import sys

from ..errors import InputError
from ._common import add_executor_args, executor_from_args
from .execute import add_execution_args, execution_kwargs
from .evaluate import add_evaluation_args, evaluation_kwargs, print_outcome


def register(subparsers) -> None:
    p = subparsers.add_parser("benchmark", help="estimate + evaluate + report",
                              description="Run each estimator over the dataset's targets (resumable BOP CSVs "
                                          "in OUT/results/), evaluate them and write OUT/report.html.")
    p.add_argument("--dataset", required=True, help="dataset folder")
    p.add_argument("--methods", required=True,
                   help="comma-separated estimator names, e.g. gc,hg,ppf; NAME-paper (hg-paper) is one of the "
                        "paper's six as the paper ran it (no verification, no refinement), scored beside "
                        "Table 2; 'paper' stands for all six both ways")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.add_argument("--refine", default=None, help="pose refinement passed to the estimators (e.g. icp)")
    p.add_argument("--crop-to-mask", action="store_true", help="estimate on the ground-truth visible mask only")
    p.add_argument("--scene-prep", default="table", choices=["table", "none"],
                   help="scene preparation before estimation: 'table' removes the support plane, far range "
                        "and thins to 1 mm (default); 'none' gives the methods the raw cloud")
    p.add_argument("--execute", type=int, default=None, metavar="K",
                   help="also run every estimate's grasp K times in its task's cell and evaluate against it "
                        "(the executed truth, OUT/execution/)")
    add_evaluation_args(p)
    add_execution_args(p, flag="--execute")
    add_executor_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..evaluation.benchmark import benchmark

    from ..evaluation.paper_table import PAPER_METHODS, PAPER_SUFFIX, paper_variant

    methods = []
    for m in (m.strip() for m in args.methods.split(",")):
        if m == "paper":  # the paper's six, as it ran them and as taskpose improves them
            methods += [n + v for n in PAPER_METHODS for v in (PAPER_SUFFIX, "")]
        elif m:
            methods.append(m)
    methods = list(dict.fromkeys(methods))
    if not methods:
        raise InputError("--methods: give at least one estimator name")
    for m in methods:
        try:
            paper_variant(m)
        except ValueError as exc:
            raise InputError(str(exc), field="--methods") from None
    kw = {}
    if args.scheduler:
        kw["executor"] = executor = executor_from_args(args)
    try:
        doc = benchmark(args.dataset, methods, args.out, workers=args.workers, refine=args.refine,
                        crop_to_mask=args.crop_to_mask, scene_prep=args.scene_prep, execute=args.execute,
                        execute_options=execution_kwargs(args), **kw, **evaluation_kwargs(args))
    finally:
        if "executor" in kw:
            executor.close()
    print_outcome(doc, args.out)
    print(f"wrote {args.out}/report.html", file=sys.stderr)
    return 0
