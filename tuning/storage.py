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
  Each operation of the journal storage (a record's write and its replay into this
  process's view, or a replay alone) runs with SIGINT and SIGTERM held
  (:class:`HeldJournalStorage`): Optuna counts a record as read before it applies it, and
  a signal in between left a trial RUNNING in the file but missing from the process's
  view, where the clean-up that fails a worker's unfinished trials could not see it. A
  Ctrl-C waits for the operation at most (with the flock another worker may hold).
* ``:memory:`` -- in-memory (tests, throw-away runs);
* any Optuna RDB URL (``sqlite:///x.db``, ``postgresql://...``): workers on many machines.

A URL is shown, logged and recorded only with its password masked; a PostgreSQL server
gets timeouts, one deadline for the whole run and one error line (:mod:`tuning.rdb`).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import signal
import threading
from collections.abc import Callable, Iterator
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
from .rdb import cleanup_deadline as cleanup_deadline  # re-exported: tuning.search
from .rdb import mask_url, rdb_storage, signal_held, url_password
from .rdb import storage_errors as storage_errors  # re-exported: tuning.tune

MEMORY = ":memory:"
#: the signals :func:`signals_held` holds
HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _Deferring:
    """Installed in place of a Python signal handler by :func:`signals_held`: calls it at
    once outside a held block and, inside one, when the outermost block ends."""

    def __init__(self, handler: Callable[[int, Any], Any]) -> None:
        self.handler = handler

    def __call__(self, signum: int, frame: Any) -> None:
        if _HOLD.depth:
            if _HOLD.pending is None:  # the first signal is the one that is run
                _HOLD.pending = (self.handler, signum, frame)
                signal_held(True)  # a PostgreSQL wait in the block ends now
            return
        self.handler(signum, frame)


class _SignalHold:
    """The main thread's held blocks (a nesting depth) and the signal that came in one."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: tuple[Callable[[int, Any], Any], int, Any] | None = None

    def __enter__(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # handlers run in the main thread only: nothing to hold here
        if not self.depth:
            for sig in HELD_SIGNALS:
                handler = signal.getsignal(sig)
                if callable(handler) and not isinstance(handler, _Deferring):
                    signal.signal(sig, _Deferring(handler))
        self.depth += 1

    def __exit__(self, *exc: object) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        self.depth -= 1
        if self.depth:
            return
        pending, self.pending = self.pending, None
        signal_held(False)
        for sig in HELD_SIGNALS:  # a wrapper a signal leaves here is harmless: depth is 0
            handler = signal.getsignal(sig)
            if isinstance(handler, _Deferring):
                signal.signal(sig, handler.handler)
        if pending is not None:
            handler, signum, frame = pending
            handler(signum, frame)  # raises KeyboardInterrupt (Terminated) here, after the block


_HOLD = _SignalHold()


def signals_held() -> AbstractContextManager[None]:
    """Context manager: SIGINT and SIGTERM whose handler is a Python function (Ctrl-C's
    ``KeyboardInterrupt``, ``smo-tune``'s ``Terminated``) run when the outermost such block
    of the main thread ends, not inside it, so a block of storage calls completes or
    raises before it starts. Signals left to the OS (``SIG_DFL``) are not held.

    The outermost block puts a wrapper in the handler's place and puts the handler back
    when it ends (a handler installed inside the block is left as it is). In other
    threads the block holds nothing. ``signal.pthread_sigmask`` cannot do this: it blocks
    the signal for the calling thread only, the kernel then delivers it to another thread
    (numpy's OpenBLAS threads exist from its import on), and Python runs the handler in
    the main thread at once all the same.
    """
    return _HOLD


class _HeldLock:
    """``JournalStorage._thread_lock`` taken inside :func:`signals_held`: each storage
    operation (``_write_log`` and ``_sync_with_backend`` run under it) is whole."""

    def __init__(self, lock: Any) -> None:
        self._lock = lock

    def __enter__(self) -> None:
        _HOLD.__enter__()
        try:
            self._lock.acquire()
        except BaseException:
            _HOLD.__exit__()
            raise

    def __exit__(self, *exc: object) -> None:
        self._lock.release()
        _HOLD.__exit__()


class HeldJournalStorage(JournalStorage):
    """Optuna's :class:`~optuna.storages.JournalStorage` whose operations run with SIGINT
    and SIGTERM held (:func:`signals_held`, the module docstring). Relies on the private
    ``_thread_lock`` that every method of Optuna 5.1's ``JournalStorage`` takes around
    its write and replay."""

    def __init__(self, log_storage: Any) -> None:
        super().__init__(log_storage)
        self._thread_lock = _HeldLock(self._thread_lock)  # type: ignore[assignment]  # a lock too

    def __setstate__(self, state: dict[Any, Any]) -> None:
        super().__setstate__(state)
        self._thread_lock = _HeldLock(self._thread_lock)  # type: ignore[assignment]  # a lock too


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
    show the user (the path, or the URL with its password masked: :func:`mask_url`).

    Raises
    ------
    InputError
        A database that cannot be opened (within :data:`CONNECT_TIMEOUT` for
        PostgreSQL), or a path that is not a journal (:func:`tuning.journal.check`).
    """
    if spec is None:
        if default is None:
            raise InputError("--storage: no storage given and no default path")
        spec = default
    spec = str(spec)
    if spec in (MEMORY, "memory"):
        return optuna.storages.InMemoryStorage(), MEMORY
    if "://" in spec:
        shown = mask_url(spec)
        try:
            return rdb_storage(spec), shown
        except Exception as exc:  # sqlalchemy raises many types; all mean "cannot open"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            first = re.sub(r"^\([\w.]+\) ", "", first)  # sqlalchemy's "(psycopg2.X) " prefix
            password = url_password(spec)
            if password:
                first = first.replace(password, "***")
            raise InputError(
                f"--storage: cannot open database {shown!r} ({first}); valid: a journal file "
                "path, ':memory:' or an RDB URL such as sqlite:///study.db"
            ) from None
    path = Path(spec)
    journal.check(path)  # not a regular file, or not a journal: refused before any open
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        backend = SyncOnFinishBackend(str(path))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(
            f"--storage: cannot open journal file {spec!r} ({type(exc).__name__}: {exc}); "
            "valid: a writable journal file path, ':memory:' or an RDB URL"
        ) from None
    try:
        return HeldJournalStorage(backend), str(path)
    except Exception as exc:  # Optuna's replay of records it cannot apply (KeyError, ...)
        raise InputError(
            f"--storage: {spec!r} is not a journal Optuna can replay ({type(exc).__name__}: "
            f"{exc}); valid: a journal written by smo-tune or Optuna, or a new path"
        ) from None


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
        import sqlalchemy  # lazy: startup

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
