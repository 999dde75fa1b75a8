"""``smo-tune tune`` as a function: run the study, then write its report folder.

:func:`tune` runs the study (:func:`tuning.search.run_study`) and, when asked, the
same-budget random sweep; :func:`tables` turns both into frames, a hypervolume record
and presets (pure: no files); :func:`write_outputs` writes them into ``out/``:

==================================  ====================================================
``trials.csv``                      ``study.trials_dataframe()`` (Optuna's columns)
``pareto.csv``                      the feasible Pareto front (:func:`tuning.pareto.front`)
``baseline.csv``                    the same-budget random sweep, seeded with
                                    ``config.seed`` (:func:`baseline_sweep`)
``hypervolume.json``                search vs sweep (:func:`hypervolume_record`)
``pareto.png``                      :func:`tuning.plots.pareto_figure`
``presets/<study>-<pick>.toml``     ``<pick>`` in fastest, smoothest, knee
                                    (:func:`tuning.pareto.front_presets`)
==================================  ====================================================

The default storage is the journal file ``out/journal.log``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from models.errors import InputError
from models.fileio import atomic_path, write_text
from models.trajectory import Trajectory
from smo.presets import Preset

from .objective import load_scenarios
from .pareto import compare_hypervolume, front, front_presets, pick_presets, save_presets
from .plots import plot_pareto
from .search import StudyResult, run_study
from .study import StudyConfig
from .sweep import random_settings, run_sweep

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

HV_NOTE = (
    "objectives min-max normalised over the union of both fronts; "
    "reference point (1.1, 1.1); see tuning.pareto"
)


@dataclasses.dataclass
class TuneOutputs:
    """Files written by :func:`tune` and the numbers behind them.

    Attributes
    ----------
    result : StudyResult -- the study and this run's bookkeeping.
    trials : DataFrame -- completed trials (:meth:`StudyResult.trials`).
    front : DataFrame -- the feasible Pareto front of ``trials``.
    baseline : DataFrame or None -- the same-budget random sweep.
    hypervolume : dict -- :func:`hypervolume_record` (empty without a baseline).
    presets : ``{kind: path}`` of the exported presets.
    files : ``{"trials"|"pareto"|"baseline"|"hypervolume"|"plot": path}``.
    """

    result: StudyResult
    trials: pd.DataFrame
    front: pd.DataFrame
    baseline: pd.DataFrame | None
    hypervolume: dict[str, Any]
    presets: dict[str, Path]
    files: dict[str, Path]


@dataclasses.dataclass
class TuneTables:
    """Everything the files of a tune run are made of (:func:`tables`)."""

    study_trials: pd.DataFrame  #: ``study.trials_dataframe()`` -> trials.csv
    trials: pd.DataFrame  #: completed trials (objectives, constraints, presets)
    front: pd.DataFrame  #: feasible Pareto front -> pareto.csv
    baseline: pd.DataFrame | None  #: random sweep -> baseline.csv
    hypervolume: dict[str, Any]  #: -> hypervolume.json (empty without a baseline)
    picks: dict[str, int]  #: rows of ``front`` marked on the plot
    presets: dict[str, Preset]  #: -> presets/<name>.toml
    title: str  #: the plot's title


def baseline_sweep(
    config: StudyConfig,
    budget: int,
    trajectories: Mapping[str, Trajectory],
    *,
    progress: bool = False,
) -> pd.DataFrame:
    """The random sweep a search must beat: ``max(1, budget)`` log-uniform settings of
    ``config.space`` drawn with ``config.seed``, evaluated like the trials (same
    objectives, limit, settling rule, init and scheme; by default the init is
    ``smo.DEFAULT_COMPARISON_INIT`` for every observer). Returns the sweep frame
    (:func:`tuning.sweep.run_sweep`)."""
    settings = random_settings(config.space, max(1, int(budget)), config.seed)
    return run_sweep(
        config.space,
        settings,
        trajectories,
        nrmse_limit=config.nrmse_limit,
        progress=progress,
        require_convergence=config.require_convergence,
        init=config.init,
        scheme=config.scheme,
    ).frame


def hypervolume_record(trials: pd.DataFrame, baseline: pd.DataFrame) -> dict[str, Any]:
    """:func:`tuning.pareto.compare_hypervolume` of the trials against the sweep, plus the
    ``budget`` (number of completed trials) and a ``note`` on the normalisation."""
    hv = compare_hypervolume(trials, baseline)
    hv["budget"] = int(len(trials))
    hv["note"] = HV_NOTE
    return hv


def tables(result: StudyResult, baseline: pd.DataFrame | None = None) -> TuneTables:
    """The frames, hypervolume record, picks and presets of a finished study (no files)."""
    config = result.config
    trials = result.trials()
    fr = front(trials)
    hv = hypervolume_record(trials, baseline) if baseline is not None else {}
    picks: dict[str, int] = {}
    found: dict[str, Preset] = {}
    if len(fr):
        picks = pick_presets(fr)
        found = front_presets(
            fr,
            config.space,
            config.study_name,
            scenarios=config.scenarios,
            nrmse_limit=config.nrmse_limit,
            init=config.init,
            scheme=config.scheme,
        )
    title = (
        f"{config.study_name}: {len(trials)} trials, {config.sampler}, "
        f"NRMSE <= {config.nrmse_limit:g} %, init {config.init}, scheme {config.scheme}"
    )
    return TuneTables(
        result.study.trials_dataframe(), trials, fr, baseline, hv, picks, found, title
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
    exported = save_presets(t.presets, out / "presets")
    files["plot"] = plot_pareto(
        t.trials,
        out / "pareto.png",
        baseline=t.baseline,
        picks=t.picks,
        title=t.title,
        hv=t.hypervolume,
    )
    return files, exported


#: the record of which study an output folder belongs to
MARKER = "tune.json"
_OUTPUTS = ("trials.csv", "pareto.csv", "baseline.csv", "hypervolume.json", "pareto.png")


def claim_output(out: Path, config: StudyConfig) -> None:
    """Refuse ``out`` if it holds another study's outputs, else record this study there.

    ``out/tune.json`` names the study (and its storage) the folder's files come from. A
    folder whose marker names another study, or which holds tune outputs without a
    marker, is refused before anything runs; nothing in it is touched.
    """
    marker = out / MARKER
    mine = {"study_name": config.study_name, "storage": _storage_label(config.storage, out)}
    if marker.exists():
        try:
            have = json.loads(marker.read_text())
        except (OSError, ValueError):
            have = None
        if have != mine:
            raise InputError(
                f"--out {str(out)!r} holds the outputs of another study "
                f"({(have or {}).get('study_name', 'unreadable ' + MARKER)!r}); give another "
                "--out, or the same --study-name and --storage to continue that study"
            )
        return
    found = [f for f in _OUTPUTS if (out / f).exists()]
    if found:
        raise InputError(
            f"--out {str(out)!r} already holds {', '.join(found)} from a study this folder "
            f"does not name (no {MARKER}); give an empty or new --out"
        )
    write_text(marker, json.dumps(mine, indent=2) + "\n")


def _storage_label(storage: str | None, out: Path) -> str:
    if storage is None:
        return str((out / "journal.log").resolve())
    if "://" in storage or storage in (":memory:", "memory"):
        return storage
    return str(Path(storage).resolve())


def tune(
    config: StudyConfig,
    n_trials: int,
    out: str | os.PathLike[str],
    *,
    trajectories: Mapping[str, Trajectory] | None = None,
    baseline: bool = True,
    progress: bool = False,
) -> TuneOutputs:
    """Run the study to ``n_trials`` completed trials, then the same-budget random sweep
    (unless ``baseline=False``), and write ``out/`` (see the module docstring).

    Parameters
    ----------
    config : StudyConfig
    n_trials : int -- the study's target of COMPLETE trials (a rerun resumes / extends).
    out : the output folder; the default storage is ``out/journal.log``.
    trajectories : ``{scenario: Trajectory}``; default ``load_scenarios(config.scenarios)``.
    baseline : run the random sweep and the hypervolume comparison.
    progress : tqdm bars on stderr.
    """
    out = Path(out)
    trajs = trajectories if trajectories is not None else load_scenarios(config.scenarios)
    claim_output(out, config)
    res = run_study(
        config, n_trials, trajectories=trajs, progress=progress, default_storage=out / "journal.log"
    )
    base = None
    if baseline:
        budget = len(res.trials())
        base = baseline_sweep(config, budget, trajs, progress=progress)
    t = tables(res, base)
    if not len(t.front):
        log.warning("no feasible trial: no Pareto front, no presets exported")
    files, exported = write_outputs(t, out)
    return TuneOutputs(res, t.trials, t.front, t.baseline, t.hypervolume, exported, files)
