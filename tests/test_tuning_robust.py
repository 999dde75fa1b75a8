"""Robust tuning: suites in the objective, the study identity, test-suite validation,
several seeds, and the ``tune`` command's defaults (issue 10).

Every suite here is made of short synthetic trajectories (``models.synthetic``, exact
wheel spin for a prescribed force) saved as ``.npz`` and named by ``file =`` entries, so
nothing is simulated; the per-case figures are checked against direct ``smo.observe``
calls with the case's own encoder and observer model.
"""

from __future__ import annotations

import json

import numpy as np
import optuna
import pandas as pd
import pytest
from _tuning_synth import chicane_like

import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo import presets
from studies.cli import main
from tuning import cli as tuning_cli
from tuning.aggregate import allowed_unsettled
from tuning.objective import Evaluator
from tuning.search import run_study
from tuning.space import SearchSpace
from tuning.storage import open_storage
from tuning.study import StudyConfig, open_study
from tuning.suite_file import load as load_suite
from tuning.tune import tune
from tuning.validate import validate_front

TRAIN = """
name = "mini-train"
seed = 3
[vary]
encoder = ["enc-2048-noisy", "abs-96"]
model_inertia = [0.9, 1.1]
model_radius = [0.98, 1.02]
[[scenario]]
file = "syn-60.npz"
variants = 2
[[scenario]]
file = "syn-80.npz"
variants = 2
"""

TEST = """
name = "mini-test"
seed = 4
nominal_first = false
encoder = "enc-2048"
[vary]
model_inertia = [0.9, 1.1]
[[scenario]]
file = "syn-70.npz"
variants = 2
"""


@pytest.fixture(scope="module")
def suites(tmp_path_factory):
    d = tmp_path_factory.mktemp("suites")
    for kmh in (60, 70, 80):
        chicane_like(float(kmh), duration=1.5).save(d / f"syn-{kmh}.npz")
    (d / "train.toml").write_text(TRAIN)
    (d / "test.toml").write_text(TEST)
    # a hard case: a 2 kN force step, far beyond what chicanes ask of beta
    hard = synthetic("step", fx=2000.0, t_step=0.5, duration=1.5, omega0=60.0)
    hard.save(d / "hard.npz")
    (d / "hard.toml").write_text('name = "hard"\n[[scenario]]\nfile = "hard.npz"\n')
    return d


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "cache"))


def _settings(space, n=6, seed=0):
    return space.sample_random(n, seed)


# -- the objective on a suite ----------------------------------------------------------
def test_each_case_is_measured_by_its_encoder_and_observed_with_its_model(suites):
    s = load_suite(suites / "train.toml")
    trajs = s.trajectories()
    space = SearchSpace.default("sosmo")
    S = _settings(space)
    ev = Evaluator(space, trajs, encoders=s.encoders(), mismatches=s.mismatches())
    res = ev(S)
    for c in s:
        m = smo.observe(
            trajs[c.label],
            space.to_gains(S, trajs[c.label]),
            encoder=c.encoder,
            mismatch=c.mismatch,
            init="ls-slope",
        ).metrics
        worst = m.groupby("setting")[["t_settle", "nrmse_force"]].max()
        # the same calls, up to the rounding a compiled kernel may differ by (smo.observe)
        np.testing.assert_allclose(res[f"t_settle@{c.label}"], worst["t_settle"], rtol=1e-9)
        np.testing.assert_allclose(res[f"nrmse_force@{c.label}"], worst["nrmse_force"], rtol=1e-9)
        settled = m.groupby("setting")["settled"].all().to_numpy(float)
        np.testing.assert_array_equal(res[f"settled@{c.label}"], settled)
    # the sensor matters: the same gains measured ideally give other figures
    ideal = Evaluator(space, trajs)(S)
    lab = s.labels[1]  # a variant: its own encoder and model
    assert not np.allclose(ideal[f"chattering@{lab}"], res[f"chattering@{lab}"])


def test_fosmo_lambda3_follows_from_the_observers_own_wheel_model(suites):
    s = load_suite(suites / "train.toml")
    trajs = s.trajectories()
    space = SearchSpace.default("fosmo")
    S = _settings(space, 4)
    res = Evaluator(space, trajs, encoders=s.encoders(), mismatches=s.mismatches())(S)
    c = s.cases[1]
    traj = trajs[c.label]
    U_hat = -(traj.radius * c.mismatch["radius"]) / (traj.inertia * c.mismatch["inertia"])
    gains = smo.FOSMOGains.from_damping(
        S["lambda1"].to_numpy()[:, None],
        S["lambda2"].to_numpy()[:, None],
        S["zeta"].to_numpy()[:, None],
        U_hat,
    )
    m = smo.observe(traj, gains, encoder=c.encoder, mismatch=c.mismatch, init="ls-slope").metrics
    np.testing.assert_allclose(
        res[f"t_settle@{c.label}"], m.groupby("setting")["t_settle"].max(), rtol=0
    )


