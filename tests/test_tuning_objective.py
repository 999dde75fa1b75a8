"""The batched objective against a plain per-setting loop over ``smo.observe``."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from _tuning_synth import chicane_like

import smo
from models.errors import InputError
from tuning.objective import (
    BIG,
    Evaluator,
    default_init,
    feasible,
    load_scenarios,
    parse_scenarios,
)
from tuning.space import SearchSpace


@pytest.fixture(scope="module")
def trajs():
    return {"a": chicane_like(60.0, duration=2.0), "b": chicane_like(80.0, duration=1.5)}


def reference(space, settings, trajs, limit, init):
    """Slow independent aggregation: one observe call per setting and scenario, plain
    Python over the 4 lanes of each (DESIGN.md 'Metrics' and tuning.objective table)."""
    rows = []
    for i in range(len(settings)):
        one = settings.iloc[[i]]
        t_all, chat, nrm, n_div, n_unc = [], [], [], 0, 0
        for traj in trajs.values():
            m = smo.observe(traj, space.to_gains(one, traj), init=init).metrics
            for _, lane in m.iterrows():
                div = bool(lane["diverged"])
                conv = bool(lane["converged"]) and not div
                t_all.append(lane["t_conv"] if conv else traj.duration)
                if not div and np.isfinite(lane["chattering"]):
                    chat.append(lane["chattering"])
                nrm.append(lane["nrmse_force"] if not div else BIG)
                n_div += div
                n_unc += not conv
        rows.append(
            {
                "t_conv": max(t_all),
                "chattering": float(np.mean(chat)) if chat else BIG,
                "nrmse": min(max(nrm), BIG),
                "n_diverged": n_div,
                "n_unconverged": n_unc,
                "c_nrmse": min(max(nrm), BIG) - limit,
            }
        )
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    "observer,split,init",
    [
        ("sosmo", "shared", "paper"),
        ("fosmo", "front-rear", "finite-difference"),
        ("fosmo", "shared", "paper"),
    ],
)
def test_batched_matches_per_setting_loop(trajs, observer, split, init):
    space = SearchSpace.default(observer, split)
    settings = space.sample_random(7, seed=11)
    ev = Evaluator(space, trajs, nrmse_limit=5.0, chunk=3, init=init)  # 3 chunks: 3 + 3 + 1
    assert ev.init == init
    got = ev(settings)
    want = reference(space, settings, trajs, 5.0, init)
    assert list(got.columns) == ev.columns
    for col in want.columns:
        np.testing.assert_allclose(
            got[col].to_numpy(float), want[col].to_numpy(float), rtol=1e-9, atol=1e-9, err_msg=col
        )
    np.testing.assert_array_equal(got[space.names].to_numpy(), settings.to_numpy())
    # per-scenario columns: the overall max is the max over scenarios
    np.testing.assert_array_equal(got["t_conv"], np.maximum(got["t_conv@a"], got["t_conv@b"]))


def test_constraints_and_divergence(trajs):
    space = SearchSpace.default("fosmo")
    # the paper's lambda1 = 1.2 with x2_hat(0) = 0 and a huge lambda2: diverges; a sane
    # setting from the chicane sweep converges
    settings = pd.DataFrame(
        {"lambda1": [1.2, 40.0], "lambda2": [5000.0, 700.0], "zeta": [0.05, 0.9]}
    )
    res = Evaluator(space, trajs, nrmse_limit=10.0, init="paper")(settings)
    assert res.loc[0, "n_diverged"] > 0 and res.loc[0, "c_diverged"] > 0
    assert np.all(np.isfinite(res[["t_conv", "chattering", "nrmse"]].to_numpy()))
    assert res.loc[0, "t_conv"] == max(t.duration for t in trajs.values())
    assert res.loc[1, "n_diverged"] == 0 and res.loc[1, "n_unconverged"] == 0
    np.testing.assert_allclose(res["c_nrmse"], res["nrmse"] - 10.0, rtol=0, atol=0)
    assert feasible(res).tolist() == [False, True]
    # without the convergence requirement the converged constraint is inactive
    lax = Evaluator(space, trajs, require_convergence=False, init="paper")(settings)
    assert np.all(lax["c_converged"] == 0)


def test_default_init_is_the_paper_presets_init(trajs):
    from smo import presets
    from tuning.search import preset_params

    for observer in ("fosmo", "sosmo"):
        want = presets.load(f"paper-{observer}-60").init
        assert default_init(observer) == want
        assert Evaluator(SearchSpace.default(observer), trajs).init == want
    assert default_init("fosmo") == "finite-difference" and default_init("sosmo") == "paper"
    # it matters: paper-fosmo-60 (lambda1 = 1.2) never converges on any lane from
    # x2_hat(0) = 0 (condition (13) lambda1 > |x2_tilde| fails at t = 0; on longer runs it
    # diverges) and converges on every lane from the encoder difference
    space = SearchSpace.default("fosmo")
    traj = next(iter(trajs.values()))
    one = pd.DataFrame([preset_params(space, presets.load("paper-fosmo-60"), traj)])
    paper = Evaluator(space, trajs, init="paper")(one)
    own = Evaluator(space, trajs)(one)
    assert paper.loc[0, "n_unconverged"] == 4 * len(trajs)
    assert own.loc[0, "n_diverged"] == 0 and own.loc[0, "n_unconverged"] == 0


def test_bad_input(trajs):
    space = SearchSpace.default("sosmo")
    with pytest.raises(
        InputError, match="Evaluator.nrmse_limit must be a finite number > 0 %, got 0"
    ):
        Evaluator(space, trajs, nrmse_limit=0)
    with pytest.raises(InputError, match="missing gains tau"):
        Evaluator(space, trajs)(pd.DataFrame({"alpha": [1.0], "beta": [100.0]}))
    with pytest.raises(
        InputError,
        match=r"Evaluator.init must be one of paper, finite-difference, truth; got 'zero'",
    ):
        Evaluator(space, trajs, init="zero")
    with pytest.raises(InputError, match="duplicate"):
        parse_scenarios("a,a")
    with pytest.raises(InputError, match="at least one"):
        parse_scenarios(" , ")


def test_load_scenarios_files_and_names(tmp_path, monkeypatch):
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "x.npz"
    chicane_like(60.0, duration=0.5).save(path)
    got = load_scenarios([str(path)])
    assert list(got) == [str(path)] and got[str(path)].n == 501
    with pytest.raises(InputError, match="does not exist"):
        load_scenarios([str(tmp_path / "missing.npz")])
    import models

    calls = []  # scenario names go to the public models.simulate
    monkeypatch.setattr(
        models,
        "simulate",
        lambda name, **kw: calls.append(name) or chicane_like(60.0, duration=0.5),
    )
    got = load_scenarios(["chicane-60"])
    assert calls == ["chicane-60"] and got["chicane-60"].n == 501
