"""A search space checked before any work: every setting it can ask for must run.

A range can parse (positive numbers) and still give settings that cannot run: an extreme
Kalman range gives a ``q/r`` the gain cannot be solved for; a FOSMO range gives a
``lambda3`` (damping rule) that overflows. Found at the first batch, such a space left
failed trials in ``--out``, and the corrected command was then refused as another study.
:func:`check_space` builds the gains of the space's **corners** (every gain at its low
or its high end; each derived gain -- ``lambda3``, ``beta``, the Kalman ``q/r``, the
adaptive ceiling from physics (:mod:`smo.ceilings`) -- is monotone in each searched one,
so its extremes lie at corners) on every trajectory, with its sample step and observer
model, and checks them as :func:`smo.observe` would
(:func:`smo.gain_check.check_gains`), before an output folder or a storage is created.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping

import numpy as np

from models.errors import InputError
from models.trajectory import Trajectory
from smo.ceilings import with_ceiling
from smo.gain_check import check_gains
from smo.metric_options import MetricOptions, check_run

from .space import SearchSpace


def corners(space: SearchSpace) -> dict[str, np.ndarray]:
    """The ``2^P`` corner settings of ``space`` (``P`` gains; both axles of a split space
    alike, each axle's lanes being independent), as ``{name: (2^P,) array}``."""
    ends = [(p.low, p.high) for p in space.params]
    rows = np.array(list(itertools.product(*ends)), dtype=float).reshape(-1, len(ends))
    by_gain = {p.name: rows[:, i] for i, p in enumerate(space.params)}
    return {name: by_gain[space.param(name).name] for name in space.names}


def check_space(
    space: SearchSpace,
    trajectories: Mapping[str, Trajectory],
    scheme: str = "euler",
    mismatches: Mapping[str, Mapping[str, float]] | None = None,
    *,
    settings: Mapping[str, np.ndarray] | None = None,
    metrics: MetricOptions | None = None,
) -> None:
    """Refuse ``space`` (one :class:`~models.errors.InputError` line naming the setting
    and the case) if one of its corner settings (or of ``settings``, a sweep's) cannot
    run on one of ``trajectories`` under ``scheme`` with the case's observer model
    (``mismatches``: ``{case: {"radius": k_r, "inertia": k_J}}``, default exact), or a
    case's time base cannot be scored with the ``metrics`` options (default ones)."""
    what = "the search space (default ranges or --ranges) at its corner"
    if settings is None:
        settings = corners(space)
    else:
        what = "the setting"
    opts = MetricOptions.coerce(metrics)
    seen: set[tuple[float, bytes, bytes]] = set()
    for case, traj in trajectories.items():
        try:
            dt = check_run(traj.t, opts)
        except InputError as exc:
            raise InputError(f"case {case!r} cannot be scored: {exc}") from None
        mm = (mismatches or {}).get(case, {})
        r = np.asarray(traj.radius, dtype=float) * float(mm.get("radius", 1.0))
        J = np.asarray(traj.inertia, dtype=float) * float(mm.get("inertia", 1.0))
        U = -r / J
        plant = np.concatenate([np.ravel(traj.radius), np.ravel(traj.inertia)])
        key = (dt, U.tobytes(), plant.tobytes())
        if key in seen:  # the cases of one car, step and model share the check
            continue
        seen.add(key)
        columns = {name: np.asarray(v, dtype=float) for name, v in settings.items()}
        n = len(next(iter(columns.values())))
        if _why(space, columns, n, traj, scheme, dt, U) is None:
            continue
        lo, hi = 0, n  # bisect for the first setting that fails, log2(n) checks
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (lo, mid) if _why(space, columns, mid, traj, scheme, dt, U) else (mid, hi)
        one = {name: v[lo:hi] for name, v in columns.items()}
        point = ", ".join(f"{name}={columns[name][lo]:g}" for name in space.names)
        raise InputError(
            f"{what} {point} cannot run on case {case!r} (dt {dt:g} s): "
            f"{_why(space, one, 1, traj, scheme, dt, U)}"
        )


def _why(
    space: SearchSpace,
    columns: Mapping[str, np.ndarray],
    m: int,
    traj: Trajectory,
    scheme: str,
    dt: float,
    U: np.ndarray,
) -> str | None:
    """Why the first ``m`` settings of ``columns`` cannot run (None: they can)."""
    part = {name: v[:m] for name, v in columns.items()}
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            # the ceiling's bound needs only r/J = -U (smo.ceilings.perturbation_bound)
            gains = with_ceiling(space.to_gains(part, traj), traj, radius=-U, inertia=1.0)
            check_gains(gains, scheme, dt, U)
    except InputError as exc:
        return str(exc)
    return None
