"""Kalman baseline (smo.kalman): gains, the batched path against scalar reference loops,
the Riccati solution against its definition and the time-varying filter, closed-loop
poles, and the physics on known forces."""

import math
import re

import numpy as np
import pytest
from reference import kalman_gain, kalman_lane, observer_model

import smo
import smo.presets as P
from models import InputError
from models.encoder import Encoder, encoder
from models.synthetic import synthetic
from smo import kalman
from smo.gains import KalmanGains, gains_from_dict
from smo.observe import ls_slope

DT = 1e-3
U_CAR = -0.29 / 0.9
H = np.array([[1.0, 0.0, 0.0]])
ENC2048_R = (2 * math.pi / 2048) ** 2 / 12  # quantisation variance of a 2048-count encoder


def euler_F(U, dt=DT):
    return np.array([[1.0, dt, 0.0], [0.0, 1.0, dt * U], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.0, fx=300.0, fx_offset=100.0, freq=2.0, omega0=8.0)


def _gains(seed=1):
    """Random settings that differ by wheel; log-uniform q, r; some q_omega = 0."""
    rng = np.random.default_rng(seed)
    return KalmanGains(
        q=10 ** rng.uniform(4, 8, (3, 4)),
        r=10 ** rng.uniform(-9, -6, (3, 1)),
        q_omega=[0.0, 0.5, 0.0, 20.0],
    )


# -- gains -----------------------------------------------------------------------------
def test_gains_fields_shapes_and_validation():
    g = KalmanGains(q=[[1e6], [2e6]], r=1e-7)
    assert g.kind == "kalman" and g.n_settings == 2
    b = g.broadcast()
    assert set(b) == {"q", "r", "q_omega"} and b["q_omega"].shape == (2, 4)
    np.testing.assert_array_equal(b["q_omega"], 0.0)
    assert list(g.lane_frame().columns) == ["setting", "wheel", "q", "r", "q_omega"]
    with pytest.raises(InputError, match=r"KalmanGains\.q must be > 0"):
        KalmanGains(q=[1e6, 0.0, 1e6, 1e6], r=1e-7)
    with pytest.raises(InputError, match=r"KalmanGains\.r must be > 0"):
        KalmanGains(q=1e6, r=-1e-7)
    with pytest.raises(InputError, match=r"KalmanGains\.q_omega must be >= 0"):
        KalmanGains(q=1e6, r=1e-7, q_omega=-1.0)
    with pytest.raises(InputError, match=r"KalmanGains\.r must be broadcastable.*\(3, 3\)"):
        KalmanGains(q=1e6, r=np.ones((3, 3)))
    with pytest.raises(InputError, match="leading sizes must be 1 or a common B"):
        KalmanGains(q=np.ones((2, 1)), r=np.ones((3, 1)))


def test_gains_frame_dict_and_concat_roundtrip():
    g = KalmanGains(q=[[1e6], [3e7]], r=[1e-7, 1e-7, 2e-7, 2e-7], q_omega=[[0.0], [1.0]])
    back = KalmanGains.from_frame(g.to_frame())
    for f in g.fields:
        np.testing.assert_array_equal(back.broadcast()[f], g.broadcast()[f])
    no_qo = KalmanGains.from_frame({"q": [1e6, 2e6], "r": [1e-7, 1e-7]})  # default q_omega
    np.testing.assert_array_equal(no_qo.broadcast()["q_omega"], 0.0)
    d = g.take([1]).as_dict()
    assert d == {"kind": "kalman", "q": 3e7, "r": [1e-7, 1e-7, 2e-7, 2e-7], "q_omega": 1.0}
    assert gains_from_dict({"kind": "kalman", "q": 1.0, "r": 2.0}).q_omega[0, 0] == 0.0
    with pytest.raises(InputError, match="missing: r"):
        gains_from_dict({"kind": "kalman", "q": 1.0})
    both = KalmanGains.concat([g, no_qo])
    assert both.n_settings == 4 and both.broadcast()["q"][3, 0] == 2e6


# -- gain: the Riccati solution ----------------------------------------------------------
def test_gain_matches_unscaled_reference_dare(traj):
    """prescale solves a scaled DARE; the unscaled textbook one gives the same gain."""
    g = _gains()
    U, _ = observer_model(traj, 1.02, 0.95)
    p = kalman.prescale(g, U, DT, 3)
    gb = g.broadcast()
    for b in range(3):
        for w in range(4):
            K, L, Pr = kalman_gain(U[w], DT, gb["q"][b, w], gb["r"][b, w], gb["q_omega"][b, w])
            np.testing.assert_allclose(p.K[:, w, b], K, rtol=1e-7)
            np.testing.assert_allclose(p.L[:, w, b], L, rtol=1e-7)
            np.testing.assert_allclose(p.P[:, :, w, b], Pr, rtol=1e-6)


@pytest.mark.parametrize(
    "q, r, q_omega",
    [(3e7, ENC2048_R, 0.0), (1e5, 1e-6, 0.0), (1e6, 1e-12, 0.0), (1e14, 1e-14, 0.0),
     (1e2, 1e-4, 0.0), (3e7, ENC2048_R, 50.0), (1e6, 1e-8, 1e2)],
)  # fmt: skip
def test_covariance_solves_dare_and_is_the_riccati_limit(q, r, q_omega):
    """P = F P F' - F P H'(H P H' + r)^-1 H P F' + Q, relative residual ~ 1e-12, and the
    time-varying Riccati recursion from a large P0 converges to it; eig(F - L H) inside
    the unit circle."""
    F = euler_F(U_CAR)
    Q = np.diag([0.0, q_omega * DT, q * DT])
    p = kalman.prescale(KalmanGains(q, r, q_omega), np.full(4, U_CAR), DT, 1)
    Pss = p.P[:, :, 0, 0]
    np.testing.assert_array_equal(Pss, Pss.T)
    res = F @ Pss @ F.T - np.outer(F @ Pss[:, 0], F @ Pss[:, 0]) / (Pss[0, 0] + r) + Q - Pss
    sd = np.sqrt(np.diag(Pss))
    assert np.all(sd > 0)
    assert np.abs(res / np.outer(sd, sd)).max() < 1e-10
    np.testing.assert_allclose(p.K[:, 0, 0], Pss[:, 0] / (Pss[0, 0] + r), rtol=1e-12)
    assert np.abs(np.linalg.eigvals(F - np.outer(p.L[:, 0, 0], H))).max() < 1.0
    # Riccati recursion (a-priori form, Joseph update) from P0 = diag of large variances
    Pk = np.diag([1e-2, 1e4, 1e8])
    for _ in range(50000):
        K = Pk[:, 0] / (Pk[0, 0] + r)
        IKH = np.eye(3) - np.outer(K, H)
        Pn = F @ (IKH @ Pk @ IKH.T + r * np.outer(K, K)) @ F.T + Q
        done = np.all(np.abs(Pn - Pk) <= 1e-13 * np.outer(sd, sd))
        Pk = Pn
        if done:
            break
    assert done
    np.testing.assert_allclose(Pk / np.outer(sd, sd), Pss / np.outer(sd, sd), rtol=0, atol=1e-9)


def test_huge_rho_tends_to_the_deadbeat_observer():
    """r -> 0 (or q -> inf): the gain tends to the deadbeat predictor, F - L H nilpotent,
    L = [3, 3/dt, 1/(dt^2 U)] (characteristic polynomial z^3)."""
    g = KalmanGains(q=[[1e16], [1e20]], r=1e-14)
    p = kalman.prescale(g, np.full(4, U_CAR), DT, 2)
    deadbeat = np.array([3.0, 3.0 / DT, 1.0 / (DT * DT * U_CAR)])
    for b in range(2):
        assert np.all(np.isfinite(p.L[:, 0, b]))
        np.testing.assert_allclose(p.L[:, 0, b], deadbeat, rtol=1e-3)
        assert np.abs(np.linalg.eigvals(euler_F(U_CAR) - np.outer(p.L[:, 0, b], H))).max() < 0.01


def test_dedup_does_not_change_bits(traj):
    """Lanes share one solve per (rho_omega, rho); a setting's gains and history are the
    same bits alone and inside a larger batch."""
    g = _gains(3)
    U, _ = observer_model(traj)
    big = kalman.prescale(g, U, DT, 3)
    for b in range(3):
        alone = kalman.prescale(g.take([b]), U, DT, 1)
        np.testing.assert_array_equal(alone.L[:, :, 0], big.L[:, :, b])
    res = smo.observe(traj, g, record=[2])
    one = smo.observe(traj, g.take([2]), record=[0])
    np.testing.assert_array_equal(res.history["fx_hat"], one.history["fx_hat"])


def test_full_solve_cache_never_loses_a_pair_it_returns(traj, monkeypatch):
    """When the per-process cache of solved pairs overflows, it starts over with the
    call's pairs: pairs solved before and asked again are still returned (a long
    study once failed here with a KeyError), with the same bits."""
    monkeypatch.setattr(kalman, "_SOLVED", {})
    monkeypatch.setattr(kalman, "_MAX_SOLVED", 8)
    U, _ = observer_model(traj)
    g = _gains(6)  # 3 settings x 4 wheels: 12 distinct pairs
    want = kalman.prescale(g, U, DT, 3).L.copy()  # solved with a cache that overflows
    kalman._SOLVED.clear()
    kalman.prescale(g.take([0]), U, DT, 1)  # 4 pairs cached
    got = kalman.prescale(g, U, DT, 3).L  # 4 cached + 8 new > the cap of 8
    np.testing.assert_array_equal(got, want)


def test_riccati_without_accurate_solution_names_setting_and_wheel():
    # rho = 1e-50 next to rho_omega = 1: the force pole rounds to 1 (the doubling
    # solution is refused as not stabilising) and scipy finds no finite solution
    g = KalmanGains(q=[[1e6], [1e-40]], r=1e-6, q_omega=[[0.0], [1e3]])
    with pytest.raises(InputError, match=r"KalmanGains setting 1, wheel FL .*raise q"):
        kalman.prescale(g, np.full(4, U_CAR), DT, 2)


@pytest.mark.parametrize(
    "q, r, q_omega, words",
    [
        (1e308, 1e-12, 0.0, r"rho = q dt\^5 U\^2 / r = inf is outside \[1e-30, 1e\+30\].*lower q"),
        (1e300, 1e-300, 0.0, r"q/r must be in \[9\.\d+e-15, 9\.\d+e\+45\]\); lower q or raise r"),
        (1e-300, 1.0, 0.0, r"rho = q dt\^5 U\^2 / r = 1\.\d+e-316 is outside .*raise q or lower r"),
        (1e6, 1e-6, 1e308, r"rho_omega = q_omega dt\^3 / r = inf is above 1e\+30.*lower q_omega"),
    ],
)
def test_a_q_r_ratio_outside_the_solved_range_is_one_line_naming_q_r_and_the_range(
    q, r, q_omega, words
):
    g = KalmanGains(q=[[1e6], [q]], r=[[1e-6], [r]], q_omega=[[0.0], [q_omega]])
    U = np.full(4, U_CAR)
    for call in (kalman.prescale, kalman.check_gains):  # a singular solve before: LinAlgError
        with pytest.raises(InputError) as e:
            call(g, U, DT, 2)
        msg = str(e.value)
        assert (
            msg.startswith(f"KalmanGains setting 1, wheel FL (q={q:g}, r={r:g}, ")
            and "\n" not in msg
        )
        assert re.search(words, msg), msg
    # just inside the bounds: a stabilising, finite gain
    lo, hi = kalman.RHO_RANGE
    scale = DT**5 * U_CAR**2
    inside = KalmanGains(q=[[lo / scale * 1.000001], [hi / scale / 1.000001]], r=1.0)
    p = kalman.prescale(inside, U, DT, 2)
    assert np.isfinite(p.L).all()


# -- the batched path against the scalar loops -------------------------------------------
@pytest.mark.parametrize("init", sorted(smo.INITS))
def test_matches_reference_bit_for_bit(traj, init):
    """Same arithmetic (error state, predictor gain L from prescale, op order): identical
    bits, for settings that differ by wheel, a mismatched model, each init and small
    chunks."""
    g = _gains()
    mm = {"radius": [1.02, 0.98, 1.0, 1.01], "inertia": 0.95}
    res = smo.observe(traj, g, record=[0, 1, 2], init=init, mismatch=mm, chunk=97)
    assert not res.metrics.diverged.any()
    U, f_hat = observer_model(traj, np.array(mm["radius"]), mm["inertia"])
    p = kalman.prescale(g, U, DT, 3)
    st = smo.INITS[init]
    for b in range(3):
        for w in range(4):
            y = traj.phi[:, w]
            x2_0 = {
                "zero": 0.0,
                "finite-difference": (y[1] - y[0]) / DT,
                "ls-slope": ls_slope(traj.phi, DT, st.window)[w],
            }.get(st.omega, traj.omega[0, w])
            fx_0 = traj.fx[0, w] if st.force == "truth" else 0.0
            ref = kalman_lane(y, f_hat[:, w], U[w], DT, p.L[:, w, b], x2_0=x2_0, fx_0=fx_0)
            for key, r in zip(("phi_hat", "omega_hat", "fx_hat"), ref):
                np.testing.assert_array_equal(res.history[key][:, b, w], r, err_msg=key)


def test_matches_textbook_filter_form(traj):
    """Filter form on phi_hat with the reference's own DARE gain K (update, then Euler
    predict): a different rounding of the same filter. Tolerance: 1e-6 of each
    estimate's range (the two gains agree to ~1e-8)."""
    g = _gains(2)
    res = smo.observe(
        traj, g, record=[0, 1, 2], init="finite-difference", encoder=encoder("enc-2048")
    )
    meas = encoder("enc-2048").apply(traj)
    U, f_hat = observer_model(traj)
    gb = g.broadcast()
    for b in range(3):
        for w in range(4):
            K, _, _ = kalman_gain(U[w], DT, gb["q"][b, w], gb["r"][b, w], gb["q_omega"][b, w])
            y = meas.phi[:, w]
            ref = kalman_lane(y, f_hat[:, w], U[w], DT, K, x2_0=(y[1] - y[0]) / DT, form="absolute")
            for key, r in zip(("phi_hat", "omega_hat", "fx_hat"), ref):
                got = res.history[key][:, b, w]
                scale = np.ptp(r) if key != "phi_hat" else 1.0
                np.testing.assert_allclose(got, r, rtol=0, atol=1e-6 * scale, err_msg=key)


def test_time_varying_filter_converges_to_steady_state(traj):
    """A time-varying KF in plain NumPy (P_k from a large P0) on the same measurements:
    its gain tends to the steady-state K and its estimates to observe()'s."""
    g = KalmanGains(q=3e6, r=1e-7)
    meas = encoder("enc-2048").apply(traj)
    U, f_hat = observer_model(traj)
    w = 0
    res = smo.observe(traj, g, record=[0], encoder=encoder("enc-2048"), init="truth")
    p = kalman.prescale(g, U, DT, 1)
    F = euler_F(U[w])
    Q = np.diag([0.0, 0.0, 3e6 * DT])
    x = np.array([meas.phi[0, w], traj.omega[0, w], traj.fx[0, w]])
    Pk = np.diag([1e-4, 1e2, 1e6])
    n = traj.t.size
    fx_tv, gain_err = np.empty(n), np.empty(n)
    for k in range(n):
        fx_tv[k] = x[2]
        K = Pk[:, 0] / (Pk[0, 0] + 1e-7)
        gain_err[k] = np.max(np.abs(K - p.K[:, w, 0]) / np.abs(p.K[:, w, 0]))
        x = x + K * (meas.phi[k, w] - x[0])
        IKH = np.eye(3) - np.outer(K, H)
        Pk = IKH @ Pk @ IKH.T + 1e-7 * np.outer(K, K)
        x = F @ x + np.array([0.0, DT * f_hat[k, w], 0.0])
        Pk = F @ Pk @ F.T + Q
    assert gain_err[0] > 0.1 and gain_err[-1] < 1e-10
    d = np.abs(fx_tv - res.history["fx_hat"][:, 0, w])
    assert d[:20].max() > 10.0  # the two filters differ at the start ...
    assert d[-200:].max() < 1e-6 * np.ptp(traj.fx[:, w])  # ... and agree at the end


def test_force_step_decays_with_closed_loop_poles():
    """Balanced synthetic wheel (omega constant, Euler exact) with a force step dF:
    the force error after the step is -dF (A^n)_33 with A = F - L H, L from the
    reference DARE (the estimate's free response on the closed-loop poles)."""
    dF = 500.0
    tr = synthetic("step", duration=0.6, fx=100.0 + dF, fx_offset=100.0, t_step=0.3)
    g = KalmanGains(q=1e6, r=1e-8)
    res = smo.observe(tr, g, record=[0], init="truth")
    _, L, _ = kalman_gain(U_CAR, DT, 1e6, 1e-8)
    A = euler_F(U_CAR) - np.outer(L, H)
    lam, V = np.linalg.eig(A)
    k0 = int(np.argmax(tr.t >= 0.3))
    n = np.arange(tr.t.size - k0)
    # (A^n)_33 = sum_i V[2, i] lam_i^n (V^-1)[i, 2]
    A33 = np.real((V[2, :] * np.linalg.inv(V)[:, 2]) * lam[None, :] ** n[:, None]).sum(axis=1)
    err = res.history["fx_hat"][:, 0, :] - tr.fx
    np.testing.assert_allclose(err[:k0], 0.0, atol=1e-8)
    for w in range(4):
        np.testing.assert_allclose(err[k0:, w], -dF * A33, rtol=0, atol=1e-6 * dF)
    assert np.abs(lam).max() < 0.95 and abs(err[k0 + 100, 0]) < 1e-3 * dF


# -- physics ---------------------------------------------------------------------------
def test_constant_force_ideal_encoder_converges_to_truth():
    """Accelerating wheel (a = 20 rad/s^2) under constant forces: the Euler model misses
    the dt^2 a / 2 of each angle step, which the filter absorbs in omega_hat (steady
    offset exactly dt a / 2: the interval's mean speed); the force estimate has no such
    offset and converges to the true force."""
    fx = np.array([300.0, 300.0, -150.0, 50.0])
    a = 20.0
    Cm = 0.29 * fx + 0.9 * a  # J omega' = Cm - r Fx
    tr = synthetic("constant", duration=2.0, fx=fx, drive_torque=Cm, omega0=30.0)
    g = KalmanGains(q=[[1e5], [3e7]], r=1e-12)
    res = smo.observe(tr, g, record=[0, 1], init="finite-difference", encoder=encoder("ideal"))
    m = res.metrics
    assert m.converged.all() and not m.diverged.any() and (m.t_conv < 0.1).all()
    tail = slice(1000, None)
    np.testing.assert_allclose(
        res.history["fx_hat"][tail], np.broadcast_to(fx, (1001, 2, 4)), atol=1e-4
    )
    d_omega = res.history["omega_hat"][tail] - tr.omega[tail, None, :]
    np.testing.assert_allclose(d_omega, 0.5 * DT * a, rtol=1e-5)


def test_white_noise_error_matches_lyapunov_prediction():
    """Linear filter, constant force, white angle noise of variance r: the force error
    covariance is the solution of Sigma = A Sigma A' + L r L' (no process noise in the
    truth), A = F - L H; measured over 20 s within 10 %."""
    r = 1e-8
    tr = synthetic("constant", duration=20.0, fx=200.0, omega0=40.0)
    enc = Encoder(noise_std=math.sqrt(r), seed=3)
    g = KalmanGains(q=1e6, r=r)
    res = smo.observe(tr, g, record=[0], init="truth", encoder=enc)
    _, L, _ = kalman_gain(U_CAR, DT, 1e6, r)
    L = np.array(L)
    A = euler_F(U_CAR) - np.outer(L, H)
    Sigma = np.zeros((3, 3))
    for _ in range(2000):  # Sigma = sum_n A^n L r L' A'^n; |eig A| < 0.9
        Sigma = A @ Sigma @ A.T + r * np.outer(L, L)
    assert np.abs(np.linalg.eigvals(A)).max() < 0.9
    err = res.history["fx_hat"][1000:, 0, :] - tr.fx[1000:]
    assert np.all(np.abs(err.mean(axis=0)) < 0.1 * math.sqrt(Sigma[2, 2]))
    np.testing.assert_allclose(err.std(axis=0), math.sqrt(Sigma[2, 2]), rtol=0.1)


def test_quantised_encoder_gives_finite_stable_estimate():
    """2048-count encoder with r = d^2/12: the estimate is finite and stable, its mean
    error small, its scatter below the filter's own a-priori force uncertainty."""
    fx = np.array([300.0, 300.0, -150.0, 50.0])
    tr = synthetic("constant", duration=3.0, fx=fx, omega0=50.0)
    g = KalmanGains(q=[[1e5], [1e6], [3e7]], r=ENC2048_R)
    res = smo.observe(
        tr, g, record=[0, 1, 2], init="finite-difference", encoder=encoder("enc-2048")
    )
    assert not res.metrics.diverged.any()
    p = kalman.prescale(g, -tr.radius / tr.inertia, DT, 3)
    err = res.history["fx_hat"][500:] - tr.fx[500:, None, :]
    assert np.all(np.isfinite(err))
    sd_P = np.sqrt(p.P[2, 2]).T  # (B, 4)
    assert np.all(np.abs(err.mean(axis=0)) < 0.2 * sd_P)
    assert np.all(err.std(axis=0) < sd_P)
    # a larger q buys speed with ripple
    sd = err.std(axis=0).mean(axis=1)
    assert sd[0] < sd[1] < sd[2]


def test_diverged_lane_is_frozen_without_touching_its_neighbour():
    """From the paper's start (omega_hat = 0 at 50 rad/s) a near-deadbeat gain turns the
    speed error into a ~1e5 N force transient: that lane is flagged diverged and NaN in
    the history; the slow setting beside it is unchanged bit for bit."""
    tr = synthetic("constant", duration=1.0, fx=200.0, omega0=50.0)
    g = KalmanGains(q=[[1e5], [1e6]], r=[[1e-6], [1e-12]])
    res = smo.observe(tr, g, record=[0, 1])
    m = res.metrics
    assert not m[m.setting == 0].diverged.any() and m[m.setting == 1].diverged.all()
    assert np.isnan(res.history["fx_hat"][-1, 1]).all()
    alone = smo.observe(tr, g.take([0]), record=[0])
    np.testing.assert_array_equal(res.history["fx_hat"][:, 0], alone.history["fx_hat"][:, 0])


# -- presets ---------------------------------------------------------------------------
def test_kalman_presets_load_and_run():
    enc = P.load("kalman-enc2048")
    ideal = P.load("kalman-ideal")
    for p in (enc, ideal):
        assert p.observer == "kalman" and p.init == "finite-difference"
        assert {"q", "r"} <= set(p.notes) and p.description and p.source
        assert not p.needs_U and isinstance(p.gains, KalmanGains)
    assert enc.params["r"] == pytest.approx(ENC2048_R, rel=1e-15)
    assert enc.params["q"] == pytest.approx(3000.0**2 / 0.3, rel=1e-12)
    assert ideal.params["r"] <= 1e-12
    tr = synthetic("step", duration=2.0, fx=-2500.0, fx_offset=200.0, t_step=1.0, omega0=90.0)
    for p, sensor in ((enc, encoder("enc-2048")), (ideal, None)):
        m = smo.observe(tr, p.gains_for(tr), init=p.init, encoder=sensor).metrics
        assert not m.diverged.any() and np.all(np.isfinite(m.rmse_force))
    res = smo.observe(tr, ideal.gains, init=ideal.init, record=[0])
    assert res.metrics.converged.all()
    err = np.abs(res.history["fx_hat"][:, 0] - tr.fx)
    # near-deadbeat: a few samples of lag at the start (force 0 -> 200 N) and at the step
    away = (np.abs(tr.t - 1.0) > 0.01) & (tr.t > 0.01)
    assert err[away].max() < 1.0 and err[~away].max() > 1000.0


def test_kalman_preset_file_roundtrip_and_validation(tmp_path):
    g = KalmanGains(q=1e6, r=[1e-7, 1e-7, 2e-7, 2e-7])
    path = P.save(P.Preset.from_gains("kf-1", g, notes={"why": "test"}), tmp_path / "kf.toml")
    back = P.load(path)
    assert back.params == {"q": 1e6, "r": (1e-7, 1e-7, 2e-7, 2e-7), "q_omega": 0.0}
    text = path.read_text()
    path.write_text(text.replace("q_omega = 0.0", "q_omega = -1.0"))
    with pytest.raises(InputError, match=r"\[gains\]\.q_omega must be a finite number >= 0"):
        P.load(path)
    path.write_text(text.replace("q = 1000000.0\n", ""))
    with pytest.raises(InputError, match=r"\[gains\] is missing q "):
        P.load(path)


def test_presets_show_prints_the_predictor_gain(capsys):
    import argparse

    from smo.cli import cmd_presets_show

    cmd_presets_show(argparse.Namespace(preset="kalman-enc2048", trajectory=None))
    out = capsys.readouterr().out
    p = kalman.prescale(P.load("kalman-enc2048").gains, np.full(4, U_CAR), DT, 1)
    line = next(ln for ln in out.splitlines() if ln.startswith("# l3"))
    assert f"{p.L[2, 0, 0]:.4g}" in line
