"""Sweeps without Optuna: a dense grid or a random set of settings, streamed to CSV.

Up to :data:`~tuning.space_spec.MAX_SWEEP` (10^5) settings are evaluated in batches of
``batch`` (one ``smo.observe`` call per scenario and batch, so memory stays bounded by
the batch, not the sweep) and appended to a staging file beside the target
(``.sweep.csv.<pid>-<hex>.staging``, held with an ``flock`` while the sweep runs); only
a complete sweep is moved over ``out_csv``, so a crash never leaves a partial file under
the final name, and a later sweep into the same file removes the staging files that no
live sweep holds (:func:`remove_stale_staging`). The rows are the
:class:`~tuning.objective.Evaluator` columns plus ``setting`` (row number) and
``feasible``: heatmap data and the baseline a search must beat.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import logging
import os
import re
import secrets
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from models.errors import InputError
from models.fileio import remove_unlocked
from models.trajectory import Trajectory
from models.validate import check_number

from .aggregate import DEFAULT_AGGREGATE
from .objective import DEFAULT_NRMSE_LIMIT, Evaluator, feasible
from .space import SearchSpace
from .space_spec import MAX_SWEEP, parse_grid

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

DEFAULT_SWEEP_BATCH = 1024
#: Suffix of a sweep's staging file, ``.sweep.csv.<pid>-<8 hex>.staging``.
STAGING_SUFFIX = ".staging"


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
    """The grid of ``spec`` (see :func:`tuning.space_spec.parse_grid`)."""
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
    torques: Mapping[str, Any] | None = None,
    form: str = "plain",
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
    form : str -- the observer's form in every setting (``smo.observe(..., form=)``).
    encoders, mismatches, aggregate, torques : as :class:`~tuning.objective.Evaluator` (a
        suite's sensors and observer models, the aggregate, its torque classes).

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
        torques=torques,
        form=form,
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
    import pandas as pd  # lazy: startup

    settings = settings.reset_index(drop=True)
    batch = int(evaluator.chunk)
    bar = None
    if progress:
        from tqdm import tqdm  # lazy: startup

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


def staging_files(out_csv: str | Path) -> list[Path]:
    """The staging files of sweeps into ``out_csv`` (``.sweep.csv.<pid>-<hex>.staging``
    beside it), live or left by a killed run."""
    out = Path(out_csv)
    pattern = re.compile(rf"\.{re.escape(out.name)}\.\d+-[0-9a-f]{{8}}{STAGING_SUFFIX}")
    if not out.parent.is_dir():
        return []
    return sorted(p for p in out.parent.iterdir() if pattern.fullmatch(p.name))


def remove_stale_staging(out_csv: str | Path) -> list[Path]:
    """Remove the staging files of ``out_csv`` that no live sweep holds; returns them.

    A running sweep holds an exclusive ``flock`` on its staging file from before the file
    has its staging name until it is moved over ``out_csv``, so a file of that name whose
    lock can be taken belongs to a run that died (SIGKILL, power loss). Only names of that
    pattern are looked at: no file of the user's is touched.
    """
    removed = remove_unlocked(staging_files(out_csv))
    for p in removed:
        log.warning("sweep: removed %s, the staging file of a sweep that died", p)
    return removed


class _maybe_atomic:
    """The staging file of a sweep (``None`` without ``out_csv``): created locked under
    a staging name, moved over ``out_csv`` when the sweep is complete, removed if it is
    not; stale ones of dead runs are removed first (:func:`remove_stale_staging`)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path is not None else None
        self.fd = -1
        self.tmp: Path | None = None
        self.made: Path | None = None  # the first folder this sweep created

    def __enter__(self) -> Path | None:
        if self.path is None:
            return None
        parent = self.path.parent
        missing = [d for d in (parent, *parent.parents) if not d.exists()]
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.made = missing[-1] if missing else None
            remove_stale_staging(self.path)
            stem = parent / f".{self.path.name}.{os.getpid()}-{secrets.token_hex(4)}"
            new = stem.with_name(stem.name + ".new")
            self.fd = os.open(new, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
            self.tmp = new
            fcntl.flock(self.fd, fcntl.LOCK_EX)  # held until the file is moved or removed
            staging = stem.with_name(stem.name + STAGING_SUFFIX)
            os.rename(new, staging)  # under its staging name only once locked
            self.tmp = staging
        except OSError as exc:  # name the file the user asked for
            self._close(failed=True)
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        return self.tmp

    def __exit__(self, exc_type: Any, *exc: Any) -> Literal[False]:
        if self.path is None:
            return False
        ok = exc_type is None and self.tmp is not None
        try:
            if ok:
                os.fsync(self.fd)
                os.replace(self.tmp, self.path)  # type: ignore[arg-type]
        except BaseException:
            self._close(failed=True)
            raise
        self._close(failed=not ok)
        return False

    def _close(self, failed: bool) -> None:
        if failed:
            if self.tmp is not None:
                with contextlib.suppress(FileNotFoundError):
                    self.tmp.unlink()
            if self.made is not None:  # a failed sweep leaves no folder it made
                for d in (self.path.parent, *self.path.parent.parents):  # type: ignore[union-attr]
                    with contextlib.suppress(OSError):
                        d.rmdir()  # only when empty
                    if d == self.made:
                        break
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
