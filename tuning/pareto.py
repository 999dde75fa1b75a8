r"""Pareto fronts, hypervolume and the presets exported from a front.

All objectives are minimised. A point ``p`` dominates ``q`` when ``p <= q`` in every
objective and ``p < q`` in at least one; the front is the set of non-dominated feasible
points (identical points do not dominate each other, so duplicates both stay).

Hypervolume comparison (:func:`compare_hypervolume`)
----------------------------------------------------
Two point sets (the search's trials and the random sweep's settings) are compared in one
normalised objective space:

.. math:: \tilde f_j = (f_j - f_j^{\mathrm{ideal}}) / (f_j^{\mathrm{nadir}} - f_j^{\mathrm{ideal}})

with the ideal point the per-objective minimum and the nadir the per-objective maximum
over the union of the two fronts (feasible points only). The reference point is
``(1.1, 1.1)`` in those coordinates (10 % beyond the worst front point, the usual
convention), so every front point of either set contributes. The hypervolume is the
area dominated by the front inside the box ``[ideal, ref]``; the largest possible value
is ``1.1^2 = 1.21``.

Exported presets (:func:`pick_presets`)
---------------------------------------
``fastest``: least ``t_settle`` (ties: least chattering); ``smoothest``: least
``chattering`` (ties: least ``t_settle``); ``knee``: the point closest (Euclidean) to the
utopia point ``(0, 0)`` after min-max normalising the candidates to ``[0, 1]^2``.
The candidates are the front points on which every lane settled (``n_unsettled == 0``)
when there are any (a study run with ``--allow-unconverged`` can have feasible points
that never hold the band, and such an observer is no preset); without such points, the
whole front is used.

Fronts compared (:func:`attained`)
----------------------------------
What a front offers at a convergence time ``t`` is the least chattering of its points
with ``t_settle <= t``: a step function (the front's attainment curve), since a setting
between two trials was never evaluated and a straight line between them is not a
promise. Two fronts are compared at matched convergence time by evaluating both
curves at the same ``t``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import InputError
from models.fileio import safe_file_stem
from smo import presets
from smo.ceilings import CEILING_FIELDS, MARGIN
from smo.presets import Preset

from .objective import OBJECTIVES, feasible
from .regime import DEFAULT_REGIME, NOTE_KEYS, REGIMES, Regime
from .space import SearchSpace

if TYPE_CHECKING:
    import pandas as pd

#: Reference point of the normalised hypervolume (see the module docstring).
HV_REFERENCE = 1.1


def pareto_mask(F: np.ndarray) -> np.ndarray:
    """Non-dominated rows of ``F`` (minimisation).

    Parameters
    ----------
    F : ndarray, shape ``(n, m)``

    Returns
    -------
    ndarray of bool, shape ``(n,)`` -- True for rows no other row dominates.
    O(n log n) for ``m == 2``, O(n^2 m) otherwise.
    """
    F = np.asarray(F, dtype=float)
    if F.ndim != 2:
        raise InputError(f"objectives must have shape (n, m), got {F.shape}")
    n, m = F.shape
    if n == 0:
        return np.zeros(0, dtype=bool)
    if m != 2:
        mask = np.ones(n, dtype=bool)
        for i in range(n):
            le = np.all(F <= F[i], axis=1)
            lt = np.any(F < F[i], axis=1)
            mask[i] = not np.any(le & lt)
        return mask
    f1, f2 = F[:, 0], F[:, 1]
    order = np.lexsort((f2, f1))  # by f1, then f2
    a, b = f1[order], f2[order]
    # groups of equal f1; min f2 within each group, and over all groups strictly before
    starts = np.r_[0, np.flatnonzero(np.diff(a) != 0) + 1]
    group = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, n]))
    gmin = b[starts]  # sorted by f2 inside a group: first is the group minimum
    before = np.r_[np.inf, np.minimum.accumulate(gmin)[:-1]]
    dominated = (before[group] <= b) | (gmin[group] < b)
    mask = np.empty(n, dtype=bool)
    mask[order] = ~dominated
    return mask


def dominates(p: Sequence[float], q: Sequence[float]) -> bool:
    """True if ``p`` dominates ``q`` (minimisation)."""
    a, b = np.asarray(p, float), np.asarray(q, float)
    return bool(np.all(a <= b) and np.any(a < b))


def hypervolume_2d(F: np.ndarray, ref: Sequence[float]) -> float:
    r"""Area dominated by the points ``F`` (minimisation) inside the box up to ``ref``.

    .. math:: HV = \lambda\big(\bigcup_i [f_{i1}, r_1] \times [f_{i2}, r_2]\big)

    Parameters
    ----------
    F : ndarray, shape ``(n, 2)``
    ref : sequence of 2 floats -- the reference point; points not below it in both
        objectives contribute nothing.
    """
    F = np.asarray(F, dtype=float).reshape(-1, 2)
    r1, r2 = float(ref[0]), float(ref[1])
    F = F[(F[:, 0] < r1) & (F[:, 1] < r2)]
    if F.size == 0:
        return 0.0
    F = F[pareto_mask(F)]
    F = F[np.lexsort((F[:, 1], F[:, 0]))]
    # sweep in f1: each front point adds the strip between its f2 and the previous f2
    prev = np.r_[r2, F[:-1, 1]]
    return float(np.sum((r1 - F[:, 0]) * np.clip(prev - F[:, 1], 0.0, None)))


def front(frame: pd.DataFrame, objectives: Sequence[str] = OBJECTIVES) -> pd.DataFrame:
    """Feasible, non-dominated rows of ``frame`` sorted by the first objective.

    ``frame`` needs the objective columns and either ``feasible`` or the constraint
    columns ``c_*``.
    """
    feas = _feasible(frame)
    sub = frame[feas]
    mask = pareto_mask(sub[list(objectives)].to_numpy(float))
    return sub[mask].sort_values(list(objectives), kind="stable").reset_index(drop=True)


def _feasible(frame: pd.DataFrame) -> np.ndarray:
    if "feasible" in frame:
        return frame["feasible"].to_numpy(bool)
    return feasible(frame)


def compare_hypervolume(
    search: pd.DataFrame, baseline: pd.DataFrame, objectives: Sequence[str] = OBJECTIVES
) -> dict[str, Any]:
    """Hypervolumes of two point sets in one normalised objective space.

    Parameters
    ----------
    search, baseline : DataFrame -- trials / sweep rows (objectives + feasibility).

    Returns
    -------
    dict with ``hv_search``, ``hv_baseline``, ``ideal`` and ``nadir`` (raw objective
    units, lists), ``reference`` (normalised, ``[1.1, 1.1]``), ``n_front_search``,
    ``n_front_baseline``. Both hypervolumes are 0 when neither set has a feasible point.
    """
    fa = front(search, objectives)[list(objectives)].to_numpy(float)
    fb = front(baseline, objectives)[list(objectives)].to_numpy(float)
    both = np.vstack([fa, fb]) if (fa.size or fb.size) else np.zeros((0, len(objectives)))
    out: dict[str, Any] = {
        "reference": [HV_REFERENCE] * len(objectives),
        "n_front_search": int(len(fa)),
        "n_front_baseline": int(len(fb)),
        "objectives": list(objectives),
    }
    if both.shape[0] == 0:
        out.update(hv_search=0.0, hv_baseline=0.0, ideal=None, nadir=None)
        return out
    ideal, nadir = both.min(axis=0), both.max(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, 1.0)

    def hv(F: np.ndarray) -> float:
        if F.size == 0:
            return 0.0
        return hypervolume_2d((F - ideal) / span, out["reference"])

    out.update(hv_search=hv(fa), hv_baseline=hv(fb), ideal=ideal.tolist(), nadir=nadir.tolist())
    return out


def knee_index(F: np.ndarray) -> int:
    """Index of the knee of a front ``F`` (n, 2): the point closest to the utopia point
    after min-max normalising each objective over the front."""
    F = np.asarray(F, dtype=float)
    if F.shape[0] == 0:
        raise InputError("the Pareto front is empty: no feasible trial")
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    d = np.linalg.norm((F - lo) / span, axis=1)
    return int(np.argmin(d))


def attained(
    front_frame: pd.DataFrame,
    t: np.ndarray | Sequence[float],
    objectives: Sequence[str] = OBJECTIVES,
) -> np.ndarray:
    r"""The front's attainment curve at convergence times ``t`` (module docstring).

    .. math:: c_F(t) = \min\{c_i : (t_i, c_i) \in F,\ t_i \le t\}

    Parameters
    ----------
    front_frame : DataFrame -- front points with the two ``objectives`` columns.
    t : array_like, shape ``(n,)`` -- first-objective values [s].

    Returns
    -------
    ndarray, shape ``(n,)`` -- the least second objective reached by time ``t``; NaN
    before the front's first point (or for an empty front).
    """
    t = np.asarray(t, dtype=float)
    if len(front_frame) == 0:
        return np.full(t.shape, np.nan)
    ti = front_frame[objectives[0]].to_numpy(float)
    ci = front_frame[objectives[1]].to_numpy(float)
    order = np.argsort(ti, kind="stable")
    ti, best = ti[order], np.minimum.accumulate(ci[order])
    k = np.searchsorted(ti, t, side="right") - 1
    return np.where(k >= 0, best[np.clip(k, 0, None)], np.nan)


def pick_presets(
    front_frame: pd.DataFrame,
    objectives: Sequence[str] = OBJECTIVES,
    names: tuple[str, str] = REGIMES[DEFAULT_REGIME].picks,
) -> dict[str, int]:
    """Row positions in ``front_frame`` of the ``fastest``, ``smoothest`` and ``knee``
    settings (see the module docstring); ``names`` name the first two (the slip
    regime's least ``nrmse_force`` is ``accurate``, :mod:`tuning.regime`)."""
    if len(front_frame) == 0:
        raise InputError("the Pareto front is empty: no feasible trial to export")
    cand = np.arange(len(front_frame))
    if "n_unsettled" in front_frame:
        ok = front_frame["n_unsettled"].to_numpy() == 0
        if ok.any():
            cand = cand[ok]
    t, c = (front_frame[o].to_numpy(float)[cand] for o in objectives[:2])
    return {
        names[0]: int(cand[np.lexsort((c, t))[0]]),
        names[1]: int(cand[np.lexsort((t, c))[0]]),
        "knee": int(cand[knee_index(np.c_[t, c])]),
    }


def preset_from_row(
    space: SearchSpace,
    row: Mapping[str, Any],
    name: str,
    *,
    description: str = "",
    notes: Mapping[str, Any] | None = None,
    init: str = "paper",
    scheme: str = "euler",
    sensor: str | None = None,
    torque: str | None = None,
    regime: str = DEFAULT_REGIME,
    form: str = "plain",
) -> Preset:
    """An ``smo.presets.Preset`` holding the setting of one trial/sweep row (tuned for
    ``regime``, :attr:`Preset.regime`), meant to
    start from ``init`` (a name of ``smo.INITS``), run under ``scheme``
    (:attr:`Preset.scheme`, written to the TOML), read ``sensor`` (a class) and be given
    the torques of class ``torque`` (None: exact), in the observer's ``form``.

    FOSMO presets store ``zeta`` (not ``lambda3``), like the paper presets: ``lambda3``
    follows from the car's ``U`` when the preset is used. Kalman presets store ``q``,
    ``r`` and ``q_omega`` only when the space searches it (else the preset's default, 0).
    """
    params: dict[str, Any] = {}
    for p in space.params:
        if space.split == "shared":
            params[p.name] = float(row[p.name])
        else:
            f, r = float(row[f"{p.name}_front"]), float(row[f"{p.name}_rear"])
            params[p.name] = (f, f, r, r)
    notes = dict(notes or {})
    top = CEILING_FIELDS.get(space.observer)
    if top is not None and top not in params:  # the adaptive ceiling: not tuned
        notes.setdefault(
            top,
            f"from physics for the car it runs on (smo.ceilings, margin {MARGIN:g} on "
            "mu_max Fz_max r/J); `smo-tune presets show` prints it",
        )
    return Preset(
        name=name,
        observer=space.observer,
        params=params,
        description=description,
        source="smo-tune tune",
        init=init,
        scheme=scheme,
        notes=notes,
        sensor=sensor,
        torque=torque,
        regime=regime,
        form=form,
    )


def front_presets(
    front_frame: pd.DataFrame,
    space: SearchSpace,
    study_name: str,
    *,
    scenarios: Sequence[str] = (),
    nrmse_limit: float | None = None,
    init: str = "paper",
    scheme: str = "euler",
    sensor: str | None = None,
    regime: Regime = REGIMES[DEFAULT_REGIME],
    torque: str | None = None,
    form: str = "plain",
) -> dict[str, Preset]:
    """The ``fastest``, ``smoothest`` and ``knee`` presets of a front (:func:`pick_presets`;
    under ``regime`` its objectives and pick names),
    named ``<study>-<kind>``: ``{kind: Preset}``. Each preset records the observer initial
    state ``init`` and the ``scheme`` the study ran with, so ``smo.observe(traj,
    preset.gains_for(traj), init=preset.init, scheme=preset.scheme)`` (and
    ``smo.run_presets``) reproduces the trial, and in ``notes`` the study, the pick, the
    scenarios, the trial number, its objectives (``t_settle_max_s``,
    ``chattering_max_N``: max over wheels and scenarios) and ``nrmse_force_max_pct``."""
    stem = safe_file_stem(study_name)
    out: dict[str, Preset] = {}
    for kind, i in pick_presets(front_frame, regime.objectives, regime.picks).items():
        row = front_frame.iloc[i]
        name = f"{stem}-{kind}"
        own = row["study"] if "study" in row and isinstance(row["study"], str) else ""
        notes = {
            "study": own or study_name,
            "pick": kind,
            "scenarios": ", ".join(scenarios),
            "metrics": "v3 (smo.metrics), init " + init,
            **{NOTE_KEYS[o]: float(row[o]) for o in regime.objectives},
        }
        if "number" in row and not _isnan(row["number"]):
            notes["trial"] = int(row["number"])
        if "nrmse_force" in row and not _isnan(row["nrmse_force"]):
            notes["nrmse_force_max_pct"] = float(row["nrmse_force"])
        if nrmse_limit is not None:
            notes["nrmse_limit_pct"] = float(nrmse_limit)
        under = "" if scheme == "euler" else f", {scheme} scheme"
        under += "" if form == "plain" else f", {form} form"
        desc = (
            f"{space.observer.upper()} gains tuned by smo-tune ({kind} point of the "
            f"Pareto front of study {study_name}{under})"
        )
        out[kind] = preset_from_row(
            space,
            row,
            name,
            description=desc,
            notes=notes,
            init=init,
            scheme=scheme,
            sensor=sensor,
            torque=torque,
            regime=regime.name,
            form=form,
        )
    return out


def save_presets(found: Mapping[str, Preset], out_dir: str | Path) -> dict[str, Path]:
    """Write each preset to ``out_dir/<name>.toml`` (``smo.presets.save``); ``{kind: path}``."""
    return {kind: presets.save(p, Path(out_dir) / f"{p.name}.toml") for kind, p in found.items()}


def export_presets(
    front_frame: pd.DataFrame,
    space: SearchSpace,
    study_name: str,
    out_dir: Path,
    *,
    scenarios: Sequence[str] = (),
    nrmse_limit: float | None = None,
    init: str = "paper",
    scheme: str = "euler",
) -> dict[str, Path]:
    """Write ``out_dir/<study>-fastest.toml``, ``-smoothest.toml``, ``-knee.toml``
    (:func:`front_presets`, :func:`save_presets`); returns ``{kind: path}``."""
    found = front_presets(
        front_frame,
        space,
        study_name,
        scenarios=scenarios,
        nrmse_limit=nrmse_limit,
        init=init,
        scheme=scheme,
    )
    return save_presets(found, out_dir)


def _isnan(v: Any) -> bool:
    try:
        return math.isnan(float(v))
    except (TypeError, ValueError):
        return False
