"""Adaptive-gain SOSMO (issue 21; smo.sosmo_adaptive): the batched paths against the
scalar reference, the continuous law, the adaptation's behaviour and the shipped
scenarios."""

import numpy as np
import pytest
from reference import observer_model, sosmo_adaptive_lane

import smo
from models.encoder import ENCODERS
from models.errors import InputError
from models.synthetic import synthetic
from smo.sosmo_adaptive import mu_rule

Q2048 = 2 * np.pi / 2048
#: a gain set that keeps every shipped scenario on enc-2048 (measured, see the tests)
GOOD = dict(alpha_min=5.0, alpha_max=200.0, rate=3000.0, eps=3.0, lam=50.0, mu=2 * Q2048, tau=0.02)


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.0, dt=1e-3, fx=600.0, fx_offset=100.0, freq=2.0)


def _lane(tr, g, b, w, x2_0=0.0, form="error", dt=None):
    U, f_hat = observer_model(tr)
    gb = g.broadcast()
    keys = ("alpha_min", "alpha_max", "rate", "eps", "lam", "mu", "tau")
    return sosmo_adaptive_lane(
        tr.phi[:, w], f_hat[:, w], U[w], tr.dt if dt is None else dt,
        *(gb[k][b, w] for k in keys), x2_0=x2_0, form=form,
    )  # fmt: skip


def random_gains(seed, tau_min):
    """3 random settings, per wheel where a gain may differ by wheel, ``tau`` from
    ``tau_min`` to 50 ms."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(1, 10, (3, 4))
    return smo.AdaptiveSOSMOGains(
        alpha_min=lo,
        alpha_max=lo + rng.uniform(5, 60, (3, 1)),
        rate=rng.uniform(100, 3000, (3, 4)),
        eps=rng.uniform(1, 8, (3, 1)),
        lam=rng.uniform(0, 100, (3, 4)),
        mu=rng.uniform(1e-5, 1e-3, (3, 4)),
        tau=rng.uniform(tau_min, 0.05, (3, 4)),
    )


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_matches_reference_bit_for_bit(traj, backend):
    """Every recorded history, the adapted gain included, equals the scalar loop's bits."""
    g = random_gains(21, tau_min=0.005)
    res = smo.observe(traj, g, record=[2, 0], backend=backend)
    assert res.options["backend"] == backend
    for r, b in enumerate((2, 0)):
        for w in range(4):
            ref = _lane(traj, g, b, w)
            for key, v in zip(("phi_hat", "omega_hat", "fx_hat", "gain"), ref):
                np.testing.assert_array_equal(res.history[key][:, r, w], v, err_msg=key)


def test_backends_agree_on_metrics_and_a_diverged_lane(traj):
    """Both backends: the same metrics; a lane driven to divergence (tiny force bound) is
    flagged, its gain history NaN from then on, and its neighbours keep their bits."""
    g = smo.AdaptiveSOSMOGains(**{**GOOD, "mu": [[1e-4], [1e-3]], "alpha_max": [[50.0], [80.0]]})
    opts = {"force_bound_factor": 1e-3, "force_bound_min": 250.0}
    out = {}
    for be in ("numpy", "numba"):
        out[be] = smo.observe(traj, g, record=[0, 1], backend=be, metrics=opts)
    a, b = out["numpy"], out["numba"]
    cols = ["t_conv", "rmse_force", "chattering", "diverged"]
    np.testing.assert_allclose(a.metrics[cols].to_numpy(float), b.metrics[cols].to_numpy(float))
    for key in ("gain", "fx_hat"):
        np.testing.assert_array_equal(a.history[key], b.history[key])
    m = a.metrics
    assert m["diverged"].any()
    first = m[m["diverged"]].iloc[0]
    r, w = int(first["setting"]), ["FL", "FR", "RL", "RR"].index(first["wheel"])
    assert np.isnan(a.history["gain"][-1, r, w])


