"""A reduced Pareto study end to end on synthetic trajectories: files, presets, cache."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from studies import spec as spec_mod
from studies import tuning_runs
from studies.runner import run
from studies.schema import estimator_label

STUDY = """
[study]
name = "mini-pareto"
kind = "pareto"

[tuning]
observers = ["fosmo", "sosmo"]
scenarios = ["a.npz", "b.npz"]
trials = TRIALS
batch = 4
seed = 3
workers = 1

[baseline]
presets = ["paper-fosmo-60", "paper-sosmo-60"]
random_sweep = true
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("pareto")
    synthetic("sine", duration=1.5, fx=200.0, fx_offset=60.0, freq=0.5, omega0=57.0).save(
        d / "a.npz"
    )
    synthetic("step", duration=1.5, fx=250.0, t_step=0.7, omega0=60.0).save(d / "b.npz")
    (d / "p8.toml").write_text(STUDY.replace("TRIALS", "8"))
    (d / "p9.toml").write_text(STUDY.replace("TRIALS", "9"))
    mp = pytest.MonkeyPatch()
    mp.setenv("SMO_TUNE_CACHE", str(d / "cache"))
    md = run(spec_mod.load(d / "p8.toml"), d / "out", quiet=True)
    yield d, md
    mp.undo()


def test_report_files_presets_and_columns(setup):
    d, md = setup
    out = md.parent
    man = json.loads((out / "study.json").read_text())
    assert man["study"] == "mini-pareto"
    text = md.read_text()
    for obs in ("fosmo", "sosmo"):
        assert f"](figures/pareto-{obs}.png)" in text
        trials = pd.read_csv(out / f"data/pareto-{obs}-trials.csv")
        assert len(trials) == 8 * 3 and trials["seed"].nunique() == 3  # every search seed
        assert {"number", "t_settle", "chattering", "nrmse_force", "feasible", "preset"} <= set(
            trials.columns
        )
        # the paper presets were enqueued first, so they are on the chart
        assert {f"paper-{obs}-60", f"paper-{obs}-80"} <= set(trials["preset"].dropna())
        cmp = pd.read_csv(out / f"data/pareto-{obs}-presets.csv")
        assert cmp["preset"].iloc[0] == f"paper-{obs}-60"
        for col in ("t_settle@a", "chattering@b", "nrmse_force@a", "feasible"):
            assert col in cmp.columns
        # the zero estimator beside the presets: never feasible; its NRMSE is 100 % when
        # every wheel carries the same force (one wheel's RMS is then the force scale)
        zero = cmp[cmp["kind"] == "zero estimator"].iloc[0]
        assert not zero["feasible"] and zero["nrmse_force"] >= 100.0 - 1e-9
        assert zero["n_unsettled"] > 0
        assert "| zero estimator | zero estimator |" in text
    # both fronts compared at matched convergence time, one start for both
    c = pd.read_csv(out / "data/pareto-claims.csv").iloc[0]
    assert c["claim"] == "sosmo-less-chattering-matched" and "init ls-slope" in c["paper"]
    assert "at matched convergence time" in text
    hv = pd.read_csv(out / "data/pareto-hypervolume.csv")
    assert list(hv["observer"]) == ["fosmo", "sosmo"]
    assert {"hv_search_mean", "hv_random_sweep_min", "hv_random_sweep_max"} <= set(hv.columns)
    assert (hv["seeds"] == 3).all() and set(hv["verdict"]) <= {"beats", "ties", "loses"}
    # recommended presets are copied into the report and load as presets
    from smo import presets

    for p in sorted((out / "presets").glob("*.toml")):
        pr = presets.load(p)
        assert pr.observer in ("fosmo", "sosmo") and p.stem.startswith("mini-pareto-")


