"""Wheel encoder: floor quantisation, seeded noise statistics, sample-and-hold, validation."""

import math

import numpy as np
import pytest

from models import Trajectory
from models.encoder import ENCODERS, Encoder, encoder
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
