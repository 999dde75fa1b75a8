r"""The search's first generation: the reference presets, then a scrambled Sobol' set.

NSGA-II (:class:`optuna.samplers.NSGAIISampler`) picks its first parents from
generation 0. Optuna gives a trial its generation when the sampler samples it, so an
enqueued trial (:meth:`optuna.Study.enqueue_trial`, whose parameters are all fixed) gets
none and is never a parent: on 8d1039e the paper presets were evaluated but never
bred, and generation 0 was the ``population - presets`` random trials of the first batch
*plus* the whole second batch (Optuna counts a generation full only once ``population``
of its trials are complete, and a batch is asked before any is told), so 250 trials in
batches of 50 ran 98 random trials and three bred generations.

:func:`enqueue_first` adds a trial as :meth:`~optuna.Study.enqueue_trial` does (a
WAITING trial with ``fixed_params``) and, under a genetic sampler, with the sampler's
generation key set to 0. :func:`enqueue_sobol` fills the rest of the first population
with the first ``n`` points of a scrambled Sobol' sequence (:class:`scipy.stats.qmc.Sobol`,
the engine of :class:`optuna.samplers.QMCSampler`, seeded with the study's seed) mapped to
each range as the random sampler and the random sweep map a uniform draw
(:meth:`tuning.space.SearchSpace.from_unit`, log-uniform for a log range):

.. math::

    x_j = l_j \, (h_j / l_j)^{u_j}, \qquad u \in [0, 1)^d .

So generation 0 is exactly ``population`` trials, presets included, its points spread
evenly over every range's decades (a scrambled Sobol' prefix leaves fewer gaps and
clusters than ``n`` independent draws), different for every seed. Each Sobol' trial
records its index (``user_attrs["qmc"]``): a resumed study, or a second worker on the
same storage, enqueues none twice, and a study that already holds searched trials gets
none.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from optuna.trial import TrialState, create_trial

from .space import SearchSpace

if TYPE_CHECKING:
    import optuna
    import pandas as pd

#: user attribute of a first-population Sobol' trial: its index in the sequence
ATTR = "qmc"


def generation_key(sampler: optuna.samplers.BaseSampler) -> str | None:
    """The system attribute in which a genetic sampler (NSGA-II) keeps a trial's
    generation; ``None`` for other samplers."""
    import optuna  # lazy: startup

    if isinstance(sampler, optuna.samplers.NSGAIISampler):
        return type(sampler)._get_generation_key()
    return None


def enqueue_first(
    study: optuna.Study, params: Mapping[str, float], user_attrs: Mapping[str, Any]
) -> None:
    """Enqueue ``params`` as :meth:`optuna.Study.enqueue_trial` does, as a member of
    generation 0 when the study's sampler is genetic (:func:`generation_key`)."""
    system: dict[str, Any] = {"fixed_params": dict(params)}
    key = generation_key(study.sampler)
    if key is not None:
        system[key] = 0
    study.add_trial(
        create_trial(state=TrialState.WAITING, system_attrs=system, user_attrs=dict(user_attrs))
    )


def sobol_settings(space: SearchSpace, n: int, seed: int | None) -> pd.DataFrame:
    """The first ``n`` points of the scrambled Sobol' sequence of ``space`` (scrambling
    seeded by ``seed``), mapped to its ranges; shape ``(n, P)``, columns ``space.names``."""
    from scipy.stats import qmc  # lazy: startup

    engine = qmc.Sobol(len(space.names), scramble=True, seed=seed)
    with warnings.catch_warnings():  # n need not be a power of 2: a prefix is still even
        warnings.simplefilter("ignore", UserWarning)
        u = engine.random(max(0, int(n)))
    return space.from_unit(u)


def enqueue_sobol(study: optuna.Study, space: SearchSpace, n: int, seed: int | None) -> int:
    """Enqueue the Sobol' points ``0 .. n - 1`` (:func:`sobol_settings`) that ``study``
    does not hold yet, each with :func:`enqueue_first`; none when the study holds a trial
    that is neither a preset nor one of them. Returns the number enqueued."""
    trials = study.get_trials(
        deepcopy=False, states=(TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING)
    )
    if any(not t.user_attrs.get("preset") and ATTR not in t.user_attrs for t in trials):
        return 0
    have = {int(t.user_attrs[ATTR]) for t in trials if ATTR in t.user_attrs}
    done = 0
    for i, row in enumerate(sobol_settings(space, n, seed).to_dict("records")):
        if i not in have:
            enqueue_first(study, {k: float(v) for k, v in row.items()}, {ATTR: i})
            done += 1
    return done
