"""``taskpose estimate``: one pose estimator over a dataset's targets -> BOP results CSV."""
from __future__ import annotations

import json
import sys

from ._common import add_executor_args, executor_from_args
from ..errors import InputError


def _params(text: str | None) -> dict:
    if not text:
        return {}
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not JSON: {exc}", field="--params") from None
    if not isinstance(doc, dict):
        raise InputError("expected a JSON object of constructor parameters", field="--params")
    return doc


def register(subparsers) -> None:
    p = subparsers.add_parser("estimate", help="run one pose estimator, write a BOP results CSV",
                              description="Estimate the pose of every target of a dataset with one method and "
                                          "write the BOP results CSV (resumable: finished images are skipped; "
                                          "images without a pose go to OUT.failures.csv with the reason).")
    p.add_argument("--dataset", required=True, help="dataset folder (BOP layout)")
    p.add_argument("--method", required=True,
                   help="ransac, nnsr, hg, st, gc, si, ppf, fpfh, a plugin name, or module:Class")
    p.add_argument("-o", "--out", required=True, help="results CSV")
    p.add_argument("--targets", default=None, help="BOP targets JSON (default: the dataset's targets)")
    p.add_argument("--refine", default=None, choices=["icp"], help="refine every pose by ICP")
    p.add_argument("--crop-to-mask", action="store_true",
                   help="estimate on the ground-truth visible mask only (factors detection out)")
    p.add_argument("--scene-prep", default="table", choices=["table", "none"],
                   help="scene preparation before estimation: 'table' removes the support plane, far range "
                        "and thins to 1 mm (default); 'none' gives the methods the raw cloud")
    p.add_argument("--feature-cache", default=None, metavar="DIR",
                   help="keep scene features per image in DIR, shared by the correspondence methods and reruns")
    p.add_argument("--params", default=None, metavar="JSON", help='estimator parameters, e.g. \'{"gc_threshold": 8}\'')
    add_executor_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..estimators.run import run_estimation

    with executor_from_args(args) as executor:
        s = run_estimation(args.dataset, args.method, args.out, targets=args.targets, refine=args.refine,
                           crop_to_mask=args.crop_to_mask, params=_params(args.params),
                           feature_cache=args.feature_cache, scene_prep=args.scene_prep, executor=executor)
    print(f"{args.method}: {s.estimated} poses, {s.failed} failed, {s.skipped} already done -> {s.out}"
          + (f" (failures: {s.failures})" if s.failed else ""), file=sys.stderr)
    return 0
