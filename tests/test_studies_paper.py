"""The paper study's pure parts: each frame against an independent computation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import smo
from models.errors import InputError
from models.synthetic import synthetic
from models.trajectory import WHEELS
from smo import conditions as cond
from smo import presets
from studies import claims, paper
from studies import spec as spec_mod
from studies.context import Context
from studies.schema import PaperCase, PaperClaims, Source

TH = PaperClaims(chattering_window=0.8, chattering_start=0.2)


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=2.0, fx=250.0, fx_offset=80.0, freq=0.5, omega0=57.0)


CASE = PaperCase("60 km/h", Source(scenario="chicane-60"), "paper-fosmo-60", "paper-sosmo-60")


def test_observe_case_equals_one_observe_per_preset(traj):
    m, hist = paper.observe_case(traj, CASE, TH)
    assert list(m["observer"]) == ["fosmo"] * 4 + ["sosmo"] * 4
    assert list(m.columns[: len(paper.METRIC_COLUMNS)]) == list(paper.METRIC_COLUMNS)
    # FOSMO's gains, init, SOSMO's gains: the union of the two observers' frames
    assert list(m.columns[-7:]) == ["lambda1", "lambda2", "lambda3", "init", "alpha", "beta", "tau"]
    assert "setting" not in m.columns
    for obs, name in (("fosmo", CASE.fosmo), ("sosmo", CASE.sosmo)):
        p = presets.load(name)
        res = smo.observe(traj, p.gains_for(traj), init=p.init, record=[0])
        rows = m[m["observer"] == obs].reset_index(drop=True)
        want = res.metrics.drop(columns="setting")
        pd.testing.assert_frame_equal(rows[list(want.columns)], want, check_exact=True)
        fx_hat = res.history["fx_hat"][:, 0, :]
        np.testing.assert_array_equal(hist[obs]["fx_hat"], fx_hat)
        early, late = claims.chattering_split(traj.t, fx_hat, traj.fx, 0.8, start=0.2)
        np.testing.assert_array_equal(rows["chatter_early"], early)
        np.testing.assert_array_equal(rows["chatter_late"], late)
        assert set(rows["init"]) == {p.init} and set(rows["preset"]) == {name}
        assert set(rows["case"]) == {"60 km/h"} and set(rows["scenario"]) == {"chicane-60"}
        other = ("alpha", "beta", "tau") if obs == "fosmo" else ("lambda1", "lambda2", "lambda3")
        assert rows[list(other)].isna().all().all()  # the other observer's gains: absent


def test_observe_case_with_one_start_and_a_wrong_slot(traj):
    m, _ = paper.observe_case(traj, CASE, TH, init="truth")
    assert set(m["init"]) == {"truth"}
    swapped = PaperCase("x", CASE.source, "paper-sosmo-60", "paper-sosmo-80")
    with pytest.raises(InputError, match="'paper-sosmo-60' is a sosmo preset, expected fosmo"):
        paper.observe_case(traj, swapped, TH)


def test_zero_case_is_evaluate_of_zeros(traj):
    z = paper.zero_case(traj, CASE, TH)
    want = smo.metrics.evaluate(traj, np.zeros((traj.n, 4))).drop(columns="setting")
    pd.testing.assert_frame_equal(z[list(want.columns)], want, check_exact=True)
    assert set(z["observer"]) == {claims.ZERO} and set(z["preset"]) == {"zero estimator"}
    early, late = claims.chattering_split(traj.t, np.zeros((traj.n, 4)), traj.fx, 0.8, start=0.2)
    np.testing.assert_array_equal(z["chatter_early"], early)
    assert list(z.columns[: len(paper.METRIC_COLUMNS)]) == list(paper.METRIC_COLUMNS)


def test_case_conditions_are_smo_conditions_of_the_presets(traj):
    starts = {"fosmo": "ls-slope", "sosmo": "paper"}
    m, hist = paper.observe_case(traj, CASE, TH, init="ls-slope")
    c = paper.case_conditions(traj, CASE, starts, hist)
    g = presets.load(CASE.sosmo).gains_for(traj)
    want = cond.check_sosmo(g, cond.bounds(traj, x2_hat0=np.zeros(4))).drop(columns="setting")
    got = c[c["observer"] == "sosmo"].drop(columns=["case", "observer"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(got[list(want.columns)], want.reset_index(drop=True))
    assert list(c.columns[:2]) == ["case", "observer"] and set(c["case"]) == {"60 km/h"}
    # FOSMO: (13) at t = 0 from the ls-slope start, and along the recorded run
    fo = c[c["observer"] == "fosmo"]
    x2t = fo[fo["condition"] == "13"]["rhs"].to_numpy()
    np.testing.assert_allclose(x2t, np.abs(cond.start_speed(traj, "ls-slope") - traj.omega[0]))
    run = fo[fo["condition"] == "13-run"].reset_index(drop=True)
    want = cond.check_13_along_run(1.2, hist["fosmo"]["omega_hat"], traj)
    pd.testing.assert_frame_equal(run[list(want.columns)], want)
    assert len(run) == 4 and run["share_held"].between(0, 1).all()


def test_cases_states_and_estimates_frames(traj):
    cases = paper.cases_frame({"a": traj})
    row = cases.iloc[0]
    assert row["vx_mean_kmh"] == pytest.approx(np.mean(traj.vx) * 3.6, rel=1e-12)
    assert row["fx_max_abs_FL_N"] == pytest.approx(np.max(np.abs(traj.fx[:, 0])), rel=1e-12)
    assert row["fz_mean_RR_N"] == pytest.approx(np.mean(traj.fz[:, 3]), rel=1e-12)
    assert np.isnan(row["steer_max_deg"])  # no steering recorded
    states = paper.states_frame(traj)
    assert list(states.columns) == ["t", "vx"] + [f"fz_{w}" for w in WHEELS]
    fx_hat = traj.fx + 1.0
    est = paper.estimates_frame(traj, fx_hat, traj.omega * 2)
    np.testing.assert_array_equal(est["fx_hat_RL"], fx_hat[:, 2])
    np.testing.assert_array_equal(est["omega_hat_FR"], 2 * traj.omega[:, 1])
    np.testing.assert_array_equal(est["fx_FL"], traj.fx[:, 0])
    # beside them the torque-only estimate, drawn on every force figure: (Cm - T)/r
    qs = (traj.drive_torque[:, 3] - traj.brake_torque[:, 3]) / traj.radius[3]
    np.testing.assert_allclose(est["fx_qs_RR"], qs, rtol=1e-15, atol=0)


def test_compute_gives_one_frame_per_table_and_figure(tmp_path):
    synthetic("sine", duration=1.5, fx=200.0, fx_offset=60.0, omega0=57.0).save(tmp_path / "a.npz")
    (tmp_path / "p.toml").write_text(
        '[study]\nname = "p"\nkind = "paper"\n[observer]\ncompare_inits = ["truth"]\n'
        '[[cases]]\nlabel = "A"\ntrajectory = "a.npz"\nfosmo = "paper-fosmo-60"\n'
        'sosmo = "paper-sosmo-80"\n'
    )
    f = paper.compute(spec_mod.load(tmp_path / "p.toml"), Context(quiet=True))
    # 4 wheels x (two observers, the zero estimator, the torque-only estimate)
    assert len(f.metrics) == 16 and len(f.cases) == 1 and list(f.states) == ["A"]
    assert set(f.metrics["observer"]) == {"fosmo", "sosmo", claims.ZERO, claims.QS}
    assert set(f.estimates) == {("fosmo", "A"), ("sosmo", "A")}
    assert f.presets[("sosmo", "A")] == "paper-sosmo-80"
    assert f.starts == {"fosmo": "ls-slope", "sosmo": "ls-slope"}  # one start, the default
    assert f.beta["preset"].tolist() == ["paper-sosmo-80"]
    assert "13-run" in set(f.conditions["condition"])
    assert [c.id for c in f.claims] == [c.id for c in claims.evaluate(f.metrics, f.study.claims)]
    assert list(f.alternatives) == ["truth"] and f.dt == pytest.approx(1e-3)
    assert set(f.conditions["observer"]) == {"fosmo", "sosmo"}