def test_quantile_aggregate_and_its_settling_allowance(suites):
    s = load_suite(suites / "train.toml")
    trajs = s.trajectories()
    space = SearchSpace.default("sosmo")
    S = _settings(space, 8, seed=2)
    kw = dict(encoders=s.encoders(), mismatches=s.mismatches())
    worst = Evaluator(space, trajs, **kw)(S)
    med = Evaluator(space, trajs, aggregate="median", **kw)(S)
    per_case = np.stack([worst[f"t_settle@{c}"] for c in s.labels], axis=1)
    np.testing.assert_allclose(med["t_settle"], np.median(per_case, axis=1), rtol=1e-12)
    np.testing.assert_allclose(worst["t_settle"], per_case.max(axis=1), rtol=0)
    unsettled = np.stack([1 - worst[f"settled@{c}"] for c in s.labels], axis=1).sum(axis=1)
    allowed = allowed_unsettled(len(s), "median")
    np.testing.assert_array_equal(med["c_settled"], unsettled - allowed)
    np.testing.assert_array_equal(worst["c_settled"], worst["n_unsettled"])
    with pytest.raises(InputError, match="Evaluator.aggregate must be one of"):
        Evaluator(space, trajs, aggregate="mean")
    with pytest.raises(InputError, match="names unknown scenarios"):
        Evaluator(space, trajs, encoders={"nope#0": None})


# -- the study -------------------------------------------------------------------------
def test_study_identity_names_the_suite_and_the_aggregate(suites):
    s = load_suite(suites / "train.toml")
    cfg = StudyConfig(observer="sosmo", suite=s, storage=":memory:")
    assert cfg.scenarios == tuple(s.labels)
    assert cfg.study_name == "sosmo-mini-train"
    assert cfg.identity()["scenarios"] == [s.identity()]
    q = StudyConfig(observer="sosmo", suite=s, aggregate="q90")
    assert q.study_name == "sosmo-mini-train-q90"
    assert q.identity()["aggregates"]["t_settle"] == "q90"
    assert cfg.identity()["aggregates"]["t_settle"] == "max"
    storage, _ = open_storage(":memory:")
    open_study(cfg, storage)
    other = StudyConfig(observer="sosmo", suite=s, aggregate="q90", study_name=cfg.study_name)
    with pytest.raises(InputError, match="aggregate q90"):
        open_study(other, storage)
    edited = load_suite(suites / "train.toml").cases[:3]
    cut = StudyConfig(observer="sosmo", study_name=cfg.study_name)
    cut.suite = None
    cut.scenarios = tuple(c.label for c in edited)
    with pytest.raises(InputError, match="refusing to mix"):
        open_study(cut, storage)


def test_workers_without_a_seed_get_distinct_recorded_seeds(suites):
    s = load_suite(suites / "train.toml")
    a = StudyConfig(observer="sosmo", suite=s, seed=None, storage=":memory:", batch=5)
    b = StudyConfig(observer="sosmo", suite=s, seed=None, storage=":memory:", batch=5)
    assert isinstance(a.seed, int) and a.seed != b.seed
    res = run_study(a, 10, trajectories=s.trajectories())
    seeds = {t.user_attrs.get("sampler_seed") for t in res.study.trials}
    assert seeds == {a.seed}


# -- validation on the test suite --------------------------------------------------------
def test_tune_scores_every_front_point_and_preset_on_the_test_suite(tmp_path, suites):
    train, test = load_suite(suites / "train.toml"), load_suite(suites / "test.toml")
    cfg = StudyConfig(observer="sosmo", suite=train, storage=":memory:", batch=20, seed=1)
    out = tune(cfg, 60, tmp_path / "o", baseline=False, test_suite=test)
    v = out.validation
    assert v is not None and len(v.gap) == len(out.front)
    # the training figures are those of the trials (and pareto.csv keeps them)
    np.testing.assert_allclose(v.gap["t_settle_train"], out.front["t_settle"], rtol=1e-12)
    np.testing.assert_allclose(v.gap["chattering_train"], out.front["chattering"], rtol=1e-12)
    pareto = pd.read_csv(tmp_path / "o" / "pareto.csv")
    assert "t_settle_test" not in pareto.columns
    gap = pd.read_csv(tmp_path / "o" / "generalisation.csv")
    assert len(gap) == len(out.front) and (tmp_path / "o" / "generalisation.png").is_file()
    # test figures: the preset run on the test cases by hand
    test_trajs = test.trajectories()
    for kind, path in out.presets.items():
        p = presets.load(path)
        val = p.validated
        assert val["train_suite"] == "mini-train" and val["test_suite"] == "mini-test"
        assert val["train_suite_id"] == train.identity()
        worst = 0.0
        for c in test:
            traj = test_trajs[c.label]
            m = smo.observe(
                traj, p.gains_for(traj), encoder=c.encoder, mismatch=c.mismatch, init=p.init
            ).metrics
            worst = max(worst, m["t_settle"].max())
        assert val["test"]["t_settle_max_s"] == pytest.approx(worst, rel=1e-5)
        assert val["train"]["t_settle_max_s"] == pytest.approx(p.notes["t_settle_max_s"], rel=1e-5)
        assert set(val["condition_24"]) == {"train", "test"}
        assert val["generalises"] == (val["verdict"] == "generalises")


