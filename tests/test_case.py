"""A run's case: overrides applied and validated, and a key that tracks every input."""

import dataclasses

import mujoco
import numpy as np
import pytest

from models import cache
from models.car import CAR_XML
from models.case import DT_MAX, OVERRIDES, make_case, models_code_sha256
from models.driver import Driver, SpeedControllerParams
from models.errors import InputError
from models.scenarios import scenario
from models.tire import TireParams


def test_overrides_reach_the_scenario_and_the_car():
    c = make_case("brake", overrides={"mass": 1400.0, "mu": 0.7, "radius": 0.3})
    assert c.scenario.mass == 1400.0 and c.car.mass == 1400.0  # the car takes the mass
    assert c.scenario.mu == 0.7 and c.car.radius == 0.3
    assert c.scenario.duration == scenario("brake").duration
    wet = make_case("chicane-60", overrides={"surface": "wet"})
    assert wet.scenario.surfaces == ((0.0, "wet"),)


def test_rolling_resistance_comes_from_the_tire_unless_given():
    c = make_case("brake", tire=TireParams(rolling_resistance=0.02))
    assert c.car.rolling_resistance == 0.02
    c = make_case("brake", overrides={"rolling_resistance": 0.0})
    assert c.car.rolling_resistance == 0.0


def test_where_rolling_resistance_acts_is_part_of_the_key():
    """The wheel-moment default and the body option are different runs: a trajectory
    cached under one is never served for the other (the models code's hash is in every
    key as well)."""
    wheel, body = (
        make_case("brake"),
        make_case("brake", overrides={"rolling_resistance_on": "body"}),
    )
    assert wheel.car.rolling_resistance_on == "wheel"
    assert body.params()["car"]["rolling_resistance_on"] == "body"
    assert wheel.key != body.key
    assert wheel.key == make_case("brake", overrides={"rolling_resistance_on": "wheel"}).key


def test_params_are_what_meta_records():
    c = make_case("brake", dt=5e-4, seed=7)
    p = c.params()
    assert set(p) == {"scenario", "car", "tire", "driver", "dt", "seed"}
    assert p["dt"] == 5e-4 and p["seed"] == 7
    assert p["car"] == dataclasses.asdict(c.car)
    v = c.versions()
    assert v["mujoco"] == mujoco.__version__ and v["numpy"] == np.__version__
    assert v["code_sha256"] == models_code_sha256() == cache.code_sha256(CAR_XML.parent)
    assert c.key == cache.key({**p, **v})
    assert c.cache_path == cache.trajectory_path("brake", c.key)


def test_key_changes_with_every_input_and_only_then():
    base = make_case("brake")
    assert make_case("brake").key == base.key
    assert make_case("brake", overrides={"mass": 1200}).key == base.key  # int = float
    changed = [
        make_case("brake", dt=5e-4),
        make_case("brake", seed=1),
        make_case("brake", overrides={"mass": 1300.0}),
        make_case("brake", overrides={"drag_area": 0.7}),
        make_case("brake", tire=TireParams(relaxation_length_x=0.2)),
        make_case("brake", driver=Driver(speed=SpeedControllerParams(kp=3.0))),
        make_case("chicane-60"),
    ]
    keys = {c.key for c in changed}
    assert len(keys) == len(changed) and base.key not in keys


def test_key_tracks_the_model_file(tmp_path):
    xml = tmp_path / "car.xml"
    xml.write_bytes(CAR_XML.read_bytes())
    assert make_case("brake", model_xml=xml).key == make_case("brake").key  # same bytes
    xml.write_bytes(CAR_XML.read_bytes() + b"<!-- edited -->\n")
    assert make_case("brake", model_xml=xml).key != make_case("brake").key


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dt": 0.0}, "simulate.dt must be a finite number in (0, 0.005] s, got 0.0"),
        ({"dt": DT_MAX * 2}, "simulate.dt must be a finite number in (0, 0.005] s, got 0.01"),
        ({"dt": True}, "simulate.dt must be a finite number in (0, 0.005] s, got True"),
        ({"seed": 1.5}, "simulate.seed must be an integer in [0, 4294967295], got 1.5"),
        ({"seed": True}, "simulate.seed must be an integer in [0, 4294967295], got True"),
        ({"overrides": {"mass": True}}, "Scenario('brake').mass must be a finite number"),
        (
            {"overrides": {"mu_noise": 0.5}},
            "Scenario('brake').mu_noise must be a finite number in [0, 0.5), got 0.5",
        ),
        (
            {"overrides": {"drag_area": -1.0}},
            "CarParams.drag_area must be a finite number in [0, 2] m^2, got -1.0",
        ),
        (
            {"overrides": {"rolling_resistance_on": "road"}},
            "CarParams.rolling_resistance_on must be one of body, wheel; got 'road'",
        ),
        (
            {"overrides": {"colour": "red", "masss": 1}},
            "unknown override 'colour', 'masss'; valid: ",
        ),
    ],
)
def test_bad_input_names_the_field_and_the_value(kwargs, message):
    with pytest.raises(InputError) as exc:
        make_case("brake", **kwargs)
    assert str(exc.value).startswith(message)
    if "unknown override" in message:
        assert all(name in str(exc.value) for name in OVERRIDES)
