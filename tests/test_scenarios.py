"""Scenario registry and the scenario data against closed forms."""

import math

import numpy as np
import pytest

from models import list_scenarios, scenario
from models.errors import InputError
from models.scenarios import KMH, Chicane, Scenario, SpeedPhase, Turn


def test_registry_has_the_issue_scenarios():
    names = list_scenarios()
    names_v2 = ("chicane-100", "drive-cycle", "brake-in-turn")
    for n in ("chicane-60", "chicane-80", "accelerate", "brake", "mu-step", *names_v2):
        assert n in names
        assert scenario(n).description
    assert scenario("chicane-60").speed == pytest.approx(60 / 3.6)
    assert scenario("chicane-80").speed == pytest.approx(80 / 3.6)
    for n in ("chicane-60", "chicane-80"):
        sc = scenario(n)
        assert sc.duration >= 10.0 and sc.phases == ()  # constant speed, >= 10 s
        assert isinstance(sc.path, Chicane)


def test_unknown_scenario_lists_the_valid_names():
    with pytest.raises(InputError) as exc:
        scenario("chicane-70")
    msg = str(exc.value)
    assert "'chicane-70'" in msg
    for n in list_scenarios():
        assert n in msg


def test_chicane_shape_and_peak_curvature():
    c = Chicane(start=30.0, transition=40.0, hold=20.0, offset=3.0)
    x = np.array([0.0, 30.0, 50.0, 70.0, 80.0, 90.0, 110.0, 130.0, 200.0])
    y = c.lateral(x)
    np.testing.assert_allclose(y, [0, 0, 1.5, 3.0, 3.0, 3.0, 1.5, 0.0, 0.0], atol=1e-12)
    # second derivative by central differences against (w/2)(pi/L)^2
    h = 1e-3
    xs = np.linspace(0, 200, 200001)
    ypp = (c.lateral(xs + h) - 2 * c.lateral(xs) + c.lateral(xs - h)) / h**2
    assert np.abs(ypp).max() == pytest.approx(c.peak_curvature(), rel=1e-4)


def test_brake_target_ramp_closed_form():
    sc = scenario("brake")
    a = -0.6 * 9.81
    t_end = 1.0 + (20 - 100) * KMH / a
    t = np.array([0.0, 0.999, 1.0, 2.0, t_end - 1e-6, t_end + 1e-6, 6.0])
    v, acc = sc.target_speed(t)
    np.testing.assert_allclose(v[:3], 100 * KMH)
    assert v[3] == pytest.approx(100 * KMH + a * 1.0)
    np.testing.assert_allclose(v[-2:], 20 * KMH, atol=1e-5)
    np.testing.assert_array_equal(acc, [0, 0, a, a, a, 0, 0])


def test_speed_profile_does_not_depend_on_sampling():
    sc = scenario("accelerate")
    t_fine = np.arange(0, 8.0, 1e-4)
    t_coarse = t_fine[::37]
    np.testing.assert_allclose(sc.target_speed(t_coarse)[0], sc.target_speed(t_fine)[0][::37])


def test_multi_phase_profile_continues_from_the_previous_end():
    sc = Scenario("x", "", 10.0, 10.0, phases=(SpeedPhase(1.0, 2.0, 14.0), SpeedPhase(5.0, -1.0)))
    v, _ = sc.target_speed(np.array([3.0, 4.5, 5.0, 7.0]))
    np.testing.assert_allclose(v, [14.0, 14.0, 14.0, 12.0])


@pytest.mark.parametrize(
    "field, value",
    [
        ("duration", 0.0),
        ("speed", -1.0),
        ("mass", 0.0),
        ("mu", 0.0),
        ("mu", -0.5),
        ("duration", math.nan),
    ],
)
def test_scenario_validation_names_the_field(field, value):
    with pytest.raises(InputError) as exc:
        scenario("brake").replace(**{field: value})
    msg = str(exc.value)
    assert msg.startswith(f"Scenario('brake').{field} must be a finite number ")
    assert msg.endswith(f"got {value!r}")


def test_unknown_surface_is_refused():
    with pytest.raises(InputError, match="surface"):
        scenario("brake").replace(surfaces=((0.0, "lava"),))
    with pytest.raises(InputError, match="sorted"):
        scenario("brake").replace(surfaces=((10.0, "dry"), (0.0, "wet")))


def test_to_dict_is_json_able():
    import json

    d = scenario("mu-step").to_dict()
    assert json.loads(json.dumps(d))["path"]["kind"] == "Straight"


# -- force events as scenario data --------------------------------------------------------
def test_events_of_the_brake_ramp_closed_form():
    a = -0.6 * 9.81
    assert scenario("brake").events() == pytest.approx((1.0, 1.0 + (20 - 100) * KMH / a))
    for name in ("chicane-60", "chicane-80", "chicane-100", "straight-60"):
        assert scenario(name).events() == ()


