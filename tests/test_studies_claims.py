"""The paper's claims are computed: the v2 chattering split on analytic signals, verdicts
follow their inputs, "tracks Fx" never passes the zero estimator, and the two observers'
fronts are compared at matched convergence time."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import smo
from models.trajectory import WHEELS
from studies import claims, claims_report, paper
from studies.claims_report import detail
from studies.schema import PaperCase, PaperClaims, Source


def test_chattering_split_against_analytic_rms():
    """The split is on the force *error*: the truth's own fast content cancels, a 50 Hz
    ripple of amplitude a on the estimate in [0, 2 s] is its RMS a / sqrt(2) there (the
    10 Hz low-pass passes |L(50 Hz)| = 1/sqrt(1 + 5^4) = 0.04 of it, so the fast part
    keeps 0.96-1.04 of the amplitude), and the start-up counts from t = 0."""
    dt, a = 1e-3, 80.0
    t = np.arange(0, 6.0 + dt / 2, dt)
    # a truth with fast content of its own: a slow swing plus 200 N steps every 0.25 s
    truth = 300.0 * np.sin(2 * np.pi * 0.5 * t) + 200.0 * (np.floor(t / 0.25) % 2)
    ripple = np.where(t <= 2.0, a * np.sin(2 * np.pi * 50 * t), 0.0)
    fx = np.stack([truth, truth], axis=1)
    x = np.stack([truth + ripple, truth], axis=1)
    early, late = claims.chattering_split(t, x, fx, 2.0)
    np.testing.assert_allclose(early[0], a / np.sqrt(2), rtol=0.05)
    assert late[0] < 0.05 * a
    assert early[1] == 0.0 and late[1] == 0.0  # the truth itself: no chattering
    # the estimate of the truth's fast content: chattering, where v1 counted the truth
    slow = 300.0 * np.sin(2 * np.pi * 0.5 * t)
    lagged = np.stack([slow, slow], axis=1)  # misses the steps entirely
    e_l, l_l = claims.chattering_split(t, lagged, fx, 2.0)
    assert e_l[0] > 20.0 and l_l[0] > 20.0
    # the start-up counts: an estimate that starts at 0 and reaches a 500 N truth in 50 ms
    ramp = np.clip(t / 0.05, 0.0, 1.0)[:, None]
    base = fx + 500.0
    e0, l0 = claims.chattering_split(t, ramp * base, base, 2.0)
    e5, _ = claims.chattering_split(t, ramp * base, base, 2.0, start=0.5)
    assert e0[0] > 5.0 and e5[0] < 1e-6 and l0[0] < 1e-6
    # a non-finite lane gives NaN, not a number
    x[100, 1] = np.nan
    early, late = claims.chattering_split(t, x, fx, 2.0)
    assert np.isnan(early[1]) and np.isnan(late[1]) and np.isfinite(early[0])


def frame() -> pd.DataFrame:
    """A metrics frame in which every claim holds (per case: 2 observers x 4 wheels), with
    the zero estimator's rows as the 'tracks Fx' reference (~140 % of the force scale)."""
    rows = []
    for case in ("60 km/h", "80 km/h"):
        for obs, chat, early, late, nrmse in (
            ("fosmo", 40.0, 90.0, 10.0, 2.0),
            ("sosmo", 5.0, 6.0, 5.0, 2.0),
            (claims.ZERO, 0.3, 11.0, 0.3, 140.0),
        ):
            for w in WHEELS:
                rows.append(
                    dict(
                        case=case,
                        observer=obs,
                        wheel=w,
                        settled=obs != claims.ZERO,
                        t_settle=0.8 if obs != claims.ZERO else 12.0,
                        diverged=False,
                        chattering=chat,
                        nrmse_force=nrmse,
                        chatter_early=early,
                        chatter_late=late,
                    )
                )
    return pd.DataFrame(rows)


def verdicts(df: pd.DataFrame, th: PaperClaims | None = None) -> dict[tuple[str, str], bool]:
    return {(c.id, c.case): c.holds for c in claims.evaluate(df, th or PaperClaims())}


