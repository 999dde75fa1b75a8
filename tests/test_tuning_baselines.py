"""Several seeds of the search against several seeds of the sweep (``tuning.baselines``)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from models.errors import InputError
from tuning.baselines import describe, hypervolume_seeds, replicate_seeds, verdict
from tuning.pareto import hypervolume_2d
from tuning.samplers import fresh_seed

OBJ = ["f1", "f2"]


def _front(points, feasible=True):
    p = np.asarray(points, float)
    return pd.DataFrame({"f1": p[:, 0], "f2": p[:, 1], "feasible": feasible})


def test_one_normalisation_for_every_front():
    a = _front([[0.0, 1.0], [1.0, 0.0]])
    b = _front([[0.5, 0.5]])
    rec = hypervolume_seeds([a], [b], OBJ)
    assert rec["ideal"] == [0.0, 0.0] and rec["nadir"] == [1.0, 1.0]
    assert rec["hv_search"][0] == pytest.approx(hypervolume_2d([[0, 1], [1, 0]], [1.1, 1.1]))
    assert rec["hv_sweep"][0] == pytest.approx(0.6**2)
    assert rec["hv_max"] == pytest.approx(1.21)


def test_beats_only_outside_the_sweeps_spread():
    rng = np.random.default_rng(0)
    good = [_front(rng.uniform(0.0, 0.3, (20, 2))) for _ in range(3)]
    bad = [_front(rng.uniform(0.5, 1.0, (20, 2))) for _ in range(3)]
    assert hypervolume_seeds(good, bad, OBJ)["verdict"] == "beats"
    assert hypervolume_seeds(bad, good, OBJ)["verdict"] == "loses"
    same = [_front(rng.uniform(0.0, 1.0, (30, 2))) for _ in range(6)]
    rec = hypervolume_seeds(same[:3], same[3:], OBJ, seeds=[5, 6, 7])
    assert rec["seeds"] == [5, 6, 7] and len(rec["hv_search"]) == 3
    s, b = rec["search"], rec["sweep"]
    expect = "beats" if s["mean"] > b["max"] else "loses" if s["mean"] < b["min"] else "ties"
    assert rec["verdict"] == expect
    assert b["min"] <= b["mean"] <= b["max"]
    assert "over 3 seeds" in describe(rec)


def test_verdict_edges_and_infeasible_fronts():
    sweep = {"mean": 1.0, "std": 0.1, "min": 0.9, "max": 1.1}
    assert verdict(1.1, sweep) == "ties" and verdict(1.1001, sweep) == "beats"
    assert verdict(0.9, sweep) == "ties" and verdict(0.8999, sweep) == "loses"
    none = _front([[0.0, 0.0]], feasible=False)
    rec = hypervolume_seeds([none], [none], OBJ)
    assert rec["hv_search"] == [0.0] and rec["verdict"] == "ties"
    assert "no feasible point in any search or sweep" in describe(rec)


def test_seeds():
    assert replicate_seeds(4, 3) == [4, 5, 6]
    for n in (0, 11, 10**12):  # at most tuning.counts.MAX_SEEDS: no seed list of GBs
        with pytest.raises(InputError, match=r"--seeds must be an integer in \[1, 10\]"):
            replicate_seeds(0, n)
    with pytest.raises(InputError, match="the last replicate's seed"):
        replicate_seeds(2**32 - 2, 3)
    seeds = {fresh_seed() for _ in range(50)}
    assert len(seeds) == 50 and all(0 <= s < 2**31 for s in seeds)


@pytest.mark.parametrize("observer", ["fosmo", "sosmo"])
def test_sweep_runs_under_the_study_scheme(simulated, observer):
    """The random sweep a search is judged against is evaluated under the study's scheme
    (it once ran every setting under Euler, and failed on SOSMO's implicit-only τ < dt)."""
    from tuning.baselines import sweep
    from tuning.objective import Evaluator
    from tuning.study import StudyConfig
    from tuning.sweep import random_settings

    traj = simulated("chicane-60").slice(0, 3000)
    trajs = {"chicane-60": traj}
    config = StudyConfig(observer=observer, scenarios=("chicane-60",), scheme="implicit")
    got = sweep(config, 6, trajs, seed=3)
    settings = random_settings(config.space, 6, 3)
    want = {
        scheme: Evaluator(config.space, trajs, init=config.init, scheme=scheme)(settings)
        for scheme in ("implicit", "euler")
        if scheme == "implicit" or observer == "fosmo"  # SOSMO's τ range: implicit only
    }
    np.testing.assert_allclose(got["chattering"], want["implicit"]["chattering"], rtol=1e-12)
    if "euler" in want:
        assert not np.allclose(got["chattering"], want["euler"]["chattering"])
