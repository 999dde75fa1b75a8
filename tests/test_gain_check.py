"""smo.gain_check: gains that would overflow are refused before a run, in one line and
without a numpy warning (main 8d1039e ran them: overflow warnings, lanes 'diverged')."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _tuning_synth import chicane_like

import smo
from models.errors import InputError
from smo.gain_check import MAX_GAIN, check_gains

HUGE = [
    (smo.SOSMOGains(alpha=1e308, beta=150.0, tau=0.05), "SOSMOGains.alpha must be finite"),
    (smo.SOSMOGains(alpha=1.5, beta=1e200, tau=0.05), "SOSMOGains.beta must be finite"),
    (  # beta = 2 eps alpha + lam + 4 eps^2: finite fields, an overflowing pre-scaled C
        smo.AdaptiveSOSMOGains(
            alpha_min=1.0, alpha_max=10.0, rate=10.0, eps=1e153, lam=1.0, mu=1e-3, tau=0.05
        ),
        "pre-scaled C",
    ),
    (smo.FOSMOGains(1.0, 1e300, 1e3), "FOSMOGains.lambda2 must be finite"),
]


@pytest.mark.parametrize("gains, match", HUGE)
def test_gains_that_overflow_are_refused_without_a_warning(gains, match):
    tr = chicane_like(duration=0.6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (overflow) fails the test
        with pytest.raises(InputError, match=match) as err:
            smo.observe(tr, gains)
    assert "\n" not in str(err.value) and "lower the gains" in str(err.value)


def test_the_bound_is_the_square_root_of_the_largest_float_and_sane_gains_pass():
    assert np.isfinite(MAX_GAIN * MAX_GAIN) and not np.isfinite(MAX_GAIN * MAX_GAIN * 4)
    tr = chicane_like(duration=0.6)
    U = -tr.radius / tr.inertia
    check_gains(smo.SOSMOGains(alpha=1.5, beta=150.0, tau=0.05), "euler", tr.dt, U)
    with pytest.raises(InputError, match=r"tau must be >= dt=0.001 s under scheme 'euler'"):
        check_gains(smo.SOSMOGains(alpha=1.5, beta=150.0, tau=1e-4), "euler", tr.dt, U)
    check_gains(smo.SOSMOGains(alpha=1.5, beta=150.0, tau=1e-4), "implicit", tr.dt, U)
    with pytest.raises(InputError, match=r"q/r must be in"):  # the Kalman line first
        check_gains(smo.KalmanGains(q=1e308, r=1e-12), "euler", tr.dt, U)
