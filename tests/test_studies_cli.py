"""The ``smo-tune`` entry point (studies.cli.main): signals and output-path errors end
with one line and a documented exit code, and leave no RUNNING trial behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from _tuning_synth import chicane_pair
from clibatch import run_many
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
    cmd += ["--test-suite", "none"]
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


# -- a signal at every storage step of a tune: no RUNNING trial is left behind -------------
def _running_on_disk(journal: Path) -> list[int]:
    """RUNNING trials in ``journal`` as a fresh reader replays it from the file."""
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    out = []
    for s in storage.get_all_studies():
        trials = storage.get_all_trials(s._study_id, deepcopy=False)
        out += [t.number for t in trials if t.state == TrialState.RUNNING]
    return out


@pytest.mark.parametrize("where", ["after-a-write", "mid-replay"])
def test_a_signal_mid_storage_step_leaves_no_running_trial(tmp_path, monkeypatch, where):
    """SIGTERM delivered at the n-th journal write (the record is in the file, the call
    has not returned) or while the n-th record is replayed into the process's view
    (Optuna counts a record as read before it applies it), for every n of a small tune:
    the tune ends with Terminated and the journal holds no RUNNING trial."""
    from optuna.storages.journal._storage import JournalStorageReplayResult

    from studies.cli import Terminated, _terminate
    from tuning.search import run_study
    from tuning.storage import SyncOnFinishBackend
    from tuning.study import StudyConfig

    trajs = chicane_pair(duration=0.8)
    at = {"n": -1, "seen": 0}

    def hit() -> None:
        at["seen"] += 1
        if at["seen"] - 1 == at["n"]:
            signal.raise_signal(signal.SIGTERM)  # its handler runs right here

    if where == "after-a-write":
        write = SyncOnFinishBackend.append_logs

        def append_logs(self, logs):
            write(self, logs)
            hit()

        monkeypatch.setattr(SyncOnFinishBackend, "append_logs", append_logs)
    else:
        for name in [m for m in vars(JournalStorageReplayResult) if m.startswith("_apply_")]:
            apply = getattr(JournalStorageReplayResult, name)

            def patched(self, log, _apply=apply):
                hit()
                return _apply(self, log)

            monkeypatch.setattr(JournalStorageReplayResult, name, patched)

    def tune(journal: Path) -> bool:
        cfg = StudyConfig(
            observer="sosmo", scenarios=tuple(trajs), storage=str(journal), batch=3, seed=1
        )
        try:
            run_study(cfg, 6, trajectories=trajs)
        except Terminated:
            return True
        return False

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        assert not tune(tmp_path / "count.log")  # how many steps a whole tune takes
        steps, bad = at["seen"], {}
        for n in range(steps):
            at.update(n=n, seen=0)
            journal = tmp_path / f"journal-{n}.log"
            assert tune(journal), n
            running = _running_on_disk(journal)
            if running:
                bad[n] = running
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert steps > 20
    assert not bad, f"RUNNING trials left by SIGTERM at step n ({steps} steps): {bad}"


UNWRITABLE = ["under-a-file", "read-only"]


@pytest.fixture(scope="module")
def unwritable_runs(tmp_path_factory):
    """Both cases of ``UNWRITABLE`` in one child (:func:`clibatch.run_many`)."""
    jobs, outs = [], []
    for where in UNWRITABLE:
        tmp = tmp_path_factory.mktemp(where)
        if where == "under-a-file":
            (tmp / "f").write_text("x")
            out = tmp / "f" / "run.npz"
        else:  # /proc is read-only for root too
            out = Path("/proc/sys/run.npz")
        argv = ["simulate", "-q", "--scenario", "chicane-60", "--set", "duration=0.2"]
        jobs.append({"argv": [*argv, "--out", out], "env": {"SMO_TUNE_CACHE": tmp / "cache"}})
        outs.append(out)
    return dict(zip(UNWRITABLE, zip(run_many(jobs), outs, strict=True), strict=True))


@pytest.mark.parametrize("where", UNWRITABLE)
def test_an_unwritable_output_path_is_one_line_and_exit_2(unwritable_runs, where):
    proc, out = unwritable_runs[where]
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot write {out}" in lines[0], proc.stderr


# -- numeric warnings never precede the error line ------------------------------------------
def _smo_tune(tmp_path, *args):
    return subprocess.run(
        [sys.executable, "-m", "studies.cli", *map(str, args)],
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )


def _tiny_preset(tmp_path, **gains):
    g = {"lambda1": 1.2, "lambda2": 75.0, "zeta": 1.0, **gains}
    body = "\n".join(f"{k} = {v!r}" for k, v in g.items())
    p = tmp_path / "tiny.toml"
    p.write_text(f'name = "tiny"\nobserver = "fosmo"\n[gains]\n{body}\n')
    return p


def _syn_files(folder):
    """``syn.npz`` (a chicane-like run), ``nan.npz`` (one NaN angle), ``zero-r.npz`` (zero
    radius) in ``folder``; returns the first."""
    traj = chicane_pair(duration=1.0)["syn-60"]
    good = traj.save(folder / "syn.npz")
    nan_phi = traj.phi.copy()
    nan_phi[40, 1] = float("nan")
    arrays = {k: v for k, v in traj.to_dict().items() if k != "meta"}
    np.savez(folder / "nan.npz", **{**arrays, "phi": nan_phi})
    np.savez(folder / "zero-r.npz", **{**arrays, "radius": np.zeros(4)})
    return good


@pytest.fixture()
def syn(tmp_path):
    return _syn_files(tmp_path)


WARNS = [
    "observe-overflowing-gain",  # lambda3 = lambda1 (lambda2/lambda1)^2 / ... overflows
    "presets-show-overflowing-gain",
    "sweep-overflowing-grid",
    "observe-nan-trajectory",
    "observe-zero-radius",
    "simulate-zero-radius",
]


@pytest.fixture(scope="module")
def warns_runs(tmp_path_factory):
    """Every case of ``WARNS`` with ``-q`` (no progress bars), all in one child
    (:func:`clibatch.run_many`), each with its own ``--out`` and cache folder."""
    tmp = tmp_path_factory.mktemp("warns")
    syn = _syn_files(tmp)
    preset = _tiny_preset(tmp, lambda1=1e-300)
    jobs = []
    for case in WARNS:
        out = tmp / case / "out"
        args = {
            "observe-overflowing-gain": ["observe", "--trajectory", syn, "--preset", preset],
            "presets-show-overflowing-gain": ["presets", "show", preset, "--trajectory", syn],
            "sweep-overflowing-grid": ["sweep", "--observer", "fosmo", "--scenarios", syn]
            + ["--grid", "lambda1=1.2,lambda2=1e300,zeta=1"],
            "observe-nan-trajectory": ["observe", "--trajectory", tmp / "nan.npz"]
            + ["--preset", "paper-fosmo-60"],
            "observe-zero-radius": ["observe", "--trajectory", tmp / "zero-r.npz"]
            + ["--preset", "paper-fosmo-60"],
            "simulate-zero-radius": ["simulate", "--scenario", "brake", "--set", "radius=0"],
        }[case]
        if args[0] in ("observe", "sweep", "simulate"):
            args += ["--out", out / "x.npz" if args[0] == "simulate" else out]
        if args[0] == "observe":
            args += ["--no-plots"]
        jobs.append({"argv": [*args, "-q"], "env": {"SMO_TUNE_CACHE": tmp / case / "cache"}})
    return dict(zip(WARNS, run_many(jobs), strict=True))


@pytest.mark.parametrize("case", WARNS)
def test_a_bad_input_that_warns_numerically_prints_only_its_error_line(warns_runs, case):
    p = warns_runs[case]
    command = p.args[1]
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith(f"smo-tune {command}: error: "), lines[0]


def test_numeric_warnings_of_a_run_that_succeeds_are_shown_after_its_output(tmp_path, syn):
    from models import Trajectory

    tr = Trajectory.load(syn)
    tr.replace(omega=tr.omega * 1e300).save(tmp_path / "huge.npz")  # finite; its square is not
    out = tmp_path / "out"
    p = _smo_tune(
        tmp_path,
        *["observe", "-q", "--trajectory", tmp_path / "huge.npz", "--preset", "paper-fosmo-60"],
        *["--no-plots", "--out", out],
    )
    assert p.returncode == 0, p.stderr
    assert "RuntimeWarning: overflow" in p.stderr and (out / "metrics.csv").is_file()


# -- a bad study is refused before anything is printed or created -----------------------------
_PAPER = """[study]
name = "NAME"
kind = "paper"
[[cases]]
label = "a"
scenario = "chicane-60"
fosmo = "FOSMO"
sosmo = "paper-sosmo-60"
"""


BAD_STUDIES = [
    (_PAPER.replace("NAME", "../escape"), "[study] name must be 1 to 64"),
    (_PAPER.replace("NAME", ""), "[study] name must be 1 to 64"),
    (_PAPER.replace("FOSMO", "nope"), "fosmo: unknown preset 'nope'"),
    (
        _PAPER + _PAPER[_PAPER.index("[[cases]]") :].replace("chicane-60", "chicane-80"),
        "[cases[1]] label must be distinct",
    ),
    (
        '[study]\nname = "p"\nkind = "pareto"\n[tuning]\ntrials = 4\nobservers = []\n',
        "[tuning] observers must be a non-empty list",
    ),
]
BAD_STUDY_IDS = ["escaping-name", "empty-name", "unknown-preset", "duplicate-label", "no-observers"]


@pytest.fixture(scope="module")
def bad_study_runs(tmp_path_factory):
    """Every ``BAD_STUDIES`` file without and with ``--out``, all in one child
    (:func:`clibatch.run_many`); each file in a folder of its own beside an empty ``work``
    folder (the working folder) and ``$SMO_TUNE_CACHE`` pointing at ``cache`` there."""
    jobs, folders = [], []
    for i, (text, _) in enumerate(BAD_STUDIES):
        tmp = tmp_path_factory.mktemp(f"bad-study-{i}")
        work = tmp / "work"
        work.mkdir()
        study = tmp / "bad.toml"
        study.write_text(text.replace("NAME", "ok").replace("FOSMO", "paper-fosmo-60"))
        for out in ([], ["--out", "new/deep/out"]):
            env = {"SMO_TUNE_CACHE": tmp / "cache"}
            jobs.append({"argv": ["study", study, *out], "cwd": work, "env": env})
        folders.append((tmp, study, work))
    procs = run_many(jobs)
    return [(procs[2 * i : 2 * i + 2], *f) for i, f in enumerate(folders)]


@pytest.mark.parametrize("text, expected", BAD_STUDIES, ids=BAD_STUDY_IDS)
def test_a_bad_study_is_one_line_exit_2_and_creates_nothing(bad_study_runs, text, expected):
    procs, tmp, study, work = bad_study_runs[BAD_STUDIES.index((text, expected))]
    for p in procs:  # without --out, and with a new nested --out
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert lines[0].startswith("smo-tune study: error: bad.toml: ") and expected in lines[0]
        assert p.stdout == ""
    assert list(work.iterdir()) == []  # no reports/, no new/deep
    assert sorted(tmp.iterdir()) == [study, work]  # and no cache


def _commands(parser, prefix=()):
    """Every leaf subcommand of the ``smo-tune`` parser, as word tuples."""
    import argparse

    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [prefix]
    return [c for name, p in subs[0].choices.items() for c in _commands(p, (*prefix, name))]


def test_every_parser_error_is_one_line_exit_2(capsys):
    from studies.cli import build_parser, main

    commands = _commands(build_parser())
    assert {"simulate", "observe", "tune", "sweep", "study"} <= {c[0] for c in commands}
    assert ("presets", "list") in commands and ("presets", "show") in commands
    for cmd in [(), ("presets",), *commands]:
        prog = " ".join(("smo-tune", *cmd))
        for bad in (["--bogus"], ["--seed", "x", "--dt", "y", "--trials", "z"]):
            with pytest.raises(SystemExit) as e:
                main([*cmd, *bad])
            err = capsys.readouterr().err
            assert e.value.code == 2 and err.count("\n") == 1, (cmd, err)
            assert err.startswith(f"{prog}: error: ") and err.endswith(f"(see {prog} --help)\n")
    # a flag no subcommand knows is reported by the subcommand it was given to
    for cmd in (["presets", "list"], ["study"], ["simulate", "--list"]):
        with pytest.raises(SystemExit):
            main([*cmd, "--bogus"])
        prog = " ".join(["smo-tune", *cmd[:2]]) if cmd[0] == "presets" else f"smo-tune {cmd[0]}"
        assert capsys.readouterr().err == (
            f"{prog}: error: unrecognized arguments: --bogus (see {prog} --help)\n"
        )
    with pytest.raises(SystemExit) as e:  # --help is still the full usage, on stdout
        main(["tune", "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and out.startswith("usage: smo-tune tune") and "--trials N" in out


def test_ctrl_c_while_the_program_is_still_importing_is_one_line_and_130():
    """main 8d1039e imported every layer before main() ran: a Ctrl-C then printed a
    KeyboardInterrupt traceback. The interrupt is raised where the import of the tuning
    CLI (numpy, numba, ...) would run."""
    p = _python(
        "import sys",
        "class Interrupt:",
        "    def find_spec(self, name, path=None, target=None):",
        "        if name == 'tuning.cli':",
        "            raise KeyboardInterrupt",
        "sys.meta_path.insert(0, Interrupt())",
        "from studies.cli import main",
        "sys.exit(main(['--help']))",
    )
    assert p.returncode == 130 and p.stderr == "smo-tune: interrupted\n", p.stderr


def _python(*lines: str) -> subprocess.CompletedProcess:
    """``python -c`` the ``lines`` with the repository importable."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = "\n".join(lines) + "\n"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


def test_ctrl_c_while_the_interpreter_exits_is_one_line_and_130():
    """After main() returns the interpreter joins non-daemon threads (the kernel's worker
    pool); a Ctrl-C then printed a ``threading._shutdown`` traceback (main 8d1039e)."""
    p = _python(
        "import os, signal, sys, threading, time",
        "from studies.cli import main",
        "sys.argv = ['smo-tune', 'presets', 'list']",
        "rc = main()",
        "def late():",
        "    time.sleep(0.3)",
        "    os.kill(os.getpid(), signal.SIGINT)",
        "    time.sleep(3)",
        "threading.Thread(target=late).start()  # non-daemon: joined at exit",
        "sys.exit(rc)",
    )
    assert p.returncode == 130 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.splitlines() == ["smo-tune: interrupted while exiting; finished work is kept"]
    assert "paper-sosmo-60" in p.stdout  # the command's output is all there
