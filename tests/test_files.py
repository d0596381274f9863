import os
import stat
from pathlib import Path

import pytest

from taskpose.files import append_durably, atomic_write, sha256_file


def test_atomic_write_replaces_whole_or_not_at_all(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_write(path) as fh:
            fh.write("half")
            raise RuntimeError("crash")
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["a.txt"]  # no temporary left behind
    with atomic_write(path) as fh:
        fh.write("new")
    assert path.read_text() == "new"


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_atomic_write_uses_the_umask_mode(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        with atomic_write(tmp_path / "b.txt") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "b.txt").st_mode) == mode


def test_append_and_hash(tmp_path):
    path = tmp_path / "log.csv"
    with open(path, "a") as fh:
        append_durably(fh, "a\n")
        append_durably(fh, "b\n")
    assert path.read_text() == "a\nb\n"
    import hashlib

    assert sha256_file(path) == hashlib.sha256(b"a\nb\n").hexdigest()


def _dead_pid():
    """A process id that no process holds now: a child that has exited and been reaped."""
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_temporary_name_holds_the_writer_pid(tmp_path):
    from taskpose.files import temporary_pattern

    path = tmp_path / "a.csv"
    with atomic_write(path) as fh:
        names = [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]
        fh.write("x")
    assert len(names) == 1
    m = temporary_pattern(path).fullmatch(names[0])
    assert m is not None and int(m.group(1)) == os.getpid()
    assert temporary_pattern(tmp_path / "a.cs").fullmatch(names[0]) is None
    assert temporary_pattern(tmp_path / "a").fullmatch(names[0]) is None


def test_a_dead_writers_temporaries_go_at_the_next_write_and_nothing_else_does(tmp_path):
    import time

    dead, alive = _dead_pid(), os.getppid()
    past = time.time() - 3600
    stale = [tmp_path / f".a.csv.{dead}-k3j_x9.tmp", tmp_path / f".a.csv.{dead}-zzzz.tmp"]
    kept = [tmp_path / f".a.csv.{alive}-live01.tmp",      # a live writer's
            tmp_path / f".b.csv.{dead}-other1.tmp",       # another file's
            tmp_path / f".a.csv.{dead}-x.y.tmp",          # not the pattern (a dot in the random part)
            tmp_path / ".a.csv.k3j_x9ab.tmp",            # the old pattern: no pid, cannot tell
            tmp_path / f".a.csv.{os.getpid()}-mine01.tmp"]  # this process's own
    for p in stale + kept:
        p.write_text("half")
        os.utime(p, (past, past))
    young = tmp_path / f".a.csv.{dead}-young1.tmp"  # newer than this process: left
    young.write_text("half")
    with atomic_write(tmp_path / "a.csv") as fh:
        fh.write("whole")
    assert (tmp_path / "a.csv").read_text() == "whole"
    assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in kept) and young.exists()
    with atomic_write(tmp_path / "b.csv") as fh:  # b's own stale temporary goes at b's write
        fh.write("b")
    assert not kept[1].exists()


def test_a_killed_writer_leaves_a_temporary_that_the_next_run_removes(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "a.csv"
    code = ("import time; from taskpose.files import atomic_write\n"
            f"with atomic_write({str(path)!r}) as fh:\n    fh.write('half'); fh.flush(); time.sleep(60)\n")
    child = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 30
    while time.time() < deadline and not any(n.endswith(".tmp") for n in os.listdir(tmp_path)):
        time.sleep(0.02)
    child.send_signal(signal.SIGKILL)
    child.wait()
    left = [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]
    assert len(left) == 1 and not path.exists()
    code = f"from taskpose.files import atomic_write\nwith atomic_write({str(path)!r}) as fh:\n    fh.write('whole')\n"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert os.listdir(tmp_path) == ["a.csv"] and path.read_text() == "whole"


def test_the_folder_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    import taskpose.files as files

    synced = []
    monkeypatch.setattr(files, "fsync_directory", lambda folder: synced.append(Path(folder)))
    with atomic_write(tmp_path / "sub" / "c.txt") as fh:
        fh.write("x")
    assert synced == [tmp_path / "sub"]
    files.fsync_directory(tmp_path / "no such folder")  # never fatal


def test_atomic_write_leaves_the_umask_alone(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(os, "umask", lambda *a: calls.append(a) or 0o022)  # any call is a process-wide change
    with atomic_write(tmp_path / "c.txt") as fh:
        fh.write("x")
    assert calls == [] and (tmp_path / "c.txt").read_text() == "x"
