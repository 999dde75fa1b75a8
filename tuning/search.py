"""The search: the paper presets first, then batched ask/evaluate/tell until the target.

One loop (:func:`run_study`): ask a population of ``batch`` trials, suggest their gains
from the :class:`~tuning.space.SearchSpace`, evaluate the whole population with one
``smo.observe`` call per scenario (:class:`~tuning.objective.Evaluator`), set the three
constraints with :meth:`optuna.trial.Trial.set_constraint` and tell the two objectives.
Everything Optuna needs to resume is in the storage (:mod:`tuning.storage`); nothing is
kept elsewhere.

``n_trials`` is the study's target: a run asks trials until the study holds
``n_trials`` COMPLETE ones (all workers together), so rerunning the same command after
a crash resumes, and a larger ``--trials`` extends the study. Several workers may
overshoot by at most one batch each.

The first batches evaluate the reference presets of the observer
(:func:`preset_points`): the paper's (``paper-sosmo-60``, ...; in a study of the
implicit scheme the same gains as ``paper-sosmo-60-implicit``, ...) or, for the Kalman
baseline, ``kalman-*``. So they are evaluated first, from the study's ``init`` (default
``smo.DEFAULT_COMPARISON_INIT``, ``"ls-slope"``, for every observer) and under its scheme
like every trial, and always appear on the chart. Under NSGA-II they are members of its
first generation, which scrambled Sobol' points fill up to
:func:`tuning.samplers.first_generation` trials (:mod:`tuning.population`): the search
breeds from an even look at every range, presets included. No point is enqueued: each
batch creates the trials of the points no live trial holds, each in one storage write
(:func:`ask_owned`), so a kill at any instant loses neither a trial nor a point.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import optuna
from optuna.trial import TrialState, create_trial

from models.errors import InputError
from models.trajectory import Trajectory
from models.validate import check_number
from smo import presets, registry
from smo.presets import Preset

from .objective import CONSTRAINTS, OBJECTIVES, Evaluator, check_init, load_scenarios
from .pareto import pareto_mask
from .population import (
    Point,
    duplicates,
    enqueue_first,
    pending,
    sobol_points,
    system_attrs,
)
from .samplers import QMC_FIRST, first_generation
from .space import SearchSpace, settings_from_params
from .storage import cleanup_deadline, group_commit, open_storage, signals_held
from .study import (
    ATTR,
    StudyConfig,
    fail_dead_trials,
    open_study,
    owner_state,
    stored_init,
    worker_id,
)
from .suite import Suite

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)


# -- the paper presets -----------------------------------------------------------------
def paper_presets(observer: str, scheme: str = "euler", sensor: str | None = None) -> list[str]:
    """Names of the reference presets of ``observer`` under ``scheme``, the ones a study
    evaluates first: the paper's (``paper-fosmo-60``, ...; under ``"implicit"``
    ``paper-fosmo-60-implicit``, ...), for ``"kalman"`` the ``kalman-*`` presets, for
    ``"sosmo-adaptive"`` / ``"fosmo-adaptive"`` the ``adaptive-sosmo-*`` /
    ``adaptive-fosmo-*`` ones. With a
    ``sensor`` class, a preset made for another class is left out (``kalman-enc2048``
    for ``enc-2048``, ``kalman-abs48`` for ``abs-48``); the paper's state none."""
    prefix = registry.estimator(observer).reference  # smo.registry: the kind's prefix
    out = []
    for n in presets.names():
        if n.startswith(prefix):
            p = presets.load(n)
            mine = sensor is None or p.sensor is None or p.sensor == sensor
            if p.observer == observer and p.scheme == scheme and mine:
                out.append(n)
    return sorted(out)


