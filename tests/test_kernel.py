"""The compiled backend (smo.kernel, numba) against the NumPy reference path of observe().

How the two are compared: the kernel performs the observer's IEEE operations in the
NumPy path's order (no fastmath, no FMA contraction; ``math.copysign`` = the NumPy path's
sign-bit OR), so the recorded histories are compared **bit for bit on every lane**,
converged, unconverged or chaotic alike, and so are the metrics that are sample indices
or flags (``t_conv``, ``converged``, ``diverged``, ``t_diverged``): the band and
divergence tests see identical numbers. Only the sums of squares are accumulated in
another order (per sample here, per chunk there), so the RMS metrics are compared at
``rtol = 1e-9``. If a platform's compiler ever fused ``a * b + c``, the histories of
chaotic lanes would part by rounding; this test would then fail loudly on the history
check rather than pass on a weaker one.
"""

import importlib

import numpy as np
import pandas as pd
import pytest

import smo
from models.encoder import Encoder
from models.errors import InputError
from models.synthetic import synthetic
from smo import registry
from smo.metrics import evaluate, evaluate_events

pytest.importorskip("numba")

RMS = ("chattering", "fast_rms", "rmse_force", "nrmse_force", "nrmse_load", "rmse_omega")


def _three_steps(t):
    """A force with three deliberate changes (events at 0.6, 1.2 and 1.9 s)."""
    f = np.where(t < 0.6, 120.0, np.where(t < 1.2, 380.0, np.where(t < 1.9, -150.0, 60.0)))
    return f[:, None] * np.array([1.0, 0.95, 0.3, 0.05])


@pytest.fixture(scope="module")
def traj():
    tr = synthetic(_three_steps, duration=2.6, dt=1e-3)
    return tr.replace(meta={**tr.meta, "events": [0.6, 1.2, 1.9]})


def both(traj, gains, **kw):
    """observe() with each backend; asserts which one ran."""
    a = smo.observe(traj, gains, backend="numba", **kw)
    b = smo.observe(traj, gains, backend="numpy", **kw)
    assert a.options["backend"] == "numba" and b.options["backend"] == "numpy"
    return a, b


def assert_same(a, b):
    """Every metric column, every event's recovery and every history: see the module
    docstring for the rule."""
    ma, mb = a.metrics, b.metrics
    assert list(ma.columns) == list(mb.columns)
    for c in ma.columns:
        if c in RMS:
            np.testing.assert_allclose(ma[c], mb[c], rtol=1e-9, atol=0, err_msg=c)
        else:
            pd.testing.assert_series_equal(ma[c], mb[c], check_exact=True, obj=c)
    pd.testing.assert_frame_equal(a.events, b.events, check_exact=True)
    assert a.history.keys() == b.history.keys()
    for k in a.history:
        np.testing.assert_array_equal(a.history[k], b.history[k], err_msg=k)


def random_fosmo(rng, B, traj, diverge=()):
    U = -traj.radius / traj.inertia
    g = smo.FOSMOGains.from_damping(
        rng.uniform(1.5, 8, (B, 4)), rng.uniform(60, 400, (B, 1)), rng.uniform(0.3, 3, (B, 1)), U
    )
    l2 = g.lambda2.copy()
    l3 = np.broadcast_to(g.lambda3, (B, 4)).copy()
    for i, b in enumerate(diverge):
        if i % 2:
            l3[b] = -l3[b]  # wrong sign of lambda3: the force loop runs away
        else:
            l2[b] = 1e9  # the spin-rate state blows up at once
    return smo.FOSMOGains(lambda1=g.lambda1, lambda2=l2, lambda3=l3)


def random_sosmo(rng, B, diverge=(), scheme="euler"):
    """Per-wheel alpha and tau; under ``"implicit"`` tau spans 10 us .. 0.2 s (below dt
    too) and the divergers also get tau = 1e-9 (no filter)."""
    alpha = rng.uniform(3, 60, (B, 4))
    beta = rng.uniform(80, 900, (B, 1))
    if scheme == "euler":
        tau = rng.uniform(0.002, 0.2, (B, 4))
    else:
        tau = 10.0 ** rng.uniform(-5, -0.7, (B, 4))
    for b in diverge:
        alpha[b], beta[b] = 1e12, 1e12
        if scheme != "euler":
            tau[b] = 1e-9
    return smo.SOSMOGains(alpha=alpha, beta=beta, tau=tau)


