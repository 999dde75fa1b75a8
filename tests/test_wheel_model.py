"""The observers' nominal wheel model (smo.wheel_model) against the wheel's physics.

With rolling resistance on the wheel the spin law is J dω/dt = Cm - T - r Fx - M_rr with
M_rr = f_rr Fz r (rolling, models.tire.rolling_moment). The model subtracts M_rr_hat =
f_rr Fz_static r, the static load of the nominal car, so every wheel-balance estimate
misses only f_rr (Fz - Fz_static) of it: the load transfer. Without the nominal moment
(Mismatch.rolling = 0) the miss is the whole f_rr Fz (29-42 N on this car).
"""

from __future__ import annotations

import numpy as np
import pytest

import smo
from models.car import GRAVITY, CarParams, static_loads
from models.errors import InputError
from models.scenarios import Scenario, SpeedPhase
from models.synthetic import synthetic
from smo import presets
from smo.quasi_static import quasi_static
from smo.wheel_model import known_torque, measured_speed, nominal_rolling_moment

#: the straight at a constant 60 km/h, rolling resistance on the wheels (conftest PREFETCH)
STRAIGHT = ("straight-60", {"duration": 2.0, "rolling_resistance_on": "wheel"})


def test_static_loads_are_the_weight_split_by_the_axle_positions():
    """Sum = m g; the sprung mass splits by the lever rule on the axles (x_f = 1.0 m,
    x_r = -1.5 m, CoM at 0: 60 % front), each corner's 35 kg unsprung mass on its wheel."""
    for mass in (1200.0, 1800.0):
        fz = static_loads(CarParams(mass=mass))
        assert fz.sum() == pytest.approx(mass * GRAVITY, rel=1e-12)
        sprung = (mass - 140.0) * GRAVITY
        np.testing.assert_allclose(fz[:2], 0.5 * 0.6 * sprung + 35.0 * GRAVITY, rtol=1e-12)
        np.testing.assert_allclose(fz[2:], 0.5 * 0.4 * sprung + 35.0 * GRAVITY, rtol=1e-12)


def test_the_static_loads_are_what_the_car_rolls_on(simulated):
    """At a constant 60 km/h the mean load differs from the static one by the drag's pitch
    transfer, F_d h / (2 L) ~ 107 N x 0.5 m / 5 m ~ 11 N per wheel (0.3-0.5 %)."""
    tr = simulated(STRAIGHT[0], **STRAIGHT[1])
    late = tr.t > 1.0
    static = np.asarray(tr.meta["static_fz"])
    np.testing.assert_allclose(tr.fz[late].mean(axis=0), static, rtol=0.01)


def _slow_moment(tr, f_rr, r, window=0.02):
    """M_rr_hat sample by sample: the causal difference over the window, then the sat."""
    dt = tr.t[1] - tr.t[0]
    w = int(round(window / dt))
    static = np.asarray(tr.meta["static_fz"])
    out = np.empty_like(tr.phi)
    for k in range(tr.n):
        kk = max(k, 1)  # sample 0 takes sample 1's speed
        lag = min(kk, w)
        for i in range(4):
            om = (tr.phi[kk, i] - tr.phi[kk - lag, i]) / (lag * dt)
            sat = min(max(om * r[i] / 0.1, -1.0), 1.0)
            out[k, i] = f_rr * static[i] * r[i] * sat
    return out


def test_the_nominal_moment_equals_a_slow_sample_by_sample_one(simulated):
    sc = Scenario("stop", "brake to standstill", 4.0, 8.0, phases=(SpeedPhase(0.2, -4.0, 0.0),))
    tr = simulated(sc)  # down to rest: the saturation acts at the end
    f_rr = tr.meta["car"]["rolling_resistance"]
    got = nominal_rolling_moment(tr, {"rolling": 0.5, "radius": 1.1})
    np.testing.assert_allclose(got, _slow_moment(tr, 0.5 * f_rr, 1.1 * tr.radius), atol=1e-9)
    assert got.max() > 5.0 and got[-1].max() < 0.5 * got.max()  # a real term, fading at rest


