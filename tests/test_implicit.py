"""Implicit (set-valued sign) FOSMO and SOSMO: batched cores vs the scalar reference,
exact sliding on a constant force, convergence to the euler scheme as dt -> 0, continuity
at the sliding boundary, frozen diverged lanes, scheme option."""

import math

import numpy as np
import pandas as pd
import pytest
from reference import (
    fosmo_implicit_lane,
    observer_model,
    sgn_resolvent,
    sosmo_implicit_lane,
)

import smo
from models.encoder import Encoder
from models.errors import InputError
from models.synthetic import synthetic
from smo import registry, sosmo_implicit
from smo.backend import steps
from smo.observe import SCHEMES, ls_slope

FOSMO_IMPLICIT = registry.estimator("fosmo", "implicit")
SOSMO_IMPLICIT = registry.estimator("sosmo", "implicit")

EPS = np.finfo(float).eps
MISMATCH = {"radius": 1.02, "inertia": np.array([0.95, 1.0, 1.05, 1.0])}
ENCODERS = {"ideal": None, "enc-2048": Encoder(counts_per_rev=2048, seed=1)}


@pytest.fixture(scope="module")
def traj():
    """Sine force, a slow brake torque the observer knows and an unmodelled torque it does
    not; omega0 = 4 rad/s, so the paper's start x2_hat(0) = 0 is within reach."""
    return synthetic(
        "sine", duration=1.0, dt=1e-3, fx=300.0, fx_offset=100.0, freq=2.0, omega0=4.0,
        mu_torque=2.0, brake_torque=lambda t: 5.0 * (1 + np.sin(np.pi * t)),
    )  # fmt: skip


def _fosmo_gains(seed):
    rng = np.random.default_rng(seed)
    return smo.FOSMOGains(
        lambda1=rng.uniform(4, 10, (3, 4)),
        lambda2=rng.uniform(50, 200, (3, 1)),
        lambda3=-rng.uniform(500, 5000, (3, 4)),
    )


def _sosmo_gains(seed):
    """tau per wheel and setting, from 'no filter' (1e-9 s: a = 0 exactly) to 30 ms."""
    rng = np.random.default_rng(seed)
    tau = np.array([[1e-9], [5e-4], [0.03]]) * rng.uniform(0.5, 1.5, (3, 4))
    return smo.SOSMOGains(
        alpha=rng.uniform(5, 20, (3, 4)), beta=rng.uniform(150, 300, (3, 1)), tau=tau
    )


def _start(init, y, tr, w):
    """(x2_0, force_0) of wheel w for an init name, as smo/initial.py defines them."""
    x2_0 = {
        "paper": 0.0,
        "finite-difference": (y[1, w] - y[0, w]) / tr.dt,
        "ls-slope": ls_slope(y, tr.dt, smo.INITS["ls-slope"].window)[w],
        "truth": tr.omega[0, w],
    }
    return x2_0[init], tr.fx[0, w] if init == "truth" else 0.0


def _compare(tr, gains, lane, init, enc, form, check):
    res = smo.observe(
        tr, gains, record=[0, 1, 2], init=init, encoder=enc, mismatch=MISMATCH,
        scheme="implicit", chunk=100,
    )  # fmt: skip
    assert not res.metrics["diverged"].any()
    y = (enc.apply(tr) if enc is not None else tr).phi
    U, f_hat = observer_model(tr, MISMATCH["radius"], MISMATCH["inertia"])
    gb = gains.broadcast()
    branches = np.zeros(2, dtype=int)  # samples on / off the sliding set
    for b in range(3):
        for w in range(4):
            ref = lane(
                y[:, w], f_hat[:, w], U[w], tr.dt, *(gb[f][b, w] for f in gains.fields),
                *_start(init, y, tr, w), form=form,
            )  # fmt: skip
            for key, r in zip(("phi_hat", "omega_hat", "fx_hat"), ref):
                check(res.history[key][:, b, w], r, key)
            on = ref[0] - y[:, w] == 0.0
            branches += on.sum(), (~on).sum()
    return branches


@pytest.mark.parametrize("enc", list(ENCODERS))
@pytest.mark.parametrize("init", list(smo.INITS))
@pytest.mark.parametrize("kind", ["fosmo", "sosmo"])
def test_matches_reference_bit_for_bit(traj, kind, init, enc):
    """Random gains per wheel, B = 3, mismatched r and J, every start, ideal angles and a
    2048-count encoder, chunks of 100 samples: identical bits to the scalar loop, with
    both branches (on and off the sliding set) visited."""
    gains, lane = {
        "fosmo": (_fosmo_gains(5), fosmo_implicit_lane),
        "sosmo": (_sosmo_gains(6), sosmo_implicit_lane),
    }[kind]

    def check(got, want, key):
        np.testing.assert_array_equal(got, want, err_msg=key)

    on, off = _compare(traj, gains, lane, init, ENCODERS[enc], "error", check)
    assert on > 0 and (off > 0 or enc == "ideal")


