"""The tone ring as made (models.ring) and its rebuilt angle (models.encoder): the pattern's
statistics against its definition, the rebuild against an independent scalar loop over the
errored edges and against the analytic constant-speed error, start-up and steady state."""

import dataclasses
import math

import numpy as np
import pytest
from reference import edge_timed_lane

from models.encoder import Encoder, angle_error, edge_timed, encoder, steady_variance
from models.errors import InputError
from models.ring import PITCH_ERROR, RUNOUT, edge_offsets, pitch_errors

N48 = 48
Q48 = 2 * math.pi / N48
F = 1e6


def test_pitch_errors_have_the_stated_sigma_and_close_the_ring():
    """i.i.d. edge errors of sigma_p q / sqrt(2): the pitch errors' mean square is
    (sigma_p q)^2 exactly in expectation (the mean removal does not enter a difference),
    neighbours correlate by -1/2, and every ring's pitches sum to zero."""
    d = edge_offsets(N48, PITCH_ERROR, 0.0, np.random.default_rng(1), wheels=400)
    p = pitch_errors(d)
    np.testing.assert_allclose(p.sum(axis=1), 0.0, atol=1e-15)
    ms = float((p**2).mean())
    # 19 200 pitches, each pair of neighbours correlated: the estimate's sd is ~1.3 %
    assert ms == pytest.approx((PITCH_ERROR * Q48) ** 2, rel=0.05)
    rho1 = float((p * np.roll(p, -1, axis=1)).mean()) / ms
    assert rho1 == pytest.approx(-0.5, abs=0.03)
    np.testing.assert_allclose(d.mean(axis=1), 0.0, atol=1e-15)  # no common shift


def test_runout_is_one_sinusoid_per_revolution_of_amplitude_rho():
    d = edge_offsets(N48, 0.0, RUNOUT, np.random.default_rng(2))
    for row in d:
        c = np.fft.rfft(row) / (N48 / 2)
        assert abs(c[1]) == pytest.approx(RUNOUT, rel=1e-12)  # first harmonic: rho
        np.testing.assert_allclose(np.abs(c[2:]), 0.0, atol=1e-15)
        assert np.abs(row).max() == pytest.approx(RUNOUT, rel=1 - math.cos(math.pi / N48))
    assert len({round(float(np.angle(np.fft.rfft(r)[1])), 6) for r in d}) == 4  # own phases


def test_a_pattern_beyond_half_a_pitch_is_refused():
    with pytest.raises(InputError, match="half a pitch or more"):
        edge_offsets(4, 0.0, 0.9, np.random.default_rng(0))


def test_the_ring_is_drawn_from_the_seed_fixed_per_wheel_and_the_ideal_ring_has_none():
    a, b = encoder("abs-48"), dataclasses.replace(encoder("abs-48"), seed=7)
    pa, pb = a.pattern(), b.pattern()
    np.testing.assert_array_equal(np.stack(pa), np.stack(a.pattern()))  # fixed
    assert not np.array_equal(pa[0], pb[0]) and not np.array_equal(pa[0], pa[1])
    assert encoder("abs-48-ideal").pattern() == [None] * 4
    # the phases and the noise are the streams they were (the pattern is a third one)
    assert np.array_equal(a.phases(), encoder("abs-48-ideal").phases())
    assert a.pitch_error == PITCH_ERROR and a.runout == RUNOUT and a.timer_rate == F


def test_ring_errors_need_a_ring_and_are_bounded():
    with pytest.raises(InputError, match="need counts_per_rev"):
        Encoder(runout=1e-3)
    with pytest.raises(InputError, match=r"Encoder\.pitch_error must be .*\[0, 0\.02\]"):
        Encoder(counts_per_rev=48, pitch_error=0.05)
    with pytest.raises(InputError, match=r"Encoder\.runout must be .*\[0, 0\.02\] rad"):
        Encoder(counts_per_rev=48, runout=-1e-3)


def _ring(pitch_error=PITCH_ERROR, runout=RUNOUT, seed=3):
    return edge_offsets(N48, pitch_error, runout, np.random.default_rng(seed), wheels=1)[0]


def test_errored_rebuild_equals_an_independent_scalar_rebuild_on_a_braking_car(simulated):
    tr = simulated("brake")
    for j, theta in enumerate([0.0, 0.01, 0.07, 0.12]):
        d = _ring(5 * PITCH_ERROR, RUNOUT, seed=j)  # coarse errors: every branch is used
        y = edge_timed(tr.phi[:, j], tr.t, Q48, theta, F, d)
        ref = edge_timed_lane(tr.phi[:, j].tolist(), tr.t.tolist(), Q48, theta, F, d)
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)
    # and the sensor's own rings, through Encoder.measure
    enc = encoder("abs-48")
    y = enc.measure(tr.phi, tr.t)
    th, d4 = enc.phases(), enc.pattern()
    for j in range(4):
        ref = edge_timed_lane(tr.phi[:, j].tolist(), tr.t.tolist(), Q48, th[j], F, d4[j])
        np.testing.assert_allclose(y[:, j], ref, rtol=0, atol=1e-12)