def test_a_preset_that_breaks_on_the_test_suite_is_flagged(suites):
    train, hard = load_suite(suites / "train.toml"), load_suite(suites / "hard.toml")
    cfg = StudyConfig(observer="sosmo", suite=train, storage=":memory:")
    front = pd.DataFrame({"alpha": [5.0], "beta": [100.0], "tau": [0.05], "number": [0]})
    picks = {"knee": 0}
    found = {"knee": presets.Preset("k", "sosmo", {"alpha": 5.0, "beta": 100.0, "tau": 0.05})}
    v = validate_front(cfg, front, picks, found, train.trajectories(), hard, hard.trajectories())
    table = v.presets["knee"].validated
    assert table["generalises"] is False
    assert table["verdict"].startswith("does not generalise: ")
    # beta = 100 is far below r |Fx| / J = 0.29 * 2000 / 0.9 on the hard case
    cond = table["condition_24"]["test"]
    assert cond["phi_max"] == pytest.approx(0.29 * 2000.0 / 0.9, rel=1e-6)
    assert cond["margin"] < 1 and cond["holds"] is False
    assert not v.gap["feasible_test"].iloc[0]


# -- baselines -------------------------------------------------------------------------
def test_three_seeds_of_search_and_sweep(tmp_path, suites):
    s = load_suite(suites / "train.toml")
    cfg = StudyConfig(observer="fosmo", suite=s, batch=10, seed=7)
    out = tune(cfg, 20, tmp_path / "o", seeds=3)
    hv = json.loads((tmp_path / "o" / "hypervolume.json").read_text())
    assert hv["seeds"] == [7, 8, 9]
    assert len(hv["hv_search"]) == 3 and len(hv["hv_sweep"]) == 3
    assert hv["verdict"] in ("beats", "ties", "loses") and hv["budget"] == 20
    assert hv["search"]["min"] <= hv["search"]["mean"] <= hv["search"]["max"]
    journal = str(tmp_path / "o" / "journal.log")
    names = {x.study_name for x in optuna.get_all_study_summaries(journal_storage(journal))}
    assert names == {cfg.study_name, f"{cfg.study_name}-seed8", f"{cfg.study_name}-seed9"}
    assert len(pd.read_csv(tmp_path / "o" / "baseline.csv")) == 20
    assert out.hypervolume == hv
    # the front and its presets come from every search seed
    assert set(out.trials["study"]) == names and len(out.trials) == 60
    from tuning.pareto import front

    np.testing.assert_array_equal(front(out.trials)["number"], out.front["number"])
    for p in out.presets.values():
        assert presets.load(p).notes["study"] in names


def journal_storage(path: str):
    storage, _ = open_storage(path)
    return storage


