"""The pareto study's report (``studies.pareto_report``): its sentences on hand-made rows."""

import math

from studies import pareto_report


def test_a_diverged_figure_reads_diverged_not_undefined():
    row = {"t_settle": 6.0, "chattering": math.nan, "nrmse_force": math.nan}
    ok = pareto_report._desc({**row, "n_unsettled": 0, "n_diverged": 0, "t_settle": 0.2})
    assert ok == "t_settle 0.2 s, chattering undefined, nrmse_force undefined (settles)"
    bad = pareto_report._desc({**row, "n_unsettled": 2, "n_diverged": 2})
    assert bad == (
        "t_settle 6 s, chattering diverged (2 lanes), nrmse_force diverged (2 lanes) "
        "(2 lanes never settle, 2 diverge)"
    )


def test_a_chattering_over_part_of_the_cases_says_how_many():
    row = {
        "t_settle": 0.3, "chattering": 4.0, "nrmse_force": 9.0, "n_unsettled": 0,
        "n_diverged": 0, "chattering_cases": 2.0, "t_settle@a": 0.3, "t_settle@b": 0.2,
        "t_settle@c": 0.1,
    }  # fmt: skip
    assert "chattering 4 N (over the 2 of 3 cases with a quiet second)" in pareto_report._desc(row)
    assert "(over" not in pareto_report._desc({**row, "chattering_cases": 3.0})