def test_events_of_surface_steps_and_a_stop():
    """mu-step: the throttle step, then the wet patch's ends where the target-speed
    distance x(t) = v0 t + a (t - 0.5)^2 / 2 reaches 60 and 140 m; a ramp to standstill
    ends when the target reaches 0; a surface of equal mu is no event; mu set: none."""
    sc = scenario("mu-step")
    v0, a = 60 * KMH, 2.5
    want = [0.5]
    for x in (60.0, 140.0):  # v0 t + a (t - 0.5)^2 / 2 = x
        want.append(float(np.roots([a / 2, v0 - a / 2, a / 8 - x]).max()))
    assert sc.events() == pytest.approx(want, abs=1e-6)
    assert sc.replace(mu=0.9).events() == (0.5,)
    same = sc.replace(surfaces=((0.0, "dry"), (50.0, "dry")))
    assert same.events() == (0.5,)
    stop = Scenario("stop", "", 10.0, 10.0, phases=(SpeedPhase(1.0, -4.0),))
    assert stop.events() == pytest.approx((1.0, 3.5))


def test_simulated_meta_lists_the_scenario_events(simulated):
    for name in ("brake", "mu-step", "drive-cycle", "brake-in-turn", "chicane-60"):
        tr = simulated(name)
        assert tr.meta["events"] == pytest.approx(list(scenario(name).events()))


# -- the scenarios with force transients ----------------------------------------------------
def _accel(tr):
    """Longitudinal acceleration [m/s^2] from the speed, low-passed at 2 Hz (no lag)."""
    from scipy import signal

    sos = signal.butter(2, 2.0, fs=1.0 / (tr.t[1] - tr.t[0]), output="sos")
    return signal.sosfiltfilt(sos, np.gradient(tr.vx, tr.t))


def test_drive_cycle_alternates_throttle_and_brake(simulated):
    """Stop-and-go: brakes at >= 0.3 g, accelerates at >= 0.1 g, never beyond 0.55 g, and
    the torque switches between drive and brake at every one of its >= 6 events."""
    g = 9.81
    tr = simulated("drive-cycle")
    a = _accel(tr)
    assert a.min() <= -0.3 * g and a.max() >= 0.1 * g
    assert np.abs(a).max() <= 0.55 * g
    ev = tr.meta["events"]
    assert len(ev) >= 6
    # in each speed phase (event k to k + 1) the first half is drive or brake, alternating
    drive = tr.drive_torque.sum(axis=1)
    brake = tr.brake_torque.sum(axis=1)
    kinds = []
    for t0, t1 in zip(ev[::2], ev[1::2]):
        m = (tr.t > t0 + 0.2) & (tr.t < t1)
        kinds.append("drive" if drive[m].mean() > 5 * brake[m].mean() else "brake")
        assert max(drive[m].mean(), brake[m].mean()) > 300.0  # N m: a real demand
    assert kinds == ["drive", "brake", "drive", "brake"]


def test_brake_in_turn_brakes_while_steering(simulated):
    """While the brakes act (> 500 N m), the car steers left into the turn at every sample
    and turns (lateral acceleration > 0.3 m/s^2), decelerating at >= 0.35 g."""
    tr = simulated("brake-in-turn")
    braking = tr.brake_torque.sum(axis=1) > 500.0
    assert np.ptp(tr.t[braking]) > 2.0
    assert (tr.steer[braking] > 0).all()
    assert (tr.ay[braking] > 0.3).all()
    assert _accel(tr)[braking].min() < -0.35 * 9.81
    assert tr.ay.max() > 3.0  # v^2 / R = 3.3 m/s^2 at 80 km/h on R = 150 m


def test_chicane_100_holds_100_kmh(simulated):
    tr = simulated("chicane-100")
    np.testing.assert_allclose(tr.vx * 3.6, 100.0, atol=1.0)
    assert 2.5 < np.abs(tr.ay).max() < 4.0  # the 60 m transitions: 3.2 m/s^2 peak


def test_turn_path_is_an_arc_then_its_tangent():
    c = Turn(start=30.0, radius=150.0, angle=0.8)
    x = np.linspace(0.0, 300.0, 300001)
    y = c.lateral(x)
    h = x[1] - x[0]
    yp = np.gradient(y, h)
    ypp = np.gradient(yp, h)
    kappa = ypp / (1 + yp**2) ** 1.5
    s1 = 30.0 + 150.0 * np.sin(0.8)
    arc = (x > 31.0) & (x < s1 - 1.0)
    np.testing.assert_allclose(kappa[arc], 1 / 150.0, rtol=1e-3)
    assert np.abs(kappa[x < 29.0]).max() == 0 and np.abs(kappa[x > s1 + 1.0]).max() < 1e-6
    np.testing.assert_allclose(yp[x > s1 + 1.0], np.tan(0.8), rtol=1e-9)
    with pytest.raises(InputError, match="Turn.radius"):
        Turn(radius=0.0)
    with pytest.raises(InputError, match="Turn.angle"):
        Turn(angle=1.5)
