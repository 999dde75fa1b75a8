"""Adaptive-gain SOSMO under the implicit scheme (issue 21; smo.sosmo_adaptive_implicit):
the batched paths against the scalar reference, the continuous law, the adaptation's
behaviour and the shipped scenarios."""

import numpy as np
import pytest
from reference import observer_model, sosmo_adaptive_implicit_lane
from test_sosmo_adaptive import GOOD, assert_shipped, fine_step_errors, random_gains

import smo
from models.encoder import ENCODERS
from models.synthetic import synthetic

KEYS = ("alpha_min", "alpha_max", "rate", "eps", "lam", "mu", "tau")


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.0, dt=1e-3, fx=600.0, fx_offset=100.0, freq=2.0)


def _lane(tr, g, b, w, form="error"):
    U, f_hat = observer_model(tr)
    gb = g.broadcast()
    return sosmo_adaptive_implicit_lane(
        tr.phi[:, w], f_hat[:, w], U[w], tr.dt, *(gb[k][b, w] for k in KEYS), form=form
    )


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_matches_reference_bit_for_bit(traj, backend):
    """Every history, the adapted gain included, equals the scalar loop's bits (its
    branches: sliding or not; the batched law has none), tau below dt included."""
    g = random_gains(22, tau_min=2e-4)
    res = smo.observe(traj, g, record=[2, 0], backend=backend, scheme="implicit")
    assert res.options["backend"] == backend and res.options["scheme"] == "implicit"
    for r, b in enumerate((2, 0)):
        for w in range(4):
            for key, v in zip(("phi_hat", "omega_hat", "fx_hat", "gain"), _lane(traj, g, b, w)):
                np.testing.assert_array_equal(res.history[key][:, r, w], v, err_msg=key)


def test_closed_form_solves_the_inclusion(traj):
    """The closed form (projection, root) against the inclusion solved by bisection on
    ``x1_hat`` (reference ``absolute`` form): the same trajectory to rounding."""
    g = smo.AdaptiveSOSMOGains(**GOOD)
    a, b = _lane(traj, g, 0, 0), _lane(traj, g, 0, 0, form="absolute")
    for key, x, y in zip(("phi_hat", "omega_hat", "fx_hat", "gain"), a, b):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-6, err_msg=key)


def test_backends_agree_and_a_diverged_lane_is_frozen(traj):
    """Both backends give the same metrics and gain; a lane driven to divergence (tiny
    force bound) has a NaN gain from then on."""
    g = smo.AdaptiveSOSMOGains(**{**GOOD, "mu": [[1e-4], [1e-3]], "alpha_max": [[50.0], [80.0]]})
    opts = {"force_bound_factor": 1e-3, "force_bound_min": 250.0}
    out = {
        be: smo.observe(traj, g, record=[0, 1], backend=be, metrics=opts, scheme="implicit")
        for be in ("numpy", "numba")
    }
    a, b = out["numpy"], out["numba"]
    cols = ["t_conv", "rmse_force", "chattering", "diverged"]
    np.testing.assert_allclose(a.metrics[cols].to_numpy(float), b.metrics[cols].to_numpy(float))
    np.testing.assert_array_equal(a.history["gain"], b.history["gain"])
    m = a.metrics
    assert m["diverged"].any()
    first = m[m["diverged"]].iloc[0]
    r, w = int(first["setting"]), ["FL", "FR", "RL", "RR"].index(first["wheel"])
    assert np.isnan(a.history["gain"][-1, r, w]) and np.isfinite(a.history["gain"][0, r, w])


def test_converges_to_the_continuous_law():
    """Against a fine Euler (dt = 2 us) of the continuous ODE: the implicit scheme's force
    and gain errors shrink from dt = 2 ms to 0.5 ms to 0.1 ms, and at each dt they are
    below the Euler scheme's (measured: force 10.7 / 9.4 / 2.0 N against Euler's 148 /
    27 / 6.5 N). Not on every halving: 1 ms gave 9.0 N, where the gain's cycle about
    ``mu`` changes phase."""
    kw = dict(duration=0.6, fx=600.0, fx_offset=100.0, freq=2.0)
    g = smo.AdaptiveSOSMOGains(
        alpha_min=5.0, alpha_max=60.0, rate=400.0, eps=4.0, lam=20.0, mu=2e-4, tau=0.02
    )
    from test_sosmo_adaptive import _lane as lane

    dts = (2e-3, 5e-4, 1e-4)
    err_f, err_g, _ = fine_step_errors(g, kw, lane, dts=dts, scheme="implicit")
    eul_f, eul_g, _ = fine_step_errors(g, kw, lane, dts=dts, scheme="euler")
    assert err_f[0] > err_f[1] > err_f[2] and err_f[2] < 0.3 * err_f[0], err_f
    assert err_g[0] > err_g[1] > err_g[2] and err_g[2] < 0.3 * err_g[0], err_g
    assert all(i < e for i, e in zip(err_f, eul_f)), (err_f, eul_f)
    assert all(i < e for i, e in zip(err_g, eul_g)), (err_g, eul_g)


