"""Atomic file writes: a reader never sees a half-written file, a crash never leaves one.

Every file smo-tune writes (trajectory caches, CSV, PNG, TOML presets, reports) goes
through :func:`atomic_path` or :func:`write_text`: the content is written to a temporary
file in the same folder, flushed, then moved over the target with ``os.replace``.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import InputError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it over ``path``.

    The temporary name keeps ``path``'s suffix (or ``suffix``), so writers that pick a
    format from the extension (numpy, matplotlib) behave. On an exception the temporary
    file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=suffix or path.suffix or ".tmp"
        )
    except OSError as exc:  # name the file the user asked for, not a temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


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
