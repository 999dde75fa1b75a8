"""``tuning.tune``: the files of a tune run, and presets that reproduce their trials."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from _tuning_synth import chicane_pair

import smo
from smo import presets
from smo.runs import run_presets
from tuning.objective import BIG
from tuning.pareto import front
from tuning.search import run_study
from tuning.study import StudyConfig
from tuning.sweep import random_settings, run_sweep
from tuning.tune import tables, tune


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for many small studies."""
    return chicane_pair(duration=1.5)


@pytest.mark.parametrize(
    "observer, scheme, init, form",
    [("fosmo", "euler", "ls-slope", "plain"), ("sosmo", "implicit", "ls-slope", "plain"),
     ("kalman", "euler", "ls-slope", "plain"), ("sosmo", "implicit", "ls-slope", "feedforward")],
)  # fmt: skip
def test_exported_presets_reproduce_their_trials(tmp_path, small, observer, scheme, init, form):
    """``smo.observe`` on an exported preset (its gains, init and scheme, as ``smo-tune
    observe --preset PATH`` runs it) gives the trial's stored objectives: aggregated here
    by hand from the per-lane metrics (tuning.objective table)."""
    cfg = StudyConfig(
        observer=observer,
        scenarios=tuple(small),
        storage=":memory:",
        batch=20,
        study_name="rep",
        scheme=scheme,
        form=form,
    )
    out = tune(cfg, 40, tmp_path, trajectories=small, baseline=False)
    assert set(out.presets) == {"fastest", "smoothest", "knee"}
    by_number = {t.number: t for t in out.result.study.trials}
    for path in out.presets.values():
        p = presets.load(path)
        assert (p.observer, p.init, p.scheme, p.form) == (observer, init, scheme, form)
        assert (f'scheme = "{scheme}"' in path.read_text()) == (scheme != "euler")
        assert ('form = "feedforward"' in path.read_text()) == (form == "feedforward")
        # the training cases' largest wheel acceleration, for `presets show`
        wdot = max(np.max(np.abs(np.diff(t.omega, axis=0))) / t.dt for t in small.values())
        assert p.notes["suite_omega_dot_max_rad_s2"] == pytest.approx(wdot, rel=1e-9)
        t_all, chat = [], []
        for traj in small.values():
            g = p.gains_for(traj)
            m = smo.observe(traj, g, init=p.init, scheme=p.scheme, form=p.form).metrics
            assert not m["diverged"].any() and m["settled"].all()
            t_all += m["t_settle"].tolist()
            chat += m["chattering"].tolist()
        trial = by_number[p.notes["trial"]]
        defined = [c for c in chat if not np.isnan(c)]  # undefined chattering drops out
        worst = max(defined) if defined else BIG
        np.testing.assert_allclose([max(t_all), worst], trial.values, rtol=1e-9, atol=0)
        assert trial.values[0] == pytest.approx(p.notes["t_settle_max_s"], rel=1e-12)
        assert trial.values[1] == pytest.approx(p.notes["chattering_max_N"], rel=1e-12)
    # the same through what `smo-tune observe --preset PATH` runs (each preset's own init
    # and scheme)
    paths = [str(p) for p in out.presets.values()]
    ms = [run_presets(traj, paths)[0] for traj in small.values()]
    for path in paths:
        p = presets.load(path)
        lanes = pd.concat([m[m["preset"] == p.name] for m in ms])
        assert (lanes["init"] == init).all() and (lanes["scheme"] == scheme).all()
        assert (lanes["form"] == form).all()
        np.testing.assert_allclose(
            [lanes["t_settle"].max(), lanes["chattering"].max()],
            by_number[p.notes["trial"]].values,
            rtol=1e-9,
            atol=0,
        )
    # without a baseline: no sweep files, an empty hypervolume record
    assert not (tmp_path / "baseline.csv").exists() and out.hypervolume == {}
    assert set(out.files) == {"trials", "pareto", "plot"}


