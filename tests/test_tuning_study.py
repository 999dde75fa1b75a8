"""A study's identity and resume: refusal of other settings, init records, dead workers,
a SIGKILL mid-study, two workers on one journal."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from _tuning_synth import chicane_pair
from optuna.trial import TrialState
from startline import WAIT, start_together

from models.errors import InputError
from tuning.objective import Evaluator
from tuning.population import ATTR as QMC
from tuning.population import sobol_settings
from tuning.samplers import first_generation
from tuning.search import run_study
from tuning.space import SearchSpace, settings_from_params
from tuning.storage import open_storage
from tuning.study import (
    ATTR,
    StudyConfig,
    default_study_name,
    fail_dead_trials,
    open_study,
    worker_id,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for many small studies."""
    return chicane_pair(duration=1.5)


def _values(study):
    return {
        t.number: (tuple(t.values), dict(t.params), dict(t.constraints))
        for t in study.get_trials(states=(TrialState.COMPLETE,))
    }


def test_config_defaults_and_bad_fields():
    cfg = StudyConfig(observer="fosmo", scenarios=("chicane-60", "runs/x.npz"))
    assert cfg.study_name == "fosmo-chicane-60_x"
    assert cfg.space == SearchSpace.default("fosmo") and cfg.init == "ls-slope"
    assert cfg.nrmse_limit == 20.0 and cfg.require_convergence
    ident = StudyConfig(observer="fosmo", scenarios=("chicane-60",)).identity()
    assert ident["format"] == 3 and ident["objectives"] == ["t_settle", "chattering"]
    assert ident["constraints"] == ["nrmse_force", "diverged", "settled"]
    assert ident["aggregates"]["chattering"] == "max"
    assert default_study_name("sosmo", "front-rear", ["a"]) == "sosmo-a-front-rear"
    with pytest.raises(InputError, match="StudyConfig.batch must be a finite number >= 1"):
        StudyConfig(observer="sosmo", batch=0)
    with pytest.raises(InputError, match="StudyConfig.nrmse_limit must be a finite number > 0"):
        StudyConfig(observer="sosmo", nrmse_limit=float("nan"))
    with pytest.raises(InputError, match="StudyConfig.sampler must be one of nsga2, tpe"):
        StudyConfig(observer="sosmo", sampler="cmaes")
    with pytest.raises(InputError, match="space does not match"):
        StudyConfig(observer="sosmo", space=SearchSpace.default("fosmo"))


def test_journal_resume_and_refusal(tmp_path, small):
    journal = tmp_path / "j.log"
    cfg = StudyConfig(observer="sosmo", scenarios=tuple(small), storage=str(journal), batch=10)
    first = run_study(cfg, 30, trajectories=small)
    before = _values(first.study)
    assert len(before) == 30
    again = run_study(
        StudyConfig(observer="sosmo", scenarios=tuple(small), storage=str(journal), batch=10),
        30,
        trajectories=small,
    )
    assert again.told == []  # already complete: nothing to do
    more = run_study(
        StudyConfig(observer="sosmo", scenarios=tuple(small), storage=str(journal), batch=10),
        50,
        trajectories=small,
    )
    after = _values(more.study)
    assert len(after) == 50 and all(after[n] == v for n, v in before.items())
    # presets are not enqueued twice on resume
    assert sum(t.user_attrs.get("preset", "") != "" for t in more.study.trials) == 2
    # the journal is Optuna's own format: plain JournalFileBackend reads it
    plain = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))
    assert len(_values(optuna.load_study(study_name=cfg.study_name, storage=plain))) == 50

    def refused(match, **kw):
        base = dict(
            observer="sosmo",
            scenarios=tuple(small),
            storage=str(journal),
            study_name=cfg.study_name,
        )
        base.update(kw)
        with pytest.raises(InputError, match=match):
            run_study(
                StudyConfig(**base),
                60,
                trajectories=small
                if "scenarios" not in kw
                else {k: small["syn-60"] for k in kw["scenarios"]},
            )

    refused("refusing to mix", observer="fosmo")
    refused("refusing to mix", split="front-rear")
    refused("refusing to mix", nrmse_limit=5.0)
    refused("refusing to mix", scenarios=("syn-60",))
    refused("refusing to mix", require_convergence=False)
    refused(r"was run with init 'ls-slope'.*pass --init ls-slope to continue it", init="truth")
    # a study of that name with other directions
    storage, _ = open_storage(str(journal))
    optuna.create_study(storage=storage, study_name="other", directions=["maximize"])
    with pytest.raises(InputError, match="exists with directions \\['maximize'\\]"):
        open_study(StudyConfig(observer="sosmo", study_name="other"), storage)
    # a foreign two-objective study with trials
    foreign = optuna.create_study(
        storage=storage, study_name="foreign", directions=["minimize", "minimize"]
    )
    foreign.add_trial(optuna.trial.create_trial(values=[1.0, 2.0]))
    with pytest.raises(InputError, match="not made by smo-tune"):
        open_study(StudyConfig(observer="sosmo", study_name="foreign"), storage)


