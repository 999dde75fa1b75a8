"""Metrics v2: evaluate against a loop reference and hand-computed cases, streaming against
evaluate for any chunk size, force events, and the anchors of docs/metrics.md."""

import math

import numpy as np
import pytest
from reference import metrics_lane
from scipy import optimize, signal

import smo
from models import list_scenarios
from models.errors import InputError
from models.scenarios import scenario as get_scenario
from models.synthetic import synthetic
from smo import laws
from smo.metrics import (
    METRIC_COLUMNS,
    NRMSE_LIMIT,
    MetricOptions,
    detect_events,
    evaluate,
    evaluate_events,
    event_samples,
    event_times,
)
from smo.streaming import SOSFilter, StreamingMetrics, chunk_size

TIMES = ("t_conv", "t_recover_max", "t_settle", "t_diverged")
EXACT = ("converged", "diverged", "settled", "n_events", "events_recovered")
FLOATS = tuple(c for c in METRIC_COLUMNS if c not in TIMES + EXACT)


def assert_same_metrics(got, want, rtol=1e-9):
    """Times to the same sample (bitwise), flags and counts equal, the rest to rtol."""
    assert list(got["setting"]) == list(want["setting"])
    assert list(got["wheel"]) == list(want["wheel"])
    for c in TIMES + EXACT:
        np.testing.assert_array_equal(got[c].to_numpy(), want[c].to_numpy(), err_msg=c)
    for c in FLOATS:
        np.testing.assert_allclose(
            got[c].to_numpy(float), want[c].to_numpy(float), rtol=rtol, atol=1e-9, err_msg=c
        )


# -- the error split's filter ----------------------------------------------------------
@pytest.mark.parametrize("order", [1, 2, 3])
def test_sosfilter_matches_sosfilt_across_chunks(order):
    rng = np.random.default_rng(order)
    x = rng.normal(size=(500, 4, 3)).cumsum(axis=0) + 100.0
    sos = signal.butter(order, 10.0, fs=1000.0, output="sos")
    want = signal.sosfilt(sos, x, axis=0)
    filt = SOSFilter(sos, (4, 3), chunk=37)
    got, c0 = [], 0
    for m in rng.integers(1, 38, size=100):
        m = int(min(m, 500 - c0))
        if m == 0:
            break
        filt.input_buffer(m)[:] = x[c0 : c0 + m]
        got.append(filt.run(m).copy())
        c0 += m
    np.testing.assert_allclose(np.concatenate(got), want[:c0], rtol=1e-12, atol=1e-9)


def test_sosfilter_is_the_kernels_law_bit_for_bit():
    """The streamed error split is smo.laws.lowpass, as the kernel runs it lane by lane
    (compiled, one sample at a time): the same bits across chunks of any length."""
    numba = pytest.importorskip("numba")
    from smo import kernel  # noqa: F401 - registers the compiled twins

    rng = np.random.default_rng(7)
    x = rng.normal(size=(400, 4, 5)) * 10.0 ** rng.integers(-3, 4, (1, 4, 5))
    x[:50, 0, 0] = 0.0
    sos = signal.butter(2, 10.0, fs=1000.0, output="sos")
    filt = SOSFilter(sos, (4, 5), chunk=37)
    got, c0 = [], 0
    while c0 < 400:
        m = int(min(rng.integers(1, 38), 400 - c0))
        filt.input_buffer(m)[:] = x[c0 : c0 + m]
        got.append(filt.run(m).copy())
        c0 += m
    b0, b1, b2, a0, a1, a2 = sos[0]
    w = (b2 / a0, -(a2 / a0), b1 / a0, -(a1 / a0), b0 / a0)

    @numba.njit
    def lane(x, w):
        y = np.zeros_like(x)
        x1 = x2 = y1 = y2 = 0.0
        for k in range(x.size):
            y[k] = laws.lowpass((x2, y2, x1, y1, x[k]), w)
            x2, x1, y2, y1 = x1, x[k], y1, y[k]
        return y

    want = np.stack([lane(x[:, i, j], w) for i in range(4) for j in range(5)], axis=1)
    got = np.concatenate(got).reshape(400, 20)
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


