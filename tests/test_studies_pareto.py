"""A reduced Pareto study end to end on synthetic trajectories: files, presets, cache."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from models.synthetic import synthetic
from studies import pareto
from studies import spec as spec_mod
from studies.runner import run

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
    k8 = pareto.cache_key(s8, s8.body, "fosmo")
    assert k8 == pareto.cache_key(spec_mod.load(d / "p8.toml"), s8.body, "fosmo")
    assert k8 != pareto.cache_key(s9, s9.body, "fosmo")
    assert k8 != pareto.cache_key(s8, s8.body, "sosmo")
    folders = sorted(p.name for p in (d / "cache" / "studies").iterdir())
    assert any(k8 in f for f in folders)
    # rerun into the same folder: the tuning result is reused, the report refreshed
    md = run(s8, d / "out", quiet=True)
    assert "(cached result)" in md.read_text()
