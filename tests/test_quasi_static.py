"""The torque-only estimate F_hat = (Cm - T - M_rr_hat)/r_hat against the wheel's own
balance: it misses exactly J dω/dt / r and the rolling moment's load-transfer part on the
MuJoCo car, and the observer's radius scales it."""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InputError
from smo.metrics import evaluate
from smo.quasi_static import quasi_static


@pytest.mark.parametrize("scenario", ["brake", "chicane-60"])
def test_it_misses_exactly_the_wheel_inertia_term(simulated, scenario):
    """J dω/dt = Cm - T - r Fx - M_rr with M_rr = f_rr Fz r on the wheel (the default) and
    the model's M_rr_hat = f_rr Fz_static r: F_qs - Fx = J dω/dt / r + f_rr (Fz -
    Fz_static), with dω/dt the central difference of the recorded speeds (the plant's
    step is semi-implicit, so the identity holds to the difference's own error, a few N)."""
    tr = simulated(scenario)
    assert tr.meta["car"]["rolling_resistance_on"] == "wheel"
    qs = quasi_static(tr)
    dt = tr.t[1] - tr.t[0]
    omega_dot = np.gradient(tr.omega, dt, axis=0)
    transfer = tr.meta["car"]["rolling_resistance"] * (tr.fz - np.asarray(tr.meta["static_fz"]))
    miss = tr.inertia * omega_dot / tr.radius + transfer
    err = (qs - tr.fx)[5:-5] - miss[5:-5]
    scale = np.sqrt(np.mean(tr.fx**2))
    assert np.sqrt(np.mean(err**2)) < 0.01 * scale
    # and the miss is a real part of it only where the wheel speed moves
    assert np.sqrt(np.mean(miss**2)) > 10 * np.sqrt(np.mean(err**2))


def test_the_observer_radius_scales_it_and_bad_torques_are_refused(simulated):
    tr = simulated("brake")
    exact = quasi_static(tr)
    # (Cm - T)/r_hat scales with 1/k_r; the nominal rolling force f_rr Fz_static does not
    # (its moment's arm is r_hat too), and the wheel rolls throughout (sat = 1)
    rr = tr.meta["car"]["rolling_resistance"] * np.asarray(tr.meta["static_fz"])
    scaled = quasi_static(tr, mismatch={"radius": 1.1})
    np.testing.assert_allclose(scaled + rr, (exact + rr) / 1.1, atol=1e-9)
    np.testing.assert_array_equal(quasi_static(tr, mismatch={"inertia": 0.5}), exact)
    drive, brake = tr.drive_torque * 0.9, tr.brake_torque * 0.9
    less = (tr.drive_torque - tr.brake_torque) * 0.1 / tr.radius  # the nominal moment stays
    np.testing.assert_allclose(quasi_static(tr, torques=(drive, brake)), exact - less)
    with pytest.raises(InputError, match=r"torques must have shape \(\d+, 4\)"):
        quasi_static(tr, torques=(drive[:10], brake))


def test_it_is_the_estimate_to_beat_on_a_stop(simulated):
    """On brake (0.65 g) the torques alone are within 5 % of the force scale, settled at
    once, with no ripple: what every observer is measured against."""
    m = evaluate(simulated("brake"), quasi_static(simulated("brake")))
    assert (m["nrmse_force"] < 5.0).all() and (m["chattering"] < 2.0).all()
