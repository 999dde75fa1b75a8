"""The robustness study's report (``studies.robustness_report``) on hand-made frames."""

from __future__ import annotations

import numpy as np
import pandas as pd

from studies import robustness_report


def test_preset_verdict_lines():
    summ = pd.DataFrame(
        {
            "group": ["baseline", "encoder", "road", "baseline"],
            "condition": ["base", "abs-48", "road wet", "base"],
            "preset": ["a", "a", "a", "b"],
            "t_settle": [0.5, 12.0, 0.7, 12.0],
            "chattering": [2.0, np.nan, 3.0, 50.0],
            "nrmse_force": [4.0, np.nan, 5.0, 90.0],
            "n_unsettled": [0, 4, 0, 4],
            "n_diverged": [0, 4, 0, 0],
        }
    )
    assert robustness_report.preset_verdict(summ, "a") == (
        "`a`: baseline t_settle 0.5 s, chattering 2 N, nrmse_force 4 %; diverges under abs-48."
    )
    assert robustness_report.preset_verdict(summ, "b") == "`b`: does not settle in the baseline."
    assert robustness_report.preset_verdict(summ, "c") is None
