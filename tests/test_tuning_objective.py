"""The batched v2 objective against a plain per-setting loop, and what it rewards."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from _tuning_synth import brake_like, chicane_like

import smo
from models.errors import InputError
from tuning.objective import (
    AGGREGATES,
    BIG,
    DEFAULT_NRMSE_LIMIT,
    Evaluator,
    default_init,
    feasible,
    load_scenarios,
    parse_scenarios,
    score_estimates,
    zero_estimator,
)
from tuning.space import SearchSpace


@pytest.fixture(scope="module")
def trajs():
    return {"a": chicane_like(60.0, duration=2.0), "b": chicane_like(80.0, duration=1.5)}


def reference(space, settings, trajs, limit, init):
    """Slow independent aggregation: one observe call per setting and scenario, plain
    Python over the 4 lanes of each (docs/metrics.md, tuning.objective table: max
    over wheels and scenarios; a diverged lane is the worst value, BIG, of every figure;
    an undefined (NaN) chattering drops out, with the case if none is left)."""
    rows = []
    for i in range(len(settings)):
        one = settings.iloc[[i]]
        t_all, chat, nrm, n_div, n_uns = [], [], [], 0, 0
        per = {}
        for name, traj in trajs.items():
            m = smo.observe(traj, space.to_gains(one, traj), init=init).metrics
            s_t, s_c, s_n = [], [], []
            for _, lane in m.iterrows():
                div = bool(lane["diverged"])
                s_t.append(lane["t_settle"])
                if div:
                    s_c.append(BIG)
                elif not math.isnan(lane["chattering"]):
                    s_c.append(lane["chattering"])
                s_n.append(lane["nrmse_force"] if not div else BIG)
                n_div += div
                n_uns += not (bool(lane["settled"]) and not div)
            per[name] = (max(s_t), max(s_c) if s_c else math.nan, max(s_n))
            t_all += s_t
            chat += s_c
            nrm += s_n
        row = {
            "t_settle": max(t_all),
            "chattering": max(chat) if chat else BIG,
            "chattering_cases": sum(not math.isnan(c) for _, c, _ in per.values()),
            "nrmse_force": max(nrm),
            "n_diverged": n_div,
            "n_unsettled": n_uns,
            "c_nrmse_force": max(nrm) - limit,
            "c_settled": n_uns,
        }
        for name, (t, c, n) in per.items():
            row.update({f"t_settle@{name}": t, f"chattering@{name}": c, f"nrmse_force@{name}": n})
        rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    "observer,split,init",
    [
        ("sosmo", "shared", "ls-slope"),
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
    for m in ("t_settle", "nrmse_force"):
        np.testing.assert_array_equal(got[m], np.maximum(got[f"{m}@a"], got[f"{m}@b"]))
    # the chattering's undefined cases (NaN) drop out; none defined: BIG
    both = np.fmax(got["chattering@a"], got["chattering@b"])
    np.testing.assert_array_equal(got["chattering"], np.where(np.isnan(both), BIG, both))


def test_aggregates_are_the_worst_case():
    assert AGGREGATES["t_settle"] == AGGREGATES["chattering"] == "max"
    assert AGGREGATES["nrmse_force"] == "max"
    assert DEFAULT_NRMSE_LIMIT == smo.NRMSE_LIMIT == 20.0


def test_the_zero_estimator_is_infeasible(trajs):
    """F_hat = 0 has almost no chattering (only the truth's own fast content, which the v2
    error split cancels for a tracking estimate but not for zero) and fails: its NRMSE is
    ~100 % or more of the force scale on the loaded front wheels, far above 20 %, and
    those wheels never enter the band."""
    z = zero_estimator(trajs)
    assert len(z) == 1
    assert z.loc[0, "nrmse_force"] > 100.0  # one wheel's RMS >= S, the RMS over the wheels
    assert z.loc[0, "c_nrmse_force"] > 0 and z.loc[0, "n_unsettled"] > 0
    assert z.loc[0, "t_settle"] == max(t.duration for t in trajs.values())
    assert not z.loc[0, "feasible"]
    # what the v1 metrics rewarded: its chattering is below that of every paper preset
    space = SearchSpace.default("fosmo")
    from smo import presets
    from tuning.search import preset_params

    one = pd.DataFrame([preset_params(space, presets.load("paper-fosmo-60"), trajs["a"])])
    paper = Evaluator(space, trajs)(one)
    assert z.loc[0, "chattering"] < paper.loc[0, "chattering"]
    assert feasible(paper).tolist() == [True]


def test_score_estimates_scores_the_truth_as_perfect(trajs):
    truth = score_estimates(trajs, {n: t.fx for n, t in trajs.items()})
    assert truth.loc[0, "t_settle"] == 0.0 and truth.loc[0, "nrmse_force"] == 0.0
    assert truth.loc[0, "chattering"] == 0.0 and truth.loc[0, "feasible"]
    with pytest.raises(InputError, match="do not match the scenarios"):
        score_estimates(trajs, {"a": trajs["a"].fx})


def test_a_lagging_sosmo_gets_a_large_t_settle():
    """A force step of dF = 1050 N (150 N rolling -> -900 N braking, at 1.5 s of 3 s).
    SOSMO's force estimate is a first-order low-pass (tau) of the injection z2, so after
    the step its error cannot enter the band before tau ln(dF / band). The heavily
    low-passed tau = 0.5 s needs 1.75 s > the 1.5 s left: the event is never recovered,
    t_settle is the whole interval, the NRMSE (lag costs) breaks the limit, and the
    setting is infeasible; the same alpha, beta with tau = 30 ms settles within 0.2 s."""
    tr = brake_like()
    space = SearchSpace.default("sosmo")
    settings = pd.DataFrame({"alpha": 30.0, "beta": 500.0, "tau": [0.01, 0.03, 0.1, 0.5]})
    res = Evaluator(space, {"brake": tr})(settings)
    m = smo.observe(tr, space.to_gains(settings, tr), init="ls-slope").metrics
    band = float(m["band"].iloc[0])
    for i, tau in enumerate(settings["tau"]):
        lower = tau * math.log(1050.0 / band)
        assert res.loc[i, "t_settle"] >= min(lower, 1.5) * 0.95, (tau, res.loc[i, "t_settle"])
    assert res.loc[3, "t_settle"] == pytest.approx(1.5, abs=1e-9)  # not recovered
    assert res.loc[3, "n_unsettled"] == 4 and res.loc[3, "nrmse_force"] > 20.0
    assert res.loc[1, "t_settle"] < 0.2 and res.loc[1, "n_unsettled"] == 0
    assert feasible(res).tolist() == [True, True, False, False]
    assert res["t_settle"].is_monotonic_increasing


def test_constraints_and_divergence(trajs):
    space = SearchSpace.default("fosmo")
    # the paper's lambda1 = 1.2 with x2_hat(0) = 0 and a huge lambda2: diverges; a sane
    # setting from the chicane sweep settles
    settings = pd.DataFrame(
        {"lambda1": [1.2, 40.0], "lambda2": [5000.0, 700.0], "zeta": [0.05, 0.9]}
    )
    res = Evaluator(space, trajs, nrmse_limit=10.0, init="paper")(settings)
    assert res.loc[0, "n_diverged"] > 0 and res.loc[0, "c_diverged"] > 0
    assert np.all(np.isfinite(res[["t_settle", "chattering", "nrmse_force"]].to_numpy()))
    assert res.loc[0, "t_settle"] == max(t.duration for t in trajs.values())
    assert res.loc[1, "n_diverged"] == 0 and res.loc[1, "n_unsettled"] == 0
    np.testing.assert_allclose(res["c_nrmse_force"], res["nrmse_force"] - 10.0, rtol=0, atol=0)
    assert feasible(res).tolist() == [False, True]
    # without the settling requirement that constraint is inactive
    lax = Evaluator(space, trajs, require_convergence=False, init="paper")(settings)
    assert np.all(lax["c_settled"] == 0)


def test_default_init_is_ls_slope_for_both_observers(trajs):
    from smo import presets
    from tuning.search import preset_params

    for observer in ("fosmo", "sosmo"):
        assert default_init(observer) == smo.DEFAULT_COMPARISON_INIT == "ls-slope"
        assert Evaluator(SearchSpace.default(observer), trajs).init == "ls-slope"
    # it matters: paper-fosmo-60 (lambda1 = 1.2) never settles on any lane from
    # x2_hat(0) = 0 (condition (13) lambda1 > |x2_tilde| fails at t = 0: |x2_tilde| =
    # omega(0) = 57 rad/s) and settles on every lane from the least-squares slope
    space = SearchSpace.default("fosmo")
    traj = next(iter(trajs.values()))
    one = pd.DataFrame([preset_params(space, presets.load("paper-fosmo-60"), traj)])
    paper = Evaluator(space, trajs, init="paper")(one)
    own = Evaluator(space, trajs)(one)
    assert paper.loc[0, "n_unsettled"] == 4 * len(trajs)
    assert own.loc[0, "n_diverged"] == 0 and own.loc[0, "n_unsettled"] == 0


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
        match=r"Evaluator.init must be one of paper, finite-difference, ls-slope, truth; "
        r"got 'zero'",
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


def test_the_diverged_wheels_of_a_case_are_named():
    from tuning.objective import aggregate, diverged_wheels

    lanes = {
        "t_settle": np.array([[6.0, 6.0, 0.2, 0.2]]),
        "chattering": np.array([[BIG, BIG, 1.0, 2.0]]),
        "nrmse_force": np.array([[BIG, BIG, 3.0, 3.0]]),
        "fast_rms": np.array([[BIG, BIG, 40.0, 50.0]]),
        "diverged": np.array([[True, True, False, False]]),
        "settled": np.array([[False, False, True, True]]),
    }
    out = aggregate({"brake-heavy#0": lanes})
    assert out["diverged_wheels@brake-heavy#0"].tolist() == [3.0]
    assert diverged_wheels(3.0) == "FL, FR" and diverged_wheels(12.0) == "RL, RR"
    assert diverged_wheels(0.0) == "" and diverged_wheels(float("nan")) == ""
    assert out["chattering"].tolist() == [BIG]  # the worst value, never the calm wheels' 2 N
    assert out["fast_rms"].tolist() == [BIG] and out["fast_rms@brake-heavy#0"].tolist() == [BIG]