# -- evaluate against the loop reference -----------------------------------------------
def _steps(duration=4.0, times=(1.0, 2.5), levels=(100.0, 400.0, -200.0), fz=3500.0):
    """Synthetic force steps (same on all wheels) with their events in meta."""
    bounds = np.asarray(times)

    def force(t):
        return np.asarray(levels)[np.searchsorted(bounds, t, side="right")]

    tr = synthetic(force, duration=duration, dt=1e-3, fz=fz)
    return tr.replace(meta={**tr.meta, "events": list(times)})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_evaluate_equals_the_loop_reference_on_random_errors(seed):
    """Errors that wander in and out of the band, events anywhere (some merged, one
    dropped near the end), against plain loops over the definitions."""
    rng = np.random.default_rng(seed)
    tr = _steps(duration=3.5, times=(0.6, 1.5, 1.8, 2.6, 3.2), levels=(50, 300, -100, 200, 0, 90))
    n = tr.n
    # a slow random walk of some 10-50 N plus decaying bursts: in and out of the 20 N band
    walk = 0.3 * np.cumsum(rng.normal(0, 3.0, (n, 4)), axis=0)
    kicks = (rng.random((n, 4)) < 0.003) * rng.normal(0, 300.0, (n, 4))
    bursts = signal.lfilter([1.0], [1.0, -math.exp(-1e-3 / 0.08)], kicks, axis=0)
    fx_hat = tr.fx + walk + bursts + 60.0 * np.exp(-tr.t / 0.2)[:, None]
    omega_hat = tr.omega + rng.normal(0, 0.5, (n, 4))
    got = evaluate(tr, fx_hat, omega_hat)
    ev = evaluate_events(tr, fx_hat, omega_hat)
    scale = float(np.sqrt(np.mean(tr.fx**2)))
    for w in range(4):
        ref = metrics_lane(
            tr.t,
            fx_hat[:, w],
            tr.fx[:, w],
            tr.fz[:, w],
            scale=scale,
            events=tr.meta["events"],
            omega_hat=omega_hat[:, w],
            omega=tr.omega[:, w],
        )
        row = got.iloc[w]
        for k in ("t_conv", "t_recover_max", "t_settle", "converged", "settled"):
            assert row[k] == ref[k], k
        assert row["n_events"] == ref["n_events"] == 3  # 1.8 merged into 1.5; 3.2 dropped
        assert row["events_recovered"] == ref["events_recovered"]
        for k in (
            "rmse_force", "chattering", "quiet_s", "fast_rms", "nrmse_force", "nrmse_load",
            "rmse_omega",
        ):  # fmt: skip
            np.testing.assert_allclose(row[k], ref[k], rtol=1e-10, err_msg=k)
        sub = ev[ev.wheel == row["wheel"]]
        np.testing.assert_array_equal(sub["t_recover"], ref["t_recover"])
        np.testing.assert_array_equal(sub["recovered"], ref["recovered"])
    # not trivial: some lanes/events recover late, some not at all
    assert (ev["t_recover"] > 0).any()


def _butterworth_tail(A, band, fc=10.0):
    """Time u after the end of a long error pulse of height A until the continuous 2nd-order
    Butterworth low-pass output A (1 - s(u)) falls to the band for good:
    1 - s(u) = exp(-a u)(cos a u + sin a u), a = 2 pi fc / sqrt 2 (zeta = 1/sqrt 2)."""
    a = 2 * math.pi * fc / math.sqrt(2)
    return optimize.brentq(
        lambda u: A * math.exp(-a * u) * (math.cos(a * u) + math.sin(a * u)) - band, 0.0, 0.05
    )


