import os
import stat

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


def test_atomic_write_uses_the_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "b.txt") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "b.txt").st_mode) == 0o644


def test_append_and_hash(tmp_path):
    path = tmp_path / "log.csv"
    with open(path, "a") as fh:
        append_durably(fh, "a\n")
        append_durably(fh, "b\n")
    assert path.read_text() == "a\nb\n"
    import hashlib

    assert sha256_file(path) == hashlib.sha256(b"a\nb\n").hexdigest()
