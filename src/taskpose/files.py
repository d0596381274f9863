"""Durable file writes: atomic replacement and fsynced appends."""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import secrets
import tempfile
import time
from pathlib import Path

__all__ = ["atomic_write", "append_durably", "sha256_file", "exclusive_lock", "OutputLocked",
           "temporary_pattern", "remove_stale_temporaries", "fsync_directory"]

#: When this process started (approximately: when taskpose.files was imported). A temporary file
#: of a dead writer is removed only if it is older than this, so never one being written now.
_STARTED = time.time()


class OutputLocked(RuntimeError):
    """Another process is writing the same append-only output."""


@contextlib.contextmanager
def exclusive_lock(path):
    """Hold an advisory ``fcntl`` lock on ``<path>.lock`` while appending to ``path``.

    A second writer of the same output fails at once with ``OutputLocked``
    naming the holder's process id, instead of interleaving rows. The lock
    file stays beside the output (removing it would race with a new holder);
    the kernel releases the lock when the holder exits, even on kill -9.
    """
    path = Path(path)
    lock_path = path.with_name(path.name + ".lock")
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            raise OutputLocked(f"{path}: another taskpose process (pid {holder}) is writing it; "
                               "wait for it to finish or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield lock_path
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def temporary_pattern(path) -> re.Pattern:
    """The names of ``atomic_write``'s temporary files of ``path``: ``.NAME.<pid>-<random>.tmp``.

    The writer's process id is group 1. The random part (hexadecimal) holds no dot, so the
    pattern of ``a.csv`` never matches a temporary of another file (``a.csv.1-x``'s own
    temporaries are ``.a.csv.1-x.<pid>-<random>.tmp``).
    """
    return re.compile(r"\." + re.escape(Path(path).name) + r"\.(\d+)-[A-Za-z0-9_]+\.tmp")


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (of any user; a zombie counts as alive)."""
    if pid <= 0:
        return True  # not a pid we wrote: never touch it
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # another user's process, or no such pid on this system: leave it
    return True


#: Per folder, the temporaries of dead writers found by this process's first scan of it, by target name.
_STALE: dict[str, dict[str, list[str]]] = {}
_ANY_TEMPORARY = re.compile(r"\.(.+)\.(\d+)-[A-Za-z0-9_]+\.tmp")


def remove_stale_temporaries(path) -> list[Path]:
    """Remove the temporary files of ``path`` that a dead writer left (kill -9, power loss).

    Only files matching ``temporary_pattern(path)`` whose embedded pid is neither this
    process nor a live process, and that are older than this process: a live writer's
    temporary (its pid is alive) is never touched. A pid reused by an unrelated live
    process leaves its file in place (harmless; removed once that process is gone).

    A folder is listed once per process (the first write into it), so that writing n files
    into one folder costs n, not n²; a writer that dies later is cleaned up by the next
    process. Returns the removed paths.
    """
    path = Path(path)
    folder = str(path.parent)
    found = _STALE.get(folder)
    if found is None:
        found = _STALE[folder] = {}
        try:
            names = os.listdir(folder)
        except OSError:
            names = []
        me = os.getpid()
        for name in names:
            m = _ANY_TEMPORARY.fullmatch(name)
            if m is not None and int(m.group(2)) != me and not _alive(int(m.group(2))):
                found.setdefault(m.group(1), []).append(name)
    removed = []
    for name in found.pop(path.name, ()):
        m = temporary_pattern(path).fullmatch(name)
        stale = path.parent / name
        try:
            if m is None or _alive(int(m.group(1))) or stale.lstat().st_mtime >= _STARTED:
                continue
            stale.unlink()
        except OSError:  # gone already, or not ours to remove: never fatal for the write that succeeded
            continue
        removed.append(stale)
    return removed


def fsync_directory(folder) -> None:
    """Force a folder's entries (a rename, a new file) to disk; a no-op where folders cannot be synced."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems refuse fsync on a directory (EINVAL): the rename is done all the same
        pass
    finally:
        os.close(fd)


def _create_temporary(path: Path) -> tuple[int, str]:
    """Create ``.NAME.<pid>-<random>.tmp`` beside ``path``, exclusively; returns its descriptor and path.

    Made with mode 0666 for the kernel to apply the umask (and a folder's default ACL), so the
    result gets the mode any new file of this process would: ``tempfile.mkstemp`` makes private
    (0600) files, and reading the umask means setting it, for every thread of the process.
    """
    flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    for _ in range(tempfile.TMP_MAX):
        name = path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(6)}.tmp"
        try:
            return os.open(name, flags, 0o666), str(name)
        except FileExistsError:
            continue
    raise FileExistsError(f"no unused temporary name beside {path}")


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **kwargs):
    """Open a temporary file beside ``path``; on success, fsync and rename it over ``path``.

    A crash or an exception leaves the old file (or none) in place, never half a file.
    The temporary is ``.NAME.<pid>-<random>.tmp`` (``temporary_pattern``); after the rename
    the folder is fsynced (the rename itself survives a power loss), and the temporaries
    of ``path`` that a killed writer left are removed (``remove_stale_temporaries``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temporary(path)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_directory(path.parent)
    remove_stale_temporaries(path)


def append_durably(fh, text: str) -> None:
    """Append ``text`` to an open text file and force it to disk (crash-safe logs)."""
    fh.write(text)
    fh.flush()
    os.fsync(fh.fileno())


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