def test_gain_rises_after_a_force_step_and_decays_on_a_constant_force():
    """The 0 -> 2 kN pulse of the Euler test: the gain sits at its floor before (the
    implicit step slides exactly, ``e = 0``), rises within 0.3 s to a beta that covers the
    pulse's ``r Fx / J``, comes down while the constant force is tracked and returns to
    its floor after the pulse; the force is tracked on the pulse."""
    tr = synthetic(lambda t: np.where((t >= 1.0) & (t < 2.5), 2000.0, 0.0), duration=4.0)
    g = smo.AdaptiveSOSMOGains(**{**GOOD, "mu": 2e-3})
    res = smo.observe(tr, g, record=[0], init="truth", scheme="implicit")
    a, t = res.history["gain"][:, 0, 0], tr.t

    def beta(alpha):
        return 2 * GOOD["eps"] * alpha + GOOD["lam"] + 4 * GOOD["eps"] ** 2

    need = 0.29 * 2000.0 / 0.9
    assert np.all(a[(t > 0.8) & (t < 1.0)] == GOOD["alpha_min"])
    peak = a[(t >= 1.0) & (t < 1.3)].max()
    assert beta(peak) > need, beta(peak)
    assert a[(t > 2.3) & (t < 2.5)].max() < peak
    fx = res.history["fx_hat"][:, 0, 0]
    assert abs(fx[(t > 2.0) & (t < 2.5)].mean() - 2000.0) < 50.0
    assert a[-1] == GOOD["alpha_min"]


def test_gain_stays_within_its_bounds(traj):
    rng = np.random.default_rng(6)
    lo = rng.uniform(0.5, 20, (6, 4))
    g = smo.AdaptiveSOSMOGains(
        alpha_min=lo, alpha_max=lo * rng.uniform(1, 10, (6, 1)), rate=rng.uniform(10, 1e4, (6, 1)),
        eps=2.0, lam=10.0, mu=rng.uniform(1e-6, 1e-2, (6, 4)), tau=rng.uniform(1e-4, 0.05, (6, 1)),
    )  # fmt: skip
    res = smo.observe(traj, g, record=list(range(6)), scheme="implicit")
    a, gb = res.history["gain"], g.broadcast()
    assert np.all(a >= gb["alpha_min"][None]) and np.all(a <= gb["alpha_max"][None])
    assert np.all(a[0] == gb["alpha_min"])


@pytest.mark.parametrize(
    "scenario", ["brake", "chicane-60", "accelerate", "mu-step", "drive-cycle", "brake-in-turn"]
)
def test_no_lane_diverges_on_the_shipped_scenarios(simulated, scenario):
    """The Euler test's gain set under the implicit scheme on enc-2048: no lane diverges
    and the force NRMSE stays below 40 %."""
    res = smo.observe(
        simulated(scenario), smo.AdaptiveSOSMOGains(**GOOD), encoder=ENCODERS["enc-2048"],
        init="ls-slope", scheme="implicit", record=[0],
    )  # fmt: skip
    assert_shipped(simulated(scenario), res, scenario)


def test_tau_below_dt_is_the_unfiltered_injection(traj):
    """tau = dt/10 runs under implicit (the pole rounds to ~0): the force is the
    equivalent injection -beta s / U itself, bounded by beta_max / |U|."""
    g = smo.AdaptiveSOSMOGains(**{**GOOD, "tau": 1e-4})
    res = smo.observe(traj, g, record=[0], scheme="implicit")
    U, _ = observer_model(traj)
    bound = g.beta_max.item() / np.abs(U)
    assert np.all(np.abs(res.history["fx_hat"][1:, 0]) <= bound * (1 + 1e-12))


def test_shipped_preset_adapts_beta_to_the_perturbation(simulated):
    """``adaptive-sosmo-enc2048-implicit`` on enc-2048: on brake the front wheels' adapted
    beta reaches the perturbation it must dominate, max r|Fx|/J (the condition on beta,
    docs/physics.md, "Adaptive gains"), within a factor 0.9; on chicane-60 the gain never leaves
    its floor. One gain set, where a fixed beta must be chosen for the worse case."""
    from smo import presets

    p = presets.load("adaptive-sosmo-enc2048-implicit")
    assert p.scheme == "implicit" and p.sensor == "enc-2048"
    out = {}
    for sc in ("brake", "chicane-60"):
        tr = simulated(sc)
        g = p.gains_for(tr)
        res = smo.observe(
            tr, g, encoder=ENCODERS["enc-2048"], init="ls-slope", scheme="implicit", record=[0]
        )
        assert not res.metrics["diverged"].any()
        alpha = res.history["gain"][:, 0, :]
        beta = 2 * g.eps[0] * alpha.max(0) + g.lam[0] + 4 * g.eps[0] ** 2
        need = np.abs(tr.fx).max(0) * np.asarray(tr.radius) / np.asarray(tr.inertia)
        out[sc] = (alpha, beta, need, g)
    alpha, beta, need, g = out["brake"]
    assert np.all(beta[:2] > 0.9 * need[:2]), (beta, need)
    alpha, beta, need, g = out["chicane-60"]
    assert np.all(alpha == g.alpha_min[0]), alpha.max(0)
