"""Wheel encoder: floor quantisation, seeded noise statistics, sample-and-hold, validation."""

import math

import numpy as np
import pytest
from reference import edge_timed_lane

from models import Trajectory
from models.encoder import ENCODERS, Encoder, edge_timed, encoder
from models.errors import InputError


def _angles(n=2000, dt=1e-3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    omega = rng.uniform(20.0, 80.0, 4)
    phi = np.outer(t, omega) + rng.normal(0.0, 0.01, (n, 4)).cumsum(axis=0)
    return t, phi


@pytest.mark.parametrize("cpr", [1, 48, 2048])
@pytest.mark.parametrize("random_phase", [True, False])
def test_quantisation_error_in_zero_to_one_count(cpr, random_phase):
    t, phi = _angles()
    enc = Encoder(counts_per_rev=cpr, random_phase=random_phase, seed=5)
    y = enc.measure(phi, t)
    q = 2 * math.pi / cpr
    err = phi - y
    assert err.min() >= -1e-12 and err.max() < q + 1e-12
    # readings sit on one lattice per wheel: differences are whole counts
    steps = np.diff(y, axis=0) / q
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    if not random_phase:
        np.testing.assert_allclose(y / q, np.round(y / q), atol=1e-6)
    # the mean error of a fine sweep is half a count
    if cpr == 48:
        np.testing.assert_allclose(err.mean(), q / 2, rtol=0.05)


def test_ideal_encoder_is_identity():
    t, phi = _angles()
    np.testing.assert_array_equal(encoder("ideal").measure(phi, t), phi)


def test_noise_statistics_and_seed():
    n = 20_000
    t, phi = _angles(n)
    sigma = 2e-3
    enc = Encoder(noise_std=sigma, seed=11)
    e = enc.measure(phi, t) - phi
    assert abs(e.mean()) < 4 * sigma / math.sqrt(e.size)
    np.testing.assert_allclose(e.std(), sigma, rtol=0.02)
    # white: lag-1 autocorrelation ~ 0 within 4 standard errors
    r1 = np.mean(e[1:] * e[:-1]) / e.var()
    assert abs(r1) < 4 / math.sqrt(e.size)
    np.testing.assert_array_equal(Encoder(noise_std=sigma, seed=11).measure(phi, t), phi + e)
    assert not np.allclose(Encoder(noise_std=sigma, seed=12).measure(phi, t), phi + e)


def test_sample_and_hold_at_integer_ratio():
    t, phi = _angles(1000, dt=1e-3)
    enc = Encoder(counts_per_rev=2048, rate=100.0, seed=1)
    y = enc.measure(phi, t)
    full = Encoder(counts_per_rev=2048, seed=1).measure(phi, t)
    k = np.arange(t.size)
    tick = k % 10 == 0
    np.testing.assert_array_equal(y[tick], full[tick])
    np.testing.assert_array_equal(y, full[(k // 10) * 10])  # held until the next tick
    changed = np.any(np.diff(y, axis=0) != 0, axis=1)
    assert not np.any(changed[~tick[1:]])


def test_sample_and_hold_at_non_integer_ratio():
    dt, rate = 1e-3, 300.0
    t, phi = _angles(1000, dt=dt)
    enc = Encoder(rate=rate)
    # independent tick rule: sample k is a tick if some m / rate lies in (t[k-1], t[k]]
    expect = np.zeros(t.size, dtype=bool)
    expect[0] = True
    for m in range(1, int(t[-1] * rate) + 1):
        expect[np.searchsorted(t, m / rate - 1e-12)] = True
    np.testing.assert_array_equal(enc.ticks(t), expect)
    y = enc.measure(phi, t)
    last = np.maximum.accumulate(np.where(expect, np.arange(t.size), 0))
    np.testing.assert_array_equal(y, phi[last])


def test_noise_is_held_too():
    t, phi = _angles(100)
    y = Encoder(noise_std=1e-3, rate=250.0, seed=2).measure(np.zeros_like(phi), t)
    assert np.all(y[1:4] == y[0]) and np.all(y[4] != y[0])


def test_apply_replaces_phi_and_records_meta():
    t, phi = _angles(200)
    z = np.zeros_like(phi)
    traj = Trajectory(
        t=t, phi=phi, omega=z, fx=z, fz=z + 3000, drive_torque=z, brake_torque=z,
        radius=0.29, inertia=0.9, vx=np.zeros(t.size), meta={"scenario": "x"},
    )  # fmt: skip
    enc = encoder("abs-48")
    out = enc.apply(traj)
    np.testing.assert_array_equal(out.phi, enc.measure(phi, t))
    np.testing.assert_array_equal(traj.phi, phi)  # the input is untouched
    np.testing.assert_array_equal(out.fx, traj.fx)
    assert out.meta["scenario"] == "x"
    assert out.meta["encoder"]["counts_per_rev"] == 48
    assert "encoder" not in traj.meta


def test_presets():
    assert encoder("abs-48").resolution == pytest.approx(2 * math.pi / 48)
    assert encoder("enc-2048").counts_per_rev == 2048
    assert encoder("ideal").resolution == 0.0
    with pytest.raises(InputError, match="unknown encoder 'x'; valid: " + ", ".join(ENCODERS)):
        encoder("x")


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"counts_per_rev": 0}, "counts_per_rev"),
        ({"counts_per_rev": 2.5}, "counts_per_rev"),
        ({"counts_per_rev": True}, "counts_per_rev"),
        ({"noise_std": -1e-3}, "noise_std"),
        ({"noise_std": float("nan")}, "noise_std"),
        ({"rate": 0.0}, "rate"),
        ({"rate": float("inf")}, "rate"),
        ({"seed": 1.5}, "seed"),
    ],
)
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(InputError) as exc:
        Encoder(**kwargs)
    msg = str(exc.value)
    assert msg.startswith(f"Encoder.{field} must be ") and msg.endswith(repr(kwargs[field]))


