"""Storages: the journal file (flock, fsync once per batch, Optuna's format), memory, RDB."""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
from pathlib import Path

import optuna
import pytest
from _tuning_synth import chicane_pair

from models.errors import InputError
from tuning.search import run_study
from tuning.storage import (
    FlockLock,
    HeldJournalStorage,
    SyncOnFinishBackend,
    group_commit,
    open_storage,
    signals_held,
)
from tuning.study import StudyConfig


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for many small studies."""
    return chicane_pair(duration=1.5)


def test_fsync_once_per_batch_and_study_record(tmp_path, small, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: calls.append(fd) or real(fd))
    cfg = StudyConfig(
        observer="sosmo", scenarios=tuple(small), storage=str(tmp_path / "j.log"), batch=10
    )
    run_study(cfg, 20, trajectories=small)
    lines = [json.loads(x) for x in (tmp_path / "j.log").read_text().splitlines()]
    study_ops = sum(r["op_code"] in (0, 1, 2, 3) for r in lines)
    finishing = sum(r["op_code"] == 6 and r["state"] in (1, 2, 3) for r in lines)
    assert finishing == 20
    # one fsync per study record and one per batch of 10 finished trials, none else
    assert len(calls) == study_ops + 2
    assert len(lines) > 20 * len(calls)
    # outside a group commit every finishing record is fsynced at once
    storage, _ = open_storage(str(tmp_path / "k.log"))
    study = optuna.create_study(storage=storage, directions=["minimize"])
    calls.clear()
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=3)
    assert len(calls) == 3


def test_journal_file_is_optunas_format_and_group_commit_nests(tmp_path):
    storage, where = open_storage(tmp_path / "sub" / "j.log")
    assert where == str(tmp_path / "sub" / "j.log")
    assert isinstance(SyncOnFinishBackend.of(storage), SyncOnFinishBackend)
    study = optuna.create_study(storage=storage, study_name="s", directions=["minimize"])
    with group_commit(storage), group_commit(storage):  # inner block: no commit of its own
        for x in (0.25, 0.5):
            study.enqueue_trial({"x": x})
            study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)
    plain = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(where))
    got = optuna.load_study(study_name="s", storage=plain)
    assert [t.value for t in got.trials] == [0.25, 0.5]
    # other storages: no backend, group_commit is a no-op
    mem, _ = open_storage(":memory:")
    assert SyncOnFinishBackend.of(mem) is None
    with group_commit(mem):
        pass


def test_flock_is_exclusive_and_released(tmp_path):
    import fcntl

    path = str(tmp_path / "j.log")
    lock = FlockLock(path)
    fd = lock.acquire()
    other = os.open(path, os.O_RDONLY)
    try:
        with pytest.raises(BlockingIOError):  # a second open file cannot take it
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lock.release()
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free once released
    finally:
        os.close(other)
    assert lock.fd is None and fd >= 0
    with pytest.raises(RuntimeError, match="released without being held"):
        lock.release()


def test_storages(tmp_path):
    s, where = open_storage(":memory:")
    assert where == ":memory:" and isinstance(s, optuna.storages.InMemoryStorage)
    s, where = open_storage(f"sqlite:///{tmp_path / 'x.db'}")
    assert isinstance(s, optuna.storages.RDBStorage)
    with pytest.raises(InputError, match="cannot open database 'nosuch://x'.*valid: a journal"):
        open_storage("nosuch://x")
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot open journal file"):
        open_storage(str(tmp_path / "file" / "j.log"))
    bad = tmp_path / "garbage.log"
    bad.write_text("this is not a journal\n{also not\n")
    with pytest.raises(InputError, match="exists and is not an Optuna journal"):
        open_storage(str(bad))
    assert bad.read_text() == "this is not a journal\n{also not\n"  # not a byte written
    with pytest.raises(InputError, match="no storage given and no default path"):
        open_storage(None)
    s, where = open_storage(None, default=tmp_path / "d.log")
    assert where == str(tmp_path / "d.log") and SyncOnFinishBackend.of(s) is not None


# -- URLs: passwords masked, a PostgreSQL server that never answers ----------------------
ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture()
def silent_server():
    """A TCP server on 127.0.0.1 (loopback only) that accepts connections and never
    answers; yields ``(port, connections accepted so far)``."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                conns.append(srv.accept()[0])
            except OSError:  # shut down
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield srv.getsockname()[1], conns
    finally:
        srv.shutdown(socket.SHUT_RDWR)  # wakes the accept
        srv.close()
        for c in conns:
            c.close()


