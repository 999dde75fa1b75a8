"""Aggregates over wheels and cases (``tuning.aggregate``): the worst case, quantiles,
a diverged lane the worst value (never skipped), undefined figures dropped and counted."""

import numpy as np
import pytest

from tuning.aggregate import BIG, combine, defined_cases, defined_wheel, worst_wheel
from tuning.objective import lane_objectives

NAN = np.nan


def test_a_setting_with_diverged_wheels_never_ranks_above_one_that_runs():
    """brake-heavy#0: FL/FR diverged, RL/RR calm. Skipping the diverged wheels made it the
    'least chattering'; as the worst value it ranks last."""
    lanes = {
        "chattering": np.array([[NAN, NAN, 1.0, 1.0], [5.0, 5.0, 4.0, 4.0]]),
        "nrmse_force": np.array([[NAN, NAN, 3.0, 3.0], [9.0, 9.0, 8.0, 8.0]]),
        "fast_rms": np.array([[NAN, NAN, 30.0, 31.0], [90.0, 90.0, NAN, 80.0]]),
        "t_settle": np.array([[6.0, 6.0, 0.2, 0.2], [0.3, 0.3, 0.3, 0.3]]),
        "diverged": np.array([[True, True, False, False], [False] * 4]),
        "settled": np.array([[False, False, True, True], [True] * 4]),
    }
    obj = lane_objectives(lanes)
    x = obj["chattering"][:, None, :]  # (B=2, C=1, 4)
    assert combine(x, drop_undefined=True).tolist() == [BIG, 5.0]
    assert np.argmin(combine(x, drop_undefined=True)) == 1
    assert obj["nrmse_force"][0].tolist() == [BIG, BIG, 3.0, 3.0]
    # the slip regime's fast_rms: diverged or undefined (never converged) is the worst
    assert obj["fast_rms"].tolist() == [[BIG, BIG, 30.0, 31.0], [90.0, 90.0, BIG, 80.0]]


def test_undefined_lanes_and_cases_drop_out_of_the_chattering_only_and_are_counted():
    x = np.array(
        [
            [[2.0, NAN, 1.0, 1.0], [NAN, NAN, NAN, NAN], [7.0, 3.0, NAN, 1.0]],  # case 1 undefined
            [[NAN] * 4, [NAN] * 4, [NAN] * 4],  # nothing defined
        ]
    )
    assert defined_wheel(x[0]).tolist()[0] == 2.0 and np.isnan(defined_wheel(x[0])[1])
    assert defined_cases(x).tolist() == [2, 0]
    got = combine(x, "max", drop_undefined=True)
    assert got.tolist() == [7.0, BIG]  # the max over the two defined cases; none: BIG
    med = combine(x, "median", drop_undefined=True)
    assert med[0] == pytest.approx(np.median([2.0, 7.0]))
    # without drop_undefined a case of NaN lanes is the worst, as for the other figures
    assert combine(x, "max").tolist() == [BIG, BIG]
    assert worst_wheel(x[0]).tolist() == [2.0, BIG, 7.0]


def test_quantiles_and_the_worst_case_on_defined_figures():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 10, (3, 9, 4))
    per_case = x.max(axis=2)
    np.testing.assert_array_equal(combine(x), per_case.max(axis=1))
    np.testing.assert_allclose(combine(x, "q75"), np.quantile(per_case, 0.75, axis=1))
    np.testing.assert_array_equal(combine(x, drop_undefined=True), combine(x))
    assert (defined_cases(x) == 9).all()
