"""studies.torque_cost: what the torque class costs each estimator.

On a wheel braking at constant speed (``models.synthetic``, balance mode: ``T = r |Fx|``,
``omega`` constant) the torque-only estimate with exact torques is the force itself, and
with a torque class its error is the class's brake error over ``r``: about
``100 |g - 1|`` per cent for a pad gain ``g`` (plus the pressure noise and a drift below
1 %). A linear observer tracks the same wrong balance (the 1:1 mapping).
"""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from studies import spec as spec_mod
from studies import torque_cost
from studies.context import Context
from studies.robustness_report import torque_verdict
from studies.schema import TorqueCost
from tuning.suite_file import load as load_suite

SUITE = """
name = "brakes"
encoder = "ideal"
[[scenario]]
file = "brake.npz"
variants = 2
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("torque-cost")
    synthetic("constant", fx=-1000.0, omega0=60.0, duration=1.2).save(d / "brake.npz")
    (d / "brakes.toml").write_text(SUITE)
    tc = TorqueCost(("kalman-ideal",), ("exact", "production"), str(d / "brakes.toml"))
    return tc, torque_cost.compute(tc, "ls-slope", Context(quiet=True))


def test_the_torque_only_estimate_carries_the_brake_error_one_to_one(run):
    tc, pw = run
    suite = load_suite(tc.suite).with_torque("production")
    qs = pw[pw["preset"] == torque_cost.TORQUE_ONLY]
    exact = qs[qs["torque"] == "exact"]
    assert np.all(exact["nrmse_force"] < 1e-9)  # the balance holds exactly
    noise = 100 * 12.0 / 0.29 / 1000.0  # the pressure noise as a force, % of the scale
    for c in suite:
        g = c.torque.draw().brake_gain
        got = qs[(qs["torque"] == "production") & (qs["case"] == c.label)]["nrmse_force"]
        want = np.hypot(100 * np.abs(g - 1), noise)
        np.testing.assert_allclose(got.to_numpy(), want, atol=1.0)
    kf = pw[(pw["preset"] == "kalman-ideal") & (pw["torque"] == "production")]
    qp = qs[qs["torque"] == "production"]
    np.testing.assert_allclose(  # the observer inherits the same error, wheel by wheel
        kf["rmse_force"].to_numpy(), qp["rmse_force"].to_numpy(), rtol=0.1
    )


def test_the_summary_table_and_sentence_come_from_the_figures(run):
    tc, pw = run
    s = torque_cost.summarise(pw)
    worst = s[(s["preset"] == torque_cost.TORQUE_ONLY) & (s["torque"] == "production")]
    assert float(worst["nrmse_force"].iloc[0]) == pytest.approx(
        pw[(pw["preset"] == torque_cost.TORQUE_ONLY) & (pw["torque"] == "production")][
            "nrmse_force"
        ].max()
    )
    t = torque_cost.table(s, tc.classes)
    assert list(t["estimator"]) == ["kalman-ideal", torque_cost.TORQUE_ONLY, "zero estimator"]
    assert "nrmse_force [%] production" in t and "t_settle [s] exact" in t
    line = torque_verdict(s, tc.classes)
    assert line is not None and "`production`" in line and "torque-only" in line


def test_the_robustness_study_reads_its_torque_part():
    body = spec_mod.load(spec_mod.resolve("robustness"), quick=True).body
    assert body.torque is not None and body.torque.nominal_only
    assert body.torque.classes == ("exact", "production", "ev")
    assert "adaptive-fosmo-enc2048" in body.torque.presets


def test_a_bad_torque_class_in_a_study_is_refused(tmp_path):
    text = spec_mod.resolve("robustness").read_text()
    bad = text.replace('classes = ["exact", "production", "ev"]', 'classes = ["exact", "ecu"]')
    assert bad != text
    (tmp_path / "r.toml").write_text(bad)
    with pytest.raises(InputError, match="classes.*exact, production, ev"):
        spec_mod.load(tmp_path / "r.toml")