def test_per_event_recovery_on_known_steps():
    """Steps at 1.0, 2.5, 2.8 (merged: 0.3 s < hold), 4.0 and 5.8 s (dropped: too close to
    the 6 s end). The estimate is the truth plus designed error pulses:

    * event 1.0 s: lags the 300 N step by 0.2 s (error -300 N on [1.0, 1.2)): recovered at
      0.2 s + the Butterworth tail from 300 N to the 20 N band (hand-computed below);
    * event 2.5 s: +300 N error until 3.9 s: not recovered before the next event (4.0 s),
      so it counts its whole interval, 1.5 s, and is flagged;
    * event 4.0 s: the pulse's tail is already < 4.3 % x 300 N = 13 N < band: 0 s.
    """
    tr = _steps(duration=6.0, times=(1.0, 2.5, 2.8, 4.0, 5.8), levels=(100, 400, -200, 300, 0, 50))
    t = tr.t
    err = np.where((t >= 1.0) & (t < 1.2), -300.0, 0.0) + np.where(
        (t >= 2.5) & (t < 3.9), 300.0, 0.0
    )
    fx_hat = tr.fx + err[:, None]
    m = evaluate(tr, fx_hat)
    ev = evaluate_events(tr, fx_hat)
    assert (m["n_events"] == 3).all() and (m["events_recovered"] == 2).all()
    fl = ev[ev.wheel == "FL"]
    np.testing.assert_allclose(fl["t_event"], [1.0, 2.5, 4.0], atol=1e-12)
    want1 = 0.2 + _butterworth_tail(300.0, 20.0)  # 0.2 + 0.0452 s
    np.testing.assert_allclose(fl["t_recover"].iloc[0], want1, atol=2e-3)
    assert fl["t_recover"].iloc[1] == pytest.approx(1.5, abs=1e-12)
    assert fl["t_recover"].iloc[2] == 0.0
    assert fl["recovered"].tolist() == [True, False, True]
    assert (m["t_conv"] == 0.0).all() and not m["settled"].any()
    np.testing.assert_allclose(m["t_recover_max"], 1.5, atol=1e-12)
    np.testing.assert_allclose(m["t_settle"], 1.5, atol=1e-12)


# -- streaming equals evaluate ---------------------------------------------------------
@pytest.fixture(scope="module")
def observed():
    """SOSMO and FOSMO lanes that converge at different times, some never, one diverging,
    on force steps with events (one merged, one too close to the end)."""
    tr = _steps(duration=3.5, times=(0.8, 1.6, 1.9, 2.5, 3.2), levels=(100, 450, -150, 250, 0, 80))
    U = -tr.radius / tr.inertia
    sos = smo.SOSMOGains(
        alpha=[[20.0], [40.0], [10.0], [60.0]],
        beta=[[400.0], [900.0], [300.0], [2500.0]],
        tau=[[0.05], [0.01], [0.2], [0.005]],
    )
    fos = smo.FOSMOGains.concat(
        [
            smo.FOSMOGains.from_damping(3.0, 150.0, [[1.0], [2.0]], U),
            smo.FOSMOGains(lambda1=3.0, lambda2=150.0, lambda3=4000.0),  # wrong sign
        ]
    )
    runs = {}
    for name, g in (("sosmo", sos), ("fosmo", fos)):
        rec = list(range(g.n_settings))
        for c in (1, 7, 32, 501):
            kw = {"record": rec, "init": "finite-difference", "chunk": c, "backend": "numpy"}
            runs[name, c] = smo.observe(tr, g, **kw)
        runs[name, "numba"] = smo.observe(
            tr, g, record=rec, init="finite-difference", backend="numba"
        )
    return tr, runs


@pytest.mark.parametrize("chunk", [1, 7, 32, 501, "numba"])
@pytest.mark.parametrize("observer", ["sosmo", "fosmo"])
def test_streaming_equals_evaluate(observed, observer, chunk):
    tr, runs = observed
    res = runs[observer, chunk]
    h = res.history
    want = evaluate(tr, h["fx_hat"], h["omega_hat"])
    assert_same_metrics(res.metrics, want)
    ev = evaluate_events(tr, h["fx_hat"], h["omega_hat"])
    np.testing.assert_array_equal(res.events["t_recover"], ev["t_recover"])
    np.testing.assert_array_equal(res.events["recovered"], ev["recovered"])
    np.testing.assert_array_equal(res.events["wheel"], ev["wheel"])
    # the (B, 4) arrays a tuner reads hold the frame's numbers, setting by setting
    for k, v in res.lanes.items():
        assert v.shape == (res.n_settings, 4)
        np.testing.assert_array_equal(v.reshape(-1), res.metrics[k].to_numpy(dtype=v.dtype))
        if k in want:
            np.testing.assert_allclose(v.reshape(-1), want[k].to_numpy(float), rtol=1e-9)


