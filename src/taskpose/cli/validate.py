"""``taskpose validate``: controlled per-axis experiments against a task model (paper Fig. 1)."""
from __future__ import annotations

import sys

from ._common import add_executor_args, executor_from_args


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "validate", help="controlled per-axis experiments against a task model (Fig. 1)",
        description="For each axis, attempts at grid points through the task's limits (other axes at 0); "
                    "the empirical success rate with its 95%% Clopper-Pearson interval beside the model's p.")
    p.add_argument("--task", required=True, help="built-in task name (task1..task4) or a task file")
    p.add_argument("--model", required=True, metavar="MODEL.npz", help="the fitted task model")
    p.add_argument("--trials", type=int, default=10, help="valid attempts per grid point (default 10, as the paper)")
    p.add_argument("--points", type=int, default=9, help="grid points per axis through the limits (default 9)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--setup", default="sim", metavar="KIND",
                   help="sim (MuJoCo, default), scripted (no physics), or module:factory for a real cell")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    add_executor_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import InputError
    from ..sampling.runner import SamplingError, _cached_setup
    from ..sampling.validate import validate, write_validation
    from ..success import SuccessModel
    from ..tasks import load_task

    task = load_task(args.task)
    try:
        model = SuccessModel.load(args.model)
    except (OSError, ValueError, KeyError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"cannot load the model: {exc}", path=args.model) from None
    try:
        with executor_from_args(args) as executor:
            result = validate(task, model, trials=args.trials, points=args.points, seed=args.seed,
                              setup=args.setup, executor=executor)
    except SamplingError as exc:
        print(f"taskpose validate: error: {exc}", file=sys.stderr)
        return 1
    setup = _cached_setup(task, args.setup, ())
    paths = write_validation(result, args.out, task, model, setup_name=setup.name, setup_version=setup.version,
                             seed=args.seed)
    for axis, s in result.summary.items():
        print(f"{axis:>4}: points {s['points']:3d}  MAE {s['mae']:.3f}  p inside 95% CI {s['inside_share']:.0%}")
    g = result.goal
    print(f"validation goal (MAE <= {g['goal_mae']:g} on every axis, p inside at >= {g['goal_inside']:.0%} of the "
          "points): " + ("met" if g["met"] else f"not met (largest axis MAE {g['max_mae']:.3f})"))
    print(f"wrote {paths['csv']}, {paths['png']}, {paths['pdf']}")
    return 0