def test_bad_measure_inputs():
    t, phi = _angles(100)
    with pytest.raises(InputError, match=r"Encoder.rate must be <= the trajectory's sample rate"):
        Encoder(rate=2000.0).measure(phi, t)
    Encoder(rate=1000.0).measure(phi, t)  # exactly the sample rate is fine
    with pytest.raises(InputError, match=r"phi must have shape \(100, 4\)"):
        Encoder().measure(phi[:, :3], t)
    with pytest.raises(InputError, match="strictly increasing"):
        Encoder().measure(phi, t[::-1])


# -- edge timing (ABS units: a capture timer time-stamps each edge) --------------------

Q48 = 2 * math.pi / 48
F = 1e6


def _after_two_edges(y, phi, theta, q=Q48):
    """Samples after the second edge crossing (before it the rebuild is the floor count)."""
    c = np.floor((phi + theta) / q)
    crossings = np.cumsum(np.abs(np.diff(c, prepend=c[0])))
    return crossings >= 2


@pytest.mark.parametrize("omega", [20.0, 57.0, 80.0, 240.0])  # 240: ~1.8 edges per sample
def test_edge_timed_at_constant_speed_errs_less_than_two_timer_ticks_of_rotation(omega):
    t = np.arange(3000) * 1e-3
    rng = np.random.default_rng(int(omega))
    theta, phi0 = rng.uniform(0, Q48), rng.uniform(0, 10)
    phi = phi0 + omega * t
    y = edge_timed(phi, t, Q48, theta, F)
    ok = _after_two_edges(y, phi, theta)
    err = np.abs(y - phi)[ok]
    assert ok.mean() > 0.99 and err.max() <= 2 * omega / F + 1e-9
    # the counting sensor is off by up to a tooth on the same run
    assert np.abs(np.floor((phi + theta) / Q48) * Q48 - theta - phi).max() > 0.9 * Q48