# -- the command -----------------------------------------------------------------------
def test_tune_without_scenarios_runs_on_the_default_training_suite(
    tmp_path, suites, monkeypatch, capsys
):
    asked = []
    real = tuning_cli.load_suite

    def fake(name):
        asked.append(str(name))
        return real(suites / ("train.toml" if name == "train" else "test.toml"))

    monkeypatch.setattr(tuning_cli, "load_suite", fake)
    args = ["tune", "--observer", "sosmo", "--trials", "20", "--batch", "10", "--seeds", "1"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 0
    assert asked == ["test", "train"]  # the test suite is checked before any work
    err = capsys.readouterr().err
    assert "on suite mini-train (4 cases)" in err and "seed " in err
    marker = json.loads((tmp_path / "o" / "tune.json").read_text())
    assert marker["study_name"] == "sosmo-mini-train"
    for p in (tmp_path / "o" / "presets").glob("*.toml"):
        assert presets.load(p).validated["test_suite"] == "mini-test"
    # --suite FILE and --test-suite none
    asked.clear()
    monkeypatch.setattr(tuning_cli, "load_suite", real)
    more = ["--suite", str(suites / "test.toml"), "--test-suite", "none"]
    assert main([*args, *more, "--out", str(tmp_path / "p")]) == 0
    assert not (tmp_path / "p" / "generalisation.csv").exists()


def test_tune_sensor_picks_the_class_suites_and_its_presets_record_the_class(
    tmp_path, suites, monkeypatch, caplog
):
    asked = []
    real = tuning_cli.load_suite
    abs48 = {"train-abs-48": TRAIN, "test-abs-48": TEST}

    def fake(name):  # the class's suites, built from the mini ones with sensor = abs-48
        asked.append(str(name))
        text = abs48[name].replace('encoder = "enc-2048"\n', "")
        text = text.replace('encoder = ["enc-2048-noisy", "abs-96"]\n', "")
        (tmp_path / f"{name}.toml").write_text('sensor = "abs-48"\n' + text)
        (tmp_path / f"{name}.toml").write_text(
            (tmp_path / f"{name}.toml").read_text().replace('file = "', f'file = "{suites}/')
        )
        return real(tmp_path / f"{name}.toml")

    monkeypatch.setattr(tuning_cli, "load_suite", fake)
    args = ["tune", "--observer", "sosmo", "--trials", "20", "--batch", "10", "--seeds", "1"]
    assert main([*args, "--sensor", "abs-48", "--out", str(tmp_path / "o")]) == 0
    assert asked == ["test-abs-48", "train-abs-48"]
    found = list((tmp_path / "o" / "presets").glob("*.toml"))
    assert found and all(presets.load(p).sensor == "abs-48" for p in found)
    # running such a preset on another class works and says so in one line
    knee = next(p for p in found if p.stem.endswith("-knee"))
    traj = suites / "syn-60.npz"
    obs = ["observe", "--trajectory", str(traj), "--preset", str(knee), "--no-plots"]
    caplog.clear()
    assert main([*obs, "--encoder", "enc-2048", "--out", str(tmp_path / "k")]) == 0
    said = [r.getMessage() for r in caplog.records if "tuned for sensor" in r.getMessage()]
    assert said == [f"preset {knee.stem} was tuned for sensor abs-48; running it on enc-2048"]
    caplog.clear()
    assert main([*obs, "--encoder", "abs-48", "--out", str(tmp_path / "k2")]) == 0
    assert not [r for r in caplog.records if "tuned for sensor" in r.getMessage()]


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--sensor", "laser"], "--sensor must be one of enc-2048, abs-48"),
        (["--sensor", "abs-48", "--suite", "train"], "its sensor class is enc-2048, not --sensor"),
        (["--sensor", "abs-48", "--scenarios", "brake"], "give --sensor or --scenarios, not"),
        (["--aggregate", "mean"], "--aggregate must be one of max, q90, q75, median"),
        (["--suite", "no-such"], "--suite: 'no-such' is neither a shipped suite"),
        (["--test-suite", "no-such"], "--suite: 'no-such' is neither a shipped suite"),
        (["--seeds", "0"], "--seeds must be an integer in [1, 10], got 0"),
        (["--suite", "train", "--scenarios", "brake"], "give --scenarios or --suite, not both"),
    ],
)
def test_bad_suite_flags_exit_2(tmp_path, capsys, extra, match):
    args = ["tune", "--observer", "sosmo", "--trials", "4", "--out", str(tmp_path / "o")]
    assert main([*args, *extra]) == 2
    err = capsys.readouterr().err
    assert match in err, err


def test_bench_tune_smoke(capsys):
    """benchmarks/bench_tune.py --quick runs end to end on a synthetic suite."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "bench_tune.py"
    spec = importlib.util.spec_from_file_location("bench_tune", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--quick", "--trials", "40", "--batch", "20", "--naive-trials", "2"]) == 0
    out = capsys.readouterr().out
    assert "suite bench-quick: 6 trajectories" in out and "where the time goes" in out


def test_without_a_feasible_trial_the_closest_one_says_what_breaks(tmp_path, suites):
    hard = load_suite(suites / "hard.toml")
    cfg = StudyConfig(observer="sosmo", suite=hard, storage=":memory:", batch=10, nrmse_limit=0.01)
    out = tune(cfg, 10, tmp_path / "o", baseline=False, test_suite=hard)
    assert not len(out.front) and not out.presets and out.validation is None
    assert out.closest.startswith("the closest, trial ")
    assert "> 0.01 % on hard#0" in out.closest
