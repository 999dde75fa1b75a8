"""The paper study's report (``studies.paper_report``): its frame helpers on hand-made
frames (worst wheel, counts, the claims under another start, slugs)."""

from __future__ import annotations

import pandas as pd

from studies import claims, paper_report


def test_headline_is_the_worst_wheel():
    m = pd.DataFrame(
        {
            "case": ["c"] * 8,
            "observer": ["fosmo"] * 4 + [claims.ZERO] * 4,
            "preset": ["p"] * 4 + ["zero estimator"] * 4,
            "t_settle": [0.1, 0.3, 0.0, 0.0, 12, 12, 0, 0],
            "chattering": [2.0, 3.0, 1.0, 1.0, 0.1, 0.2, 0.0, 0.0],
            "nrmse_force": [2.0, 4.0, 1.0, 1.0, 140, 142, 1, 1],
            "settled": [True] * 4 + [False, False, True, True],
            "diverged": [False] * 8,
        }
    )
    h = paper_report.headline(m)
    assert h["estimator"].tolist() == ["p", "zero estimator"]
    assert h["t_settle_max"].tolist() == [0.3, 12.0] and h["nrmse_force_max"].tolist() == [4, 142]
    assert h["settled"].tolist() == ["4/4", "2/4"]


def test_conditions_summary_worst_wheel_and_count():
    conds = pd.DataFrame(
        {
            "case": ["c"] * 4,
            "observer": ["sosmo"] * 4,
            "condition": ["24"] * 4,
            "text": ["beta > |Phi|"] * 4,
            "lhs": [150.0] * 4,
            "rhs": [100.0, 160.0, 90.0, 155.0],
            "holds": [True, False, True, False],
        }
    )
    s = paper_report.conditions_summary(conds).iloc[0]
    assert s["rhs (max over wheels)"] == 160.0 and s["holds on"] == "2/4 wheels"


def test_claims_against_another_start():
    fig = {"what": "adaptive-feasible", "n_so": 0, "so_tuned": True}
    a = claims.Claim("x", "c", "p", True, 1.0, 2.0, "s", fig | {"n_ad": 1})
    b = claims.Claim("x", "c", "p", False, 3.0, 2.0, "s", fig | {"n_ad": 2})
    f = paper_report.claims_against([a], [b], "truth")
    assert f.loc[0, "verdict (truth)"] == "does not hold" and f.loc[0, "value (truth)"] == 3.0
    assert f.loc[0, "detail (truth)"].startswith("the adaptive front has 2 feasible points")
    assert f.loc[0, "detail (truth)"].endswith("SOSMO front 0") and f.loc[0, "verdict"] == "holds"


def test_slug():
    assert paper_report.slug("60 km/h") == "60-km-h" and paper_report.slug("Wet, 80") == "wet-80"
