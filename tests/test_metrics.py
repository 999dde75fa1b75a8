"""Streaming metrics: against a direct full-history computation, analytic cases, chunks."""

import numpy as np
import pytest
from reference import metrics_lane
from scipy import signal

import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo.metrics import HighPass, MetricOptions, StreamingMetrics, chunk_size

SCALAR = ("t_conv", "chattering", "rmse_force", "rmse_force_all", "nrmse_force", "rmse_omega")


@pytest.mark.parametrize("order", [1, 2, 3])
def test_highpass_matches_sosfilt_across_chunks(order):
    rng = np.random.default_rng(order)
    x = rng.normal(size=(500, 4, 3)).cumsum(axis=0) + 100.0
    sos = signal.butter(order, 10.0, btype="highpass", fs=1000.0, output="sos")
    want = signal.sosfilt(sos, x, axis=0)
    hp = HighPass(sos, (4, 3), chunk=37)
    got, c0 = [], 0
    for m in rng.integers(1, 38, size=100):
        m = int(min(m, 500 - c0))
        if m == 0:
            break
        hp.input_buffer(m)[:] = x[c0 : c0 + m]
        got.append(hp.gain * hp.run(m))
        c0 += m
    np.testing.assert_allclose(np.concatenate(got), want[:c0], rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def observed():
    """SOSMO lanes that converge at different times, some never, on a force step."""
    tr = synthetic(
        "step", duration=3.0, dt=1e-3, fx=[400.0, 380.0, -100.0, 30.0], fx_offset=100.0, t_step=1.2
    )
    g = smo.SOSMOGains(alpha=[[20.0], [40.0], [10.0]], beta=400.0, tau=[[0.05], [0.1], [0.02]])
    runs = {
        c: smo.observe(tr, g, record=[0, 1, 2], chunk=c, backend="numpy") for c in (1, 7, 32, 501)
    }
    runs["numba"] = smo.observe(tr, g, record=[0, 1, 2], backend="numba")
    return tr, runs


@pytest.mark.parametrize("run", [32, "numba"])
def test_streaming_equals_direct_computation(observed, run):
    tr, runs = observed
    res = runs[run]
    for _, row in res.metrics.iterrows():
        b, w = int(row["setting"]), "FL FR RL RR".split().index(row["wheel"])
        h = res.history
        ref = metrics_lane(
            tr.t,
            h["fx_hat"][:, b, w],
            tr.fx[:, w],
            h["omega_hat"][:, b, w],
            tr.omega[:, w],
            tr.fz[:, w],
        )
        assert row["converged"] == ref["converged"]
        for k in SCALAR:
            np.testing.assert_allclose(row[k], ref[k], rtol=1e-9, err_msg=k)
    # not trivial: lanes converge after a transient, some never; the step at 1.2 s
    # is inside the rmse_force window of the converged ones
    m = res.metrics
    assert m["converged"].any() and not m["converged"].all()
    assert (m.loc[m["converged"], "t_conv"] > 0.1).all()


def test_chunk_size_does_not_change_metrics(observed):
    _, runs = observed
    base = runs[501].metrics
    for c, res in runs.items():
        m = res.metrics
        np.testing.assert_array_equal(m["converged"], base["converged"])
        np.testing.assert_array_equal(m["t_conv"], base["t_conv"])
        for k in SCALAR:
            np.testing.assert_allclose(m[k], base[k], rtol=1e-10, err_msg=f"chunk {c}: {k}")


def _stream(t, fx, fx_hat, omega_hat=None, chunk=50, **opts):
    n, L = fx_hat.shape
    omega = np.full((n, 4), 50.0)
    fz = np.full((n, 4), 4000.0)
    B = L
    # lane j on wheel FL of setting j; other wheels copy it
    F = np.repeat(fx_hat[:, None, :], 4, axis=1)
    W = np.repeat(
        (omega_hat if omega_hat is not None else np.full((n, L), 50.0))[:, None, :], 4, axis=1
    )
    acc = StreamingMetrics(
        t, np.repeat(fx[:, None], 4, 1), omega, fz, B, MetricOptions(**opts), chunk
    )
    for c0 in range(0, n, chunk):
        m = min(chunk, n - c0)
        acc.force_buffer(m)[:] = F[c0 : c0 + m]
        acc.update(c0, W[c0 : c0 + m])
    return {k: v[0] for k, v in acc.finalize().items()}


@pytest.mark.parametrize("dense", [0, 10**9])
@pytest.mark.parametrize("chunk", [1, 13, 64, 501])
def test_t_conv_and_rmse_on_constructed_errors(chunk, dense, monkeypatch):
    """Hand-made error patterns with known answers (band 50 N, hold 0.5 s = 500 samples),
    through both restart paths (gathered lanes / whole chunk)."""
    monkeypatch.setattr(StreamingMetrics, "dense_ratio", dense)
    t = np.arange(2001) * 1e-3
    fx = np.full(t.size, 1000.0)
    err = np.empty((t.size, 5))
    err[:, 0] = np.where(t < 0.3, 100.0, 10.0)
    err[700, 0] = 60.0  # one excursion: the streak restarts at sample 701
    err[:, 1] = 100.0  # never in band
    err[:, 2] = 10.0  # always in band
    err[:, 3] = np.where(t < 1.6, 100.0, 10.0)  # in band, but the hold window runs past the end
    err[:, 4] = 10.0
    err[900, 4] = np.nan  # non-finite estimate
    out = _stream(t, fx, fx[:, None] + err, chunk=chunk)
    assert out["converged"].tolist() == [True, False, True, False, False]
    np.testing.assert_allclose(out["t_conv"], [0.701, 2.0, 0.0, 2.0, 2.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        out["rmse_force"][:4],
        [10.0, 100.0, 10.0, np.sqrt((1600 * 1e4 + 401 * 100) / 2001)],
        rtol=1e-12,
    )
    assert out["diverged"].tolist() == [False, False, False, False, True]
    np.testing.assert_allclose(out["t_diverged"][4], 0.9)
    assert np.isnan(out["rmse_force"][4]) and np.isnan(out["chattering"][4])
    np.testing.assert_allclose(out["nrmse_force"][0], 100 * 10.0 / 4000.0, rtol=1e-12)


def test_chattering_is_rms_of_highpassed_sine():
    """A 50 Hz ripple passes the 10 Hz 2nd-order Butterworth high-pass with gain
    |H| = r^2 / sqrt(1 + r^4), r = f / fc; a 1 Hz one is attenuated to ~1 %."""
    t = np.arange(3001) * 1e-3
    fx = np.full(t.size, 500.0)
    est = np.stack(
        [fx + 5.0 * np.sin(2 * np.pi * 50.0 * t), fx + 5.0 * np.sin(2 * np.pi * 1.0 * t)], 1
    )
    out = _stream(t, fx, est, chunk=40, chatter_start=1.0)
    for f, got in zip((50.0, 1.0), out["chattering"]):
        r = f / 10.0
        want = 5.0 / np.sqrt(2) * r**2 / np.sqrt(1 + r**4)
        np.testing.assert_allclose(got, want, rtol=2e-2)


def test_omega_bound_flags_divergence():
    t = np.arange(1001) * 1e-3
    fx = np.full(t.size, 0.0)
    om = np.full((t.size, 2), 50.0)
    om[400:, 1] = 50.0 + 10 * 50.0 + 100.0 + 1.0  # just beyond 10 max|omega| + 100 rad/s
    out = _stream(t, fx, np.zeros((t.size, 2)), omega_hat=om, chunk=64, chatter_start=0.1)
    assert out["diverged"].tolist() == [False, True]
    np.testing.assert_allclose(out["t_diverged"][1], 0.4)


def test_chunk_size_rules():
    assert chunk_size(None, 4 * 1024, 500) == 32
    assert chunk_size(None, 4, 500) == 501  # capped by hold + 1
    assert chunk_size(1000, 4, 20) == 21
    with pytest.raises(InputError, match="chunk"):
        chunk_size(0, 4, 500)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"band_abs": -1.0}, "band_abs"),
        ({"hold": float("nan")}, "hold"),
        ({"chatter_cutoff": 0.0}, "chatter_cutoff"),
        ({"chatter_order": 1.5}, "chatter_order"),
        ({"bogus": 1}, "unknown metric option"),
    ],
)
def test_bad_metric_options(kw, match):
    with pytest.raises(InputError, match=match):
        MetricOptions.coerce(kw)


