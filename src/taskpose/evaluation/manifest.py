"""An output folder's files as one set: ``manifest.json``, written last, lists what one run wrote.

``evaluate`` writes a dozen files (``scores.csv``, ``summary.csv``, the tables, the
figures, ``summary.json``), each atomically (``taskpose.files.atomic_write``). Killed
between two of them, the folder would hold the new ``scores.csv`` beside the old
``summary.json``, and ``report`` would render a run that never was. So:

1. ``begin`` writes, before any output, a manifest that says "run R is writing
   this folder" (``complete: false``), with a new random run id R;
2. every file is written atomically, ``summary.json`` last of them, naming R;
3. ``finish`` writes the manifest of R: every file with its SHA-256 and size.

``check`` (``report``'s first step) refuses a folder whose manifest is incomplete,
names another run than ``summary.json``, or lists a file that is missing or whose
bytes changed; a folder written before manifests existed (no manifest, no run id
in its summary) passes with a note.

Why a manifest and not a temporary sibling folder swapped in: ``benchmark``'s
folder also holds its resumable ``results/`` and ``execution/`` subfolders (hours of
estimation and robot time, appended to in place and locked while written); a swap
would have to move them out and back, and a kill in the middle of that would lose
them or leave them in the temporary folder. A manifest makes the set atomic without
moving anything: only the manifest's own replace is the commit point. Files an
earlier run wrote and this one does not (a figure of a task no longer scored) stay
on disk, outside the set: the report reads only what the summary and the manifest list.
"""
from __future__ import annotations

import json
import re
import uuid
from pathlib import Path

from ..errors import InputError
from ..files import atomic_write, sha256_file
from ..formats import check_format
from ..inputs import confined, read_json

__all__ = ["MANIFEST_NAME", "MANIFEST_FORMAT", "new_run", "begin", "finish", "check"]

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "taskpose-manifest 1"
#: A manifest lists at most this many files (``evaluate`` writes a few dozen).
MAX_FILES = 100_000
_HEX64 = re.compile(r"[0-9a-f]{64}")


def new_run() -> str:
    """A new run id: 32 random hex digits (``uuid4``)."""
    return uuid.uuid4().hex


def _write(folder: Path, doc: dict) -> None:
    with atomic_write(folder / MANIFEST_NAME) as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")


def begin(folder, run: str | None = None, tool: str = "evaluate") -> str:
    """Mark ``folder`` as being written by a new run (before its first output); returns the run id."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    run = run or new_run()
    _write(folder, {"format": MANIFEST_FORMAT, "run": run, "tool": tool, "complete": False, "files": {}})
    return run


def finish(folder, run: str, files, tool: str = "evaluate", extra: dict | None = None) -> dict:
    """Write the manifest of ``run``: every file (paths relative to ``folder``) with its SHA-256 and size.

    ``extra``: more top-level facts of the run (``evaluate``: which task models scored it).
    Returns the manifest document. Call it after the run's last output is in place.
    """
    folder = Path(folder)
    listed = {}
    for rel in dict.fromkeys(str(Path(f).as_posix()) for f in files):
        path = folder / rel
        listed[rel] = {"sha256": sha256_file(path), "size": path.stat().st_size}
    doc = {"format": MANIFEST_FORMAT, "run": run, "tool": tool, "complete": True, "files": listed,
           **{k: v for k, v in (extra or {}).items() if k not in ("format", "run", "tool", "complete", "files")}}
    _write(folder, doc)
    return doc


def check(folder, summary: dict, summary_name: str = "summary.json") -> list[str]:
    """Refuse a folder whose files are not the set one run wrote; returns notes (a legacy folder).

    Parameters
    ----------
    folder : the output folder
    summary : its summary document, already read (its ``run`` is held against the manifest's)
    summary_name : the summary's file name in the folder (it must be listed)

    Returns
    -------
    list of str: empty for a checked folder; one note for a folder written before manifests

    Raises
    ------
    InputError : naming the folder or file: the manifest is unreadable or incomplete (a run was
        interrupted), the summary is from another run, a listed file is missing or changed
    """
    folder = Path(folder)
    path = folder / MANIFEST_NAME
    run = summary.get("run")
    again = "run `taskpose evaluate` (or `benchmark`) into this folder again"
    if not path.exists():
        if run is not None:
            raise InputError(f"{summary_name} names run {str(run)[:40]} but the folder has no {MANIFEST_NAME}: "
                             f"the run did not finish writing it; {again}", path=folder)
        return [f"this folder was written before taskpose wrote manifests: its files are not checked as one set "
                f"(an interrupted run would go unnoticed); {again} to check them"]
    doc = read_json(path, "manifest")
    if not isinstance(doc, dict):
        raise InputError(f"not a taskpose manifest (expected format {MANIFEST_FORMAT!r})", path=path)
    check_format(doc.get("format"), MANIFEST_FORMAT.split()[0], path=path, what="a taskpose manifest",
                 required=True, json=True)
    mrun, files = doc.get("run"), doc.get("files")
    if not isinstance(mrun, str) or not isinstance(files, dict) or not isinstance(doc.get("complete"), bool):
        raise InputError("expected 'run' (a string), 'complete' (true or false) and 'files' (an object)", path=path)
    if not doc["complete"]:
        raise InputError(f"run {mrun[:40]} was interrupted before it finished writing this folder, whose files may "
                         f"mix two runs; {again}", path=folder)
    if run != mrun:
        raise InputError(f"{summary_name} is from run {str(run)[:40]}, the manifest from run {mrun[:40]}: the "
                         f"folder mixes two runs; {again}", path=folder)
    if len(files) > MAX_FILES:
        raise InputError(f"lists {len(files)} files, more than {MAX_FILES}", path=path)
    if summary_name not in files:
        raise InputError(f"does not list {summary_name}", path=path)
    for rel, want in files.items():
        if (not isinstance(want, dict) or not isinstance(want.get("sha256"), str)
                or not _HEX64.fullmatch(want["sha256"]) or isinstance(want.get("size"), bool)
                or not isinstance(want.get("size"), int)):
            raise InputError("expected {'sha256': 64 hex digits, 'size': an integer}", path=path, field=rel)
        target = confined(rel, folder, folder, path=path, field=rel)
        if not target.is_file():
            raise InputError(f"{rel} is missing (run {mrun[:40]} wrote it); {again}", path=folder)
        if target.stat().st_size != want["size"] or sha256_file(target) != want["sha256"]:
            raise InputError(f"{rel} changed after run {mrun[:40]} wrote it (its bytes are not the manifest's); "
                             f"{again}", path=folder)
    return []