def test_files_come_from_the_frames(tmp_path, small):
    """trials.csv is the study's Optuna ``trials_dataframe``, pareto.csv the front of the
    trials of every search seed,
    baseline.csv the same CSV text the streamed sweep writes for the same seed, and
    ``tables`` writes nothing."""
    cfg = StudyConfig(
        observer="sosmo", scenarios=tuple(small), storage=":memory:", batch=10, seed=5
    )
    out = tune(cfg, 20, tmp_path / "o", trajectories=small)
    assert (tmp_path / "o" / "pareto.png").stat().st_size > 0
    csv = pd.read_csv(tmp_path / "o" / "trials.csv")
    own = out.trials[out.trials["study"] == cfg.study_name]  # the study, not its replicates
    assert csv["number"].tolist() == own["number"].tolist()
    np.testing.assert_array_equal(csv["values_t_settle"], own["t_settle"])
    assert out.trials["seed"].nunique() == 3  # the front is that of every search seed
    pareto = pd.read_csv(tmp_path / "o" / "pareto.csv")
    assert pareto["number"].tolist() == front(out.trials)["number"].tolist()
    streamed = run_sweep(
        cfg.space,
        random_settings(cfg.space, 20, 5),
        small,
        out_csv=tmp_path / "streamed.csv",
        nrmse_limit=cfg.nrmse_limit,
    )
    assert (tmp_path / "o" / "baseline.csv").read_text() == streamed.path.read_text()
    hv = json.loads((tmp_path / "o" / "hypervolume.json").read_text())
    assert hv["budget"] == 20 and hv == out.hypervolume
    assert set(out.files) == {"trials", "pareto", "baseline", "hypervolume", "plot"}
    # pure: the tables of a finished study need no folder
    res = run_study(cfg, 20, trajectories=small)
    t = tables(res)
    assert t.baseline is None and t.hypervolume == {}
    assert set(t.presets) == set(t.picks) == {"fastest", "smoothest", "knee"}
    assert {p.name for p in t.presets.values()} == {
        f"{cfg.study_name}-{k}" for k in ("fastest", "smoothest", "knee")
    }
    assert set(tmp_path.iterdir()) == {tmp_path / "o", tmp_path / "streamed.csv"}


def test_an_out_folder_of_another_study_is_refused_untouched(tmp_path):
    from _tuning_synth import chicane_pair

    from models.errors import InputError
    from tuning.study import StudyConfig
    from tuning.tune import tune

    small = chicane_pair(duration=0.6)
    out = tmp_path / "out"
    cfg = StudyConfig(observer="sosmo", scenarios=tuple(small), study_name="first", batch=5)
    tune(cfg, 5, out, trajectories=small, baseline=False)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    other = StudyConfig(observer="sosmo", scenarios=tuple(small), study_name="second", batch=5)
    with pytest.raises(InputError, match=r"holds the outputs of another study \('first'\)"):
        tune(other, 5, out, trajectories=small, baseline=False)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    tune(cfg, 10, out, trajectories=small, baseline=False)  # the same study continues
    # outputs without a marker (e.g. written by hand or an older version) are refused too
    (out / "tune.json").unlink()
    with pytest.raises(InputError, match="does not name"):
        tune(cfg, 10, out, trajectories=small, baseline=False)


def test_tune_json_records_a_storage_url_with_its_password_masked(tmp_path):
    from tuning.tune import MARKER, claim_output

    small = chicane_pair(duration=0.6)
    url = "postgresql://user:secret@db.example/tuning"
    cfg = StudyConfig(observer="sosmo", scenarios=tuple(small), study_name="s", storage=url)
    out = tmp_path / "out"
    claim_output(out, cfg)
    text = (out / MARKER).read_text()
    assert "secret" not in text and json.loads(text)["storage"] == (
        "postgresql://user:***@db.example/tuning"
    )
    assert "secret" not in repr(cfg)
    # a marker written before masking names the same study: accepted, and rewritten
    (out / MARKER).write_text(json.dumps({"study_name": "s", "storage": url}))
    claim_output(out, cfg)
    assert "secret" not in (out / MARKER).read_text()


def test_a_refused_storage_or_study_writes_nothing_into_out(tmp_path):
    """Bad input is refused before ``out/`` is created: a --storage that is not a journal,
    and a storage holding the study with other settings; the corrected rerun into the
    same --out then runs (the old code wrote tune.json first and refused that rerun)."""
    from models.errors import InputError

    small = chicane_pair(duration=0.6)
    shared = tmp_path / "shared.log"

    def cfg(**kw):
        return StudyConfig(observer="sosmo", scenarios=tuple(small), batch=5, **kw)

    tune(cfg(storage=str(shared)), 5, tmp_path / "first", trajectories=small, baseline=False)
    out = tmp_path / "out"
    with pytest.raises(InputError, match="refusing to mix it"):
        tune(cfg(storage=str(shared), nrmse_limit=30), 5, out, trajectories=small, baseline=False)
    assert not out.exists()
    notes = tmp_path / "notes.json"
    notes.write_text('{"a": 1}\n')
    with pytest.raises(InputError, match="is not an Optuna journal"):
        tune(cfg(storage=str(notes)), 5, out, trajectories=small, baseline=False)
    assert not out.exists() and notes.read_text() == '{"a": 1}\n'
    tune(cfg(storage=str(tmp_path / "new.log")), 5, out, trajectories=small, baseline=False)
    assert (out / "tune.json").exists() and (out / "trials.csv").exists()


