"""Distributed tuning on a real PostgreSQL server (tests/pgserver.py, loopback only).

Two workers start at the same instant on an empty database (Optuna creates its tables
then: the schema race), one is SIGKILLed mid-run, the survivor finishes, and a resume of
the same command leaves exactly ``--trials`` COMPLETE trials with unique numbers.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pgserver
import pytest
from _tuning_synth import chicane_pair
from optuna.trial import TrialState
from startline import WAIT, start_together

from tuning.storage import open_storage

ROOT = Path(__file__).resolve().parents[1]
TRIALS = 60

#: a worker that imports everything first, then waits for a common start instant
_AT = (
    "import sys; import optuna, sqlalchemy, psycopg2; from studies.cli import main\n"
    + WAIT
    + "sys.exit(main(sys.argv[1:]))"
)


def _tune(scen: str, url: str, out: Path) -> list[str]:
    return [
        *("tune", "-q", "--observer", "sosmo", "--scenarios", scen, "--trials", str(TRIALS)),
        *("--batch", "10", "--storage", url, "--study-name", "pg", "--out", str(out)),
        *("--no-baseline", "--test-suite", "none"),  # no held-out scoring (20 s cold)
    ]


def _trials(url: str) -> list[optuna.trial.FrozenTrial]:
    storage, _ = open_storage(url)  # the schema lock: workers may be creating tables
    try:
        return optuna.load_study(study_name="pg", storage=storage).trials
    except KeyError:
        return []


def _n_complete(storage) -> int:
    """COMPLETE trials of study ``pg`` in an open storage (0 before the study exists)."""
    try:
        study = optuna.load_study(study_name="pg", storage=storage)
    except KeyError:
        return 0
    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))


@pytest.fixture()
def scen(tmp_path) -> str:
    paths = []
    for name, traj in chicane_pair(duration=0.8).items():
        traj.save(tmp_path / f"{name}.npz")
        paths.append(str(tmp_path / f"{name}.npz"))
    return ",".join(paths)


def test_two_workers_on_an_empty_database_one_killed_then_resume(pg_server, tmp_path, scen):
    url = pgserver.create_database(pg_server, "two_workers")
    env = {**os.environ, "SMO_TUNE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    procs, start = start_together(  # once both have imported everything
        [[sys.executable, "-c", _AT, *_tune(scen, url, tmp_path / f"o{i}")] for i in range(2)],
        cwd=tmp_path,
        env=env,
        stderr=subprocess.PIPE,
    )
    victim, survivor = procs
    deadline = time.monotonic() + 90
    storage = None  # opened once, at the start (a fresh open per poll took the workers' CPU)
    while time.monotonic() < deadline and victim.poll() is None:
        if time.time() > start:
            if storage is None:
                storage, _ = open_storage(url)  # the schema lock, as the workers take it
            if _n_complete(storage) >= 20:
                break
        time.sleep(0.2)
    assert victim.poll() is None, victim.stderr.read()  # schema race would have ended it
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    assert survivor.wait(timeout=120) == 0, survivor.stderr.read()
    # resume: the same command, on the same database
    again = subprocess.run(
        [sys.executable, "-m", "studies.cli", *_tune(scen, url, tmp_path / "o2")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert again.returncode == 0, again.stderr
    trials = _trials(url)
    numbers = [t.number for t in trials]
    assert sorted(numbers) == list(range(len(trials)))  # unique, no gaps
    states = [t.state for t in trials]
    assert states.count(TrialState.COMPLETE) == TRIALS
    assert TrialState.RUNNING not in states  # the victim's batch was failed by a survivor
    owners = {t.user_attrs["worker"].rsplit(":", 1)[1] for t in trials}
    assert str(victim.pid) in owners and str(survivor.pid) in owners


def test_concurrent_schema_creation_is_serialised(pg_server):
    """Four processes open the same empty database at one instant: all succeed."""
    url = pgserver.create_database(pg_server, "schema_race")
    code = (
        "import sys; from tuning.storage import open_storage\n" + WAIT + "open_storage(sys.argv[1])"
    )
    procs, _ = start_together(
        [[sys.executable, "-c", code, url] for _ in range(4)],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stderr=subprocess.PIPE,
    )
    errors = [p.stderr.read() for p in procs if p.wait(timeout=60) != 0]
    assert not errors, errors[0]


def test_a_password_in_the_url_is_never_shown_nor_recorded(pg_server, tmp_path, scen):
    """The summary line, the logs (-v) and tune.json show the URL as user:***@host; the
    run itself connects with the real password (the throwaway server trusts any)."""
    from sqlalchemy.engine import make_url

    url = make_url(pgserver.create_database(pg_server, "masked"))
    if url.password is None:
        url = url.set(password="s3cr3t-pw")
    secret = str(url.password)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "studies.cli", "tune", "-v", "--observer", "sosmo"]
        + ["--scenarios", scen, "--trials", "5", "--batch", "5", "--no-baseline"]
        + ["--test-suite", "none", "--study-name", "pw", "--out", str(out)]
        + ["--storage", url.render_as_string(hide_password=False)],
        cwd=tmp_path,
        env={**os.environ, "SMO_TUNE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    shown = url.render_as_string(hide_password=True)
    assert f"in {shown}:" in proc.stderr
    assert secret not in proc.stdout + proc.stderr
    assert json.loads((out / "tune.json").read_text())["storage"] == shown
    assert all(secret not in p.read_text(errors="replace") for p in out.rglob("*") if p.is_file())