@pytest.mark.parametrize("a", [50.0, 200.0])
def test_edge_timed_under_constant_deceleration_meets_its_bound(a):
    """phi = w0 t - a t^2 / 2: the last period gives the mean speed over the last tooth;
    the error bound of the module docstring, a tau (P + tau/2) + 2 w / f, plus the linear
    interpolation of the crossing between samples (a dt^2 / 8)."""
    dt, w0 = 1e-3, 80.0
    t = np.arange(int(0.9 * w0 / a / dt)) * dt  # stop before standstill
    phi = w0 * t - 0.5 * a * t**2
    theta = 0.3 * Q48
    y = edge_timed(phi, t, Q48, theta, F)
    ok = _after_two_edges(y, phi, theta)
    # exact edge times of the analytic angle: the last two before each sample
    m = np.arange(1, int((phi[-1] + theta) / Q48) + 1)
    te = (w0 - np.sqrt(w0**2 - 2 * a * (m * Q48 - theta))) / a
    last = np.searchsorted(te, t, side="right") - 1
    k = np.flatnonzero(ok & (last >= 1))
    tau = t[k] - te[last[k]]
    period = te[last[k]] - te[last[k] - 1]
    w = w0 - a * t[k]
    bound = a * tau * (period + tau / 2) + 2 * w0 / F + a * dt**2 / 8 * 2
    err = np.abs(y[k] - phi[k])
    assert (err <= bound + 1e-12).all(), float((err - bound).max())
    assert err.max() > 0.2 * bound.max()  # the bound is not vacuous: the lag is there
    assert (w > 0).all()


def test_edge_timed_equals_an_independent_scalar_rebuild_on_a_braking_car(simulated):
    tr = simulated("brake")
    for j, theta in enumerate([0.0, 0.01, 0.07, 0.12]):
        y = edge_timed(tr.phi[:, j], tr.t, Q48, theta, F)
        ref = edge_timed_lane(tr.phi[:, j].tolist(), tr.t.tolist(), Q48, theta, F)
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)
    # and its error is a few mrad where counting teeth errs by a tooth
    y = encoder("abs-48").measure(tr.phi, tr.t)
    e = y - tr.phi
    assert np.sqrt(np.mean((e - e.mean(axis=0)) ** 2)) < 3e-3


def test_edge_timed_handles_backward_rotation_and_reversals():
    """Forward, then backward: the rebuild stays inside the current tooth, holds the floor
    count after a reversal until two edges in the new direction, then extrapolates
    backwards with the same constant-speed bound."""
    t = np.arange(4000) * 1e-3
    w = 40.0
    phi = np.where(t < 2.0, w * t, w * 2.0 - w * (t - 2.0))  # reversal at t = 2 s
    theta = 0.05
    y = edge_timed(phi, t, Q48, theta, F)
    ref = edge_timed_lane(phi.tolist(), t.tolist(), Q48, theta, F)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)
    c = np.floor((phi + theta) / Q48)
    lo = c * Q48 - theta
    assert ((y >= lo - 1e-12) & (y <= lo + Q48 + 1e-12)).all()
    back = (t > 2.0 + 3 * Q48 / w) & (t < 3.9)  # two backward edges after the turn
    assert np.abs(y - phi)[back].max() <= 2 * w / F + 1e-9
    # between the first and the second backward edge: the floor count, not an
    # extrapolation in the old direction (before the first one the turn is not seen)
    down = np.flatnonzero(np.diff(c) < 0) + 1  # samples just after each backward edge
    turn = np.arange(down[0], down[1])
    assert turn.size >= 2
    np.testing.assert_array_equal(y[turn], lo[turn])


def test_edge_timed_sensor_validation_and_presets():
    assert encoder("abs-48").timer_rate == 1e6 and encoder("abs-48-count").timer_rate is None
    with pytest.raises(InputError, match="Encoder.timer_rate needs counts_per_rev"):
        Encoder(timer_rate=1e6)
    with pytest.raises(InputError, match=r"Encoder\.timer_rate must be .*\[1000, 1e\+09\]"):
        Encoder(counts_per_rev=48, timer_rate=10.0)