def v1_identity(cfg: StudyConfig) -> dict:
    """The identity smo-tune wrote before metrics v2 (study format 1)."""
    ident = cfg.identity()
    ident.pop("aggregates")
    ident.update(
        format=1,
        objectives=["t_conv", "chattering"],
        constraints=["nrmse", "diverged", "converged"],
        nrmse_limit=10.0,
        init="finite-difference",
    )
    return ident


def test_a_v1_study_is_refused_with_cause_and_remedy(tmp_path, small):
    """A journal of the v1 tuner holds t_conv and mean-chattering values under the same
    two minimised directions: continuing it would mix two definitions in one front."""
    journal = tmp_path / "old.log"
    cfg = StudyConfig(observer="sosmo", scenarios=tuple(small), storage=str(journal))
    storage, _ = open_storage(str(journal))
    old = optuna.create_study(
        storage=storage, study_name=cfg.study_name, directions=["minimize", "minimize"]
    )
    old.set_user_attr(ATTR, v1_identity(cfg))
    old.add_trial(optuna.trial.create_trial(values=[0.5, 3.0]))
    msg = (
        r"study 'sosmo-syn-60_syn-80' was made with study format 1 \(metrics v1 objectives: "
        r"t_conv and the mean chattering.*this smo-tune tunes format 3 \(metrics v3: "
        r"t_settle, chattering.*give a new --study-name, or a new --storage"
    )
    with pytest.raises(InputError, match=msg):
        run_study(cfg, 10, trajectories=small)
    # nothing was added to the old study
    assert len(old.get_trials()) == 1
    # a new name in the same journal works
    new = StudyConfig(
        observer="sosmo", scenarios=tuple(small), storage=str(journal), study_name="v2", batch=5
    )
    assert len(run_study(new, 5, trajectories=small).trials()) == 5


def test_scheme_is_part_of_the_identity(tmp_path, small):
    """The scheme is recorded; the study is refused, with one line, under another scheme;
    records older than the scheme count as euler; the default names differ."""
    journal = str(tmp_path / "j.log")
    kw = dict(observer="sosmo", scenarios=tuple(small), storage=journal, batch=6)
    imp = StudyConfig(**kw, scheme="implicit")
    assert imp.study_name == default_study_name("sosmo", "shared", tuple(small)) + "-implicit"
    assert imp.space == SearchSpace.default("sosmo", scheme="implicit")
    res = run_study(imp, 6, trajectories=small)
    assert res.study.user_attrs[ATTR]["scheme"] == "implicit"
    # the implicit study evaluated the paper's gains under its scheme first
    presets = [t.user_attrs.get("preset") for t in res.study.trials[:2]]
    assert presets == ["paper-sosmo-60-implicit", "paper-sosmo-80-implicit"]
    # every trial was evaluated under the implicit scheme
    settings = settings_from_params(imp.space, [t.params for t in res.study.trials])
    want = Evaluator(imp.space, small, scheme="implicit")(settings)
    got = np.array([t.values for t in res.study.trials])
    np.testing.assert_allclose(got, want[["t_settle", "chattering"]].to_numpy(), rtol=1e-12)
    ok = (settings["tau"] >= 1e-3).to_numpy()  # Euler needs tau >= dt; implicit any tau > 0
    assert ok[:2].all()  # the paper presets at least
    euler = Evaluator(imp.space, small)(settings[ok])[["t_settle", "chattering"]].to_numpy()
    assert not np.allclose(got[ok], euler)
    again = StudyConfig(**kw, scheme="euler", study_name=imp.study_name, space=imp.space)
    with pytest.raises(InputError) as err:
        run_study(again, 12, trajectories=small)
    assert str(err.value) == (
        f"study {imp.study_name!r} was run with scheme 'implicit' (discretisation); refusing "
        "to mix it with scheme 'euler': pass --scheme implicit to continue it, or use another "
        "--study-name"
    )
    assert "\n" not in str(err.value)
    # a record written before the scheme was part of the identity ran euler
    storage, _ = open_storage(":memory:")
    old = StudyConfig(observer="fosmo", scenarios=tuple(small), study_name="old")
    study = open_study(old, storage)
    study.set_user_attr(ATTR, {k: v for k, v in old.identity().items() if k != "scheme"})
    open_study(StudyConfig(observer="fosmo", scenarios=tuple(small), study_name="old"), storage)
    with pytest.raises(InputError, match="was run with scheme 'euler'"):
        open_study(
            StudyConfig(
                observer="fosmo", scenarios=tuple(small), study_name="old", scheme="implicit"
            ),
            storage,
        )
    # the Kalman filter has one scheme; a name that is no scheme is refused
    with pytest.raises(
        InputError, match="scheme 'implicit' does not apply to kalman; valid: euler"
    ):
        StudyConfig(observer="kalman", scheme="implicit")
    with pytest.raises(InputError, match="StudyConfig.scheme must be one of euler, implicit"):
        StudyConfig(observer="sosmo", scheme="rk4")


