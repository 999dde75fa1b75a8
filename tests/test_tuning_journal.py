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


@pytest.mark.parametrize(
    "content, words",
    [
        (b"hello world\nthis is my notes file\n", "not an Optuna journal"),
        (b"plain text without newline", "not an Optuna journal"),
        (b'[1, 2, 3]\n{"op_code": 0}\n', "not an Optuna journal"),
        (b'{"op_code": 0}\n{"op_code": 4, "x": \n{"op_code": 5}\n', "corrupt at line 2 of 3"),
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
