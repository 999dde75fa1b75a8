"""``smo-tune tune`` as a function: run the study, then write its report folder.

:func:`tune` runs the study (:func:`tuning.search.run_study`) on its suite (or its
scenarios) and, when asked, the honest baselines (:mod:`tuning.baselines`: the search
and the same-budget random sweep with several seeds each); :func:`tables` turns them
into frames, a hypervolume record and presets (pure: no files); every exported preset,
and every front point, is then scored on the test suite (:func:`tuning.validate.
validate_front`); :func:`write_outputs` writes it all into ``out/``:

==================================  ====================================================
``trials.csv``                      ``study.trials_dataframe()`` (Optuna's columns; the
                                    training figures)
``pareto.csv``                      the feasible Pareto front (:func:`tuning.pareto.front`;
                                    the training figures)
``baseline.csv``                    the first same-budget random sweep, seeded with
                                    ``config.seed`` (:func:`baseline_sweep`)
``hypervolume.json``                the searches vs the sweeps over the seeds
                                    (:func:`tuning.baselines.hypervolume_seeds`)
``pareto.png``                      :func:`tuning.plots.pareto_figure`
``generalisation.csv``, ``.png``    every front point on the training and the test suite
                                    (:func:`tuning.plots.generalisation_figure`)
``presets/<study>-<pick>.toml``     ``<pick>`` in fastest, smoothest, knee
                                    (:func:`tuning.pareto.front_presets`), each with its
                                    ``[validated]`` table
==================================  ====================================================

The default storage is the journal file ``out/journal.log``. Every input is checked
before anything is written into ``out/``: the folder (:func:`check_output`), then the
storage and the study in it (:func:`check_storage`: a path that is not a journal, a
database that does not answer, a study of other settings); only then is ``tune.json``
written (:func:`claim_output`; a storage URL's password masked).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import optuna

from models.arguments import check_count, check_folder
from models.errors import InputError
from models.fileio import atomic_path, write_text
from models.trajectory import Trajectory
from smo.presets import Preset

from .baselines import DEFAULT_SEEDS, check_budget, replicate_configs, run_baselines, sweep
from .bounds import suite_bounds
from .counts import MAX_TRIALS
from .objective import quasi_static_estimator
from .pareto import front, front_presets, pick_presets, save_presets
from .plots import plot_generalisation, plot_pareto
from .regime import DEFAULT_REGIME, REGIMES, Regime, regime
from .search import StudyResult, run_study, study_trajectories
from .space_check import check_space
from .storage import mask_url, open_storage, storage_errors
from .study import StudyConfig, open_study
from .suite import Suite
from .validate import Validation, closest, validate_front

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)


@dataclasses.dataclass
class TuneOutputs:
    """Files written by :func:`tune` and the numbers behind them.

    Attributes
    ----------
    result : StudyResult -- the study and this run's bookkeeping.
    trials : DataFrame -- completed trials (:meth:`StudyResult.trials`).
    front : DataFrame -- the feasible Pareto front of ``trials``.
    baseline : DataFrame or None -- the first same-budget random sweep.
    hypervolume : dict -- :func:`tuning.baselines.hypervolume_seeds` record (empty
        without a baseline).
    presets : ``{kind: path}`` of the exported presets.
    files : ``{"trials"|"pareto"|"baseline"|"hypervolume"|"plot"|"generalisation"|
        "generalisation_plot": path}``.
    validation : the front on the training and the test suite, or None (no test suite
        or no front).
    closest : without a front, what breaks for the trial nearest to feasibility
        (:func:`tuning.validate.closest`); else ``""``.
    """

    result: StudyResult
    trials: pd.DataFrame
    front: pd.DataFrame
    baseline: pd.DataFrame | None
    hypervolume: dict[str, Any]
    presets: dict[str, Path]
    files: dict[str, Path]
    validation: Validation | None = None
    closest: str = ""


@dataclasses.dataclass
class TuneTables:
    """Everything the files of a tune run are made of (:func:`tables`)."""

    study_trials: pd.DataFrame  #: ``study.trials_dataframe()`` -> trials.csv
    trials: pd.DataFrame  #: completed trials of every search run (``study``, ``seed``)
    front: pd.DataFrame  #: feasible Pareto front -> pareto.csv
    baseline: pd.DataFrame | None  #: random sweep -> baseline.csv
    hypervolume: dict[str, Any]  #: -> hypervolume.json (empty without a baseline)
    picks: dict[str, int]  #: rows of ``front`` marked on the plot
    presets: dict[str, Preset]  #: -> presets/<name>.toml
    title: str  #: the plot's title
    validation: Validation | None = None  #: -> generalisation.csv/.png, [validated]
    regime: Regime = REGIMES[DEFAULT_REGIME]  #: what the front trades (tuning.regime)
    #: the torque-only estimate on the training cases (quasi_static_estimator), one row,
    #: drawn on the plot as the point an observer must beat
    reference: pd.DataFrame | None = None


def baseline_sweep(
    config: StudyConfig,
    budget: int,
    trajectories: Mapping[str, Trajectory],
    *,
    progress: bool = False,
) -> pd.DataFrame:
    """The random sweep a search must beat, seeded with ``config.seed``
    (:func:`tuning.baselines.sweep`)."""
    assert config.seed is not None  # StudyConfig draws one when none is given
    return sweep(config, budget, trajectories, int(config.seed), progress=progress)


def tables(
    result: StudyResult,
    baseline: pd.DataFrame | None = None,
    hypervolume: Mapping[str, Any] | None = None,
    searches: Sequence[pd.DataFrame] | None = None,
) -> TuneTables:
    """The frames, hypervolume record, picks and presets of a finished study (no files);
    ``hypervolume`` is the record of :func:`tuning.baselines.run_baselines` (``{}``
    without a baseline).

    The front, and the presets picked from it, are those of every search run
    (``searches``: the study and its replicates with other seeds, each with columns
    ``study`` and ``seed``; default the study alone): the budget spent on the replicates
    is not thrown away, and a seed that found no feasible point does not leave the
    output empty. The hypervolume compares the seeds one by one."""
    import pandas as pd  # lazy: startup

    config = result.config
    trials = result.trials()
    if searches:
        searched = pd.concat(list(searches), ignore_index=True)
    else:
        searched = trials.assign(study=config.study_name, seed=config.seed)
    reg = regime(config.regime)
    fr = front(searched, reg.objectives)
    hv = dict(hypervolume or {})
    picks: dict[str, int] = {}
    found: dict[str, Preset] = {}
    if len(fr):
        picks = pick_presets(fr, reg.objectives, reg.picks)
        found = front_presets(
            fr,
            config.space,
            config.study_name,
            scenarios=config.scenarios,
            nrmse_limit=config.nrmse_limit,
            init=config.init,
            scheme=config.scheme,
            sensor=config.sensor,
            regime=reg,
            torque=config.torque,
            form=config.form,
        )
    where = f"suite {config.suite.name}, " if config.suite is not None else ""
    n_runs = searched["study"].nunique()
    runs = f" x {n_runs} seeds" if n_runs > 1 else ""
    title = (
        f"{config.study_name}: {len(trials)} trials{runs}, {config.sampler}, {where}"
        f"aggregate {config.aggregate}, NRMSE <= {config.nrmse_limit:g} %, init {config.init}, "
        f"scheme {config.scheme}"
        + ("" if config.form == "plain" else f", form {config.form}")
        + ("" if reg.name == "driving" else f", regime {reg.name}")
    )
    return TuneTables(
        result.study.trials_dataframe(),
        searched,
        fr,
        baseline,
        hv,
        picks,
        found,
        title,
        regime=reg,
    )


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    """``frame`` as CSV (no index), written atomically to ``path``."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)
    return path