def test_kalman_study_starts_from_its_presets(small):
    """A Kalman study runs from the one comparison start (ls-slope) like the observers,
    evaluates the kalman-* presets of its sensor class first (plain scenarios: ideal
    angles, kalman-ideal), and does not enqueue them into a space whose log range of
    q_omega excludes their 0."""
    cfg = StudyConfig(observer="kalman", scenarios=tuple(small), storage=":memory:", batch=6)
    assert cfg.init == "ls-slope" and cfg.space.names == ["q", "r"] and cfg.sensor == "ideal"
    res = run_study(cfg, 6, trajectories=small)
    first = res.study.trials[0]
    assert first.user_attrs["preset"] == "kalman-ideal"
    assert first.params == {"q": 3.0e7, "r": 1.0e-12}
    assert "preset" not in res.study.trials[1].user_attrs
    from tuning.space_spec import parse_ranges

    qo = StudyConfig(
        observer="kalman",
        scenarios=tuple(small),
        storage=":memory:",
        batch=4,
        space=parse_ranges("kalman", "q_omega"),
    )
    res = run_study(qo, 4, trajectories=small)
    assert not any(t.user_attrs.get("preset") for t in res.study.trials)
    assert all(1e-4 <= t.params["q_omega"] <= 1e4 for t in res.study.trials)


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_fail_dead_trials_only_fails_trials_of_gone_processes():
    storage, _ = open_storage(":memory:")
    study = open_study(StudyConfig(observer="sosmo", study_name="w"), storage)
    host = socket.gethostname()
    owners = {
        "dead": f"{host}:{_dead_pid()}",
        "me": worker_id(),
        "elsewhere": "another-machine:1",
        "unrecorded": "",
    }
    numbers = {}
    for kind, w in owners.items():
        t = study.ask()
        if w:
            t.set_user_attr("worker", w)
        numbers[kind] = t.number
    assert worker_id() == f"{host}:{os.getpid()}"
    # only the dead local worker's trial; a young unrecorded one may still be written
    assert fail_dead_trials(study) == [numbers["dead"]]
    states = {t.number: t.state for t in study.trials}
    assert states[numbers["dead"]] == TrialState.FAIL
    assert all(states[numbers[k]] == TrialState.RUNNING for k in ("me", "elsewhere", "unrecorded"))
    assert fail_dead_trials(study) == []


# -- processes ------------------------------------------------------------------------------
def _scenario_files(tmp_path) -> str:
    paths = []
    for name, traj in chicane_pair(duration=0.8).items():
        p = tmp_path / f"{name}.npz"
        traj.save(p)
        paths.append(str(p))
    return ",".join(paths)


def _tune_cmd(scen: str, journal: Path, out: Path, trials: int, batch: int) -> list[str]:
    return [
        sys.executable,
        "-m",
        "studies.cli",
        "tune",
        "-q",
        "--observer",
        "sosmo",
        "--scenarios",
        scen,
        "--trials",
        str(trials),
        "--batch",
        str(batch),
        "--storage",
        str(journal),
        "--study-name",
        "crash",
        "--out",
        str(out),
        "--no-baseline",
        *("--test-suite", "none"),  # the crash tests need no held-out scoring (20 s cold)
    ]