def test_errored_rebuild_handles_reversals_as_the_scalar_loop():
    t = np.arange(3000) * 1e-3
    phi = np.where(t < 1.5, 40.0 * t, 60.0 - 40.0 * (t - 1.5))
    d = _ring(5 * PITCH_ERROR, 2 * RUNOUT, seed=9)
    y = edge_timed(phi, t, Q48, 0.05, F, d)
    np.testing.assert_allclose(y, edge_timed_lane(phi.tolist(), t.tolist(), Q48, 0.05, F, d))


@pytest.mark.parametrize("omega", [30.0, 57.5, 95.0])
def test_constant_speed_error_is_the_analytic_one(omega):
    """phi = omega t on a ring with pattern d: after two edges the error is
    -d_a - (phi - A_a)(d_a - d_b)/(q + d_a - d_b), the rebuild clipped at the next nominal
    edge, within the timer's 2 omega / f (models.encoder docstring)."""
    t = np.arange(4000) * 1e-3
    theta = 0.04
    d = _ring(seed=int(omega))
    phi = 0.3 + omega * t
    y = edge_timed(phi, t, Q48, theta, F, d)

    def edge(m):  # where edge m really is
        return m * Q48 - theta + d[m % N48]

    a = np.floor((phi + theta) / Q48).astype(int)
    a = a - (phi < edge(a)) + (phi >= edge(a + 1))  # the real tooth (|d| < q / 2)
    A = edge(a)
    da, db = d[a % N48], d[(a - 1) % N48]
    nominal = a * Q48 - theta
    want = np.minimum(nominal + (phi - A) * Q48 / (Q48 + da - db), nominal + Q48)
    ok = t > 3 * Q48 / omega  # two real edges passed
    np.testing.assert_allclose(y[ok], want[ok], rtol=0, atol=2 * omega / F + 1e-12)
    # the bound: an edge's offset plus two pitch errors' worth of slope
    p = np.abs(pitch_errors(d)).max()
    assert np.abs(y - phi)[ok].max() <= np.abs(d).max() + 2 * p + 2 * omega / F


def test_steady_state_of_a_runout_only_ring_is_rho_over_root_two_start_up_apart():
    """Runout only, constant speed: the rebuild extrapolates the sinusoid linearly over a
    tooth, so the steady-state error is -rho sin(.) to within (2 pi / 48)^2 of it, RMS
    rho / sqrt(2); the ideal ring's is below 2 omega / f. The start-up (before two edges)
    is the floor count, off by up to a tooth: it holds nearly all of a run's variance."""
    t = np.arange(3000) * 1e-3
    omega = np.array([50.0, 57.5, 70.0, 90.0])
    phi = 0.2 + np.outer(t, omega)
    ring = Encoder(counts_per_rev=48, timer_rate=F, runout=RUNOUT, seed=4)
    e = angle_error(ring, phi, t)
    assert e.steady_rms == pytest.approx(RUNOUT / math.sqrt(2), rel=0.03)
    ideal = angle_error(dataclasses.replace(ring, runout=0.0), phi, t)
    assert ideal.steady_rms <= 2 * omega.max() / F
    assert 1 <= ideal.startup_samples <= 6 and ideal.startup_share > 0.999
    assert ideal.startup_rms > 10e-3  # some fraction of a 131 mrad tooth
    assert angle_error(Encoder(), phi, t).startup_samples == 0.0


def test_steady_variance_averages_the_seeds_steady_states():
    t = np.arange(1500) * 1e-3
    phi = 0.2 + np.outer(t, [50.0, 57.5, 70.0, 90.0])
    from models import Trajectory

    z = np.zeros_like(phi)
    tr = Trajectory(
        t=t, phi=phi, omega=z, fx=z, fz=z + 3000, drive_torque=z, brake_torque=z,
        radius=0.29, inertia=0.9, vx=np.zeros(t.size), meta={},
    )  # fmt: skip
    enc = encoder("abs-48")
    v = [angle_error(dataclasses.replace(enc, seed=s), phi, t).steady_var for s in (0, 1)]
    assert steady_variance(enc, [tr], seeds=(0, 1)) == pytest.approx(np.mean(v), rel=1e-12)
    # the steady state of the ring as made: runout rho^2 / 2 plus the pitch errors'
    # -d_a - u (d_a - d_b): (1 + 1 + 2/3) sigma_e^2 = (4/3) (sigma_p q)^2 (u uniform)
    want = RUNOUT**2 / 2 + 4 / 3 * (PITCH_ERROR * Q48) ** 2
    assert np.mean(v) == pytest.approx(want, rel=0.25)


def test_the_measurement_scripts_refuse_bad_input_in_one_line(capsys):
    """benchmarks/ring_error.py and ring_sensors.py: exit 2 and one line, before any work."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).parents[1] / "benchmarks"
    for name, argv, want in (
        ("ring_error", ["--seeds", "0"], "--seeds must be >= 1, got 0"),
        ("ring_error", ["--sensors", "laser"], "unknown encoder 'laser'; valid: ideal, abs-48"),
        ("ring_sensors", ["--sensors", "laser"], "unknown sensor 'laser'; valid: ideal"),
        ("ring_sensors", ["--presets", "nope"], "unknown preset 'nope'"),
    ):
        spec = importlib.util.spec_from_file_location(name, root / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        assert mod.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and want in err, err