def write_outputs(
    t: TuneTables, out: str | os.PathLike[str]
) -> tuple[dict[str, Path], dict[str, Path]]:
    """Write the files of ``t`` into ``out`` (the table in the module docstring).

    Returns
    -------
    ``(files, presets)`` -- ``{kind: path}`` of the data files and of the presets.
    """
    out = Path(out)
    files = {
        "trials": write_csv(out / "trials.csv", t.study_trials),
        "pareto": write_csv(out / "pareto.csv", t.front),
    }
    if t.baseline is not None:
        files["baseline"] = write_csv(out / "baseline.csv", t.baseline)
        files["hypervolume"] = write_text(
            out / "hypervolume.json", json.dumps(t.hypervolume, indent=2) + "\n"
        )
    v = t.validation
    exported = save_presets(v.presets if v is not None else t.presets, out / "presets")
    hv = t.hypervolume
    first = (
        {"hv_search": hv["hv_search"][0], "hv_baseline": hv["hv_sweep"][0]}
        if hv.get("hv_search")
        else None
    )
    files["plot"] = plot_pareto(
        t.trials,
        out / "pareto.png",
        baseline=t.baseline,
        picks=t.picks,
        title=t.title,
        hv=first,
        regime=t.regime,
        reference=t.reference,
    )
    if v is not None:
        files["generalisation"] = write_csv(out / "generalisation.csv", v.gap)
        files["generalisation_plot"] = plot_generalisation(
            v.gap,
            out / "generalisation.png",
            picks=t.picks,
            nrmse_limit=v.nrmse_limit,
            title=f"{t.title}: train vs test",
        )
    return files, exported