def test_all_claims_hold_on_a_good_run():
    v = verdicts(frame())
    assert len(v) == 12 and all(v.values())
    assert PaperClaims().nrmse_max == smo.NRMSE_LIMIT and PaperClaims().chattering_start == 0.0


@pytest.mark.parametrize(
    ("observer", "column", "value", "claim"),
    [
        ("fosmo", "settled", False, "fosmo-finite-time"),
        ("sosmo", "diverged", True, "sosmo-finite-time"),
        ("fosmo", "chatter_late", 60.0, "fosmo-early-chattering"),  # ratio 90/60 < 2
        ("sosmo", "chattering", 41.0, "sosmo-less-chattering"),
        ("sosmo", "nrmse_force", 22.0, "sosmo-tracks-fx"),
        ("fosmo", "nrmse_force", np.nan, "fosmo-tracks-fx"),
    ],
)
def test_changing_one_input_flips_exactly_that_verdict(observer, column, value, claim):
    df = frame()
    sel = (df["case"] == "80 km/h") & (df["observer"] == observer)
    if column in ("settled", "diverged", "nrmse_force", "chattering", "chatter_late"):
        sel &= df["wheel"] == "RL"  # one wheel is enough: every aggregate is the worst wheel
    df.loc[sel, column] = value
    v = verdicts(df)
    flipped = {k for k, ok in v.items() if not ok}
    assert flipped == {(claim, "80 km/h")}


def test_tracks_fx_fails_when_the_zero_estimator_would_pass():
    """A 'tracks Fx' verdict the zero estimator would also get is no verdict: with a limit
    it meets (here 150 % > its 140 %), neither observer tracks Fx, and the detail says
    why; without a zero-estimator reference there is no verdict either."""
    df = frame()
    v = verdicts(df, PaperClaims(nrmse_max=150.0))
    assert not v[("fosmo-tracks-fx", "60 km/h")] and not v[("sosmo-tracks-fx", "80 km/h")]
    c = next(c for c in claims.evaluate(df, PaperClaims(nrmse_max=150.0)) if "tracks" in c.id)
    assert "zero estimator scores 140 % and passes too" in detail(c)
    only = df[df["observer"] != claims.ZERO]
    assert not any(v for (cid, _), v in verdicts(only).items() if cid.endswith("tracks-fx"))


@pytest.mark.parametrize("scenario", ["chicane-60", "chicane-80", "brake", "drive-cycle"])
def test_the_zero_estimator_never_tracks_fx(simulated, scenario):
    """The bug this guards against: on the scenarios the reports use, the zero estimator
    (F_hat = 0, scored with smo.metrics.evaluate) fed in as if it were an observer must
    not get "tracks Fx" at the default limit, with or without the reference guard."""
    traj = simulated(scenario)
    case = PaperCase(scenario, Source(scenario=scenario), "paper-fosmo-60", "paper-sosmo-60")
    th = PaperClaims()
    zero = paper.zero_case(traj, case, th)
    assert zero["nrmse_force"].max() > 5 * th.nrmse_max  # fails by a wide margin
    as_observer = zero.assign(observer="fosmo")
    for frame_ in (as_observer, pd.concat([as_observer, zero], ignore_index=True)):
        (c,) = [c for c in claims.evaluate(frame_, th) if c.id == "fosmo-tracks-fx"]
        assert not c.holds, detail(c)


def test_thresholds_come_from_the_study_file():
    df = frame()
    assert verdicts(df, PaperClaims(nrmse_max=1.5))[("fosmo-tracks-fx", "60 km/h")] is False
    assert verdicts(df, PaperClaims(nrmse_max=2.5))[("fosmo-tracks-fx", "60 km/h")] is True
    # early/late ratio is 9: a stricter reading of "chatters in [0, 2 s]" flips it
    assert (
        verdicts(df, PaperClaims(chattering_ratio_min=10))[("fosmo-early-chattering", "60 km/h")]
        is False
    )


