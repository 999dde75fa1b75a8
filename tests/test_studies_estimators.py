"""The estimators compared (``studies.estimators``): dominance against a brute-force
scan, the test front, the chattering shares, per-case winners, the overview."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from studies import estimators as est
from studies import estimators_report as rep


def _front(points):
    p = np.asarray(points, float)
    return pd.DataFrame({"t_settle": p[:, 0], "chattering": p[:, 1]})


def _brute_best(fronts, t):
    """The estimator with the least chattering among its points with t_settle <= t."""
    best, c_best = None, np.inf
    for name, f in fronts.items():
        ok = f[f["t_settle"] <= t]
        if len(ok) and ok["chattering"].min() < c_best:
            best, c_best = name, float(ok["chattering"].min())
    return best, c_best


def test_dominance_matches_a_brute_force_scan():
    rng = np.random.default_rng(4)
    for _ in range(20):
        fronts = {
            k: _front(np.column_stack([rng.uniform(0.05, 2, n), rng.uniform(1, 100, n)]))
            for k, n in (("a", 5), ("b", 7), ("c", 3))
        }
        fronts["empty"] = _front(np.zeros((0, 2)))
        dom = est.dominance(fronts)
        assert "empty" not in set(dom["best"])
        t_all = np.unique(np.concatenate([f["t_settle"] for f in fronts.values()]))
        assert dom["t_from"].iloc[0] == t_all[0] and dom["t_to"].iloc[-1] == t_all[-1]
        for t in t_all:
            row = dom[(dom["t_from"] <= t) & (dom["t_to"] >= t)]
            assert len(row) == 1
            name, _ = _brute_best(fronts, t)
            assert row["best"].iloc[0] == name
        for _, r in dom.iterrows():  # the figures quoted at the interval's end
            name, c = _brute_best(fronts, r["t_to"])
            assert r["chattering"] == pytest.approx(c)
            others = {k: f for k, f in fronts.items() if k != name}
            second, c2 = _brute_best(others, r["t_to"])
            assert r["second"] == (second or "")
            if second:
                assert r["second_chattering"] == pytest.approx(c2)
        # consecutive intervals change the winner
        assert (dom["best"].to_numpy()[1:] != dom["best"].to_numpy()[:-1]).all()


def test_dominance_sentence_names_ranges_and_missing_fronts():
    fronts = {"kalman": _front([[0.2, 50.0], [0.5, 20.0]]), "fosmo": _front([[0.1, 90.0]])}
    dom = est.dominance(fronts)
    assert list(dom["best"]) == ["fosmo", "kalman"]
    s = rep.dominance_sentence(dom, "the test suite", ["sosmo"])
    assert "FOSMO at t_settle 0.1 s (no other front reaches it)" in s
    assert "KALMAN for t_settle 0.2–0.5 s (at 0.5 s: 20 N against FOSMO 90 N)" in s
    assert s.endswith("no feasible gain set: SOSMO.")
    assert "no estimator" in rep.dominance_sentence(est.dominance({}), "x")


def test_test_front_keeps_test_feasible_non_dominated_points():
    gap = pd.DataFrame(
        {
            "t_settle_test": [0.1, 0.2, 0.3, 0.15, 0.4],
            "chattering_test": [50.0, 40.0, 45.0, 10.0, 5.0],
            "nrmse_force_test": [5.0] * 5,
            "feasible_test": [True, True, True, False, True],
        }
    )
    tf = est.test_front(gap)
    # (0.15, 10) is infeasible on test; (0.3, 45) is dominated by (0.2, 40)
    assert tf[["t_settle", "chattering"]].to_numpy().tolist() == [
        [0.1, 50.0],
        [0.2, 40.0],
        [0.4, 5.0],
    ]
    assert len(est.test_front(None)) == 0


def test_split_shares_add_up():
    rows = []
    for scheme, sensor, c in (
        ("euler", "enc-2048", 100.0),
        ("implicit", "enc-2048", 40.0),
        ("euler", "ideal", 70.0),
        ("implicit", "ideal", 10.0),
    ):
        rows.append(
            {
                "observer": "sosmo",
                "gains": "g",
                "scheme": scheme,
                "sensor": sensor,
                "chattering_median": c,
            }
        )
    sh = est.split_shares(pd.DataFrame(rows)).iloc[0]
    assert sh["discretisation"] == pytest.approx(0.6)
    assert sh["measurement"] == pytest.approx(0.3)
    assert sh["rest"] == pytest.approx(0.1)
    assert sh["discretisation"] + sh["measurement"] + sh["rest"] == pytest.approx(1.0)
    text = rep.split_sentence(est.split_shares(pd.DataFrame(rows)))
    assert "60 % is discretisation" in text and "30 % measurement" in text


def test_case_winners_and_sentence():
    knees = {
        "fosmo": pd.DataFrame(
            {
                "nrmse_force@a": [5.0],
                "nrmse_force@b": [30.0],
                "chattering@a": [9.0],
                "chattering@b": [1e12],
                "t_settle@a": [0.1],
                "t_settle@b": [0.5],
                "diverged_wheels@a": [0.0],
                "diverged_wheels@b": [3.0],  # FL and FR diverged on case b
            }
        ),
        "kalman": pd.DataFrame(
            {
                "nrmse_force@a": [8.0],
                "nrmse_force@b": [10.0],
                "chattering@a": [3.0],
                "chattering@b": [4.0],
                "t_settle@a": [0.2],
                "t_settle@b": [0.3],
            }
        ),
    }
    win = est.case_winners(knees, None, ["a", "b"])
    assert list(win["best_nrmse_force"]) == ["fosmo", "kalman"]
    assert list(win["best_chattering"]) == ["kalman", "kalman"]  # 1e12 = undefined (BIG)
    assert np.isnan(win["chattering@fosmo"].iloc[1])
    assert list(win["diverged"]) == ["", "FOSMO (FL, FR)"]  # named, never a winner
    s = rep.winners_sentence(win)
    assert "FOSMO on 1 of 2" in s and "KALMAN on 1 of 2" in s and "ideal ×1" in s
    assert "among the knees:" in s
    # the torque-only estimate as a contender: it wins where it misses least, and is named
    qs = pd.DataFrame({"nrmse_force@a": [1.0], "nrmse_force@b": [50.0]})
    win = est.case_winners({**knees, "torque-only estimate": qs}, None, ["a", "b"])
    assert list(win["best_nrmse_force"]) == ["torque-only estimate", "kalman"]
    assert "among the knees and the torque-only estimate:" in rep.winners_sentence(win)


def test_overview_puts_the_baselines_first_once_each_with_both_suites():
    zero, qs = "zero estimator", "torque-only estimate"

    def cmp(preset, kind):
        return pd.DataFrame(
            {
                "preset": [preset, preset, zero, zero, qs, qs],
                "kind": [kind, kind, zero, zero, qs, qs],
                "suite": ["train", "test"] * 3,
                "t_settle": [0.1, 0.2, 9.0, 9.0, 0.0, 0.0],
                "chattering": [1.0, 2.0, 0.5, 0.5, 0.1, 0.1],
                "nrmse_force": [3.0, 4.0, 140.0, 140.0, 2.0, 2.5],
                "fast_rms": [30.0, 40.0, 400.0, 400.0, 5.0, 6.0],
                "feasible": [True, False, False, False, True, True],
            }
        )

    ov = est.overview({"fosmo": cmp("k1", "tuned (knee)"), "kalman": cmp("k2", "tuned (knee)")})
    assert list(ov["preset"]) == [zero, qs, "k1", "k2"]
    assert list(ov["estimator"]) == ["", "", "fosmo", "kalman"]
    assert ov.iloc[1]["nrmse_force_test"] == 2.5
    r = ov.iloc[2]
    assert r["t_settle_train"] == 0.1 and r["t_settle_test"] == 0.2
    assert r["feasible_train"] and not r["feasible_test"]


def test_best_infeasible_ignores_constraints_and_undefined_points():
    trials = pd.DataFrame(
        {
            "t_settle": [0.5, 0.3, 0.8, 0.2, 0.4],
            "chattering": [10.0, 20.0, 5.0, np.nan, 1e12],
            "feasible": [False] * 5,
        }
    )
    b = est.best_infeasible(trials)
    assert b[["t_settle", "chattering"]].to_numpy().tolist() == [
        [0.3, 20.0],
        [0.5, 10.0],
        [0.8, 5.0],
    ]


def test_against_torque_only_counts_and_ratios_per_case():
    """Per case, knee nrmse / torque-only nrmse (worst wheel): beats where < 1; a
    diverged knee (NaN, or tuning's BIG stand-in) counts as lost with an infinite ratio."""
    labels = ["a", "b", "c", "d"]
    qs = pd.DataFrame({f"nrmse_force@{c}": [v] for c, v in zip(labels, (10, 20, 5, 8))})
    good = pd.DataFrame({f"nrmse_force@{c}": [v] for c, v in zip(labels, (5, 10, 10, 4))})
    bad = pd.DataFrame({f"nrmse_force@{c}": [v] for c, v in zip(labels, (np.nan, 40, 5, 1e9))})
    vs = est.against_torque_only({"sosmo": good, "fosmo": bad}, qs, labels).set_index("estimator")
    # ratios sosmo: 0.5, 0.5, 2, 0.5 -> beats 3, median 0.5, worst 2
    assert vs.loc["sosmo", "beats"] == 3 and vs.loc["sosmo", "cases"] == 4
    assert vs.loc["sosmo", "median_ratio"] == 0.5 and vs.loc["sosmo", "worst_ratio"] == 2.0
    # fosmo: inf, 2, 1, inf: never below 1 (equal is no win)
    assert vs.loc["fosmo", "beats"] == 0 and np.isinf(vs.loc["fosmo", "worst_ratio"])
    assert vs.loc["fosmo", "best_ratio"] == 1.0
