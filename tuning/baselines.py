r"""Honest baselines: the search and the random sweep, each over several seeds.

One search against one sweep is a coin toss (issue 10 measured 1.207 against 1.206). So
``smo-tune tune`` runs the search and the same-budget random sweep with ``n >= 3`` seeds
each (:func:`replicate_seeds`) and compares the hypervolumes
(:func:`tuning.pareto.hypervolume_2d`) of all ``2n`` fronts in **one** normalised
objective space, the ideal and nadir points taken over the union of every front:

.. math::

    \bar H_s = \frac1n \sum_k H(\mathcal F^{search}_k), \qquad
    [\min_k H(\mathcal F^{sweep}_k),\ \max_k H(\mathcal F^{sweep}_k)]

The verdict (:func:`hypervolume_seeds`) is ``"beats"`` only when the search's mean lies
above the sweep's whole spread (its min..max over the seeds), ``"loses"`` when it lies
below it, and ``"ties"`` otherwise.

Seeds: ``seed, seed + 1, ..., seed + n - 1`` for both the search (the first is the study
whose presets are exported; the others are studies of their own, ``<study>-seed<k>``)
and the sweep. A worker started without ``--seed`` draws its sampler seed from
``os.urandom`` (:func:`tuning.samplers.fresh_seed`), so two workers never ask the same points; each
trial records the seed of the worker that asked it (user attr ``sampler_seed``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import InputError
from models.trajectory import Trajectory

from .counts import replicate_seeds
from .pareto import HV_REFERENCE, front, hypervolume_2d
from .search import StudyResult, make_evaluator, run_study
from .study import StudyConfig
from .sweep import DEFAULT_SWEEP_BATCH, random_settings, sweep_settings

if TYPE_CHECKING:
    import pandas as pd

#: default number of seeds of the search and of the sweep
DEFAULT_SEEDS = 3
VERDICTS = ("beats", "ties", "loses")


def hypervolume_seeds(
    searches: Sequence[pd.DataFrame],
    sweeps: Sequence[pd.DataFrame],
    objectives: Sequence[str],
    *,
    seeds: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Hypervolumes of several search runs and several sweeps, in one normalisation.

    Parameters
    ----------
    searches, sweeps : completed trials / sweep rows (objectives and ``feasible`` or the
        ``c_*`` columns), one frame per seed.
    objectives : the two objective columns (minimised).
    seeds : the seeds, for the record.

    Returns
    -------
    dict: ``hv_search``, ``hv_sweep`` (lists, one per seed), ``search`` and ``sweep``
    (``{"mean", "std", "min", "max"}``), ``verdict`` (:data:`VERDICTS`), ``ideal``,
    ``nadir`` (raw objective units), ``reference``, ``seeds``, ``n_front_search``,
    ``n_front_sweep`` (lists) and ``hv_max`` (the largest possible value, 1.1^2).
    """
    objectives = list(objectives)
    fa = [front(f, objectives)[objectives].to_numpy(float) for f in searches]
    fb = [front(f, objectives)[objectives].to_numpy(float) for f in sweeps]
    pts = [f for f in fa + fb if f.size]
    out: dict[str, Any] = {
        "objectives": objectives,
        "reference": [HV_REFERENCE] * len(objectives),
        "hv_max": HV_REFERENCE ** len(objectives),
        "seeds": list(seeds) if seeds is not None else None,
        "n_front_search": [len(f) for f in fa],
        "n_front_sweep": [len(f) for f in fb],
    }
    if not pts:
        ideal = nadir = None
        hs, hb = [0.0] * len(fa), [0.0] * len(fb)
    else:
        both = np.vstack(pts)
        ideal, nadir = both.min(axis=0), both.max(axis=0)
        span = np.where(nadir > ideal, nadir - ideal, 1.0)

        def hv(F: np.ndarray) -> float:
            return hypervolume_2d((F - ideal) / span, out["reference"]) if F.size else 0.0

        hs, hb = [hv(f) for f in fa], [hv(f) for f in fb]
        ideal, nadir = ideal.tolist(), nadir.tolist()
    out.update(
        ideal=ideal,
        nadir=nadir,
        hv_search=hs,
        hv_sweep=hb,
        search=_stats(hs),
        sweep=_stats(hb),
    )
    out["verdict"] = verdict(out["search"]["mean"], out["sweep"])
    return out


def verdict(search_mean: float, sweep: dict[str, float]) -> str:
    """``"beats"`` if ``search_mean`` is above the sweep's max, ``"loses"`` if below its
    min, else ``"ties"``."""
    if search_mean > sweep["max"]:
        return "beats"
    if search_mean < sweep["min"]:
        return "loses"
    return "ties"


def describe(record: dict[str, Any]) -> str:
    """One line for the tune output, e.g. ``hypervolume over 3 seeds: search 1.031 +-
    0.012 (1.02..1.04), random sweep 0.987 +- 0.020 (0.96..1.01): the search beats the
    sweep (its mean is above the sweep's spread)``."""
    s, b = record["search"], record["sweep"]
    n = len(record["hv_search"])
    if not any(record["n_front_search"]) and not any(record["n_front_sweep"]):
        return (
            f"hypervolume over {n} seed{'s' if n != 1 else ''}: no feasible point in any "
            "search or sweep, nothing to compare"
        )
    why = {
        "beats": "its mean is above the sweep's spread",
        "ties": "its mean is inside the sweep's spread",
        "loses": "its mean is below the sweep's spread",
    }[record["verdict"]]
    return (
        f"hypervolume over {n} seed{'s' if n != 1 else ''} (max {record['hv_max']:.2f}): search "
        f"{s['mean']:.4f} +- {s['std']:.4f} ({s['min']:.4f}..{s['max']:.4f}), same-budget "
        f"random sweep {b['mean']:.4f} +- {b['std']:.4f} ({b['min']:.4f}..{b['max']:.4f}): "
        f"the search {record['verdict']} the sweep ({why})"
    )


