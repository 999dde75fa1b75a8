"""Documented ranges of every simulation input: listed, checked before anything runs,
physically supported at their bounds, and one line (exit 2) for anything outside."""

from __future__ import annotations

import numpy as np
import pytest
from clibatch import run_many

import models
from models import limits
from models.case import EXAMPLES, OVERRIDES, override_table
from models.encoder import Encoder
from models.errors import InputError
from models.rollout import simulate_batch
from studies.cli import main

GARBAGE = ["abc", "1e300", "-1e300", "-1", "nan", "[[[]]]", '{"x": 1}', "true", '"dry"']


def _simulate(capsys, tmp_path, *sets, scenario="straight-60"):
    argv = ["simulate", "-q", "--scenario", scenario, "--no-cache", "--out"]
    argv += [str(tmp_path / "x.npz"), "--set", "duration=0.05"]
    for s in sets:
        argv += ["--set", s]
    capsys.readouterr()
    rc = main(argv)
    return rc, capsys.readouterr().err


def test_every_override_is_listed_with_an_example_a_range_and_a_reason(capsys):
    assert main(["simulate", "--ranges"]) == 0
    out = capsys.readouterr().out
    assert [k for k, *_ in override_table()] == list(OVERRIDES)
    for key, what, example, why in override_table():
        assert f"--set {key}={example}" in out and what in out and why in out
    for key, r in limits.RANGES.items():
        assert key in out and r.text() in out and len(r.why) > 10, key


@pytest.mark.parametrize("key", OVERRIDES)
def test_every_listed_override_parses_its_example(key, capsys, tmp_path):
    rc, err = _simulate(capsys, tmp_path, f"{key}={EXAMPLES[key]}")
    assert rc == 0, err
    tr = models.Trajectory.load(tmp_path / "x.npz")
    assert np.isfinite(tr.fx).all()


@pytest.mark.parametrize("key", OVERRIDES)
def test_every_listed_override_refuses_garbage_with_one_line_naming_it(key, capsys, tmp_path):
    for value in GARBAGE:
        if key == "surface" and value == '"dry"':
            continue  # a valid surface
        rc, err = _simulate(capsys, tmp_path, f"{key}={value}")
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, (key, value, err)
        assert lines[0].startswith("smo-tune simulate: error: ") and key in lines[0], lines[0]
    assert not (tmp_path / "x.npz").exists()


ABSURD = [
    (["--set", "duration=1e6"], "1e+09 samples (about 700 GB of memory)"),
    (["--dt", "1e-9"], "6e+09 samples (about 4.2 TB of memory)"),
    (["--set", "speed=2777.8"], "speed must be a finite number in [0, 70] m/s, got 2777.8"),
    (["--set", "mass=1e9"], "mass must be a finite number in [500, 3000] kg"),
    (["--set", "mass=0"], "mass must be a finite number in [500, 3000] kg, got 0.0"),
    (["--set", "mass=-1200"], "mass must be a finite number in [500, 3000] kg"),
    (["--set", "radius=0"], "radius must be a finite number in [0.2, 0.4] m, got 0"),
    (["--set", "phases=[[0, 8.0]]"], "the target speed reaches 75.78 m/s (273 km/h) at t = 6"),
]


@pytest.fixture(scope="module")
def absurd_runs(tmp_path_factory):
    """Every case of ``ABSURD`` through the CLI, all in one child
    (:func:`clibatch.run_many`), each with a folder (output, cache) of its own."""
    jobs, folders = [], []
    for i, (args, _) in enumerate(ABSURD):
        d = tmp_path_factory.mktemp(f"absurd-{i}")
        argv = ["simulate", "--scenario", "brake", "--out", d / "x.npz", *args]
        jobs.append({"argv": argv, "env": {"SMO_TUNE_CACHE": d / "cache"}})
        folders.append(d)
    return list(zip(run_many(jobs), folders, strict=True))


@pytest.mark.parametrize("args, words", ABSURD)
def test_absurd_inputs_exit_2_with_one_line_before_anything_runs(absurd_runs, args, words):
    p, d = absurd_runs[ABSURD.index((args, words))]
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], p.stderr
    assert not (d / "x.npz").exists() and not (d / "cache").exists()


def test_a_target_profile_beyond_the_speed_range_is_refused():
    with pytest.raises(
        InputError, match=r"target speed reaches 75\.\d+ m/s \(27\d km/h\) at t = 10 s"
    ):
        models.simulate("straight-60", phases=[[0.0, 5.87]], duration=10.0)
    with pytest.raises(InputError, match=r"phases\[0\]: SpeedPhase.v_stop must be"):
        models.simulate("straight-60", phases=[[0.0, 5.0, 80.0]])


def test_a_batch_is_capped_over_all_its_runs(isolated_cache):
    with pytest.raises(InputError, match=r"^2000 runs of duration 6 s at dt 0\.001 s is 1\.2e\+07"):
        simulate_batch("brake", [{}] * 2000)


