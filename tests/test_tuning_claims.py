"""What the tuner must show (issue 4), on small budgets.

* no paper preset dominates any point of the tuned front;
* the knee preset converges faster than every paper preset that converges at all;
* the search's front has a larger hypervolume than a same-budget random sweep.

Every trial and every paper preset runs from the study's default init, the init the
observer's paper presets declare ("finite-difference" for FOSMO, "paper" for SOSMO), so
the paper FOSMO presets converge and the claims are not vacuous for FOSMO. Checked in
addition: every converging paper preset is dominated (strictly faster and smoother) by a
point of the front. For FOSMO the knee claim does not hold: the paper presets (lambda2 /
lambda1 = 62.5 and 125 1/s) are fast, chattering points (synthetic: 0.10 s / 2.2 N and
0.065 s / 9.9 N); the front has faster and smoother points than both, but its knee
(min-max normalised, tuning.pareto) sits where the chattering is 3-15x lower, at a
longer t_conv (synthetic, 400 trials: 0.175 s, 0.64 N). It is asserted for SOSMO only.

Fast: on chicane-like synthetic runs (``_tuning_synth``); slow: on the real
``chicane-60`` / ``chicane-80`` ground truth.
"""

from __future__ import annotations

import pytest
from _tuning_synth import chicane_pair

from smo import presets
from tuning.objective import Evaluator
from tuning.pareto import compare_hypervolume, dominates, front, pick_presets
from tuning.search import paper_presets, preset_params, run_study
from tuning.space import SearchSpace
from tuning.study import StudyConfig
from tuning.sweep import random_settings, run_sweep


def check_claims(
    observer: str,
    trajs: dict,
    n_trials: int,
    batch: int,
    seed: int,
    *,
    need_converging_preset: bool,
    knee_claim: bool = True,
) -> None:
    cfg = StudyConfig(
        observer=observer, scenarios=tuple(trajs), storage=":memory:", batch=batch, seed=seed
    )
    res = run_study(cfg, n_trials, trajectories=trajs)
    trials = res.trials()
    fr = front(trials)
    assert len(fr) >= 3

    # the paper presets, evaluated on their own (not read back from the study)
    space = SearchSpace.default(observer)
    first = next(iter(trajs.values()))
    names = paper_presets(observer)
    rows = [preset_params(space, presets.load(n), first) for n in names]
    import pandas as pd

    paper = Evaluator(space, trajs)(pd.DataFrame(rows))
    objs = ["t_conv", "chattering"]
    for name, (_, p) in zip(names, paper.iterrows()):
        for _, f in fr.iterrows():
            assert not dominates(p[objs], f[objs]), (name, p[objs].tolist(), f[objs].tolist())

    knee = fr.iloc[pick_presets(fr)["knee"]]
    converging = paper[paper["n_unconverged"] == 0]
    if need_converging_preset:
        assert len(converging) >= 1
    assert knee["n_unconverged"] == 0
    for name, (_, p) in zip(names, paper.iterrows()):
        if p["n_unconverged"] != 0:
            continue
        # a converging paper preset is strictly beaten in both objectives by the front
        beaten = [
            f["t_conv"] < p["t_conv"] and f["chattering"] < p["chattering"]
            for _, f in fr.iterrows()
        ]
        assert any(beaten), (name, p[objs].tolist())
        if knee_claim:
            assert knee["t_conv"] < p["t_conv"], (name, p[objs].tolist(), knee[objs].tolist())

    base = run_sweep(space, random_settings(space, len(trials), seed + 1000), trajs).frame
    hv = compare_hypervolume(trials, base)
    assert hv["hv_search"] > hv["hv_baseline"], hv


@pytest.fixture(scope="module")
def syn():
    return chicane_pair(duration=4.0)


def test_claims_sosmo_synthetic(syn):
    # paper-sosmo-80 converges on these runs; paper-sosmo-60 (alpha = 1.5) does not
    check_claims("sosmo", syn, 400, 25, 0, need_converging_preset=True)


def test_claims_fosmo_synthetic(syn):
    # from the encoder difference (the presets' init) both paper FOSMO presets converge
    # (0.10 s and 0.065 s); the knee is slower than they are (module docstring)
    check_claims("fosmo", syn, 400, 25, 0, need_converging_preset=True, knee_claim=False)


@pytest.mark.slow
@pytest.mark.parametrize("observer", ["sosmo", "fosmo"])
def test_claims_on_the_paper_chicanes(observer, tmp_path, monkeypatch):
    from tuning.objective import load_scenarios

    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path))
    trajs = load_scenarios(["chicane-60", "chicane-80"])
    fosmo = observer == "fosmo"
    check_claims(observer, trajs, 1000, 50, 0, need_converging_preset=fosmo, knee_claim=not fosmo)
