"""Journal-file integrity: repair a torn trailing record, refuse what is not a journal.

An Optuna journal file is one JSON object per line (``{"op_code": ..., ...}\\n``). A
worker killed mid-append, or a full disk, leaves a *torn* last record: bytes after the
last newline. Appending onto that line would glue the next record to it and make the
whole journal unreadable, so every open (and every append, under the file lock) first
calls :func:`repair`: the complete records are kept, the torn bytes are moved to
``<journal>.torn`` (appended, so several repairs keep every fragment), and the file is
truncated back to its last newline. A torn record never finished anything: a record is
committed only once its newline is on disk.

:func:`check` refuses, without opening it, a path that is not a regular file (a folder,
a FIFO, a device such as ``/dev/zero``, a socket: opening or reading one blocks or never
ends), and, without writing a byte, a file that is not a journal and a journal corrupt
before its last line (damage :func:`repair` cannot undo safely). A journal *record* is a
JSON object with an ``op_code`` of Optuna's ``JournalOperation`` and a ``worker_id``;
a journal's first record creates a study (``op_code`` 0, ``study_name``,
``directions``). A torn tail with no complete record before it is accepted only as the
start of such a first record (``{"op_code":0``); anything else, a one-line JSON file
included, is refused and left untouched.
"""

from __future__ import annotations

import json
import logging
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from models.errors import InputError

log = logging.getLogger(__name__)

#: bytes read from the end when looking for the last newline (records are ~1 kB)
_TAIL = 1 << 16
#: the op codes of ``optuna.storages.journal._storage.JournalOperation`` (Optuna 5.1;
#: pinned by tests/test_tuning_storage.py)
OP_CODES = frozenset(range(11))
#: what a journal is, for refusal messages
WHAT = (
    "an Optuna journal is a file of JSON records, one a line, the first "
    '{"op_code":0,...} creating a study'
)
#: names of the special file types :func:`check` refuses
_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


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


def _record(line: bytes) -> dict | None:
    """The journal record on ``line``, or ``None`` if it is not one."""
    try:
        rec = json.loads(line)
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("worker_id"), str):
        return None
    op = rec.get("op_code")
    return rec if type(op) is int and op in OP_CODES else None


def _is_first(rec: dict | None) -> bool:
    """``rec`` is a record that creates a study (a journal's first)."""
    return (
        rec is not None
        and rec["op_code"] == 0
        and isinstance(rec.get("study_name"), str)
        and isinstance(rec.get("directions"), list)
    )


def check_path(path: str | os.PathLike[str]) -> bool:
    """Refuse ``path`` unless it is a regular file or does not exist; never opens it.

    Returns
    -------
    bool -- whether ``path`` exists.

    Raises
    ------
    InputError
        ``path`` is a folder, a FIFO, a device or a socket, or cannot be looked at.
    """
    p = str(path)
    try:
        st = os.stat(p)  # stat, never open: opening a FIFO blocks until a writer comes
    except FileNotFoundError:
        return False  # a new journal (open_storage creates its folder)
    except OSError as exc:
        raise InputError(
            f"--storage: cannot open journal file {p!r} ({exc.strerror}); valid: a journal "
            "file path (a regular file, or a new path)"
        ) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"--storage: {p!r} is a folder; give a journal file path")
    if not stat.S_ISREG(st.st_mode):
        kind = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
        raise InputError(
            f"--storage: {p!r} is {kind}, not a regular file; give a journal file path (a "
            "regular file, or a new path)"
        )
    return True


def check(path: str | os.PathLike[str]) -> None:
    """Refuse ``path`` unless it is missing, empty or an Optuna journal; never writes.

    Raises
    ------
    InputError
        ``path`` is not a regular file (:func:`check_path`), not a journal (its first
        line is not a record creating a study; the message says what a journal is), or a
        journal with a damaged complete record (named by line number).
    """
    p = Path(path)
    if not check_path(p) or p.stat().st_size == 0:
        return
    with open(p, "rb") as fh:
        lines = fh.read().split(b"\n")
    complete = lines[:-1]  # the part after the last newline is a (maybe torn) tail
    if not complete:
        tail = lines[0]
        try:  # a whole JSON value: a record missing only its newline, or a user's file
            json.loads(tail)
            whole = True
        except ValueError:
            whole = False
        start = tail.startswith((b'{"op_code":0', b'{"op_code": 0'))
        if start and (not whole or _is_first(_record(tail))):
            return  # a lone torn first record: repair() sets it aside
        raise InputError(
            f"--storage: {str(p)!r} exists and is not an Optuna journal (one line without "
            f"a newline that is not the start of a journal); {WHAT}: give a new path or an "
            "existing smo-tune journal"
        )
    if not _is_first(_record(complete[0])):
        raise InputError(
            f"--storage: {str(p)!r} exists and is not an Optuna journal (line 1 is not a "
            f"record creating a study); {WHAT}: give a new path or an existing smo-tune "
            "journal"
        )
    for i, line in enumerate(complete, 1):
        if _record(line) is None:
            raise InputError(
                f"--storage: journal {str(p)!r} is corrupt at line {i} of {len(complete)} "
                "(a complete line that is not a journal record); the trials before it can "
                f"be recovered by keeping lines 1-{i - 1} (head -n {i - 1}) in a new file"
            )