def test_converges_to_the_continuous_law(traj):
    """Against a fine Euler (dt = 2 us) of the continuous ODE (reference ``absolute``
    form on a trajectory sampled at that step): the force and gain errors shrink as the
    observer's dt goes 2 ms -> 1 ms -> 0.5 ms."""
    kw = dict(duration=0.6, fx=600.0, fx_offset=100.0, freq=2.0)
    g = smo.AdaptiveSOSMOGains(
        alpha_min=5.0, alpha_max=60.0, rate=400.0, eps=4.0, lam=20.0, mu=2e-4, tau=0.02
    )
    err_f, err_g, _ = fine_step_errors(g, kw, _lane)
    assert err_f[0] > err_f[1] > err_f[2], err_f
    assert err_g[0] > err_g[1] > err_g[2], err_g
    assert err_f[2] < 0.5 * err_f[0] and err_g[2] < 0.5 * err_g[0], (err_f, err_g)


def fine_step_errors(g, kw, lane, fine_dt=2e-6, dts=(2e-3, 1e-3, 5e-4), scheme="euler"):
    """RMS force and gain errors of ``smo.observe`` (under ``scheme``) at each ``dt`` of
    ``dts`` against ``lane`` (a scalar reference loop) run in its continuous
    (``absolute``) form at ``fine_dt`` on ``synthetic("sine", **kw)``, after the first
    0.1 s; and the fine gain."""
    fine = synthetic("sine", dt=fine_dt, **kw)
    _, _, fx_f, g_f = lane(fine, g, 0, 0, form="absolute")
    err_f, err_g = [], []
    for dt in dts:
        tr = synthetic("sine", dt=dt, **kw)
        h = smo.observe(tr, g, record=[0], scheme=scheme).history
        step = int(round(dt / fine_dt))
        k = np.arange(int(0.1 / dt), tr.t.size)  # after the start
        err_f.append(np.sqrt(np.mean((h["fx_hat"][k, 0, 0] - fx_f[k * step]) ** 2)))
        err_g.append(np.sqrt(np.mean((h["gain"][k, 0, 0] - g_f[k * step]) ** 2)))
    return err_f, err_g, g_f


def test_gain_rises_after_a_force_step_and_decays_on_a_constant_force():
    """A 0 -> 2 kN pulse from 1 s to 2.5 s (perturbation r|Fx|/J = 644 rad/s^2): the gain,
    at its floor before (sliding holds on a constant force), rises within 0.3 s to a beta
    that covers the pulse, decays while the constant 2 kN is tracked to the level the
    pulse needs (within -5 %, +30 %: it oscillates about it), and back to its floor
    after the pulse."""
    tr = synthetic(lambda t: np.where((t >= 1.0) & (t < 2.5), 2000.0, 0.0), duration=4.0)
    g = smo.AdaptiveSOSMOGains(**{**GOOD, "mu": 2e-3})
    res = smo.observe(tr, g, record=[0], init="truth")
    a = res.history["gain"][:, 0, 0]
    t = tr.t

    def beta(alpha):
        return 2 * GOOD["eps"] * alpha + GOOD["lam"] + 4 * GOOD["eps"] ** 2

    need = 0.29 * 2000.0 / 0.9
    assert np.all(a[(t > 0.8) & (t < 1.0)] == GOOD["alpha_min"])
    peak = a[(t >= 1.0) & (t < 1.3)].max()
    assert beta(peak) > need, beta(peak)
    held = a[(t > 2.2) & (t < 2.5)]
    assert held.max() < peak and 0.95 * need < beta(held.mean()) < 1.3 * need, (peak, held.mean())
    fx = res.history["fx_hat"][:, 0, 0]
    assert abs(fx[(t > 2.0) & (t < 2.5)].mean() - 2000.0) < 50.0
    assert a[-1] == GOOD["alpha_min"]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_gain_stays_within_its_bounds(traj, backend):
    rng = np.random.default_rng(5)
    lo = rng.uniform(0.5, 20, (6, 4))
    g = smo.AdaptiveSOSMOGains(
        alpha_min=lo, alpha_max=lo * rng.uniform(1, 10, (6, 1)), rate=rng.uniform(10, 1e4, (6, 1)),
        eps=2.0, lam=10.0, mu=rng.uniform(1e-6, 1e-2, (6, 4)), tau=0.02,
    )  # fmt: skip
    res = smo.observe(traj, g, record=list(range(6)), backend=backend)
    a = res.history["gain"]
    gb = g.broadcast()
    assert np.all(a >= gb["alpha_min"][None]) and np.all(a <= gb["alpha_max"][None])
    assert np.all(a[0] == gb["alpha_min"])  # alpha(0) = alpha_min


