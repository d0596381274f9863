"""``validation.csv``: the controlled per-axis experiments of ``taskpose validate``, read and written here.

::

    # format: taskpose-validation 1
    # task: task1
    # task_sha256: <hash of the task>
    # sampling_sha256: <hash of what the attempts depend on>
    axis,value,trials,successes,rate,ci_low,ci_high,p_model,inside,invalid,ess
    tx,-0.005,10,3,0.3,0.0667...,0.6524...,0.31,True,0,812.4

One row per grid point (``validate.ValidationResult.rows``); floats are written with
``repr`` (they read back bit for bit). ``read_validation_csv`` also reads the
controlled experiments of other programs (``evaluation.figures.read_controlled``
says which columns): any CSV with ``#`` comment lines, a header and ``axis`` and
``value`` columns. A file without a ``format`` line (written before it had one, or
by another program) is version 1.
"""
from __future__ import annotations

import csv
from pathlib import Path

from ..errors import InputError
from ..files import atomic_write
from ..formats import check_format, format_header, read_header
from ..inputs import read_text

__all__ = ["VALIDATION_FORMAT", "ROW_FIELDS", "write_validation_csv", "read_validation_csv",
           "read_validation_meta"]

VALIDATION_FORMAT = "taskpose-validation 1"
ROW_FIELDS = ("axis", "value", "trials", "successes", "rate", "ci_low", "ci_high", "p_model", "inside", "invalid",
              "ess")


def write_validation_csv(path, rows, task) -> None:
    """Write ``validation.csv`` atomically.

    Parameters
    ----------
    path : output file
    rows : list of dict with the keys ``ROW_FIELDS`` (``ValidationResult.rows``)
    task : Task, named in the header with its hashes
    """
    meta = {"format": VALIDATION_FORMAT, "task": task.name, "task_sha256": task.sha256,
            "sampling_sha256": task.sampling_sha256}
    with atomic_write(path) as fh:
        fh.write(format_header(meta) + ",".join(ROW_FIELDS) + "\n")
        for r in rows:
            fh.write(",".join(repr(r[f]) if isinstance(r[f], float) else str(r[f]) for f in ROW_FIELDS) + "\n")


def _lines(path: Path) -> list[str]:
    if not path.is_file():
        raise InputError("controlled experiment file not found", path=path)
    return read_text(path, "controlled experiment file").splitlines()


def read_validation_meta(path) -> dict:
    """The ``# key: value`` lines of a controlled-experiment file (version checked), as a dict of strings."""
    path = Path(path)
    meta = read_header(_lines(path))[0]
    check_format(meta.get("format"), VALIDATION_FORMAT.split()[0], path=path, what="a validation file", row=1)
    return meta


def read_validation_csv(path) -> tuple[dict, list[str], list[tuple[int, dict]]]:
    """The header, the columns and the rows of a controlled-experiment CSV (``validation.csv`` or another's).

    Blank lines and ``#`` lines are skipped anywhere; the first other line is the header.

    Returns
    -------
    meta : dict of the leading ``# key: value`` lines; columns : list of str (stripped);
    rows : list of (line number in the file, {column: cell})

    Raises
    ------
    InputError : naming the file (and line): missing, not UTF-8, another format or version, a row
        with another number of cells than the header, no ``axis`` and ``value`` columns
    """
    path = Path(path)
    lines = _lines(path)
    meta = read_header(lines)[0]
    check_format(meta.get("format"), VALIDATION_FORMAT.split()[0], path=path, what="a validation file", row=1)
    body = [(k, line) for k, line in enumerate(lines, 1) if line.strip() and not line.lstrip().startswith("#")]
    cells = list(csv.reader([line for _, line in body]))
    columns = [c.strip() for c in cells[0]] if cells else []
    if not {"axis", "value"} <= set(columns):
        raise InputError(f"expected columns axis and value, got {sorted(set(columns))}", path=path)
    rows = []
    for (number, _), row in zip(body[1:], cells[1:]):
        if len(row) != len(columns):
            raise InputError(f"{len(row)} cells, the header has {len(columns)}", path=path, row=number)
        rows.append((number, dict(zip(columns, row))))
    return meta, columns, rows