@pytest.mark.parametrize("init", ["paper", "truth"])
@pytest.mark.parametrize("kind", ["fosmo", "sosmo"])
def test_matches_bisection_on_x1_to_tolerance(traj, kind, init):
    """Independent of the closed form: the textbook loop on x1_hat with the inclusion
    ``e + b|e|^(1/2) s + c s = v, s in Sgn(e)`` solved by bisection. Ideal angles;
    agreement within 1e-12 rad, 1e-11 rad/s and 1e-7 N (the unfiltered SOSMO force is
    a second difference of the angle over dt^2, so its rounding is ~1e-9 N here).
    With a quantised encoder the rounding differences of the two loops grow along the
    run (each step is Lipschitz, the closed loop only marginally stable), so that case is
    checked bit for bit above and not here."""
    gains, lane = {
        "fosmo": (_fosmo_gains(7), fosmo_implicit_lane),
        "sosmo": (_sosmo_gains(8), sosmo_implicit_lane),
    }[kind]
    atol = {"phi_hat": 1e-12, "omega_hat": 1e-11, "fx_hat": 1e-7}

    def check(got, want, key):
        np.testing.assert_allclose(got, want, rtol=0, atol=atol[key], err_msg=key)

    _compare(traj, gains, lane, init, None, "absolute", check)


def test_positive_lambda3_uses_sign_state(traj):
    """The force state q = sign(lambda3) x3_hat carries the sign of lambda3 under the
    real-valued multiplier too (a positive lambda3 is unstable: short run)."""
    g = smo.FOSMOGains(lambda1=6.0, lambda2=100.0, lambda3=[[-2000.0], [2000.0]])
    tr = traj.slice(0, 200)
    res = smo.observe(tr, g, record=[0, 1], scheme="implicit", metrics={"window_start": 0.1})
    U, f_hat = observer_model(tr)
    for b, l3 in enumerate((-2000.0, 2000.0)):
        _, _, fx = fosmo_implicit_lane(tr.phi[:, 0], f_hat[:, 0], U[0], tr.dt, 6.0, 100.0, l3)
        np.testing.assert_array_equal(res.history["fx_hat"][:, b, 0], fx)


# -- exact sliding on a constant force ---------------------------------------------------


def _run_core(core, tr, gains, x2_0):
    """The core alone over a whole trajectory (exact model, ideal angles, force 0 at the
    start): the stacked states (N, 3, 4, B), so the error row e is read directly."""
    U = -tr.radius / tr.inertia
    B = gains.n_settings
    p = core.prescale(gains, U, tr.dt, B)
    S = np.empty((tr.n, 3, 4, B))
    inp = np.empty((tr.n - 1, 2, 4, 1))
    inp[:, 0, :, 0] = -np.diff(tr.phi, axis=0)
    inp[:, 1, :, 0] = tr.dt * ((tr.drive_torque - tr.brake_torque) / tr.inertia)[:-1]
    S[0, 0] = 0.0
    S[0, 1] = np.asarray(x2_0)[:, None]
    S[0, 2] = core.start(p, np.zeros(4))
    steps(core, p, S, inp)
    return S, core.force(p, None, None, S[: tr.n, 2]).transpose(0, 2, 1)  # force (N, B, 4)


@pytest.fixture(scope="module")
def constant():
    return synthetic(
        "constant", duration=3.0, dt=1e-3, fx=[300.0, 300.0, -150.0, 50.0],
        omega0=[50.0, 20.0, 5.0, 1.0],
    )  # fmt: skip


def _sliding_from(e):
    """Per lane (4, B): first sample from which e is exactly 0 to the end (N if never)."""
    nz = e != 0.0
    last = nz.shape[0] - 1 - np.argmax(nz[::-1], axis=0)
    return np.where(nz.any(axis=0), last + 1, 0)


