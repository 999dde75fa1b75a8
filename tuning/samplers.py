"""The Optuna samplers a study can use (``--sampler``), seeded and batch-aware.

=========  ==============================================================================
``nsga2``  NSGA-II with ``population_size = batch`` (one batch is one generation) and SBX
           crossover; the default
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
