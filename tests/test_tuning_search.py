"""The search: batched ask/tell, the paper presets first, their init labels."""

from __future__ import annotations

import logging

import numpy as np
import optuna
import pandas as pd
import pytest
from _tuning_synth import chicane_pair

from models.errors import InputError
from smo import presets as registry
from tuning.objective import Evaluator
from tuning.population import pending
from tuning.search import (
    paper_presets,
    preset_label,
    preset_params,
    preset_points,
    run_study,
)
from tuning.space import SearchSpace, settings_from_params
from tuning.study import ATTR, StudyConfig


@pytest.fixture(scope="module")
def small():
    """Two short chicane-like runs (1.5 s): cheap enough for many small studies."""
    return chicane_pair(duration=1.5)


def test_batched_study_tells_what_the_evaluator_computes(small):
    cfg = StudyConfig(
        observer="sosmo", scenarios=tuple(small), storage=":memory:", batch=16, seed=3
    )
    res = run_study(cfg, 40, trajectories=small)
    study = res.study
    trials = res.trials()
    assert len(trials) == 40 and sorted(res.told) == list(range(40))
    # the paper presets were enqueued first: trials 0 and 1, at their exact gains
    presets = paper_presets("sosmo")
    assert presets == ["paper-sosmo-60", "paper-sosmo-80"]
    assert trials.loc[trials["preset"] != "", "number"].tolist() == [0, 1]
    for num, name in enumerate(presets):
        p = registry.load(name).params
        assert trials.loc[num, ["alpha", "beta", "tau"]].tolist() == [
            p["alpha"],
            p["beta"],
            p["tau"],
        ]
    # every trial's values and constraints are the objective of its own params
    space = cfg.space
    settings = settings_from_params(space, [t.params for t in study.trials])
    want = Evaluator(space, small).__call__(settings)
    got = np.array([t.values for t in study.trials])
    np.testing.assert_allclose(got, want[["t_settle", "chattering"]].to_numpy(), rtol=1e-12)
    for t, (_, row) in zip(study.trials, want.iterrows()):
        assert t.constraints == {
            "nrmse_force": row["c_nrmse_force"],
            "diverged": row["c_diverged"],
            "settled": row["c_settled"],
        }
    # NSGA-II generations: population = batch
    assert isinstance(study.sampler, optuna.samplers.NSGAIISampler)
    # the frame's nrmse_force is the constraint plus the limit
    np.testing.assert_allclose(trials["nrmse_force"], want["nrmse_force"], rtol=1e-12)


def test_fosmo_split_presets_map_exactly(small):
    space = SearchSpace.default("fosmo", "front-rear")
    traj = small["syn-60"]
    params = preset_params(space, registry.load("paper-fosmo-80"), traj)
    assert params == {
        "lambda1_front": 1.2,
        "lambda1_rear": 1.2,
        "lambda2_front": 150.0,
        "lambda2_rear": 150.0,
        "zeta_front": 1.0,
        "zeta_rear": 1.0,
    }
    # and the gains built from them equal the preset's own resolution
    g = space.to_gains(pd.DataFrame([params]), traj).broadcast()
    ref = registry.load("paper-fosmo-80").gains_for(traj).broadcast(1)
    for k in ("lambda1", "lambda2", "lambda3"):
        np.testing.assert_allclose(g[k], ref[k], rtol=1e-13)


def test_bad_target():
    with pytest.raises(InputError, match="run_study.n_trials must be a finite number >= 1"):
        run_study(StudyConfig(observer="sosmo", storage=":memory:"), 0, trajectories={})


def test_init_is_recorded_checked_and_labelled(small, caplog):
    # default: ls-slope for both observers; the FOSMO presets declare finite-difference,
    # so their trials are labelled with the start they ran from
    caplog.set_level(logging.INFO, logger="tuning.search")
    cfg = StudyConfig(observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=10)
    assert cfg.init == "ls-slope"
    res = run_study(cfg, 10, trajectories=small)
    assert res.study.user_attrs[ATTR]["init"] == "ls-slope"
    assert "declares init 'finite-difference'; evaluated under the study's init 'ls-slope'" in (
        caplog.text
    )
    tr = res.trials()
    presets = tr[tr["preset"] != ""]
    assert presets["preset_label"].tolist() == [
        "paper-fosmo-60 (init ls-slope)",
        "paper-fosmo-80 (init ls-slope)",
    ]
    assert (presets["n_unsettled"] == 0).all()  # they settle from the least-squares slope
    # a preset run from its own init carries its plain name
    cfg = StudyConfig(
        observer="fosmo",
        scenarios=tuple(small),
        storage=":memory:",
        batch=10,
        init="finite-difference",
    )
    tr = run_study(cfg, 10, trajectories=small).trials()
    assert tr.loc[tr["preset"] != "", "preset_label"].tolist() == presets["preset"].tolist()
    # --init paper: the presets are still enqueued, evaluated from x2_hat(0) = 0, said so
    cfg = StudyConfig(
        observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=10, init="paper"
    )
    res = run_study(cfg, 10, trajectories=small)
    assert "declares init 'finite-difference'; evaluated under the study's init 'paper'" in (
        caplog.text
    )
    tr = res.trials()
    presets = tr[tr["preset"] != ""]
    assert presets["preset_label"].tolist() == [
        "paper-fosmo-60 (init paper)",
        "paper-fosmo-80 (init paper)",
    ]
    assert (presets["n_unsettled"] == 8).all()  # condition (13) fails at t = 0
    with pytest.raises(
        InputError, match="StudyConfig.init must be one of paper, finite-difference"
    ):
        StudyConfig(observer="fosmo", init="zero")
    assert preset_label("", "paper", "truth") == ""
    assert preset_label("p", "paper", "paper") == "p"


def test_presets_are_taken_once(small):
    cfg = StudyConfig(observer="fosmo", scenarios=tuple(small), storage=":memory:", batch=4)
    points = preset_points(cfg.space, small["syn-60"])
    assert [p.key for p in points] == [("preset", "paper-fosmo-60"), ("preset", "paper-fosmo-80")]
    res = run_study(cfg, 4, trajectories=small)
    assert pending(res.study, points) == []  # both COMPLETE: a resume takes neither again
    names = [t.user_attrs.get("preset") for t in res.study.trials]
    assert names[:2] == ["paper-fosmo-60", "paper-fosmo-80"] and len(res.study.trials) == 4


def test_reference_presets_of_a_sensor_class_leave_out_the_other_classes():
    """kalman-* presets record their sensor class; the paper's SMO presets state none."""
    assert paper_presets("kalman") == ["kalman-abs48", "kalman-enc2048", "kalman-ideal"]
    assert paper_presets("kalman", sensor="enc-2048") == ["kalman-enc2048"]
    assert paper_presets("kalman", sensor="abs-48") == ["kalman-abs48"]
    assert paper_presets("sosmo", sensor="abs-48") == paper_presets("sosmo")
