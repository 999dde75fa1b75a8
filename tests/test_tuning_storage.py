"""Storages: the journal file (flock, fsync once per batch, Optuna's format), memory, RDB."""

from __future__ import annotations

import json
import os

import optuna
import pytest
from _tuning_synth import chicane_pair

from models.errors import InputError
from tuning.search import run_study
from tuning.storage import FlockLock, SyncOnFinishBackend, group_commit, open_storage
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