def test_fosmo_constant_force_slides_without_chattering(constant):
    """From the paper's start x2_hat(0) = 0 (lambda1 = 30 > |omega(0)| = 50 - reaching
    on FL), e reaches 0 and stays exactly 0; on the set the step is Euler of the
    averaged force loop (zeta = 1, omega_n = 25 rad/s), whose fixed point is x3_hat = Fx
    exactly: from 2 s the force is the truth within 1e-8 N and moves by < 1e-9 N per
    sample (no chattering at all; explicit Euler chatters by dt |lambda3| = 58 N)."""
    tr = constant
    U = -tr.radius / tr.inertia
    g = smo.FOSMOGains.from_damping(lambda1=30.0, lambda2=1500.0, zeta=1.0, U=U)
    S, fx_hat = _run_core(FOSMO_IMPLICIT, tr, g, np.zeros(4))
    k_s = _sliding_from(S[:, 0])
    assert k_s[0, 0] > 5 and np.all(k_s < 100), k_s  # FL has a reaching phase
    k2 = int(round(2.0 / tr.dt))
    err = fx_hat[k2:, 0] - tr.fx[k2:]
    assert np.abs(err).max() < 1e-8
    assert np.abs(np.diff(fx_hat[k2:, 0], axis=0)).max() < 1e-9
    # observe() gives the same numbers
    res = smo.observe(tr, g, record=[0], scheme="implicit")
    np.testing.assert_array_equal(res.history["fx_hat"], fx_hat)


def test_sosmo_constant_force_is_exact_once_sliding(constant):
    """Super-twisting, no filter (tau = 1e-9 s, a = 0): from x2_hat(0) = 0 the sliding set
    is reached in finite time, e stays exactly 0 after, and from the third sample on it
    the force -beta s / U is the truth to rounding: the angle's second difference over
    dt^2, |error| <= 4 eps max|phi| / (dt^2 |U|) (~4e-7 N on FL)."""
    tr = constant
    U = -tr.radius / tr.inertia
    g = smo.SOSMOGains(alpha=[[20.0], [5.0]], beta=[[300.0], [150.0]], tau=1e-9)
    p = sosmo_implicit.prescale(g, U, tr.dt, 2)
    np.testing.assert_array_equal(p.a, 0.0)
    np.testing.assert_array_equal(p.Bbt[1], g.broadcast()["beta"].T)  # (1 - a) beta = beta
    S, fx_hat = _run_core(SOSMO_IMPLICIT, tr, g, np.zeros(4))
    k_s = _sliding_from(S[:, 0])
    assert np.all(k_s > 0) and np.all(k_s < 2000), k_s  # finite-time reaching
    tol = 4 * EPS * np.abs(tr.phi).max(axis=0) / (tr.dt**2 * np.abs(U))
    for b in range(2):
        for w in range(4):
            k = k_s[w, b] + 2  # e = 0 at k - 2, k - 1, k: the third sample on the set
            err = np.abs(fx_hat[k:, b, w] - tr.fx[k:, w])
            assert err.max() <= tol[w], (b, w, err.max(), tol[w])
    res = smo.observe(tr, g, record=[0, 1], scheme="implicit")
    np.testing.assert_array_equal(res.history["fx_hat"], fx_hat)


# -- dt -> 0: implicit and explicit trajectories converge to each other --------------------

DTS = (1e-3, 5e-4, 2.5e-4, 1.25e-4)


def _differences(kind):
    """Max |euler - implicit| of x2_hat, force and x1_hat after 0.5 s, at the times of the
    coarsest grid, per dt in DTS. Smooth force (100 + 150 sin 2 pi t N) and a smooth
    brake torque; gains where both schemes converge."""
    out = []
    for dt in DTS:
        tr = synthetic(
            "sine", duration=2.0, dt=dt, fx=150.0, fx_offset=100.0, freq=1.0,
            brake_torque=lambda t: 5.0 * (1 + np.sin(np.pi * t)),
        )  # fmt: skip
        if kind == "fosmo":
            g = smo.FOSMOGains.from_damping(3.0, 150.0, 1.0, -tr.radius / tr.inertia)
        else:
            g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.02)
        h = {
            s: smo.observe(tr, g, record=[0], init="finite-difference", scheme=s).history
            for s in SCHEMES
        }
        k0, step = int(round(0.5 / dt)), int(round(DTS[0] / dt))
        out.append(
            [
                np.abs(h["euler"][k][k0::step, 0] - h["implicit"][k][k0::step, 0]).max()
                for k in ("omega_hat", "fx_hat", "phi_hat")
            ]
        )
    return np.array(out)  # (len(DTS), 3)


