"""Pose-estimation results files: the BOP CSV (read and written) and 4x4 text matrices per image (read).

Every row is checked on its own; a bad row becomes a ``RowDefect`` (counted
and reported with its reason) and never stops the reading of the others.

BOP CSV (https://bop.felk.cvut.cz/challenges, "Format of results")::

    scene_id,im_id,obj_id,score,R,t,time
    1,3,2,0.87,r11 r12 r13 r21 ... r33,tx ty tz,0.31

R row-major, t in MILLIMETRES, time in seconds (or -1). Inside taskpose the
estimate is a (4, 4) ``T_sensor_model`` in metres.

taskpose's estimation runs (``estimators.run``) write the same CSV with ``#``
lines first (BOP readers skip them), and a failures sidecar
``<stem>.failures.csv`` of the images that got no pose::

    # format: taskpose-results 1
    # method: gc
    # params: {"gc_threshold": 8}
    # dataset: <dataset fingerprint>
    scene_id,im_id,obj_id,score,R,t,time          (failures: scene_id,im_id,obj_id,reason,time)

``format_result_row``/``format_failure_row`` and ``open_append`` write them;
``read_bop_csv``, ``read_run_file`` (the ``#`` lines and the keys done, for a resumed
run) and ``read_failures`` read them. A file whose ``format`` is another version is
refused; a file without one (any BOP CSV) is version 1.

Matrix folders (the paper authors' format): one text file per image holding
one or more 4x4 matrices (4 rows of 4 numbers each, METRES), best first;
the file's relative path gives ``scene_id`` and ``im_id`` (and ``obj_id``) as
its digit groups, e.g. ``000001/000005.txt``, ``1_5.txt`` or ``1_5_2.txt``;
or, as in the authors' released layout (one scene per part, scene id = object
id), a part's folder and the image number: ``motor_cap_1/0005_pose.txt``.
"""
from __future__ import annotations

import json
import re as _re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import append_durably
from .formats import check_format, format_header, format_name, read_header
from .inputs import csv_cells, decode_text, read_text

__all__ = ["Estimate", "RowDefect", "Results", "read_results", "read_bop_csv", "read_matrix_folder",
           "method_name", "DEFECT_KINDS", "BOP_COLUMNS", "RESULTS_FORMAT", "RESULTS_HEADER", "FAILURES_HEADER",
           "failures_path", "format_result_row", "format_failure_row", "canonical_params", "open_append",
           "read_run_file", "read_meta", "read_done", "read_failures"]

BOP_COLUMNS = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")
RESULTS_HEADER = list(BOP_COLUMNS)
FAILURES_HEADER = ["scene_id", "im_id", "obj_id", "reason", "time"]
_FORMAT_NAME = "taskpose-results"
RESULTS_FORMAT = format_name(_FORMAT_NAME, 1)
DEFECT_KINDS = ("columns", "id", "number", "nan", "rotation", "t_units", "parse")

ROTATION_ATOL = 1e-3  # results are often written with 6 significant digits
MIN_T_NORM_MM = 20.0  # no depth sensor sees an object within 2 cm: such a t is metres written as mm
MAX_T_NORM_M = 20.0  # nor beyond 20 m: such a t in a metre format is millimetres