def test_numbers_in_details_and_frame():
    cs = claims.evaluate(frame(), PaperClaims())
    c = next(c for c in cs if c.id == "sosmo-less-chattering")
    assert c.value == pytest.approx(5.0 / 40.0, rel=1e-12)
    assert "5 N" in detail(c) and "40 N" in detail(c) and "max over wheels" in detail(c)
    assert "at the paper's gains" in c.paper
    t = next(c for c in cs if c.id == "fosmo-tracks-fx")
    assert "zero estimator 140 %" in detail(t)
    f = claims_report.to_frame(cs)
    assert list(f.columns) == [
        "claim",
        "case",
        "paper",
        "verdict",
        "holds",
        "value",
        "threshold",
        "unit",
        "detail",
    ]
    assert set(f["verdict"]) == {"holds"}


def _front(points):
    return pd.DataFrame(points, columns=["t_settle", "chattering"])


def test_matched_chattering_compares_the_fronts_at_the_same_t_settle():
    """FOSMO (0.1 s, 10 N), (0.2, 5), (0.4, 2); SOSMO (0.15, 4), (0.3, 1.5): both reach
    [0.15, 0.3 s]; at t = 0.15, 0.2, 0.3 the step curves give FOSMO 10, 5, 5 N and SOSMO
    4, 4, 1.5 N: ratios 0.4, 0.8, 0.3, so SOSMO chatters less at every matched time."""
    fo = _front([(0.1, 10.0), (0.2, 5.0), (0.4, 2.0)])
    so = _front([(0.15, 4.0), (0.3, 1.5)])
    c = claims.matched_chattering({"fosmo": fo, "sosmo": so}, "c", init="ls-slope")
    assert c.holds and c.value == pytest.approx(0.8) and c.id == "sosmo-less-chattering-matched"
    assert "at 3 matched t_settle in [0.15, 0.3 s]" in detail(c) and "init ls-slope" in c.paper
    # SOSMO at 12 N until 0.3 s: ratios 1.2 and 12 / 5 = 2.4, then 0.3: it fails
    worse = _front([(0.15, 12.0), (0.3, 1.5)])
    c = claims.matched_chattering({"fosmo": fo, "sosmo": worse})
    assert not c.holds and c.value == pytest.approx(2.4)
    assert "chatters less at 1;" in detail(c)
    # fronts that do not overlap in t_settle, or an empty one: no comparison, no claim
    far = _front([(1.0, 0.1)])
    c = claims.matched_chattering({"fosmo": fo, "sosmo": far})
    assert not c.holds and np.isnan(c.value) and "do not overlap" in detail(c)
    c = claims.matched_chattering({"fosmo": fo, "sosmo": far.iloc[0:0]})
    assert not c.holds and "empty" in detail(c)


def test_a_chattering_claim_without_numbers_says_why():
    """Metrics v3: a wheel that never settles has no quiet second after t_conv, so its
    chattering is undefined -- not diverged; the claim's detail says which."""
    df = frame()
    so = (df["observer"] == "sosmo") & (df["case"] == "60 km/h")
    df.loc[so, "chattering"] = np.nan
    c = next(x for x in claims.evaluate(df, PaperClaims()) if x.id == "sosmo-less-chattering")
    assert not c.holds and "SOSMO undefined (no quiet second after t_conv)" in detail(c)
    df.loc[so, "diverged"] = True
    c = next(x for x in claims.evaluate(df, PaperClaims()) if x.id == "sosmo-less-chattering")
    assert "SOSMO diverged vs FOSMO" in detail(c)


