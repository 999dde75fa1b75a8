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


def test_safe_file_stem_keeps_safe_names_and_never_collides():
    from models.errors import InputError
    from models.fileio import safe_file_stem

    assert safe_file_stem("sosmo-chicane-60_chicane-80") == "sosmo-chicane-60_chicane-80"
    names = ["a/b", "a:b", "a b", "a_b", "_a_b", ".a_b", "ä_b", "a/b/"]
    stems = [safe_file_stem(n) for n in names]
    assert len(set(stems)) == len(names)  # "a_b" stays itself; the others get a hash
    assert all(len(s) <= 100 and s[0].isalnum() for s in stems)
    long = safe_file_stem("x" * 300 + "/")
    assert len(long) < 100
    for bad in ("", "   "):
        with pytest.raises(InputError, match="non-empty"):
            safe_file_stem(bad)


def test_an_unwritable_target_is_named_not_its_temporary_file(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OSError) as info:
        write_text(tmp_path / "f" / "out.csv", "y")
    assert info.value.filename == str(tmp_path / "f" / "out.csv")
