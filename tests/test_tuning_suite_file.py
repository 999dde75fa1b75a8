"""Suite files (``tuning.suite_file``): the shipped suites parse, variants are drawn
reproducibly (Latin hypercube, one stream per key), and every problem of a bad file gets
one line."""

from __future__ import annotations

import numpy as np
import pytest
from test_tuning_suite import SMALL  # the small mixed-sensor suite of those tests

from models.errors import InputError
from tuning.suite_file import draw, load, loads, names


def test_shipped_suites_are_registered_and_parse():
    assert {"train", "test"} <= set(names())
    train, test = load("train"), load("test")
    assert train.source == "package:train" and len(train) >= 24
    assert len(set(train.labels)) == len(train) and len(set(test.labels)) == len(test)
    assert len(test) >= 12


def test_variant_draws_are_reproducible_and_independent_per_key():
    a, b = loads(SMALL), loads(SMALL)
    assert [c.to_dict() for c in a] == [c.to_dict() for c in b]
    assert a.digest() == b.digest()
    # another seed: other draws
    c = loads(SMALL.replace("seed = 7", "seed = 8"))
    assert c.digest() != a.digest()
    # a new varied key leaves the other keys' draws as they were
    d = loads(SMALL.replace("[vary]", "[vary]\nmu = [0.8, 1.0]"))
    for x, y in zip(a, d):
        assert x.overrides.get("mass") == y.overrides.get("mass")
        assert x.mismatch == y.mismatch and x.encoder == y.encoder