@pytest.mark.parametrize(
    "backend, chunk", [("numpy", 1), ("numpy", 32), ("numpy", 501), ("numba", None)]
)
def test_streamed_v3_chattering_equals_evaluate_on_a_quiet_stretch(backend, chunk):
    """Force steps, then 2.5 s without events: v3's chattering is defined there for the
    lanes that converged (streamed sums on the truth's quiet samples, both backends)."""
    tr = _steps(duration=6.0, times=(0.8, 1.6, 2.5, 5.7), levels=(100, 450, -150, 250, 80))
    g = smo.SOSMOGains(alpha=[[20.0], [60.0]], beta=[[900.0], [2500.0]], tau=[[0.05], [0.005]])
    res = smo.observe(tr, g, record=[0, 1], init="finite-difference", chunk=chunk, backend=backend)
    want = evaluate(tr, res.history["fx_hat"], res.history["omega_hat"])
    assert_same_metrics(res.metrics, want)
    m = res.metrics
    assert m["chattering"].notna().all() and (m["quiet_s"] >= 2.0).all()
    low = m[m["setting"] == 0]  # a low-gain lane: v2's figure holds the steps' content
    assert (low["fast_rms"] > low["chattering"]).all()


def test_streamed_lanes_cover_the_cases(observed):
    """The comparison above is not trivial: converged late, never, diverged; events
    recovered late and not at all."""
    _, runs = observed
    m = runs["sosmo", 32].metrics
    assert m["converged"].any() and not m["converged"].all()
    assert (m.loc[m["converged"], "t_conv"] > 0.05).any()
    assert (m["t_recover_max"] > 0).any()
    assert (m["events_recovered"] < m["n_events"]).any()
    assert (m["n_events"] == 3).all()
    assert m["chattering"].isna().all()  # no quiet second here: v3 chattering undefined
    f = runs["fosmo", 32].metrics
    assert f["diverged"].tolist() == [False] * 8 + [True] * 4


@pytest.mark.parametrize("chunk", [1, 13, 64, 501])
def test_streaming_on_constructed_errors(chunk):
    """Hand-made error patterns through StreamingMetrics directly, against evaluate: an
    excursion restarting the streak, never in band, always in band, in band only for the
    last 0.4 s (hold window past the end), a NaN (divergence)."""
    tr = _steps(duration=2.0, times=(0.7, 1.2), levels=(1000.0, 1200.0, 900.0))
    t, n = tr.t, tr.n
    err = np.empty((n, 5))
    err[:, 0] = np.where(t < 0.3, 100.0, 10.0)
    err[700:705, 0] = 400.0  # an excursion at the event: its streak restarts after
    err[:, 1] = 100.0
    err[:, 2] = 10.0
    err[:, 3] = np.where(t < 1.6, 100.0, 10.0)
    err[:, 4] = 10.0
    err[900, 4] = np.nan
    fx_hat = tr.fx[:, None, :] + err[:, :, None]  # (N, 5, 4)
    opts = MetricOptions()
    acc = StreamingMetrics(t, tr.fx, tr.omega, tr.fz, 5, opts, chunk, event_times(tr, opts))
    F = fx_hat.transpose(0, 2, 1)  # (N, 4, B)
    W = np.broadcast_to(tr.omega[:, :, None], F.shape)
    for c0 in range(0, n, chunk):
        m = min(chunk, n - c0)
        acc.update(c0, F[c0 : c0 + m], W[c0 : c0 + m])
    out = acc.finalize()
    want = evaluate(tr, fx_hat, np.broadcast_to(tr.omega[:, None, :], fx_hat.shape))
    for k, v in out.items():
        w = want[k].to_numpy().reshape(5, 4).T
        if k in TIMES + EXACT:
            np.testing.assert_array_equal(v, w, err_msg=k)
        else:
            np.testing.assert_allclose(v, w, rtol=1e-9, atol=1e-9, err_msg=k)
    fl = want[want.wheel == "FL"]
    assert fl["converged"].tolist() == [True, False, True, False, False]
    assert fl["diverged"].tolist() == [False] * 4 + [True]
    assert fl["t_diverged"].iloc[4] == pytest.approx(0.9)


