r"""The search's first generation: the reference presets, then a scrambled Sobol' set.

NSGA-II (:class:`optuna.samplers.NSGAIISampler`) picks its first parents from
generation 0. Optuna gives a trial its generation when the sampler samples it, so an
enqueued trial (:meth:`optuna.Study.enqueue_trial`, whose parameters are all fixed) gets
none and is never a parent: on 8d1039e the paper presets were evaluated but never
bred, and generation 0 was the ``population - presets`` random trials of the first batch
*plus* the whole second batch (Optuna counts a generation full only once ``population``
of its trials are complete, and a batch is asked before any is told), so 250 trials in
batches of 50 ran 98 random trials and three bred generations.

The first generation is a list of :class:`Point`: the presets (:func:`tuning.search.preset_points`),
then the first ``n`` points of a scrambled Sobol' sequence (:func:`sobol_points`;
:class:`scipy.stats.qmc.Sobol`, the engine of :class:`optuna.samplers.QMCSampler`,
seeded with the study's recorded seed) mapped to each range as the random sampler and
the random sweep map a uniform draw (:meth:`tuning.space.SearchSpace.from_unit`,
log-uniform for a log range):

.. math::

    x_j = l_j \, (h_j / l_j)^{u_j}, \qquad u \in [0, 1)^d .

So generation 0 is exactly ``population`` trials, presets included, its points spread
evenly over every range's decades (a scrambled Sobol' prefix leaves fewer gaps and
clusters than ``n`` independent draws), different for every seed.

A point is never enqueued (a WAITING trial). The worker that takes it creates its trial
RUNNING, with its parameters, its generation 0, its key (``user_attrs["preset"]`` or
``user_attrs["qmc"]``) and the worker's record in one storage write
(:func:`tuning.search.ask_owned`). Popping an enqueued trial takes two: the pop (WAITING
to RUNNING), then the worker's record. A SIGKILL between them left a RUNNING trial that
no clean-up could attribute. It held a slot of the budget, so the study ended one trial
short, and its point was never evaluated. Each batch takes the points no live trial holds
(:func:`pending`: a killed worker's trial is failed first, so its point is taken again).
Two workers that take one point at the same moment keep the lower-numbered trial
(:func:`duplicates`).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from optuna.trial import FrozenTrial, TrialState, create_trial

from .space import SearchSpace
from .study import SEED_ATTR, owner_state

if TYPE_CHECKING:
    import optuna
    import pandas as pd

#: user attribute of a first-population Sobol' trial: its index in the sequence
ATTR = "qmc"


@dataclasses.dataclass(frozen=True)
class Point:
    """A point of the first generation: ``key`` (``("preset", name)`` or ``("qmc", i)``),
    its ``params`` and the ``user_attrs`` its trial records."""

    key: tuple[str, Any]
    params: dict[str, float]
    user_attrs: dict[str, Any]


def point_key(trial: FrozenTrial) -> tuple[str, Any] | None:
    """The first-generation key of ``trial``; ``None`` for a searched trial."""
    if trial.user_attrs.get("preset"):
        return ("preset", trial.user_attrs["preset"])
    if ATTR in trial.user_attrs:
        return (ATTR, int(trial.user_attrs[ATTR]))
    return None


def generation_key(sampler: optuna.samplers.BaseSampler) -> str | None:
    """The system attribute in which a genetic sampler (NSGA-II) keeps a trial's
    generation; ``None`` for other samplers."""
    import optuna  # lazy: startup

    if isinstance(sampler, optuna.samplers.NSGAIISampler):
        return type(sampler)._get_generation_key()
    return None


def system_attrs(study: optuna.Study, point: Point) -> dict[str, Any]:
    """The system attributes of ``point``'s trial: its ``fixed_params`` (as
    :meth:`optuna.Study.enqueue_trial` writes them) and, under a genetic sampler, its
    generation 0 (:func:`generation_key`)."""
    system: dict[str, Any] = {"fixed_params": dict(point.params)}
    key = generation_key(study.sampler)
    if key is not None:
        system[key] = 0
    return system


def enqueue_first(study: optuna.Study, point: Point) -> None:
    """Enqueue ``point`` as a WAITING trial (:func:`system_attrs`). Only for a storage
    without the one-write trial creation (:func:`tuning.search.ask_owned`)."""
    study.add_trial(
        create_trial(
            state=TrialState.WAITING,
            system_attrs=system_attrs(study, point),
            user_attrs=dict(point.user_attrs),
        )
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


def searched(study: optuna.Study) -> bool:
    """Whether ``study`` holds a live or finished trial that is not a first-generation
    point (a study resumed after its first generation, or made by another sampler)."""
    trials = study.get_trials(
        deepcopy=False, states=(TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING)
    )
    return any(point_key(t) is None for t in trials)


def sobol_points(study: optuna.Study, space: SearchSpace, n: int, seed: int | None) -> list[Point]:
    """The Sobol' points ``0 .. n - 1`` of ``study`` (:func:`sobol_settings`, seeded with
    its recorded :data:`tuning.study.SEED_ATTR`, else ``seed``); none once it holds a
    searched trial (:func:`searched`)."""
    if n <= 0 or searched(study):
        return []
    seed = study.user_attrs.get(SEED_ATTR, seed)
    rows = sobol_settings(space, n, None if seed is None else int(seed)).to_dict("records")
    return [
        Point((ATTR, i), {k: float(v) for k, v in row.items()}, {ATTR: i})
        for i, row in enumerate(rows)
    ]


def _held(study: optuna.Study) -> list[tuple[int, tuple[str, Any]]]:
    """``(number, key)`` of the live trials of first-generation points: COMPLETE,
    WAITING, or RUNNING and not of a dead worker (:func:`tuning.study.owner_state`)."""
    out = []
    for t in study.get_trials(
        deepcopy=False, states=(TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING)
    ):
        key = point_key(t)
        if key is not None and (t.state != TrialState.RUNNING or owner_state(t) != "dead"):
            out.append((t.number, key))
    return out


def pending(study: optuna.Study, points: Sequence[Point]) -> list[Point]:
    """The ``points`` no live trial of ``study`` holds (:func:`_held`), in order."""
    have = {key for _, key in _held(study)}
    return [p for p in points if p.key not in have]


def duplicates(study: optuna.Study, mine: Sequence[int]) -> list[int]:
    """Of this worker's just-asked trials ``mine``, those whose point a lower-numbered
    live trial holds (another worker took it at the same moment). Every trial numbered
    below one of ``mine`` exists when this runs, so the workers agree which one keeps it."""
    held = sorted(_held(study))
    first: dict[tuple[str, Any], int] = {}
    for number, key in held:
        first.setdefault(key, number)
    want = set(mine)
    return [n for n, key in held if n in want and first[key] < n]