def _stats(v: Sequence[float]) -> dict[str, float]:
    a = np.asarray(v, dtype=float)
    if a.size == 0:
        return {"mean": 0.0, "std": 0.0, "min": 0.0, "max": 0.0}
    return {
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
        "min": float(a.min()),
        "max": float(a.max()),
    }


NOTE = (
    "objectives min-max normalised over the union of every front (all seeds of the search "
    "and of the sweep); reference point (1.1, 1.1); see tuning.baselines"
)


@dataclasses.dataclass
class Baselines:
    """The replicate searches and the sweeps of :func:`run_baselines`.

    Attributes
    ----------
    seeds : list of int -- seed ``k`` drove search ``k`` and sweep ``k``.
    searches : list of DataFrame -- completed trials of each search, with columns
        ``study`` and ``seed`` (the first is the study itself).
    sweeps : list of DataFrame -- each sweep's rows (:func:`tuning.sweep.run_sweep`).
    record : dict -- :func:`hypervolume_seeds` plus ``budget`` and ``note``
        (``hypervolume.json``).
    """

    seeds: list[int]
    searches: list[pd.DataFrame]
    sweeps: list[pd.DataFrame]
    record: dict[str, Any]


def sweep(
    config: StudyConfig,
    budget: int,
    trajectories: Mapping[str, Trajectory],
    seed: int,
    *,
    progress: bool = False,
) -> pd.DataFrame:
    """A same-budget random sweep: ``max(1, budget)`` log-uniform settings of
    ``config.space`` drawn with ``seed``, evaluated like the trials (same suite sensors
    and models, aggregate, limit, settling rule, init and scheme)."""
    evaluator = make_evaluator(config, trajectories, chunk=DEFAULT_SWEEP_BATCH)
    settings = random_settings(config.space, max(1, int(budget)), seed)
    return sweep_settings(evaluator, settings, progress=progress).frame


def replicate_name(study_name: str, seed: int) -> str:
    """``<study>-seed<seed>``: the study of a replicate of the search."""
    return f"{study_name}-seed{seed}"


def replicate_configs(config: StudyConfig, seeds: int = DEFAULT_SEEDS) -> list[StudyConfig]:
    """The studies of the search with the other seeds, ``<study>-seed<s>`` for ``s`` in
    ``config.seed + 1 .. config.seed + seeds - 1`` (each checked as a
    :class:`StudyConfig`: a name too long is refused here, before any run)."""
    assert config.seed is not None  # StudyConfig draws one when none is given
    return [
        dataclasses.replace(config, seed=s, study_name=replicate_name(config.study_name, s))
        for s in replicate_seeds(int(config.seed), seeds)[1:]
    ]


def check_budget(name: str, n: int, budget: int) -> None:
    """Refuse a replicate study ``name`` that holds ``n`` COMPLETE trials, more than the
    ``budget`` every seed gets (one :class:`~models.errors.InputError` line): the seeds
    would be compared on unequal budgets."""
    if n > budget:
        raise InputError(
            f"replicate study {name!r} holds {n} completed trials, more than the budget of "
            f"every seed ({budget}: --trials, or the study's own count if larger); give "
            f"--trials {n}, or another --study-name"
        )


def run_baselines(
    config: StudyConfig,
    result: StudyResult,
    n_trials: int,
    trajectories: Mapping[str, Trajectory],
    *,
    seeds: int = DEFAULT_SEEDS,
    default_storage: Path | None = None,
    progress: bool = False,
) -> Baselines:
    """The search with ``seeds`` seeds and the random sweep with as many, on one budget.

    ``result`` is the search with ``config.seed`` (already run); the others run as
    studies ``<study>-seed<s>`` in the same storage (so a rerun resumes them), each to
    ``n_trials`` completed trials with the same paper presets enqueued. Sweep ``k`` has
    as many settings as search 0 has completed trials.
    """
    assert config.seed is not None  # StudyConfig draws one when none is given
    seed_list = replicate_seeds(int(config.seed), seeds)
    searches = [result.trials().assign(study=config.study_name, seed=seed_list[0])]
    budget = len(searches[0])
    for rep in replicate_configs(config, seeds):
        r = run_study(
            rep,
            max(int(n_trials), budget),
            trajectories=trajectories,
            progress=progress,
            default_storage=default_storage,
        )
        done = r.trials()
        check_budget(rep.study_name, len(done), budget)  # extended by another run meanwhile
        searches.append(done.assign(study=rep.study_name, seed=rep.seed))
    sweeps = [sweep(config, budget, trajectories, s, progress=progress) for s in seed_list]
    rec = hypervolume_seeds(searches, sweeps, config.objectives, seeds=seed_list)
    rec["budget"] = int(budget)
    rec["note"] = NOTE
    return Baselines(seed_list, searches, sweeps, rec)