@dataclass(frozen=True)
class Estimate:
    """One pose estimate of one object in one image.

    Attributes
    ----------
    scene_id, im_id, obj_id : int
    score : float, higher is more confident
    T_sensor_model : (4, 4) float, metres
    time_s : float, seconds (-1 when unknown)
    row : int, the line number in its file (1-based), for reports
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    T_sensor_model: np.ndarray
    time_s: float = -1.0
    row: int = 0

    @property
    def key(self):
        return (self.scene_id, self.im_id, self.obj_id)


@dataclass(frozen=True)
class RowDefect:
    """A row that could not be used, with why. ``kind`` is one of ``DEFECT_KINDS``."""

    row: int
    kind: str
    message: str
    text: str = ""


@dataclass(frozen=True)
class Results:
    """The estimates of one method and the rows that were rejected."""

    path: str
    method: str
    estimates: list = field(default_factory=list)
    defects: list = field(default_factory=list)

    def defect_counts(self) -> dict:
        counts = Counter(d.kind for d in self.defects)
        return {kind: counts.get(kind, 0) for kind in DEFECT_KINDS}


def method_name(path) -> str:
    """The method a results file names: BOP's ``METHOD_DATASET-SPLIT.csv`` gives METHOD, else the stem."""
    stem = Path(path).name
    for suffix in (".csv", ".txt"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    m = _re.fullmatch(r"([^_]+)_[A-Za-z0-9]+-[A-Za-z0-9]+", stem)
    return m.group(1) if m else stem


def _rotation_checked(R):
    """(3, 3) rotation from 9 values, or a reason why it is not one.

    Deviations below ``ROTATION_ATOL`` (rounding in the file) are projected
    to the nearest rotation (SVD), so later metrics see an exact rotation.
    """
    U, s, Vt = np.linalg.svd(R)
    dev = np.abs(R @ R.T - np.eye(3)).max()
    det = np.linalg.det(R)
    if dev > ROTATION_ATOL or det <= 0:
        return None, f"R is not a rotation (max |R Rᵀ − I| = {dev:.3g}, det = {det:.3g})"
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, None


def _numbers(text, n, what):
    parts = text.split()
    if len(parts) != n:
        raise ValueError(f"{what}: expected {n} space-separated numbers, got {len(parts)}")
    return np.array([float(v) for v in parts])


def read_bop_csv(path, method=None, min_t_norm_mm=MIN_T_NORM_MM) -> Results:
    """Read a BOP results CSV, checking every row.

    Parameters
    ----------
    path : path of the CSV
    method : name of the method, default from the file name (``method_name``)
    min_t_norm_mm : float
        Translations shorter than this (mm) are rejected as ``t_units``:
        most likely metres written where BOP wants millimetres.

    Returns
    -------
    Results, whose ``defects`` list every rejected row with its kind:
    ``columns`` (wrong column count), ``id`` (scene/image/object id not a
    non-negative integer), ``number`` (unparsable number), ``nan`` (NaN or
    infinite value), ``rotation`` (R not a rotation), ``t_units`` (t likely in
    metres).

    A row whose CSV does not parse (a cell over ``inputs.MAX_FIELD_CHARS``, malformed quoting)
    is a ``parse`` defect.

    Raises
    ------
    InputError if the file is missing, not UTF-8, empty or has no BOP header (naming the file
    and the line), or its ``# format`` is not ``taskpose-results`` of a version this taskpose reads.
    """
    path = Path(path)
    method = method or method_name(path)
    estimates, defects = [], []
    header = None
    lines = read_text(path, "results file").splitlines()
    check_format(read_header(lines)[0].get("format"), _FORMAT_NAME, path=path, what="a results file")
    for lineno, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            cells = csv_cells(line, path, lineno)
        except InputError as exc:
            if header is None:
                raise
            defects.append(RowDefect(lineno, "parse", exc.reason, line[:200]))
            continue
        if not cells or not "".join(cells).strip() or cells[0].lstrip().startswith("#"):
            continue
        if header is None:
            names = [c.strip() for c in cells]
            if names[:6] != list(BOP_COLUMNS[:6]):
                shown = ",".join(names)
                raise InputError(f"expected the BOP header {','.join(BOP_COLUMNS)}, got "
                                 f"{shown if len(shown) <= 120 else shown[:117] + '...'}", path=path, row=lineno)
            header = names
            continue
        text = ",".join(cells)
        if [c.strip() for c in cells] == header:
            continue  # a header repeated by concatenated files
        est, defect = _parse_bop_row(cells, len(header), lineno, text, min_t_norm_mm)
        if defect is not None:
            defects.append(defect)
        else:
            estimates.append(est)
    if header is None:
        raise InputError("empty results file (no BOP header)", path=path)
    return Results(str(path), method, estimates, defects)


def _parse_bop_row(cells, n_columns, lineno, text, min_t_norm_mm):
    def bad(kind, message):
        return None, RowDefect(lineno, kind, message, text[:200])

    if len(cells) not in (n_columns, 6):
        return bad("columns", f"expected {n_columns} columns, got {len(cells)}")
    ids = []
    for name, cell in zip(BOP_COLUMNS[:3], cells[:3]):
        try:
            value = int(cell.strip())
        except ValueError:
            return bad("id", f"field '{name}': not an integer: {cell.strip()!r}")
        if value < 0:
            return bad("id", f"field '{name}': negative id {value}")
        ids.append(value)
    try:
        score = float(cells[3])
        R = _numbers(cells[4], 9, "R").reshape(3, 3)
        t_mm = _numbers(cells[5], 3, "t")
        time_s = float(cells[6]) if len(cells) > 6 and cells[6].strip() else -1.0
    except ValueError as exc:
        return bad("number", str(exc))
    values = np.concatenate([[score, time_s], R.ravel(), t_mm])
    if not np.isfinite(values).all():
        names = ["score", "time"] + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)] + ["tx", "ty", "tz"]
        where = [n for n, v in zip(names, values) if not np.isfinite(v)]
        return bad("nan", f"non-finite value in {', '.join(where)}")
    R, why = _rotation_checked(R)
    if R is None:
        return bad("rotation", why)
    norm = float(np.linalg.norm(t_mm))
    if norm < min_t_norm_mm:
        return bad("t_units", f"|t| = {norm:.4g} mm is closer than any sensor sees; "
                              "t is likely in metres (BOP results store mm)")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t_mm / 1000.0
    return Estimate(ids[0], ids[1], ids[2], score, T, time_s, lineno), None