@pytest.mark.parametrize("kind, x1_order", [("fosmo", 1), ("sosmo", 2)])
def test_schemes_converge_to_each_other_as_dt_shrinks(kind, x1_order):
    """Measured (1 ms .. 0.125 ms): the x2_hat and force differences halve with dt
    (ratios 1.86-2.49, fitted slopes 1.09 / 1.10 FOSMO, 1.00 / 1.00 SOSMO: first order,
    both schemes are within O(dt) of the continuous observer, the explicit one by its
    chattering); the x1_hat difference halves for FOSMO (slope 1.00: its injection
    lambda1 sign e is O(1) and switches) and quarters for SOSMO (slope 2.00: its x1
    injection alpha |e|^(1/2) vanishes on the set)."""
    d = _differences(kind)
    ratios = d[:-1] / d[1:]
    assert np.all((ratios[:, :2] > 1.6) & (ratios[:, :2] < 2.8)), ratios
    lo, hi = {1: (1.8, 2.2), 2: (3.5, 4.7)}[x1_order]
    assert np.all((ratios[:, 2] > lo) & (ratios[:, 2] < hi)), ratios
    slope = np.polyfit(np.log(DTS), np.log(d), 1)[0]
    np.testing.assert_allclose(slope[:2], 1.0, atol=0.2)
    np.testing.assert_allclose(slope[2], x1_order, atol=0.15)


# -- the set-valued step: solves the inclusion, continuous at the boundary ---------------


def _one_step(core, gains, v, dt=1e-3):
    """One step from e = x2 = force = 0 with -dy = v and no input, each v its own lane
    (B = len(v)); returns (e_{k+1}, s) with s read back from the x2 injection."""
    v = np.asarray(v, dtype=float)
    B = v.size
    p = core.prescale(gains, np.full(4, -0.29 / 0.9), dt, B)
    S = np.zeros((2, 3, 4, B))
    inp = np.zeros((1, 2, 4, B))
    inp[0, 0] = v
    steps(core, p, S, inp)
    gain = dt * gains.broadcast(B)["lambda2" if core is FOSMO_IMPLICIT else "beta"].T
    return S[1, 0], -S[1, 1] / gain


def test_closed_form_solves_the_inclusion():
    """For v over 24 decades and both signs: SOSMO's e, s satisfy
    ``e + dt alpha |e|^(1/2) s + dt^2 beta s = v`` with ``s = sign e`` or ``e = 0,
    |s| <= 1``, and e equals the bisection solution to 1e-13 relative; FOSMO likewise
    with ``e + dt lambda1 s = v``."""
    rng = np.random.default_rng(11)
    v = rng.choice([-1.0, 1.0], 400) * 10.0 ** rng.uniform(-14, 10, 400)
    alpha, beta = rng.uniform(1, 50, (400, 1)), rng.uniform(10, 1000, (400, 1))
    lam1 = rng.uniform(0.5, 50, (400, 1))
    dt = 1e-3
    cases = [
        (SOSMO_IMPLICIT, smo.SOSMOGains(alpha, beta, 0.01), dt * dt * beta, dt * alpha),
        (FOSMO_IMPLICIT, smo.FOSMOGains(lam1, 100.0, -1000.0), dt * lam1, np.zeros_like(lam1)),
    ]
    for core, gains, c, b in cases:
        e, s = (x[0] for x in _one_step(core, gains, v))  # FL
        c, b = c[:, 0], b[:, 0]
        on = e == 0.0
        assert on.any() and (~on).any()
        assert np.all(np.abs(s[on]) <= 1.0)
        np.testing.assert_array_equal(s[~on], np.sign(e[~on]))
        np.testing.assert_allclose(s[on], v[on] / c[on], rtol=1e-14)
        resid = e + b * np.sqrt(np.abs(e)) * s + c * s - v
        assert np.all(np.abs(resid) <= 8 * EPS * np.abs(v)), np.abs(resid / v).max()
        bis = np.array([sgn_resolvent(vi, ci, bi)[0] for vi, ci, bi in zip(v, c, b)])
        np.testing.assert_allclose(e, bis, rtol=1e-13, atol=0)


@pytest.mark.parametrize("kind", ["fosmo", "sosmo"])
def test_boundary_is_continuous(kind):
    """At |v| = dt lambda1 (FOSMO) or dt^2 beta (SOSMO) both branches give e = 0 and
    s = sign v; at v = bound (1 +- eps_r) the step moves by O(|dv|):
    |e - 0| <= |dv| and |s - sign v| <= |dv| / bound (the Lipschitz constants)."""
    core, gains, bound = {
        "fosmo": (FOSMO_IMPLICIT, smo.FOSMOGains(2.0, 100.0, -1000.0), 1e-3 * 2.0),
        "sosmo": (SOSMO_IMPLICIT, smo.SOSMOGains(10.0, 200.0, 0.01), 1e-3 * (1e-3 * 200.0)),
    }[kind]
    rel = 10.0 ** -np.arange(1, 13)
    for sign in (1.0, -1.0):
        v = sign * bound * np.concatenate([[1.0], 1 + rel, 1 - rel])
        e, s = _one_step(core, gains, v)
        e, s = e[0], s[0]  # FL
        assert e[0] == 0.0 and s[0] == sign  # on the boundary: both branches agree
        dv = np.abs(v - v[0])
        assert np.all(np.abs(e) <= dv * (1 + 1e-12))
        assert np.all(np.abs(s - sign) <= dv / bound * (1 + 1e-9) + 2 * EPS)
        n = rel.size
        assert np.all(e[1 : n + 1] * sign > 0) and np.all(e[n + 1 :] == 0.0)  # outside / on