def preset_params(space: SearchSpace, preset: Preset, traj: Trajectory) -> dict[str, float]:
    r"""The point of ``space`` that is ``preset``.

    FOSMO presets given by ``zeta`` map exactly (the space searches ``zeta``); a preset
    given by ``lambda3`` is mapped through

    .. math:: \zeta = \sqrt{\lambda_1 (\lambda_2/\lambda_1)^2 / (4 \lambda_3 U)}

    with ``U = -r/J`` of ``traj``. Per-wheel values are averaged over the wheels of each
    group in log space (exact when they are equal, as in the paper's tables).
    """
    if preset.needs_U:  # FOSMO by zeta: the space's own gains
        per = {
            p.name: np.broadcast_to(np.asarray(preset.params[p.name], float), (4,))
            for p in space.params
        }
    else:
        gains = preset.gains_for(traj).broadcast(1)
        per = {k: v[0] for k, v in gains.items()}
        if "zeta" not in per and "zeta" in space.names:  # FOSMO by lambda3
            U = -np.asarray(traj.radius, float) / np.asarray(traj.inertia, float)
            l1, l2, l3 = per["lambda1"], per["lambda2"], per["lambda3"]
            per["zeta"] = np.sqrt(l1 * (l2 / l1) ** 2 / (4.0 * l3 * U))

    def geomean(v: np.ndarray) -> float:
        return float(v[0]) if np.all(v == v[0]) else float(np.exp(np.mean(np.log(v))))

    out = {}
    for p in space.params:
        v = np.asarray(per[p.name], float)
        if space.split == "shared":
            out[p.name] = geomean(v)
        else:
            out[f"{p.name}_front"] = geomean(v[:2])
            out[f"{p.name}_rear"] = geomean(v[2:])
    return out


def unrepresented(space: SearchSpace, preset: Preset, traj: Trajectory) -> list[str]:
    """Why ``preset`` is not a point of ``space``: its values outside their ranges
    (:meth:`SearchSpace.outside`) and gains the space leaves at a default the preset does
    not have (a Kalman preset with ``q_omega != 0`` in a space without ``q_omega``), as
    ``"name=value"``; empty when it is a point of the space."""
    why = space.outside(preset_params(space, preset, traj))
    for name, default in registry.KINDS[space.observer].defaults.items():
        if name not in {p.name for p in space.params}:  # left at its default
            v = np.asarray(preset.params.get(name, default), float)
            if np.any(v != default):
                why.append(f"{name}={float(v.max()):g} (not searched: {default:g})")
    return why


def preset_label(name: str, preset_init: str | None, study_init: str | None) -> str:
    """``name``, or ``"name (init STUDY_INIT)"`` when the preset was evaluated under
    another init than its own (empty ``name``: not a preset)."""
    if not name or not preset_init or not study_init or preset_init == study_init:
        return name
    return f"{name} (init {study_init})"


def preset_points(
    space: SearchSpace,
    traj: Trajectory,
    names: Sequence[str] | None = None,
    *,
    init: str | None = None,
    scheme: str = "euler",
    sensor: str | None = None,
) -> list[Point]:
    """The reference presets as points of the first generation (:class:`Point`, key
    ``("preset", name)``, user attrs ``preset`` and ``preset_init``), evaluated first
    (:func:`run_study` takes those no live trial holds) and always on the chart.

    ``names`` defaults to :func:`paper_presets` of the space's observer, ``scheme`` and
    ``sensor`` class (the study's). Every trial of a study runs from the study's ``init`` (default
    ``smo.DEFAULT_COMPARISON_INIT``), presets included, so the front is compared from
    one start. A preset whose own ``init`` differs is still taken, with a
    log line; its trial records ``preset_init`` and is labelled ``NAME (init STUDY_INIT)``
    (:func:`preset_label`). A preset that is not a point of the space
    (:func:`unrepresented`: a narrowed range, or ``q_omega = 0`` in a space that searches
    ``q_omega`` log-uniformly) is left out, with a log line.
    """
    init = check_init(init, space.observer)
    names = paper_presets(space.observer, scheme, sensor) if names is None else list(names)
    out = []
    for name in names:
        preset = presets.load(name)
        why = unrepresented(space, preset, traj)
        if why:
            log.info(
                "preset %s is not a point of the search space (%s): not evaluated",
                name,
                ", ".join(why),
            )
            continue
        if preset.init != init:
            log.info(
                "preset %s declares init %r; evaluated under the study's init %r like every "
                "trial (labelled %r)",
                name,
                preset.init,
                init,
                preset_label(name, preset.init, init),
            )
        params = preset_params(space, preset, traj)
        out.append(Point(("preset", name), params, {"preset": name, "preset_init": preset.init}))
    return out


