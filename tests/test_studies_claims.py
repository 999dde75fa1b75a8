"""The paper's claims are computed: analytic chattering split; verdicts follow their inputs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from models.trajectory import WHEELS
from studies import claims
from studies.schema import PaperClaims


def test_chattering_split_against_analytic_rms():
    # 50 Hz ripple of amplitude A in [0, 2 s], a slow 0.5 Hz force swing all along.
    dt, a = 1e-3, 80.0
    t = np.arange(0, 6.0 + dt / 2, dt)
    slow = 300.0 * np.sin(2 * np.pi * 0.5 * t)
    ripple = np.where(t <= 2.0, a * np.sin(2 * np.pi * 50 * t), 0.0)
    x = np.stack([slow + ripple, slow], axis=1)
    early, late = claims.chattering_split(t, x, 2.0)
    # 2nd-order Butterworth high-pass at 10 Hz: |H(50 Hz)| = 25/sqrt(1 + 25^2) ~ 0.9992,
    # |H(0.5 Hz)| = 0.0025 (slow part ~0.5 N RMS); the start-up transient is short.
    np.testing.assert_allclose(early[0], a / np.sqrt(2), rtol=0.03)
    assert late[0] < 3.0 and early[1] < 3.0 and late[1] < 1.0
    # a start-up transient (a 2 kN spike in the first 0.1 s) is left out with start=0.5
    x_spike = x.copy()
    x_spike[t < 0.1, 0] += 2000.0
    e0, _ = claims.chattering_split(t, x_spike, 2.0)
    e5, _ = claims.chattering_split(t, x_spike, 2.0, start=0.5)
    assert e0[0] > 2 * e5[0]
    np.testing.assert_allclose(e5[0], a / np.sqrt(2), rtol=0.03)
    # a non-finite lane gives NaN, not a number
    x[100, 1] = np.nan
    early, late = claims.chattering_split(t, x, 2.0)
    assert np.isnan(early[1]) and np.isnan(late[1]) and np.isfinite(early[0])


def frame() -> pd.DataFrame:
    """A metrics frame in which every claim holds (per case: 2 observers x 4 wheels)."""
    rows = []
    for case in ("60 km/h", "80 km/h"):
        for obs, chat, early, late in (("fosmo", 40.0, 90.0, 10.0), ("sosmo", 5.0, 6.0, 5.0)):
            for w in WHEELS:
                rows.append(
                    dict(
                        case=case,
                        observer=obs,
                        wheel=w,
                        converged=True,
                        t_conv=0.8,
                        diverged=False,
                        chattering=chat,
                        nrmse_force=2.0,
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


@pytest.mark.parametrize(
    ("observer", "column", "value", "claim"),
    [
        ("fosmo", "converged", False, "fosmo-finite-time"),
        ("sosmo", "diverged", True, "sosmo-finite-time"),
        ("fosmo", "chatter_late", 60.0, "fosmo-early-chattering"),  # ratio 90/60 < 2
        ("sosmo", "chattering", 41.0, "sosmo-less-chattering"),
        ("sosmo", "nrmse_force", 12.0, "sosmo-tracks-fx"),
        ("fosmo", "nrmse_force", np.nan, "fosmo-tracks-fx"),
    ],
)
def test_changing_one_input_flips_exactly_that_verdict(observer, column, value, claim):
    df = frame()
    sel = (df["case"] == "80 km/h") & (df["observer"] == observer)
    if column in ("converged", "diverged", "nrmse_force"):
        sel &= df["wheel"] == "RL"  # one wheel is enough
    df.loc[sel, column] = value
    v = verdicts(df)
    flipped = {k for k, ok in v.items() if not ok}
    assert flipped == {(claim, "80 km/h")}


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
    assert "5 N" in c.detail and "40 N" in c.detail
    f = claims.to_frame(cs)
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


def test_differences_explain_failures_from_the_conditions():
    df = frame()
    df.loc[df["observer"] == "fosmo", "converged"] = False
    cs = claims.evaluate(df, PaperClaims())
    conds = pd.DataFrame(
        [
            dict(
                case=case,
                observer="fosmo",
                wheel=w,
                condition="13",
                text="lambda1 > |x2_tilde|",
                lhs=1.2,
                rhs=57.0,
                holds=False,
            )
            for case in ("60 km/h", "80 km/h")
            for w in WHEELS
        ]
    )
    lines = claims.differences(cs, conds)
    fin = [s for s in lines if "converges in finite time (60 km/h)" in s]
    assert len(fin) == 1 and "eq. (13)" in fin[0] and "57" in fin[0]
    assert any(s.startswith("FOSMO at 60 km/h violates") for s in lines)
    # a rerun with another start in which the claim holds names the start as the cause
    good = claims.evaluate(frame(), PaperClaims())
    lines = claims.differences(cs, conds, alternatives={"finite-difference": good})
    fin = next(s for s in lines if "converges in finite time (60 km/h)" in s)
    assert "'finite-difference' for both observers it holds" in fin
    assert "enough to explain" in fin
    lines = claims.differences(cs, conds, alternatives={"truth": cs})
    fin = next(s for s in lines if "converges in finite time (60 km/h)" in s)
    assert "does not hold with the other starts tried either ('truth')" in fin
    # a claim that holds here but fails with another start is reported too
    lines = claims.differences(good, conds.assign(holds=True), alternatives={"paper": cs})
    assert any("but not with the observer start 'paper'" in s for s in lines)
    # nothing to explain when everything holds and every condition is met
    assert (
        claims.differences(claims.evaluate(frame(), PaperClaims()), conds.assign(holds=True)) == []
    )