@pytest.mark.parametrize("seed", range(6))
def test_streaming_random_errors_events_holds_and_chunks(seed):
    """Random errors, events (some on chunk edges, some merged), short holds (so segments
    of exactly H + 1 rows are common) and chunk lengths varying from call to call."""
    rng = np.random.default_rng(seed)
    hold = float(rng.choice([0.01, 0.05, 0.2]))
    opts = MetricOptions(hold=hold, window_start=float(rng.uniform(0, 0.5)))
    H = int(round(hold / 1e-3))
    times = np.sort(rng.uniform(0.05, 1.9, 6))
    times[0] = round(times[0], 2)  # on a sample
    tr = _steps(duration=2.0, times=tuple(times), levels=tuple(rng.uniform(-500, 500, 7)))
    n, B = tr.n, 3
    walk = 0.5 * np.cumsum(rng.normal(0, 3.0, (n, 4, B)), axis=0)
    kicks = (rng.random((n, 4, B)) < 0.01) * rng.normal(0, 200.0, (n, 4, B))
    F = tr.fx[:, :, None] + walk + signal.lfilter([1.0], [1.0, -0.97], kicks, axis=0)
    W = tr.omega[:, :, None] + rng.normal(0, 0.1, (n, 4, B))
    acc = StreamingMetrics(tr.t, tr.fx, tr.omega, tr.fz, B, opts, H + 1, event_times(tr, opts))
    c0 = 0
    while c0 < n:
        m = int(min(rng.integers(1, H + 2), n - c0))
        acc.update(c0, F[c0 : c0 + m], W[c0 : c0 + m])
        c0 += m
    out = acc.finalize()
    want = evaluate(tr, F.transpose(0, 2, 1), W.transpose(0, 2, 1), options=opts)
    for k, v in out.items():
        w = want[k].to_numpy().reshape(B, 4).T
        if k in TIMES + EXACT:
            np.testing.assert_array_equal(v, w, err_msg=k)
        else:
            np.testing.assert_allclose(v, w, rtol=1e-9, atol=1e-9, err_msg=k)
    t_rec, recd = acc.recovery()
    ev = evaluate_events(tr, F.transpose(0, 2, 1), W.transpose(0, 2, 1), options=opts)
    np.testing.assert_array_equal(t_rec.transpose(2, 1, 0).reshape(-1), ev["t_recover"])
    np.testing.assert_array_equal(recd.transpose(2, 1, 0).reshape(-1), ev["recovered"])


def test_chunk_size_rules():
    assert chunk_size(None, 4 * 1024, 500) == 32
    assert chunk_size(None, 4, 500) == 501  # capped by hold + 1
    assert chunk_size(1000, 4, 20) == 21
    with pytest.raises(InputError, match="chunk"):
        chunk_size(0, 4, 500)


# -- anchors on the shipped scenarios ---------------------------------------------------
def test_truth_scores_zero(simulated):
    for name in ("chicane-60", "brake", "drive-cycle"):
        tr = simulated(name)
        m = evaluate(tr, tr.fx, tr.omega)
        assert (m["chattering"] == 0).all() and (m["rmse_force"] == 0).all()
        assert (m["t_conv"] == 0).all() and (m["t_settle"] == 0).all()
        assert (m["rmse_omega"] == 0).all() and m["settled"].all()
        assert (m["n_events"] == len(tr.meta["events"])).all()