# -- the trials ------------------------------------------------------------------------
@dataclasses.dataclass
class StudyResult:
    """A finished run: the study and this run's bookkeeping.

    Attributes
    ----------
    study : optuna.Study
    config : StudyConfig
    storage : str -- where the study lives (path, ``:memory:`` or URL, its password
        masked: :func:`tuning.rdb.mask_url`).
    told : list of int -- trial numbers told by this run.
    seconds : float -- wall time of the ask/evaluate/tell loop.
    """

    study: optuna.Study
    config: StudyConfig
    storage: str
    told: list[int]
    seconds: float

    def trials(self) -> pd.DataFrame:
        """One row per COMPLETE trial: ``number``, params, the objectives ``t_settle`` and
        ``chattering``, ``nrmse_force``, the constraint values ``c_*``, ``n_unsettled``
        (lanes not settled), ``feasible``, ``preset`` (name or empty), ``preset_label``
        (:func:`preset_label`)."""
        return completed_trials_frame(self.study, self.config.space, self.config.nrmse_limit)


def completed_trials_frame(
    study: optuna.Study, space: SearchSpace, nrmse_limit: float | None = None
) -> pd.DataFrame:
    """COMPLETE trials of ``study`` as a frame (see :meth:`StudyResult.trials`)."""
    import pandas as pd  # lazy: startup

    limit = (
        nrmse_limit
        if nrmse_limit is not None
        else float(study.user_attrs.get(ATTR, {}).get("nrmse_limit", np.nan))
    )
    study_init = stored_init(study.user_attrs.get(ATTR, {}))
    objectives = tuple(study.user_attrs.get("objective_names", OBJECTIVES))
    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        row = {"number": t.number, **{n: t.params.get(n, np.nan) for n in space.names}}
        row.update(dict(zip(objectives, t.values)))
        c = t.constraints
        row["c_nrmse_force"] = c.get("nrmse_force", np.nan)
        row["nrmse_force"] = row["c_nrmse_force"] + limit
        row["c_diverged"] = c.get("diverged", np.nan)
        row["c_settled"] = c.get("settled", np.nan)
        row["feasible"] = bool(all(v <= 0 for v in c.values()))
        row["n_unsettled"] = int(t.user_attrs.get("n_unsettled", c.get("settled", -1)))
        row["preset"] = t.user_attrs.get("preset", "")
        row["preset_label"] = preset_label(
            row["preset"], t.user_attrs.get("preset_init"), study_init
        )
        rows.append(row)
    cols = [
        "number",
        *space.names,
        *objectives,
        *(["nrmse_force"] if "nrmse_force" not in objectives else []),
        "c_nrmse_force",
        "c_diverged",
        "c_settled",
        "n_unsettled",
        "feasible",
        "preset",
        "preset_label",
    ]
    return pd.DataFrame(rows, columns=cols)


# -- the loop --------------------------------------------------------------------------
def ask_owned(
    study: optuna.Study,
    worker: str,
    *,
    waiting: bool = True,
    attrs: Mapping[str, Any] | None = None,
    point: Point | None = None,
) -> optuna.Trial:
    """``study.ask()`` for a trial that carries ``user_attrs["worker"]`` from its first
    storage record on, so a process killed at any point leaves RUNNING trials that
    :func:`tuning.study.fail_dead_trials` can attribute. ``attrs`` (e.g. the worker's
    ``sampler_seed``) are written with it; ``point`` (a first-generation
    :class:`~tuning.population.Point`) makes it that point's trial: its parameters fixed,
    its generation 0, its key.

    New trials are created from a RUNNING template holding the record (one journal
    record, as ``study.ask`` writes). An enqueued (WAITING) trial, which only a study of
    another tool or version holds, is popped by ``study.ask`` (which creates a new trial
    when none is left) and gets the record right after: a SIGKILL between the two writes
    leaves a RUNNING trial that only :data:`tuning.study.ORPHAN_AGE` frees, so the first
    generation is never enqueued (:mod:`tuning.population`). The whole call runs with
    SIGINT and SIGTERM held (:func:`tuning.storage.signals_held`). Written for Optuna
    5.1: relies on the storage API ``create_new_trial(template_trial=...)`` and, to keep
    samplers from a stale per-thread trial cache, on the private ``Study._storage``,
    ``Study._study_id`` and ``Study._thread_local`` as ``study.ask`` uses them; if those
    are not there it falls back to ``study.ask()`` plus ``set_user_attr`` (a ``point``
    enqueued first).
    """
    storage = getattr(study, "_storage", None)
    local = getattr(study, "_thread_local", None)
    attrs = {"worker": worker, **dict(attrs or {}), **(point.user_attrs if point else {})}
    with signals_held():
        if storage is None or local is None or not hasattr(study, "_study_id"):
            if point is not None:
                enqueue_first(study, point)
            t = study.ask()
            for k, v in attrs.items():
                t.set_user_attr(k, v)
            return t
        if waiting and point is None:
            t = study.ask()
            for k, v in attrs.items():
                t.set_user_attr(k, v)
            return t
        system = system_attrs(study, point) if point is not None else {}
        template = create_trial(state=TrialState.RUNNING, user_attrs=attrs, system_attrs=system)
        trial_id = storage.create_new_trial(study._study_id, template_trial=template)
        local.cached_all_trials = None
        return optuna.Trial(study, trial_id)


