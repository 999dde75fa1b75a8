"""Quiet samples (``smo.quiet``, docs/metrics.md): hand-computed masks on
synthetic forces -- event windows, the truth's own fast content widened by its margin."""

import numpy as np
import pytest
from scipy import signal

from models.synthetic import synthetic
from smo.metric_options import lowpass_sos
from smo.quiet import QUIET, dilate, truth_quiet


def _with_events(tr, events):
    return tr.replace(meta={**tr.meta, "events": list(events)})


def test_a_quiet_force_is_quiet_but_around_its_events():
    tr = _with_events(synthetic("constant", fx=0.0, duration=4.0), [1.0, 2.5])
    q = truth_quiet(tr)
    t = tr.t
    # [t_ev - 50 ms, t_ev + hold + 0.1 s] = [0.95, 1.6] and [2.45, 3.1], by hand
    loud = ((t >= 0.95 - 1e-12) & (t <= 1.6 + 1e-12)) | ((t >= 2.45 - 1e-12) & (t <= 3.1 + 1e-12))
    np.testing.assert_array_equal(q, np.repeat(~loud[:, None], 4, axis=1))
    assert (~q[:, 0]).sum() == 651 + 651  # 0.65 s at 1 kHz, both ends included


def test_the_truths_own_fast_content_is_left_out_with_its_margin():
    """A 100 N pulse on one wheel at 1.0 s: loud where |F - LP(F)| > 2 N (2 N > 0.5 % S
    here), widened by 0.1 s on each side; the other wheels stay quiet."""
    N, k0 = 3001, 1000

    def force(t):
        f = np.zeros((t.size, 4))
        f[k0, 1] = 100.0
        return f

    tr = _with_events(synthetic(force, duration=3.0), [])
    q = truth_quiet(tr)
    resp = signal.sosfilt(lowpass_sos(10.0, 1e-3), tr.fx[:, 1])
    loud = np.abs(tr.fx[:, 1] - resp) > 2.0
    first, last = np.flatnonzero(loud)[[0, -1]]
    assert first == k0 and last > k0  # the pulse, then the filter's ringing
    want = np.ones(N, dtype=bool)
    want[first - 100 : last + 101] = False  # +-0.1 s = 100 samples
    np.testing.assert_array_equal(q[:, 1], want)
    assert q[:, [0, 2, 3]].all()


def test_the_zero_state_start_transient_of_a_loaded_wheel_is_not_quiet():
    tr = _with_events(synthetic("constant", fx=1000.0, duration=2.0), [])
    q = truth_quiet(tr)
    step = 1000.0 - signal.sosfilt(lowpass_sos(10.0, 1e-3), np.full(tr.n, 1000.0))
    last = np.flatnonzero(np.abs(step) > 5.0)[-1]  # 0.5 % of S = 1000 N
    assert not q[: last + 100].any() and q[last + 101 :].all()


@pytest.mark.parametrize("n", [0, 1, 7])
def test_dilate_is_a_moving_max(n):
    rng = np.random.default_rng(n)
    m = rng.random((200, 3)) > 0.97
    want = np.array([[m[max(0, k - n) : k + n + 1, j].any() for j in range(3)] for k in range(200)])
    np.testing.assert_array_equal(dilate(m, n), want)


def test_the_rule_is_designs():
    assert (QUIET.pre, QUIET.post, QUIET.margin) == (0.05, 0.1, 0.1)
    assert (QUIET.floor_abs, QUIET.floor_rel, QUIET.quiet_min) == (2.0, 0.005, 1.0)