def test_tuning_is_cached_and_a_changed_spec_recomputes(setup):
    d, _ = setup
    s8, s9 = spec_mod.load(d / "p8.toml"), spec_mod.load(d / "p9.toml")
    k8 = tuning_runs.cache_key(s8, s8.body, "fosmo")
    assert k8 == tuning_runs.cache_key(spec_mod.load(d / "p8.toml"), s8.body, "fosmo")
    assert k8 != tuning_runs.cache_key(s9, s9.body, "fosmo")
    assert k8 != tuning_runs.cache_key(s8, s8.body, "sosmo")
    folders = sorted(p.name for p in (d / "cache" / "studies").iterdir())
    assert any(k8 in f for f in folders)
    # rerun into the same folder: the tuning result is reused, the report refreshed
    md = run(s8, d / "out", quiet=True)
    assert "(cached result)" in md.read_text()


SUITE_STUDY = """
[study]
name = "mini-suites"
kind = "pareto"

[tuning]
observers = ["fosmo", "sosmo", "kalman"]
schemes = ["euler", "implicit"]
suite = "train.toml"
test_suite = "test.toml"
trials = 8
batch = 4
seed = 3
nrmse_max = 60.0
workers = 1

[baseline]
seeds = 1
"""


def _suite_file(path, name, files, encoder="enc-2048"):
    entries = "".join(f'\n[[scenario]]\nfile = "{f}"\n' for f in files)
    path.write_text(f'name = "{name}"\nencoder = "{encoder}"\n{entries}')


@pytest.fixture(scope="module")
def suites(tmp_path_factory):
    d = tmp_path_factory.mktemp("suites")
    synthetic("sine", duration=1.5, fx=200.0, fx_offset=60.0, freq=0.5, omega0=57.0).save(
        d / "a.npz"
    )
    synthetic("step", duration=1.5, fx=250.0, t_step=0.7, omega0=60.0).save(d / "b.npz")
    synthetic("step", duration=1.5, fx=150.0, t_step=0.5, omega0=50.0).save(d / "c.npz")
    _suite_file(d / "train.toml", "mini-train", ["a.npz", "b.npz"])
    _suite_file(d / "test.toml", "mini-test", ["c.npz"])
    (d / "s.toml").write_text(SUITE_STUDY)
    mp = pytest.MonkeyPatch()
    mp.setenv("SMO_TUNE_CACHE", str(d / "cache"))
    spec = spec_mod.load(d / "s.toml")
    md = run(spec, d / "out", quiet=True)
    yield d, spec, md
    mp.undo()


def test_suite_study_tunes_every_estimator_and_compares_them(suites):
    d, spec, md = suites
    out = md.parent
    text = md.read_text()
    labels = ["fosmo", "fosmo-implicit", "sosmo", "sosmo-implicit", "kalman"]
    assert [estimator_label(*k) for k in spec.body.estimators] == labels
    hv = pd.read_csv(out / "data/pareto-hypervolume.csv")
    assert list(hv["estimator"]) == labels
    assert list(hv["scheme"]) == ["euler", "implicit", "euler", "implicit", "euler"]
    assert "](figures/pareto-estimators.png)" in text
    ov = pd.read_csv(out / "data/pareto-overview.csv")
    assert ov["kind"].iloc[0] == "zero estimator" and (ov["kind"] == "zero estimator").sum() == 1
    for col in ("t_settle_train", "t_settle_test", "feasible_train", "feasible_test"):
        assert col in ov.columns
    # each estimator's reference presets, under its own scheme
    assert {"paper-fosmo-60-implicit", "kalman-enc2048"} <= set(ov["preset"])
    for label in labels:
        cmp = pd.read_csv(out / f"data/pareto-{label}-presets.csv")
        assert set(cmp["suite"]) == {"train", "test"}
        assert {"t_settle@c#0", "t_settle@a#0"} <= set(cmp.columns)
    # gains are shown as they are, however large (only the metrics' BIG means undefined)
    kf = pd.read_csv(out / "data/pareto-kalman-presets.csv").set_index("preset")
    assert kf.loc["kalman-enc2048", "q"].tolist() == [3.0e7, 3.0e7]
    # the trials ran under their scheme: the implicit SOSMO searches tau below dt
    tr = pd.read_csv(out / "data/pareto-sosmo-implicit-trials.csv")
    assert len(tr) == 8


