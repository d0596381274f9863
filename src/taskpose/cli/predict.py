"""``taskpose predict MODEL.npz POSES.csv``: success probability of grasp poses."""
from __future__ import annotations

import sys
import warnings

import numpy as np


def register(subparsers) -> None:
    p = subparsers.add_parser("predict", help="success probability of poses under a fitted model",
                              description="p = P(X=1|theta) per pose; poses as 6-vectors (tx,ty,tz m; rx,ry,rz "
                                          "rad) or 4x4 matrices (one per row of 16 values, or 4 rows each).")
    p.add_argument("model", help="model file (.npz) written by taskpose fit (any --estimator)")
    p.add_argument("poses", help="pose file")
    p.add_argument("-o", "--out", help="write a CSV tx,ty,tz,rx,ry,rz,p instead of printing p")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..files import atomic_write
    from ..samples import POSE_COLUMNS, read_poses
    from ..success import load_task_model

    model = load_task_model(args.model)
    theta = read_poses(args.poses)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p, why = model.predict_proba(theta, return_diagnostics=True)
    if args.out:
        with atomic_write(args.out, "w") as fh:
            fh.write(",".join(POSE_COLUMNS) + ",p\n")
            for row, value in zip(theta, p):
                fh.write(",".join(repr(float(v)) for v in row) + f",{float(value)!r}\n")
        print(f"wrote {len(p)} probabilities to {args.out}", file=sys.stderr)
    else:
        sys.stdout.write("".join(f"{v:.6f}\n" for v in p))
    underflow = why.get("underflow")  # a kernel model's: the boundary model has no weights
    print(f"{len(p)} poses: mean p {np.mean(p):.4f}; {why['outside']} outside the sampling limits (p = 0)"
          + ("" if underflow is None else f", {underflow} with all kernel weights underflowing (p = 0)"),
          file=sys.stderr)
    return 0
