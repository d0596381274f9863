"""``taskpose report``: one self-contained HTML page from an evaluation folder."""
from __future__ import annotations

import sys


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="HTML report of an evaluation folder",
                              description="Write one self-contained HTML page (figures embedded) from the "
                                          "output folder of `taskpose evaluate` or `taskpose benchmark`.")
    p.add_argument("folder", help="evaluation output folder (holds summary.json)")
    p.add_argument("-o", "--out", required=True, help="HTML file to write")
    p.add_argument("--title", default=None, help="page title")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..evaluation.report import write_report

    path = write_report(args.folder, args.out, title=args.title)
    print(f"wrote {path}", file=sys.stderr)
    return 0