@pytest.mark.parametrize(
    "overrides",
    [
        {"speed": 70.0, "path": {"kind": "Straight"}},
        {"mass": 500.0},
        {"mass": 3000.0},
        {"mu": 0.05},
        {"mu": 1.5},
        {"radius": 0.2},
        {"radius": 0.4},
        {"initial_height": 0.15},
        {"drag_area": 2.0, "air_density": 1.5, "rolling_resistance": 0.05},
    ],
    ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()),
)
def test_the_bounds_themselves_simulate_to_physical_trajectories(overrides, isolated_cache):
    tr = models.simulate("straight-60", duration=1.5, cache=False, **overrides)
    assert all(np.isfinite(getattr(tr, k)).all() for k in ("fx", "fz", "omega", "vx"))
    g = 9.81
    mass = overrides.get("mass", 1200.0)
    # the car stays on its wheels: the loads carry its weight on average over the run
    np.testing.assert_allclose(tr.fz.sum(axis=1)[tr.t > 1.0].mean(), mass * g, rtol=0.05)
    v0 = overrides.get("speed", 60 / 3.6)
    np.testing.assert_allclose(tr.vx[0], v0, rtol=1e-6)


def test_encoder_ranges():
    with pytest.raises(InputError, match=r"^Encoder.counts_per_rev must be an integer in"):
        Encoder(counts_per_rev=2**24 + 1)
    with pytest.raises(InputError, match=r"^Encoder.noise_std must be a finite number in \[0, "):
        Encoder(noise_std=4.0)
    with pytest.raises(InputError, match=r"^Encoder.rate must be a finite number in \(0, 1e\+06\]"):
        Encoder(rate=2e6)
    Encoder(counts_per_rev=2**24, noise_std=np.pi, rate=1e6)  # the bounds are valid


def test_paths_and_surfaces_from_json_forms_equal_the_objects():
    from models.scenarios import Chicane, SpeedPhase, scenario

    sc = scenario("brake")
    a = sc.replace(
        path={"kind": "Chicane", "offset": 2.0},
        phases=[[1.0, -5.0, 10.0]],
        surfaces=[[0, "dry"], [30, "wet"]],
    )
    b = sc.replace(
        path=Chicane(offset=2.0),
        phases=(SpeedPhase(1.0, -5.0, 10.0),),
        surfaces=((0.0, "dry"), (30.0, "wet")),
    )
    assert a == b and a.to_dict() == b.to_dict()


@pytest.mark.parametrize(
    "value, words",
    [
        ("1" * 5000, "--set mass: an integer of more than 4300 digits; integers are 64-bit"),
        ("1" * 400, "--set mass: an integer of ~400 digits is outside the 64-bit integer range"),
        ("[" * 100_000, "--set mass: arrays and tables nested more than 32 levels deep"),
        ("[" * 40 + "]" * 40, "--set mass: arrays and tables nested more than 32 levels deep"),
        ('{"a":' * 50 + "1" + "}" * 50, "nested more than 32 levels deep; at most 32"),
    ],
    ids=["5000-digits", "400-digits", "unclosed-deep", "closed-deep", "objects"],
)
def test_a_huge_or_deeply_nested_set_value_is_one_line(value, words, capsys, tmp_path):
    rc, err = _simulate(capsys, tmp_path, f"mass={value}")
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err[:500]
    assert lines[0].startswith("smo-tune simulate: error: ") and words in lines[0], lines[0]
    assert len(lines[0]) < 300 and not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("seed", [-1, 2**32, 2**70])
def test_simulate_refuses_a_seed_outside_0_to_2_32(seed, capsys, tmp_path):
    rc, err = _simulate(capsys, tmp_path, scenario="brake")  # the valid run first
    assert rc == 0, err
    capsys.readouterr()
    argv = ["simulate", "-q", "--scenario", "brake", "--no-cache", "--seed", str(seed)]
    rc = main([*argv, "--out", str(tmp_path / "y.npz"), "--set", "duration=0.05"])
    err = capsys.readouterr().err
    assert rc == 2 and err == (
        f"smo-tune simulate: error: --seed must be an integer in [0, 4294967295], got {seed}\n"
    )
    assert not (tmp_path / "y.npz").exists()
    with pytest.raises(InputError, match=r"^simulate.seed must be an integer in \[0, 4294967295\]"):
        models.simulate("brake", seed=seed, duration=0.05, cache=False)


def test_parse_json_and_toml_bound_depth_and_integers():
    deep = limits.MAX_DEPTH
    ok = "[" * deep + "]" * deep
    assert limits.parse_json(ok, "x") is not None
    assert limits.parse_toml(f"a = {ok}", "x")["a"] is not None
    for text in ("[" * (deep + 1) + "]" * (deep + 1), "[" * 5000 + "]" * 5000):
        with pytest.raises(InputError, match=r"^x: arrays and tables nested more than 32"):
            limits.parse_json(text, "x")
        with pytest.raises(InputError, match=r"^f.toml: arrays and tables nested more than 32"):
            limits.parse_toml(f"a = {text}", "f.toml")
    # dotted keys nest tables without recursion in the parser; the walk still counts them
    with pytest.raises(InputError, match="nested more than 32 levels"):
        limits.parse_toml("[" + ".".join(["t"] * 5000) + "]\nx = 1", "f.toml")
    with pytest.raises(InputError, match="f.toml: an integer of more than 4300 digits"):
        limits.parse_toml("a = " + "9" * 5000, "f.toml")
    with pytest.raises(InputError, match=r"f.toml: 9223372036854775808 is outside the 64-bit"):
        limits.parse_toml(f"a = {2**63}", "f.toml")
    assert limits.parse_toml(f"a = {2**63 - 1}", "f.toml") == {"a": 2**63 - 1}
    with pytest.raises(InputError, match="f.toml: not valid TOML"):
        limits.parse_toml("a = [", "f.toml")