def _count(study: optuna.Study) -> tuple[int, int]:
    """``(complete, in flight)``: COMPLETE trials, and RUNNING trials of live workers."""
    trials = study.get_trials(deepcopy=False)
    complete = sum(t.state == TrialState.COMPLETE for t in trials)
    running = sum(t.state == TrialState.RUNNING and owner_state(t) == "alive" for t in trials)
    return complete, running


def surplus(study: optuna.Study, mine: Sequence[int], n_trials: int) -> list[int]:
    """Of this worker's just-asked trials ``mine``, those beyond the study's total.

    Workers that ask at the same moment each see room for a batch, and together would
    overshoot ``n_trials``. Every live trial (COMPLETE, or RUNNING and not of a dead
    worker) is ranked by its number, which the storage hands out in order; a trial whose
    rank is ``>= n_trials`` is surplus. Every trial numbered below one of ``mine`` already
    exists when this runs, so the workers agree on the ranks and the study ends with
    exactly ``n_trials`` COMPLETE trials.
    """
    live = sorted(
        t.number
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
        if t.state == TrialState.COMPLETE or owner_state(t) != "dead"
    )
    over = set(live[int(n_trials) :])
    return [n for n in mine if n in over]


def _fail_unfinished(study: optuna.Study, worker: str) -> None:
    """Tell FAIL for every RUNNING trial of this ``worker`` (its batch, and a trial asked
    the instant the signal came, before the batch list held it), with SIGINT and SIGTERM
    held meanwhile (:func:`tuning.storage.signals_held`: a second Ctrl-C must not leave
    half of them RUNNING). On an RDB each statement waits at most
    :data:`tuning.rdb.CLEANUP_TIMEOUT` a statement; trials it cannot fail then (a stalled
    server) are failed by the next run (:func:`tuning.study.fail_dead_trials`)."""
    with signals_held(), cleanup_deadline():
        try:
            for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
                if t.user_attrs.get("worker") == worker:
                    study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
        except Exception as exc:  # a storage that fails: the next run fails them
            log.debug("left this worker's unfinished trials to the next run: %s", exc)


def study_trajectories(config: StudyConfig, progress: bool = False) -> dict[str, Trajectory]:
    """The ground truth a study runs on: its suite's cases (:meth:`Suite.trajectories`,
    simulated in batches and cached) or its scenarios (:func:`load_scenarios`)."""
    if config.suite is not None:
        return config.suite.trajectories(progress=progress)
    return load_scenarios(config.scenarios)


def make_evaluator(
    config: StudyConfig,
    trajectories: Mapping[str, Trajectory],
    suite: Suite | None = None,
    **options: Any,
) -> Evaluator:
    """The :class:`Evaluator` of ``config`` on ``trajectories``: each case of ``suite``
    (default ``config.suite``) measured by its own encoder and torque class and observed
    with its own model mismatch, under ``config.scheme`` in ``config.form``, aggregated with
    ``config.aggregate``.
    ``options`` replace :class:`Evaluator` fields (e.g. ``chunk``, ``scheme``,
    ``encoders``): the one place a study's settings become an evaluator's."""
    suite = suite if suite is not None else config.suite
    kw: dict[str, Any] = {
        "require_convergence": config.require_convergence,
        "init": config.init,
        "scheme": config.scheme,
        "form": config.form,
        "encoders": suite.encoders() if suite is not None else None,
        "mismatches": suite.mismatches() if suite is not None else None,
        "torques": suite.torques() if suite is not None else None,
        "aggregate": config.aggregate,
    }
    kw.update(options)
    return Evaluator(config.space, trajectories, config.nrmse_limit, **kw)


