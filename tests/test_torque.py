"""models.torque: each torque class's error statistics against its definition.

The truth here is synthetic (``models.synthetic``): a brake step on a wheel with no tire
force, so the brake work is the wheel's kinetic energy lost, known without the model.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from models.torque import TORQUES, TorqueModel, lag, measured, torque

SEEDS = range(300)
T_STEP = 0.2  # s, the brake step's time


def brake_step(level: float = 600.0, duration: float = 1.0, omega0: float = 80.0):
    """Brake torque ``level`` [N m] on every wheel from ``T_STEP`` on, no tire force, a
    drive-torque step of the same size on the front wheels at the same time."""
    t = np.arange(int(round(duration / 1e-3)) + 1) * 1e-3
    on = (t >= T_STEP)[:, None] * np.ones(4)
    return synthetic(
        "constant",
        duration=duration,
        fx=0.0,
        omega0=omega0,
        drive_torque=on * level * np.array([1.0, 1.0, 0.0, 0.0]),
        brake_torque=on * level,
    )


def quiet(name: str, **changes) -> TorqueModel:
    """The class ``name`` without noise (and with ``changes``), to look at one error."""
    return dataclasses.replace(TORQUES[name], brake_noise=0.0, **changes)


def test_exact_is_the_truth_bit_for_bit():
    tr = brake_step()
    for model in (TORQUES["exact"], None):
        drive, brake = measured(tr, model)
        assert np.array_equal(drive, tr.drive_torque) and np.array_equal(brake, tr.brake_torque)


@pytest.mark.parametrize("name, brake, drive", [("production", 0.20, 0.08), ("ev", 0.20, 0.03)])
def test_gains_lie_in_their_bounds_and_fill_them(name, brake, drive):
    draws = [dataclasses.replace(TORQUES[name], seed=s).draw() for s in SEEDS]
    gb = np.array([d.brake_gain for d in draws])  # (S, 4): each caliper its own pads
    gd = np.array([d.drive_gain for d in draws])
    assert np.all(np.abs(gb - 1) <= brake) and np.all(np.abs(gd - 1) <= drive)
    # uniform: the extremes come within 2 % of the bounds in 1200 draws, the mean is 1
    assert gb.min() < 1 - 0.98 * brake and gb.max() > 1 + 0.98 * brake
    assert abs(gb.mean() - 1) < 4 * brake / np.sqrt(3 * gb.size)
    assert np.all(gd == gd[:, :1])  # one engine or motor for the car
    assert len(np.unique(gb[:, 0])) == len(SEEDS)  # drawn per case
    assert np.all(np.ptp(gb, axis=1) > 0)  # and per wheel


def test_brake_and_drive_lags_are_first_order_step_responses():
    tr = brake_step()
    k0 = int(round(T_STEP / 1e-3))
    tk = tr.t[k0:] - tr.t[k0]
    taus_b, taus_d = [], []
    for s in range(20):
        model = quiet("production", brake_drift=0.0, deadband=0.0, seed=s)
        d = model.draw()
        drive, brake = model.measure(tr)
        for y, u, g, tau, out in (
            (brake, tr.brake_torque, d.brake_gain, d.brake_tau, taus_b),
            (drive, tr.drive_torque, d.drive_gain, d.drive_tau, taus_d),
        ):
            for j in range(4):
                if u[-1, j] == 0:
                    assert np.all(y[:, j] == 0)
                    continue
                # analytic: 1 - exp(-(t - t0)/tau), exact at the samples under the hold
                step = y[k0:, j] / (g[j] * u[-1, j])
                want = np.r_[0.0, 1 - np.exp(-tk[1:] / tau[j])]
                np.testing.assert_allclose(step, want, atol=1e-12)
                # the time constant read off the response: the first sample past 63.2 %
                k63 = int(np.argmax(step >= 1 - np.exp(-1)))
                out.append(tk[k63])
    taus_b, taus_d = np.array(taus_b), np.array(taus_d)
    assert taus_b.min() >= 0.010 and taus_b.max() <= 0.031  # 10-30 ms, +1 sample
    assert taus_b.max() - taus_b.min() > 0.012  # spread over the range
    assert taus_d.min() >= 0.020 and taus_d.max() <= 0.061


def test_pressure_noise_has_its_variance_and_is_white():
    tr = brake_step(level=800.0, duration=3.0, omega0=200.0)
    on = tr.brake_torque > 0
    sigma = TORQUES["production"].brake_noise
    res = []
    for s in range(4):
        noisy = dataclasses.replace(TORQUES["production"], seed=s)
        _, b = noisy.measure(tr)
        _, b0 = dataclasses.replace(noisy, brake_noise=0.0).measure(tr)
        assert np.all(b[~on] == 0) and np.all(b >= 0)  # released: read as zero
        res.append((b - b0)[on])
    n = np.concatenate(res)
    # chi-square: the sample variance of n draws lies within 5 sigma of sigma^2
    assert abs(n.var() / sigma**2 - 1) < 5 * np.sqrt(2 / n.size)
    assert abs(n.mean()) < 5 * sigma / np.sqrt(n.size)
    r1 = np.corrcoef(res[0][:-1], res[0][1:])[0, 1]
    assert abs(r1) < 5 / np.sqrt(res[0].size)


def test_drift_follows_the_discs_heating_within_its_bounds():
    tr = brake_step(level=50.0, duration=2.0, omega0=150.0)  # the wheels keep rolling
    model = TORQUES["production"]
    # the brake work is the kinetic energy the wheel lost (no tire force, no drive on
    # the rear wheels); the front ones are also driven, so only RL, RR are checked
    heat = model.disc_heating(tr)
    lost = 0.5 * tr.inertia * (tr.omega[0] ** 2 - tr.omega**2)
    c = np.array(model.heat_capacity)[[0, 0, 1, 1]]
    np.testing.assert_allclose(heat[-1, 2:], (lost / c)[-1, 2:], rtol=2e-3)
    assert np.all(np.diff(heat, axis=0) >= 0)  # heats only
    drift = []
    for s in SEEDS:
        m = quiet("production", brake_lag=(0.0, 0.0), deadband=0.0, seed=s)
        d = m.draw()
        _, b = m.measure(tr)
        ratio = b[-1] / (d.brake_gain * tr.brake_torque[-1]) - 1  # the drift at the end
        bound = model.brake_drift * heat[-1]
        assert np.all(np.abs(ratio) <= bound * (1 + 1e-9))
        drift.append(ratio / bound)
    drift = np.array(drift)
    assert drift.min() < -0.95 and drift.max() > 0.95  # kappa fills [-kappa, kappa]


def test_seeds_repeat_and_differ():
    tr = brake_step()
    a = dataclasses.replace(TORQUES["production"], seed=3).measure(tr)
    b = dataclasses.replace(TORQUES["production"], seed=3).measure(tr)
    c = dataclasses.replace(TORQUES["production"], seed=4).measure(tr)
    assert np.array_equal(a[1], b[1]) and not np.array_equal(a[1], c[1])


def test_lag_of_a_constant_is_the_constant():
    u = np.full((50, 4), 7.0)
    assert np.array_equal(lag(u, np.array([0.0, 0.01, 0.02, 1.0]), 1e-3), u)


def test_bad_classes_and_values_name_what_is_valid():
    valid = "valid: exact, production, ev"
    with pytest.raises(InputError, match=f"unknown torque class 'abs'; {valid}"):
        torque("abs")
    with pytest.raises(InputError, match=r"brake_gain must be a number in \[0, 1\)"):
        TorqueModel(brake_gain=1.0)
    with pytest.raises(InputError, match=r"brake_lag\[1\]"):
        TorqueModel(brake_lag=(0.03, 0.01))
    with pytest.raises(InputError, match="measure"):
        measured(brake_step(), object())
