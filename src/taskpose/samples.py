"""Sample files: grasp displacements θ_i and task outcomes y_i (DESIGN.md, Files).

Two formats are read:

* the CSV of DESIGN.md: ``# key: value`` metadata lines at the top, a header
  ``tx,ty,tz,rx,ry,rz,y`` (m, rad, y in {0, 1}) and any extra columns
  (attempt, seed, status, reason, ...). In a sampling log the column
  ``status`` is ``valid`` or ``invalid``; only valid rows are samples.
* the plain whitespace format: 6 pose values and a label per row, no header
  (``#`` comment lines allowed).

Pose files for ``taskpose predict`` (:func:`read_poses`) hold 6-vectors or
4 x 4 matrices (16 values on a row, or 4 rows of 4).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import atomic_write
from .formats import check_format, format_header, header_entry
from .inputs import csv_cells, read_text

__all__ = ["POSE_COLUMNS", "Samples", "read_samples", "write_samples", "format_samples", "read_poses"]

POSE_COLUMNS = ("tx", "ty", "tz", "rx", "ry", "rz")
LABEL_COLUMN = "y"
#: The ``format`` a sample file may name: the sample log's (``sampling.log``), whose valid rows are
#: the samples; a file naming none (a plain CSV, the whitespace format) is version 1.
SAMPLE_FORMAT = "taskpose-sample-log"


@dataclass(frozen=True)
class Samples:
    """Grasp samples.

    Attributes
    ----------
    theta : (N, 6) float64, displacements from the canonical grasp (m, rad)
    y : (N,) int8 in {0, 1}, task outcome (1 = success)
    meta : dict str -> str, the file's ``#`` metadata (task, setup, version, ...)
    extra : dict str -> (N,) ndarray, other columns by name (float when numeric, else str)
    """

    theta: np.ndarray
    y: np.ndarray
    meta: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.theta.shape[0])


def _parse_float(text, path, row, name):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError(f"not a number: {text!r}", path=path, row=row, field=name) from None
    if not math.isfinite(value):
        raise InputError(f"not finite: {text!r}", path=path, row=row, field=name)
    return value


def _parse_label(text, path, row):
    value = _parse_float(text, path, row, LABEL_COLUMN)
    if value not in (0.0, 1.0):
        raise InputError(f"label must be 0 or 1, got {text!r}", path=path, row=row, field=LABEL_COLUMN)
    return int(value)


def _split_meta(lines):
    """Leading ``# key: value`` lines -> dict, and the index of the first data line."""
    meta: dict[str, str] = {}
    start = 0
    for start, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if not s.startswith("#"):
            break
        entry = header_entry(s)
        if entry:
            meta[entry[0]] = entry[1]
    else:
        start = len(lines)
    return meta, start


def read_samples(path) -> Samples:
    """Read a sample file (the CSV of DESIGN.md or the plain whitespace format).

    Rows are numbered as lines of the file (1 = first line) in error messages.

    Raises
    ------
    InputError
        a missing column, a value that is not a finite number, a label not
        in {0, 1}, a row of the wrong length; each naming file, row and field.
    """
    path = Path(path)
    lines = read_text(path, "sample file").splitlines()
    meta, start = _split_meta(lines)
    check_format(meta.get("format"), SAMPLE_FORMAT, path=path, what="a sample file")
    first = next((ln for ln in lines[start:] if ln.strip() and not ln.strip().startswith("#")), None)
    if first is None:
        raise InputError("no samples in file", path=path)
    if _has_header(first):
        return _read_csv(path, lines, start, meta)
    return _read_plain(path, lines, start, meta)


def _has_header(line):
    """A line with any cell that is not a number is a header."""
    cells = line.replace(",", " ").split()
    try:
        [float(c) for c in cells]
        return False
    except ValueError:
        return True


def _read_csv(path, lines, start, meta):
    body = [(i + 1, ln) for i, ln in enumerate(lines) if i >= start and ln.strip() and not ln.strip().startswith("#")]
    header_row, header_line = body[0]
    header = [c.strip() for c in csv_cells(header_line, path, header_row)]
    for name in POSE_COLUMNS + (LABEL_COLUMN,):
        if name not in header:
            raise InputError(f"missing column (header is {','.join(header)})", path=path, row=header_row, field=name)
    index = {name: k for k, name in enumerate(header)}
    has_status = "status" in index
    theta, labels, extras = [], [], {name: [] for name in header if name not in POSE_COLUMNS + (LABEL_COLUMN,)}
    for row, line in body[1:]:
        cells = csv_cells(line, path, row)
        if len(cells) != len(header):
            raise InputError(f"expected {len(header)} columns, got {len(cells)}", path=path, row=row)
        if has_status and cells[index["status"]].strip() != "valid":
            continue
        theta.append([_parse_float(cells[index[n]], path, row, n) for n in POSE_COLUMNS])
        labels.append(_parse_label(cells[index[LABEL_COLUMN]], path, row))
        for name in extras:
            extras[name].append(cells[index[name]].strip())
    if not theta:
        raise InputError("no valid samples in file", path=path)
    return Samples(np.array(theta, dtype=np.float64), np.array(labels, dtype=np.int8), meta,
                   {name: _column(values) for name, values in extras.items()})


