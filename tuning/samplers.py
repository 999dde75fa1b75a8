"""The Optuna samplers a study can use (``--sampler``), seeded and batch-aware.

=========  ==============================================================================
``nsga2``  NSGA-II with ``population_size = batch`` (one batch is one generation) and SBX
           crossover, its first generation the reference presets plus scrambled Sobol'
           points (:mod:`tuning.population`), :func:`first_generation` trials; the
           default
``tpe``    multi-objective TPE with the constant liar (a batch is asked before any result
           is told); its cost per trial grows with the study
``gp``     Gaussian-process sampler (needs ``torch``), for small budgets
``random`` independent sampling in each range (log-uniform for log ranges)
=========  ==============================================================================
"""

from __future__ import annotations

import os
import warnings
from typing import TYPE_CHECKING

from models.errors import InputError
from models.validate import check_choice

if TYPE_CHECKING:
    import optuna

SAMPLERS: tuple[str, ...] = ("nsga2", "tpe", "gp", "random")
#: Trials per ask/evaluate/tell round = NSGA-II population. The observer's cost per call
#: is mostly per time step, so larger batches are cheaper per trial
#: (``benchmarks/bench_tune.py`` measures it).
DEFAULT_BATCH = 100
#: Samplers whose first generation is a scrambled Sobol' set (:mod:`tuning.population`),
#: enqueued by :func:`tuning.search.run_study` after the reference presets.
QMC_FIRST: frozenset[str] = frozenset({"nsga2"})
#: The first generation holds at most this many populations, and at most
#: :data:`FIRST_SHARE` of the budget (:func:`first_generation`).
FIRST_POPULATIONS = 4
FIRST_SHARE = 0.4


def first_generation(n_trials: int, population: int) -> int:
    """Size of NSGA-II's first generation (presets and Sobol' points) for a budget of
    ``n_trials``: ``k`` whole populations, ``k = clip(floor(0.4 n_trials / population),
    1, 4)`` (:data:`FIRST_SHARE`, :data:`FIRST_POPULATIONS`), so batches and generations
    stay aligned.

    Generation 0 is where the search looks before it breeds; the ones after it are
    ``population`` each. At the main job's budget (250 trials, populations of 25) that is
    100 quasi-random points, then six bred generations. Measured there
    (``benchmarks/search_vs_random.py``, the main job's hypervolume test, seeds 0-2), it
    beat the same random sweep for 6 of 8 estimators, against 3 for one population of 50
    Sobol' points then 4 bred generations of 50, 5 for 25 then 9 of 25, 4 for 16 then 15
    of 16 and 3 for 100 then 9 of 16 (8d1039e: 3). The feasible sets are small (of 2000
    random points 5 FOSMO, 1 adaptive SOSMO, 0 implicit SOSMO and 0 SOSMO ones are
    feasible), so the search needs both a wide quasi-random look and generations to breed
    from what it found; and with so few feasible points a verdict over 3 seeds is partly
    luck: at seeds 3-5 these settings beat the sweep for 3 of 8 (8d1039e's for 2). The
    plain SOSMO ties at both: none of its 1500 searched and swept points passes the
    ``nrmse_force`` limit (the script's constraint table), an empty front for either.
    Seeds 0-2 / 3-5 of the other settings: populations of 10 (40 first) 4 / 4, of 25 with
    50 first 3 / 3, of 50 (100 first) 1 / 2; ``tpe`` (presets first) 6 / 5, the steadiest,
    at 1.6-2x the wall time of a search-and-sweep (``--sampler tpe``).
    """
    p = max(1, int(population))
    k = min(FIRST_POPULATIONS, max(1, int(FIRST_SHARE * int(n_trials)) // p))
    return k * p


def fresh_seed() -> int:
    """A sampler seed from ``os.urandom`` (31 bits): what a worker started without
    ``--seed`` uses, so two workers never ask the same points (recorded on each trial as
    ``user_attrs["sampler_seed"]``)."""
    return int.from_bytes(os.urandom(4), "little") & 0x7FFFFFFF


def make_sampler(
    name: str, *, seed: int | None = 0, population: int = DEFAULT_BATCH
) -> optuna.samplers.BaseSampler:
    """The Optuna sampler ``name`` (one of :data:`SAMPLERS`), seeded.

    ``nsga2`` uses ``population_size = population`` (one batch is one generation) and SBX
    crossover; ``tpe`` uses the constant liar (a batch is asked before any result is
    told); ``gp`` needs ``torch``.
    """
    # heavy: only when a study is run, not at `smo-tune --help`
    import optuna  # lazy: startup

    check_choice("", "sampler", name, SAMPLERS)
    if name == "nsga2":
        # SBX, NSGA-II's own crossover for real-coded genes (Deb 2002), applied by Optuna in
        # the log-transformed space; it beat Optuna's default uniform crossover on the
        # chicanes at 2000 trials (hypervolume vs the same random sweep, both observers)
        with warnings.catch_warnings():  # SBXCrossover is marked experimental
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            crossover = optuna.samplers.nsgaii.SBXCrossover()
        return optuna.samplers.NSGAIISampler(
            population_size=max(2, population), seed=seed, crossover=crossover
        )
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, constant_liar=True, multivariate=True)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    try:
        import torch  # noqa: F401  # lazy: optional
    except ImportError:
        raise InputError(
            "--sampler gp needs torch (pip install torch); valid without it: nsga2, tpe, random"
        ) from None
    return optuna.samplers.GPSampler(seed=seed)
