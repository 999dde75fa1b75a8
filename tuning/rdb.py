"""An RDB URL as a study's storage (``sqlite:///x.db``, ``postgresql://...``): the password
masked, PostgreSQL's timeouts, one deadline for the whole run, one error line.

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
import importlib.util
import logging
import math
import os
import re
import select
import time
from collections.abc import Iterator
from typing import Any

import optuna

from models.errors import InputError, RunFailed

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
    held: bool = False  # a signal waits for a held block (tuning.storage.signals_held) to end
    first: BaseException | None = None  # the failure that started the end


_DEADLINE = _Deadline()


def signal_held(on: bool) -> None:
    """``on``: a SIGINT / SIGTERM came inside a held block of :func:`tuning.storage.
    signals_held`; every PostgreSQL wait ends at once (within 50 ms), so the block ends and
    the signal is answered instead of waiting out a stalled server. ``off`` when the
    outermost block has ended."""
    _DEADLINE.held = on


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
        password = url_password(str(spec)) if spec is not None else None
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


def url_password(url: str) -> str | None:
    try:
        from sqlalchemy.engine import make_url  # lazy: startup

        return make_url(url).password or None
    except Exception:
        return None


def rdb_storage(url: str) -> optuna.storages.RDBStorage:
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
    :data:`STATEMENT_TIMEOUT`); then ``psycopg2.OperationalError``. A signal held by
    :func:`tuning.storage.signals_held` ends the wait too (:func:`signal_held`).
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
        if _DEADLINE.held:  # end the held block now: its signal (Ctrl-C) is answered then
            raise psycopg2.OperationalError("interrupted while waiting for the server")
        left = deadline - time.monotonic()
        if left <= 0:
            what = "a statement" if connected else "the connection"
            err = psycopg2.OperationalError(f"no answer from the server to {what} in {limit:.3g} s")
            _fail_soon(err)
            raise err
        select.select(*rw, [], min(left, 0.05))  # a slice: a held signal is seen within it
