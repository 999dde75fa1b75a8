"""Adaptive ceilings from physics (smo.ceilings, issue 29): the bound by hand, the bound
against every registered scenario's perturbation, and the heavy test-suite stop where a
ceiling tuned 1 % above the training suite's max|Phi| lost sliding."""

import dataclasses

import numpy as np
import pytest

import models
import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo import ceilings, conditions

G = 9.81
Q2048 = 2 * np.pi / 2048
#: the hand-picked adaptive-SOSMO gains (smo/presets/adaptive-sosmo-enc2048.toml)
BASE = dict(alpha_min=5.0, rate=3000.0, eps=3.0, lam=50.0, mu=2 * Q2048, tau=0.02)


def hand_loads(mass):
    """Largest wheel loads of car.xml at ``mass`` by hand from the file's numbers: the
    chassis (mass - 140 kg) at x = 0, z = 0.52 m; four corners of 12 + 8 + 15 kg at the
    hubs, x = +1.0 (front) / -1.5 m (rear), z = 0.29 m; static axle loads of a rigid
    body plus half the load transfer m mu g h / L per wheel at mu = 1."""
    m_s, m_c = mass - 140.0, 35.0
    x_cg = (m_s * 0.0 + 2 * m_c * 1.0 + 2 * m_c * -1.5) / mass
    h = (m_s * 0.52 + 4 * m_c * 0.29) / mass
    L = 2.5
    front = 0.5 * mass * G * (x_cg + 1.5) / L
    rear = 0.5 * mass * G * (1.0 - x_cg) / L
    dfz = 0.5 * mass * G * h / L
    return np.array([front, front, rear, rear]) + dfz


@pytest.mark.parametrize("mass", [1200.0, 1677.0])
def test_wheel_load_and_bound_by_hand(mass):
    np.testing.assert_allclose(ceilings.wheel_load_max(mass, 1.0), hand_loads(mass), rtol=1e-9)
    assert ceilings.mu_max() == 1.0  # the dry road's peak, D = 1
    # 1200 kg: 3463 N static + 1161 N transfer on a front wheel
    if mass == 1200.0:
        np.testing.assert_allclose(ceilings.wheel_load_max(mass, 1.0)[0], 4624.04, atol=0.01)
    P = ceilings.plain_bound(mass, 0.29, 0.9)
    np.testing.assert_allclose(P, hand_loads(mass) * 0.29 / 0.9, rtol=1e-9)


def test_the_ceilings_from_the_bound_by_hand():
    """SOSMO: beta(alpha_max) = k P; FOSMO: r21 lambda1_max = k P; never below the floor."""
    P = np.array([1490.0, 1490.0, 1155.0, 1155.0])
    k = ceilings.MARGIN
    g = smo.AdaptiveSOSMOGains(**BASE)
    a = ceilings.ceiling(g, P)
    np.testing.assert_allclose(a[0], (k * P - 50.0 - 36.0) / 6.0)
    full = g.replace(alpha_max=a)
    np.testing.assert_allclose(full.beta_max[0], k * P)
    high = smo.AdaptiveSOSMOGains(**{**BASE, "lam": 5000.0})  # beta's floor already covers
    np.testing.assert_array_equal(ceilings.ceiling(high, P), 5.0)
    f = smo.AdaptiveFOSMOGains(lambda1_min=1.0, r21=80.0, zeta=1.0, rate=1e4, mu=0.05)
    np.testing.assert_allclose(ceilings.ceiling(f, P)[0], k * P / 80.0)
    with pytest.raises(InputError, match="ceiling from physics is for sosmo-adaptive"):
        ceilings.ceiling(smo.SOSMOGains(alpha=1.0, beta=10.0, tau=0.02), P)


def test_feedforward_bound_takes_the_torque_where_it_exceeds_the_tire():
    """A locked-wheel case: 3 kN m of brake on top of the torque that balances a 3 kN
    braking force (synthetic's ``drive_torque="balance"``), net 3000 + 3000 r N m."""
    tr = synthetic("constant", duration=0.2, fx=-3000.0, brake_torque=3000.0)
    plain = ceilings.perturbation_bound(tr)
    ff = ceilings.perturbation_bound(tr, form="feedforward")
    net = 3000.0 + 3000.0 * tr.radius
    np.testing.assert_allclose(ff, np.maximum(plain, net / tr.inertia))
    assert np.all(ff > plain)
    assert np.all(ff >= plain)
    with pytest.raises(InputError, match="form must be one of"):
        ceilings.perturbation_bound(tr, form="other")