def test_mask_url():
    from tuning.storage import mask_url

    assert mask_url("postgresql://user:secret@host/db") == "postgresql://user:***@host/db"
    assert (
        mask_url("postgresql+psycopg2://u:p%40ss@h:5432/d?sslmode=require")
        == "postgresql+psycopg2://u:***@h:5432/d?sslmode=require"
    )
    assert "secret" not in mask_url("postgresql://u@h/d?password=secret&sslmode=require")
    for plain in ("sqlite:///x.db", ":memory:", "/tmp/j.log", "postgresql://u@h/d"):
        assert mask_url(plain) == plain


def test_a_database_that_cannot_be_opened_is_named_with_its_password_masked():
    pytest.importorskip("psycopg2")
    port = _free_port()  # nothing listens: refused at once
    with pytest.raises(InputError) as err:
        open_storage(f"postgresql+psycopg2://user:secret@127.0.0.1:{port}/db")
    msg = str(err.value)
    assert f"cannot open database 'postgresql+psycopg2://user:***@127.0.0.1:{port}/db'" in msg
    assert "secret" not in msg and "\n" not in msg


def test_a_postgresql_server_that_never_answers_is_given_up(silent_server, monkeypatch):
    pytest.importorskip("psycopg2")
    from tuning import rdb

    port, conns = silent_server
    monkeypatch.setattr(rdb, "CONNECT_TIMEOUT", 0.5)  # 10 s in use
    got: dict[str, str] = {}

    def connect() -> None:
        try:
            open_storage(f"postgresql+psycopg2://u:secret@127.0.0.1:{port}/db")
        except InputError as exc:
            got["error"] = str(exc)

    t = threading.Thread(target=connect, daemon=True)
    t.start()
    t.join(timeout=20)  # bounded: the old code waited forever
    assert not t.is_alive(), "open_storage still waits for a server that never answers"
    assert conns, "the client never connected"
    assert "no answer from the server to the connection in 0.5 s" in got["error"]
    assert "u:***@127.0.0.1" in got["error"] and "secret" not in got["error"]


#: the CLI with SIGINT's default Python handler even if this process ignores SIGINT
_CLI = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler);"
    "from studies.cli import main; sys.exit(main(sys.argv[1:]))"
)


def test_sigterm_and_sigint_end_a_tune_waiting_on_a_silent_postgresql_server(
    silent_server, tmp_path
):
    """Two ``smo-tune tune`` processes connecting to a server that never answers: SIGTERM
    ends one with exit 143, SIGINT the other with 130, each with one line, at once (not
    after the connect timeout), and neither has written its --out."""
    pytest.importorskip("psycopg2")
    import signal
    import subprocess
    import sys
    import time

    port, conns = silent_server
    scen = tmp_path / "s.npz"
    next(iter(chicane_pair(duration=0.5).values())).save(scen)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SMO_TUNE_CACHE": str(tmp_path / "cache")}
    sigs = {signal.SIGTERM: (143, "terminated (SIGTERM)"), signal.SIGINT: (130, "interrupted")}
    procs = {
        sig: subprocess.Popen(
            [sys.executable, "-c", _CLI, "tune", "-q", "--observer", "sosmo"]
            + ["--scenarios", str(scen), "--trials", "3", "--no-baseline"]
            + ["--test-suite", "none", "--out", str(tmp_path / f"o{int(sig)}")]
            + ["--storage", f"postgresql+psycopg2://u:secret@127.0.0.1:{port}/db"],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        for sig in sigs
    }
    try:
        deadline = time.monotonic() + 60  # both import and connect (2 cores, shared)
        while len(conns) < 2 and time.monotonic() < deadline:
            assert all(p.poll() is None for p in procs.values()), [
                p.stderr.read() for p in procs.values() if p.poll() is not None
            ]
            time.sleep(0.05)
        assert len(conns) == 2, "the workers never connected"
        for sig, p in procs.items():
            p.send_signal(sig)
        for sig, p in procs.items():
            code, words = sigs[sig]
            assert p.wait(timeout=5) == code  # the connect timeout is 10 s
            lines = p.stderr.read().strip().splitlines()
            assert len(lines) == 1 and words in lines[0], lines
            assert not (tmp_path / f"o{int(sig)}").exists()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()


# -- the private Optuna pieces SyncOnFinishBackend relies on ---------------------------------
WRITTEN_FOR = "5.1"  # the Optuna version tuning.storage.SyncOnFinishBackend was written for


def _pinned(what, got, want):
    """Fail loudly, naming the Optuna version the backend was written for."""
    assert got == want, (
        f"tuning.storage.SyncOnFinishBackend was written for Optuna {WRITTEN_FOR} and relies "
        f"on {what}, which changed in the installed Optuna {optuna.__version__}: got "
        f"{got!r}, expected {want!r}; review SyncOnFinishBackend (append_logs, of) and "
        "tuning.storage.creation_lock before using this Optuna"
    )


def test_the_private_optuna_pieces_of_the_journal_backend_are_those_of_optuna_5_1(tmp_path):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.storages.journal._storage import JournalOperation
    from optuna.trial import TrialState

    _pinned("the Optuna major version", optuna.__version__.split(".")[0], WRITTEN_FOR[0])
    _pinned(
        "the codes and names of optuna.storages.journal._storage.JournalOperation",
        {m.name: int(m) for m in JournalOperation},
        {
            "CREATE_STUDY": 0,
            "DELETE_STUDY": 1,
            "SET_STUDY_USER_ATTR": 2,
            "SET_STUDY_SYSTEM_ATTR": 3,
            "CREATE_TRIAL": 4,
            "SET_TRIAL_PARAM": 5,
            "SET_TRIAL_STATE_VALUES": 6,
            "SET_TRIAL_INTERMEDIATE_VALUE": 7,
            "SET_TRIAL_USER_ATTR": 8,
            "SET_TRIAL_SYSTEM_ATTR": 9,
            "DISCARD_TRIALS": 10,
        },
    )
    from tuning.journal import OP_CODES

    _pinned(
        "the op codes tuning.journal.check accepts (OP_CODES)",
        OP_CODES,
        frozenset(int(m) for m in JournalOperation),
    )
    _pinned(
        "the int values of TrialState in the journal's 'state' key",
        {s.name: int(s) for s in TrialState},
        {"RUNNING": 0, "COMPLETE": 1, "PRUNED": 2, "FAIL": 3, "WAITING": 4},
    )
    handed: list[dict] = []

    class Recording(SyncOnFinishBackend):
        def append_logs(self, logs):
            handed.extend(logs)
            super().append_logs(logs)

    path = tmp_path / "journal.log"
    backend = Recording(str(path))
    _pinned("JournalFileBackend._file_path", backend._file_path, str(path))
    storage = JournalStorage(backend)
    _pinned("JournalStorage._backend (SyncOnFinishBackend.of)", storage._backend, backend)
    assert SyncOnFinishBackend.of(storage) is backend
    study = optuna.create_study(storage=storage, study_name="pin")
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)
    _pinned(
        "the record keys JournalStorage hands to append_logs ('op_code', 'state')",
        [(r.get("op_code"), r.get("state")) for r in handed if "state" in r],
        [(int(JournalOperation.SET_TRIAL_STATE_VALUES), int(TrialState.COMPLETE))],
    )
    _pinned(
        "the op_code of the study record",
        handed[0]["op_code"],
        int(JournalOperation.CREATE_STUDY),
    )
    # what the backend wrote, Optuna's own reader reads back
    back = optuna.load_study(
        study_name="pin", storage=JournalStorage(JournalFileBackend(str(path)))
    )
    assert [t.state for t in back.trials] == [TrialState.COMPLETE]