def test_nominal_first_and_latin_hypercube_strata():
    s = loads(SMALL)
    c0 = s.cases[0]
    assert c0.label == "chicane-60#0"
    assert "mass" not in c0.overrides and c0.mismatch == {"radius": 1.0, "inertia": 1.0}
    assert c0.encoder_name == "enc-2048-noisy"
    masses = sorted(c.overrides["mass"] for c in s.cases[1:])
    # one draw in each third of [1100, 1400]
    assert [int((m - 1100.0) // 100.0) for m in masses] == [0, 1, 2]
    seq = np.random.SeedSequence(3)
    v = draw(("range", [0.0, 1.0]), 50, seq)
    assert sorted(int(x * 50) for x in v) == list(range(50))
    ch = draw(("choice", ["a", "a", "b"]), 6, np.random.SeedSequence(4))
    assert sorted(ch) == ["a"] * 4 + ["b"] * 2  # repeating an item weights it


def test_every_problem_of_a_file_gets_its_own_line():
    bad = """
name = "bad"
colour = "red"
[vary]
mass = [1400.0, 1100.0]
[[scenario]]
name = "mu-step"
vary = { mu = [0.8, 1.0] }
[[scenario]]
name = "brake"
variants = 0
[[scenario]]
name = "chicane-60"
set = { encoder = "laser" }
vary = { duration = [1.0, 2.0] }
[[scenario]]
name = "nowhere"
"""
    with pytest.raises(InputError) as exc:
        loads(bad, source="bad.toml")
    msg = str(exc.value)
    lines = msg.splitlines()
    assert lines[0] == "suite bad.toml: 8 problems", msg
    body = "\n".join(lines[1:])
    for part in (
        "unknown key(s) colour",
        "scenario[0] (mu-step).vary.mass: a range [low, high] needs low < high",
        "mu would replace the 3 surfaces of mu-step",
        "scenario[1] (brake).variants: must be an integer in [1, 1000], got 0",
        "scenario[2] (chicane-60).set.encoder: unknown sensor 'laser'",
        "scenario[2] (chicane-60).vary.duration: cannot vary (a batch shares it)",
        "scenario[3] (nowhere).name: unknown scenario 'nowhere'",
    ):
        assert part in body, (part, msg)


@pytest.mark.parametrize(
    "text, message",
    [
        ("name = 'x'", "suite <string>: scenario: needs at least one [[scenario]] entry"),
        ("name = 'x'\n[[scenario]]\nname = 'brake'\nset = { masss = 1.0 }", "set.masss: unknown"),
        ("name = 'x'\n[[scenario]]\nname = 'brake'\nvary = { mass = 1200.0 }", "under set"),
        ("name = 'x'\n[[scenario]]\nname = 'brake'\nset = { mass = -5.0 }", "mass must be"),
        ("name = 'x'\n[[scenario]]\nfile = 'x.csv'", "must be a path ending in .npz"),
        ("name = 'x'\n[[scenario]]\nname = 'brake'\nfile = 'a.npz'", "exactly one of name"),
        ("name = 'x'\nnot toml [", "not valid TOML"),
        ("name = 'x'\nx = " + "[" * 5000 + "]" * 5000, "nested more than 32 levels deep"),
        ("name = 'x'\nx = " + "9" * 5000, "an integer of more than 4300 digits"),
        (
            "name = 'x'\n[[scenario]]\nname = 'brake'\n[[scenario]]\nname = 'brake'",
            "label 'brake' is used by another entry",
        ),
        (
            "name = 'x'\n[[scenario]]\nname = 'brake'\nlabel = \"a\\nb\"",
            "label: must be 1 to 64 printable characters on one line",
        ),
        (
            "name = 'x'\n[[scenario]]\nname = 'brake'\nlabel = '" + "x" * 65 + "'",
            "label: must be 1 to 64 printable characters on one line",
        ),
        ("name = \"a\\nb\"\n[[scenario]]\nname = 'brake'", "name: must be 1 to 64 printable"),
        ("name = 'x'\nsensor = 'laser'\n[[scenario]]\nname = 'brake'", "unknown sensor class"),
        (
            "name = 'x'\nsensor = 'abs-48'\nencoder = 'enc-2048'\n[[scenario]]\nname = 'brake'",
            "encoder: must be the suite's sensor class 'abs-48' (or left out), got 'enc-2048'",
        ),
        (
            "name = 'x'\nsensor = 'abs-48'\n[vary]\nnoise_std = [0.0, 0.001]\n"
            "[[scenario]]\nname = 'brake'",
            "vary.noise_std: a suite of one sensor class (abs-48) varies car, road and scenario",
        ),
        (
            "name = 'x'\nsensor = 'abs-48'\n[[scenario]]\nname = 'brake'\n"
            "set = { encoder = 'enc-2048' }",
            "set.encoder: scenario brake: a suite of one sensor class (abs-48) varies car",
        ),
    ],
)
def test_bad_suites_are_refused_with_one_line(text, message):
    with pytest.raises(InputError, match=None) as exc:
        loads(text)
    assert message in str(exc.value)


def test_unknown_suite_name_lists_the_shipped_ones():
    with pytest.raises(InputError, match="neither a shipped suite"):
        load("no-such-suite")


def test_a_suite_of_one_class_reads_it_everywhere_with_its_own_edge_phase_per_case():
    s = loads("name = 'x'\nsensor = 'abs-48'\n[[scenario]]\nname = 'brake'\nvariants = 3")
    assert s.sensor == "abs-48" and {c.encoder_name for c in s} == {"abs-48"}
    assert len({c.encoder.seed for c in s}) == 3  # each case its own edge phase
    mixed = loads(SMALL)
    assert mixed.sensor == "mixed" and mixed.sensor_class is None


def test_a_suite_names_its_regime_and_a_study_on_it_takes_its_objectives():
    from tuning.study import StudyConfig

    assert loads(SMALL).regime == "driving"  # the default
    slip = loads(SMALL.replace("seed = 7", 'seed = 7\nregime = "slip"'))
    assert slip.regime == "slip" and slip.digest() == loads(SMALL).digest()  # same cases
    cfg = StudyConfig(observer="kalman", suite=slip, storage=":memory:")
    assert cfg.objectives == ("nrmse_force", "fast_rms") and not cfg.require_convergence
    assert StudyConfig(observer="kalman", suite=loads(SMALL)).objectives == (
        "t_settle",
        "chattering",
    )
    with pytest.raises(InputError, match="regime: unknown regime 'abs'; valid: driving, slip"):
        loads(SMALL.replace("seed = 7", 'seed = 7\nregime = "abs"'))