def random_kalman(rng, B, diverge=()):
    """Per-wheel force noise q, a per-setting r and q_omega; the divergers are
    near-deadbeat (q = 1e6, r = 1e-12): from the paper's start (omega_hat = 0) they turn
    the speed error into a force transient far beyond the divergence bound."""
    q = 10.0 ** rng.uniform(3, 8, (B, 4))
    r = 10.0 ** rng.uniform(-11, -6, (B, 1))
    q_omega = 10.0 ** rng.uniform(-2, 2, (B, 1))
    for b in diverge:
        q[b], r[b], q_omega[b] = 1e6, 1e-12, 0.0
    return smo.KalmanGains(q=q, r=r, q_omega=q_omega)


def random_gains(kind, scheme, rng, B, traj, diverge=()):
    """Random per-wheel gains of one observer (the ``random_*`` above)."""
    if kind == "fosmo":
        return random_fosmo(rng, B, traj, diverge)
    if kind == "sosmo":
        return random_sosmo(rng, B, diverge, scheme)
    return random_kalman(rng, B, diverge)


#: every compiled (observer, scheme)
CASES = [("fosmo", "euler"), ("sosmo", "euler"), ("fosmo", "implicit"), ("sosmo", "implicit")]
CASES.append(("kalman", "euler"))


@pytest.mark.parametrize("init", sorted(smo.INITS))
def test_fosmo_random_gains_every_init(traj, init):
    """Random per-wheel gains, two diverging settings among them, each init."""
    rng = np.random.default_rng(11)
    g = random_fosmo(rng, 37, traj, diverge=(3, 30))
    a, b = both(traj, g, init=init, record=[0, 3, 17, 30, 36])
    assert_same(a, b)
    m = a.metrics
    assert m.loc[m.setting.isin([3, 30]), "diverged"].all()
    assert 0 < m["converged"].sum() < len(m)  # not trivial: some lanes converge, some not
    assert 0 < m["events_recovered"].sum() < 3 * m["converged"].sum()  # some events not
    assert np.isnan(a.history["fx_hat"][-1, 1]).all()  # setting 3 recorded: NaN after


@pytest.mark.parametrize("init", sorted(smo.INITS))
def test_sosmo_random_gains_every_init(traj, init):
    rng = np.random.default_rng(5)
    g = random_sosmo(rng, 29, diverge=(7,))
    a, b = both(traj, g, init=init, record=[7, 0, 28])
    assert_same(a, b)
    m = a.metrics
    assert m.loc[m.setting == 7, "diverged"].all() and not m.loc[m.setting != 7, "diverged"].any()
    assert m["converged"].any()


@pytest.mark.parametrize("init", sorted(smo.INITS))
@pytest.mark.parametrize("kind, scheme", [c for c in CASES if c[1] == "implicit"] + [CASES[-1]])
def test_implicit_and_kalman_random_gains_every_init(traj, kind, scheme, init):
    """The implicit FOSMO/SOSMO and the Kalman filter: random per-wheel gains with
    diverging settings, each init. The implicit FOSMO's divergers (lambda2 = 1e9, a
    wrong-signed lambda3) diverge from every start; the implicit SOSMO's (alpha = beta =
    1e12, no filter) and the Kalman filter's (near-deadbeat) only from the paper's
    (omega_hat(0) = 0), since both are deadbeat, not unstable, from a good start."""
    rng = np.random.default_rng({"fosmo": 13, "sosmo": 6, "kalman": 21}[kind])
    diverge = (3, 30) if kind == "fosmo" else (7,)
    g = random_gains(kind, scheme, rng, 37, traj, diverge)
    rec = [0, 3, 7, 17, 30, 36]
    a, b = both(traj, g, init=init, scheme=scheme, record=rec)
    assert_same(a, b)
    m = a.metrics
    diverged = m.groupby("setting")["diverged"].all()
    if kind == "fosmo" or init == "paper":
        assert diverged[list(diverge)].all()
        assert np.isnan(a.history["fx_hat"][-1, rec.index(diverge[0])]).all()
    assert m["converged"].any()
    if init != "paper":
        assert 0 < m["events_recovered"].sum() < 3 * m["converged"].sum()


