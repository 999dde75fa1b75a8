"""Where a study lives: the journal file (flock + group commit), memory or an RDB URL.

``--storage`` is one of

* a file path (default ``DIR/journal.log``): Optuna's journal file, crash-safe and shared
  by several processes on one machine. It is opened with :class:`SyncOnFinishBackend`,
  Optuna's :class:`~optuna.storages.journal.JournalFileBackend` with two changes:
  (i) it calls ``fsync`` only for records that change the study and, once per batch
  (:func:`group_commit`), for the trials the batch finished, not for every record
  (fsync was most of Optuna's per-trial cost, ``benchmarks/bench_tune.py``). Every
  record is still written to the file (``os.write`` under the lock) before the call
  returns, so a killed process (SIGKILL) loses nothing that was told; after a power cut
  the journal holds every batch whose commit returned (an ``fsync`` flushes the file's
  earlier records too), so at most the last batch is lost; (ii) its lock is an
  ``fcntl.flock`` on the journal (:class:`FlockLock`), which the kernel releases when a
  process dies, where Optuna's symlink lock left behind by a killed worker stalls the
  others for its 30 s grace period. All workers on one journal must use smo-tune (they
  all take the same flock); on NFS use an RDB URL. The file format is Optuna's own
  (``optuna-dashboard FILE`` and ``JournalFileBackend`` read it).
* ``:memory:`` -- in-memory (tests, throw-away runs);
* any Optuna RDB URL (``sqlite:///x.db``, ``postgresql://...``): workers on many machines.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import BaseStorage, JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.storages.journal._storage import JournalOperation  # private: SyncOnFinishBackend
from optuna.trial import TrialState

from models.errors import InputError

from . import journal

MEMORY = ":memory:"
#: key of the PostgreSQL advisory lock held while Optuna creates its tables
SCHEMA_LOCK = 0x5D0_7E5E


class FlockLock:
    """An exclusive ``fcntl.flock`` on the journal file itself.

    The kernel drops it when its process dies, so a worker killed while writing never
    leaves a stale lock (Optuna's symlink lock would make the next worker wait out its
    30 s grace period). Local file systems only (NFS: use an RDB URL).
    """

    def __init__(self, file_path: str) -> None:
        self._path = file_path
        self.fd: int | None = None  # the open journal while the lock is held

    def acquire(self) -> int:
        """Open the journal (append mode), lock it and return its file descriptor."""
        fd = os.open(self._path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        self.fd = fd
        return fd

    def release(self) -> None:
        """Unlock and close the journal."""
        fd, self.fd = self.fd, None
        if fd is None:
            raise RuntimeError("journal lock released without being held")
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


class SyncOnFinishBackend(JournalFileBackend):
    """Optuna's journal file backend (same file format) with a :class:`FlockLock` and
    ``fsync`` only for records that finish a trial or change the study; inside
    :meth:`group_commit` the finishing records of a batch share one ``fsync`` at its end
    (see the module docstring).

    Written for Optuna 5.1 (``optuna>=5.0,<6``). It relies on three things outside
    Optuna's public API, all in this class: the op codes of the private
    ``optuna.storages.journal._storage.JournalOperation``, the record layout
    ``JournalStorage`` hands to :meth:`append_logs` (keys ``op_code`` and ``state``), and
    the ``JournalStorage._backend`` attribute (:meth:`of`). Reading is Optuna's own
    ``read_logs``; only writing is replaced, so the base class's lock is never taken.
    """

    def __init__(self, file_path: str) -> None:
        super().__init__(file_path)
        self._flock = FlockLock(file_path)
        self._deferred: int | None = None  # finishing records awaiting the commit
        self._study_ops = {
            int(JournalOperation.CREATE_STUDY),
            int(JournalOperation.DELETE_STUDY),
            int(JournalOperation.SET_STUDY_USER_ATTR),
            int(JournalOperation.SET_STUDY_SYSTEM_ATTR),
        }
        self._finished = {int(s) for s in TrialState if s.is_finished()}
        fd = self._flock.acquire()
        try:  # a torn last record from a worker that died mid-append is set aside
            journal.repair_fd(fd, file_path)
        finally:
            self._flock.release()

    @staticmethod
    def of(storage: BaseStorage) -> SyncOnFinishBackend | None:
        """The backend of ``storage`` if it is a smo-tune journal file, else ``None``."""
        backend = getattr(storage, "_backend", None)
        return backend if isinstance(backend, SyncOnFinishBackend) else None

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        """Append ``logs`` under the flock; ``fsync`` now, later (in a group commit) or
        not at all (records that neither finish a trial nor change the study)."""
        data = ("\n".join(json.dumps(r, separators=(",", ":")) for r in logs) + "\n").encode()
        study = any(r.get("op_code") in self._study_ops for r in logs)
        finishing = any(
            r.get("state") is not None and int(r["state"]) in self._finished for r in logs
        )
        fd = self._flock.acquire()
        try:
            journal.repair_fd(fd, self._file_path)  # never append onto a partial line
            view = memoryview(data)
            while view:  # O_APPEND: each write lands at the end of the file
                view = view[os.write(fd, view) :]
            if study or (finishing and self._deferred is None):
                os.fsync(fd)
            elif finishing:
                assert self._deferred is not None
                self._deferred += 1
        finally:
            self._flock.release()

    @contextlib.contextmanager
    def group_commit(self) -> Iterator[None]:
        """Defer the ``fsync`` of finishing records to one at the end of the block."""
        outer = self._deferred is not None
        if not outer:
            self._deferred = 0
        try:
            yield
        finally:
            if not outer:
                pending, self._deferred = self._deferred, None
                if pending:
                    fd = os.open(self._file_path, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)


def group_commit(storage: BaseStorage) -> AbstractContextManager[None]:
    """Context manager: one ``fsync`` for all trials finished inside it, when ``storage``
    is a smo-tune journal file (a no-op for other storages)."""
    backend = SyncOnFinishBackend.of(storage)
    return backend.group_commit() if backend is not None else contextlib.nullcontext()


def open_storage(
    spec: str | os.PathLike[str] | None, *, default: Path | None = None
) -> tuple[BaseStorage, str]:
    """Open an Optuna storage from ``--storage``.

    Parameters
    ----------
    spec : ``None`` (use ``default``), ``":memory:"``, an RDB URL (``scheme://...``) or a
        journal file path.
    default : journal file path used when ``spec`` is ``None``.

    Returns
    -------
    ``(storage, description)`` -- an ``optuna.storages.BaseStorage`` and the string to
    show the user (the path or URL).
    """
    if spec is None:
        if default is None:
            raise InputError("--storage: no storage given and no default path")
        spec = default
    spec = str(spec)
    if spec in (MEMORY, "memory"):
        return optuna.storages.InMemoryStorage(), MEMORY
    if "://" in spec:
        try:
            return _rdb_storage(spec), spec
        except Exception as exc:  # sqlalchemy raises many types; all mean "cannot open"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(
                f"--storage: cannot open database {spec!r} ({first}); valid: a journal file "
                "path, ':memory:' or an RDB URL such as sqlite:///study.db"
            ) from None
    path = Path(spec)
    journal.check(path)  # a file that is not a journal is refused before any write
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(SyncOnFinishBackend(str(path))), str(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(
            f"--storage: cannot open journal file {spec!r} ({type(exc).__name__}: {exc}); "
            "valid: a writable journal file path, ':memory:' or an RDB URL"
        ) from None


def _rdb_storage(url: str) -> optuna.storages.RDBStorage:
    """``RDBStorage(url)``; on PostgreSQL, under an advisory lock.

    Optuna creates its tables on first use; two workers doing that at the same moment on
    an empty PostgreSQL database race on the catalog (``UniqueViolation ...
    pg_type_typname_nsp_index``, a known PostgreSQL limit of concurrent ``CREATE
    TABLE``). A session-level ``pg_advisory_lock`` serialises the creation; the lock is
    released as soon as the tables exist.
    """
    if not url.split(":", 1)[0].startswith("postgresql"):
        return optuna.storages.RDBStorage(url)
    import sqlalchemy
    from sqlalchemy.pool import NullPool

    engine = sqlalchemy.create_engine(url, poolclass=NullPool)
    try:
        with engine.connect() as conn:
            conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"), {"k": SCHEMA_LOCK})
            try:
                return optuna.storages.RDBStorage(url)
            finally:
                conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": SCHEMA_LOCK})
    finally:
        engine.dispose()


@contextlib.contextmanager
def creation_lock(storage: BaseStorage, name: str) -> Iterator[None]:
    """Hold a lock, shared by every worker of ``storage``, while study ``name`` is
    created and its identity checked and recorded (:func:`tuning.study.open_study`).

    Without it two workers that start one study at the same moment with different
    settings could both find it empty, both record their own identity, and both run.
    A journal (and a SQLite file) uses an ``flock`` on ``<file>.lock`` (not the journal
    itself: its lock is taken again by every append); PostgreSQL a transaction-free
    session advisory lock keyed by the study name; in-memory storages are one process.
    """
    backend = SyncOnFinishBackend.of(storage)
    path: str | None = backend._file_path if backend is not None else None
    url = None
    if isinstance(storage, optuna.storages.RDBStorage):
        url = storage.engine.url
        if url.get_backend_name() == "sqlite" and url.database:
            path = url.database
    if path is not None:
        fd = os.open(f"{path}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # closing drops the flock
        return
    if url is not None and url.get_backend_name() == "postgresql":
        import hashlib

        import sqlalchemy

        key = int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big", signed=True)
        assert isinstance(storage, optuna.storages.RDBStorage)
        with storage.engine.connect() as conn:
            conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"), {"k": key})
            try:
                yield
            finally:
                conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": key})
        return
    yield
