"""smo.observe(torque=): the estimators see only the measured torques.

The seam: observing with a torque class equals observing a trajectory whose logged
torques were replaced by the measured ones (the metrics read only the truth's Fx, omega
and Fz). The physics: on a wheel at constant speed the estimate is the torque balance,
so a brake gain error g maps 1:1 into the force, ``F_hat = -g T / r``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import smo
from models.synthetic import synthetic
from models.torque import TORQUES, measured


@pytest.fixture(scope="module")
def braking():
    """Constant braking force at constant speed: T = r |Fx| on every wheel, Cm = 0."""
    return synthetic("constant", duration=1.5, fx=-1000.0, omega0=60.0)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_observe_sees_the_measured_torques_only(braking, backend):
    model = dataclasses.replace(TORQUES["production"], seed=5)
    drive, brake = measured(braking, model)
    assert not np.array_equal(brake, braking.brake_torque)
    gains = smo.presets.load("paper-sosmo-60").gains_for(braking)
    got = smo.observe(braking, gains, torque=model, record=[0], backend=backend)
    swapped = braking.replace(drive_torque=drive, brake_torque=brake)
    want = smo.observe(swapped, gains, record=[0], backend=backend)
    assert np.array_equal(got.history["fx_hat"], want.history["fx_hat"])
    exact = smo.observe(braking, gains, torque=TORQUES["exact"], record=[0], backend=backend)
    plain = smo.observe(braking, gains, record=[0], backend=backend)
    assert np.array_equal(exact.history["fx_hat"], plain.history["fx_hat"])
    assert got.options["torque"] is model


GAINS = {  # a SOSMO whose beta covers r |Fx| / J = 322 rad/s^2 (paper-sosmo-60's does not)
    "kalman": smo.presets.load("kalman-ideal").gains,
    "sosmo": smo.SOSMOGains(alpha=20.0, beta=2000.0, tau=0.05),
}


@pytest.mark.parametrize("kind", GAINS)
def test_a_brake_gain_error_maps_one_to_one_into_the_force(braking, kind):
    model = dataclasses.replace(
        TORQUES["production"], brake_lag=(0.0, 0.0), brake_drift=0.0, brake_noise=0.0, seed=2
    )
    g = model.draw().brake_gain
    res = smo.observe(braking, GAINS[kind], torque=model, record=[0], init="truth")
    late = res.history["fx_hat"][braking.t >= 1.0, 0]  # (n, 4), long after the start
    np.testing.assert_allclose(late.mean(axis=0), -1000.0 * g, rtol=5e-3)  # SOSMO: its ripple
    if kind == "kalman":  # linear: no ripple, the error is the torque's alone
        err = res.metrics["rmse_force"].to_numpy()
        np.testing.assert_allclose(err, 1000.0 * np.abs(g - 1), rtol=0.05, atol=5.0)
