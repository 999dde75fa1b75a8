"""Journal integrity: torn trailing records are set aside, foreign files refused unwritten."""

from __future__ import annotations

import os

import optuna
import pytest
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend

from models.errors import InputError
from tuning import journal

optuna.logging.set_verbosity(optuna.logging.ERROR)


def _make_journal(path, n=4):
    storage = JournalStorage(JournalFileBackend(str(path)))
    study = optuna.create_study(storage=storage, study_name="s", directions=["minimize"])
    for i in range(n):
        study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)
    return path.read_bytes()


def _complete(path):
    storage = JournalStorage(JournalFileBackend(str(path)))
    study = optuna.load_study(study_name="s", storage=storage)
    return [t.number for t in study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))]


def test_torn_tail_at_every_offset_of_the_last_two_records_keeps_every_complete_trial(
    tmp_path,
):
    whole = _make_journal(tmp_path / "full.log")
    lines = whole.split(b"\n")[:-1]
    start_second_last = len(whole) - len(lines[-1]) - len(lines[-2]) - 2
    full_complete = set(_complete(tmp_path / "full.log"))
    assert len(full_complete) == 4
    for cut in range(start_second_last + 1, len(whole)):
        p = tmp_path / f"j{cut}.log"
        p.write_bytes(whole[:cut])
        journal.check(p)  # a torn journal is not refused
        rep = journal.repair(p)
        data = p.read_bytes()
        assert data.endswith(b"\n") and whole.startswith(data)
        kept_records = data.count(b"\n")
        if whole[cut - 1 : cut] == b"\n":
            assert rep is None
        else:
            assert rep is not None and rep.torn == cut - len(data)
            assert journal.torn_path(p).read_bytes() == whole[len(data) : cut]
        # every trial whose finishing record survived whole is still COMPLETE
        expect = set(_complete_from_records(lines[:kept_records]))
        assert set(_complete(p)) == expect
        assert expect >= full_complete - {max(full_complete)}  # at most the last trial lost


def _complete_from_records(records):
    """Trial numbers with a COMPLETE state record, read independently of Optuna's replay."""
    import json

    # op_code 6 is SET_TRIAL_STATE_VALUES; state 1 is COMPLETE
    return [
        r["trial_id"] for r in map(json.loads, records) if r["op_code"] == 6 and r["state"] == 1
    ]


def test_a_repair_never_loses_an_earlier_fragment(tmp_path):
    p = tmp_path / "j.log"
    p.write_bytes(b'{"op_code": 0}\n{"op_co')
    journal.repair(p)
    p.write_bytes(p.read_bytes() + b'{"op_code": 1, "x"')
    journal.repair(p)
    assert journal.torn_path(p).read_bytes() == b'{"op_co{"op_code": 1, "x"'
    assert p.read_bytes() == b'{"op_code": 0}\n'


#: the first record of a real journal (what Optuna writes when it creates a study)
FIRST = b'{"op_code":0,"worker_id":"w-1","study_name":"s","directions":[1]}\n'
TRIAL = b'{"op_code":4,"worker_id":"w-1","study_id":0,"datetime_start":"2026-01-01T00:00:00"}\n'


@pytest.mark.parametrize(
    "content, words",
    [
        (b"hello world\nthis is my notes file\n", "not an Optuna journal"),
        (b"plain text without newline", "not an Optuna journal"),
        (b'[1, 2, 3]\n{"op_code": 0}\n', "not an Optuna journal"),
        (FIRST + b'{"op_code": 4, "x": \n' + TRIAL, "corrupt at line 2 of 3"),
        (FIRST + b'{"op_code": 42, "worker_id": "w"}\n' + TRIAL, "corrupt at line 2 of 3"),
        # a user's one-line JSON file, with and without its newline
        (b'{"a": 1}', "not an Optuna journal"),
        (b'{"a": 1}\n', "not an Optuna journal"),
        # JSON lines with op_code keys that are not journal records (Optuna's replay of
        # these fails with "Should not reach" or KeyError)
        (b'{"op_code": 99, "x": 1}\n{"op_code": "z"}\n', "not an Optuna journal"),
        (b'{"op_code": 0}\n', "not an Optuna journal"),
        (b'{"op_code": 0, "worker_id": "w"}\n' + TRIAL, "not an Optuna journal"),
        (TRIAL + FIRST, "not an Optuna journal"),  # records, but none creating the study
        # one whole JSON line with an op_code and no newline: not a torn journal
        (b'{"op_code": 1, "a": 1}', "not an Optuna journal"),
        (b'{"op_code": 0}', "not an Optuna journal"),
    ],
)
def test_foreign_or_corrupt_files_are_refused_without_writing_a_byte(tmp_path, content, words):
    p = tmp_path / "notes.txt"
    p.write_bytes(content)
    before = os.stat(p)
    with pytest.raises(InputError, match=words):
        journal.check(p)
    assert p.read_bytes() == content and os.stat(p).st_mtime_ns == before.st_mtime_ns
    assert not journal.torn_path(p).exists()


def test_a_folder_is_refused(tmp_path):
    with pytest.raises(InputError, match="is a folder"):
        journal.check(tmp_path)


def test_a_refusal_says_what_a_journal_is(tmp_path):
    p = tmp_path / "a.json"
    p.write_bytes(b'{"a": 1}\n')
    with pytest.raises(InputError) as err:
        journal.check(p)
    msg = str(err.value)
    assert repr(str(p)) in msg and journal.WHAT in msg and "\n" not in msg


