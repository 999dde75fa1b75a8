"""Adaptive-gain FOSMO (issue 21; smo.fosmo_adaptive): the batched paths against the
scalar reference, the continuous law, the adaptation and the shipped scenarios."""

import numpy as np
import pytest
from reference import fosmo_adaptive_lane, observer_model
from test_sosmo_adaptive import assert_shipped, fine_step_errors

import smo
from models.encoder import ENCODERS
from models.errors import InputError
from models.synthetic import synthetic
from smo import presets

GOOD = presets.load("adaptive-fosmo-enc2048").params


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.0, dt=1e-3, fx=600.0, fx_offset=100.0, freq=2.0)


def _lane(tr, g, b, w, form="error"):
    U, f_hat = observer_model(tr)
    gb = g.broadcast()
    return fosmo_adaptive_lane(
        tr.phi[:, w], f_hat[:, w], U[w], tr.dt, *(gb[k][b, w] for k in g.fields), form=form
    )


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_matches_reference_bit_for_bit(traj, backend):
    rng = np.random.default_rng(7)
    lo = rng.uniform(0.5, 3, (3, 4))
    g = smo.AdaptiveFOSMOGains(
        lambda1_min=lo,
        lambda1_max=lo * rng.uniform(2, 20, (3, 1)),
        r21=rng.uniform(20, 100, (3, 4)),
        zeta=rng.uniform(0.5, 2, (3, 1)),
        rate=rng.uniform(1e3, 1e5, (3, 4)),
        mu=rng.uniform(1e-4, 1e-2, (3, 4)),
    )
    res = smo.observe(traj, g, record=[2, 0], backend=backend)
    assert res.options["backend"] == backend
    for r, b in enumerate((2, 0)):
        for w in range(4):
            for key, v in zip(("phi_hat", "omega_hat", "fx_hat", "gain"), _lane(traj, g, b, w)):
                np.testing.assert_array_equal(res.history[key][:, r, w], v, err_msg=key)


def test_converges_to_the_continuous_law():
    """Against a fine Euler (dt = 2 us, reference ``absolute`` form) on a 2 kN sine that
    drives lambda1 over its whole span: the force error shrinks as the observer's dt goes
    2 ms -> 1 ms -> 0.5 ms (to less than half), and the adapted lambda1 follows the
    continuous one within 1 % of its span (RMS) at every dt."""
    kw = dict(duration=0.6, fx=2000.0, fx_offset=100.0, freq=2.0)
    g = smo.AdaptiveFOSMOGains(
        lambda1_min=1.0, lambda1_max=4.0, r21=40.0, zeta=1.0, rate=2e4, mu=6e-3
    )
    err_f, err_g, g_f = fine_step_errors(g, kw, _lane)
    assert err_f[0] > err_f[1] > err_f[2] and err_f[2] < 0.5 * err_f[0], err_f
    assert g_f.min() == 1.0 and g_f.max() == 4.0  # the whole span is used
    assert max(err_g) < 0.01 * 3.0, err_g


def test_gain_rises_on_a_force_pulse_and_returns_to_its_floor():
    """A 0 -> 2 kN pulse from 1 s to 2 s: lambda1 sits at its floor before, rises while
    the pulse's transient breaks the sliding, and is back at its floor at the end; the
    force is tracked on the pulse."""
    tr = synthetic(lambda t: np.where((t >= 1.0) & (t < 2.0), 2000.0, 0.0), duration=3.5)
    g = smo.AdaptiveFOSMOGains(**GOOD)
    res = smo.observe(tr, g, record=[0], init="truth")
    a, t = res.history["gain"][:, 0, 0], tr.t
    lo = GOOD["lambda1_min"]
    assert np.all(a[(t > 0.8) & (t < 1.0)] == lo)
    assert a[(t >= 1.0) & (t < 1.3)].max() > 5 * lo
    assert np.all(a[(t > 1.9) & (t < 2.0)] == lo)  # back on the floor on the pulse
    assert a[(t >= 2.0) & (t < 2.3)].max() > 5 * lo  # the pulse's end
    assert a[-1] == lo
    fx = res.history["fx_hat"][:, 0, 0]
    assert abs(fx[(t > 1.6) & (t < 2.0)].mean() - 2000.0) < 50.0


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_gain_stays_within_its_bounds(traj, backend):
    rng = np.random.default_rng(5)
    lo = rng.uniform(0.2, 5, (6, 4))
    g = smo.AdaptiveFOSMOGains(
        lambda1_min=lo, lambda1_max=lo * rng.uniform(1, 30, (6, 1)), r21=50.0, zeta=1.0,
        rate=rng.uniform(10, 1e6, (6, 1)), mu=rng.uniform(1e-6, 1e-2, (6, 4)),
    )  # fmt: skip
    a = smo.observe(traj, g, record=list(range(6)), backend=backend).history["gain"]
    gb = g.broadcast()
    finite = np.isfinite(a)  # a diverged lane is NaN from its divergence on
    assert np.all((a >= gb["lambda1_min"][None]) | ~finite)
    assert np.all((a <= gb["lambda1_max"][None]) | ~finite)
    assert np.all(a[0] == gb["lambda1_min"])


@pytest.mark.parametrize(
    "scenario", ["brake", "chicane-60", "accelerate", "mu-step", "drive-cycle", "brake-in-turn"]
)
def test_no_lane_diverges_on_the_shipped_scenarios(simulated, scenario):
    """The packaged preset on enc-2048 from the ls-slope start: no lane diverges and the
    force NRMSE stays below 40 %, but where the rolling moment alone is more (its notes
    quote this)."""
    g = presets.load("adaptive-fosmo-enc2048").gains_for()
    tr = simulated(scenario)
    res = smo.observe(tr, g, encoder=ENCODERS["enc-2048"], init="ls-slope", record=[0])
    assert_shipped(tr, res, scenario)


def test_validation_and_euler_only(traj):
    with pytest.raises(InputError, match=r"AdaptiveFOSMOGains\.rate must be > 0"):
        smo.AdaptiveFOSMOGains(**{**GOOD, "rate": -1.0})
    with pytest.raises(InputError, match=r"lambda1_min must be <= lambda1_max"):
        smo.AdaptiveFOSMOGains(**{**GOOD, "lambda1_min": 20.0, "lambda1_max": 10.0})
    with pytest.raises(InputError, match="scheme 'implicit' does not apply to fosmo-adaptive"):
        smo.observe(traj, smo.AdaptiveFOSMOGains(**GOOD), scheme="implicit")