@pytest.mark.parametrize("kind, scheme", CASES)
def test_mismatch_and_quantised_encoder(traj, kind, scheme):
    """Observer r, J off by a few percent per wheel; a 2048-count encoder with noise."""
    rng = np.random.default_rng(2)
    enc = Encoder(counts_per_rev=2048, noise_std=1e-4, seed=3)
    mm = {"radius": [1.03, 0.98, 1.0, 1.01], "inertia": [0.9, 1.1, 1.0, 0.95]}
    g = random_gains(kind, scheme, rng, 9, traj)
    a, b = both(
        traj, g, mismatch=mm, encoder=enc, record=[1, 8], init="finite-difference", scheme=scheme
    )
    assert_same(a, b)
    assert a.metrics["converged"].any()


@pytest.mark.parametrize("kind, scheme", CASES)
def test_single_setting_and_blocks(traj, kind, scheme):
    """B = 1, and B just above one block (a partial last block of lanes)."""
    from smo import kernel

    rng = np.random.default_rng(8)
    for B in (1, kernel.BLOCK + 3):
        g = random_gains(kind, scheme, rng, B, traj)
        rec = [0] if B == 1 else [0, kernel.BLOCK - 1, kernel.BLOCK, B - 1]
        a, b = both(traj, g, record=rec, scheme=scheme)
        assert_same(a, b)


def test_diverged_lane_isolated_in_kernel(traj):
    """A diverging lane in the middle of a block: flagged at the same sample as NumPy,
    NaN history from there, neighbours as if run alone."""
    g = smo.FOSMOGains(lambda1=3.0, lambda2=np.array([[150.0], [1e9], [200.0]]), lambda3=-4000.0)
    a, b = both(traj, g, record=[0, 1], init="finite-difference")
    assert_same(a, b)
    alone = smo.observe(traj, g.take([0, 2]), backend="numba", init="finite-difference")
    cols = ["t_conv", "converged", "chattering", "rmse_force", "rmse_omega"]
    sane = a.metrics[a.metrics.setting != 1].reset_index(drop=True)
    pd.testing.assert_frame_equal(sane[cols], alone.metrics[cols])


def test_threads_do_not_change_results(traj):
    rng = np.random.default_rng(4)
    g = random_sosmo(rng, 300)
    one = smo.observe(traj, g, backend="numba", threads=1, record=[5])
    two = smo.observe(traj, g, backend="numba", threads=2 if _cores() >= 2 else 1, record=[5])
    pd.testing.assert_frame_equal(one.metrics, two.metrics, check_exact=True)
    np.testing.assert_array_equal(one.history["fx_hat"], two.history["fx_hat"])


def _cores():
    from smo import kernel

    return kernel.max_threads()


def test_kernel_equals_evaluate(traj):
    """The streamed metrics of the kernel against smo.metrics.evaluate, the whole-array
    reference, on the recorded histories (and with other options: band, hold, fc,
    window, events detected on the truth)."""
    rng = np.random.default_rng(9)
    g = random_sosmo(rng, 6, diverge=(4,))
    opts = {"band_abs": 30.0, "hold": 0.3, "fc": 15.0, "window_start": 0.2, "events": "detect"}
    for metrics in (None, opts):
        res = smo.observe(traj, g, backend="numba", record=range(6), metrics=metrics)
        h = res.history
        ref = evaluate(traj, h["fx_hat"], h["omega_hat"], options=metrics)
        ref_ev = evaluate_events(traj, h["fx_hat"], h["omega_hat"], options=metrics)
        for c in ref.columns:
            if c in RMS:
                np.testing.assert_allclose(res.metrics[c], ref[c], rtol=1e-9, err_msg=c)
            else:
                np.testing.assert_array_equal(res.metrics[c], ref[c], err_msg=c)
        pd.testing.assert_frame_equal(res.events, ref_ev, check_dtype=False)
    assert res.metrics["n_events"].iloc[0] >= 2


OBSERVE = importlib.import_module("smo.observe")  # the module (smo.observe is the function)
BACKEND = importlib.import_module("smo.backend")


