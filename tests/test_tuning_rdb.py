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


# -- a server that stalls: one deadline, one line, Ctrl-C at once, nothing lost ----------
def _stalled_tune(scen: str, url: str, out: Path, trials: int = 5) -> list[str]:
    return [
        *(sys.executable, "-m", "studies.cli", "tune", "-q", "--observer", "sosmo"),
        *("--scenarios", scen, "--trials", str(trials), "--batch", "5", "--storage", url),
        *("--study-name", "st", "--out", str(out), "--no-baseline", "--test-suite", "none"),
    ]


def _one_line(stderr: str, *parts: str) -> None:
    lines = stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert all(p in lines[0] for p in parts) and "pw@" not in stderr, (parts, lines[0])


def test_a_locked_table_ends_the_run_in_one_line_ctrl_c_at_once_and_the_rerun_resumes(
    pg_server, tmp_path, scen
):
    """Another client locks ``trials``: the run ends after ONE statement timeout with one
    line naming the storage, password masked (main 8d1039e: several statements waiting
    60 s each, a 226-line traceback, exit 1); Ctrl-C while it waits exits 130 at once
    (main: 61 s, a traceback, exit 1); once the lock is gone the rerun completes the
    study with no trial left RUNNING."""
    import psycopg2
    from sqlalchemy.engine import make_url

    url = make_url(pgserver.create_database(pg_server, "locked")).set(password="pw")
    shown = url.render_as_string(hide_password=True)
    url_s = url.render_as_string(hide_password=False)
    storage, _ = open_storage(url_s)  # the schema, so that the table can be locked
    storage.engine.dispose()
    dsn = pg_server.replace("postgresql+psycopg2://", "postgresql://").rsplit("/", 1)[0]
    monitor = psycopg2.connect(f"{dsn}/locked")
    monitor.autocommit = True
    locker = psycopg2.connect(f"{dsn}/locked")
    locker.cursor().execute("LOCK TABLE trials IN ACCESS EXCLUSIVE MODE")
    env = {**os.environ, "SMO_TUNE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}

    def waiting() -> bool:
        with monitor.cursor() as cur:
            cur.execute("SELECT count(*) FROM pg_locks WHERE NOT granted")
            return cur.fetchone()[0] > 0

    def run(timeout_s: str, sig: int | None = None) -> tuple[subprocess.Popen, str, list]:
        p = subprocess.Popen(
            _stalled_tune(scen, url_s, tmp_path / "o"),
            env={**env, "SMO_TUNE_STATEMENT_TIMEOUT": timeout_s},
            cwd=tmp_path,
            stderr=subprocess.PIPE,
            text=True,
        )
        waits, since, sent = [], None, None  # the lock waits the server saw, in s
        while p.poll() is None:
            w = waiting()
            if w and since is None:
                since = time.monotonic()
                if sig is not None and sent is None:
                    time.sleep(0.3)
                    p.send_signal(sig)
                    sent = time.monotonic()
            elif not w and since is not None:
                waits.append(time.monotonic() - since)
                since = None
            time.sleep(0.02)
        return p, p.stderr.read(), [sent, time.monotonic(), waits]

    try:
        p, err, (_, _, waits) = run("2")
        assert p.returncode == 1, err
        _one_line(err, f"storage '{shown}' failed: canceling statement due to statement timeout")
        assert len([w for w in waits if w > 1.0]) == 1, waits  # one timeout, not several
        p, err, (sent, end, _) = run("30", signal.SIGINT)
        assert p.returncode == 130, err
        _one_line(err, "smo-tune tune: interrupted; finished work is kept")
        # ~1 s on a quiet host; far below the 35 s a wait for the statement would take
        assert sent is not None and end - sent < 15.0
    finally:
        locker.rollback()
        locker.close()
        monitor.close()
    p = subprocess.run(
        _stalled_tune(scen, url_s, tmp_path / "o"), env=env, cwd=tmp_path, capture_output=True
    )
    assert p.returncode == 0, p.stderr
    storage, _ = open_storage(url_s)
    states = [t.state for t in optuna.load_study(study_name="st", storage=storage).trials]
    storage.engine.dispose()
    assert states.count(TrialState.COMPLETE) == 5 and TrialState.RUNNING not in states


def _told(url) -> int:
    """COMPLETE trials on the server of ``url`` (a SQLAlchemy URL), read directly."""
    import psycopg2

    dsn = url.set(drivername="postgresql").render_as_string(hide_password=False)
    try:
        with psycopg2.connect(dsn) as conn, conn.cursor() as cur:
            cur.execute("SELECT count(*) FROM trials WHERE state = 'COMPLETE'")
            return int(cur.fetchone()[0])
    except psycopg2.Error:  # no table yet
        return 0


def _through_stalling_proxy(
    pg_server: str, tmp_path: Path, scen: str, sig: int | None, timeout_s: str = "2"
):
    """A tune through :class:`stallproxy.StallProxy`, stalled once it has told its first
    batch; ``sig`` sent 0.3 s after the run has begun to wait for the server. Returns ``(exit code,
    stderr, seconds from the stall or the signal to the exit, the masked URL)``."""
    from sqlalchemy.engine import make_url
    from stallproxy import StallProxy

    url = make_url(pgserver.create_database(pg_server, f"stall{sig or 0}"))
    proxy = StallProxy((url.host, url.port))
    through = url.set(port=proxy.port, password="pw")
    env = {
        **os.environ,
        "SMO_TUNE_CACHE": str(tmp_path / "cache"),
        "PYTHONPATH": str(ROOT),
        "SMO_TUNE_STATEMENT_TIMEOUT": timeout_s,
    }
    argv = _stalled_tune(scen, through.render_as_string(hide_password=False), tmp_path / "o", 2000)
    p = subprocess.Popen(argv, env=env, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120  # mid-run: once the first batch is told
        while _told(url) < 5 and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert p.poll() is None and _told(url) >= 5, p.stderr.read() if p.stderr else ""
        proxy.stall()
        t0 = time.monotonic()
        if sig is not None:  # once the run waits for the server (not in a batch's evaluation)
            assert proxy.waiting.wait(timeout=60), "the run never talked to the server again"
            time.sleep(0.3)
            p.send_signal(sig)
            t0 = time.monotonic()
        err = p.communicate(timeout=60)[1]
        return p.returncode, err, time.monotonic() - t0, through.render_as_string()
    finally:
        p.kill()
        proxy.close()


def test_ctrl_c_while_no_byte_flows_exits_130_at_once(pg_server, tmp_path, scen):
    """A connection that stays open while no byte flows (main 8d1039e: 76 s and a 314-line
    traceback): Ctrl-C exits 130 with one line at once (the bound: margin for a loaded host)."""
    rc, err, seconds, _ = _through_stalling_proxy(pg_server, tmp_path, scen, signal.SIGINT, "30")
    assert rc == 130, err
    _one_line(err, "smo-tune tune: interrupted; finished work is kept")
    assert seconds < 15.0  # ~1 s on a quiet host; waiting for the statement would take 35 s


@pytest.mark.slow
def test_a_stall_ends_the_run_after_one_statement_timeout_in_one_line(pg_server, tmp_path, scen):
    rc, err, _, shown = _through_stalling_proxy(pg_server, tmp_path, scen, None)
    assert rc == 1, err
    _one_line(err, f"storage '{shown}' failed: no answer from the server to ")
