"""Scenario suites (``tuning.suite``): the shipped suites' content, cases, simulation.

The shipped suites are checked for what docs/sensors.md asks of them (the training suite's
manoeuvres and g levels, a test suite that shares no trajectory with it); the batch
path is compared bit for bit with ``models.simulate`` on short runs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import models
from models.encoder import ENCODERS
from models.errors import InputError
from models.trajectory import Trajectory
from tuning import suite
from tuning.suite import SENSOR_SUITES, Suite
from tuning.suite_file import load, loads

G = 9.81

SMALL = """
name = "small"
seed = 7
encoder = "enc-2048-noisy"
[vary]
mass = [1100.0, 1400.0]
model_inertia = [0.9, 1.1]
encoder = ["enc-2048-noisy", "abs-48"]
[[scenario]]
name = "chicane-60"
variants = 4
set = { duration = 0.3 }
"""


def _ax_g(traj: Trajectory) -> tuple[float, float]:
    """Peak braking and acceleration [g] of the 0.2 s moving average of ``ax``."""
    k = int(round(0.2 / traj.dt))
    ax = np.convolve(traj.ax, np.ones(k) / k, mode="valid")
    return -float(ax.min()) / G, float(ax.max()) / G


def _sub(s: Suite, entry: str) -> Suite:
    return dataclasses.replace(s, cases=tuple(c for c in s if c.entry == entry))


# -- the shipped suites ----------------------------------------------------------------


@pytest.mark.parametrize("sensor", list(SENSOR_SUITES))
def test_training_suites_hold_the_manoeuvres_and_one_sensor_class(sensor):
    train = load(SENSOR_SUITES[sensor][0])
    entries = {c.scenario for c in train}
    assert {"chicane-60", "chicane-80", "brake", "accelerate", "mu-step", "drive-cycle"} <= entries
    for e in entries:
        assert sum(c.scenario == e for c in train) >= 4  # variants of each
    # one sensor class for every case: the suite varies car, road and scenario only
    assert train.sensor == sensor and {c.encoder_name for c in train} == {sensor}
    assert all(c.encoder.noise_std == 0.0 for c in train)
    # each case measures with its own seed (its own edge phase); variants change the
    # plant and the model
    assert len({c.encoder.seed for c in train}) == len(train)
    assert len({c.mismatch["inertia"] for c in train}) > len(entries)
    assert len({c.tire_stiffness for c in train}) >= 2
    # mu-step keeps its friction step
    assert all("mu" not in c.overrides for c in train if c.scenario == "mu-step")


@pytest.mark.parametrize("sensor", list(SENSOR_SUITES))
def test_train_and_test_share_no_trajectory_and_one_class(sensor):
    train, test = (load(n) for n in SENSOR_SUITES[sensor])
    assert train.sensor == test.sensor == sensor
    k_train = {c.truth_key() for c in train}
    k_test = {c.truth_key() for c in test}
    assert len(k_train) == len(train)  # every case its own ground truth
    assert not k_train & k_test
    # nor a scenario run as the training suite runs it: each test entry differs in what
    # the car does (speed, surface, mass range, another scenario)
    assert "brake-in-turn" in {c.scenario for c in test}
    assert "brake-in-turn" not in {c.scenario for c in train}
    assert "chicane-100" in {c.scenario for c in test}
    masses_train = [c.overrides.get("mass", 1200.0) for c in train]
    masses_test = [c.overrides.get("mass", 1200.0) for c in test]
    assert min(masses_test) < min(masses_train) and max(masses_test) > max(masses_train)


def test_the_classes_share_their_cases_and_differ_in_the_sensor_only():
    """train-abs-48 is train read by the ABS ring: the same ground truth, case by case."""
    for a, b in zip(SENSOR_SUITES["enc-2048"], SENSOR_SUITES["abs-48"]):
        sa, sb = load(a), load(b)
        assert [c.truth_key() for c in sa] == [c.truth_key() for c in sb]
        assert [c.mismatch for c in sa] == [c.mismatch for c in sb]
        assert {c.encoder_name for c in sa} == {"enc-2048"}
        assert {c.encoder_name for c in sb} == {"abs-48"}


def test_training_suite_brakes_at_half_a_g_and_accelerates_at_0_3_g():
    train = load("train")
    for c, traj in _sub(train, "brake").trajectories().items():
        brake, _ = _ax_g(traj)
        assert brake >= 0.5, (c, brake)
    for c, traj in _sub(train, "accelerate").trajectories().items():
        _, acc = _ax_g(traj)
        assert acc >= 0.3, (c, acc)


# -- variants --------------------------------------------------------------------------


def test_case_encoder_noise_and_model_are_what_the_file_says():
    s = loads(SMALL.replace("[vary]", "[vary]\nnoise_std = [0.002, 0.003]"))
    for c in s.cases[1:]:
        assert 0.002 <= c.encoder.noise_std < 0.003
        assert c.encoder.counts_per_rev == ENCODERS[c.encoder_name].counts_per_rev
        assert 0.9 <= c.mismatch["inertia"] < 1.1


def test_speed_in_kmh_and_tire_stiffness():
    s = loads(
        """
