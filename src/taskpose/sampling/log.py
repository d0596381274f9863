"""The sample log: append-only, crash-safe, resumable (the samples CSV of DESIGN.md).

Layout::

    # format: taskpose-sample-log 1
    # task: task1
    # task_sha256: <hash of the task's content>
    # sampling_sha256: <hash of the content attempts depend on (Task.sampling_sha256)>
    # setup: mujoco
    # setup_version: 1
    # seed: 0
    # taskpose_version: 0.1.0
    # T_marker_grasp: <16 numbers, row-major>
    # design: centred
    # design_<key>: <value>   (the active design's parameters, see sampling.active)
    tx,ty,tz,rx,ry,rz,y,attempt,seed,status,reason,f_grasp,f_carry,f_install,err_t,err_r,diag
    <one row per attempt, valid or invalid>

The header is written atomically; the writer holds an advisory lock
(``taskpose.files.exclusive_lock``) for the log's open lifetime, so a second
run on the same log fails at once naming the first one's process; each row is appended, flushed and fsynced
on its own (``taskpose.files.append_durably``), so a killed run leaves whole
rows and at most one torn last line, which ``open_log(..., resume=True)``
drops before continuing at the next attempt index. Rows with status
``valid`` are the samples (``taskpose.samples.read_samples`` reads them);
floats are written with ``repr`` so they read back bit for bit.
"""
from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from ..files import append_durably, atomic_write, exclusive_lock
from ..formats import check_format, format_header, header_entry
from ..inputs import decode_text
from .procedure import Attempt

__all__ = ["LOG_FORMAT", "COLUMNS", "SampleLog", "LogContents", "read_log", "write_log", "open_log",
           "run_metadata"]

LOG_FORMAT = "taskpose-sample-log 1"
COLUMNS = ("tx", "ty", "tz", "rx", "ry", "rz", "y", "attempt", "seed", "status", "reason",
           "f_grasp", "f_carry", "f_install", "err_t", "err_r", "diag")
#: The header of logs written before the ``diag`` column (read, and resumed, as they are).
LEGACY_COLUMNS = COLUMNS[:-1]
#: Metadata that must agree for a log to be resumed: the task's sampling hash,
#: not its full one (``Task.sampling_sha256``); a log written before that key
#: existed is compared by ``task_sha256`` instead.
RESUME_KEYS = ("task", "sampling_sha256", "setup", "setup_version", "seed", "design")
#: What a log written before a key existed meant by it.
RESUME_DEFAULTS = {"design": "uniform"}


def run_metadata(task, setup_name: str, setup_version: str, seed: int, T_marker_grasp) -> dict[str, str]:
    """The ``# key: value`` lines of a new log, in order."""
    return {
        "format": LOG_FORMAT,
        "task": task.name,
        "task_sha256": task.sha256,
        "sampling_sha256": task.sampling_sha256,
        "setup": str(setup_name),
        "setup_version": str(setup_version),
        "seed": str(int(seed)),
        "taskpose_version": __version__,
        "T_marker_grasp": " ".join(repr(float(v)) for v in np.asarray(T_marker_grasp, dtype=np.float64).ravel()),
    }


def _fmt(value) -> str:
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    value = float(value)
    return "nan" if math.isnan(value) else repr(value)


def format_row(a: Attempt) -> str:
    """One CSV line (with its newline) for an attempt."""
    f = a.forces
    cells = [_fmt(v) for v in np.asarray(a.theta, dtype=np.float64)] + [
        str(int(a.y)), str(int(a.index)), str(int(a.seed)), a.status, a.reason,
        _fmt(f.get("grasp", math.nan)), _fmt(f.get("carry", math.nan)), _fmt(f.get("install", math.nan)),
        _fmt(a.err_t), _fmt(a.err_r), a.diag]
    if any("," in c or "\n" in c for c in cells):
        raise ValueError(f"a log cell may not hold a comma or newline: {cells}")
    return ",".join(cells) + "\n"


