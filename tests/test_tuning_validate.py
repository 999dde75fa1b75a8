"""Aggregates over suites (``tuning.aggregate``) and the validation record of a preset
(``tuning.validate``): quantiles against numpy, condition (24) against the analytic
perturbation of a synthetic wheel, verdicts on hand-made frames."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from smo import presets
from tuning.aggregate import BIG, allowed_unsettled, check_aggregate, combine, median_case
from tuning.validate import condition_24, summarise, validated_table, verdict


# -- aggregate -------------------------------------------------------------------------
def test_max_is_the_worst_lane_and_nan_lanes_are_left_out():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 10, (5, 6, 4))
    x[0, 2, 1] = np.nan
    x[1, :, :] = np.nan  # every lane undefined
    got = combine(x, "max")
    ref = np.nanmax(x[[0, 2, 3, 4]].reshape(4, -1), axis=1)
    np.testing.assert_array_equal(got[[0, 2, 3, 4]], ref)
    assert got[1] == BIG


@pytest.mark.parametrize("how, q", [("q90", 0.9), ("q75", 0.75), ("median", 0.5)])
def test_quantiles_are_over_the_worst_wheel_of_each_case(how, q):
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 10, (3, 24, 4))
    per_case = x.max(axis=2)
    np.testing.assert_allclose(combine(x, how), np.quantile(per_case, q, axis=1), rtol=0)
    assert np.all(combine(x, how) <= combine(x, "max"))


def test_allowed_unsettled_cases():
    assert allowed_unsettled(24, "max") == 0
    assert allowed_unsettled(24, "q90") == 2
    assert allowed_unsettled(24, "q75") == 6
    assert allowed_unsettled(24, "median") == 12
    assert allowed_unsettled(10, "q90") == 1  # 0.1 * 10 is 1, not 0.999...


def test_bad_aggregate_is_one_line():
    with pytest.raises(InputError, match="--aggregate must be one of max, q90, q75, median"):
        check_aggregate("mean")
    assert median_case(np.ones((2, 3, 4))).tolist() == [1.0, 1.0]


# -- condition (24) ----------------------------------------------------------------------
def _wheel(fx: float, duration: float = 0.3):
    return synthetic(
        fx=fx, duration=duration, omega0=50.0, radius=0.3, inertia=1.2, drive_torque=0.0
    )


def test_condition_24_margin_is_beta_over_r_fx_by_j():
    # no torque, no unmodelled term: Phi = -U Fx = r Fx / J exactly
    trajs = {"a#0": _wheel(400.0), "b#0": _wheel(-800.0)}
    got = condition_24(300.0, trajs)
    phi = 0.3 * 800.0 / 1.2
    assert got["case"] == "b#0"
    assert got["phi_max"] == pytest.approx(phi, rel=1e-9)
    assert got["margin"] == pytest.approx(300.0 / phi, rel=1e-9)
    assert got["holds"] is True
    # the observer's model enters: Phi is taken for its r_hat, J_hat (U of the plant
    # times Fx, plus f_hat - f = 0 without torque), so only the plant force counts here
    mm = {"a#0": {"radius": 1.0, "inertia": 1.0}, "b#0": {"radius": 1.02, "inertia": 0.9}}
    assert condition_24(300.0, trajs, mm)["phi_max"] == pytest.approx(phi, rel=1e-9)
    low = condition_24([150.0, 150.0, 300.0, 300.0], trajs)
    assert low["margin"] == pytest.approx(150.0 / phi) and not low["holds"]


# -- summaries and verdicts -------------------------------------------------------------
def _frame(t_settle, chat, nrmse, diverged, settled, c):
    labels = ["x#0", "y#0", "z#0"]
    cols = {}
    for k, lab in enumerate(labels):
        cols[f"t_settle@{lab}"] = [t_settle[k]]
        cols[f"chattering@{lab}"] = [chat[k]]
        cols[f"nrmse_force@{lab}"] = [nrmse[k]]
        cols[f"fast_rms@{lab}"] = [10.0 * nrmse[k]]  # the slip regime's second objective
        cols[f"diverged@{lab}"] = [diverged[k]]
        cols[f"settled@{lab}"] = [settled[k]]
    cols.update({"c_nrmse_force": [c[0]], "c_diverged": [c[1]], "c_settled": [c[2]]})
    return pd.DataFrame(cols), labels


def test_summarise_gives_worst_and_median_over_the_cases():
    f, labels = _frame(
        [0.2, 0.9, 0.4], [5.0, 3.0, 9.0], [4.0, 12.0, 8.0], [0, 0, 0], [1, 1, 1], [-8.0, 0.0, 0.0]
    )
    s = summarise(f, labels).iloc[0]
    assert s["t_settle_max"] == 0.9 and s["t_settle_median"] == 0.4
    assert s["worst_t_settle"] == "y#0" and s["worst_chattering"] == "z#0"
    assert s["nrmse_force_max"] == 12.0 and s["nrmse_force_median"] == 8.0
    assert s["fast_rms_max"] == 120.0 and s["worst_fast_rms"] == "y#0"
    assert s["feasible"] and s["cases"] == 3
    assert verdict(s, 20.0) == "generalises"


def test_verdict_names_what_breaks_and_where():
    f, labels = _frame(
        [0.2, 3.0, 0.4], [5.0, 3.0, 9.0], [4.0, BIG, 31.0], [0, 1, 0], [1, 0, 0], [BIG, 4.0, 2.0]
    )
    s = summarise(f, labels).iloc[0]
    v = verdict(s, 20.0)
    assert v.startswith("does not generalise: ")
    assert "diverges on y#0" in v
    assert "does not settle on 2 of 3 cases (y#0, z#0)" in v
    assert "nrmse_force undefined > 20 % on y#0" in v
    # the slip regime settles nothing by definition: not a reason there
    slip = verdict(s, 20.0, require_convergence=False)
    assert "settle" not in slip and "diverges on y#0" in slip


def test_a_quantile_verdict_quotes_the_aggregate_and_the_allowance():
    f, labels = _frame(
        [0.2, 3.0, 0.4],
        [5.0, 3.0, 9.0],
        [4.0, 70.0, 25.0],
        [0, 0, 0],
        [1, 0, 0],
        [5.0, 0.0, 1.0],
    )
    f["nrmse_force"] = 25.0  # the median over the cases, as the Evaluator gives it
    s = summarise(f, labels).iloc[0]
    assert s["nrmse_force_agg"] == 25.0 and s["nrmse_force_max"] == 70.0
    v = verdict(s, 20.0, "median")
    assert "nrmse_force (median over the cases) 25.0 % > 20 %, worst 70.0 % on y#0" in v
    assert "does not settle on 2 of 3 cases (y#0, z#0, at most 1 allowed)" in v


def test_validated_table_round_trips_through_a_preset(tmp_path):
    f, labels = _frame(
        [0.2, 0.9, 0.4], [5.0, 3.0, 9.0], [4.0, 12.0, 8.0], [0, 0, 0], [1, 1, 1], [-8.0, 0.0, 0.0]
    )
    row = summarise(f, labels).iloc[0]
    cond = {
        "train": {"beta": 900.0, "phi_max": 800.0, "case": "x#0", "margin": 1.125, "holds": True}
    }
    table = validated_table(
        row,
        row,
        train_suite=("train", "suite:train:0123"),
        test_suite=("test", "suite:test:0123"),
        aggregate="max",
        nrmse_limit=20.0,
        init="ls-slope",
        condition=cond,
    )
    assert table["generalises"] is True and table["train"]["t_settle_max_s"] == 0.9
    p = presets.Preset("x", "sosmo", {"alpha": 10.0, "beta": 900.0, "tau": 0.05}, validated=table)
    back = presets.load(presets.save(p, tmp_path / "x.toml"))
    assert back.validated == table
    no = validated_table(
        row,
        row,
        train_suite=("a", "a"),
        test_suite=("b", "b"),
        aggregate="max",
        nrmse_limit=20.0,
        init="ls-slope",
    )
    assert no["condition_24"].startswith("n/a")