@pytest.mark.parametrize("name", list_scenarios())
def test_zero_estimator_fails_the_nrmse_limit(simulated, name):
    """On every shipped scenario, every wheel whose RMS force exceeds twice the limit's
    share of the force scale fails the default limit with the zero estimator, and so does
    the worst wheel (twice: the RMSE counts from t_conv, the RMS over the whole run)."""
    tr = simulated(name)
    m = evaluate(tr, np.zeros_like(tr.fx), tr.omega)
    big = np.sqrt(np.mean(tr.fx**2, axis=0)) > 2 * NRMSE_LIMIT / 100 * m["force_scale"].max()
    assert big.any()
    assert (m["nrmse_force"][big] > NRMSE_LIMIT).all(), m[["wheel", "nrmse_force"]]
    assert m["nrmse_force"].max() > 5 * NRMSE_LIMIT
    # it may "converge" where the force starts near 0 (brake's rear wheels before the
    # brake), but it never settles: it cannot recover from a force event
    assert not m.loc[big, "settled"].any()


def test_delayed_truth_recovers_late_and_does_not_chatter(simulated):
    """The truth 100 ms late on brake: every wheel needs time after the brake events, and
    its fast error part (edges of the lag error) stays well below its RMSE (measured
    0.36-0.39 of it)."""
    tr = simulated("brake")
    k = 100
    late = np.concatenate([np.repeat(tr.fx[:1], k, axis=0), tr.fx[:-k]])
    m = evaluate(tr, late)
    assert (m["t_recover_max"] > 0.1).all()
    assert (m["t_conv"] == 0).all() and m["converged"].all()
    assert (m["chattering"] < 0.5 * m["rmse_force"]).all()


@pytest.mark.parametrize("name", ["chicane-60", "brake"])
def test_sine_ripple_is_chattering(simulated, name):
    """Truth + 30 N at 100 Hz: chattering = 30/sqrt(2) |1 - H(100 Hz)| = 21.4 N (H the
    10 Hz low-pass, |H| ~ 1 %), i.e. 21.2 N +- 5 %; t_conv 0 (the ripple is filtered out
    of the band test)."""
    tr = simulated(name)
    est = tr.fx + 30.0 * np.sin(2 * np.pi * 100.0 * tr.t)[:, None]
    m = evaluate(tr, est)
    sos = signal.butter(2, 10.0, fs=1000.0, output="sos")
    _, h = signal.sosfreqz(sos, worN=[100.0], fs=1000.0)
    want = 30.0 / math.sqrt(2) * abs(1 - h[0])
    np.testing.assert_allclose(m["chattering"], want, rtol=2e-3)
    np.testing.assert_allclose(m["chattering"], 21.2, rtol=0.05)
    assert (m["t_conv"] == 0).all()


# -- force events -----------------------------------------------------------------------
def test_event_samples_drop_and_merge():
    t = np.arange(3001) * 1e-3  # H = 500
    got = event_samples(t, [2.9, 0.0, 1.0, 1.2, 1.5005, 2.0, 2.5], 500)
    # 0.0: the start-up; 1.2 merged into 1.0; 1.5005 -> sample 1501 (> 500 after 1.0);
    # 2.0 merged (499 after); 2.5: 2500 + 500 = N - 1 kept; 2.9 too close to the end
    np.testing.assert_array_equal(got, [1000, 1501, 2500])
    assert event_samples(t, [1.0 - 1e-13], 500).tolist() == [1000]  # rounding of t


def test_event_times_sources():
    tr = _steps(times=(1.0, 2.5))
    assert event_times(tr).tolist() == [1.0, 2.5]
    assert event_times(tr, MetricOptions(events="none")).size == 0
    det = event_times(tr, MetricOptions(events="detect"))
    assert det.size == 2 and np.all(np.abs(det - [1.0, 2.5]) < 0.1)
    plain = tr.replace(meta={"source": "user"})
    np.testing.assert_array_equal(event_times(plain), det)  # auto: detected without the key
    with pytest.raises(InputError, match='meta\\["events"\\]'):
        event_times(plain, MetricOptions(events="meta"))
    with pytest.raises(InputError, match="list of finite times"):
        event_times(tr.replace(meta={"events": "soon"}))


