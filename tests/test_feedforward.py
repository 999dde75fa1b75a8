"""The feedforward form of every observer (``observe(..., form="feedforward")``):
``F_hat = F_qs + d_hat`` with ``F_qs = (Cm - T) / r_hat`` and the model's input 0.

Checked against the torque-only estimate (every injection at zero: the form *is* it, bit
for bit), against the scalar reference loops of ``tests/reference.py`` run with
``f_hat = 0`` and ``F_qs`` added (bit for bit), against the textbook loop written from
the equations (to a tolerance), and between the two backends (bit for bit).
"""

import math
import sys

import numpy as np
import pytest
from reference import fosmo_lane, kalman_gain, kalman_lane, observer_model, sosmo_lane

import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo import presets, registry
from smo.metrics import evaluate
from smo.quasi_static import quasi_static

observe_mod = sys.modules["smo.observe"]  # the module (smo.observe is the function)
FF = [e for e in registry.ESTIMATORS if e.feedforward]
BACKENDS = ["numpy", "numba"]  # numba is a dependency (pyproject)
MISMATCH = {"radius": 1.02, "inertia": 0.95}


@pytest.fixture(scope="module")
def traj():
    """A wheel whose speed moves (a 3 Hz force against a constant drive torque): the
    torque-only estimate misses ``J omega_dot / r`` by a visible margin."""
    return synthetic(
        "sine", duration=1.2, dt=1e-3, fx=600.0, fx_offset=200.0, freq=3.0,
        drive_torque=[180.0, 150.0, 40.0, 0.0], brake_torque=[0.0, 0.0, 0.0, 60.0],
        radius=0.31, inertia=1.1,
    )  # fmt: skip


@pytest.fixture
def zero_injection(monkeypatch):
    """Every lane of every observe() call frozen from the start: ``freeze`` (what a
    diverged lane gets) zeroes every injection gain, so the force state holds its start."""
    real = observe_mod.prescaled

    def frozen(*args, **kw):
        p = real(*args, **kw)
        w, b = np.meshgrid(np.arange(4), np.arange(args[-1]), indexing="ij")
        p.freeze((w.ravel(), b.ravel()))
        return p

    monkeypatch.setattr(observe_mod, "prescaled", frozen)


def test_every_binding_has_a_feedforward_twin():
    plain = [e for e in registry.ESTIMATORS if not e.feedforward]
    assert [(e.kind, e.scheme) for e in plain] == [(e.kind, e.scheme) for e in FF]
    assert len(FF) == len(registry.BINDINGS) == len(plain)
    for e in FF:
        assert e.name.endswith("-ff") and registry.by_name(e.name) is e
        assert e is registry.estimator(e.kind, e.scheme, "feedforward")
        # one axis: the same laws, parameters and presets as the plain entry
        p = e.plain
        assert p is registry.estimator(e.kind, e.scheme) and p.form == "plain"
        assert (e.step, e.force, e.params, e.prescale) == (p.step, p.force, p.params, p.prescale)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", [e.name for e in FF])
def test_with_every_injection_at_zero_it_is_the_torque_only_estimate(
    name, backend, traj, zero_injection
):
    """``freeze`` (what a diverged lane gets) zeroes every injection gain of a lane: the
    force state then holds its start, ``d_hat = 0``, and ``F_hat`` is ``F_qs`` exactly; the
    metrics are those of the torque-only estimate."""
    e = registry.by_name(name)
    g = presets.load(e.warmup).gains_for(traj)
    res = smo.observe(
        traj, g, scheme=e.scheme, form="feedforward", record=[0], backend=backend,
        mismatch=MISMATCH, init="ls-slope",
    )  # fmt: skip
    f_qs = quasi_static(traj, mismatch=MISMATCH)
    assert np.array_equal(res.history["fx_hat"][:, 0, :], f_qs)
    want = evaluate(traj, f_qs)
    got = res.metrics
    for col in ("nrmse_force", "chattering", "t_settle", "rmse_force"):
        if col in want and col in got:
            np.testing.assert_allclose(got[col].to_numpy(), want[col].to_numpy(), rtol=1e-9)
    # and the torque-only estimate is not the truth here: the check has something to see
    assert np.max(np.abs(f_qs - traj.fx)) > 20.0