def parse_row(line: str, path=None, row: int | None = None, columns=COLUMNS) -> Attempt:
    """The Attempt of one CSV line (``InputError`` naming the row and field when malformed)."""
    cells = line.rstrip("\n").split(",")
    if len(cells) != len(columns):
        raise InputError(f"expected {len(columns)} comma-separated fields, got {len(cells)}", path=path, row=row)
    values = dict(zip(columns, cells))

    def num(name, kind=float):
        try:
            return kind(values[name])
        except ValueError:
            raise InputError(f"not a number: {values[name]!r}", path=path, row=row, field=name) from None

    status = values["status"]
    if status not in ("valid", "invalid"):
        raise InputError(f"status must be valid or invalid, got {status!r}", path=path, row=row, field="status")
    y = num("y", int)
    if y not in (0, 1):
        raise InputError(f"y must be 0 or 1, got {y}", path=path, row=row, field="y")
    return Attempt(index=num("attempt", int), seed=num("seed", int),
                   theta=np.array([num(k) for k in COLUMNS[:6]]), status=status, y=y, reason=values["reason"],
                   forces={"grasp": num("f_grasp"), "carry": num("f_carry"), "install": num("f_install")},
                   err_t=num("err_t"), err_r=num("err_r"), diag=values.get("diag", ""))


@dataclass(frozen=True)
class LogContents:
    """What a sample log holds.

    Attributes
    ----------
    meta : dict str -> str, the ``# key: value`` lines
    attempts : list of Attempt, in file order
    complete_bytes : int, length of the file up to its last whole line
    torn : bool, the file ended in a partial line (a run killed mid-write)
    """

    meta: dict
    attempts: list
    complete_bytes: int
    torn: bool
    legacy: bool = False

    @property
    def n_valid(self) -> int:
        return sum(a.valid for a in self.attempts)

    def T_marker_grasp(self, path=None) -> np.ndarray | None:
        """The (4, 4) marker-to-grasp transform of the metadata, or None; InputError when malformed."""
        text = self.meta.get("T_marker_grasp")
        if text is None:
            return None
        try:
            T = np.array([float(v) for v in text.split()], dtype=np.float64).reshape(4, 4)
        except ValueError:
            raise InputError("expected 16 numbers (a 4x4 matrix, row-major)", path=path,
                             field="T_marker_grasp") from None
        if not np.isfinite(T).all():
            raise InputError("not finite", path=path, field="T_marker_grasp")
        return T


def read_log(path) -> LogContents:
    """Read a sample log; a torn last line (no newline) is reported, not parsed."""
    path = Path(path)
    if not path.is_file():
        raise InputError("sample log not found", path=path)
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    torn = end < len(data)
    lines = decode_text(data[:end], path).splitlines()
    meta: dict[str, str] = {}
    attempts = []
    header_seen = False
    columns = COLUMNS
    for number, line in enumerate(lines, 1):
        if line.startswith("#"):
            entry = header_entry(line)
            if entry:
                meta[entry[0]] = entry[1]
            continue
        if not header_seen:
            columns = tuple(line.split(","))
            if columns not in (COLUMNS, LEGACY_COLUMNS):
                raise InputError(f"expected the header {','.join(COLUMNS)}", path=path, row=number)
            header_seen = True
            continue
        attempts.append(parse_row(line, path=path, row=number, columns=columns))
    if not header_seen:
        raise InputError("no header line: not a sample log", path=path)
    check_format(meta.get("format"), LOG_FORMAT.split()[0], path=path, what="a sample log")
    return LogContents(meta=meta, attempts=attempts, complete_bytes=end, torn=torn, legacy=columns == LEGACY_COLUMNS)


def write_log(path, meta: dict, attempts) -> None:
    """Write a whole log at once, atomically: the ``meta`` lines (``run_metadata``), the header, ``attempts``.

    A finished run's attempts (``taskpose validate``'s ``attempts.csv``), or the header a new
    log starts with; ``read_log`` reads it back.
    """
    with atomic_write(path) as fh:
        fh.write(format_header(meta) + ",".join(COLUMNS) + "\n")
        for a in attempts:
            fh.write(format_row(a))