def test_detect_events_finds_steps_before_they_happen_and_nothing_on_constant():
    const = synthetic("constant", duration=3.0, fx=500.0)
    assert detect_events(const.t, const.fx).size == 0
    assert detect_events(const.t, np.zeros_like(const.fx)).size == 0
    sine = synthetic("sine", duration=3.0, fx=100.0, fx_offset=300.0, freq=0.2)
    assert detect_events(sine.t, sine.fx).size == 0  # slow: 0.3 S/s
    steps = (0.5, 1.3, 1.6, 2.4)  # 1.6 within the 0.5 s gap of 1.3
    tr = _steps(duration=3.0, times=steps, levels=(0, 800, 200, 900, 100))
    got = detect_events(tr.t, tr.fx)
    want = np.array([0.5, 1.3, 2.4])
    assert got.size == 3
    assert np.all(got <= want + 1e-12) and np.all(got > want - 0.1)


@pytest.mark.parametrize("name", ["brake", "accelerate", "drive-cycle", "brake-in-turn"])
def test_detect_events_finds_the_scenario_events(simulated, name):
    """Every throttle/brake event of the scenario is found within -0.1 .. +0.25 s (late
    only where the car lags its target: accelerate reaches 100 km/h ~0.2 s after the
    target does), and nothing else is."""
    tr = simulated(name)
    want = np.array(tr.meta["events"])
    got = detect_events(tr.t, tr.fx)
    assert got.size == want.size, (got, want)
    np.testing.assert_array_less(got, want + 0.25)
    np.testing.assert_array_less(want - 0.1, got)


def test_detect_events_none_on_chicanes(simulated):
    for name in ("chicane-60", "chicane-80", "chicane-100"):
        tr = simulated(name)
        assert tr.meta["events"] == []
        assert detect_events(tr.t, tr.fx).size == 0


# -- options ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw, match",
    [
        ({"band_abs": -1.0}, "MetricOptions.band_abs"),
        ({"hold": float("nan")}, "MetricOptions.hold"),
        ({"fc": 0.0}, "MetricOptions.fc"),
        ({"window_start": -0.1}, "MetricOptions.window_start"),
        ({"events": "maybe"}, "MetricOptions.events"),
        ({"force_bound_factor": 0}, "MetricOptions.force_bound_factor"),
        ({"event_rate": "2"}, "MetricOptions.event_rate"),
        ({"bogus": 1}, "unknown metric option"),
    ],
)
def test_bad_metric_options(kw, match):
    with pytest.raises(InputError, match=match):
        MetricOptions.coerce(kw)


def test_window_and_cutoff_checked_against_run():
    tr = synthetic("constant", duration=0.3, dt=1e-3)
    g = smo.SOSMOGains(alpha=10.0, beta=200.0, tau=0.02)
    with pytest.raises(InputError, match="window_start"):
        smo.observe(tr, g)  # default window starts at 0.5 s
    with pytest.raises(InputError, match="Nyquist"):
        smo.observe(tr, g, metrics={"window_start": 0.1, "fc": 600.0})
    with pytest.raises(InputError, match="window_start"):
        evaluate(tr, tr.fx)
    with pytest.raises(InputError, match=r"fx_hat must have shape \(301, 4\)"):
        evaluate(tr, tr.fx[:10], options={"window_start": 0.1})


def test_evaluate_shapes_and_columns():
    tr = _steps()
    one = evaluate(tr, tr.fx + 5.0)
    many = evaluate(tr, np.stack([tr.fx + 5.0, tr.fx - 50.0], axis=1))
    assert list(one.columns) == ["setting", "wheel", *METRIC_COLUMNS]
    assert len(one) == 4 and len(many) == 8
    assert many["setting"].tolist() == [0] * 4 + [1] * 4
    assert np.isnan(one["rmse_omega"]).all()  # no omega_hat
    assert many.loc[4:, "converged"].tolist() == [False] * 4  # 50 N > band 20 N
    np.testing.assert_allclose(one["rmse_force"], 5.0, rtol=1e-12)
    # a constant offset is slow: only the error filter's start from zero shows in the fast
    # part (5 N decaying in ~30 ms, RMS over 4 s ~0.3 N)
    assert 0 < one["chattering"].max() < 0.5