def _ff_run(traj, gains, scheme="euler", backend="numpy"):
    return smo.observe(
        traj, gains, scheme=scheme, form="feedforward", record=[0], backend=backend,
        mismatch=MISMATCH,
    )  # fmt: skip


@pytest.mark.parametrize("backend", BACKENDS)
def test_fosmo_feedforward_against_the_reference_loop(traj, backend):
    """FOSMO: ``x2' = U d_hat - lambda2 sign e``, ``d' = -lambda3 sign e``: the reference
    loop with ``f_hat = 0``, plus ``F_qs``, bit for bit; the textbook loop to 1 N."""
    g = smo.FOSMOGains(lambda1=1.5, lambda2=60.0, lambda3=[-2e3, -2e3, -1.5e3, -1.5e3])
    res = _ff_run(traj, g, backend=backend)
    U, _ = observer_model(traj, MISMATCH["radius"], MISMATCH["inertia"])
    f_qs = quasi_static(traj, mismatch=MISMATCH)
    gb = g.broadcast(1)
    zero = np.zeros(traj.t.size)
    for w in range(4):
        args = (traj.phi[:, w], zero, U[w], traj.dt, gb["lambda1"][0, w], gb["lambda2"][0, w])
        _, om, d = fosmo_lane(*args, gb["lambda3"][0, w])
        assert np.array_equal(res.history["fx_hat"][:, 0, w], f_qs[:, w] + d)
        assert np.array_equal(res.history["omega_hat"][:, 0, w], om)
        # the textbook loop, its own rounding: the same estimate to a newton
        _, _, d_abs = fosmo_lane(*args, gb["lambda3"][0, w], form="absolute")
        assert np.max(np.abs(f_qs[:, w] + d_abs - res.history["fx_hat"][:, 0, w])) < 1.0


@pytest.mark.parametrize("scheme", ["euler", "implicit"])
def test_sosmo_feedforward_against_the_reference_loop(traj, scheme):
    """SOSMO: ``x2' = z2``, ``F_hat = F_qs + LPF(z2) / U``."""
    from reference import sosmo_implicit_lane

    g = smo.SOSMOGains(alpha=3.0, beta=300.0, tau=0.01)
    res = _ff_run(traj, g, scheme)
    U, _ = observer_model(traj, MISMATCH["radius"], MISMATCH["inertia"])
    f_qs = quasi_static(traj, mismatch=MISMATCH)
    lane = sosmo_lane if scheme == "euler" else sosmo_implicit_lane
    zero = np.zeros(traj.t.size)
    for w in range(4):
        _, om, d = lane(traj.phi[:, w], zero, U[w], traj.dt, 3.0, 300.0, 0.01)
        assert np.array_equal(res.history["fx_hat"][:, 0, w], f_qs[:, w] + d)
        assert np.array_equal(res.history["omega_hat"][:, 0, w], om)


def test_kalman_feedforward_is_the_filter_on_phi_omega_d(traj):
    """Kalman: state ``[phi, omega, d]``, ``omega' = U d``, ``d' = w``: the reference
    predictor with ``f_hat = 0``, bit for bit; and ``q -> 0`` tends to ``F_qs``."""
    U, _ = observer_model(traj, MISMATCH["radius"], MISMATCH["inertia"])
    f_qs = quasi_static(traj, mismatch=MISMATCH)
    zero = np.zeros(traj.t.size)
    g = smo.KalmanGains(q=1e6, r=1e-8)
    res = _ff_run(traj, g)
    for w in range(4):
        _, L, _ = kalman_gain(U[w], traj.dt, 1e6, 1e-8)
        _, om, d = kalman_lane(traj.phi[:, w], zero, U[w], traj.dt, L)
        np.testing.assert_allclose(res.history["fx_hat"][:, 0, w], f_qs[:, w] + d, atol=1e-6)
    # q -> 0: the force-noise intensity vanishes and d_hat stays at its start, 0: the
    # estimate tends to the torque-only one, monotonically
    dev = []
    for q in (1e4, 1.0, 1e-4, 1e-8):
        run = smo.observe(
            traj, smo.KalmanGains(q=q, r=1e-6), form="feedforward", record=[0],
            mismatch=MISMATCH, init="ls-slope",
        )  # fmt: skip
        dev.append(np.sqrt(np.mean((run.history["fx_hat"][:, 0] - f_qs) ** 2)))
    assert all(a > b for a, b in zip(dev, dev[1:])) and dev[-1] < 0.1 * dev[0], dev


