"""Scenario registry and the scenario data against closed forms."""

import math

import numpy as np
import pytest

from models import list_scenarios, scenario
from models.errors import InputError
from models.scenarios import KMH, Chicane, Scenario, SpeedPhase


def test_registry_has_the_issue_scenarios():
    names = list_scenarios()
    for n in ("chicane-60", "chicane-80", "accelerate", "brake", "mu-step"):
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
