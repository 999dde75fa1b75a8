r"""Where a tuned preset was validated: its figures on the training and the test suite.

Every preset ``smo-tune tune`` exports is scored on the test suite the search never saw
(docs/sensors.md, "Suites"). This module turns the frames of an
:class:`~tuning.objective.Evaluator` run (per-case columns ``{metric}@{case}``, the
aggregates and the constraint columns ``c_*``) into:

- :func:`summarise`: per setting, the worst-case and median ``t_settle``,
  ``chattering`` and ``nrmse_force`` over the cases (worst wheel of each case), the
  counts of diverged lanes and unsettled cases, and whether the constraints hold under
  the study's aggregate;
- :func:`verdict`: ``"generalises"`` or ``"does not generalise: ..."`` naming the broken
  constraint and the case where it breaks;
- :func:`condition_24`: the margin of SOSMO's condition (24), :math:`\beta > \max|\Phi|`
  (:func:`smo.conditions.bounds`), over the cases of a suite with each case's observer
  model:

  .. math:: m = \min_{c,w} \beta_w / \max_t |\Phi_{cw}(t)|

  (> 1: the condition holds on every wheel of every case);
- :func:`validated_table`: the ``[validated]`` table of the preset's TOML
  (``smo.presets.Preset.validated``);
- :func:`validate_front`: all of it for every point of a Pareto front (the
  generalisation gap, ``generalisation.csv``) and the exported presets.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from models.trajectory import Trajectory
from smo import SOSMOGains, registry
from smo.conditions import bounds
from smo.presets import Preset

from .aggregate import BIG, allowed_unsettled
from .objective import feasible
from .search import make_evaluator
from .study import StudyConfig
from .suite import Suite

if TYPE_CHECKING:
    import pandas as pd

#: figures reported per suite: (metric column, unit suffix of the table keys)
FIGURES: tuple[tuple[str, str], ...] = (
    ("t_settle", "s"),
    ("chattering", "N"),
    ("nrmse_force", "pct"),
    ("fast_rms", "N"),
)
GENERALISES = "generalises"
NOT_GENERALISES = "does not generalise"


def case_matrix(frame: pd.DataFrame, labels: Sequence[str], metric: str) -> np.ndarray:
    """``frame[f"{metric}@{case}"]`` for every case, shape ``(B, C)``."""
    return np.stack([frame[f"{metric}@{c}"].to_numpy(float) for c in labels], axis=1)


def summarise(frame: pd.DataFrame, labels: Sequence[str]) -> pd.DataFrame:
    """Worst-case and median figures over the cases, one row per row of ``frame``.

    Parameters
    ----------
    frame : an Evaluator frame over the cases ``labels`` (columns ``t_settle@C``,
        ``chattering@C``, ``nrmse_force@C``, ``diverged@C``, ``settled@C``, the
        constraint columns ``c_*``).
    labels : the case labels.

    Returns
    -------
    DataFrame with ``{m}_max``, ``{m}_median`` and ``{m}_agg`` (the frame's aggregate
    column ``m``: the study's aggregate) for ``m`` in ``t_settle, chattering,
    nrmse_force, fast_rms``, ``worst_{m}`` (the case of the max), ``n_diverged_cases``,
    ``n_unsettled_cases``, ``feasible`` (every ``c_*`` <= 0) and ``cases`` (C).
    """
    import pandas as pd  # lazy: startup

    out: dict[str, Any] = {}
    for m, _ in FIGURES:
        x = case_matrix(frame, labels, m)
        x = np.where(np.isfinite(x), x, BIG)
        out[f"{m}_max"] = x.max(axis=1)
        out[f"{m}_median"] = np.median(x, axis=1)
        out[f"worst_{m}"] = [labels[i] for i in np.argmax(x, axis=1)]
        out[f"{m}_agg"] = frame[m].to_numpy(float) if m in frame else out[f"{m}_max"]
    div = case_matrix(frame, labels, "diverged") > 0
    settled = case_matrix(frame, labels, "settled") > 0
    out["n_diverged_cases"] = div.sum(axis=1)
    out["n_unsettled_cases"] = (~settled).sum(axis=1)
    out["diverged_cases"] = [_names(labels, r) for r in div]
    out["unsettled_cases"] = [_names(labels, r) for r in ~settled]
    out["feasible"] = feasible(frame)
    out["cases"] = len(labels)
    return pd.DataFrame(out, index=frame.index)


def verdict(
    row: Mapping[str, Any],
    nrmse_limit: float,
    aggregate: str = "max",
    require_convergence: bool = True,
) -> str:
    """``"generalises"``, or ``"does not generalise: "`` and what breaks where, for a
    :func:`summarise` row of the test suite (unsettled cases break it only with
    ``require_convergence``: the slip regime has none, :mod:`tuning.regime`)."""
    if bool(row["feasible"]):
        return GENERALISES
    why = []
    if row["n_diverged_cases"]:
        why.append(f"diverges on {_first(row['diverged_cases'])}")
    allowed = allowed_unsettled(int(row["cases"]), aggregate)
    if require_convergence and row["n_unsettled_cases"] > allowed:
        limit = f", at most {allowed} allowed" if allowed else ""
        why.append(
            f"does not settle on {row['n_unsettled_cases']} of {row['cases']} cases "
            f"({_first(row['unsettled_cases'])}{limit})"
        )
    agg = float(row.get("nrmse_force_agg", row["nrmse_force_max"]))
    if agg > nrmse_limit:
        nr = float(row["nrmse_force_max"])
        worst = f"{nr:.1f} %" if nr < BIG else "undefined"
        if aggregate == "max":
            why.append(f"nrmse_force {worst} > {nrmse_limit:g} % on {row['worst_nrmse_force']}")
        else:
            why.append(
                f"nrmse_force ({aggregate} over the cases) {agg:.1f} % > {nrmse_limit:g} %, "
                f"worst {worst} on {row['worst_nrmse_force']}"
            )
    return f"{NOT_GENERALISES}: {'; '.join(why) or 'a constraint breaks'}"


def condition_24(
    beta: Any,
    trajectories: Mapping[str, Trajectory],
    mismatches: Mapping[str, Mapping[str, float]] | None = None,
) -> dict[str, Any]:
    """Margin of SOSMO's condition (24) over the cases (module docstring).

    Parameters
    ----------
    beta : float or array_like, shape (4,) -- [rad/s^2], per wheel FL, FR, RL, RR.
    trajectories : ``{case: Trajectory}`` (ground truth).
    mismatches : ``{case: {"radius": k_r, "inertia": k_J}}``, the observer's model.

    Returns
    -------
    dict: ``beta`` (the smallest), ``phi_max`` [rad/s^2] and ``case`` of the binding
    wheel, ``margin`` (min of beta / max|Phi|) and ``holds`` (margin > 1).
    """

    b = np.broadcast_to(np.asarray(beta, dtype=float), (4,))
    best: tuple[float, str, float, float] | None = None
    for label, traj in trajectories.items():
        mm = (mismatches or {}).get(label, {})
        r = traj.radius * float(mm.get("radius", 1.0))
        J = traj.inertia * float(mm.get("inertia", 1.0))
        phi = bounds(traj, r=r, J=J).phi_max
        ratio = b / phi
        w = int(np.argmin(ratio))
        if best is None or ratio[w] < best[0]:
            best = (float(ratio[w]), label, float(phi[w]), float(b[w]))
    assert best is not None
    margin, case, phi_w, beta_w = best
    return {
        "beta": beta_w,
        "phi_max": phi_w,
        "case": case,
        "margin": margin,
        "holds": bool(margin > 1.0),
    }


def suite_figures(row: Mapping[str, Any], aggregate: str = "max") -> dict[str, Any]:
    """The figures of one :func:`summarise` row as a ``[validated.train|test]`` table
    (with ``{m}_{aggregate}_{unit}`` too when the aggregate is another quantile)."""
    out: dict[str, Any] = {}
    for m, unit in FIGURES:
        for stat in ("max", "median"):
            out[f"{m}_{stat}_{unit}"] = _round(row[f"{m}_{stat}"])
        if aggregate not in ("max", "median") and f"{m}_agg" in row:
            out[f"{m}_{aggregate}_{unit}"] = _round(row[f"{m}_agg"])
        out[f"worst_{m}"] = str(row[f"worst_{m}"])
    out["n_diverged_cases"] = int(row["n_diverged_cases"])
    out["n_unsettled_cases"] = int(row["n_unsettled_cases"])
    out["cases"] = int(row["cases"])
    out["feasible"] = bool(row["feasible"])
    return out


def validated_table(
    train: Mapping[str, Any],
    test: Mapping[str, Any],
    *,
    train_suite: tuple[str, str],
    test_suite: tuple[str, str],
    aggregate: str,
    nrmse_limit: float,
    init: str,
    condition: Mapping[str, Mapping[str, Any]] | None = None,
    require_convergence: bool = True,
) -> dict[str, Any]:
    """The ``[validated]`` table of a preset.

    Parameters
    ----------
    train, test : :func:`summarise` rows of the preset on each suite.
    train_suite, test_suite : ``(name, identity)`` of each suite.
    aggregate, nrmse_limit, init : the study's.
    condition : ``{"train": condition_24(...), "test": ...}`` for SOSMO; None: n/a.
    """
    v = verdict(test, nrmse_limit, aggregate, require_convergence)
    table: dict[str, Any] = {
        "train_suite": str(train_suite[0]),
        "test_suite": str(test_suite[0]),
        "train_suite_id": str(train_suite[1]),
        "test_suite_id": str(test_suite[1]),
        "aggregate": aggregate,
        "nrmse_limit_pct": float(nrmse_limit),
        "init": init,
        "generalises": v == GENERALISES,
        "verdict": v,
        "train": suite_figures(train, aggregate),
        "test": suite_figures(test, aggregate),
    }
    if condition:
        table["condition_24"] = {
            k: {kk: _round(vv) if isinstance(vv, float) else vv for kk, vv in c.items()}
            for k, c in condition.items()
        }
    else:
        table["condition_24"] = "n/a (SOSMO only: beta > max|Phi|)"
    return table


@dataclasses.dataclass
class Validation:
    """A front scored on the training and the test suite (:func:`validate_front`).

    Attributes
    ----------
    gap : DataFrame -- one row per front point: ``number``, the gains, ``{m}_train`` and
        ``{m}_test`` (the study's aggregate of ``m`` in ``t_settle, chattering,
        nrmse_force``), ``{m}_{max|median}_{train|test}``, ``feasible_train``,
        ``feasible_test``, ``verdict`` -> ``generalisation.csv``.
    train, test : DataFrame -- :func:`summarise` of each suite, one row per front point.
    presets : ``{kind: Preset}`` with their ``[validated]`` table.
    verdicts : ``{kind: verdict}``.
    nrmse_limit : float -- the constraint the verdicts use [%].
    picks : ``{kind: row of gap}``.
    """

    gap: pd.DataFrame
    train: pd.DataFrame
    test: pd.DataFrame
    presets: dict[str, Preset]
    verdicts: dict[str, str]
    nrmse_limit: float
    picks: dict[str, int]


def suite_label(config: StudyConfig) -> tuple[str, str]:
    """``(name, identity)`` of the cases a study was tuned on (its suite, or its list of
    scenarios)."""
    if config.suite is not None:
        return config.suite.name, config.suite.identity()
    ident = config.identity()["scenarios"]
    return "scenarios " + ",".join(config.scenarios), ",".join(ident)


def validate_front(
    config: StudyConfig,
    front: pd.DataFrame,
    picks: Mapping[str, int],
    found: Mapping[str, Preset],
    train_trajectories: Mapping[str, Trajectory],
    test_suite: Suite,
    test_trajectories: Mapping[str, Trajectory],
) -> Validation:
    """Score every point of ``front`` on the training cases and on ``test_suite``, and
    give each exported preset (``found``, at rows ``picks`` of ``front``) its
    ``[validated]`` table (condition (24) for SOSMO).

    The training figures are evaluated again (the trials hold only the aggregates);
    they equal the trials' objectives.
    """
    import pandas as pd  # lazy: startup

    space = config.space
    settings = front[space.names].reset_index(drop=True)
    ev_train = make_evaluator(config, train_trajectories)
    ev_test = make_evaluator(config, test_trajectories, suite=test_suite)
    tr, te = ev_train(settings), ev_test(settings)
    s_tr = summarise(tr, list(train_trajectories))
    s_te = summarise(te, list(test_trajectories))
    cols: dict[str, Any] = {}
    if "number" in front:
        cols["number"] = front["number"].to_numpy()
    for n in space.names:
        cols[n] = settings[n].to_numpy(float)
    for m, _ in FIGURES:
        cols[f"{m}_train"] = tr[m].to_numpy(float)
        cols[f"{m}_test"] = te[m].to_numpy(float)
    for m, _ in FIGURES:
        for stat in ("max", "median"):
            cols[f"{m}_{stat}_train"] = s_tr[f"{m}_{stat}"].to_numpy(float)
            cols[f"{m}_{stat}_test"] = s_te[f"{m}_{stat}"].to_numpy(float)
    cols["feasible_train"] = s_tr["feasible"].to_numpy(bool)
    cols["feasible_test"] = s_te["feasible"].to_numpy(bool)
    cols["verdict"] = [
        verdict(s_te.iloc[i], config.nrmse_limit, config.aggregate, config.require_convergence)
        for i in range(len(s_te))
    ]
    gap = pd.DataFrame(cols)
    gap["pick"] = ""
    for kind, i in picks.items():
        gap.loc[i, "pick"] = (gap.loc[i, "pick"] + " " + kind).strip()
    out: dict[str, Preset] = {}
    verdicts: dict[str, str] = {}
    for kind, preset in found.items():
        i = picks[kind]
        cond = None
        if registry.KINDS[space.observer] is SOSMOGains:  # condition (24) is SOSMO's
            beta = space.wheel_array(settings.iloc[[i]], "beta")[0]
            cond = {
                "train": condition_24(
                    beta, train_trajectories, config.suite.mismatches() if config.suite else None
                ),
                "test": condition_24(beta, test_trajectories, test_suite.mismatches()),
            }
        table = validated_table(
            s_tr.iloc[i],
            s_te.iloc[i],
            train_suite=suite_label(config),
            test_suite=(test_suite.name, test_suite.identity()),
            aggregate=config.aggregate,
            nrmse_limit=config.nrmse_limit,
            init=config.init,
            condition=cond,
            require_convergence=config.require_convergence,
        )
        out[kind] = dataclasses.replace(preset, validated=table)
        verdicts[kind] = table["verdict"]
    return Validation(gap, s_tr, s_te, out, verdicts, float(config.nrmse_limit), dict(picks))


def closest(
    config: StudyConfig, trials: pd.DataFrame, trajectories: Mapping[str, Trajectory]
) -> str:
    """What breaks for the trial nearest to feasibility, when none is feasible: fewest
    diverged lanes, then least settling violation, then least NRMSE excess; its cases
    evaluated again to name where each constraint breaks. ``""`` without trials."""
    if not len(trials):
        return ""
    order = trials.assign(
        _d=trials["c_diverged"].clip(lower=0),
        _s=trials["c_settled"].clip(lower=0),
        _n=trials["c_nrmse_force"].clip(lower=0),
    ).sort_values(["_d", "_s", "_n"], kind="stable")
    best = order.iloc[0]
    settings = order.iloc[[0]][config.space.names].reset_index(drop=True)
    row = summarise(make_evaluator(config, trajectories)(settings), list(trajectories)).iloc[0]
    why = verdict(row, config.nrmse_limit, config.aggregate, config.require_convergence)
    why = why.split(": ", 1)[-1]
    gains = ", ".join(f"{n}={float(best[n]):.4g}" for n in config.space.names)
    study = str(best.get("study", "") or config.study_name)
    of = "" if study == config.study_name else f" of {study}"
    return f"the closest, trial {int(best['number'])}{of} ({gains}): {why}"


def _names(labels: Sequence[str], mask: np.ndarray) -> list[str]:
    return [labels[int(i)] for i in np.flatnonzero(mask)]


def _first(names: Sequence[str]) -> str:
    names = list(names)
    if len(names) <= 2:
        return ", ".join(names)
    return f"{names[0]}, {names[1]} and {len(names) - 2} more"


def _round(v: Any) -> float:
    v = float(v)
    return float(f"{v:.6g}") if np.isfinite(v) else v