# -- v3: chattering where the force is quiet (docs/metrics.md) --------------------
def _delayed(tr, seconds):
    k = int(round(seconds / tr.dt))
    return np.concatenate([np.repeat(tr.fx[:1], k, axis=0), tr.fx[:-k]])


@pytest.mark.parametrize("name", ["brake", "drive-cycle"])
def test_a_lagging_truth_barely_chatters_in_v3(simulated, name):
    """The truth delayed 100 ms: pure lag, no ripple. v2's figure called its step
    content chattering; v3 sees it only in rmse (chattering < 0.1 x rmse)."""
    tr = simulated(name)
    m = evaluate(tr, _delayed(tr, 0.1), tr.omega)
    ok = m["converged"] & m["chattering"].notna()
    assert ok.all(), m[["wheel", "converged", "quiet_s"]]
    assert (m["chattering"] < 0.1 * m["rmse_force"]).all(), m[["chattering", "rmse_force"]]
    assert (m["fast_rms"] > 3 * m["chattering"]).any()  # where v2 saw "chattering"


@pytest.mark.parametrize("name", list_scenarios())
def test_a_100_hz_ripple_of_30_n_scores_its_rms_on_every_shipped_scenario(simulated, name):
    """30 N at 100 Hz on the truth: RMS 30 / sqrt(2) = 21.2 N (the 10 Hz split passes
    it whole), within 5 %, on every wheel with a defined chattering. Under slip control
    (ABS, TCS) no wheel's force is quiet for a second (DESIGN "Slip-control
    manoeuvres"; the free-rolling wheels feel the cycles through the chassis): the
    chattering is undefined on every wheel."""
    tr = simulated(name)
    ripple = 30.0 * np.sin(2 * np.pi * 100.0 * tr.t)[:, None]
    m = evaluate(tr, tr.fx + ripple, tr.omega)
    d = m[m["chattering"].notna()]
    if get_scenario(name).slip_control != "off":
        assert (m["quiet_s"] < 1.0).all(), m[["wheel", "quiet_s"]]
        assert m["chattering"].isna().all()
        return
    assert len(d) >= 2, m[["wheel", "quiet_s"]]
    np.testing.assert_allclose(d["chattering"], 30.0 / np.sqrt(2), rtol=0.05)


def test_a_run_without_a_quiet_second_has_an_undefined_chattering():
    tr = _steps(duration=2.4, times=(0.6, 1.2, 1.8), levels=(100, 300, -100, 200))
    m = evaluate(tr, tr.fx, tr.omega)
    assert m["converged"].all() and (m["quiet_s"] < 1.0).all()
    assert m["chattering"].isna().all() and (m["fast_rms"] == 0).all()


def test_the_fast_part_is_one_minus_the_butterworth():
    """e_tilde = e - LP(e) = (1 - H) e: its gain from the filter itself at 1 kHz equals the
    analytic complement of the 2nd-order Butterworth, x sqrt(x^2 + 2) / sqrt(1 + x^4)
    with x = f / fc (to the bilinear warping, 1e-3), and the figures docs/metrics.md
    states (2, 5, 10 Hz and the peak)."""
    from pathlib import Path

    from smo.metrics import lowpass_sos

    sos = lowpass_sos(10.0, 1e-3)
    f = np.array([2.0, 5.0, 10.0, 50.0])
    _, h = signal.sosfreqz(sos, worN=f, fs=1000.0)
    x = f / 10.0
    analytic = x * np.sqrt(x * x + 2.0) / np.sqrt(1.0 + x**4)
    np.testing.assert_allclose(np.abs(1.0 - h), analytic, rtol=1e-3)
    fine = np.linspace(1.0, 40.0, 39001)
    _, hf = signal.sosfreqz(sos, worN=fine, fs=1000.0)
    peak = np.abs(1.0 - hf)
    doc = (Path(__file__).resolve().parents[1] / "docs" / "metrics.md").read_text()
    row = [f"{v:.3f}" for v in np.abs(1.0 - h)[:3]] + [f"{peak.max():.3f}"]
    assert f"| `|1 − H|` | {' | '.join(row)} |" in doc
    assert f"peak ({fine[peak.argmax()]:.1f} Hz)" in doc
