"""The first generation: presets and a scrambled Sobol' set, members of NSGA-II's generation 0."""

from __future__ import annotations

import dataclasses

import numpy as np
import optuna
import pytest
from _tuning_synth import chicane_pair

from tuning.population import ATTR, generation_key, pending, sobol_points, sobol_settings
from tuning.samplers import first_generation
from tuning.search import run_study
from tuning.space import SearchSpace
from tuning.storage import open_storage
from tuning.study import StudyConfig, open_study, worker_id


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for a few small studies."""
    return chicane_pair(duration=1.5)


def unit(space: SearchSpace, frame) -> np.ndarray:
    """Settings back in the unit cube (log ranges: the log of the value, scaled)."""
    cols = []
    for n in space.names:
        p = space.param(n)
        cols.append(np.log(frame[n] / p.low) / np.log(p.high / p.low))
    return np.stack(cols, axis=1)


def test_sobol_points_stratify_every_axis_where_random_points_do_not():
    space = SearchSpace.default("sosmo-adaptive")  # 7 log ranges
    n = 32
    u = unit(space, sobol_settings(space, n, seed=5))
    # a scrambled Sobol' set of 2^m points puts exactly one point in each 1/n of every axis
    bins = np.floor(u * n).astype(int)
    for j in range(u.shape[1]):
        assert sorted(bins[:, j]) == list(range(n))
    # independent log-uniform draws (the random sweep's) leave bins empty on some axis
    r = unit(space, space.sample_random(n, seed=5))
    assert any(len(set(np.floor(r[:, j] * n).astype(int))) < n for j in range(r.shape[1]))


def test_sobol_points_lie_in_the_ranges_and_follow_the_seed():
    space = SearchSpace.default("fosmo")
    a, b, c = (sobol_settings(space, 20, seed=s) for s in (1, 1, 2))
    assert list(a.columns) == space.names and len(a) == 20
    assert not space.outside(a.iloc[0].to_dict())
    assert all(not space.outside(r) for r in a.to_dict("records"))
    assert a.equals(b) and not a.equals(c)


def test_first_generation_follows_the_budget_in_whole_populations():
    assert first_generation(250, 25) == 100  # the main job: 4 populations, then 6 bred
    assert first_generation(2000, 100) == 400  # at most 4 populations
    assert first_generation(40, 8) == 16  # at most 40 % of the budget, whole populations
    assert first_generation(24, 8) == 8  # at least one population
    assert first_generation(5, 8) == 8


@pytest.mark.parametrize(("n_trials", "first"), [(24, 8), (40, 16)])
def test_first_generation_is_the_presets_then_the_sobol_points(small, n_trials, first):
    batch = 8
    cfg = StudyConfig(
        observer="sosmo", scenarios=tuple(small), storage=":memory:", batch=batch, seed=4
    )
    res = run_study(cfg, n_trials, trajectories=small)
    study, sampler = res.study, res.study.sampler
    assert isinstance(sampler, optuna.samplers.NSGAIISampler)
    assert sampler.population_size == batch
    gen0 = sorted(sampler.get_population(study, 0), key=lambda t: t.number)
    assert len(gen0) == first  # presets included
    presets = [t.user_attrs.get("preset") for t in gen0 if t.user_attrs.get("preset")]
    assert presets == ["paper-sosmo-60", "paper-sosmo-80"]
    qmc = [t for t in gen0 if ATTR in t.user_attrs]
    assert [t.user_attrs[ATTR] for t in qmc] == list(range(first - 2))
    want = sobol_settings(cfg.space, first - 2, seed=4)
    got = np.array([[t.params[n] for n in cfg.space.names] for t in qmc])
    np.testing.assert_allclose(got, want.to_numpy(), rtol=1e-12)
    # generation 1 is bred from them (an enqueued trial without a generation never was)
    parents = {t.number for t in sampler.get_parent_population(study, 1)}
    assert len(parents) == batch and parents <= {t.number for t in gen0}
    # the batches after it are bred: one generation of `batch` each, none enqueued
    for g in range(1, (n_trials - first) // batch + 1):
        pop = sampler.get_population(study, g)
        assert len(pop) == batch
        assert not any(ATTR in t.user_attrs or t.user_attrs.get("preset") for t in pop)
        assert all(t.number >= first for t in pop)


def test_a_resumed_or_searched_study_gets_no_second_first_population(small, tmp_path):
    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=str(tmp_path / "j.log"), batch=6
    )
    res = run_study(cfg, 12, trajectories=small)  # the first generation and one bred one
    assert sum(ATTR in t.user_attrs for t in res.study.trials) == 6 - 2  # 2 paper presets
    again = run_study(cfg, 18, trajectories=small)  # resumed and extended
    assert len(again.study.trials) == 18
    assert sum(ATTR in t.user_attrs for t in again.study.trials) == 4
    assert sobol_points(again.study, cfg.space, 6, cfg.seed) == []  # searched trials exist
    storage, _ = open_storage(":memory:")
    fresh = open_study(dataclasses.replace(cfg, storage=":memory:", seed=7), storage)
    points = sobol_points(fresh, cfg.space, 5, seed=99)  # the study's recorded seed wins
    want = sobol_settings(cfg.space, 5, seed=7).to_dict("records")
    assert [p.params for p in points] == want
    assert pending(fresh, points) == points
    trial = fresh.ask()
    trial.set_user_attr(ATTR, 2)  # index 2 is held (RUNNING, by this live process)
    trial.set_user_attr("worker", worker_id())
    assert [p.key[1] for p in pending(fresh, points)] == [0, 1, 3, 4]


@pytest.mark.parametrize("sampler", ["tpe", "random"])
def test_other_samplers_keep_their_own_first_trials(small, sampler):
    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=6, sampler=sampler
    )
    res = run_study(cfg, 6, trajectories=small)
    assert generation_key(res.study.sampler) is None
    assert not any(ATTR in t.user_attrs for t in res.study.trials)
