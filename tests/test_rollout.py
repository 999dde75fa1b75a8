"""The front ends ``simulate`` and ``simulate_batch``: bad input, cache, batch vs serial.

The physics of the stepped car is in ``test_vehicle.py``; here every run is short and
every test that writes the cache gets a fresh one (``isolated_cache``).
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from models import SimulationError, list_scenarios, simulate, simulate_batch
from models.car import CAR_XML, GRAVITY
from models.errors import InputError
from models.rollout import OVERRIDES, batch_threads
from models.scenarios import Scenario
from models.vehicle import VehicleRun


def _cached(folder: Path) -> list[Path]:
    return sorted((folder / "trajectories").glob("*.npz"))


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, message",
    [
        (
            {"mass": 0.0},
            "Scenario('chicane-60').mass must be a finite number in [500, 3000] kg, got 0.0",
        ),
        (
            {"mass": -1200.0},
            "Scenario('chicane-60').mass must be a finite number in [500, 3000] kg, got -1200.0",
        ),
        (
            {"mass": "heavy"},
            "Scenario('chicane-60').mass must be a finite number in [500, 3000] kg, got 'heavy'",
        ),
        ({"mu": 0.0}, "Scenario('chicane-60').mu must be a finite number in [0.05, 1.5], got 0.0"),
        (
            {"mu": -0.1},
            "Scenario('chicane-60').mu must be a finite number in [0.05, 1.5], got -0.1",
        ),
        (
            {"speed": -3.0},
            "Scenario('chicane-60').speed must be a finite number in [0, 70] m/s, got -3.0",
        ),
        (
            {"duration": float("nan")},
            "Scenario('chicane-60').duration must be a finite number > 0 s, got nan",
        ),
        ({"dt": 0.0}, "simulate.dt must be a finite number in (0, 0.005] s, got 0.0"),
        ({"dt": -1e-3}, "simulate.dt must be a finite number in (0, 0.005] s, got -0.001"),
        ({"dt": 0.01}, "simulate.dt must be a finite number in (0, 0.005] s, got 0.01"),
        ({"seed": 1.5}, "simulate.seed must be an integer in [0, 4294967295], got 1.5"),
        ({"radius": -0.3}, "CarParams.radius must be a finite number in [0.2, 0.4] m, got -0.3"),
        ({"masss": 1300.0}, "unknown override 'masss'; valid: duration, speed"),
        ({"surface": "lava"}, "unknown road surface 'lava'; valid: dry, wet, snow, ice"),
    ],
)
def test_bad_input_is_one_line_naming_field_and_value_and_writes_nothing(
    kwargs, message, isolated_cache
):
    with pytest.raises(InputError) as exc:
        simulate("chicane-60", **kwargs)
    assert str(exc.value).startswith(message)
    assert "\n" not in str(exc.value)
    assert not isolated_cache.exists()


def test_overrides_lists_scenario_and_car_fields():
    assert {"mass", "mu", "speed", "duration", "surface", "radius", "drag_area"} <= set(OVERRIDES)


def test_unknown_scenario_lists_names():
    with pytest.raises(InputError) as exc:
        simulate("slalom")
    assert all(n in str(exc.value) for n in list_scenarios())


def test_missing_and_malformed_model_name_the_file(tmp_path):
    with pytest.raises(InputError, match="missing_car.xml"):
        simulate("brake", model_xml=tmp_path / "missing_car.xml")
    bad = tmp_path / "bad_car.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(InputError, match="bad_car.xml.*MJCF"):
        simulate("brake", model_xml=bad)


def test_custom_scenario_object():
    """A Scenario object runs like a registered one: at a constant 50 km/h on mu 0.8 the
    driver holds the speed and the driven wheels push the drag plus the free-rolling
    rears' rolling resistance f_rr Fz (the moment on the wheels, the default: the
    contact forces together balance the drag alone)."""
    sc = Scenario("cruise", "constant 50 km/h", 1.0, 50 / 3.6, mu=0.8)
    tr = simulate(sc, cache=False)
    assert tr.meta["scenario"] == "cruise" and tr.meta["scenario_params"]["mu"] == 0.8
    assert tr.n == 1001
    np.testing.assert_allclose(tr.vx, 50 / 3.6, rtol=1e-4)
    car = tr.meta["car"]
    road = 0.5 * car["air_density"] * car["drag_area"] * tr.vx**2
    assert car["rolling_resistance_on"] == "wheel"
    road += car["rolling_resistance"] * tr.fz[:, 2:].sum(axis=1)
    np.testing.assert_allclose(tr.fx[:, :2].sum(axis=1), road, rtol=0.01)


# -- cache -------------------------------------------------------------------------------
def test_cache_hits_for_same_inputs_and_misses_for_changed_ones(isolated_cache, monkeypatch):
    a = simulate("brake", duration=0.5)
    assert len(_cached(isolated_cache)) == 1

    def no_run(*a, **k):
        raise AssertionError("cache miss")

    with monkeypatch.context() as mp:
        mp.setattr(VehicleRun, "run", no_run)
        b = simulate("brake", duration=0.5)  # hit: no simulation
        b_int = simulate("brake", duration=0.5, mass=1200)  # an int is the same key
    np.testing.assert_array_equal(a.omega, b.omega)
    assert b.meta == a.meta and b_int.meta["cache_key"] == a.meta["cache_key"]
    for change in ({"mass": 1300.0}, {"dt": 5e-4}, {"seed": 1}, {"mu": 0.9}):
        simulate("brake", duration=0.5, **change)
    assert len(_cached(isolated_cache)) == 5
    # a changed model file (one byte: a comment) is a changed input
    xml = isolated_cache.parent / "car_copy.xml"
    xml.write_bytes(CAR_XML.read_bytes() + b"<!-- edited -->\n")
    c = simulate("brake", duration=0.5, model_xml=xml)
    assert len(_cached(isolated_cache)) == 6
    assert c.meta["model_sha256"] != a.meta["model_sha256"]
    np.testing.assert_array_equal(c.omega, a.omega)  # same physics, different key
    assert not list((isolated_cache / "trajectories").glob(".*"))  # no temporary files left


def test_cache_false_neither_reads_nor_writes(isolated_cache):
    simulate("brake", duration=0.2, cache=False)
    assert not isolated_cache.exists()


def test_corrupt_cache_file_is_recomputed(isolated_cache):
    a = simulate("brake", duration=0.3)
    (f,) = _cached(isolated_cache)
    f.write_bytes(b"garbage")
    b = simulate("brake", duration=0.3)
    np.testing.assert_array_equal(a.fx, b.fx)
    assert f.read_bytes()[:2] == b"PK"  # rewritten as a valid .npz (a zip)


def test_a_failed_run_writes_no_cache_entry(isolated_cache):
    with pytest.raises(SimulationError):  # a 10 m turn at 72 km/h: the car tips over
        simulate(
            "straight-60",
            path={"kind": "Turn", "radius": 10.0, "start": 5.0},
            mu=1.5,
            speed=20.0,
            duration=1.0,
        )
    assert not isolated_cache.exists()


# -- batch --------------------------------------------------------------------------------
VARIANTS = [
    {"duration": 1.0},
    {"duration": 1.0, "mu": 0.7},
    {"duration": 1.0, "mass": 1400.0},
    {"duration": 1.0, "speed": 20.0, "surface": "wet"},
    {"duration": 1.0, "mu_noise": 0.05, "seed": 3},
]


@pytest.fixture(scope="module")
def batch():
    return simulate_batch("chicane-80", VARIANTS, cache=False, nthread=2)


@pytest.mark.parametrize("i", range(len(VARIANTS)))
def test_batch_member_is_bit_identical_to_the_serial_run(batch, i):
    """Serial and batch step the same kernel; only the number of simulations differs."""
    serial = simulate("chicane-80", cache=False, **VARIANTS[i])
    for f in ("phi", "omega", "fx", "fy", "fz", "drive_torque", "brake_torque", "vx", "xy"):
        np.testing.assert_array_equal(getattr(batch[i], f), getattr(serial, f), err_msg=f)
    np.testing.assert_array_equal(batch[i].slip_ratio, serial.slip_ratio)
    assert batch[i].meta == serial.meta


def test_batch_variants_are_what_they_say(batch):
    assert batch[2].meta["car"]["mass"] == 1400.0
    assert batch[1].meta["scenario_params"]["mu"] == 0.7
    assert batch[3].vx[0] == pytest.approx(20.0)
    assert batch[4].meta["seed"] == 3
    # heavier car: larger static loads in proportion to its weight
    np.testing.assert_allclose(batch[2].fz[0].sum(), 1400 * GRAVITY, rtol=0.02)


def test_batch_accepts_a_dataframe_and_shares_the_serial_cache(isolated_cache, monkeypatch):
    import pandas as pd

    df = pd.DataFrame({"mass": [1100.0, 1300.0], "duration": [0.3, 0.3]})
    out = simulate_batch("brake", df)
    assert [t.meta["car"]["mass"] for t in out] == [1100.0, 1300.0]
    assert len(_cached(isolated_cache)) == 2
    monkeypatch.setattr(VehicleRun, "run", lambda *a, **k: pytest.fail("cache miss"))
    again = simulate_batch("brake", df)
    np.testing.assert_array_equal(again[1].fx, out[1].fx)
    serial = simulate("brake", mass=1300.0, duration=0.3)  # the batch's entry
    np.testing.assert_array_equal(serial.fx, out[1].fx)


def test_batch_bad_variants_are_refused():
    with pytest.raises(
        InputError, match=r"mass must be a finite number in \[500, 3000\] kg, got -1\.0"
    ):
        simulate_batch("brake", [{"mass": -1.0}])
    with pytest.raises(InputError, match="variants"):
        simulate_batch("brake", [])
    with pytest.raises(InputError, match=r"variants\[1\] changes path or duration"):
        simulate_batch("brake", [{"duration": 1.0}, {"duration": 2.0}])
    with pytest.raises(InputError, match=r"variants\[1\] changes rolling_resistance_on"):
        simulate_batch("brake", [{}, {"rolling_resistance_on": "body"}])


def test_batch_threads_explicit_automatic_and_bad(monkeypatch):
    assert batch_threads(3) == 3
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    # one thread per idle CPU, the caller's own process counted once in the load
    for load, want in [(0.2, 2), (1.0, 2), (1.4, 2), (2.0, 1), (3.5, 1), (9.0, 1)]:
        monkeypatch.setattr(os, "getloadavg", lambda load=load: (load, load, load))
        assert batch_threads(0) == want, load
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    monkeypatch.setattr(os, "getloadavg", lambda: (3.0, 3.0, 3.0))
    assert batch_threads() == 6
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(InputError, match="nthread"):
            batch_threads(bad)
    with pytest.raises(InputError, match="nthread"):
        simulate_batch("brake", [{"duration": 0.1}], nthread=-2)


def test_benchmark_functions_smoke():
    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    import bench_simulate

    res = bench_simulate.measure(duration=0.05, nsim=2, nthread=1)
    assert set(res) == {
        "bare mj_step",
        "bare Batch.step (2 sims)",
        "serial simulate",
        "batch simulate (2 sims)",
    }
    assert all(np.isfinite(v) and v > 0 for v in res.values())
    v = bench_simulate.variants(5, 1.0, seed=3)
    assert len(v) == 5 and all(0.6 <= x["mu"] <= 1.0 for x in v)
    sl = bench_simulate.abs_ratio(duration=0.05, repeat=1)
    assert sl["abs / brake"] == pytest.approx(sl["abs-dry"] / sl["brake"])
