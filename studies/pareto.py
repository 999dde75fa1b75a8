"""``kind = "pareto"``: one Optuna tuning study per estimator, then the estimators compared.

The estimators are the study's observers under its schemes (FOSMO, SOSMO, their implicit
schemes, the Kalman baseline), tuned by :mod:`studies.tuning_runs` on a training suite
(or a list of scenarios) with metrics v3 objectives ``t_settle`` and ``chattering``
(the study's aggregate over wheels and cases), every trial from one start (``init``,
default ``smo.DEFAULT_COMPARISON_INIT``), each front point scored on the test suite.
:func:`compute` adds, per estimator, its reference presets and tuned picks beside the
zero estimator (F̂ ≡ 0, ``tuning.objective.zero_estimator``) on train and test
(:func:`compare`), and across estimators :class:`Comparison` (:mod:`studies.estimators`:
the fronts on one figure, who dominates where, per-case winners, the chattering split)
and the claim "SOSMO reduces the chattering of FOSMO" at matched convergence time on the
two Euler fronts (:func:`studies.claims.matched_chattering`).
:func:`studies.pareto_report.write` turns it
into the report: figures, CSV, the recommended presets (copied into ``presets/``) and
the summary's sentences.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from models.trajectory import Trajectory
from smo import presets as presets_mod
from smo import registry
from tuning.objective import BIG, feasible, quasi_static_estimator, zero_estimator
from tuning.regime import DEFAULT_REGIME, REGIMES, Regime, regime
from tuning.search import make_evaluator, paper_presets, preset_params
from tuning.space import SearchSpace
from tuning.study import StudyConfig
from tuning.suite import Suite

from . import claims as claims_mod
from . import estimators as est
from .claims import QS_LABEL, ZERO_LABEL, Claim
from .schema import ParetoStudy, Spec
from .tuning_runs import Cases, ObserverResult, load_cases, study_config, tune_all

if TYPE_CHECKING:
    import pandas as pd

    from .context import Context

log = logging.getLogger("studies")

PICKS = ("fastest", "accurate", "knee", "smoothest")


def baseline_rows(
    trajs: dict[str, Trajectory], suite: Suite | None, limit: float
) -> list[tuple[str, pd.DataFrame]]:
    """The zero estimator's and the torque-only estimate's rows on ``trajs`` (each case
    with its observer model and torques; no gains): ``[(label, frame), ...]``, the same
    for every estimator of a study, so :func:`compute` finds them once per suite."""
    mismatches = suite.mismatches() if suite is not None else None
    torques = suite.torques() if suite is not None else None
    return [
        (ZERO_LABEL, zero_estimator(trajs, limit)),
        (QS_LABEL, quasi_static_estimator(trajs, limit, mismatches, torques)),
    ]


def compare(
    res: ObserverResult,
    cases: Cases,
    body: ParetoStudy,
    config: StudyConfig,
    baselines: dict[str, list[tuple[str, pd.DataFrame]]],
) -> pd.DataFrame:
    """The reference presets, the recommended presets, the zero estimator and the
    torque-only estimate, evaluated
    like the trials (the study's ``init``, aggregate, sensors and models) on the
    training cases and, when there are any, on the test cases; the baselines' rows come
    in ``baselines`` (``{"train"|"test": baseline_rows(...)}``, the same for every
    estimator).

    Returns
    -------
    pandas.DataFrame
        One row per preset and suite: ``preset, kind (paper|reference|tuned (pick)|zero
        estimator|torque-only estimate), suite (train|test), gains..., t_settle,
        chattering, nrmse_force, n_unsettled, n_diverged, feasible`` and per case
        ``t_settle@C, chattering@C, nrmse_force@C`` (``tuning.objective.Evaluator``; the
        two baselines from ``tuning.objective.zero_estimator`` and
        ``quasi_static_estimator``, with each case's observer model, no gains).
        Undefined values are NaN.
    """
    import pandas as pd  # lazy: startup

    space = config.space
    first = next(iter(cases.train.values()))
    names, kinds, rows = [], [], []
    refs = paper_presets(res.observer, res.scheme, config.sensor)
    wanted = [p for p in body.baseline_presets if p in refs] or refs
    for p in wanted:
        names.append(p)
        kinds.append("paper" if p.startswith("paper-") else "reference")
        rows.append(preset_params(space, presets_mod.load(p), first))
    for k in PICKS:
        if k in res.presets and res.presets[k].is_file():
            names.append(res.presets[k].stem)
            kinds.append(f"tuned ({k})")
            rows.append(preset_params(space, presets_mod.load(res.presets[k]), first))
    if not rows:
        return pd.DataFrame()
    settings = pd.DataFrame(rows)[space.names]
    suites = [("train", cases.train, cases.train_suite)]
    if cases.test is not None:
        suites.append(("test", cases.test, cases.test_suite))
    parts = []
    for which, trajs, suite in suites:
        ev = make_evaluator(config, trajs, suite)(settings)
        ev.insert(0, "suite", which)
        ev.insert(0, "kind", kinds)
        ev.insert(0, "preset", names)
        parts.append(ev)
        for label, base in baselines[which]:
            base = base.drop(columns="feasible")
            base.insert(0, "suite", which)
            base.insert(0, "kind", label)
            base.insert(0, "preset", label)
            parts.append(base)
    ev = pd.concat(parts, ignore_index=True)
    ev["feasible"] = feasible(ev)
    # tuning's finite stand-in for "undefined" (diverged / never converged) -> NaN here;
    # the metrics only: a gain may well be >= BIG (a Kalman q of 1e7 N^2/s)
    num = [c for c in ev.select_dtypes("number").columns if c not in space.names]
    ev[num] = ev[num].mask(ev[num] >= BIG)
    return ev


@dataclasses.dataclass
class ObserverFrames:
    """One estimator's part of the report: its tuning result and the preset comparison."""

    result: ObserverResult
    space: SearchSpace
    compare: pd.DataFrame
    config: StudyConfig

    @property
    def config_regime(self) -> Regime:
        """What this estimator's front trades (:mod:`tuning.regime`)."""
        return regime(self.config.regime)


@dataclasses.dataclass
class Comparison:
    """The estimators side by side (:mod:`studies.estimators`).

    Attributes
    ----------
    overview : the baselines, reference presets and tuned picks on train and test.
    fronts : ``{"train"|"test": {estimator: front}}`` (test: the training front's points
        that stay feasible on the test suite, non-dominated there).
    dominance : ``{"train"|"test": frame}`` of :func:`studies.estimators.dominance`.
    where : ``{"train"|"test": label}``, the suites' descriptions (the sentences of
        :func:`studies.estimators_report.comparison_sentences` name them).
    winners : per test case, the best knee (or the torque-only estimate) by each figure
        (empty without a test suite).
    torque_only : per suite and knee, :func:`studies.estimators.against_torque_only`:
        on how many cases it beats the torque-only estimate, and by how much.
    forms : per estimator tuned in both forms and suite, plain against feedforward
        (:func:`studies.estimators.forms_table`); empty with one form.
    regime : what the fronts trade (:mod:`tuning.regime`).
    split, shares : :func:`studies.estimators.chattering_split` and its shares (empty
        without both schemes).
    """

    overview: pd.DataFrame
    fronts: dict[str, dict[str, pd.DataFrame]]
    dominance: dict[str, pd.DataFrame]
    where: dict[str, str]
    winners: pd.DataFrame | None = None
    split: pd.DataFrame | None = None
    shares: pd.DataFrame | None = None
    torque_only: pd.DataFrame | None = None
    regime: Regime = REGIMES[DEFAULT_REGIME]
    forms: pd.DataFrame | None = None


@dataclasses.dataclass
class ParetoFrames:
    """The Pareto study's results, one frame per table or figure of the report.

    Attributes
    ----------
    study : ParetoStudy
    scenarios : list of str
        Labels of the training cases.
    observers : list of ObserverFrames
        One per estimator (observer x scheme), in the study's order.
    hypervolume : pandas.DataFrame
        One row per estimator: trials, feasible trials, front sizes and the hypervolume
        of the search's front against the random sweep's.
    matched : Claim or None
        "SOSMO reduces the chattering of FOSMO" at matched convergence time on the two
        Euler fronts (None unless both observers were tuned).
    adaptive : list of Claim
        The adaptive-gain SOSMO's claims (:func:`studies.claims.adaptive_claims`; empty
        unless it was tuned).
    comparison : Comparison
    cases : the training and test cases.
    regime : what the fronts trade (:mod:`tuning.regime`, the training suite's).
    """

    study: ParetoStudy
    scenarios: list[str]
    observers: list[ObserverFrames]
    hypervolume: pd.DataFrame
    matched: Claim | None = None
    comparison: Comparison | None = None
    cases: Cases | None = None
    adaptive: list[Claim] = dataclasses.field(default_factory=list)
    regime: Regime = REGIMES[DEFAULT_REGIME]


def hypervolume_row(res: ObserverResult) -> dict[str, Any]:
    """Trials, feasible trials, front sizes and hypervolumes of one estimator's search."""
    hv = res.hypervolume or {}
    search, sweep = hv.get("search", {}), hv.get("sweep", {})
    return {
        "estimator": res.label,
        "observer": res.observer,
        "scheme": res.scheme,
        "form": res.form,
        "trials": int(len(res.trials)),  # over every search seed
        "feasible_trials": int(res.trials["feasible"].astype(bool).sum()),
        "front_size": int(len(res.front)),
        "seeds": len(hv.get("hv_search", [])),
        "hv_search_mean": search.get("mean", np.nan),
        "hv_search_min": search.get("min", np.nan),
        "hv_search_max": search.get("max", np.nan),
        "hv_random_sweep_mean": sweep.get("mean", np.nan),
        "hv_random_sweep_min": sweep.get("min", np.nan),
        "hv_random_sweep_max": sweep.get("max", np.nan),
        "verdict": hv.get("verdict", ""),
    }


def compute(spec: Spec, ctx: Context) -> ParetoFrames:
    """Tune (or reuse) each estimator, compare its picks with the reference presets,
    and compare the estimators with each other."""

    import optuna  # lazy: startup
    import pandas as pd  # lazy: startup

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    body = spec.body
    assert isinstance(body, ParetoStudy)
    workers = body.workers or os.cpu_count() or 1
    cases = load_cases(body, ctx, workers=workers)
    observers = []
    baselines = {"train": baseline_rows(cases.train, cases.train_suite, body.nrmse_max)}
    if cases.test is not None:
        baselines["test"] = baseline_rows(cases.test, cases.test_suite, body.nrmse_max)
    for res in tune_all(spec, body, cases, ctx, workers=workers):
        config = study_config(spec, body, res.observer, res.scheme, cases, res.form)
        frame = compare(res, cases, body, config, baselines)
        observers.append(ObserverFrames(res, config.space, frame, config))
    hv = pd.DataFrame([hypervolume_row(o.result) for o in observers])
    fronts: dict[str, dict[str, pd.DataFrame]] = {s: {} for s in body.schemes}
    for o in observers:  # each scheme's fronts by observer (the paper's claims: plain form)
        if o.result.form == "plain":
            fronts.setdefault(o.result.scheme, {})[o.result.observer] = o.result.front
    euler = fronts.get("euler", {})
    where = cases.train_suite.name if cases.train_suite else ", ".join(cases.train)
    reg = regime(observers[0].config.regime if observers else None)
    matched = None
    adaptive = []  # the adaptive claims under each scheme, on that scheme's fronts
    if reg.name == DEFAULT_REGIME:  # both claims are about chattering at matched t_settle
        if {"fosmo", "sosmo"} <= set(euler):
            matched = claims_mod.matched_chattering(euler, where, init=body.init)
        for scheme, by_observer in fronts.items():
            case = where if scheme == "euler" else f"{where}, {scheme}"
            adaptive += claims_mod.adaptive_claims(by_observer, case, init=body.init, scheme=scheme)
    qs = _torque_only_row(observers, "train")
    if qs is not None and bool(qs["feasible"].any()):  # feasible with no gains
        why = f"the {QS_LABEL} (Cm − T)/r̂ is feasible on the same cases too"
        adaptive = [
            claims_mod.no_result(c, why) if c.id.startswith("adaptive-feasible") else c
            for c in adaptive
        ]
    comparison = compare_estimators(observers, cases, reg)
    return ParetoFrames(
        body, list(cases.train), observers, hv, matched, comparison, cases, adaptive, reg
    )


def compare_estimators(
    observers: list[ObserverFrames], cases: Cases, reg: Regime = REGIMES[DEFAULT_REGIME]
) -> Comparison:
    """:class:`Comparison` of the tuned estimators (:mod:`studies.estimators`) on the
    fronts of regime ``reg``; who has the least chattering at matched t_settle, and what
    the chattering is made of, only where the fronts trade those (driving)."""
    import pandas as pd  # lazy: startup

    overview = est.overview({o.result.label: o.compare for o in observers})
    fronts: dict[str, dict[str, pd.DataFrame]] = {
        "train": {o.result.label: o.result.front for o in observers}
    }
    if cases.test is not None:
        fronts["test"] = {
            o.result.label: est.test_front(o.result.gap, reg.objectives) for o in observers
        }
    names = {
        "train": f"the training suite ({_cases_name(cases.train_suite, cases.train)})",
        "test": f"the test suite ({_cases_name(cases.test_suite, cases.test or {})})",
    }
    # who has the least chattering at matched t_settle: where the fronts trade those
    dom = (
        {which: est.dominance(fr) for which, fr in fronts.items()}
        if reg.name == DEFAULT_REGIME
        else {}
    )
    winners = None
    torque_only = []
    for which, trajs in (("train", cases.train), ("test", cases.test)):
        if trajs is None:
            continue
        knees = _rows(observers, "tuned (knee)", which)
        qs = _torque_only_row(observers, which)
        if knees and qs is not None:
            vs = est.against_torque_only(knees, qs, list(trajs))
            vs.insert(0, "suite", which)
            torque_only.append(vs)
        if which == "test" and len(knees) > 1:  # the torque-only estimate a contender too
            contenders = {**knees, **({QS_LABEL: qs} if qs is not None else {})}
            winners = est.case_winners(contenders, cases.test_suite, list(trajs))
    split = shares = None
    # the chattering split compares schemes: the plain form's fixed gains
    by_key = {
        (o.result.observer, o.result.scheme): o for o in observers if o.result.form == "plain"
    }
    if cases.test is not None and reg.name == DEFAULT_REGIME:
        gain_sets = _split_gain_sets(by_key, cases)
        if gain_sets:
            configs = {k: v.config for k, v in by_key.items()}
            split = est.chattering_split(gain_sets, configs, cases.test, cases.test_suite)
            shares = est.split_shares(split)
    vs_qs = pd.concat(torque_only, ignore_index=True) if torque_only else None
    tuned = [o.result.label for o in observers]
    forms = est.forms_table(vs_qs, tuned) if vs_qs is not None else None
    where = {k: v for k, v in names.items() if k in fronts}
    return Comparison(overview, fronts, dom, where, winners, split, shares, vs_qs, reg, forms)


def _torque_only_row(observers: list[ObserverFrames], suite: str) -> pd.DataFrame | None:
    """The torque-only estimate's compare row on ``suite`` (the same in every
    estimator's frame: the first that has one), or None."""
    return next(iter(_rows(observers[:1], QS_LABEL, suite).values()), None)


def _rows(observers: list[ObserverFrames], kind: str, suite: str) -> dict[str, pd.DataFrame]:
    """``{estimator: its compare row of kind ``kind`` on ``suite``}``, the estimators that
    have one."""
    out = {}
    for o in observers:
        c = o.compare
        if len(c):
            r = c[(c["kind"] == kind) & (c["suite"] == suite)]
            if len(r):
                out[o.result.label] = r
    return out


def _split_gain_sets(
    by_key: dict[tuple[str, str], ObserverFrames], cases: Cases
) -> list[est.GainSet]:
    """The fixed gains of the chattering split, for each SMO tuned under both schemes:
    its first paper preset and each scheme's knee (a SOSMO knee with ``tau < dt`` runs
    under the implicit scheme only, as ``smo.observe`` requires)."""
    first = next(iter(cases.train.values()))
    assert cases.test is not None
    test = next(iter(cases.test.values()))
    dt = float(test.t[1] - test.t[0])
    out = []
    for obs in ("fosmo", "sosmo"):
        if not {(obs, "euler"), (obs, "implicit")} <= set(by_key):
            continue
        space = by_key[(obs, "euler")].space
        for name in paper_presets(obs, "euler")[:1]:
            out.append(est.GainSet(obs, name, preset_params(space, presets_mod.load(name), first)))
        for scheme in ("euler", "implicit"):  # each scheme's own knee
            ob = by_key[(obs, scheme)]
            knee = ob.result.presets.get("knee")
            if knee is None or not knee.is_file():
                continue
            setting = preset_params(ob.space, presets_mod.load(knee), first)
            both = not registry.estimator(obs).tau_at_least_dt or setting["tau"] >= dt
            out.append(
                est.GainSet(
                    obs, knee.stem, setting, ("euler", "implicit") if both else ("implicit",)
                )
            )
    return out


def _cases_name(suite: Suite | None, trajs: dict[str, Trajectory]) -> str:
    if suite is not None:
        return f"suite {suite.name}, {len(suite.cases)} cases"
    return ", ".join(trajs)