def _canonical(name: str) -> str:
    return _re.sub(r"[^a-z0-9]", "", name.lower())


def _ids_of(rel: str) -> list[int]:
    """[scene_id, im_id(, obj_id)] from a matrix file's relative path (see the module docstring)."""
    parts = rel.split("/")
    if len(parts) >= 2:
        from .parts import OBJ_IDS

        known = {_canonical(k): v for k, v in OBJ_IDS.items()}
        oid = known.get(_canonical(parts[-2]))
        first = _re.findall(r"\d+", parts[-1])
        if oid is not None and first:
            return [oid, int(first[0]), oid]
    return [int(d) for d in _re.findall(r"\d+", rel)]


def read_matrix_folder(path, method=None, obj_id=None) -> Results:
    """Read 4x4 text matrices (metres), one file per image (the paper authors' format).

    Parameters
    ----------
    path : a folder of ``.txt`` files (searched recursively)
    method : name of the method, default the folder's name
    obj_id : int, the object of every file whose path holds no third digit group

    Each file holds k >= 1 matrices (4 k rows of 4 numbers; blank and ``#``
    lines ignored), best first: the i-th gets the score 1 / i. A file
    whose matrices do not parse, or with a non-rotation or NaN matrix,
    becomes a defect; the other matrices of the file are still read. A file that
    is not UTF-8 text is refused (``InputError`` naming it and the byte).
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError("results folder not found", path=root)
    method = method or root.name
    estimates, defects = [], []
    files = sorted(p for p in root.rglob("*.txt") if p.is_file())
    if not files:
        raise InputError("no .txt matrix files in the folder", path=root)
    for index, file in enumerate(files, 1):
        rel = file.relative_to(root).with_suffix("").as_posix()
        digits = _ids_of(rel)
        if len(digits) not in (2, 3) or (len(digits) == 2 and obj_id is None):
            defects.append(RowDefect(index, "id", f"{rel}: the path must give scene_id and im_id "
                                     f"(and obj_id unless one is given for all files)", rel))
            continue
        scene_id, im_id = digits[0], digits[1]
        oid = digits[2] if len(digits) == 3 else int(obj_id)
        text = read_text(file, "matrix file")
        try:
            rows = [line.split() for line in text.splitlines()
                    if line.strip() and not line.lstrip().startswith("#")]
            if not rows or any(len(r) != 4 for r in rows) or len(rows) % 4:
                raise ValueError(f"expected 4 k rows of 4 numbers, got {len(rows)} rows of "
                                 f"{sorted({len(r) for r in rows})} values")
            mats = np.array([[float(v) for v in r] for r in rows]).reshape(-1, 4, 4)
        except ValueError as exc:
            defects.append(RowDefect(index, "columns" if "expected" in str(exc) else "number",
                                     f"{rel}: {exc}", rel))
            continue
        for k, T in enumerate(mats):
            if not np.isfinite(T).all():
                defects.append(RowDefect(index, "nan", f"{rel}: matrix {k + 1} has non-finite values", rel))
                continue
            R, why = _rotation_checked(T[:3, :3])
            if R is None or np.abs(T[3] - [0, 0, 0, 1]).max() > ROTATION_ATOL:
                defects.append(RowDefect(index, "rotation", f"{rel}: matrix {k + 1}: {why or 'last row not 0 0 0 1'}",
                                         rel))
                continue
            norm = float(np.linalg.norm(T[:3, 3]))
            if norm > MAX_T_NORM_M:
                defects.append(RowDefect(index, "t_units", f"{rel}: matrix {k + 1}: |t| = {norm:.4g} m; "
                                         "likely millimetres, this format is metres", rel))
                continue
            Tc = np.eye(4)
            Tc[:3, :3], Tc[:3, 3] = R, T[:3, 3]
            estimates.append(Estimate(scene_id, im_id, oid, 1.0 / (k + 1), Tc, -1.0, index))
    return Results(str(root), method, estimates, defects)


def read_results(path, method=None, obj_id=None) -> Results:
    """Read results from a BOP CSV file or a folder of 4x4 matrices (see the module docstring)."""
    p = Path(path)
    if p.is_dir():
        return read_matrix_folder(p, method=method, obj_id=obj_id)
    return read_bop_csv(p, method=method)


# ---------------------------------------------------------------------------------------------
# the files of an estimation run: written row by row, read back to resume

def failures_path(out_csv) -> Path:
    """The failures sidecar of a results CSV: ``results.csv`` -> ``results.failures.csv``."""
    out = Path(out_csv)
    return out.with_name(out.stem + ".failures.csv")


def format_result_row(scene_id: int, im_id: int, obj_id: int, score: float, T_sensor_model, time_s: float) -> str:
    """One BOP results line: R row-major (9 values), t in millimetres (3 values), time in seconds."""
    T = np.asarray(T_sensor_model, dtype=np.float64)
    R = " ".join(f"{v:.9g}" for v in T[:3, :3].ravel())
    t = " ".join(f"{v * 1000.0:.6f}" for v in T[:3, 3])
    return f"{int(scene_id)},{int(im_id)},{int(obj_id)},{float(score):.6g},{R},{t},{float(time_s):.4f}\n"


def format_failure_row(scene_id: int, im_id: int, obj_id: int, reason: str, time_s: float) -> str:
    """One failures line; the reason on one line, its commas as ';', at most 500 characters."""
    reason = " ".join(str(reason).replace(",", ";").split())[:500]
    return f"{scene_id},{im_id},{obj_id},{reason},{time_s:.4f}\n"


def canonical_params(params: dict) -> str:
    """Parameters as one line of canonical JSON (sorted keys, ASCII).

    Every structural comma is followed by a space and a comma closing a
    string is written ``\\u002c``, so no CSV cell of the line starts with a
    quote and a CSV reader never runs on into the next line.
    """
    text = json.dumps(params, sort_keys=True, ensure_ascii=True, separators=(", ", ": "), default=repr)
    return text.replace(',"', '\\u002c"')


def open_append(path, header: list[str], meta: dict):
    """The results (or failures) file at ``path`` opened for appending rows, its ``#`` lines (``meta``,
    ``format`` first) and ``header`` written when it is new; a half line a crashed run left is closed,
    so it is skipped on read."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.is_file() or path.stat().st_size == 0
    fh = open(path, "a+", newline="", encoding="utf-8")
    if not new:
        fh.seek(0, 2)
        fh.seek(fh.tell() - 1)
        if fh.read(1) != "\n":
            append_durably(fh, "\n")
    else:
        append_durably(fh, format_header(meta) + ",".join(header) + "\n")
    return fh