def _column(values):
    try:
        return np.array([float(v) for v in values])
    except ValueError:
        return np.array(values, dtype=str)


def _read_plain(path, lines, start, meta):
    theta, labels = [], []
    for i in range(start, len(lines)):
        s = lines[i].strip()
        if not s or s.startswith("#"):
            continue
        cells = s.replace(",", " ").split()
        row = i + 1
        if len(cells) != 7:
            raise InputError(f"expected 7 values (tx ty tz rx ry rz y), got {len(cells)}", path=path, row=row)
        theta.append([_parse_float(c, path, row, n) for c, n in zip(cells[:6], POSE_COLUMNS)])
        labels.append(_parse_label(cells[6], path, row))
    return Samples(np.array(theta, dtype=np.float64), np.array(labels, dtype=np.int8), meta, {})


def format_samples(samples: Samples) -> str:
    """The CSV text of ``samples`` (floats written to round-trip exactly)."""
    out = io.StringIO()
    out.write(format_header(samples.meta))
    names = list(samples.extra)
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(list(POSE_COLUMNS) + [LABEL_COLUMN] + names)
    theta = np.asarray(samples.theta, dtype=np.float64)
    for i in range(theta.shape[0]):
        extra = [_cell(samples.extra[name][i]) for name in names]
        writer.writerow([repr(float(v)) for v in theta[i]] + [int(samples.y[i])] + extra)
    return out.getvalue()


def _cell(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def write_samples(path, samples: Samples) -> None:
    """Write ``samples`` as the CSV of DESIGN.md, atomically."""
    theta = np.asarray(samples.theta)
    if theta.ndim != 2 or theta.shape[1] != 6 or len(samples.y) != theta.shape[0]:
        raise InputError(f"samples: theta {theta.shape} and y {np.shape(samples.y)} do not match (N, 6), (N,)")
    for name, col in samples.extra.items():
        if len(col) != theta.shape[0]:
            raise InputError(f"extra column has {len(col)} values for {theta.shape[0]} samples", field=name)
    text = format_samples(samples)
    with atomic_write(path, "w", newline="") as fh:
        fh.write(text)


def read_poses(path) -> np.ndarray:
    """Poses to evaluate: (M, 6) θ (m, rad).

    Rows of 6 values are 6-vectors; rows of 16 values, or blocks of 4 rows of
    4, are 4 x 4 homogeneous matrices (row-major), converted with Φ⁻¹. A CSV
    header naming ``tx,...,rz`` is allowed (other columns ignored).
    """
    from .se3 import is_rigid, phi_inv

    path = Path(path)
    lines = read_text(path, "pose file").splitlines()
    rows = []
    header = None
    for i, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells = [c for c in s.replace(",", " ").split()]
        if header is None and not rows and _has_header(s):
            header = [c.strip() for c in csv_cells(s, path, i + 1)]
            missing = [n for n in POSE_COLUMNS if n not in header]
            if missing:
                raise InputError(f"missing column (header is {s})", path=path, row=i + 1, field=missing[0])
            continue
        if header is not None:
            cells = [c.strip() for c in csv_cells(s, path, i + 1)]
            if len(cells) != len(header):
                raise InputError(f"expected {len(header)} columns, got {len(cells)}", path=path, row=i + 1)
            cells = [cells[header.index(n)] for n in POSE_COLUMNS]
        names = POSE_COLUMNS if len(cells) == 6 else [f"m{k}" for k in range(len(cells))]
        rows.append((i + 1, [_parse_float(c, path, i + 1, n) for c, n in zip(cells, names)]))
    if not rows:
        raise InputError("no poses in file", path=path)
    widths = {len(v) for _, v in rows}
    if widths == {6}:
        return np.array([v for _, v in rows])
    if widths == {16}:
        T = np.array([v for _, v in rows]).reshape(-1, 4, 4)
        first_row = [r for r, _ in rows]
    elif widths == {4}:
        if len(rows) % 4:
            raise InputError(f"4x4 matrices need a multiple of 4 rows, got {len(rows)}", path=path)
        T = np.array([v for _, v in rows]).reshape(-1, 4, 4)
        first_row = [r for r, _ in rows][::4]
    else:
        # the first row of another width than the first row's (or of no valid width at all)
        bad = next(r for r, v in rows if len(v) not in (6, 16, 4) or len(v) != len(rows[0][1]))
        raise InputError("each row needs 6 values (a pose 6-vector), 16 (a 4x4 matrix) or 4 (a matrix row); "
                         f"widths found: {sorted(widths)}", path=path, row=bad)
    ok = is_rigid(T)
    if not np.all(ok):
        k = int(np.argmin(ok))
        raise InputError("not a rigid 4x4 transform", path=path, row=first_row[k])
    return phi_inv(T)
