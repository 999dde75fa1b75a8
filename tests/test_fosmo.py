"""FOSMO (paper eq. 10): batched path vs the scalar reference loop, and convergence."""

import numpy as np
import pytest
from reference import fosmo_lane, observer_model

import smo
from models.synthetic import synthetic
from smo import fosmo


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.0, dt=1e-3, fx=300.0, fx_offset=100.0, freq=2.0)


def _gains(seed=1):
    rng = np.random.default_rng(seed)
    return smo.FOSMOGains(
        lambda1=rng.uniform(2, 6, (3, 4)),
        lambda2=rng.uniform(50, 200, (3, 1)),
        lambda3=-rng.uniform(500, 5000, (3, 4)),
    )


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_matches_reference_bit_for_bit(traj, backend):
    """Same arithmetic (error state, dt-prescaled gains, op order): identical bits."""
    g = _gains()
    res = smo.observe(traj, g, record=[0, 1, 2], init="finite-difference", backend=backend)
    U, f_hat = observer_model(traj)
    gb = g.broadcast()
    for b in range(3):
        for w in range(4):
            x2_0 = (traj.phi[1, w] - traj.phi[0, w]) / traj.dt
            ref = fosmo_lane(
                traj.phi[:, w], f_hat[:, w], U[w], traj.dt,
                gb["lambda1"][b, w], gb["lambda2"][b, w], gb["lambda3"][b, w], x2_0=x2_0,
            )  # fmt: skip
            for key, r in zip(("phi_hat", "omega_hat", "fx_hat"), ref):
                np.testing.assert_array_equal(res.history[key][:, b, w], r, err_msg=key)


def test_matches_textbook_euler_to_tolerance(traj):
    """Textbook x1_hat form: different rounding, same discrete observer.

    Tolerance: omega_hat within 1e-9 rad/s and the force within 1e-6 N over the run
    (no sign decision flips on this trajectory; a flip would show as a2 = dt lambda2).
    """
    g = _gains(2)
    res = smo.observe(traj, g, record=[1])
    U, f_hat = observer_model(traj)
    gb = g.broadcast()
    for w in range(4):
        _, om, fx = fosmo_lane(
            traj.phi[:, w], f_hat[:, w], U[w], traj.dt,
            gb["lambda1"][1, w], gb["lambda2"][1, w], gb["lambda3"][1, w], form="absolute",
        )  # fmt: skip
        np.testing.assert_allclose(res.history["omega_hat"][:, 0, w], om, rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.history["fx_hat"][:, 0, w], fx, rtol=0, atol=1e-6)


def test_positive_lambda3_uses_sign_state(traj):
    """copysign keeps only magnitudes: a positive lambda3 must still enter with its sign."""
    g = smo.FOSMOGains(lambda1=3.0, lambda2=100.0, lambda3=[[-2000.0], [2000.0]])
    res = smo.observe(traj.slice(0, 600), g, record=[0, 1], metrics={"window_start": 0.1})
    U, f_hat = observer_model(traj)
    for b, l3 in enumerate((-2000.0, 2000.0)):
        _, _, fx = fosmo_lane(traj.phi[:600, 0], f_hat[:600, 0], U[0], traj.dt, 3.0, 100.0, l3)
        np.testing.assert_array_equal(res.history["fx_hat"][:, b, 0], fx)


def test_constant_force_converges_into_band():
    """Known constant force: with lambda3 from the damping rule the estimate settles
    inside the 50 N band and stays there (t_conv < 1 s); mean error small."""
    tr = synthetic("constant", duration=3.0, dt=1e-3, fx=[300.0, 300.0, -150.0, 50.0])
    U = -tr.radius / tr.inertia
    g = smo.FOSMOGains.from_damping(lambda1=3.0, lambda2=150.0, zeta=[[1.0], [2.0]], U=U)
    res = smo.observe(tr, g, init="finite-difference", record=[0, 1])
    m = res.metrics
    assert m["converged"].all() and not m["diverged"].any()
    assert (m["t_conv"] < 1.0).all()
    tail = res.history["fx_hat"][2000:] - tr.fx[2000:, None, :]
    assert np.all(np.abs(tail.mean(axis=0)) < 5.0)  # N, averaged chattering
    assert np.all(m["rmse_force"] < 50.0)


def test_prescale_shapes_and_values():
    g = smo.FOSMOGains(lambda1=[1.0, 2.0, 3.0, 4.0], lambda2=[[10.0], [20.0]], lambda3=-5.0)
    U = -np.array([0.3, 0.3, 0.29, 0.29]) / 0.9
    p = fosmo.prescale(g, U, 1e-3, 2)
    assert p.A.shape == (3, 4, 2) and p.K.shape == (2, 4, 2)
    np.testing.assert_array_equal(p.A[0, :, 1], 1e-3 * np.array([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_array_equal(p.A[1, 0], [1e-3 * 10.0, 1e-3 * 20.0])
    np.testing.assert_array_equal(p.A[2], 5e-3)
    np.testing.assert_array_equal(p.sigma, -1.0)
    np.testing.assert_array_equal(p.K[1, :, 0], -(1e-3 * U))