#: the record of which study an output folder belongs to
MARKER = "tune.json"
_OUTPUTS = (
    "trials.csv",
    "pareto.csv",
    "baseline.csv",
    "hypervolume.json",
    "pareto.png",
    "generalisation.csv",
)


def check_output(out: Path, config: StudyConfig) -> bool:
    """Refuse ``out`` if it holds another study's outputs; writes nothing.

    ``out/tune.json`` names the study (and its storage, password masked) the folder's
    files come from; a journal inside ``out`` is named relative to it, so a folder that
    was moved still resumes. A folder whose marker names another study, or which holds
    tune outputs without a marker, is refused. Returns whether the marker is there.
    """
    marker = out / MARKER
    mine = _marker(config, out)
    if marker.exists():
        have = _read_marker(marker, out)
        if have != mine:
            raise InputError(
                f"--out {str(out)!r} holds the outputs of another study "
                f"({(have or {}).get('study_name', 'unreadable ' + MARKER)!r}); give another "
                "--out, or the same --study-name and --storage to continue that study"
            )
        return True
    found = [f for f in _OUTPUTS if (out / f).exists()]
    if found:
        raise InputError(
            f"--out {str(out)!r} already holds {', '.join(found)} from a study this folder "
            f"does not name (no {MARKER}); give an empty or new --out"
        )
    return False


def claim_output(out: Path, config: StudyConfig) -> None:
    """:func:`check_output`, then record this study in ``out/tune.json`` (rewritten if
    it is of an older form: a storage password, an absolute path to a journal in ``out``)."""
    marker = out / MARKER
    mine = _marker(config, out)
    if not check_output(out, config) or _raw_marker(marker) != mine:
        write_text(marker, json.dumps(mine, indent=2) + "\n")


def _marker(config: StudyConfig, out: Path) -> dict[str, str]:
    return {"study_name": config.study_name, "storage": _storage_label(config.storage, out)}


def _raw_marker(marker: Path) -> Any:
    try:
        return json.loads(marker.read_text())
    except (OSError, ValueError):
        return None


def _read_marker(marker: Path, out: Path) -> Any:
    """The marker as :func:`_marker` writes it today: a URL's password masked (markers
    of older versions held it) and the absolute path older versions recorded for the
    default journal (``/somewhere/journal.log``, where the folder was then) as
    ``journal.log``, when the folder holds its journal."""
    have = _raw_marker(marker)
    if not isinstance(have, dict) or not isinstance(have.get("storage"), str):
        return have
    storage = mask_url(have["storage"])
    if os.path.isabs(storage) and Path(storage).name == _JOURNAL and (out / _JOURNAL).is_file():
        storage = _storage_label(storage if Path(storage).exists() else None, out)
    return {**have, "storage": storage}


#: the default journal, inside the output folder
_JOURNAL = "journal.log"


def _storage_label(storage: str | None, out: Path) -> str:
    """The storage as ``tune.json`` records it: a URL with its password masked, a journal
    inside ``out`` relative to it (``journal.log``), any other path absolute."""
    if storage is not None and ("://" in storage or storage in (":memory:", "memory")):
        return mask_url(storage)
    path = (out / _JOURNAL if storage is None else Path(storage)).resolve()
    try:
        return path.relative_to(out.resolve()).as_posix()
    except ValueError:
        return str(path)