@pytest.mark.parametrize(
    "scenario", ["brake", "chicane-60", "accelerate", "mu-step", "drive-cycle", "brake-in-turn"]
)
def test_no_lane_diverges_on_the_shipped_scenarios(simulated, scenario):
    """One gain set on enc-2048 from the ls-slope start: no lane diverges, and the force
    NRMSE stays below 40 % (brake: fixed SOSMO at beta = 150 diverges there)."""
    tr = simulated(scenario)
    g = smo.AdaptiveSOSMOGains(**GOOD)
    res = smo.observe(tr, g, encoder=ENCODERS["enc-2048"], init="ls-slope", record=[0])
    assert_shipped(tr, res, scenario)


#: the force scale [N] of chicane-60 with the rolling resistance on the body, where the
#: 40 % bound was set: with the moment on the wheels the contact forces no longer carry
#: the rolling resistance (29-42 N per wheel) and the scale falls to 65 N, so the same
#: error in newtons is 1.4x the NRMSE (docs/ring.md, "Rolling resistance on the wheel")
SMALL_SCALE = {"chicane-60": 91.0}


def assert_shipped(tr, res, scenario):
    """No lane diverges, and the force NRMSE stays below 40 % (on :data:`SMALL_SCALE`, the
    RMSE below 40 % of the scale the bound was set on); there, at constant speed, with
    the rolling moment in the observers' model the mean error is only its load-transfer
    part f_rr (Fz - Fz_static), not the moment's f_rr Fz (smo.wheel_model)."""
    m = res.metrics
    assert not m["diverged"].any()
    if scenario not in SMALL_SCALE:
        assert (m["nrmse_force"] < 40.0).all(), m["nrmse_force"].tolist()
        return
    assert (m["rmse_force"] < 0.4 * SMALL_SCALE[scenario]).all(), m["rmse_force"].tolist()
    if tr.meta["car"]["rolling_resistance_on"] == "wheel":
        late = tr.t > 2.0
        err = (res.history["fx_hat"][:, 0] - tr.fx)[late].mean(axis=0)
        f_rr = tr.meta["car"]["rolling_resistance"]
        transfer = f_rr * (tr.fz[late] - np.asarray(tr.meta["static_fz"])).mean(axis=0)
        # 2 N: the mean of a chattering estimate over the run (its RMS is 5-30 N)
        np.testing.assert_allclose(err, transfer, atol=2.0)
        assert (f_rr * tr.fz[late].mean(axis=0) > 25.0).all()  # the moment's own size


def test_the_fixed_gain_observers_have_no_gain_history(traj):
    res = smo.observe(traj, smo.SOSMOGains(alpha=10.0, beta=200.0, tau=0.02), record=[0])
    assert "gain" not in res.history and "fx_hat" in res.history


def test_validation_names_the_field():
    with pytest.raises(InputError, match=r"AdaptiveSOSMOGains\.mu must be > 0"):
        smo.AdaptiveSOSMOGains(**{**GOOD, "mu": 0.0})
    with pytest.raises(InputError, match=r"AdaptiveSOSMOGains\.rate must be broadcastable"):
        smo.AdaptiveSOSMOGains(**{**GOOD, "rate": np.ones((2, 3))})
    with pytest.raises(InputError, match=r"alpha_min must be <= alpha_max"):
        smo.AdaptiveSOSMOGains(**{**GOOD, "alpha_min": 300.0})
    assert smo.AdaptiveSOSMOGains(**{**GOOD, "lam": 0.0}).n_settings == 1


def test_tau_at_least_dt_under_euler(traj):
    with pytest.raises(InputError, match=r"AdaptiveSOSMOGains\.tau must be >= dt"):
        smo.observe(traj, smo.AdaptiveSOSMOGains(**{**GOOD, "tau": 1e-4}))


def test_mu_rule():
    assert mu_rule(Q2048, 1e-3, 1286.0) == pytest.approx(2 * Q2048)
    assert mu_rule(0.0, 1e-3, 1286.0) == pytest.approx(2 * 1286.0e-6)  # ideal: the Euler floor
    g = smo.AdaptiveSOSMOGains(**GOOD)
    assert g.beta_max.item() == pytest.approx(2 * 3.0 * 200.0 + 50.0 + 36.0)