class SampleLog:
    """An open log; ``append(attempt)`` writes one durable row. Use as a context manager.

    Only counts stay in memory (a run of 10^6 attempts would otherwise hold
    them all); ``attempts`` reads them back from the file.
    """

    def __init__(self, path, meta: dict, attempts: list, lock: contextlib.ExitStack | None = None):
        self.path = Path(path)
        self.meta = dict(meta)
        self.next_index = len(attempts)
        self.n_valid = sum(a.valid for a in attempts)
        self.n_success = sum(int(a.valid and a.y) for a in attempts)
        self._lock = lock or contextlib.ExitStack()  # released by close()
        self._fh = open(self.path, "a", encoding="utf-8", newline="\n")

    @property
    def attempts(self) -> list:
        """Every attempt written so far, read from the file (rows are flushed as they are appended)."""
        return read_log(self.path).attempts

    def append(self, attempt: Attempt) -> None:
        if attempt.index != self.next_index:
            raise ValueError(f"attempt {attempt.index} written out of order (next is {self.next_index})")
        append_durably(self._fh, format_row(attempt))
        self.next_index += 1
        self.n_valid += attempt.valid
        self.n_success += int(attempt.valid and attempt.y)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
        self._lock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_log(path, meta: dict, *, resume: bool = False) -> SampleLog:
    """Create a new log, or continue an existing one (``resume=True``).

    Parameters
    ----------
    path : output file
    meta : dict, the metadata of this run (``run_metadata``); on resume the
        keys ``RESUME_KEYS`` must match the log's, and the log's own
        ``T_marker_grasp`` is kept (read it from ``SampleLog.meta``)
    resume : bool

    Raises
    ------
    InputError
        The file exists and ``resume`` is False; or it is the log of another
        task, seed or setup; or a row is malformed or out of sequence.
    OutputLocked
        Another process has the log open (the lock is held until ``close``).
    """
    path = Path(path)
    lock = contextlib.ExitStack()
    lock.enter_context(exclusive_lock(path))  # before reading: a second writer must not even truncate
    try:
        return _open_locked(path, meta, resume, lock)
    except BaseException:
        lock.close()
        raise


def _open_locked(path: Path, meta: dict, resume: bool, lock: contextlib.ExitStack) -> SampleLog:
    if path.exists() and not resume:
        raise InputError("exists; give --resume to continue this log, or another output path", path=path)
    if not path.exists():
        write_log(path, meta, [])
        return SampleLog(path, meta, [], lock)
    contents = read_log(path)
    if contents.legacy:
        raise InputError("a log without the diag column (an older format): start a new log", path=path)
    # a design's own parameters (``design_*``, the active design's) must agree as well
    for key in RESUME_KEYS + tuple(k for k in meta if k.startswith("design_")):
        if key == "sampling_sha256" and key not in contents.meta:
            key = "task_sha256"
        have, want = contents.meta.get(key, RESUME_DEFAULTS.get(key)), str(meta.get(key, RESUME_DEFAULTS.get(key)))
        if have != want:
            raise InputError(f"this log was written with {key} {have!r}, not {want!r}; "
                             "resume only the log of the same task, seed, setup and design", path=path, field=key)
    if contents.T_marker_grasp(path) is None:  # the resumed run re-uses the taught grasp
        raise InputError("missing metadata line: not resumable", path=path, field="T_marker_grasp")
    for k, a in enumerate(contents.attempts):
        if a.index != k:
            raise InputError(f"attempt {a.index} where attempt {k} was expected", path=path, field="attempt")
    if contents.torn:
        # A run killed in the middle of a row: drop the partial line, it is re-run.
        with open(path, "r+b") as fh:
            fh.truncate(contents.complete_bytes)
            fh.flush()
            os.fsync(fh.fileno())
    return SampleLog(path, contents.meta, contents.attempts, lock)
