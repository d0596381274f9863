"""The ``taskpose`` command. Thin: each subcommand module parses and calls the library.

Each module in ``COMMANDS`` defines ``register(subparsers)``, which adds its
parser and sets ``func(args) -> int``.

Errors of the user's making (bad input files, outputs that cannot be written
or are locked by another run, an unreachable scheduler, not enough memory for
what an input declares) end in one line ``taskpose CMD: error: ...`` and exit
status 2; ``--debug`` adds the traceback. Anything else is a bug and keeps
Python's traceback.
"""
from __future__ import annotations

import argparse
import csv
import importlib
import sys
import traceback

from .. import __version__
from ..errors import InputError, escape_control
from ..files import OutputLocked
from ..runtime import configure_process

COMMANDS: list[str] = ["sample", "validate", "evaluate", "report", "benchmark", "dataset", "fit", "predict", "demo", "estimate", "execute"]  # each name is a module of this package with register(subparsers)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="taskpose", description="Benchmark 6D pose estimation by robotic task success.")
    parser.add_argument("--version", action="version", version=f"taskpose {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error, not only its one-line message")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
    return parser


def user_error(exc: BaseException) -> str | None:
    """The one-line message of an error of the user's making, or None for a bug.

    OSError covers outputs that cannot be written (PermissionError,
    IsADirectoryError, NotADirectoryError, FileExistsError), missing inputs
    and an unreachable ``--scheduler`` (ConnectionError, TimeoutError).
    """
    if isinstance(exc, (InputError, OutputLocked)):
        return str(exc)
    if isinstance(exc, UnicodeDecodeError):  # a reader that did not name its file
        return f"not UTF-8 text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, csv.Error):
        return f"malformed CSV: {exc}"
    if isinstance(exc, MemoryError):
        return "out of memory: an input declares more data than this machine can hold"
    if isinstance(exc, OSError):
        name = exc.filename2 if exc.filename2 is not None else exc.filename  # a rename's target: the output
        if name is not None and exc.strerror:
            return f"{name}: {exc.strerror}"
        return str(exc) or type(exc).__name__
    return None


def main(args=None) -> int:
    configure_process()  # before the commands load numba and MuJoCo
    parser = build_parser()
    ns = parser.parse_args(args)
    if not getattr(ns, "func", None):
        parser.print_help()
        return 2
    try:
        return int(ns.func(ns) or 0)
    except KeyboardInterrupt:
        print(f"taskpose {ns.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - sorted into user errors and bugs below
        message = user_error(exc)
        if message is None:
            raise
        if ns.debug:
            traceback.print_exc()
        print(f"taskpose {ns.command}: error: {escape_control(message)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
