"""Torque classes in suites, the objective, presets and the CLIs (models.torque).

A suite's ``torque`` key (default ``exact``) measures every case's drive and brake
torques with that class, seeded per case; ``exact`` leaves a suite, its digest and every
figure as they were. The objective observes each case with its own torques: checked
against a direct ``smo.observe`` on a trajectory whose torques were swapped for the
measured ones.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import smo
from models.errors import InputError
from models.synthetic import synthetic
from models.torque import measured
from studies.cli import main
from tuning.objective import Evaluator
from tuning.pareto import preset_from_row
from tuning.space import SearchSpace
from tuning.study import StudyConfig
from tuning.suite_file import loads

SUITE = """
name = "brakes"
seed = 2
encoder = "ideal"
[[scenario]]
file = "brake.npz"
variants = 3
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("torque")
    synthetic("step", fx=-1500.0, fx_offset=-200.0, t_step=0.4, duration=1.2).save(d / "brake.npz")
    return d


def test_a_suite_measures_every_case_with_its_class_seeded_per_case(folder):
    exact = loads(SUITE, base=folder)
    same = loads('torque = "exact"\n' + SUITE, base=folder)
    prod = loads(SUITE.replace("seed = 2", 'seed = 2\ntorque = "production"'), base=folder)
    assert exact.torque == "exact" and prod.torque == "production"
    # the default adds nothing to a case's identity: every existing suite keeps its digest
    assert exact.digest() == same.digest() and "torque" not in exact.cases[0].to_dict()
    assert prod.digest() != exact.digest()
    assert prod.digest() == exact.with_torque("production").digest()
    traj = exact.trajectories()[exact.labels[0]]
    gains = [c.torque.draw().brake_gain for c in prod]
    assert all(c.torque.seed == c.seed for c in prod)
    assert not np.array_equal(gains[0], gains[1])  # drawn per case
    for c in prod:  # the function the torque-only estimate reads
        np.testing.assert_array_equal(c.torques(traj)[1], measured(traj, c.torque)[1])
    assert exact.cases[0].torques(traj)[1] is traj.brake_torque
    assert list(prod.to_frame()["torque"]) == ["production"] * 3


def test_a_bad_torque_class_is_one_line_naming_the_valid_ones(folder):
    with pytest.raises(InputError, match="torque: unknown torque class 'ecu'; valid: exact, "):
        loads('torque = "ecu"\n' + SUITE, base=folder)
    with pytest.raises(InputError, match="valid: exact, production, ev"):
        loads(SUITE, base=folder).with_torque("ecu")


def test_the_objective_observes_each_case_with_its_own_torques(folder):
    suite = loads(SUITE, base=folder).with_torque("production")
    trajs = suite.trajectories()
    space = SearchSpace.default("kalman")
    S = space.sample_random(3, 0)
    got = Evaluator(space, trajs, torques=suite.torques())(S)
    exact = Evaluator(space, trajs)(S)
    for c in suite:
        tr = trajs[c.label]
        drive, brake = measured(tr, c.torque)
        swapped = tr.replace(drive_torque=drive, brake_torque=brake)
        m = smo.observe(swapped, space.to_gains(S, tr), init="ls-slope").metrics
        worst = m.groupby("setting")["nrmse_force"].max().to_numpy()
        np.testing.assert_allclose(got[f"nrmse_force@{c.label}"], worst, rtol=1e-9)
        assert not np.allclose(got[f"nrmse_force@{c.label}"], exact[f"nrmse_force@{c.label}"])


def test_presets_record_their_class_and_say_when_run_on_another():
    p = smo.presets.load("kalman-enc2048")
    assert p.torque is None and p.torque_note("exact") is None
    assert p.torque_note("ev") == (
        "preset kalman-enc2048 was tuned with torque class exact; running it on ev"
    )
    q = dataclasses.replace(p, torque="production")
    back = smo.presets.loads(smo.presets.dumps(q))
    assert back.torque == "production" and 'torque = "production"' in smo.presets.dumps(q)
    assert "torque" not in smo.presets.dumps(p)  # files of the default stay as they were
    with pytest.raises(InputError, match="'torque'"):
        smo.presets.loads(smo.presets.dumps(p).replace("[gains]", 'torque = "x"\n[gains]'))


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "studies.cli", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize(
    "args",
    [
        ("tune", "--observer", "sosmo", "--torque", "ecu", "--trials", "1"),
        ("sweep", "--observer", "sosmo", "--torque", "ecu", "--random", "2"),
        ("observe", "--trajectory", "x.npz", "--preset", "levant", "--torque", "ecu"),
    ],
)
def test_clis_refuse_an_unknown_class_in_one_line_before_any_work(tmp_path, args):
    out = tmp_path / "out"
    r = _cli(*args, "--out", str(out))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "'ecu'" in lines[0] and "exact, production, ev" in lines[0]
    assert not out.exists()


def test_observe_runs_a_preset_on_another_class_and_says_so(tmp_path, caplog):
    path = tmp_path / "brake.npz"
    synthetic("constant", fx=-800.0, duration=0.6).save(path)
    args = ["observe", "--trajectory", str(path), "--preset", "kalman-ideal", "--no-plots"]
    assert main([*args, "--torque", "production", "--out", str(tmp_path / "p")]) == 0
    note = "preset kalman-ideal was tuned with torque class exact; running it on production"
    assert note in caplog.text
    caplog.clear()
    assert main([*args, "--out", str(tmp_path / "e")]) == 0
    assert "torque class" not in caplog.text
    a = pd.read_csv(tmp_path / "p" / "metrics.csv")["rmse_force"]
    b = pd.read_csv(tmp_path / "e" / "metrics.csv")["rmse_force"]
    assert np.all(a > b)


def test_sweep_measures_the_suite_with_the_given_class(folder, tmp_path):
    (folder / "brakes.toml").write_text(SUITE)
    common = ["sweep", "--observer", "kalman", "--random", "2", "--seed", "1", "-q"]
    common += ["--suite", str(folder / "brakes.toml")]
    runs = {}
    for cls in ("exact", "production", None):  # None: no flag, the suite's own (exact)
        flag = ["--torque", cls] if cls else []
        assert main([*common, *flag, "--out", str(tmp_path / str(cls))]) == 0
        runs[cls] = pd.read_csv(tmp_path / str(cls) / "sweep.csv")
    pd.testing.assert_frame_equal(runs[None], runs["exact"])
    assert np.all(runs["production"]["nrmse_force"] > runs["exact"]["nrmse_force"])


def test_a_study_on_a_torque_class_exports_presets_that_record_it(folder):
    suite = loads(SUITE, base=folder)
    assert StudyConfig(observer="kalman", suite=suite).torque is None  # exact: no key
    config = StudyConfig(observer="kalman", suite=suite.with_torque("ev"))
    assert config.torque == "ev"
    assert config.identity() != StudyConfig(observer="kalman", suite=suite).identity()
    row = config.space.sample_random(1, 0).iloc[0]
    p = preset_from_row(config.space, row, "kf-ev", torque=config.torque)
    assert smo.presets.loads(smo.presets.dumps(p)).torque == "ev"
