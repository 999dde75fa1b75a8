"""``smo-tune simulate`` through a subprocess, as a user runs it (the bad inputs through
:func:`clibatch.run_many`: the same ``main``, many commands in one child)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from clibatch import run_many

from models import Trajectory, list_scenarios

EXE = Path(sys.executable).with_name("smo-tune")


def _run(*args, env):
    return subprocess.run(
        [str(EXE), *map(str, args)], capture_output=True, text=True, env=env, timeout=120
    )


@pytest.fixture()
def env(tmp_path):
    e = dict(os.environ)
    e["SMO_TUNE_CACHE"] = str(tmp_path / "cache")
    return e


def test_list_names_every_scenario_with_a_description(env):
    p = _run("simulate", "--list", env=env)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == list_scenarios()
    assert all(len(ln.split()) > 3 for ln in lines)


def test_simulate_writes_trajectory_and_plot(env, tmp_path):
    out, png = tmp_path / "run" / "b.npz", tmp_path / "run" / "b.png"
    p = _run(
        "simulate",
        "--scenario",
        "brake",
        "--set",
        "duration=1.5",
        "--set",
        "mass=1300",
        "--out",
        out,
        "--plot",
        png,
        env=env,
    )
    assert p.returncode == 0, p.stderr
    tr = Trajectory.load(out)
    assert tr.meta["scenario"] == "brake" and tr.meta["car"]["mass"] == 1300
    assert tr.n == 1501
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert np.all(np.isfinite(tr.fx))
    assert "brake" in p.stdout and str(out) in p.stdout


BAD_SIMULATE = [
    (("--scenario", "slalom", "--out", "x.npz"), "chicane-60"),
    (("--scenario", "brake", "--out", "x.csv"), "--out"),
    (("--scenario", "brake", "--out", "x.npz", "--dt", "0.02"), "dt"),
    (("--scenario", "brake", "--out", "x.npz", "--set", "mass=-5"), "mass"),
    (("--scenario", "brake", "--out", "x.npz", "--set", "mu=0"), "mu"),
    (("--scenario", "brake", "--out", "x.npz", "--set", "colour=red"), "colour"),
    (("--scenario", "brake", "--out", "x.npz", "--plot", "x.jpg"), "--plot"),
    (("--out", "x.npz"), "--scenario"),
]


@pytest.fixture(scope="module")
def bad_simulate_runs(tmp_path_factory):
    """Every case of ``BAD_SIMULATE`` in one child (:func:`clibatch.run_many`), each in
    an empty working folder of its own that is also its cache folder's parent."""
    jobs, folders = [], []
    for i, (args, _) in enumerate(BAD_SIMULATE):
        work = tmp_path_factory.mktemp(f"bad-simulate-{i}")
        jobs.append(
            {"argv": ["simulate", *args], "cwd": work, "env": {"SMO_TUNE_CACHE": work / "cache"}}
        )
        folders.append(work)
    return list(zip(run_many(jobs), folders, strict=True))


@pytest.mark.parametrize("args, needle", BAD_SIMULATE)
def test_bad_input_exit_2_one_line_nothing_written(bad_simulate_runs, args, needle):
    p, work = bad_simulate_runs[BAD_SIMULATE.index((args, needle))]
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smo-tune simulate: error:")
    assert needle in lines[0]
    assert list(work.iterdir()) == []  # no output, no cache


def test_unstable_run_exits_1_and_writes_nothing(env, tmp_path):
    out = tmp_path / "x.npz"
    p = _run(
        "simulate",
        "--scenario",
        "straight-60",
        "--set",  # a 10 m radius turn at 72 km/h with mu 1.5: the car tips over
        'path={"kind": "Turn", "radius": 10.0, "start": 5.0}',
        "--set",
        "mu=1.5",
        "--set",
        "speed=20",
        "--set",
        "duration=1",
        "--out",
        out,
        env=env,
    )
    assert p.returncode == 1
    assert "off the ground" in p.stderr and "t = " in p.stderr
    assert not out.exists()


def test_rolling_resistance_on_the_wheel_is_a_set_option(env, tmp_path):
    """By default (and with ``--set rolling_resistance_on=wheel``) the rolling moment is on
    the spin joints: the residual of the spin law; ``--set rolling_resistance_on=body``
    puts it on the chassis, and the spin law closes without it."""
    from models.tire import TireParams, rolling_resistance_moment

    args = ("simulate", "--scenario", "straight-60", "--set", "duration=0.3")
    for mode in ("wheel", "body"):
        out = tmp_path / f"rr-{mode}.npz"
        extra = ("--set", "rolling_resistance_on=body") if mode == "body" else ()
        p = _run(*args, *extra, "--out", out, env=env)
        assert p.returncode == 0, p.stderr
        tr = Trajectory.load(out)
        assert tr.meta["car"]["rolling_resistance_on"] == mode
        dt = tr.t[1] - tr.t[0]
        lhs = tr.inertia * np.diff(tr.omega, axis=0) / dt
        rhs = tr.drive_torque - tr.brake_torque - tr.radius * tr.fx
        m_rr = rolling_resistance_moment(tr.omega, tr.fz, TireParams(), tr.radius)[:-1]
        res = (rhs[:-1] - lhs).mean(axis=0)
        want = m_rr.mean(axis=0) if mode == "wheel" else 0.0
        np.testing.assert_allclose(res, want, rtol=0, atol=0.05 * m_rr.mean())
    bad = _run(*args, "--set", "rolling_resistance_on=road", "--out", out, env=env)
    assert bad.returncode == 2 and "rolling_resistance_on must be one of body, wheel" in bad.stderr