def check_storage(
    config: StudyConfig,
    default: Path,
    n_trials: int | None = None,
    replicates: Sequence[StudyConfig] = (),
) -> None:
    """Open ``config.storage`` (default ``default``) and the study in it once, so that a
    storage that cannot be opened, or that holds the study with other settings, is
    refused (:class:`~models.errors.InputError`) before ``out/`` is written.

    Each of the ``replicates`` (the searches with the other seeds) that the storage holds
    already must match its settings too, and hold no more COMPLETE trials than the budget
    every seed gets (``n_trials``, or the study's own count if that is larger): a replicate
    another run extended would compare the seeds on unequal budgets."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # as run_study
    storage, _ = open_storage(config.storage, default=default)
    try:
        study = open_study(config, storage)
        have = {s.study_name for s in storage.get_all_studies()}
        budget = max(int(n_trials or 0), completed_count(study))
        for rep in replicates:
            if rep.study_name not in have:
                continue
            check_budget(rep.study_name, completed_count(open_study(rep, storage)), budget)
    finally:
        if isinstance(storage, optuna.storages.RDBStorage):
            storage.engine.dispose()


def completed_count(study: optuna.Study) -> int:
    """The number of COMPLETE trials of ``study``."""
    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def tune(
    config: StudyConfig,
    n_trials: int,
    out: str | os.PathLike[str],
    *,
    trajectories: Mapping[str, Trajectory] | None = None,
    baseline: bool = True,
    seeds: int = DEFAULT_SEEDS,
    test_suite: Suite | None = None,
    test_trajectories: Mapping[str, Trajectory] | None = None,
    progress: bool = False,
) -> TuneOutputs:
    """Run the study to ``n_trials`` completed trials, then the baselines (unless
    ``baseline=False``), score the front on ``test_suite``, and write ``out/`` (see the
    module docstring).

    Parameters
    ----------
    config : StudyConfig
    n_trials : int -- the study's target of COMPLETE trials (a rerun resumes / extends).
    out : the output folder; the default storage is ``out/journal.log``.
    trajectories : ``{case: Trajectory}``; default
        :func:`tuning.search.study_trajectories` (the suite's, simulated and cached).
    baseline : run the searches and sweeps of :func:`tuning.baselines.run_baselines`.
    seeds : their number of seeds (>= 1; the issue's honest comparison needs >= 3).
    test_suite : score every front point and exported preset there (None: no
        validation, no ``generalisation.*``, presets without ``[validated]``).
    test_trajectories : its ground truth; default ``test_suite.trajectories()``.
    progress : tqdm bars on stderr.
    """
    out = check_folder(out)
    check_count("n_trials", n_trials, MAX_TRIALS)
    assert config.seed is not None  # StudyConfig draws one when none is given
    reps = replicate_configs(config, seeds) if baseline else []
    trajs = trajectories if trajectories is not None else study_trajectories(config, progress)
    mismatches = config.suite.mismatches() if config.suite is not None else None
    check_space(config.space, trajs, config.scheme, mismatches)  # every point can run
    journal = out / _JOURNAL
    # every input is checked before anything is written into out/ (a new default journal
    # has nothing to check)
    check_output(out, config)
    with storage_errors(config.storage or journal):  # a storage that fails mid-run: one line
        if config.storage is not None or journal.exists():
            check_storage(config, journal, n_trials, reps)
        claim_output(out, config)
        res = run_study(
            config, n_trials, trajectories=trajs, progress=progress, default_storage=journal
        )
        base, hv, searches = None, {}, None
        if baseline:
            b = run_baselines(
                config,
                res,
                n_trials,
                trajs,
                seeds=seeds,
                default_storage=journal,
                progress=progress,
            )
            base, hv, searches = b.sweeps[0], b.record, b.searches
        t = tables(res, base, hv, searches)
    if t.presets:  # what the gains must cover on the training cases, for presets show
        mm = config.suite.mismatches() if config.suite is not None else None
        bound = suite_bounds(trajs, form=config.form, init=config.init, mismatches=mm)
        t.presets = {
            k: dataclasses.replace(p, notes={**p.notes, **bound}) for k, p in t.presets.items()
        }
    suite = config.suite  # the torque-only estimate on the same cases: the plot's cross
    t.reference = quasi_static_estimator(
        trajs,
        config.nrmse_limit,
        suite.mismatches() if suite is not None else None,
        suite.torques() if suite is not None else None,
    )
    near = ""
    if not len(t.front):
        near = closest(config, t.trials, trajs)
        log.warning("no feasible trial: no Pareto front, no presets exported; %s", near)
    elif test_suite is not None:
        test_trajs = (
            test_trajectories
            if test_trajectories is not None
            else test_suite.trajectories(progress=progress)
        )
        t.validation = validate_front(
            config, t.front, t.picks, t.presets, trajs, test_suite, test_trajs
        )
    files, exported = write_outputs(t, out)
    return TuneOutputs(
        res, t.trials, t.front, t.baseline, t.hypervolume, exported, files, t.validation, near
    )