@pytest.mark.parametrize("name", [e.name for e in FF])
def test_the_backends_agree_bit_for_bit(name, traj):
    e = registry.by_name(name)
    g = presets.load(e.warmup).gains_for(traj)
    g = type(g).concat([g, g])
    runs = [
        smo.observe(
            traj, g, scheme=e.scheme, form="feedforward", record=[0, 1], backend=b,
            mismatch=MISMATCH, init="ls-slope",
        )
        for b in ("numpy", "numba")
    ]  # fmt: skip
    for key in runs[0].history:
        assert np.array_equal(runs[0].history[key], runs[1].history[key], equal_nan=True), key
    a, b = (r.metrics.select_dtypes("number").to_numpy() for r in runs)
    np.testing.assert_allclose(a, b, rtol=1e-12)  # sums reduced in another order


def test_the_plain_form_is_unchanged_by_the_axis(traj):
    """The plain form adds a zero force: its estimate is the force state itself."""
    g = smo.SOSMOGains(alpha=3.0, beta=900.0, tau=0.01)
    res = smo.observe(traj, g, record=[0], mismatch=MISMATCH)
    U, f_hat = observer_model(traj, MISMATCH["radius"], MISMATCH["inertia"])
    for w in range(4):
        _, _, fx = sosmo_lane(traj.phi[:, w], f_hat[:, w], U[w], traj.dt, 3.0, 900.0, 0.01)
        assert np.array_equal(res.history["fx_hat"][:, 0, w], fx)
    assert res.options["form"] == "plain"


def test_feedforward_needs_less_injection_than_the_plain_form():
    """The point of the form: the injection covers ``|omega_dot|``, not ``r |Fx| / J``.
    With beta between the two (above max|omega_dot|, below max|U Fx|) the feedforward
    SOSMO keeps sliding and tracks the force; the plain one cannot reach it."""
    t = np.arange(1201) * 1e-3
    traj = synthetic(
        "sine", duration=1.2, dt=1e-3, fx=500.0, fx_offset=300.0, freq=2.0, radius=0.31,
        inertia=1.1, brake_torque=(20.0 * (1 + np.sin(2 * np.pi * 3 * t)))[:, None] * np.ones(4),
    )  # fmt: skip
    U = -traj.radius * MISMATCH["radius"] / (traj.inertia * MISMATCH["inertia"])
    wdot = np.max(np.abs(np.diff(traj.omega, axis=0) / traj.dt))
    phi = np.max(np.abs(U * traj.fx))
    beta = math.sqrt(wdot * phi)  # between the two
    assert 2 * wdot < beta < phi / 2
    g = smo.SOSMOGains(alpha=3.0, beta=beta, tau=0.01)
    kw = dict(scheme="implicit", mismatch=MISMATCH, init="ls-slope")
    ff = smo.observe(traj, g, form="feedforward", **kw)
    plain = smo.observe(traj, g, **kw)
    assert ff.metrics["nrmse_force"].max() < 5.0 < plain.metrics["nrmse_force"].min()


def test_bad_form_is_one_clear_error(traj):
    with pytest.raises(InputError, match="unknown form 'ff'; valid: plain, feedforward"):
        smo.observe(traj, smo.SOSMOGains(alpha=3.0, beta=300.0, tau=0.01), form="ff")


@pytest.mark.parametrize("backend", BACKENDS)
def test_on_the_car_the_zero_injection_form_is_the_torque_only_estimate(
    simulated, backend, zero_injection
):
    """On the MuJoCo car (rolling resistance on the wheel, the observers' nominal moment
    near standstill set by the measured speed) and through a 2048-count encoder: the
    feedforward form's F_qs is the torque-only estimate of the same measurement."""
    from models.encoder import encoder

    traj = simulated("brake")
    enc = encoder("enc-2048")
    g = smo.SOSMOGains(alpha=3.0, beta=300.0, tau=0.01)
    res = smo.observe(
        traj, g, scheme="implicit", form="feedforward", encoder=enc, record=[0],
        backend=backend, mismatch=MISMATCH,
    )  # fmt: skip
    f_qs = quasi_static(traj, mismatch=MISMATCH, phi=enc.apply(traj).phi)
    assert np.array_equal(res.history["fx_hat"][:, 0, :], f_qs)
