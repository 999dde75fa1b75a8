"""The ``smo-tune`` entry point (studies.cli.main): signals and output-path errors end
with one line and a documented exit code, and leave no RUNNING trial behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from _tuning_synth import chicane_pair
from optuna.trial import TrialState

ROOT = Path(__file__).resolve().parents[1]


def _env(tmp_path):
    return {**os.environ, "SMO_TUNE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}


def _n_told(journal: Path) -> int:
    if not journal.exists():
        return 0
    return sum(
        line.startswith(b'{"op_code":6') and b'"state":1' in line
        for line in journal.read_bytes().splitlines()
    )


@pytest.mark.parametrize(
    "sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_mid_tune_ends_with_one_line_and_no_running_trial(tmp_path, sig, code, word):
    paths = []
    for name, traj in chicane_pair(duration=0.8).items():
        traj.save(tmp_path / f"{name}.npz")
        paths.append(str(tmp_path / f"{name}.npz"))
    journal = tmp_path / "journal.log"
    cmd = [sys.executable, "-m", "studies.cli", "tune", "-q", "--observer", "sosmo"]
    cmd += ["--scenarios", ",".join(paths), "--trials", "400", "--batch", "10"]
    cmd += ["--storage", str(journal), "--out", str(tmp_path / "out"), "--no-baseline"]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=_env(tmp_path), stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None and _n_told(journal) < 20:
        time.sleep(0.01)
    proc.send_signal(sig)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], err
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    (study,) = storage.get_all_studies()
    trials = optuna.load_study(study_name=study.study_name, storage=storage).trials
    assert 20 <= sum(t.state == TrialState.COMPLETE for t in trials) < 400
    assert not [t.number for t in trials if t.state == TrialState.RUNNING]


@pytest.mark.parametrize("where", ["under-a-file", "read-only"])
def test_an_unwritable_output_path_is_one_line_and_exit_2(tmp_path, where):
    if where == "under-a-file":
        (tmp_path / "f").write_text("x")
        out = tmp_path / "f" / "run.npz"
    else:  # /proc is read-only for root too
        out = Path("/proc/sys/run.npz")
    proc = subprocess.run(
        [sys.executable, "-m", "studies.cli", "simulate", "-q", "--scenario", "chicane-60"]
        + ["--set", "duration=0.2", "--out", str(out)],
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot write {out}" in lines[0], proc.stderr
