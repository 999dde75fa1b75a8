"""The estimators' comparison in sentences: the prose of :mod:`studies.estimators`'
frames, for the pareto report (:mod:`studies.pareto_report`) and its summary.

Compute lives in :mod:`studies.estimators` and :mod:`studies.pareto` (frames only); this
module turns those frames into the report's sentences.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .claims import QS_LABEL

if TYPE_CHECKING:
    import pandas as pd

    from .pareto import Comparison

__all__ = ["comparison_sentences", "dominance_sentence", "split_sentence", "winners_sentence"]


def comparison_sentences(c: Comparison) -> list[str]:
    """The summary's sentences of a :class:`studies.pareto.Comparison`: the dominance on
    each suite with more than one front (and the estimators with none; driving only), the
    test cases' winners by force NRMSE and by the regime's second objective, the
    chattering split's shares."""
    out = []
    for which, fr in c.fronts.items():
        if len(fr) > 1 and which in c.dominance:  # the driving regime's only
            missing = [k for k, f in fr.items() if not len(f)]
            out.append(dominance_sentence(c.dominance[which], c.where[which], missing))
    if c.winners is not None:
        out.append(winners_sentence(c.winners, "nrmse_force"))
        out.append(winners_sentence(c.winners, c.regime.objectives[1]))
    if c.shares is not None:
        out.append(split_sentence(c.shares))
    return [s for s in out if s]


def dominance_sentence(dom: pd.DataFrame, where: str, missing: Sequence[str] = ()) -> str:
    """One sentence from :func:`dominance`: which estimator has the least chattering in
    which ``t_settle`` range, and which estimators have no feasible point at all."""
    if not len(dom):
        text = f"On {where}, no estimator has a feasible gain set"
    else:
        parts = []
        for _, r in dom.iterrows():
            rng = (
                f"at t_settle {r['t_from']:.3g} s"
                if r["t_from"] == r["t_to"]
                else f"for t_settle {r['t_from']:.3g}–{r['t_to']:.3g} s"
            )
            vs = (
                f" (at {r['t_to']:.3g} s: {r['chattering']:.3g} N against "
                f"{str(r['second']).upper()} {r['second_chattering']:.3g} N)"
                if r["second"]
                else " (no other front reaches it)"
            )
            parts.append(f"{str(r['best']).upper()} {rng}{vs}")
        text = f"On {where}, the least chattering at matched settling time: " + "; ".join(parts)
    if missing:
        text += f"; no feasible gain set: {', '.join(m.upper() for m in missing)}"
    return text + "."


def winners_sentence(win: pd.DataFrame, metric: str = "nrmse_force") -> str:
    """``"Lowest nrmse_force per test case: KALMAN on 15 of 21 (...), ..."``, with the
    sensors of the cases each estimator wins."""
    col = f"best_{metric}"
    if not len(win):
        return ""
    counts = win[col].replace("", "none").value_counts()
    parts = []
    for est, n in counts.items():
        sensors = win.loc[win[col].replace("", "none") == est, "sensor"].value_counts()
        by = ", ".join(f"{k} ×{v}" for k, v in sensors.items())
        parts.append(f"{str(est).upper()} on {n} of {len(win)} ({by})")
    among = "the knees" + (f" and the {QS_LABEL}" if f"{metric}@{QS_LABEL}" in win else "")
    return f"Lowest {metric} per test case among {among}: " + "; ".join(parts) + "."


def split_sentence(shares: pd.DataFrame) -> str:
    """One sentence per gain set: what share of its chattering under the 2048-count
    encoder is discretisation, measurement and the rest."""
    out = []
    for _, r in shares.iterrows():
        if not np.isfinite(r["discretisation"]):
            continue
        out.append(
            f"{str(r['observer']).upper()} `{r['gains']}`: of {r['C_euler_enc']:.3g} N of "
            f"chattering (Euler, 2048-count encoder, median test case) "
            f"{100 * r['discretisation']:.0f} % is discretisation (the implicit scheme at the "
            f"same gains removes it: {r['C_implicit_enc']:.3g} N), "
            f"{100 * r['measurement']:.0f} % measurement (implicit with ideal angles: "
            f"{r['C_implicit_ideal']:.3g} N) and {100 * r['rest']:.0f} % neither"
        )
    return ". ".join(out) + ("." if out else "")


def forms_sentence(forms: pd.DataFrame, suite: str = "test") -> str:
    """Which form wins per estimator on ``suite`` (test: the held-out cases), by the
    median ratio of its knee to the torque-only estimate; "" without a row there."""
    sub = forms[forms["suite"] == suite] if len(forms) else forms
    if not len(sub):
        return ""
    parts = []
    for _, r in sub.iterrows():
        a, b = r["plain_median_ratio"], r["feedforward_median_ratio"]
        parts.append(
            f"{str(r['estimator']).upper()} {r['winner']} (median ratio {_x(a)} plain, {_x(b)} "
            f"feedforward; beats it on {int(r['plain_beats'])} and "
            f"{int(r['feedforward_beats'])} of {int(r['cases'])} cases)"
        )
    n_ff = int((sub["winner"] == "feedforward").sum())
    where = "held-out" if suite == "test" else "training"
    return (
        f"Plain against feedforward form (F̂ = F̂_qs + d̂), knee / {QS_LABEL} median over the "
        f"{where} cases: the feedforward form wins for {n_ff} of {len(sub)} estimators: "
        + "; ".join(parts)
        + "."
    )


def _x(v: float) -> str:
    return "∞" if not np.isfinite(v) else (f"{v:.3g}×" if v >= 1000 else f"{v:.3f}×")