def test_suite_study_front_points_are_scored_on_the_test_suite(suites):
    d, spec, md = suites
    out = md.parent
    from tuning.search import make_evaluator
    from tuning.suite_file import load as load_suite

    for o, s, f in spec.body.estimators:
        res = tuning_runs.tune_observer(
            spec, spec.body, o, tuning_runs.load_cases(spec.body, _Quiet()), _Quiet(), s, f
        )
        assert res.cached
        if len(res.front):
            gap = res.gap
            assert gap is not None and len(gap) == len(res.front)
            # the test figures are those of a direct evaluation of the point on the test
            # suite (its sensor), not the training figures
            config = tuning_runs.study_config(
                spec, spec.body, o, s, tuning_runs.load_cases(spec.body, _Quiet()), f
            )
            test = load_suite(spec.body.test_suite)
            ev = make_evaluator(config, test.trajectories(), test)(gap[config.space.names])
            np.testing.assert_allclose(gap["t_settle_test"], ev["t_settle"], rtol=1e-12)
            label = estimator_label(o, s, f)
            assert (out / f"data/pareto-{label}-generalisation.csv").is_file()


def test_estimators_tuned_side_by_side_equal_a_serial_run(suites, tmp_path, monkeypatch):
    """workers = 2 and workers = 1 (the fixture's run) give the same trials and fronts.
    The side-by-side run tunes three of the fixture's estimators (sosmo, sosmo-implicit,
    kalman) in two child processes: each estimator's study is seeded on its own, so the
    others' absence changes none of its trials."""
    d, spec, md = suites
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "cache"))
    body = dataclasses.replace(spec.body, observers=("sosmo", "kalman"), workers=2)
    assert [estimator_label(*k) for k in body.estimators] == [
        "sosmo",
        "sosmo-implicit",
        "kalman",
    ]
    md1 = run(dataclasses.replace(spec, body=body), tmp_path / "out", quiet=True)
    for label in ("sosmo", "sosmo-implicit", "kalman"):
        for name in ("trials", "front"):
            f = f"data/pareto-{label}-{name}.csv"
            a, b = md.parent / f, md1.parent / f
            assert a.is_file() == b.is_file()
            if a.is_file():
                pa, pb = pd.read_csv(a), pd.read_csv(b)
                cols = [c for c in pa.columns if not c.startswith(("datetime", "duration"))]
                pd.testing.assert_frame_equal(pa[cols], pb[cols])


def test_suite_content_is_part_of_the_cache_key(suites, tmp_path):
    d, spec, _ = suites
    k = tuning_runs.cache_key(spec, spec.body, "fosmo")
    assert k != tuning_runs.cache_key(spec, spec.body, "fosmo", "implicit")
    (tmp_path / "a.npz").write_bytes((d / "a.npz").read_bytes())
    (tmp_path / "b.npz").write_bytes((d / "b.npz").read_bytes())
    _suite_file(tmp_path / "train.toml", "mini-train", ["a.npz", "b.npz"], encoder="abs-96")
    other = dataclasses.replace(spec.body, suite=str(tmp_path / "train.toml"))
    assert tuning_runs.cache_key(spec, other, "fosmo") != k


def test_bad_suite_in_a_study_is_one_clear_error(tmp_path):
    (tmp_path / "s.toml").write_text(SUITE_STUDY.replace('"train.toml"', '"nope.toml"'))
    with pytest.raises(InputError, match=r"\[tuning\] suite must be a shipped suite"):
        spec_mod.load(tmp_path / "s.toml")
    (tmp_path / "s2.toml").write_text(
        SUITE_STUDY.replace('suite = "train.toml"', 'suite = "main-train"\nscenarios = ["a"]')
    )
    with pytest.raises(InputError, match="either 'suite' or 'scenarios'"):
        spec_mod.load(tmp_path / "s2.toml")


class _Quiet:
    quiet = True

    def progress(self, it=None, **kw):
        return it

    def wait_for_kernels(self):
        pass