def test_auto_picks_a_ready_kernel(traj, monkeypatch):
    monkeypatch.delenv("SMO_TUNE_BACKEND", raising=False)
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    smo.observe(traj, g, backend="numba")  # compiled in this process from here on
    res = smo.observe(traj, g)
    assert res.options["backend"] == "numba"
    res = smo.observe(traj, g, backend="numpy")
    assert res.options["backend"] == "numpy" and res.options["threads"] is None


def test_auto_is_numba_whatever_ran_before(traj, monkeypatch):
    """backend="auto" is the kernel whenever numba imports: after NumPy runs of the same
    core, for every core, without asking whether its driver is compiled or cached."""
    from smo import kernel

    monkeypatch.delenv("SMO_TUNE_BACKEND", raising=False)
    monkeypatch.setattr(kernel, "ready", lambda p: pytest.fail("auto asked kernel.ready"))
    rng = np.random.default_rng(1)
    for kind, scheme in CASES:
        g = random_gains(kind, scheme, rng, 3, traj)
        assert smo.observe(traj, g, scheme=scheme, backend="numpy").options["backend"] == "numpy"
        assert smo.observe(traj, g, scheme=scheme).options["backend"] == "numba"
    for gone in ("AUTO_COMPILE_AFTER", "_NUMPY_WORK", "NUMPY_SAMPLE_COST"):
        assert not hasattr(OBSERVE, gone) and not hasattr(BACKEND, gone), gone


def test_auto_is_numpy_without_numba(traj, monkeypatch):
    monkeypatch.delenv("SMO_TUNE_BACKEND", raising=False)
    monkeypatch.setattr(BACKEND, "_numba_available", lambda: (False, "no numba here"))
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    assert smo.observe(traj, g).options["backend"] == "numpy"
    with pytest.raises(InputError, match="backend 'numba' unavailable: no numba here"):
        smo.observe(traj, g, backend="numba")


def test_backend_from_environment(traj, monkeypatch):
    """$SMO_TUNE_BACKEND steers backend="auto" only; an explicit backend wins."""
    g = smo.FOSMOGains(lambda1=3.0, lambda2=150.0, lambda3=-4000.0)
    for env, want in (("numpy", "numpy"), ("NUMBA", "numba"), ("", "numba")):
        monkeypatch.setenv("SMO_TUNE_BACKEND", env)
        smo.observe(traj, g, backend="numba")  # compiled: "auto" then picks numba
        assert smo.observe(traj, g).options["backend"] == want
    monkeypatch.setenv("SMO_TUNE_BACKEND", "numpy")
    assert smo.observe(traj, g, backend="numba").options["backend"] == "numba"
    monkeypatch.setenv("SMO_TUNE_BACKEND", "cuda")
    with pytest.raises(InputError, match=r"\$SMO_TUNE_BACKEND='cuda' unknown; valid: auto, numba"):
        smo.observe(traj, g)


def test_one_compilation_per_core(traj):
    """Read-only, strided or B = 1 inputs reach the driver as the one numba type per core:
    kernel.ready() knows the signature a run compiles, and each core has one."""
    from smo import kernel

    rng = np.random.default_rng(3)
    view = traj.replace(phi=np.asfortranarray(traj.phi))
    view.phi.setflags(write=False)
    for kind, scheme in CASES:
        for B in (1, 2):
            g = random_gains(kind, scheme, rng, B, traj)
            smo.observe(view if B == 1 else traj, g, scheme=scheme, backend="numba")
        U = -traj.radius / traj.inertia
        p = registry.estimator(kind, scheme).prescale(g.take([0]), U, traj.dt, 1)
        assert kernel.ready(p)
        packed = kernel.CORES[type(p)].packed
        sigs = [s for s in kernel._drive.signatures if s[0].instance_class is packed]
        assert sigs == [kernel.signature(p)]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"backend": "cuda"}, "unknown backend 'cuda'; valid: auto, numba, numpy"),
        ({"threads": 0}, r"threads must be in 1\.\."),
        ({"threads": 2.5}, "threads must be an integer"),
        ({"threads": 10**6}, r"threads must be in 1\.\."),
    ],
)
def test_bad_backend_options(traj, kw, match):
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    with pytest.raises(InputError, match=match):
        smo.observe(traj, g, **kw)
