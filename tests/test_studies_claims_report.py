"""Why a claim differs from the paper (``studies.claims_report``): the causes come from
the conditions, and reruns from other starts test them."""

from __future__ import annotations

import pandas as pd
from test_studies_claims import frame

from models.trajectory import WHEELS
from studies import claims, claims_report
from studies.schema import PaperClaims


def test_differences_explain_failures_from_the_conditions():
    df = frame()
    df.loc[df["observer"] == "fosmo", "settled"] = False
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
    lines = claims_report.differences(cs, conds)
    fin = [s for s in lines if "converges in finite time (60 km/h)" in s]
    assert len(fin) == 1 and "eq. (13)" in fin[0] and "57" in fin[0]
    assert any(s.startswith("FOSMO at 60 km/h violates") for s in lines)
    # a rerun with another start in which the claim holds names the start as the cause
    good = claims.evaluate(frame(), PaperClaims())
    lines = claims_report.differences(cs, conds, alternatives={"finite-difference": good})
    fin = next(s for s in lines if "converges in finite time (60 km/h)" in s)
    assert "'finite-difference' for both observers it holds" in fin
    assert "enough to explain" in fin
    lines = claims_report.differences(cs, conds, alternatives={"truth": cs})
    fin = next(s for s in lines if "converges in finite time (60 km/h)" in s)
    assert "does not hold with the other starts tried either ('truth')" in fin
    # a claim that holds here but fails with another start is reported too
    lines = claims_report.differences(good, conds.assign(holds=True), alternatives={"paper": cs})
    assert any("but not with the observer start 'paper'" in s for s in lines)
    # nothing to explain when everything holds and every condition is met
    assert (
        claims_report.differences(claims.evaluate(frame(), PaperClaims()), conds.assign(holds=True))
        == []
    )
