"""Journal-file integrity: repair a torn trailing record, refuse what is not a journal.

An Optuna journal file is one JSON object per line (``{"op_code": ..., ...}\\n``). A
worker killed mid-append, or a full disk, leaves a *torn* last record: bytes after the
last newline. Appending onto that line would glue the next record to it and make the
whole journal unreadable, so every open (and every append, under the file lock) first
calls :func:`repair`: the complete records are kept, the torn bytes are moved to
``<journal>.torn`` (appended, so several repairs keep every fragment), and the file is
truncated back to its last newline. A torn record never finished anything: a record is
committed only once its newline is on disk.

:func:`check` refuses, without writing a byte, a file that is not a journal (its first
line is not a JSON object with an ``op_code``) and a journal corrupt before its last
line (a complete line that does not parse: damage :func:`repair` cannot undo safely).
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

from models.errors import InputError

log = logging.getLogger(__name__)

#: bytes read from the end when looking for the last newline (records are ~1 kB)
_TAIL = 1 << 16


@dataclass(frozen=True)
class Repair:
    """What :func:`repair` did: ``torn`` bytes moved from ``path`` to ``torn_path``."""

    path: Path
    torn: int
    torn_path: Path


def torn_path(path: str | os.PathLike[str]) -> Path:
    """``<journal>.torn``: where torn trailing bytes are set aside."""
    p = Path(path)
    return p.with_name(p.name + ".torn")


def _last_newline_end(fd: int, size: int) -> int:
    """Offset just past the last ``\\n`` in the file (0 if there is none)."""
    end = size
    while end > 0:
        start = max(0, end - _TAIL)
        chunk = os.pread(fd, end - start, start)
        i = chunk.rfind(b"\n")
        if i >= 0:
            return start + i + 1
        end = start
    return 0


def repair_fd(fd: int, path: str | os.PathLike[str]) -> Repair | None:
    """:func:`repair` on an open, writable descriptor the caller holds the lock on."""
    size = os.fstat(fd).st_size
    if size == 0 or os.pread(fd, 1, size - 1) == b"\n":
        return None
    keep = _last_newline_end(fd, size)
    torn = os.pread(fd, size - keep, keep)
    tp = torn_path(path)
    tfd = os.open(tp, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
    try:
        view = memoryview(torn)
        while view:
            view = view[os.write(tfd, view) :]
        os.fsync(tfd)
    finally:
        os.close(tfd)
    os.ftruncate(fd, keep)
    os.fsync(fd)
    rep = Repair(Path(path), len(torn), tp)
    log.warning(
        "journal %s: a torn last record (%d bytes, from a worker that died mid-write) was "
        "set aside in %s; every complete record is kept",
        path,
        len(torn),
        tp,
    )
    return rep


def repair(path: str | os.PathLike[str]) -> Repair | None:
    """Cut a torn trailing record off the journal at ``path``; ``None`` if it was whole.

    The caller must hold the journal's lock (or be its only user).
    """
    fd = os.open(path, os.O_RDWR)
    try:
        return repair_fd(fd, path)
    finally:
        os.close(fd)


def _is_record(line: bytes) -> bool:
    try:
        rec = json.loads(line)
    except (ValueError, UnicodeDecodeError):
        return False
    return isinstance(rec, dict) and "op_code" in rec


def check(path: str | os.PathLike[str]) -> None:
    """Refuse ``path`` unless it is missing, empty or an Optuna journal; never writes.

    Raises
    ------
    InputError
        ``path`` is a folder, not a journal (first line is not a JSON record), or a
        journal with a damaged complete record (named by line number).
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"--storage: {str(p)!r} is a folder; give a journal file path")
    if not p.exists() or p.stat().st_size == 0:
        return
    with open(p, "rb") as fh:
        lines = fh.read().split(b"\n")
    complete = lines[:-1]  # the part after the last newline is a (maybe torn) tail
    if not complete:
        if _is_record(lines[0]) or lines[0].lstrip().startswith(b'{"op_code"'):
            return  # a lone torn first record: repair() sets it aside
        raise InputError(
            f"--storage: {str(p)!r} exists and is not an Optuna journal (its content is "
            "not a JSON record); give a new path or an existing smo-tune journal"
        )
    if not _is_record(complete[0]):
        raise InputError(
            f"--storage: {str(p)!r} exists and is not an Optuna journal (line 1 is not a "
            "JSON record with an op_code); give a new path or an existing smo-tune journal"
        )
    for i, line in enumerate(complete, 1):
        if not _is_record(line):
            raise InputError(
                f"--storage: journal {str(p)!r} is corrupt at line {i} of {len(complete)} "
                "(a complete record that is not valid JSON); the trials before it can be "
                f"recovered by keeping lines 1-{i - 1} (head -n {i - 1}) in a new file"
            )
