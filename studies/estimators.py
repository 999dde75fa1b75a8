r"""The tuned estimators side by side: who dominates where, and what the chattering is made of.

A pareto study tunes several *estimators* (an observer under a scheme: ``fosmo``,
``sosmo``, ``fosmo-implicit``, ``sosmo-implicit``, and the Kalman baseline ``kalman``)
with the same tuner, objectives, constraints, start and cases. This module compares
them, from frames only (no tuning):

- :func:`overview`: the baselines (the zero estimator, the torque-only estimate), the
  reference presets and the tuned knees of
  every estimator, with their figures on the training and the test suite side by side;
- :func:`test_front`: a training front scored on the test suite (its points that stay
  feasible there, non-dominated); :func:`best_infeasible`: where an estimator with no
  feasible gain set stands;
- :func:`dominance`: where each estimator has the least chattering at matched settling
  time. With the attainment curve of front :math:`F` (:func:`tuning.pareto.attained`)

  .. math:: c_F(t) = \min\{c_i : (t_i, c_i) \in F,\ t_i \le t\},

  the best estimator at ``t`` is :math:`\arg\min_F c_F(t)` (estimators with no point at
  or before ``t`` are out); runs of equal winners over the sorted ``t_settle`` values of
  all fronts give the intervals;
- :func:`case_winners`: per test case, which knee (or the torque-only estimate) has the
  lowest ``nrmse_force``, ``chattering`` and ``t_settle`` (worst wheel), with the
  case's sensor and model;
- :func:`against_torque_only`: per knee, on how many cases it beats the torque-only
  estimate ``(Cm - T)/r_hat`` (:mod:`smo.quasi_static`) and by how much (the median and
  worst per-case ratio of ``nrmse_force``): "an observer works" on a case means it
  beats that estimate there;
- :func:`chattering_split`: the chattering of fixed gains under Euler and implicit
  discretisation, with ideal angles and with a 2048-count encoder, on the test cases;
  with :math:`C_{s,m}` the median over cases (worst wheel) for scheme ``s`` and sensor
  ``m``,

  .. math::

     \text{discretisation} = C_{E,M} - C_{I,M}, \quad
     \text{measurement} = C_{I,M} - C_{I,0}, \quad \text{rest} = C_{I,0},

  as shares of :math:`C_{E,M}` (they add to 1 when the implicit scheme chatters no more
  than Euler; "rest" is the error's fast part that is neither, e.g. the lag on the
  truth's own fast content, or model mismatch).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from models.encoder import Encoder
from models.trajectory import Trajectory
from smo import registry
from tuning.objective import BIG, OBJECTIVES, diverged_wheels
from tuning.pareto import attained, front
from tuning.search import make_evaluator

from .claims import BASELINES

if TYPE_CHECKING:
    import pandas as pd

    from tuning.study import StudyConfig
    from tuning.suite import Suite

FIGS = ("t_settle", "chattering", "nrmse_force", "fast_rms")
#: the sensors of :func:`chattering_split`: ideal angles and the 2048-count encoder
#: (quantisation only, each case's own edge phase)
SPLIT_SENSORS = ("ideal", "enc-2048")


def overview(compares: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """One row per preset: ``estimator, preset, kind`` and ``{m}_{train|test}``,
    ``feasible_{train|test}`` for ``m`` in :data:`FIGS`.

    ``compares`` maps an estimator label to its :func:`studies.pareto.compare` frame
    (column ``suite``). The baselines (the zero estimator, the torque-only estimate),
    the same in every frame, come first, once each;
    then each estimator's reference presets and tuned picks in order.
    """
    import pandas as pd  # lazy: startup

    rows: list[dict[str, Any]] = []
    seen: set[str] = set()
    for label, cmp in compares.items():
        if not len(cmp):
            continue
        for (preset, kind), g in cmp.groupby(["preset", "kind"], sort=False):
            if kind in BASELINES:
                if kind in seen:
                    continue
                seen.add(kind)
            row: dict[str, Any] = {
                "estimator": "" if kind in BASELINES else label,
                "preset": preset,
                "kind": kind,
            }
            for _, r in g.iterrows():
                for m in FIGS:
                    row[f"{m}_{r['suite']}"] = float(r[m])
                row[f"feasible_{r['suite']}"] = bool(r["feasible"])
            rows.append(row)
    out = pd.DataFrame(rows)
    if not len(out):
        return out
    base = out["kind"].isin(BASELINES).to_numpy()
    return pd.concat([out[base], out[~base]], ignore_index=True)


def test_front(gap: pd.DataFrame | None, objectives: Sequence[str] = OBJECTIVES) -> pd.DataFrame:
    """The points of a training front (``generalisation.csv``) that are feasible on the
    test suite, non-dominated in their test ``objectives`` (``t_settle`` and
    ``chattering``; the slip regime's ``nrmse_force`` and ``fast_rms``), sorted by the
    first; columns :data:`FIGS` hold the test figures."""
    import pandas as pd  # lazy: startup

    figs = [m for m in dict.fromkeys([*objectives, *FIGS])]
    if gap is None or not len(gap):
        return pd.DataFrame(columns=figs)
    sub = gap[gap["feasible_test"].astype(bool)]
    sub = sub.assign(**{m: sub[f"{m}_test"].to_numpy(float) for m in figs if f"{m}_test" in sub})
    sub = sub[np.isfinite(sub[list(objectives)].to_numpy(float)).all(axis=1)]
    return front(sub.assign(feasible=True), objectives)


def best_infeasible(trials: pd.DataFrame, objectives: Sequence[str] = OBJECTIVES) -> pd.DataFrame:
    """The non-dominated points of ``trials`` in ``objectives`` (``t_settle`` and
    ``chattering``) with the constraints ignored (rows with both figures finite and
    defined), sorted by the first: where an estimator with no feasible gain set stands."""
    x = trials[list(objectives)].to_numpy(float)
    ok = np.isfinite(x).all(axis=1) & (x < BIG).all(axis=1)
    return front(trials[ok].assign(feasible=True), objectives)


def dominance(fronts: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Where each front has the least chattering at matched ``t_settle`` (module
    docstring).

    Returns
    -------
    DataFrame, one row per interval ``[t_from, t_to]`` (the ``t_settle`` values of all
    fronts where the winner changes; the last interval ends at the largest value):
    ``t_from, t_to, best, chattering`` (the winner's least chattering at ``t_to``),
    ``second, second_chattering`` (the next best at ``t_to``; ``""``/NaN when alone).
    Empty fronts are left out; no front at all gives an empty frame.
    """
    import pandas as pd  # lazy: startup

    cols = ["t_from", "t_to", "best", "chattering", "second", "second_chattering"]
    live = {k: f for k, f in fronts.items() if f is not None and len(f)}
    if not live:
        return pd.DataFrame(columns=cols)
    t = np.unique(np.concatenate([f["t_settle"].to_numpy(float) for f in live.values()]))
    t = t[np.isfinite(t)]
    names = list(live)
    c = np.stack([attained(live[k], t) for k in names])  # (F, n), NaN before a front starts
    c = np.where(np.isnan(c), np.inf, c)
    order = np.argsort(c, axis=0, kind="stable")
    best = order[0]
    rows: list[dict[str, Any]] = []
    ends: list[int] = []
    for i in range(t.size):
        b = int(best[i])
        if rows and rows[-1]["best"] == names[b]:
            rows[-1]["t_to"] = float(t[i])
            ends[-1] = i
            continue
        rows.append({"t_from": float(t[i]), "t_to": float(t[i]), "best": names[b]})
        ends.append(i)
    for row, i in zip(rows, ends, strict=True):
        # the figures at the interval's end, where every front that started is in
        b = names.index(row["best"])
        row["chattering"] = float(c[b, i])
        s = int(order[1, i]) if len(names) > 1 else None
        ok = s is not None and np.isfinite(c[s, i])
        row["second"] = names[s] if ok and s is not None else ""
        row["second_chattering"] = float(c[s, i]) if ok and s is not None else np.nan
    return pd.DataFrame(rows, columns=cols)


def case_winners(
    knees: Mapping[str, pd.DataFrame], suite: Suite | None, labels: Sequence[str]
) -> pd.DataFrame:
    """Per case, the knee with the lowest ``nrmse_force``, ``chattering`` and
    ``t_settle`` (each the worst wheel of the case).

    Parameters
    ----------
    knees : ``{estimator: one-row frame}`` with per-case columns ``{m}@{case}``
        (a knee's :func:`studies.pareto.compare` row on these cases).
    suite : the cases' suite (for each case's sensor and observer model), or None.
    labels : the case labels.

    Returns
    -------
    DataFrame, one row per case: ``case, sensor`` (counts per revolution),
    ``noise_mrad``, ``model`` (``r_hat/r, J_hat/J``),
    ``{m}@{estimator}`` for every knee and ``best_{m}`` (``""`` when no knee has a
    finite value), and ``diverged``: the knees that diverge on the case, with their
    wheels (``"FOSMO (FL, FR)"``; a diverged knee is the worst, never a winner).
    """
    import pandas as pd  # lazy: startup

    rows = []
    for c in labels:
        row: dict[str, Any] = {"case": c, "sensor": "ideal", "noise_mrad": 0.0, "model": "exact"}
        if suite is not None:
            case = suite.case(c)
            row["sensor"] = _sensor(case.encoder)
            row["noise_mrad"] = float(case.encoder.noise_std) * 1e3
            mm = case.mismatch
            row["model"] = f"{mm.get('radius', 1.0):.3f}, {mm.get('inertia', 1.0):.3f}"
        for m in FIGS:
            vals = {}
            for k, r in knees.items():
                v = float(r[f"{m}@{c}"].iloc[0]) if f"{m}@{c}" in r else np.nan
                v = np.nan if v >= BIG else v
                row[f"{m}@{k}"] = v
                vals[k] = v
            ok = {k: v for k, v in vals.items() if np.isfinite(v)}
            row[f"best_{m}"] = min(ok, key=ok.__getitem__) if ok else ""
        gone = []
        for k, r in knees.items():
            col = f"diverged_wheels@{c}"
            wheels = diverged_wheels(float(r[col].iloc[0])) if col in r else ""
            if wheels:
                gone.append(f"{k.upper()} ({wheels})")
        row["diverged"] = "; ".join(gone)
        rows.append(row)
    return pd.DataFrame(rows)


def against_torque_only(
    knees: Mapping[str, pd.DataFrame], qs: pd.DataFrame, labels: Sequence[str]
) -> pd.DataFrame:
    """Which knees beat the torque-only estimate, on how many cases, by how much.

    Per case ``c`` the ratio :math:`\rho_c = \text{nrmse}_{knee}(c) /
    \text{nrmse}_{qs}(c)` (each the worst wheel of the case): the knee beats the
    torque-only estimate there when :math:`\rho_c < 1`. A case where the knee
    diverges or has no figure counts as lost, with :math:`\rho_c = +\\infty`.

    Parameters
    ----------
    knees : ``{estimator: one-row frame}`` with per-case columns ``nrmse_force@{case}``
    qs : the torque-only estimate's one-row frame on the same cases
    labels : the case labels

    Returns
    -------
    DataFrame, one row per estimator: ``estimator, cases, beats`` (cases with
    :math:`\rho_c < 1`), ``median_ratio``, ``worst_ratio`` (the largest
    :math:`\rho_c`), ``best_ratio``.
    """
    import pandas as pd  # lazy: startup

    def per_case(r: pd.DataFrame) -> np.ndarray:
        v = [
            float(r[f"nrmse_force@{c}"].iloc[0]) if f"nrmse_force@{c}" in r else np.nan
            for c in labels
        ]
        a = np.asarray(v, dtype=float)
        return np.where(np.isfinite(a) & (a < BIG), a, np.inf)

    ref = per_case(qs)
    rows = []
    for k, r in knees.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = per_case(r) / ref
        rho = np.where(np.isnan(rho), np.inf, rho)
        rows.append(
            {
                "estimator": k,
                "cases": len(labels),
                "beats": int(np.sum(rho < 1.0)),
                "median_ratio": float(np.median(rho)) if rho.size else np.nan,
                "worst_ratio": float(np.max(rho)) if rho.size else np.nan,
                "best_ratio": float(np.min(rho)) if rho.size else np.nan,
            }
        )
    return pd.DataFrame(rows)


def forms_table(vs: pd.DataFrame, tuned: Sequence[str]) -> pd.DataFrame:
    """Plain form against feedforward form, per estimator and suite, from the knees'
    :func:`against_torque_only` rows (``vs``, with a ``suite`` column).

    ``tuned`` names every estimator the study tuned: one tuned in both forms gets a row
    per suite; a form with no knee (no feasible point) counts as ratio ``inf``, 0 cases
    won. The form that wins on a suite is the one whose knee has the lower median ratio
    to the torque-only estimate over its cases (ties, within 1 %, are ``tie``).

    Returns
    -------
    DataFrame, one row per estimator with both forms and suite: ``estimator`` (the plain
    name), ``suite``, ``cases``, ``plain_beats``, ``feedforward_beats`` (cases where the
    knee beats the torque-only estimate), ``plain_median_ratio``,
    ``feedforward_median_ratio``, ``plain_worst_ratio``, ``feedforward_worst_ratio``,
    ``winner`` (``plain``, ``feedforward`` or ``tie``).
    """
    import pandas as pd  # lazy: startup

    twins = [registry.by_name(n) for n in tuned]
    pairs = [(e.plain.name, e.name) for e in twins if e.feedforward and e.plain.name in tuned]
    rows = []
    for suite, sub in vs.groupby("suite", sort=False):
        by = {str(r["estimator"]): r for _, r in sub.iterrows()}
        n_cases = int(sub["cases"].iloc[0])
        none = {"cases": n_cases, "beats": 0, "median_ratio": np.inf, "worst_ratio": np.inf}
        for plain, ffname in pairs:
            pl, ff = by.get(plain, none), by.get(ffname, none)
            a, b = float(pl["median_ratio"]), float(ff["median_ratio"])
            winner = (
                "tie"
                if (np.isinf(a) and np.isinf(b)) or abs(a - b) <= 0.01 * min(a, b)
                else "plain"
                if a < b
                else "feedforward"
            )
            rows.append(
                {
                    "estimator": plain,
                    "suite": suite,
                    "cases": n_cases,
                    "plain_beats": int(pl["beats"]),
                    "feedforward_beats": int(ff["beats"]),
                    "plain_median_ratio": a,
                    "feedforward_median_ratio": b,
                    "plain_worst_ratio": float(pl["worst_ratio"]),
                    "feedforward_worst_ratio": float(ff["worst_ratio"]),
                    "winner": winner,
                }
            )
    return pd.DataFrame(rows)


def _sensor(enc: Encoder) -> str:
    """``"2048 counts"``, ``"ideal"`` (the noise is in its own column)."""
    return f"{enc.counts_per_rev} counts" if enc.counts_per_rev else "ideal"


@dataclasses.dataclass(frozen=True)
class GainSet:
    """Fixed gains of one observer for :func:`chattering_split`: a name, the setting
    (one row of the observer's search space) and the schemes to run it under (SOSMO's
    tau < dt exists only under the implicit scheme)."""

    observer: str
    name: str
    setting: Mapping[str, float]
    schemes: tuple[str, ...] = ("euler", "implicit")


def chattering_split(
    gain_sets: Sequence[GainSet],
    configs: Mapping[tuple[str, str], StudyConfig],
    trajectories: Mapping[str, Trajectory],
    suite: Suite | None,
) -> pd.DataFrame:
    """Each gain set under both schemes and both :data:`SPLIT_SENSORS` on the cases.

    ``configs[(observer, scheme)]`` gives the evaluator settings (init, limit,
    aggregate) of each run; each case keeps its observer model (``suite``'s mismatch)
    and gets the sensor of the run in place of its own (the 2048-count encoder with the
    case's edge phase seed).

    Returns
    -------
    DataFrame, one row per gain set x scheme x sensor: ``observer, gains, scheme,
    sensor``, ``{m}_median`` and ``{m}_max`` over the cases (worst wheel) for ``m`` in
    :data:`FIGS`, ``n_unsettled`` (cases not settled), ``n_diverged``.
    """
    import pandas as pd  # lazy: startup

    rows = []
    labels = list(trajectories)
    for gs in gain_sets:
        for scheme in gs.schemes:
            config = configs[(gs.observer, scheme)]
            settings = pd.DataFrame([dict(gs.setting)])[config.space.names]
            for sensor in SPLIT_SENSORS:
                ev = make_evaluator(
                    config,
                    trajectories,
                    suite,
                    scheme=scheme,
                    encoders={c: _split_encoder(sensor, suite, c) for c in labels},
                    mismatches=suite.mismatches() if suite is not None else None,
                )(settings)
                row: dict[str, Any] = {
                    "observer": gs.observer,
                    "gains": gs.name,
                    "scheme": scheme,
                    "sensor": sensor,
                }
                for m in FIGS:
                    x = np.array([float(ev[f"{m}@{c}"].iloc[0]) for c in labels])
                    x = np.where(np.isfinite(x) & (x < BIG), x, np.nan)
                    row[f"{m}_median"] = float(np.nanmedian(x)) if np.isfinite(x).any() else np.nan
                    row[f"{m}_max"] = float(np.nanmax(x)) if np.isfinite(x).any() else np.nan
                row["n_unsettled"] = int(
                    sum(float(ev[f"settled@{c}"].iloc[0]) <= 0 for c in labels)
                )
                row["n_diverged"] = int(sum(float(ev[f"diverged@{c}"].iloc[0]) > 0 for c in labels))
                rows.append(row)
    return pd.DataFrame(rows)


def _split_encoder(sensor: str, suite: Suite | None, case: str) -> Encoder | None:
    if sensor == "ideal":
        return None
    seed = suite.case(case).encoder.seed if suite is not None else 0
    return Encoder(counts_per_rev=2048, seed=seed)


def split_shares(split: pd.DataFrame, stat: str = "median") -> pd.DataFrame:
    """Per gain set, the chattering shares of the module docstring from
    :func:`chattering_split` (statistic ``stat`` over the cases).

    Returns
    -------
    DataFrame: ``observer, gains, C_euler_enc, C_implicit_enc, C_implicit_ideal,
    C_euler_ideal`` [N] and ``discretisation, measurement, rest`` (shares of
    ``C_euler_enc``).
    """
    import pandas as pd  # lazy: startup

    rows = []
    col = f"chattering_{stat}"
    for (obs, gains), g in split.groupby(["observer", "gains"], sort=False):
        c = {(r["scheme"], r["sensor"]): float(r[col]) for _, r in g.iterrows()}
        if len(c) < 4:  # a gain set valid under one scheme only (SOSMO tau < dt)
            continue
        em, im = c[("euler", "enc-2048")], c[("implicit", "enc-2048")]
        e0, i0 = c[("euler", "ideal")], c[("implicit", "ideal")]
        rows.append(
            {
                "observer": obs,
                "gains": gains,
                "C_euler_enc": em,
                "C_implicit_enc": im,
                "C_implicit_ideal": i0,
                "C_euler_ideal": e0,
                "discretisation": (em - im) / em if em > 0 else np.nan,
                "measurement": (im - i0) / em if em > 0 else np.nan,
                "rest": i0 / em if em > 0 else np.nan,
            }
        )
    return pd.DataFrame(rows)
