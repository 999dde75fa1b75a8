"""Samplers: the names, seeding, and the non-default samplers through a real study."""

from __future__ import annotations

import optuna
import pytest
from _tuning_synth import chicane_pair

from models.errors import InputError
from tuning.samplers import SAMPLERS, make_sampler
from tuning.search import run_study
from tuning.study import StudyConfig


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for many small studies."""
    return chicane_pair(duration=1.5)


def test_samplers():
    assert SAMPLERS == ("nsga2", "tpe", "gp", "random")
    with pytest.raises(InputError, match="sampler must be one of nsga2, tpe, gp, random; got"):
        make_sampler("cmaes")
    assert isinstance(make_sampler("tpe"), optuna.samplers.TPESampler)
    nsga = make_sampler("nsga2", population=16)
    assert isinstance(nsga, optuna.samplers.NSGAIISampler)
    assert nsga.population_size == 16  # one batch is one generation
    try:
        import torch  # noqa: F401
    except ImportError:
        with pytest.raises(InputError, match="gp needs torch"):
            make_sampler("gp")


@pytest.mark.parametrize("sampler", ["tpe", "random"])
def test_other_samplers_run(small, sampler):
    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=":memory:", sampler=sampler, batch=8
    )
    res = run_study(cfg, 16, trajectories=small)
    assert len(res.trials()) == 16


def test_same_seed_same_trials(small):
    def run(seed):
        cfg = StudyConfig(
            observer="sosmo", scenarios=tuple(small), storage=":memory:", batch=8, seed=seed
        )
        return [t.params for t in run_study(cfg, 16, trajectories=small).study.trials]

    a, b, c = run(1), run(1), run(2)
    assert a == b and a != c
