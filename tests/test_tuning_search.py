"""The Optuna study: batched ask/tell, presets, storages, resume, refusal, crash, workers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
from _tuning_synth import chicane_like, chicane_pair

from models.errors import InputError
from tuning.objective import Evaluator
from tuning.search import (
    StudyConfig,
    enqueue_presets,
    make_sampler,
    open_storage,
    open_study,
    paper_presets,
    preset_params,
    run_study,
)
from tuning.space import SearchSpace, settings_from_params

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for many small studies."""
    return {"syn-60": chicane_like(60.0, duration=1.5), "syn-80": chicane_like(80.0, duration=1.5)}


def _values(study):
    from optuna.trial import TrialState

    return {
        t.number: (tuple(t.values), dict(t.params), dict(t.constraints))
        for t in study.get_trials(states=(TrialState.COMPLETE,))
    }


def test_batched_study_tells_what_the_evaluator_computes(small):
    cfg = StudyConfig(
        observer="sosmo", scenarios=tuple(small), storage=":memory:", batch=16, seed=3
    )
    res = run_study(cfg, 40, trajectories=small)
    study = res.study
    trials = res.trials()
    assert len(trials) == 40 and sorted(res.told) == list(range(40))
    # the paper presets were enqueued first: trials 0 and 1, at their exact gains
    presets = paper_presets("sosmo")
    assert presets == ["paper-sosmo-60", "paper-sosmo-80"]
    assert trials.loc[trials["preset"] != "", "number"].tolist() == [0, 1]
    from smo import presets as registry

    for num, name in enumerate(presets):
        p = registry.load(name).params
        assert trials.loc[num, ["alpha", "beta", "tau"]].tolist() == [
            p["alpha"],
            p["beta"],
            p["tau"],
        ]
    # every trial's values and constraints are the objective of its own params
    space = cfg.space
    settings = settings_from_params(space, [t.params for t in study.trials])
    want = Evaluator(space, small).__call__(settings)
    got = np.array([t.values for t in study.trials])
    np.testing.assert_allclose(got, want[["t_conv", "chattering"]].to_numpy(), rtol=1e-12)
    for t, (_, row) in zip(study.trials, want.iterrows()):
        assert t.constraints == {
            "nrmse": row["c_nrmse"],
            "diverged": row["c_diverged"],
            "converged": row["c_converged"],
        }
    # NSGA-II generations: population = batch
    assert isinstance(study.sampler, optuna.samplers.NSGAIISampler)


def test_fosmo_split_presets_map_exactly(small):
    space = SearchSpace.default("fosmo", "front-rear")
    from smo import presets

    traj = small["syn-60"]
    params = preset_params(space, presets.load("paper-fosmo-80"), traj)
    assert params == {
        "lambda1_front": 1.2,
        "lambda1_rear": 1.2,
        "lambda2_front": 150.0,
        "lambda2_rear": 150.0,
        "zeta_front": 1.0,
        "zeta_rear": 1.0,
    }
    # and the gains built from them equal the preset's own resolution
    g = space.to_gains(pd.DataFrame([params]), traj).broadcast()
    ref = presets.load("paper-fosmo-80").gains_for(traj).broadcast(1)
    for k in ("lambda1", "lambda2", "lambda3"):
        np.testing.assert_allclose(g[k], ref[k], rtol=1e-13)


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
    refused(r"was run with init 'paper'.*pass --init paper to continue it", init="truth")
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
    from tuning.search import open_storage

    storage, _ = open_storage(str(tmp_path / "k.log"))
    study = optuna.create_study(storage=storage, directions=["minimize"])
    calls.clear()
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=3)
    assert len(calls) == 3


def test_storages_and_samplers(tmp_path):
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
    with pytest.raises(InputError, match="cannot open journal file"):
        open_storage(str(bad))
    with pytest.raises(InputError, match="unknown sampler 'cmaes'; valid: nsga2, tpe, gp, random"):
        make_sampler("cmaes")
    assert isinstance(make_sampler("tpe"), optuna.samplers.TPESampler)
    try:
        import torch  # noqa: F401
    except ImportError:
        with pytest.raises(InputError, match="gp needs torch"):
            make_sampler("gp")
    with pytest.raises(InputError, match="--trials must be an integer >= 1"):
        run_study(StudyConfig(observer="sosmo", storage=":memory:"), 0, trajectories={})
    with pytest.raises(InputError, match="--batch"):
        StudyConfig(observer="sosmo", batch=0)


@pytest.mark.parametrize("sampler", ["tpe", "random"])
def test_other_samplers_run(small, sampler):
    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=":memory:", sampler=sampler, batch=8
    )
    res = run_study(cfg, 16, trajectories=small)
    assert len(res.trials()) == 16


