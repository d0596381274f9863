"""The evaluation folder's files that are read back: ``summary.json`` and ``defects.csv``.

``evaluate`` writes both (``benchmark``); ``report`` reads them. Each has a
version: ``summary.json``'s ``"format": "taskpose-evaluation"`` with its ``"version"``,
``defects.csv``'s ``# format: taskpose-defects 1`` line (a folder written before it had one
is version 1). The other tables (``scores.csv``, ``summary.csv``, ``truth.csv``, ``table.*``)
are for people and other programs; taskpose does not read them back.
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from ..errors import InputError
from ..files import atomic_write
from ..formats import check_format, format_header, format_name, read_header
from ..inputs import decode_text, parse_json, read_text

__all__ = ["SUMMARY_FORMAT", "SUMMARY_VERSION", "DEFECTS_FORMAT", "DEFECT_COLUMNS", "write_summary",
           "read_summary", "write_defects", "read_defects"]

SUMMARY_FORMAT = "taskpose-evaluation"
SUMMARY_VERSION = 1
DEFECTS_FORMAT = format_name("taskpose-defects", 1)
DEFECT_COLUMNS = ("method", "file", "row", "kind", "message")


def write_summary(path, doc: dict) -> Path:
    """Write ``doc`` (with its ``format`` and ``version``) atomically as ``summary.json``."""
    if doc.get("format") != SUMMARY_FORMAT or doc.get("version") != SUMMARY_VERSION:
        raise ValueError(f"a summary document holds format {SUMMARY_FORMAT!r} and version {SUMMARY_VERSION}")
    path = Path(path)
    with atomic_write(path) as fh:
        json.dump(doc, fh, indent=1)
    return path


def read_summary(folder) -> dict:
    """``summary.json`` of an evaluation folder, its format and version checked.

    Raises
    ------
    InputError : no summary in the folder, not JSON, another format, a version this taskpose does not read
    """
    folder = Path(folder)
    path = folder / "summary.json"
    if not path.is_file():
        raise InputError("no summary.json: run `taskpose evaluate` into this folder first", path=folder)
    doc = parse_json(read_text(path, "summary"), path)
    if not isinstance(doc, dict):
        raise InputError("not a taskpose evaluation summary", path=path)
    fmt = doc.get("format")
    if isinstance(fmt, str) and len(fmt.split()) == 1 and "version" in doc:  # the summary keeps its version apart
        fmt = f"{fmt} {doc['version']}"
    check_format(fmt, SUMMARY_FORMAT, path=path, what="a taskpose evaluation summary", required=True, json=True,
                 versions=(SUMMARY_VERSION,))
    return doc


def write_defects(path, rows) -> Path:
    """``defects.csv``: one row per rejected results row (dicts with ``DEFECT_COLUMNS``), atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(DEFECT_COLUMNS)
    for r in rows:
        w.writerow([r.get(c, "") for c in DEFECT_COLUMNS])
    path = Path(path)
    with atomic_write(path, newline="") as fh:
        fh.write(format_header({"format": DEFECTS_FORMAT}) + buf.getvalue())
    return path


def read_defects(path) -> list[dict]:
    """The rows of a ``defects.csv`` (strings, keyed by ``DEFECT_COLUMNS``); [] when there is none.

    Raises
    ------
    InputError : another format or version, a header that is not ``DEFECT_COLUMNS``
    """
    path = Path(path)
    if not path.is_file():
        return []
    lines = decode_text(path.read_bytes(), path).splitlines()
    meta, n = read_header(lines)
    check_format(meta.get("format"), DEFECTS_FORMAT.split()[0], path=path, what="a defects file")
    reader = csv.reader(lines[n:])
    header = next(reader, None)
    if header is None or tuple(h.strip() for h in header) != DEFECT_COLUMNS:
        raise InputError(f"expected the columns {','.join(DEFECT_COLUMNS)}", path=path, row=n + 1)
    return [dict(zip(DEFECT_COLUMNS, cells)) for cells in reader if cells]
