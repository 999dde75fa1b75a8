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


def test_temporary_files_of_dead_writers_are_removed_by_the_next_write(tmp_path):
    """``.f.npz.XXXXXXXX.npz`` left by a killed writer goes at the next write of f.npz
    (main 8d1039e kept them for ever); a live writer's (locked), a symlink of that name
    and the user's files stay."""
    import fcntl

    dead = tmp_path / ".f.npz.k3j_x9qa.npz"
    dead.write_bytes(b"half")
    live = tmp_path / ".f.npz.abcd1234.npz"
    live.write_bytes(b"busy")
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    target = tmp_path / "elsewhere"
    target.write_text("the user's")
    link = tmp_path / ".f.npz.zzzz0000.npz"
    link.symlink_to(target)
    other = tmp_path / ".f.npz.notes.npz"  # not the temporary pattern
    other.write_text("mine")
    try:
        with atomic_path(tmp_path / "f.npz") as tmp:
            assert not dead.exists()  # before this writer's own temporary file exists
            tmp.write_bytes(b"new")
    finally:
        os.close(fd)
    assert (tmp_path / "f.npz").read_bytes() == b"new"
    assert live.exists() and link.is_symlink() and target.read_text() == "the user's"
    assert other.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [live.name, link.name, other.name, "elsewhere", "f.npz"]
    )