def test_signals_held_runs_the_handler_when_the_outermost_block_ends():
    """Ctrl-C inside the block runs its handler when the block ends, also with another
    thread the kernel can hand the signal to (where ``pthread_sigmask`` fails); outside
    a block the handler is the caller's own and runs at once."""
    ran: list[str] = []

    def handler(signum, frame):
        ran.append("handler")
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    other = threading.Thread(target=time.sleep, args=(0.3,))
    other.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            with signals_held():
                with signals_held():
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.05)  # an unheld handler would have run by now
                    ran.append("inner")
                ran.append("outer")
        assert ran == ["inner", "outer", "handler"]
        assert signal.getsignal(signal.SIGINT) is handler
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        assert ran == ["inner", "outer", "handler", "handler"]
    finally:
        signal.signal(signal.SIGINT, previous)
        other.join()


def test_every_journal_write_and_replay_runs_with_signals_held(tmp_path, monkeypatch):
    """Pins Optuna 5.1's ``JournalStorage._thread_lock`` around each record's write and
    replay, which :class:`HeldJournalStorage` holds signals with."""
    from optuna.storages.journal._storage import JournalStorageReplayResult

    from tuning import storage as storage_mod

    depths: list[tuple[str, int]] = []
    replay = JournalStorageReplayResult.apply_logs

    def apply_logs(self, logs):
        for log in logs:
            depths.append(("replay", storage_mod._HOLD.depth))
            replay(self, [log])

    monkeypatch.setattr(JournalStorageReplayResult, "apply_logs", apply_logs)

    class Recording(SyncOnFinishBackend):
        def append_logs(self, logs):
            depths.append(("write", storage_mod._HOLD.depth))
            super().append_logs(logs)

    storage = HeldJournalStorage(Recording(str(tmp_path / "journal.log")))
    depths.clear()  # the replay of an existing file when it is opened is not held
    study = optuna.create_study(storage=storage, study_name="held")
    study.enqueue_trial({"x": 0.5})
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=2)
    assert {w for w, _ in depths} == {"write", "replay"}
    assert all(d == 1 for _, d in depths), depths
    assert storage_mod._HOLD.depth == 0