def _complete(journal: Path) -> dict:
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    if "crash" not in {s.study_name for s in storage.get_all_studies()}:
        return {}
    return _values(optuna.load_study(study_name="crash", storage=storage))


def _n_told(journal: Path) -> int:
    """COMPLETE records in the journal, counted from its lines (cheap enough to poll)."""
    if not journal.exists():
        return 0
    n = 0
    for line in journal.read_bytes().splitlines():
        if line.startswith(b'{"op_code":6') and b'"state":1' in line:
            n += 1
    return n


def _env(tmp_path):
    return {**os.environ, "SMO_TUNE_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}


def test_sigkill_mid_study_then_resume_loses_nothing(tmp_path):
    scen = _scenario_files(tmp_path)
    journal = tmp_path / "journal.log"
    cmd = _tune_cmd(scen, journal, tmp_path / "out", trials=120, batch=10)
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(tmp_path), stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if _n_told(journal) >= 30:
            break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    before = _complete(journal)
    assert 30 <= len(before) < 120
    # resume: the same command finishes the study
    done = subprocess.run(
        cmd, cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    after = _complete(journal)
    assert len(after) == 120
    assert all(after[n] == v for n, v in before.items())  # no completed trial lost/changed
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    study = optuna.load_study(study_name="crash", storage=storage)
    states = {t.state.name for t in study.trials}
    assert "RUNNING" not in states  # the killed batch was marked FAIL on resume
    assert (tmp_path / "out" / "trials.csv").exists()


#: ``python -c _KILL_AT N tune ...``: the tune command, SIGKILLed the instant the
#: storage first holds trial ``N`` RUNNING (the write that creates it from a template, or
#: that pops it from the WAITING queue), before any other write for it
_KILL_AT = """
import os, signal, sys
from optuna.storages import JournalStorage
from optuna.trial import TrialState
from studies.cli import main

at = int(sys.argv[1])
create, claim = JournalStorage.create_new_trial, JournalStorage.set_trial_state_values

def started(storage, trial_id):
    if storage.get_trial_number_from_id(trial_id) == at:
        os.kill(os.getpid(), signal.SIGKILL)

def create_new_trial(self, study_id, template_trial=None):
    trial_id = create(self, study_id, template_trial)
    if template_trial is None or template_trial.state == TrialState.RUNNING:
        started(self, trial_id)
    return trial_id

def set_trial_state_values(self, trial_id, state, values=None):
    ok = claim(self, trial_id, state, values)
    if ok and state == TrialState.RUNNING:
        started(self, trial_id)
    return ok

JournalStorage.create_new_trial = create_new_trial
JournalStorage.set_trial_state_values = set_trial_state_values
sys.exit(main(sys.argv[2:]))
"""


# trial 1: a preset in the first batch; 7: a Sobol' point of the second; 12: a bred one
@pytest.mark.parametrize("at", [1, 7, 12])
def test_a_kill_the_instant_a_trial_starts_loses_neither_a_trial_nor_a_point(tmp_path, at):
    """The first generation (2 presets + 8 Sobol' points of 30 trials in batches of 5)
    is evaluated exactly once, each point at its own parameters, however the run died."""
    scen = _scenario_files(tmp_path)
    journal = tmp_path / "journal.log"
    cmd = _tune_cmd(scen, journal, tmp_path / "out", trials=30, batch=5)
    killed = subprocess.run(
        [sys.executable, "-c", _KILL_AT, str(at), *cmd[3:]],
        cwd=tmp_path,
        env=_env(tmp_path),
        capture_output=True,
        timeout=120,
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()
    before = _complete(journal)
    assert len(before) == 5 * (at // 5)  # the batches before the killed one
    done = subprocess.run(
        cmd, cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    after = _complete(journal)
    assert len(after) == 30
    assert all(after[n] == v for n, v in before.items())
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    study = optuna.load_study(study_name="crash", storage=storage)
    assert TrialState.RUNNING not in {t.state for t in study.trials}
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    presets = sorted(t.user_attrs["preset"] for t in complete if t.user_attrs.get("preset"))
    assert presets == ["paper-sosmo-60", "paper-sosmo-80"]
    qmc = sorted((t.user_attrs[QMC], t.number) for t in complete if QMC in t.user_attrs)
    assert [i for i, _ in qmc] == list(range(first_generation(30, 5) - 2))
    space = SearchSpace.default("sosmo")
    want = sobol_settings(space, len(qmc), seed=study.user_attrs["first_seed"])
    got = [[after[n][1][p] for p in space.names] for _, n in qmc]
    np.testing.assert_allclose(got, want.to_numpy(), rtol=1e-12)
    gen0 = optuna.samplers.NSGAIISampler().get_population(study, 0)
    assert len(gen0) == 10  # NSGA-II breeds from all of them, once each


def test_two_workers_share_one_journal(tmp_path):
    scen = _scenario_files(tmp_path)
    journal = tmp_path / "journal.log"
    cmds = [_tune_cmd(scen, journal, tmp_path / f"out{i}", trials=160, batch=10) for i in range(2)]
    procs = [
        subprocess.Popen(c, cwd=tmp_path, env=_env(tmp_path), stderr=subprocess.PIPE) for c in cmds
    ]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read().decode()
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal))
    )
    study = optuna.load_study(study_name="crash", storage=storage)
    trials = study.trials
    numbers = [t.number for t in trials]
    assert numbers == list(range(len(trials)))  # unique, no gaps
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    assert len(complete) == 160  # surplus asks are failed, never evaluated (search.surplus)
    pids = {p.pid for p in procs}
    owners = {int(t.user_attrs["worker"].rsplit(":", 1)[1]) for t in complete}
    assert owners == pids  # both workers contributed
    # the first generation once: two workers that took one point keep the lower trial
    qmc = sorted(t.user_attrs[QMC] for t in complete if QMC in t.user_attrs)
    assert qmc == list(range(first_generation(160, 10) - 2))  # 2 presets
    assert sum(bool(t.user_attrs.get("preset")) for t in complete) == 2
    # no lost or mixed results: every trial's values are the objective of its own params
    from models.trajectory import Trajectory

    trajs = {s: Trajectory.load(s) for s in scen.split(",")}
    space = SearchSpace.default("sosmo")
    want = Evaluator(space, trajs)(settings_from_params(space, [t.params for t in complete]))
    np.testing.assert_allclose(
        [t.values for t in complete], want[["t_settle", "chattering"]].to_numpy(), rtol=1e-12
    )


def test_a_trajectory_file_is_one_study_by_content_not_by_spelling(tmp_path, small):
    name, traj = next(iter(small.items()))
    f = tmp_path / "a.npz"
    traj.save(f)
    journal = str(tmp_path / "j.log")
    spellings = [str(f), str(tmp_path / "." / "a.npz"), os.path.relpath(f)]
    for i, s in enumerate(spellings):  # every spelling extends the one study
        cfg = StudyConfig(observer="sosmo", scenarios=(s,), storage=journal, study_name="x")
        run_study(cfg, 5 * (i + 1), trajectories={s: traj})
    # new contents under the same path: another study, refused
    other = next(iter(chicane_pair(duration=1.0).values()))
    other.save(f)
    cfg = StudyConfig(observer="sosmo", scenarios=(str(f),), storage=journal, study_name="x")
    with pytest.raises(InputError, match="refusing to mix"):
        run_study(cfg, 20, trajectories={str(f): other})


_RACE = (
    "import sys; sys.path.insert(0, sys.argv[3]);"
    "from _tuning_synth import chicane_pair; from tuning.study import StudyConfig, open_study;"
    "from tuning.storage import open_storage; from models.errors import InputError;"
    "s = chicane_pair(duration=0.5);"
    "cfg = StudyConfig(observer='sosmo', scenarios=tuple(s), study_name='race',"
    " nrmse_limit=float(sys.argv[2]));"
    "storage, _ = open_storage(sys.argv[1])\n"
    + WAIT
    + "try:\n    open_study(cfg, storage); print('ran')\n"
    "except InputError: print('refused')"
)


@pytest.mark.parametrize("attempt", range(3))
def test_two_workers_creating_one_study_with_other_limits_one_is_refused(tmp_path, attempt):
    journal = str(tmp_path / "j.log")
    procs, _ = start_together(
        [[sys.executable, "-c", _RACE, journal, lim, str(ROOT / "tests")] for lim in ("10", "30")],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
    )
    outs = sorted(p.communicate(timeout=60)[0].strip() for p in procs)
    assert outs == ["ran", "refused"]