def test_init_is_recorded_checked_and_labelled(small, caplog):
    import logging

    from tuning.search import ATTR

    # default: the presets' own init, so the preset trials carry their plain names
    cfg = StudyConfig(observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=10)
    assert cfg.init == "finite-difference"
    res = run_study(cfg, 10, trajectories=small)
    assert res.study.user_attrs[ATTR]["init"] == "finite-difference"
    tr = res.trials()
    presets = tr[tr["preset"] != ""]
    assert presets["preset_label"].tolist() == ["paper-fosmo-60", "paper-fosmo-80"]
    assert (presets["n_unconverged"] == 0).all()  # they converge from their own init
    # --init paper: the presets are still enqueued, evaluated from x2_hat(0) = 0, said so
    caplog.set_level(logging.INFO, logger="tuning.search")
    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=10, init="paper"
    )
    res = run_study(cfg, 10, trajectories=small)
    assert "declares init 'finite-difference'; evaluated under the study's init 'paper'" in (
        caplog.text
    )
    tr = res.trials()
    presets = tr[tr["preset"] != ""]
    assert presets["preset_label"].tolist() == [
        "paper-fosmo-60 (init paper)",
        "paper-fosmo-80 (init paper)",
    ]
    assert (presets["n_unconverged"] == 8).all()  # condition (13) fails at t = 0
    with pytest.raises(InputError, match="unknown init 'zero'; valid: paper, finite-difference"):
        StudyConfig(observer="fosmo", init="zero")


def test_study_recorded_before_init_counts_as_paper(small):
    from tuning.search import ATTR

    storage, _ = open_storage(":memory:")
    old = StudyConfig(observer="sosmo", scenarios=tuple(small), study_name="old")
    study = open_study(old, storage)
    legacy = {k: v for k, v in old.identity().items() if k != "init"}
    study.set_user_attr(ATTR, legacy)  # as written by smo-tune before init was recorded
    open_study(StudyConfig(observer="sosmo", scenarios=tuple(small), study_name="old"), storage)
    fd = StudyConfig(
        observer="sosmo", scenarios=tuple(small), study_name="old", init="finite-difference"
    )
    with pytest.raises(InputError, match="was run with init 'paper'"):
        open_study(fd, storage)


def test_exported_presets_reproduce_their_trials(tmp_path, small):
    """``smo.observe`` on an exported preset (its gains and init, as ``smo-tune observe
    --preset PATH`` runs it) gives the trial's stored objectives: aggregated here by hand
    from the per-lane metrics (tuning.objective table)."""
    import smo
    from smo import presets
    from tuning.search import tune

    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=20, study_name="rep"
    )
    out = tune(cfg, 40, tmp_path, trajectories=small, baseline=False)
    assert set(out.presets) == {"fastest", "smoothest", "knee"}
    by_number = {t.number: t for t in out.result.study.trials}
    for path in out.presets.values():
        p = presets.load(path)
        assert p.init == "finite-difference"
        t_all, chat = [], []
        for traj in small.values():
            m = smo.observe(traj, p.gains_for(traj), init=p.init).metrics
            assert not m["diverged"].any() and m["converged"].all()
            t_all += m["t_conv"].tolist()
            chat += m["chattering"].tolist()
        trial = by_number[p.notes["trial"]]
        np.testing.assert_allclose([max(t_all), np.mean(chat)], trial.values, rtol=1e-9, atol=0)
        assert trial.values[0] == pytest.approx(p.notes["t_conv_max_s"], rel=1e-12)
    # the same through what `smo-tune observe --preset PATH` runs (each preset's own init)
    from smo.cli import run_presets

    paths = [str(p) for p in out.presets.values()]
    ms = [run_presets(traj, paths)[0] for traj in small.values()]
    for path in paths:
        p = presets.load(path)
        lanes = pd.concat([m[m["preset"] == p.name] for m in ms])
        assert (lanes["init"] == "finite-difference").all()
        np.testing.assert_allclose(
            [lanes["t_conv"].max(), lanes["chattering"].mean()],
            by_number[p.notes["trial"]].values,
            rtol=1e-9,
            atol=0,
        )


def test_enqueue_presets_is_idempotent(small):
    cfg = StudyConfig(observer="fosmo", scenarios=tuple(small), storage=":memory:")
    storage, _ = open_storage(":memory:")
    study = open_study(cfg, storage)
    assert enqueue_presets(study, cfg.space, small["syn-60"]) == [
        "paper-fosmo-60",
        "paper-fosmo-80",
    ]
    assert enqueue_presets(study, cfg.space, small["syn-60"]) == []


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
        "tuning.cli",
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
    assert 160 <= len(complete) <= 160 + 2 * 10  # at most one batch of overshoot per worker
    pids = {p.pid for p in procs}
    owners = {int(t.user_attrs["worker"].rsplit(":", 1)[1]) for t in complete}
    assert owners == pids  # both workers contributed
    # no lost or mixed results: every trial's values are the objective of its own params
    from models.trajectory import Trajectory

    trajs = {s: Trajectory.load(s) for s in scen.split(",")}
    space = SearchSpace.default("sosmo")
    want = Evaluator(space, trajs)(settings_from_params(space, [t.params for t in complete]))
    np.testing.assert_allclose(
        [t.values for t in complete], want[["t_conv", "chattering"]].to_numpy(), rtol=1e-12
    )