# -- diverged lanes, options ---------------------------------------------------------------


@pytest.fixture(scope="module")
def sine():
    return synthetic("sine", duration=1.5, dt=1e-3, fx=250.0, fx_offset=150.0, freq=1.0)


@pytest.mark.parametrize("kind", ["fosmo", "sosmo"])
def test_diverged_lane_is_frozen_and_isolated(sine, kind):
    """A crazy setting between two sane ones (FOSMO lambda2 = 1e9: the sliding loop's
    Euler step is unstable; SOSMO beta = 1e12: the deadbeat start sees omega(0)/dt):
    flagged, NaN history from the first bad sample, neighbours identical to running them
    alone."""
    if kind == "fosmo":
        g = smo.FOSMOGains(lambda1=3.0, lambda2=[[150.0], [1e9], [200.0]], lambda3=-4000.0)
        kw = {"init": "finite-difference", "chunk": 32}
    else:
        g = smo.SOSMOGains(
            alpha=[[20.0], [1e12], [20.0]], beta=[[300.0], [1e12], [300.0]],
            tau=[[0.05], [1e-9], [1e-9]],
        )  # fmt: skip
        kw = {"chunk": 16}
    res = smo.observe(sine, g, record=[0, 1], scheme="implicit", **kw)
    m = res.metrics
    assert m.loc[m.setting == 1, "diverged"].all()
    assert not m.loc[m.setting != 1, "diverged"].any()
    assert m.loc[m.setting == 1, "t_diverged"].max() < 0.01
    assert m.loc[m.setting == 1, ["chattering", "rmse_force"]].isna().all().all()
    assert np.isnan(res.history["fx_hat"][-1, 1]).all()
    assert np.isfinite(res.history["fx_hat"][:, 0]).all()
    alone = smo.observe(sine, g.take([0, 2]), scheme="implicit", **kw).metrics
    cols = ["t_conv", "converged", "chattering", "rmse_force", "rmse_omega"]
    sane = m[m.setting != 1].reset_index(drop=True)
    pd.testing.assert_frame_equal(sane[cols], alone[cols])


def test_frozen_lane_stays_finite():
    """freeze() leaves unit projection constants: a frozen lane keeps stepping with
    finite numbers and no injection (x2 only integrates dt f_hat)."""
    for core, g in (
        (FOSMO_IMPLICIT, smo.FOSMOGains(2.0, 100.0, -1000.0)),
        (SOSMO_IMPLICIT, smo.SOSMOGains(10.0, 200.0, 0.01)),
    ):
        p = core.prescale(g, np.full(4, -0.3), 1e-3, 2)
        p.freeze((np.array([0, 3]), np.array([1, 1])))
        S = np.zeros((51, 3, 4, 2))
        inp = np.zeros((50, 2, 4, 1))
        inp[:, 0] = -0.05
        inp[:, 1] = 1e-3 * 7.0
        steps(core, p, S, inp)
        assert np.isfinite(S).all()
        np.testing.assert_allclose(S[-1, 1, 0, 1], 50 * 7e-3, rtol=1e-12)
        assert np.all(S[:, 2, 0, 1] == 0.0) and np.all(S[:, 2, 3, 1] == 0.0)
        assert np.any(S[:, 2, 0, 0] != 0.0)  # the live lane is injected


def test_scheme_option(sine):
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=[[0.02], [1e-4]])
    with pytest.raises(InputError, match="unknown scheme 'rk4'; valid: euler, implicit"):
        smo.observe(sine, g, scheme="rk4")
    with pytest.raises(InputError, match=r"tau must be >= dt=0\.001 s under scheme 'euler'"):
        smo.observe(sine, g)
    res = smo.observe(sine, g, scheme="implicit")  # tau < dt is fine here
    assert res.options["scheme"] == "implicit" and not res.metrics["diverged"].any()
    assert SCHEMES == ("euler", "implicit")
    assert math.exp(-750.0) == 0.0 and -math.expm1(-750.0) == 1.0  # tau <= dt/750: no filter
