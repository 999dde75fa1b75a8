"""SOSMO (eqs. 21-22, 32): batched path vs the scalar reference, convergence, Levant."""

import numpy as np
import pytest
from reference import observer_model, sosmo_lane

import smo
from models.synthetic import synthetic
from models.trajectory import Trajectory


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.0, dt=1e-3, fx=300.0, fx_offset=100.0, freq=2.0)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_matches_reference_bit_for_bit(traj, backend):
    rng = np.random.default_rng(3)
    g = smo.SOSMOGains(
        alpha=rng.uniform(5, 20, (3, 4)),
        beta=rng.uniform(150, 300, (3, 1)),
        tau=rng.uniform(0.005, 0.05, (3, 4)),
    )
    res = smo.observe(traj, g, record=[2, 0], backend=backend)
    U, f_hat = observer_model(traj)
    gb = g.broadcast()
    for r, b in enumerate((2, 0)):
        for w in range(4):
            ref = sosmo_lane(
                traj.phi[:, w], f_hat[:, w], U[w], traj.dt,
                gb["alpha"][b, w], gb["beta"][b, w], gb["tau"][b, w],
            )  # fmt: skip
            for key, v in zip(("phi_hat", "omega_hat", "fx_hat"), ref):
                np.testing.assert_array_equal(res.history[key][:, r, w], v, err_msg=key)


def test_low_passed_force_matches_textbook_euler(traj):
    """Textbook x1_hat form and ``zbar += (1-a)(z2 - zbar)``: the low-passed force
    agrees within 1e-6 N and omega_hat within 1e-9 rad/s."""
    g = smo.SOSMOGains(alpha=12.0, beta=250.0, tau=0.02)
    res = smo.observe(traj, g, record=[0])
    U, f_hat = observer_model(traj)
    for w in range(4):
        _, om, fx = sosmo_lane(
            traj.phi[:, w], f_hat[:, w], U[w], traj.dt, 12.0, 250.0, 0.02, form="absolute"
        )
        np.testing.assert_allclose(res.history["fx_hat"][:, 0, w], fx, rtol=0, atol=1e-6)
        np.testing.assert_allclose(res.history["omega_hat"][:, 0, w], om, rtol=0, atol=1e-9)


def test_constant_force_converges_into_band():
    """beta above r|Fx|/J (~97 rad/s^2 for 300 N): the filtered injection settles to U Fx.

    (tau = 0.05 s: with beta = 300 the injection switches +-300 rad/s^2, i.e. +-930 N
    in force units, and a 0.02 s filter leaves more than the 50 N band of ripple.)"""
    tr = synthetic("constant", duration=3.0, dt=1e-3, fx=[300.0, 300.0, -150.0, 50.0])
    g = smo.SOSMOGains(alpha=[[20.0], [40.0]], beta=300.0, tau=0.05)
    res = smo.observe(tr, g, record=[0, 1])
    m = res.metrics
    assert m["converged"].all() and not m["diverged"].any()
    assert (m["t_conv"] < 1.5).all()
    tail = res.history["fx_hat"][2000:] - tr.fx[2000:, None, :]
    assert np.all(np.abs(tail.mean(axis=0)) < 5.0)


def _smooth_angle(dt, duration=2.0, omega0=40.0, A=0.5, f=1.5):
    """phi = omega0 t + A sin(2 pi f t): no inputs, only a smooth angle to differentiate."""
    t = np.arange(int(round(duration / dt)) + 1) * dt
    w = 2 * np.pi * f
    phi = omega0 * t + A * np.sin(w * t)
    omega = omega0 + A * w * np.cos(w * t)
    z = np.zeros((t.size, 4))
    return Trajectory(
        t=t, phi=np.repeat(phi[:, None], 4, 1), omega=np.repeat(omega[:, None], 4, 1),
        fx=z, fz=z + 3000.0, drive_torque=z, brake_torque=z, radius=0.3, inertia=1.0,
        vx=0.3 * omega,
    ), A * w**2  # fmt: skip


def test_differentiator_error_is_first_order_in_dt():
    """Levant: sampled with step dt, the super-twisting differentiator (alpha = 1.5 sqrt(L),
    beta = 1.1 L, no input: f_hat = 0) has |x2 error| <= mu1 L dt and |x1 error| <=
    mu0 L dt^2. Halving dt must halve the velocity error (ratio 1.5..2.7) and quarter the
    angle error (ratio 2.8..5.5); mu1 < 5 here."""
    v_err, p_err = [], []
    for dt in (4e-3, 2e-3, 1e-3):
        tr, L = _smooth_angle(dt)
        L *= 1.5  # bound of |phi''| with margin
        g = smo.SOSMOGains(alpha=1.5 * np.sqrt(L), beta=1.1 * L, tau=0.01)
        res = smo.observe(tr, g, record=[0], init="truth")
        k0 = int(round(0.5 / dt))  # after the finite-time transient
        h = res.history
        v_err.append(np.max(np.abs(h["omega_hat"][k0:, 0, 0] - tr.omega[k0:, 0])))
        p_err.append(np.max(np.abs(h["phi_hat"][k0:, 0, 0] - tr.phi[k0:, 0])))
        assert v_err[-1] < 5 * L * dt
    for i in range(2):
        assert 1.5 < v_err[i] / v_err[i + 1] < 2.7, v_err
        assert 2.8 < p_err[i] / p_err[i + 1] < 5.5, p_err


def test_mismatched_radius_scales_force_estimate():
    """Only z2 carries the force: with r_hat = 1.05 r (J exact, no torques) the estimate
    converges to Fx U / U_hat = Fx / 1.05."""
    tr = synthetic("constant", duration=2.0, dt=1e-3, fx=60.0, drive_torque=0.0)
    g = smo.SOSMOGains(alpha=10.0, beta=200.0, tau=0.02)
    res = smo.observe(tr, g, record=[0], mismatch={"radius": 1.05})
    est = res.history["fx_hat"][1000:, 0].mean(axis=0)
    np.testing.assert_allclose(est, 60.0 / 1.05, rtol=0, atol=0.5)