def test_window_and_cutoff_checked_against_run():
    tr = synthetic("constant", duration=0.3, dt=1e-3)
    g = smo.SOSMOGains(alpha=10.0, beta=200.0, tau=0.02)
    with pytest.raises(InputError, match="chatter_start"):
        smo.observe(tr, g)  # default window starts at 0.5 s
    with pytest.raises(InputError, match="Nyquist"):
        smo.observe(tr, g, metrics={"chatter_start": 0.1, "chatter_cutoff": 600.0})


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_fosmo_streaming_equals_direct_with_a_diverging_neighbour(backend):
    tr = synthetic("step", duration=2.0, dt=1e-3, fx=300.0, fx_offset=0.0, t_step=0.8)
    U = -tr.radius / tr.inertia
    g = smo.FOSMOGains.concat(
        [
            smo.FOSMOGains.from_damping(3.0, 150.0, [[1.0], [2.0]], U),
            smo.FOSMOGains(lambda1=3.0, lambda2=150.0, lambda3=4000.0),  # wrong sign
        ]
    )
    res = smo.observe(tr, g, record=[0, 1, 2], init="finite-difference", chunk=29, backend=backend)
    m, h = res.metrics, res.history
    assert m["diverged"].tolist() == [False] * 8 + [True] * 4
    for _, row in m[~m["diverged"]].iterrows():
        b, w = int(row["setting"]), "FL FR RL RR".split().index(row["wheel"])
        ref = metrics_lane(
            tr.t,
            h["fx_hat"][:, b, w],
            tr.fx[:, w],
            h["omega_hat"][:, b, w],
            tr.omega[:, w],
            tr.fz[:, w],
        )
        assert row["converged"] == ref["converged"]
        for k in SCALAR:
            np.testing.assert_allclose(row[k], ref[k], rtol=1e-9, err_msg=k)