def run_study(
    config: StudyConfig,
    n_trials: int,
    *,
    trajectories: Mapping[str, Trajectory] | None = None,
    progress: bool = False,
    default_storage: Path | None = None,
    on_batch: Callable[[int], None] | None = None,
) -> StudyResult:
    """Run (or continue) the study until it holds ``n_trials`` COMPLETE trials.

    Parameters
    ----------
    config : StudyConfig
    n_trials : int -- target number of COMPLETE trials in the study (>= 1); trials failed
        by a crash do not count.
    trajectories : ``{scenario: Trajectory}``; default :func:`study_trajectories`.
    progress : show a tqdm bar (stderr) with the current Pareto-front size.
    default_storage : journal path used when ``config.storage`` is ``None``.
    on_batch : called with the number of trials told so far by this run after each batch
        (the crash tests use it to know when to kill).

    Returns
    -------
    StudyResult
    """
    check_number("run_study", "n_trials", n_trials, lo=1)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage, where = open_storage(config.storage, default=default_storage)
    study = open_study(config, storage)
    trajs = trajectories if trajectories is not None else study_trajectories(config, progress)
    if list(trajs) != list(config.scenarios):
        raise InputError(f"trajectories {list(trajs)} do not match scenarios {config.scenarios}")
    evaluator = make_evaluator(config, trajs)
    space = config.space
    fail_dead_trials(study)
    points: list[Point] = []  # the first generation; each batch takes those not held
    if paper_presets(space.observer, config.scheme, config.sensor):
        points += preset_points(
            space,
            next(iter(trajs.values())),
            init=config.init,
            scheme=config.scheme,
            sensor=config.sensor,
        )
    if config.sampler in QMC_FIRST:
        first = int(config.first) or first_generation(n_trials, config.batch)
        first = min(first, int(n_trials))  # no point beyond the budget
        points += sobol_points(study, space, first - len(points), config.seed)
    me = worker_id()
    mine = {"sampler_seed": int(config.seed)} if config.seed is not None else {}

    finished, running = _count(study)
    bar = None
    if progress:
        from tqdm import tqdm  # lazy: startup

        bar = tqdm(
            total=int(n_trials),
            initial=min(finished, n_trials),
            unit="trial",
            desc=config.study_name,
            disable=not progress,
            dynamic_ncols=True,
        )
    told: list[int] = []
    t0 = time.perf_counter()
    try:
        while True:
            k = min(int(config.batch), int(n_trials) - finished - running)
            if k <= 0:
                break
            trials: list[optuna.Trial] = []
            params: list[dict] = []
            try:
                waiting = bool(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))
                todo = pending(study, points)[:k] if points else []
                for j in range(k):
                    point = todo[j] if j < len(todo) else None
                    t = ask_owned(study, me, waiting=waiting, attrs=mine, point=point)
                    trials.append(t)
                    params.append(space.suggest(t))
                numbers = [t.number for t in trials]
                extra = set(surplus(study, numbers, n_trials))
                extra |= set(duplicates(study, numbers)) if todo else set()
                if extra:
                    for t in trials:
                        if t.number in extra:
                            study.tell(t, state=TrialState.FAIL, skip_if_finished=True)
                    keep = [i for i, t in enumerate(trials) if t.number not in extra]
                    trials, params = [trials[i] for i in keep], [params[i] for i in keep]
                    if not trials:
                        break
                res = evaluator(settings_from_params(space, params))
                values = res[list(config.objectives)].to_numpy(float)
                cons = {c: res[f"c_{c}"].to_numpy(float) for c in CONSTRAINTS}
                n_unsettled = res["n_unsettled"].to_numpy(int)
                with group_commit(storage):
                    for i, t in enumerate(trials):
                        if not config.require_convergence:  # else the constraint holds the count
                            t.set_user_attr("n_unsettled", int(n_unsettled[i]))
                        for c in CONSTRAINTS:
                            t.set_constraint(c, cons[c][i])
                        study.tell(t, values[i].tolist())
                        told.append(t.number)
            except BaseException:  # Ctrl-C, SIGTERM, a crash: no trial left RUNNING
                _fail_unfinished(study, me)  # within CLEANUP_TIMEOUT on an RDB
                raise
            if on_batch is not None:
                on_batch(len(told))
            finished, running = _count(study)
            if bar is not None:
                frame = completed_trials_frame(study, space, config.nrmse_limit)
                feas = frame[frame["feasible"]]
                front = int(pareto_mask(feas[list(config.objectives)].to_numpy(float)).sum())
                bar.n = min(finished, int(n_trials))
                bar.set_postfix(front=front, feasible=len(feas), refresh=False)
                bar.refresh()
    finally:
        if bar is not None:
            bar.close()
    fail_dead_trials(study)  # a survivor cleans up after workers that died meanwhile
    return StudyResult(study, config, where, told, time.perf_counter() - t0)