def test_chattering_split_runs_fixed_gains_under_each_scheme_and_sensor(suites):
    """The split's rows are direct evaluations of the same gains with the sensor
    swapped: ideal angles, or a 2048-count encoder with each case's edge-phase seed."""
    from models.encoder import Encoder
    from smo import presets
    from tuning.objective import Evaluator
    from tuning.search import preset_params
    from tuning.suite_file import load as load_suite

    d, spec, md = suites
    split = pd.read_csv(md.parent / "data/pareto-chattering-split.csv")
    first = split.groupby(["observer", "gains"]).size()
    assert (first.isin([2, 4])).all()  # 2 sensors x (1 or 2) schemes per gain set
    assert set(split["sensor"]) == {"ideal", "enc-2048"}
    row = split[
        (split["gains"] == "paper-fosmo-60")
        & (split["scheme"] == "implicit")
        & (split["sensor"] == "enc-2048")
    ].iloc[0]
    test = load_suite(spec.body.test_suite)
    trajs = test.trajectories()
    cases = tuning_runs.load_cases(spec.body, _Quiet())
    config = tuning_runs.study_config(spec, spec.body, "fosmo", "implicit", cases)
    setting = preset_params(config.space, presets.load("paper-fosmo-60"), cases.train["a#0"])
    enc = {c: Encoder(counts_per_rev=2048, seed=test.case(c).encoder.seed) for c in trajs}
    ev = Evaluator(
        config.space,
        trajs,
        config.nrmse_limit,
        init=config.init,
        scheme="implicit",
        encoders=enc,
        mismatches=test.mismatches(),
    )(pd.DataFrame([setting])[config.space.names])
    want = float(ev["chattering@c#0"].iloc[0])  # NaN on these short runs: no quiet second
    assert row["chattering_median"] == pytest.approx(want, rel=1e-8, nan_ok=True)
    want_t = float(ev["t_settle@c#0"].iloc[0])
    assert row["t_settle_median"] == pytest.approx(want_t, rel=1e-8)  # CSV: 10 digits


def test_both_forms_are_tuned_and_compared(suites, tmp_path, monkeypatch):
    """``forms = [plain, feedforward]``: each observer tuned in both, the feedforward
    twin under its own name, and the forms table says which wins per suite, from the
    two knees' rows of the torque-only table."""
    d, spec, _ = suites
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "cache"))
    body = dataclasses.replace(
        spec.body, observers=("sosmo",), schemes=("implicit",), forms=("plain", "feedforward")
    )
    assert body.estimators == [("sosmo", "implicit", "plain"), ("sosmo", "implicit", "feedforward")]
    md = run(dataclasses.replace(spec, body=body), tmp_path / "out", quiet=True)
    out = md.parent / "data"
    hv = pd.read_csv(out / "pareto-hypervolume.csv")
    assert list(hv["estimator"]) == ["sosmo-implicit", "sosmo-implicit-ff"]
    assert list(hv["form"]) == ["plain", "feedforward"]
    vs = pd.read_csv(out / "pareto-torque-only.csv").set_index(["suite", "estimator"])
    forms = pd.read_csv(out / "pareto-forms.csv")
    assert set(forms["suite"]) == {"train", "test"} and set(forms["estimator"]) == {
        "sosmo-implicit"
    }
    for _, r in forms.iterrows():  # a form with no knee: no row there, ratio inf

        def ratio(name, suite=r["suite"]):
            key = (suite, name)
            return vs.loc[key, "median_ratio"] if key in vs.index else np.inf

        a, b = ratio("sosmo-implicit"), ratio("sosmo-implicit-ff")
        assert (r["plain_median_ratio"], r["feedforward_median_ratio"]) == pytest.approx((a, b))
        tie = (np.isinf(a) and np.isinf(b)) or abs(a - b) <= 0.01 * min(a, b)
        want = "tie" if tie else ("plain" if a < b else "feedforward")
        assert r["winner"] == want
    assert "plain against feedforward form" in md.read_text()