name = "x"
[[scenario]]
name = "chicane-60"
set = { speed_kmh = 72.0, tire_stiffness = 0.8, duration = 1.0 }
"""
    )
    (c,) = s.cases
    assert c.overrides["speed"] == pytest.approx(20.0)
    base = models.tire.TireParams()
    assert c.tire().longitudinal.B == pytest.approx(0.8 * base.longitudinal.B)
    assert c.tire().longitudinal.D == base.longitudinal.D


# -- validation ------------------------------------------------------------------------


# -- simulation ------------------------------------------------------------------------
def test_batch_member_equals_the_serial_run(isolated_cache):
    s = loads(SMALL.replace("[vary]", "[vary]\ntire_stiffness = { choice = [1.0, 0.9] }"))
    trajs = s.trajectories(cache=False)
    assert list(trajs) == s.labels
    for c in s.cases:
        ref = models.simulate(
            c.scenario, seed=c.road_seed, tire=c.tire(), cache=False, **c.overrides
        )
        got = trajs[c.label]
        for f in ("t", "phi", "omega", "fx", "fz", "drive_torque", "brake_torque", "vx"):
            np.testing.assert_array_equal(getattr(got, f), getattr(ref, f), err_msg=f)
        np.testing.assert_array_equal(got.inertia, ref.inertia)


def test_cases_with_one_ground_truth_share_one_simulation(isolated_cache):
    s = loads(
        """
name = "x"
[vary]
encoder = ["abs-48", "enc-2048"]
model_radius = [0.98, 1.02]
[[scenario]]
name = "chicane-60"
variants = 3
set = { duration = 0.2 }
"""
    )
    assert s.uncached() == 1  # three cases, one ground truth, nothing cached yet
    trajs = s.trajectories()
    assert len({id(t) for t in trajs.values()}) == 1
    assert len(list((isolated_cache / "trajectories").glob("*.npz"))) == 1
    assert s.uncached() == 0
    assert len({c.truth_key() for c in s}) == 1


def test_external_trajectory_files(tmp_path, isolated_cache):
    traj = models.simulate("chicane-60", duration=0.2)
    traj.save(tmp_path / "mine.npz")
    text = """
name = "ext"
[[scenario]]
file = "mine.npz"
variants = 2
vary = { model_inertia = [0.9, 1.1] }
"""
    (tmp_path / "s.toml").write_text(text)
    s = load(tmp_path / "s.toml")
    assert s.labels == ["mine#0", "mine#1"]
    got = s.trajectories()
    np.testing.assert_array_equal(got["mine#1"].fx, traj.fx)
    assert s.cases[0].truth_key().startswith("npz:")
    # a file is not re-simulated: no simulation keys
    (tmp_path / "t.toml").write_text(text.replace("model_inertia", "mass"))
    with pytest.raises(InputError, match="a trajectory file is not re-simulated"):
        load(tmp_path / "t.toml")
    (tmp_path / "u.toml").write_text(text.replace("mine.npz", "gone.npz"))
    with pytest.raises(InputError, match="does not exist"):
        load(tmp_path / "u.toml")


def test_to_frame_lists_every_case():
    s = loads(SMALL)
    f = s.to_frame()
    assert list(f["label"]) == s.labels
    assert {"mass", "encoder", "model_radius", "model_inertia", "seed"} <= set(f.columns)
    assert suite.DEFAULT_TRAIN == "train" and suite.DEFAULT_TEST == "test"


def test_main_job_suites_are_cuts_of_the_shipped_ones_and_stay_disjoint():
    """The main job's suites: the same entries as train / test, fewer cases, and no
    ground truth shared between any training and any test suite."""
    train, test = load("train"), load("test")
    mtrain, mtest = load("main-train"), load("main-test")
    assert {c.entry for c in mtrain} == {c.entry for c in train}
    assert {c.entry for c in mtest} == {c.entry for c in test}
    assert len(mtrain) < len(train) and len(mtest) < len(test)
    # the nominal training cases are the full suite's (same seed, same scenarios)
    nominal = {c.truth_key() for c in train if c.variant == 0}
    assert nominal <= {c.truth_key() for c in mtrain}
    assert mtrain.sensor == mtest.sensor == "enc-2048"
    for name in ("main-train-abs-48", "main-test-abs-48"):
        cut, full = load(name), load(name.replace("main-", ""))
        assert cut.sensor == "abs-48" and {c.entry for c in cut} == {c.entry for c in full}
    k_train = {c.truth_key() for s in (train, mtrain) for c in s}
    k_test = {c.truth_key() for s in (test, mtest) for c in s}
    assert not k_train & k_test


def test_slip_suites_vary_the_car_and_share_no_case_with_their_test_suites():
    """The slip-control suites (ABS / TCS scenarios): one sensor class per pair, the car
    varied over 1100-1800 kg and other roads and speeds, no ground truth in common
    between any training and any test suite, and the main job's cuts are cuts."""
    from models.scenarios import scenario as get

    pairs = [("train-slip", "test-slip"), ("train-slip-abs-48", "test-slip-abs-48")]
    pairs.append(("main-train-slip", "main-test-slip"))
    k_train, k_test = set(), set()
    for tr_name, te_name in pairs:
        train, test = load(tr_name), load(te_name)
        assert train.sensor == test.sensor == ("abs-48" if "abs-48" in tr_name else "enc-2048")
        for s in (train, test):
            assert all(get(c.scenario).slip_control != "off" for c in s)
            f = s.to_frame()
            drawn = f["mass"].dropna()
            assert drawn.between(1100.0, 1800.0).all()
            if not tr_name.startswith("main-"):
                assert drawn.max() - drawn.min() > 300
                assert f["mu"].dropna().nunique() > 2 and f["speed"].dropna().nunique() > 2
        k_train |= {c.truth_key() for c in train}
        k_test |= {c.truth_key() for c in test}
    assert not k_train & k_test
    # the same cases for both sensor classes; the main job's nominal cases are the full one's
    same = [c.truth_key() for c in load("train-slip")]
    assert same == [c.truth_key() for c in load("train-slip-abs-48")]
    cut = {c.truth_key() for c in load("main-train-slip")}
    assert {c.truth_key() for c in load("train-slip") if c.variant == 0} <= cut