def _complete(row: list[str], header: list[str]) -> bool:
    if len(row) != len(header):
        return False
    try:
        int(row[0]), int(row[1]), int(row[2])
        float(row[-1])
        if header == RESULTS_HEADER:
            float(row[3])
            return len([float(v) for v in row[4].split()]) == 9 and len([float(v) for v in row[5].split()]) == 3
    except ValueError:
        return False
    return True


def _run_rows(path: Path, header: list[str]):
    """The ``#`` metadata and the cells of the complete rows of a run's file (checked header and version)."""
    meta: dict[str, str] = {}
    rows = []
    if not path.is_file() or path.stat().st_size == 0:
        return meta, rows
    lines = decode_text(path.read_bytes(), path).splitlines()
    meta, n_meta = read_header(lines)
    check_format(meta.get("format"), _FORMAT_NAME, path=path, what="a taskpose results file")
    seen_header = False
    for row, line in enumerate(lines[n_meta:], n_meta + 1):
        if not seen_header and line.startswith("#"):
            continue
        cells = csv_cells(line, path, row)
        if not seen_header:
            if [c.strip() for c in cells] != header:
                raise InputError(f"expected the header {','.join(header)}, got {line[:200]}", path=path, row=row)
            seen_header = True
        elif _complete(cells, header):
            rows.append(cells)
        # else: a half-written last line of a crashed run; ignored, so the target is redone
    return meta, rows


def read_run_file(path, header: list[str]) -> tuple[dict, set]:
    """The ``#`` metadata and the (scene_id, im_id, obj_id) keys of the complete rows of a results
    (``header`` ``RESULTS_HEADER``) or failures (``FAILURES_HEADER``) file; empty when it is absent."""
    meta, rows = _run_rows(Path(path), header)
    return meta, {(int(c[0]), int(c[1]), int(c[2])) for c in rows}


def read_meta(out_csv) -> dict:
    """The ``#`` metadata of a results CSV (empty for a file written before it existed, or none)."""
    return read_run_file(out_csv, RESULTS_HEADER)[0]


def read_done(out_csv) -> set:
    """(scene_id, im_id, obj_id) of the targets with a result or a recorded failure."""
    return read_run_file(out_csv, RESULTS_HEADER)[1] | read_run_file(failures_path(out_csv), FAILURES_HEADER)[1]


def read_failures(path) -> list[dict]:
    """The complete rows of a failures sidecar as dicts (``FAILURES_HEADER`` keys, strings); [] when absent."""
    return [dict(zip(FAILURES_HEADER, cells)) for cells in _run_rows(Path(path), FAILURES_HEADER)[1]]
