"""Atomic writes: the target appears whole or not at all, with the usual file mode."""

import os

import pytest

from models.fileio import atomic_path, write_text


def test_failed_write_leaves_target_untouched(tmp_path):
    target = write_text(tmp_path / "a.txt", "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no temp file left


def test_mode_follows_umask(tmp_path):
    old = os.umask(0o022)
    try:
        p = write_text(tmp_path / "sub" / "b.csv", "x\n")
    finally:
        os.umask(old)
    assert p.read_text() == "x\n"
    assert (p.stat().st_mode & 0o777) == 0o644
