"""Arguments shared by the long-running commands."""
from __future__ import annotations

import argparse

from ..parallel import make_executor


def add_executor_args(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` (local processes) and ``--scheduler ADDRESS`` (Dask)."""
    group = parser.add_argument_group("parallelism")
    group.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default: every core; 1 = in process)")
    group.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on Dask: tcp://HOST:8786 for a running cluster, or local:N "
                            "to start a LocalCluster of N workers")


def executor_from_args(args: argparse.Namespace):
    return make_executor(workers=getattr(args, "workers", None), scheduler=getattr(args, "scheduler", None))
