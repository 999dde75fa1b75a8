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

A URL is shown, logged and recorded only with its password masked (:func:`mask_url`:
``postgresql://user:***@host/db``); the real URL is used only to connect. A PostgreSQL
server is given :data:`CONNECT_TIMEOUT` (10 s) to complete a connection and
:data:`STATEMENT_TIMEOUT` (60 s, set on the server; ``$SMO_TUNE_STATEMENT_TIMEOUT``
overrides it) for each statement; with psycopg2 the waiting happens in Python
(:func:`_wait`), so a server that accepts and never answers ends in one error line within
10 s, and SIGINT / SIGTERM are answered at once. TCP keepalives (and libpq's
``tcp_user_timeout``) detect a peer that vanished mid-run.

One deadline for the whole run: a statement that fails (a table another client locks, a
connection on which no byte flows) ends the run; whatever Optuna retries after it, and the
clean-up, end within :data:`CLEANUP_TIMEOUT` (0.5 s) of that failure, so a stalled server
costs one statement timeout, not one per statement. The clean-up after a Ctrl-C or a
failure (failing this worker's unfinished trials, :func:`cleanup_deadline`) gives each
statement :data:`CLEANUP_TIMEOUT` and stops at the first that fails, so Ctrl-C returns
within a second; trials it could not fail are failed by the next run
(:func:`tuning.study.fail_dead_trials`).
:func:`storage_errors` turns the failure into one :class:`~models.errors.RunFailed` line
naming the storage, password masked (exit code 1).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.util
import json
import logging
import math
import os
import re
import select
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import BaseStorage, JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.storages.journal._storage import JournalOperation  # private: SyncOnFinishBackend
from optuna.trial import TrialState

from models.errors import InputError, RunFailed

from . import journal

MEMORY = ":memory:"
#: key of the PostgreSQL advisory lock held while Optuna creates its tables
SCHEMA_LOCK = 0x5D0_7E5E
#: [s] a PostgreSQL connection not completed within this is given up
CONNECT_TIMEOUT = 10.0
#: [s] longest PostgreSQL statement (server side); a connected server that does not
#: answer within this plus 5 s is given up (client side)
STATEMENT_TIMEOUT = 60.0
#: [s] longest wait of a clean-up statement, and of anything after a failed statement
CLEANUP_TIMEOUT = 0.5


def statement_timeout() -> float:
    """:data:`STATEMENT_TIMEOUT`, or ``$SMO_TUNE_STATEMENT_TIMEOUT`` [s] when it is set."""
    text = os.environ.get("SMO_TUNE_STATEMENT_TIMEOUT")
    if text is None:
        return STATEMENT_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 1.0 <= value <= 86400.0:
        raise InputError(
            f"$SMO_TUNE_STATEMENT_TIMEOUT must be a number of seconds in [1, 86400], got {text!r}"
        )
    return value


class _Deadline:
    """The monotonic time by which every RDB wait of this process must end (None: none),
    how many :func:`storage_errors` blocks (runs) and :func:`cleanup_deadline` blocks are
    open."""

    at: float | None = None
    runs: int = 0
    cleanups: int = 0
    first: BaseException | None = None  # the failure that started the end


_DEADLINE = _Deadline()


def _on_error(context: Any) -> None:
    """SQLAlchemy ``handle_error`` hook of a PostgreSQL storage: :func:`_fail_soon`."""
    _fail_soon(context.original_exception)


def _fail_soon(exc: BaseException) -> None:
    """A storage operation failed with ``exc``: every later wait of the run ends within
    :data:`CLEANUP_TIMEOUT` (until :func:`storage_errors` ends), which reports ``exc``."""
    if not _DEADLINE.runs:
        return  # outside a run (an API call): the caller decides what comes next
    if _DEADLINE.first is None:
        _DEADLINE.first = exc
    end = time.monotonic() + CLEANUP_TIMEOUT
    _DEADLINE.at = end if _DEADLINE.at is None else min(_DEADLINE.at, end)


class _QuietFallback(logging.Filter):
    """Drops Optuna's "Caught an error from sqlalchemy ... Falling back" warning: the
    failure it retries is reported in one line by :func:`storage_errors`."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "Falling back to a slower alternative" not in record.getMessage()


@contextlib.contextmanager
def cleanup_deadline() -> Iterator[None]:
    """Context manager: every PostgreSQL wait inside it ends within
    :data:`CLEANUP_TIMEOUT` (the module docstring)."""
    _DEADLINE.cleanups += 1
    try:
        yield
    finally:
        _DEADLINE.cleanups -= 1


@contextlib.contextmanager
def storage_errors(spec: str | os.PathLike[str] | None) -> Iterator[None]:
    """Context manager: a storage that fails inside it (Optuna's
    ``StorageInternalError``, an SQLAlchemy or driver error) becomes one
    :class:`~models.errors.RunFailed` line naming the storage ``spec`` (password masked)
    and the cause; other exceptions pass unchanged."""
    before = _DEADLINE.at, _DEADLINE.first
    _DEADLINE.runs += 1
    try:
        yield
    except (InputError, RunFailed):
        raise
    except Exception as exc:
        cause = _storage_cause(exc)
        if cause is None:
            raise
        cause = _DEADLINE.first or cause  # what failed first, not the retries cut short
        shown = mask_url(str(spec)) if spec is not None else "the default journal"
        first = (str(cause).strip().splitlines() or [type(cause).__name__])[0]
        first = re.sub(r"^\([\w.]+\) ", "", first)  # sqlalchemy's "(psycopg2.X) " prefix
        password = _password(str(spec)) if spec is not None else None
        if password:
            first = first.replace(password, "***")
        raise RunFailed(
            f"storage {shown!r} failed: {first}; the trials finished before are kept in it: "
            "rerun the same command to resume"
        ) from None
    finally:
        _DEADLINE.runs -= 1
        _DEADLINE.at, _DEADLINE.first = before  # the run is over: so is its deadline


def _storage_cause(exc: BaseException) -> BaseException | None:
    """The innermost storage error behind ``exc`` (the driver's, else SQLAlchemy's or
    Optuna's), or None if ``exc`` is not a storage error."""
    found = None
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        module = type(e).__module__.split(".")[0]
        if module in ("sqlalchemy", "psycopg2", "psycopg") or isinstance(
            e, optuna.exceptions.StorageInternalError
        ):
            found = e
        e = e.__cause__ or e.__context__
    return found


def mask_url(spec: str) -> str:
    """``spec`` as it may be shown and stored: a URL's password (in its user part or a
    ``password=`` query item) replaced by ``***``; paths and ``:memory:`` unchanged."""
    if "://" not in spec:
        return spec
    try:
        from sqlalchemy.engine import make_url  # lazy: startup

        shown = make_url(spec).render_as_string(hide_password=True)
    except Exception:  # not parseable: mask ``user:password@`` by hand
        shown = re.sub(r"^([^/]*//[^/@:]*:)[^@]*@", r"\1***@", spec)
    return re.sub(r"([?&]password=)[^&]*", r"\1***", shown)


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
            return _rdb_storage(spec), shown
        except Exception as exc:  # sqlalchemy raises many types; all mean "cannot open"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            first = re.sub(r"^\([\w.]+\) ", "", first)  # sqlalchemy's "(psycopg2.X) " prefix
            password = _password(spec)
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


def _password(url: str) -> str | None:
    try:
        from sqlalchemy.engine import make_url  # lazy: startup

        return make_url(url).password or None
    except Exception:
        return None


def _rdb_storage(url: str) -> optuna.storages.RDBStorage:
    """``RDBStorage(url)``; on PostgreSQL with timeouts and under an advisory lock.

    Optuna creates its tables on first use; two workers doing that at the same moment on
    an empty PostgreSQL database race on the catalog (``UniqueViolation ...
    pg_type_typname_nsp_index``, a known PostgreSQL limit of concurrent ``CREATE
    TABLE``). A session-level ``pg_advisory_lock`` serialises the creation; the lock is
    released as soon as the tables exist. The connections get :func:`_pg_connect_args`
    (the timeouts of the module docstring).
    """
    import sqlalchemy  # lazy: startup
    from sqlalchemy.engine import make_url  # lazy: startup

    rdb_log = logging.getLogger("optuna.storages._rdb.storage")
    if not any(isinstance(f, _QuietFallback) for f in rdb_log.filters):
        rdb_log.addFilter(_QuietFallback())
    parsed = make_url(url)
    if parsed.get_backend_name() != "postgresql":
        return optuna.storages.RDBStorage(url)
    if parsed.drivername == "postgresql" and not _importable("psycopg"):
        # SQLAlchemy 2.1 defaults to psycopg 3; the [test] extra installs psycopg2
        url = parsed.set(drivername="postgresql+psycopg2").render_as_string(hide_password=False)
    from sqlalchemy.pool import NullPool  # lazy: startup

    kw = {"connect_args": _pg_connect_args(make_url(url))}
    engine = sqlalchemy.create_engine(url, poolclass=NullPool, **kw)
    try:
        with engine.connect() as conn:
            conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"), {"k": SCHEMA_LOCK})
            try:
                storage = optuna.storages.RDBStorage(url, engine_kwargs=kw)
                # any failed statement (a server-side timeout included) starts the end
                sqlalchemy.event.listen(storage.engine, "handle_error", _on_error)
                return storage
            finally:
                conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": SCHEMA_LOCK})
    finally:
        engine.dispose()


def _importable(module: str) -> bool:

    return importlib.util.find_spec(module) is not None


def _pg_connect_args(url: Any) -> dict[str, Any]:
    """libpq settings of a PostgreSQL connection (psycopg2 or psycopg): connect timeout,
    server-side statement timeout, TCP keepalives and ``tcp_user_timeout``; with psycopg2
    the :func:`_wait` callback is installed (it bounds every wait, and lets signals in)."""
    driver = url.get_driver_name()
    if driver not in ("psycopg2", "psycopg"):
        return {}  # another driver: its own options
    args: dict[str, Any] = {
        "connect_timeout": max(2, round(CONNECT_TIMEOUT)),  # libpq's minimum is 2 s
        "keepalives": 1,
        "keepalives_idle": 5,
        "keepalives_interval": 2,
        "keepalives_count": 3,
    }
    if "options" not in url.query:
        args["options"] = f"-c statement_timeout={int(statement_timeout() * 1000)}"
    if driver == "psycopg2":
        import psycopg2.extensions  # lazy: optional

        if psycopg2.extensions.libpq_version() >= 120000:  # tcp_user_timeout: libpq 12
            args["tcp_user_timeout"] = max(1000, int(CONNECT_TIMEOUT * 1000))
        psycopg2.extensions.set_wait_callback(_wait)
    return args


def _wait(conn: Any) -> None:
    """psycopg2 wait callback: ``select`` in Python until ``conn`` is ready.

    libpq's own blocking wait retries through signals, so a server that accepts and never
    answers would hold SIGINT / SIGTERM until the timeout; here a signal's handler runs at
    once. A connection gets :data:`CONNECT_TIMEOUT` to complete, a statement
    :data:`STATEMENT_TIMEOUT` + 5 s to be answered (the server cancels it at
    :data:`STATEMENT_TIMEOUT`); then ``psycopg2.OperationalError``.
    """
    import psycopg2  # lazy: optional
    import psycopg2.extensions as ext  # lazy: optional

    connected = conn.status in (ext.STATUS_READY, ext.STATUS_BEGIN, ext.STATUS_PREPARED)
    limit = statement_timeout() + 5.0 if connected else CONNECT_TIMEOUT
    if _DEADLINE.cleanups:
        limit = min(limit, CLEANUP_TIMEOUT)
    deadline = time.monotonic() + limit
    if _DEADLINE.at is not None and _DEADLINE.at < deadline:  # after a failed statement
        deadline, limit = _DEADLINE.at, max(0.0, _DEADLINE.at - time.monotonic())
    while True:
        try:
            state = conn.poll()
        except psycopg2.Error as exc:  # the link broke: the run is failing, whatever
            _fail_soon(exc)  # Optuna retries gets CLEANUP_TIMEOUT
            raise
        if state == ext.POLL_OK:
            return
        fd = conn.fileno()
        rw = ([fd], []) if state == ext.POLL_READ else ([], [fd])
        left = deadline - time.monotonic()
        if left <= 0:
            what = "a statement" if connected else "the connection"
            err = psycopg2.OperationalError(f"no answer from the server to {what} in {limit:.3g} s")
            _fail_soon(err)
            raise err
        select.select(*rw, [], left)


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