def test_measured_speed_is_the_slope_of_a_ramp():
    t = np.arange(101) * 1e-3
    phi = np.outer(3.0 * t + 0.5 * 40.0 * t**2, np.ones(4))  # omega = 3 + 40 t
    om = measured_speed(phi, t)
    # a causal 20 ms difference of a parabola is the speed 10 ms ago (exact)
    np.testing.assert_allclose(om[20:, 0], 3.0 + 40.0 * (t[20:] - 0.01), rtol=1e-9)


@pytest.mark.parametrize("estimate", ["torque-only", "kalman-ideal"])
def test_a_free_rolling_wheel_is_estimated_without_the_rolling_bias(simulated, estimate):
    """Constant 60 km/h, the moment on the wheels. Both the torque-only estimate and a
    converged observer estimate F_hat = (M_hat - J dω/dt)/r, so their error is
    (M_rr - M_rr_hat)/r = f_rr (Fz - Fz_static) plus J dω/dt / r for the torque-only one;
    without the nominal moment (rolling = 0) it is f_rr Fz, the 29-42 N of a wheel."""
    tr = simulated(STRAIGHT[0], **STRAIGHT[1])
    late = tr.t > 1.0
    f_rr = tr.meta["car"]["rolling_resistance"]
    static = np.asarray(tr.meta["static_fz"])
    transfer = f_rr * (tr.fz[late] - static).mean(axis=0)  # about -+0.13 N front/rear
    omega_dot = np.gradient(tr.omega, tr.t, axis=0)[late]
    inertia = np.abs(tr.inertia * omega_dot.mean(axis=0) / tr.radius)  # ~1e-4 N
    bias = {}
    for k_rr in (1.0, 0.0):
        mm = {"rolling": k_rr}
        if estimate == "torque-only":
            fx_hat = quasi_static(tr, mismatch=mm)
        else:
            p = presets.load(estimate)
            res = smo.observe(tr, p.gains_for(tr), init=p.init, mismatch=mm, record=[0])
            fx_hat = res.history["fx_hat"][:, 0]
        bias[k_rr] = (fx_hat - tr.fx)[late].mean(axis=0)
    # 0.05 N: the spin law's other terms on the logged samples (chassis pitch coupling,
    # the semi-implicit step; tests/test_vehicle.py), averaged over a second at 60 km/h
    tol = 0.05 + float(inertia.max())
    assert np.all(np.abs(transfer) < 0.5)  # the load transfer is small here ...
    np.testing.assert_allclose(bias[1.0], transfer, atol=tol)  # ... and all that is left
    full = f_rr * tr.fz[late].mean(axis=0)
    assert np.all(full > 25.0)
    np.testing.assert_allclose(bias[0.0], full, atol=tol)


def test_no_moment_where_the_wheel_carries_none(simulated):
    """Rolling resistance on the body, or a trajectory that does not say (synthetic):
    the model is Cm - T exactly."""
    for tr in (
        simulated(STRAIGHT[0], duration=2.0, rolling_resistance_on="body"),
        synthetic(duration=0.5, fx=100.0),
    ):
        np.testing.assert_array_equal(known_torque(tr), tr.drive_torque - tr.brake_torque)


def test_bad_models_are_refused(simulated):
    with pytest.raises(InputError, match=r"mismatch\.rolling must be finite and >= 0"):
        smo.Mismatch(rolling=-0.1)
    with pytest.raises(InputError, match="valid: radius, inertia, rolling"):
        smo.Mismatch.coerce({"rolling_resistance": 1.0})
    assert smo.Mismatch(rolling=0.0).rolling.tolist() == [0.0] * 4
    tr = simulated(STRAIGHT[0], **STRAIGHT[1])
    meta = {k: v for k, v in tr.meta.items() if k != "static_fz"}
    with pytest.raises(InputError, match=r"meta\['static_fz'\] must be the 4 static"):
        known_torque(tr.replace(meta=meta))
    with pytest.raises(InputError, match=r"phi must have shape"):
        known_torque(tr, phi=tr.phi[:10])
