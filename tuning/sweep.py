"""Sweeps without Optuna: a dense grid or a random set of settings, streamed to CSV.

Up to :data:`~tuning.space.MAX_SWEEP` (10^5) settings are evaluated in batches of
``batch`` (one ``smo.observe`` call per scenario and batch, so memory stays bounded by
the batch, not the sweep) and appended to a temporary file beside the target; only a
complete sweep is moved over ``out_csv`` (``models.fileio.atomic_path``), so a crash
never leaves a partial file under the final name. The rows are the
:class:`~tuning.objective.Evaluator` columns plus ``setting`` (row number) and
``feasible``: heatmap data and the baseline a search must beat.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import InputError
from models.fileio import atomic_path
from models.trajectory import Trajectory
from models.validate import check_number

from .aggregate import DEFAULT_AGGREGATE
from .objective import DEFAULT_NRMSE_LIMIT, Evaluator, feasible
from .space import MAX_SWEEP, SearchSpace, parse_grid

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_SWEEP_BATCH = 1024


@dataclasses.dataclass
class SweepResult:
    """A finished sweep: the rows (``frame``), the CSV path (or ``None``), wall time."""

    frame: pd.DataFrame
    path: Path | None
    seconds: float


def random_settings(space: SearchSpace, n: int, seed: int | None = 0) -> pd.DataFrame:
    """``n`` log-uniform random settings of ``space`` (``1 <= n <= MAX_SWEEP``)."""
    check_number("", "--random", n, lo=1, hi=MAX_SWEEP)
    return space.sample_random(int(n), seed)


def grid_settings(space: SearchSpace, spec: str) -> pd.DataFrame:
    """The grid of ``spec`` (see :func:`tuning.space.parse_grid`)."""
    return parse_grid(space, spec)


def run_sweep(
    space: SearchSpace,
    settings: pd.DataFrame,
    trajectories: Mapping[str, Trajectory],
    *,
    out_csv: str | Path | None = None,
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT,
    batch: int = DEFAULT_SWEEP_BATCH,
    progress: bool = False,
    require_convergence: bool = True,
    on_batch: Callable[[int], None] | None = None,
    init: str | None = None,
    scheme: str = "euler",
    encoders: Mapping[str, Any] | None = None,
    mismatches: Mapping[str, Any] | None = None,
    aggregate: str = DEFAULT_AGGREGATE,
) -> SweepResult:
    """Evaluate every row of ``settings`` and stream the results to ``out_csv``.

    Parameters
    ----------
    space : SearchSpace
    settings : DataFrame, shape ``(n, P)`` with the columns ``space.names``
    trajectories : ``{scenario: Trajectory}``
    out_csv : path, optional -- written atomically when the sweep is complete.
    nrmse_limit : float -- ``nrmse_force`` constraint [% of the force scale].
    batch : int -- settings per observer call.
    progress : tqdm bar on stderr.
    require_convergence : bool -- a lane that does not settle makes a row infeasible.
    on_batch : called with the number of rows done after each batch.
    init : str, optional -- observer initial state (a name of ``smo.INITS``); default
        ``smo.DEFAULT_COMPARISON_INIT`` (:func:`tuning.objective.default_init`).
    scheme : str -- discretisation of every setting (``smo.observe(..., scheme=)``).
    encoders, mismatches, aggregate : as :class:`~tuning.objective.Evaluator` (a suite's
        sensors and observer models, and the aggregate).

    Returns
    -------
    SweepResult -- ``frame`` has ``n`` rows: ``setting``, the evaluator columns,
    ``feasible``.
    """
    if len(settings) > MAX_SWEEP:
        raise InputError(f"a sweep holds at most {MAX_SWEEP} settings, got {len(settings)}")
    check_number("run_sweep", "batch", batch, lo=1)
    space.validate_frame(settings)
    evaluator = Evaluator(
        space,
        trajectories,
        nrmse_limit,
        chunk=int(batch),
        require_convergence=require_convergence,
        init=init,
        scheme=scheme,
        encoders=encoders,
        mismatches=mismatches,
        aggregate=aggregate,
    )
    return sweep_settings(
        evaluator, settings, out_csv=out_csv, progress=progress, on_batch=on_batch
    )


def sweep_settings(
    evaluator: Evaluator,
    settings: pd.DataFrame,
    *,
    out_csv: str | Path | None = None,
    progress: bool = False,
    on_batch: Callable[[int], None] | None = None,
) -> SweepResult:
    """:func:`run_sweep` with a ready :class:`~tuning.objective.Evaluator` (e.g. a
    study's, :func:`tuning.search.make_evaluator`): ``evaluator.chunk`` settings per
    observer call, the rest as :func:`run_sweep`."""
    import pandas as pd

    settings = settings.reset_index(drop=True)
    batch = int(evaluator.chunk)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(settings), unit="setting", desc="sweep", dynamic_ncols=True)
    parts = []
    t0 = time.perf_counter()
    try:
        with _maybe_atomic(out_csv) as tmp:
            for start in range(0, len(settings), batch):
                chunk = settings.iloc[start : start + batch]
                res = evaluator(chunk)
                res.insert(0, "setting", np.arange(start, start + len(chunk)))
                res["feasible"] = feasible(res)
                if tmp is not None:
                    res.to_csv(tmp, mode="a", header=(start == 0), index=False)
                parts.append(res)
                if bar is not None:
                    bar.update(len(chunk))
                if on_batch is not None:
                    on_batch(start + len(chunk))
            if tmp is not None and not parts:
                pd.DataFrame(columns=["setting", *evaluator.columns, "feasible"]).to_csv(
                    tmp, index=False
                )
    finally:
        if bar is not None:
            bar.close()
    frame = (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=["setting", *evaluator.columns, "feasible"])
    )
    return SweepResult(
        frame, Path(out_csv) if out_csv is not None else None, time.perf_counter() - t0
    )


class _maybe_atomic:
    def __init__(self, path: str | Path | None) -> None:
        self._cm = atomic_path(path) if path is not None else None

    def __enter__(self) -> Path | None:
        if self._cm is None:
            return None
        tmp = self._cm.__enter__()
        tmp.unlink(missing_ok=True)  # appended batch by batch from empty
        return tmp

    def __exit__(self, *exc: Any) -> bool:
        if self._cm is None:
            return False
        return bool(self._cm.__exit__(*exc))
