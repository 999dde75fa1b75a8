"""The study schema: sources, the spec identity, the start names and the mismatch type."""

from __future__ import annotations

from pathlib import Path

import pytest

import smo
from models.errors import InputError
from studies import schema
from studies import spec as spec_mod


def test_source_of_a_name_or_a_trajectory_file():
    s = schema.Source.of("chicane-60", dt=2e-3, t_end=3.0, surface="wet")
    assert (s.scenario, s.trajectory, s.dt, s.t_end) == ("chicane-60", None, 2e-3, 3.0)
    assert s.overrides == {"surface": "wet"} and s.label == "chicane-60"
    f = schema.Source.of("data/run-7.npz")
    assert f.scenario is None and f.trajectory == Path("data/run-7.npz")
    assert f.label == "run-7"  # the file's stem
    with pytest.raises(InputError, match="run-7.npz: a trajectory file cannot take simulate"):
        schema.Source.of("data/run-7.npz", surface="wet")


def test_inits_are_preset_then_the_observer_starts():
    assert schema.INITS == ("preset", *smo.INITS)
    assert schema.KINDS == ("paper", "pareto", "robustness", "composite")


def test_spec_short_hash_is_the_digest_prefix():
    s = spec_mod.load("paper")
    assert s.short_hash() == s.digest[:12] and len(s.digest) == 64


def test_robustness_mismatch_is_smo_mismatch_by_label():
    body = spec_mod.load("robustness").body
    assert isinstance(body, schema.RobustnessStudy)
    assert list(body.mismatch) == ["r +3 %", "r -3 %", "J +10 %", "J -10 %"]
    m = body.mismatch["J +10 %"]
    assert isinstance(m, smo.Mismatch)
    assert m.inertia.tolist() == [1.1] * 4 and m.radius.tolist() == [1.0] * 4


def test_robustness_mismatch_takes_the_rolling_resistance_factor():
    def load(**m):
        rows = [{"label": "f_rr", **m}]
        return spec_mod.load("robustness", overrides={"conditions": {"mismatch": rows}})

    m = load(rolling=0.5).body.mismatch["f_rr"]
    assert m.rolling.tolist() == [0.5] * 4 and m.radius.tolist() == [1.0] * 4
    assert load().body.mismatch["f_rr"].rolling.tolist() == [1.0] * 4  # the model's default
    with pytest.raises(InputError, match="rolling"):
        load(rolling=-1.0)


def test_each_observer_is_tuned_under_the_schemes_it_has():
    from studies import spec as spec_mod

    body = spec_mod.load("pareto-enc-2048").body
    pairs = [
        ("fosmo", "euler"), ("fosmo", "implicit"), ("sosmo", "euler"), ("sosmo", "implicit"),
        ("sosmo-adaptive", "euler"), ("sosmo-adaptive", "implicit"), ("fosmo-adaptive", "euler"),
        ("kalman", "euler"),
    ]  # fmt: skip
    # each in both forms, the plain first
    assert body.estimators == [(o, s, f) for f in ("plain", "feedforward") for o, s in pairs]


def test_an_observer_without_the_studys_schemes_is_tuned_under_its_default():
    import dataclasses

    from studies import spec as spec_mod

    body = spec_mod.load("pareto-enc-2048").body
    body = dataclasses.replace(body, schemes=("implicit",), forms=("plain",))
    assert body.estimators == [
        ("fosmo", "implicit", "plain"), ("sosmo", "implicit", "plain"),
        ("sosmo-adaptive", "implicit", "plain"), ("fosmo-adaptive", "euler", "plain"),
        ("kalman", "euler", "plain"),
    ]  # fmt: skip
