"""``taskpose sample``: Algorithm 1 on a setup, into a crash-safe sample log."""
from __future__ import annotations

import sys

from ..setups.registry import DEFAULT_SETUP
from ._common import add_executor_args, executor_from_args


#: ActiveDesign's defaults, for the help (importing taskpose.sampling here would slow every command down)
_ACTIVE = {"warm_start": 300, "batch": 100, "explore": 0.25}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sample", help="sample grasp displacements and their outcomes (Algorithm 1)",
        description="Run the paper's sampling procedure (Sec. 3.2, Algorithm 1) until N valid samples "
                    "are logged. The log is appended and fsynced per attempt; --resume continues it.")
    p.add_argument("--task", required=True, help="built-in task name (task1..task4) or a task file")
    p.add_argument("-n", type=int, required=True, metavar="N", help="valid samples wanted")
    p.add_argument("-o", "--out", required=True, metavar="SAMPLES.csv", help="the sample log")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0): the same seed gives the same log")
    p.add_argument("--design", default="centred", choices=["centred", "uniform", "active"],
                   help="where displacements are drawn: centred (default; half uniform in the limits, half a "
                        "normal around the canonical grasp), uniform in the limits, or active (centred draws, "
                        "then batches where the task model refit on the samples so far is least certain)")
    a = p.add_argument_group("active design (--design active)")
    a.add_argument("--warm-start", type=int, default=None, metavar="W",
                   help=f"attempts from the centred design before the first model (default {_ACTIVE['warm_start']})")
    a.add_argument("--batch", type=int, default=None, metavar="B",
                   help=f"attempts per batch; the model is refit between batches (default {_ACTIVE['batch']})")
    a.add_argument("--explore", type=float, default=None, metavar="SHARE",
                   help=f"share of each batch drawn from the centred design (default {_ACTIVE['explore']:g})")
    p.add_argument("--resume", action="store_true", help="continue an existing log of the same task and seed")
    p.add_argument("--setup", default=DEFAULT_SETUP, metavar="KIND",
                   help=f"{DEFAULT_SETUP} (the UR5 cells, default), sim (the slides cells of the earlier data), scripted "
                        "(no physics), or module:factory for a real cell")
    add_executor_args(p)
    p.set_defaults(func=run)


def _active_design(args):
    """The ActiveDesign of the options, None for the other designs (InputError if options are given to them)."""
    given = {k: v for k, v in (("warm_start", args.warm_start), ("batch", args.batch), ("explore", args.explore))
             if v is not None}
    if args.design != "active":
        if given:
            from ..errors import InputError

            flag = "--" + next(iter(given)).replace("_", "-")
            raise InputError(f"{flag} applies to --design active only, not {args.design}", field="design")
        return None
    from ..sampling.active import ActiveDesign

    return ActiveDesign(**given)


def run(args) -> int:
    from ..sampling.runner import SamplingError, collect_samples

    active = _active_design(args)
    try:
        with executor_from_args(args) as executor:
            log = collect_samples(args.task, args.n, args.out, seed=args.seed, setup=args.setup, design=args.design,
                                  active=active, resume=args.resume, executor=executor)
    except SamplingError as exc:
        print(f"taskpose sample: error: {exc}", file=sys.stderr)
        return 1
    print(f"{args.out}: {log.n_valid} valid samples ({log.n_success} successes, "
          f"{log.next_index - log.n_valid} invalid attempts)")
    return 0