def test_an_explicit_ceiling_is_kept_and_checked_against_the_floor():
    g = smo.AdaptiveSOSMOGains(**BASE, alpha_max=80.0)
    tr = synthetic("constant", duration=0.2)
    assert ceilings.with_ceiling(g, tr) is g
    with pytest.raises(InputError, match="alpha_min must be <= alpha_max"):
        smo.AdaptiveSOSMOGains(**BASE, alpha_max=2.0)
    assert smo.AdaptiveSOSMOGains(**BASE).as_dict().get("alpha_max") is None


@pytest.mark.parametrize("scenario", models.list_scenarios())
def test_plain_bound_covers_max_phi_on_every_registered_scenario(simulated, scenario):
    """max|Phi| met on the run (smo.conditions, exact model) stays below the margin times
    the bound, which the ceiling covers: the quasi-static load transfer is exceeded only
    under ABS, by the chassis' pitch (abs-dry: Fz 7 % above it) and the split road's
    lateral transfer (abs-split: 14 %), both within the margin."""
    tr = simulated(scenario)
    phi = conditions.bounds(tr).phi_max
    P = ceilings.perturbation_bound(tr)
    assert np.all(phi < ceilings.MARGIN * P), (phi / P).round(3).tolist()
    assert np.all(phi < 1.15 * P)  # the margin is not used up (measured 1.11 at most)


def test_physics_ceiling_keeps_sliding_on_the_heavy_test_stop():
    """main-test's brake-heavy#0 (1677 kg, 2048-count encoder, the case's r/J model): a
    ceiling with beta_max 841 rad/s^2 (1 % above the training suite's max|Phi| of 829)
    sits at the ceiling for most of the run and caps F_hat at beta_max/|U| (2.65 kN)
    against the 3.6 kN the front wheels carry; from physics, the adapted gain stays below
    its ceiling, F_hat reaches the peak and every wheel settles."""
    from tuning.suite_file import load

    s = load("main-test")
    sub = dataclasses.replace(s, cases=tuple(c for c in s if c.entry == "brake-heavy"))
    case = sub.cases[0]
    tr = sub.trajectories()[case.label]
    assert 1650 < tr.meta["car"]["mass"] < 1700
    fx_peak = np.abs(tr.fx).max(axis=0)
    kw = dict(encoder=case.encoder, mismatch=case.mismatch, init="ls-slope", record=[0])
    old = smo.AdaptiveSOSMOGains(**BASE, alpha_max=(841.0 - 50.0 - 36.0) / 6.0)
    new = smo.AdaptiveSOSMOGains(**BASE)
    r_old, r_new = smo.observe(tr, old, **kw), smo.observe(tr, new, **kw)
    U = tr.radius * case.mismatch["radius"] / (tr.inertia * case.mismatch["inertia"])
    front = slice(0, 2)
    at_top, fx_hat = {}, {}
    for key, res in (("old", r_old), ("new", r_new)):
        top = np.broadcast_to(res.gains.alpha_max, (1, 4))[0]
        at_top[key] = (res.history["gain"][:, 0] >= top).mean(axis=0)
        fx_hat[key] = np.abs(res.history["fx_hat"][:, 0]).max(axis=0)
    # the old ceiling: sliding lost, the estimate capped by beta_max / |U|
    assert np.all(at_top["old"][front] > 0.5)
    cap = 841.0 / U[front]
    assert np.all(fx_hat["old"][front] <= cap * (1 + 1e-9))
    assert np.all(cap < 0.8 * fx_peak[front])
    assert not r_old.metrics["settled"].all()
    # from physics: never at the ceiling, the peak followed, settled
    assert np.all(at_top["new"] == 0.0)
    assert np.all(fx_hat["new"][front] > 0.95 * fx_peak[front])
    assert r_new.metrics["settled"].all()
    assert np.all(r_new.metrics["nrmse_force"] < 20.0)


def test_presets_with_and_without_a_ceiling_run_together():
    """run_presets batches presets of one kind: one that gives a ceiling and one that
    leaves it to physics score as each does alone."""
    from smo.runs import run_presets

    tr = synthetic("step", duration=1.0, fx=1500.0, t_step=0.5)
    explicit = smo.presets.Preset.from_gains("x", smo.AdaptiveSOSMOGains(**BASE, alpha_max=80.0))
    both, _ = run_presets(tr, ["adaptive-sosmo-enc2048", explicit])
    for p in ("adaptive-sosmo-enc2048", explicit):
        alone, _ = run_presets(tr, [p])
        name = alone["preset"].iloc[0]
        got = both[both["preset"] == name].reset_index(drop=True)
        np.testing.assert_array_equal(got["nrmse_force"], alone["nrmse_force"])