def test_a_lone_torn_first_record_is_accepted_and_its_bytes_set_aside(tmp_path):
    """What a worker killed while writing the first record leaves: accepted (repair
    sets it aside), as is the whole first record missing only its newline."""
    for n, tail in enumerate((FIRST[:20], FIRST[:-1], b'{"op_code": 0, "worker_id": "w')):
        p = tmp_path / f"j{n}.log"
        p.write_bytes(tail)
        journal.check(p)
        journal.repair(p)
        assert p.read_bytes() == b"" and journal.torn_path(p).read_bytes() == tail


def _socket_file(path):
    import socket

    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    return s


@pytest.mark.parametrize("kind", ["fifo", "/dev/zero", "socket", "folder"])
def test_special_files_are_refused_without_being_opened(tmp_path, kind, monkeypatch):
    """A FIFO (opening it blocks), /dev/zero (reading it never ends), a socket and a
    folder: refused by ``stat`` alone, naming the path and what it is."""
    path, sock = tmp_path / "j.log", None
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        sock = _socket_file(path)
    elif kind == "folder":
        path.mkdir()
    else:
        path = "/dev/zero"
    opened = []  # every open of the check, by os.open or the builtin
    real_open, real_os_open = open, os.open
    monkeypatch.setattr(journal, "open", lambda p, *a: opened.append(p) or real_open(p, *a), False)
    monkeypatch.setattr(os, "open", lambda p, *a: opened.append(p) or real_os_open(p, *a))
    want = {"fifo": "is a FIFO", "/dev/zero": "is a character device", "socket": "is a socket"}
    try:
        with pytest.raises(InputError, match=want.get(kind, "is a folder")) as err:
            journal.check(path)
    finally:
        if sock is not None:
            sock.close()
    assert repr(str(path)) in str(err.value) and "journal file path" in str(err.value)
    assert opened == []


def test_a_new_path_is_accepted_and_one_under_a_file_refused(tmp_path):
    journal.check(tmp_path / "new.log")  # does not exist yet: fine
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot open journal file .*Not a directory"):
        journal.check(tmp_path / "file" / "j.log")


# -- through smo-tune's own storage and study loop --------------------------------------
def test_a_torn_smo_tune_journal_resumes_without_losing_a_complete_trial(tmp_path):
    """A real study's journal cut at every byte of its last two records opens (the torn
    bytes set aside), keeps every trial whose COMPLETE record is whole, and resumes to the
    requested total with the earlier trials unchanged."""
    import subprocess
    import sys
    from pathlib import Path

    from _tuning_synth import chicane_pair

    from tuning.search import run_study
    from tuning.storage import open_storage
    from tuning.study import StudyConfig

    small = chicane_pair(duration=0.8)
    path = tmp_path / "journal.log"
    cfg = StudyConfig(observer="sosmo", scenarios=tuple(small), storage=str(path), batch=5)
    # the worker that wrote the journal is another process, gone by the time we resume
    code = (
        "import sys; sys.path.insert(0, sys.argv[2]); from _tuning_synth import chicane_pair;"
        "from tuning.search import run_study; from tuning.study import StudyConfig;"
        "s = chicane_pair(duration=0.8);"
        "run_study(StudyConfig(observer='sosmo', scenarios=tuple(s), storage=sys.argv[1],"
        " batch=5), 10, trajectories=s)"
    )
    tests = str(Path(__file__).parent)
    subprocess.run([sys.executable, "-c", code, str(path), tests], check=True, timeout=120)
    whole = path.read_bytes()
    lines = whole.split(b"\n")[:-1]
    first_cut = len(whole) - len(lines[-1]) - len(lines[-2]) - 2

    def complete(p):
        storage, _ = open_storage(str(p))
        study = optuna.load_study(study_name=cfg.study_name, storage=storage)
        return {
            t.number: tuple(t.values)
            for t in study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
        }

    full = complete(path)
    assert len(full) == 10
    cuts = range(first_cut + 1, len(whole))
    for cut in cuts:
        p = tmp_path / "cut.log"
        p.write_bytes(whole[:cut])
        got = complete(p)
        kept = p.read_bytes()
        assert whole.startswith(kept) and kept.endswith(b"\n")
        n_whole = len(_complete_from_records(kept.split(b"\n")[:-1]))
        assert len(got) == n_whole >= 9 and all(full[n] == v for n, v in got.items())
        p.unlink()
        journal.torn_path(p).unlink(missing_ok=True)
    # resume from a cut inside the last record: the study reaches its total again
    path.write_bytes(whole[: len(whole) - 7])
    before = complete(path)
    cfg2 = StudyConfig(observer="sosmo", scenarios=tuple(small), storage=str(path), batch=5)
    run_study(cfg2, 10, trajectories=small)
    after = complete(path)
    assert len(after) == 10 and all(after[n] == v for n, v in before.items())
    assert journal.torn_path(path).read_bytes() == whole[len(whole) - len(lines[-1]) - 1 : -7]


def test_tune_refuses_a_storage_path_that_is_not_a_journal_without_writing(tmp_path):
    import subprocess
    import sys

    from _tuning_synth import chicane_pair

    scen = tmp_path / "s.npz"
    next(iter(chicane_pair(duration=0.5).values())).save(scen)
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    proc = subprocess.run(
        [sys.executable, "-m", "studies.cli", "tune", "--observer", "sosmo", "--trials", "5"]
        + ["--storage", str(notes), "--out", str(tmp_path / "out"), "--scenarios", str(scen)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "not an Optuna journal" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert notes.read_text() == "my notes\n"
    assert not journal.torn_path(notes).exists()
