"""Atomic file writes: a reader never sees a half-written file, a crash never leaves one.

Every file smo-tune writes (trajectory caches, CSV, PNG, TOML presets, reports) goes
through :func:`atomic_path` or :func:`write_text`: the content is written to a temporary
file in the same folder, flushed, then moved over the target with ``os.replace``.

A process killed while it writes (``kill -9``, a power cut) leaves its temporary file
(``.f.npz.k3j_x9qa.npz`` beside ``f.npz``). The writer holds an ``flock`` on it while it
lives, so the next write of the same target removes the temporary files of dead writers
(:func:`remove_stale_temps`): only names of that pattern, only regular files of this
user (never a symlink), never one a live writer holds.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import os
import re
import stat
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from .errors import InputError

log = logging.getLogger(__name__)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it over ``path``.

    The temporary name keeps ``path``'s suffix (or ``suffix``), so writers that pick a
    format from the extension (numpy, matplotlib) behave. On an exception the temporary
    file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    end = suffix or path.suffix or ".tmp"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(path, end)
        # made as .NAME.XXXXXXXX<end>.new, locked, then renamed: a file of the temporary
        # pattern is always locked by a live writer (module docstring)
        fd, new = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f"{end}.new")
    except OSError as exc:  # name the file the user asked for, not a temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    tmp_path = Path(new[: -len(".new")])
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # held while this writer lives
        os.rename(new, tmp_path)
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        for p in (tmp_path, Path(new)):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        raise
    finally:
        os.close(fd)


def remove_stale_temps(path: str | os.PathLike[str], suffix: str) -> list[Path]:
    """Remove the temporary files that killed writers of ``path`` left beside it
    (``.NAME.XXXXXXXX<suffix>``, as :func:`atomic_path` names them); returns them."""
    path = Path(path)
    pattern = re.compile(re.escape(f".{path.name}.") + r"[a-z0-9_]{8}" + re.escape(suffix))
    try:
        names = [n for n in os.listdir(path.parent) if pattern.fullmatch(n)]
    except OSError:
        return []
    removed = remove_unlocked([path.parent / n for n in sorted(names)])
    for p in removed:
        log.info("removed %s, left by a writer that died", p)
    return removed


def remove_unlocked(paths: Sequence[Path]) -> list[Path]:
    """Remove each of ``paths`` that is a regular file of this user (not a symlink) on
    which no live process holds an ``flock``; returns those removed. Used for the
    temporary files of writers that died, which hold their lock while they live."""
    removed = []
    for p in paths:
        try:
            fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            continue  # gone meanwhile, a symlink, or not ours to read
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
                continue
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # a live writer holds it
        else:
            with contextlib.suppress(OSError):  # gone meanwhile, or a folder we may not change
                p.unlink()
                removed.append(p)
        finally:
            os.close(fd)
    return removed


def _umask() -> int:
    """The process umask (read without changing it for longer than one call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8) and return the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def safe_file_stem(name: str) -> str:
    """A file stem for ``name``, distinct for distinct names.

    A name made only of letters, digits and ``.-_`` that starts with a letter or digit is
    its own stem (``sosmo-chicane-60_chicane-80``). Any other name becomes a slug (other
    characters replaced by ``_``) plus ``-`` and 8 hex digits of its sha256, so two names
    that slug alike (``a/b``, ``a:b``) never share a file.

    Raises
    ------
    InputError
        ``name`` is empty or only white space.
    """
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"a name must be a non-empty string, got {name!r}")
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
        return name
    slug = re.sub(r"[^A-Za-z0-9._-]", "_", name).strip("._-")[:80] or "s"
    return f"{slug}-{hashlib.sha256(name.encode()).hexdigest()[:8]}"
