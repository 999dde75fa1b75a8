"""The upper bound of every count ``tune`` and ``sweep`` take, and why.

A count sizes work and memory: without a bound, ``--seeds 1000000000000`` builds a seed
list of 3.5 GB after the main search, and ``--seeds 100000`` runs that many replicate
searches. Each bound is checked with the other flags, before any work
(:func:`models.arguments.check_count`), and by the functions the flags feed
(:func:`tuning.tune.tune`, :func:`tuning.baselines.run_baselines`), so memory is bounded
by design, not by luck.

==================  ========  ==========================================================
count               bound     why
==================  ========  ==========================================================
``--trials``        20 000    Optuna keeps every trial of a study in memory (a few kB
                              each, with its user attributes) and replays a journal in
                              full on every start; 10x the largest documented study
``--seeds``         10        each seed is a whole search and a random sweep of the same
                              budget; 3 give the honest comparison, 10 a tight spread
``--batch`` (tune)  1 000     one batch is one NSGA-II generation, evaluated in one
                              observer call of ``batch`` x 4 lanes per case
``--batch`` (sweep) 10 000    settings per observer call: its state arrays grow with it
``--random``        100 000   :data:`tuning.space_spec.MAX_SWEEP`, as for ``--grid``
grid sizes          100 000   :data:`tuning.space_spec.MAX_SWEEP` (each COUNT and their
                              product, checked before any array is made)
replicate seeds     < 2^32    ``--seed`` .. ``--seed + --seeds - 1`` are all sampler
                              seeds (:func:`models.limits.check_seed`)
==================  ========  ==========================================================
"""

from __future__ import annotations

from models.arguments import check_count
from models.limits import check_seed

from .space_spec import MAX_SWEEP

#: most trials a study may be asked for
MAX_TRIALS = 20_000
#: most seeds of the search and of the random sweep
MAX_SEEDS = 10
#: largest batch (NSGA-II population) of ``tune``
MAX_TUNE_BATCH = 1_000
#: largest batch of ``sweep``
MAX_SWEEP_BATCH = 10_000
#: most settings of ``sweep --random`` (and of a grid)
MAX_RANDOM = MAX_SWEEP


def replicate_seeds(seed: int, n: int) -> list[int]:
    """The seeds of the search and of its replicates: ``[seed, ..., seed + n - 1]``, with
    ``1 <= n <=`` :data:`MAX_SEEDS` and each a sampler seed in ``[0, 2**32)``.

    Raises
    ------
    InputError
        ``--seeds must be an integer in [1, 10], got 100000``, or a last seed past 2**32.
    """
    check_count("--seeds", n, MAX_SEEDS)
    check_seed(f"--seed + --seeds - 1 (the last replicate's seed, --seeds {n})", int(seed) + n - 1)
    return [int(seed) + k for k in range(n)]