def test_the_adaptive_claims_follow_the_fronts():
    """Issue 21's claims: feasible where fixed SOSMO is not, and the matched chattering
    against FOSMO with the adaptive front in SOSMO's place."""
    fo = pd.DataFrame({"t_settle": [0.5, 1.0], "chattering": [10.0, 4.0]})
    ad = pd.DataFrame({"t_settle": [0.6, 1.0], "chattering": [5.0, 2.0]})
    empty = fo.iloc[0:0]
    feas, matched = claims.adaptive_claims({"fosmo": fo, "sosmo": empty, "sosmo-adaptive": ad})
    assert feas.holds and feas.value == 2.0 and "fixed SOSMO front 0" in detail(feas)
    assert matched.id == "adaptive-less-chattering-matched" and matched.holds
    assert "adaptive SOSMO's front chatters less" in detail(matched)
    feas2, _ = claims.adaptive_claims({"fosmo": fo, "sosmo": fo, "sosmo-adaptive": ad})
    assert not feas2.holds  # fixed SOSMO is feasible too
    worse = ad.assign(chattering=[20.0, 9.0])
    assert not claims.adaptive_claims({"fosmo": fo, "sosmo-adaptive": worse})[1].holds
    assert claims.adaptive_claims({"fosmo": fo, "sosmo": fo}) == []
    imp = claims.adaptive_claims({"fosmo": fo, "sosmo-adaptive": ad}, scheme="implicit")
    assert [c.id for c in imp] == [
        "adaptive-feasible-implicit",
        "adaptive-less-chattering-matched-implicit",
    ]
    assert all("(tuned fronts, implicit scheme" in c.paper for c in imp), [c.paper for c in imp]
    assert "implicit" not in feas.paper + matched.paper  # Euler: the wording as before


def with_torque_only(df: pd.DataFrame, nrmse: float) -> pd.DataFrame:
    """``df`` plus rows of the torque-only estimate scoring ``nrmse`` on every wheel."""
    z = df[df["observer"] == claims.ZERO]
    return pd.concat([df, z.assign(observer=claims.QS, nrmse_force=nrmse)], ignore_index=True)


def test_tracks_fx_is_no_result_where_the_torques_alone_meet_the_limit():
    """The torque-only estimate (Cm - T)/r meets the 20 % limit (here 1 %): no observer
    "tracks Fx" then, the detail says why, and each observer's "beats the torque-only
    estimate" claim compares the worst wheels (observers at 2 % against 1 % lose)."""
    df = with_torque_only(frame(), 1.0)
    cl = {(c.id, c.case): c for c in claims.evaluate(df, PaperClaims())}
    track = cl[("fosmo-tracks-fx", "60 km/h")]
    assert not track.holds
    assert "torque-only estimate (Cm − T)/r scores 1 %" in claims_report.detail(track)
    beats = cl[("sosmo-beats-torque-only", "80 km/h")]
    worst = df[(df["observer"] == "sosmo") & (df["case"] == "80 km/h")]["nrmse_force"].max()
    assert not beats.holds and beats.value == pytest.approx(worst / 1.0) and worst > 1.0


def test_an_observer_beats_the_torque_only_estimate_where_it_misses_more():
    """With the torque-only estimate at 25 % (an ABS stop: J dω/dt is a fifth of the
    force), the limit no longer passes it: "tracks Fx" holds again and each observer
    beats it by its worst wheel's ratio; a diverged wheel never beats it."""
    df = with_torque_only(frame(), 25.0)
    cl = {(c.id, c.case): c for c in claims.evaluate(df, PaperClaims())}
    assert cl[("fosmo-tracks-fx", "60 km/h")].holds
    b = cl[("fosmo-beats-torque-only", "60 km/h")]
    worst = df[(df["observer"] == "fosmo") & (df["case"] == "60 km/h")]["nrmse_force"].max()
    assert b.holds and b.value == pytest.approx(worst / 25.0)
    sel = (df["observer"] == "fosmo") & (df["case"] == "60 km/h") & (df["wheel"] == "FL")
    df.loc[sel, "nrmse_force"] = np.nan
    (c,) = [c for c in claims.evaluate(df, PaperClaims()) if c.id == b.id and c.case == b.case]
    assert not c.holds and c.value == np.inf and "diverged" in claims_report.detail(c)


def test_a_claim_the_torque_only_estimate_also_meets_is_no_result():
    fronts = {"sosmo-adaptive": pd.DataFrame({"t_settle": [1.0], "chattering": [5.0]})}
    (feasible, _) = claims.adaptive_claims(fronts, "train")
    assert feasible.holds
    c = claims.no_result(feasible, "the torque-only estimate is feasible on the same cases")
    assert not c.holds and c.id == feasible.id and c.value == feasible.value
    assert claims_report.detail(c).endswith("feasible on the same cases: no result")