def test_a_slip_regime_study_trades_nrmse_against_the_fast_part(tmp_path, small):
    """Under the slip regime (tuning.regime) the trials' two values are nrmse_force and
    fast_rms (the max over wheels and cases of each, aggregated here by hand from
    ``smo.observe``), "settled" is no constraint, and the picks are ``accurate``,
    ``smoothest``, ``knee``, each recording its regime and figures."""
    cfg = StudyConfig(
        observer="kalman",
        scenarios=tuple(small),
        storage=":memory:",
        batch=20,
        study_name="slip",
        regime="slip",
    )
    assert cfg.objectives == ("nrmse_force", "fast_rms") and not cfg.require_convergence
    assert cfg.identity()["objectives"] == ["nrmse_force", "fast_rms"]
    out = tune(cfg, 40, tmp_path, trajectories=small, baseline=False)
    assert set(out.presets) == {"accurate", "smoothest", "knee"}
    by_number = {t.number: t for t in out.result.study.trials}
    for kind, path in out.presets.items():
        p = presets.load(path)
        assert p.regime == "slip" and p.notes["pick"] == kind
        assert 'regime = "slip"' in path.read_text()
        nr, fast = [], []
        for traj in small.values():
            g = p.gains_for(traj)
            m = smo.observe(traj, g, init=p.init, scheme=p.scheme, form=p.form).metrics
            nr += m["nrmse_force"].tolist()
            fast += m["fast_rms"].tolist()
        trial = by_number[p.notes["trial"]]
        np.testing.assert_allclose([max(nr), max(fast)], trial.values, rtol=1e-9, atol=0)
        assert trial.values[1] == pytest.approx(p.notes["fast_rms_max_N"], rel=1e-12)
        assert trial.constraints["settled"] == 0.0  # never binding without convergence
    acc = by_number[presets.load(out.presets["accurate"]).notes["trial"]].values
    smooth = by_number[presets.load(out.presets["smoothest"]).notes["trial"]].values
    assert acc[0] <= smooth[0] and smooth[1] <= acc[1]


def test_a_reused_replicate_must_match_its_settings_and_budget(tmp_path):
    """The replicate ``<study>-seed<k>`` a rerun reuses is checked before the main search:
    another run that extended it (main 8d1039e reused it silently and the hypervolume
    changed under "budget 5"), or one of other settings, is refused in one line."""
    import dataclasses

    from models.errors import InputError

    small = chicane_pair(duration=0.6)

    def cfg(**kw):
        base = {"observer": "sosmo", "scenarios": tuple(small), "batch": 5, "seed": 1}
        return StudyConfig(study_name="foo", storage=str(tmp_path / "j.log"), **{**base, **kw})

    def main_trials() -> int:
        from tuning.storage import open_storage

        storage, _ = open_storage(str(tmp_path / "j.log"))
        return sum(len(s.trials) for s in optuna_studies(storage) if s.study_name == "foo")

    rep = dataclasses.replace(cfg(), seed=2, study_name="foo-seed2")
    run_study(rep, 10, trajectories=small)  # extended by another run
    budget = r"'foo-seed2' holds 10 completed trials, more than the budget of every seed \(5"
    with pytest.raises(InputError, match=budget):
        tune(cfg(), 5, tmp_path / "o", trajectories=small, seeds=2)
    assert not (tmp_path / "o").exists() and main_trials() == 0  # before the main search
    other = dataclasses.replace(cfg(nrmse_limit=30.0), seed=3, study_name="foo-seed3")
    run_study(other, 5, trajectories=small)
    with pytest.raises(InputError, match="foo-seed3"):
        tune(cfg(), 10, tmp_path / "o", trajectories=small, seeds=3)
    assert not (tmp_path / "o").exists() and main_trials() == 0


def optuna_studies(storage):
    import optuna

    return [optuna.load_study(study_name=s.study_name, storage=storage)
            for s in storage.get_all_studies()]  # fmt: skip


def test_a_moved_output_folder_resumes(tmp_path):
    """tune.json names the default journal relative to --out, so a moved folder resumes
    (main 8d1039e stored the absolute path and refused it as "another study"); a marker
    of that version, naming where the folder was, is accepted and rewritten."""
    small = chicane_pair(duration=0.6)
    cfg = StudyConfig(observer="sosmo", scenarios=tuple(small), study_name="mv", batch=5)
    tune(cfg, 5, tmp_path / "a", trajectories=small, baseline=False)
    assert json.loads((tmp_path / "a" / "tune.json").read_text())["storage"] == "journal.log"
    (tmp_path / "a").rename(tmp_path / "b")
    assert len(tune(cfg, 10, tmp_path / "b", trajectories=small, baseline=False).trials) == 10
    old = {"study_name": "mv", "storage": str(tmp_path / "a" / "journal.log")}  # absolute
    (tmp_path / "b" / "tune.json").write_text(json.dumps(old))
    (tmp_path / "b").rename(tmp_path / "c")
    assert len(tune(cfg, 10, tmp_path / "c", trajectories=small, baseline=False).trials) == 10
    assert json.loads((tmp_path / "c" / "tune.json").read_text())["storage"] == "journal.log"
