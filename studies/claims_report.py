"""The claims in prose: each verdict's numbers as one line, and why a claim differs from
the paper, computed from the conditions and reruns.

:func:`detail` writes the figures of a :class:`studies.claims.Claim` (what
:mod:`studies.claims` computes) as the line the reports and ``*-claims.csv`` show, and
:func:`to_frame` gives the claims' table. :func:`differences` reads the verdicts of
:mod:`studies.claims`, the paper's convergence conditions evaluated on our runs
(``smo.conditions``) and the claims rechecked from other observer starts, and returns
one Markdown line per claim that does not hold (with the causes the conditions point to
and what the rerun showed), then the conditions our runs violate. Nothing in it is
written by hand: every cause is a failed condition or a gain.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .claims import QS_LABEL, ZERO_LABEL, Claim

if TYPE_CHECKING:
    import pandas as pd


def detail(c: Claim) -> str:
    """One line with the numbers behind ``c``'s verdict (its ``figures``); a claim marked
    no result (:func:`studies.claims.no_result`) says why."""
    f = c.figures
    text = _DETAILS[f["what"]](f)
    return text + (f"; but {f['no_result']}: no result" if "no_result" in f else "")


def to_frame(claims: list[Claim]) -> pd.DataFrame:
    """One row per claim: ``claim, case, paper, verdict, holds, value, threshold, unit,
    detail``."""
    import pandas as pd  # lazy: startup

    return pd.DataFrame(
        [
            {
                "claim": c.id,
                "case": c.case,
                "paper": c.paper,
                "verdict": c.verdict,
                "holds": c.holds,
                "value": c.value,
                "threshold": c.threshold,
                "unit": c.unit,
                "detail": detail(c),
            }
            for c in claims
        ]
    )


def _converges(f: dict[str, Any]) -> str:
    n_ok, n = f["n_ok"], f["n"]
    text = (
        f"{n_ok}/{n} wheels settle; t_settle max {f['t_max']:.3g} s"
        if n_ok
        else f"no wheel settles ({n} checked)"
    )
    if n_ok < n:
        text += f"; not settled: {f['slow']}"
    if f["n_div"]:
        text += f"; {f['n_div']} diverged"
        if f["t_div"] is not None:
            text += f" (first at t = {f['t_div']:.3g} s)"
    return text


def _early_chattering(f: dict[str, Any]) -> str:
    if not np.isfinite(f["ratio"]):
        return "chattering undefined: no finite FOSMO estimate (diverged)"
    return (
        f"chattering {f['early']:.3g} N in [{f['start']:g}, "
        f"{f['window']:g} s] vs {f['late']:.3g} N after (max over wheels; RMS of "
        f"the force error above 10 Hz, start-up included): ratio {f['ratio']:.3g} (needs ≥ "
        f"{f['ratio_min']:g})"
    )


def _chat_text(v: float, diverged: bool) -> str:
    """The worst wheel's chattering, or why there is none: a diverged wheel, or (metrics
    v3) no quiet second after ``t_conv`` (a wheel that never settles has none)."""
    if np.isfinite(v):
        return f"{v:.3g} N"
    if diverged:
        return "diverged"
    return "undefined (no quiet second after t_conv)"


def _less_chattering(f: dict[str, Any]) -> str:
    if not np.isfinite(f["ratio"]):
        so, fo = _chat_text(f["c_so"], f["so_diverged"]), _chat_text(f["c_fo"], f["fo_diverged"])
        return f"chattering SOSMO {so} vs FOSMO {fo}: no comparison"
    return (
        f"chattering SOSMO {f['c_so']:.3g} N vs FOSMO {f['c_fo']:.3g} N (max over wheels): "
        f"SOSMO/FOSMO = {f['ratio']:.3g} (needs < 1); not at matched convergence time (see the "
        "pareto study's fronts)"
    )


def _tracks(f: dict[str, Any]) -> str:
    text = (
        f"force NRMSE max {f['worst']:.3g} % of the force scale ({f['wheel']}), mean "
        f"{f['mean']:.3g} % (needs < {f['nrmse_max']:g} % on every wheel)"
        if np.isfinite(f["worst"])
        else "force NRMSE undefined on some wheel (diverged)"
    )
    if not f["has_zero"]:
        text += "; no zero-estimator reference"
    elif f["zero_passes"]:
        text += (
            f"; but the {ZERO_LABEL} scores {f['zero']:.3g} % and passes too: the limit cannot "
            "tell tracking from not moving"
        )
    else:
        text += f"; {ZERO_LABEL} {f['zero']:.3g} %"
    if f.get("qs_passes"):
        text += (
            f"; the {QS_LABEL} (Cm − T)/r scores {f['qs']:.3g} % and meets the limit too: no "
            "result (the torques alone already track Fx here)"
        )
    elif np.isfinite(f.get("qs", np.nan)):
        text += f"; {QS_LABEL} {f['qs']:.3g} %"
    return text


def _beats_torque_only(f: dict[str, Any]) -> str:
    o = f"{f['observer']:.3g} %" if np.isfinite(f["observer"]) else "undefined (diverged)"
    return (
        f"nrmse_force max over wheels {o} vs {f['qs']:.3g} % for the {QS_LABEL}: "
        f"ratio {f['ratio']:.3g} (needs < 1)"
    )


def _matched(f: dict[str, Any]) -> str:
    if f.get("empty"):
        text = "a front is empty: nothing to compare"
    elif f.get("overlap") is False:
        (f0, f1), (s0, s1) = f["fo"], f["so"]
        text = (
            f"the fronts do not overlap in t_settle (FOSMO {f0:.3g}–{f1:.3g} s, "
            f"SOSMO {s0:.3g}–{s1:.3g} s): no matched comparison"
        )
    else:
        (lo, hi), (rmin, worst, median), (tk, cs, cf) = f["range"], f["ratio"], f["at"]
        text = (
            f"at {f['n']} matched t_settle in [{lo:.3g}, {hi:.3g} s] SOSMO's front chatters "
            f"less at {f['below']}; SOSMO/FOSMO from {rmin:.3g} to {worst:.3g} (median "
            f"{median:.3g}; at t_settle = {tk:.3g} s: SOSMO {cs:.3g} N vs FOSMO {cf:.3g} N)"
        )
    return text.replace("SOSMO", "adaptive SOSMO") if f.get("adaptive") else text


def _adaptive_feasible(f: dict[str, Any]) -> str:
    return f"the adaptive front has {f['n_ad']} feasible points, the fixed SOSMO front " + (
        f"{f['n_so']}" + ("" if f["so_tuned"] else " (fixed SOSMO not tuned)")
    )


#: the line of each kind of claim (``Claim.figures["what"]``)
_DETAILS = {
    "converges": _converges,
    "early-chattering": _early_chattering,
    "less-chattering": _less_chattering,
    "tracks": _tracks,
    "beats-torque-only": _beats_torque_only,
    "matched": _matched,
    "adaptive-feasible": _adaptive_feasible,
}


def differences(
    claims: list[Claim],
    conditions: pd.DataFrame,
    metrics: pd.DataFrame | None = None,
    alternatives: dict[str, list[Claim]] | None = None,
    dt: float | None = None,
) -> list[str]:
    """Why our result differs from the paper's, computed from conditions and reruns.

    Parameters
    ----------
    claims : list of Claim
        The verdicts with the paper's gains and start.
    conditions : pandas.DataFrame
        ``smo.conditions.check_fosmo`` / ``check_sosmo`` rows with added ``case`` and
        ``observer`` columns (``condition, text, lhs, rhs, holds`` per wheel).
    metrics : pandas.DataFrame, optional
        The metrics frame (its gain columns ``lambda3``, ``beta``, ``tau`` quantify the
        ripple of each observer's force estimate).
    alternatives : dict, optional
        ``{init name: claims}`` — the same claims rechecked with another observer start;
        a claim that then holds had the start as its cause (a computed test, not a guess).
    dt : float, optional
        Sample step [s], for FOSMO's force step ``|λ3|·dt``.

    Returns
    -------
    list of str
        Markdown bullet texts: one per claim that does not hold, with the causes the
        conditions point to and the rerun's verdict, then one per observer and case listing
        the paper's conditions our run violates.
    """
    lines: list[str] = []
    alt = {init: {(c.id, c.case): c for c in cl} for init, cl in (alternatives or {}).items()}
    for c in claims:
        if c.holds:
            lines += _start_dependence(c, alt)
            continue
        why = _causes(c, conditions, metrics, dt)
        text = f"**{c.paper} ({c.case})** does not hold here: {detail(c)}."
        if why:
            text += " What the conditions and gains point to: " + "; ".join(why) + "."
        lines.append(text + _tested(c, alt))
    return lines + _violations(conditions)


Alternatives = dict[str, dict[tuple[str, str], Claim]]


def _start_dependence(c: Claim, alt: Alternatives) -> list[str]:
    """A claim that holds, but not with another start: one line per such start."""
    return [
        f"**{c.paper} ({c.case})** holds ({detail(c)}), but not with the observer "
        f"start '{init}' for both observers ({detail(v[(c.id, c.case)])}): the verdict "
        "depends on the start, which the paper gives only for SOSMO."
        for init, v in alt.items()
        if (c.id, c.case) in v and not v[(c.id, c.case)].holds
    ]


def _tested(c: Claim, alt: Alternatives) -> str:
    """What rerunning a failed claim from the other starts showed."""
    tried = [(init, v[(c.id, c.case)]) for init, v in alt.items() if (c.id, c.case) in v]
    flips = [(init, a) for init, a in tried if a.holds]
    text = "".join(
        f" *Tested:* with the start '{init}' for both observers it holds ({detail(a)}), "
        "so the start is enough to explain the difference."
        for init, a in flips
    )
    if tried and not flips:
        text += (
            " *Tested:* it does not hold with the other starts tried either ("
            + ", ".join(f"'{init}'" for init, _ in tried)
            + "), so the start does not explain it."
        )
    return text


def _failed(conditions: pd.DataFrame, case: str, observer: str, name: str) -> pd.DataFrame | None:
    """The wheels on which condition ``name`` fails, None if it holds on all."""
    c = conditions
    g = c[(c["case"] == case) & (c["observer"] == observer) & (c["condition"] == name)]
    return g[~g["holds"].astype(bool)] if len(g) and not g["holds"].all() else None


def _gain(metrics: pd.DataFrame | None, case: str, observer: str, name: str) -> float:
    """Mean |gain| of an observer at a case (NaN if unknown)."""
    if metrics is None or name not in metrics.columns:
        return float("nan")
    g = metrics[(metrics["case"] == case) & (metrics["observer"] == observer)][name]
    return float(g.abs().mean()) if len(g) else float("nan")


def _causes(
    c: Claim, conditions: pd.DataFrame, metrics: pd.DataFrame | None, dt: float | None
) -> list[str]:
    """What the conditions and gains point to for a claim that does not hold."""
    why = []
    if c.id in ("fosmo-finite-time", "fosmo-tracks-fx"):
        why += _fosmo_causes(conditions, c.case)
    if c.id in ("sosmo-finite-time", "sosmo-tracks-fx"):
        why += _sosmo_causes(conditions, c.case)
    if c.id in ("fosmo-early-chattering", "sosmo-less-chattering") and not np.isfinite(c.value):
        why.append("FOSMO diverged (see its finite-time claim), so there is nothing to compare")
    if c.id == "fosmo-early-chattering" and np.isfinite(c.value):
        l3 = _gain(metrics, c.case, "fosmo", "lambda3")
        step = f" (|λ3|·dt = {l3 * dt:.3g} N per sample)" if dt and np.isfinite(l3) else ""
        why.append(
            "FOSMO's switching does not die out after the window: x̂3 integrates "
            f"λ3·sign(e) for the whole run, so its ripple{step} stays, and a short start-up "
            "adds little to the RMS over the window"
        )
    if c.id == "sosmo-less-chattering":
        why.append(_ripple_cause(metrics, c.case, dt))
    return why


def _fosmo_causes(conditions: pd.DataFrame, case: str) -> list[str]:
    why = []
    g = _failed(conditions, case, "fosmo", "13")
    if g is not None:
        why.append(
            f"eq. (13) λ1 > |x̃2| fails at the start (λ1 = {g['lhs'].iloc[0]:.3g} rad/s "
            f"vs |x̃2(0)| up to {g['rhs'].max():.3g} rad/s): x̂1 cannot slide, and while "
            "it cannot, x̂3 integrates λ3·sign(e) unchecked and winds up"
        )
    g = _failed(conditions, case, "fosmo", "13-run")
    if g is not None and "share_held" in g.columns:
        why.append(
            f"along the run (13) holds on {100 * float(g['share_held'].min()):.3g} % of the "
            f"samples of the worst wheel; it first fails at t = "
            f"{float(g['t_first_violation'].min()):.3g} s and last at t = "
            f"{float(g['t_last_violation'].max()):.3g} s"
        )
    if _failed(conditions, case, "fosmo", "force-loop") is not None:
        why.append("the averaged force loop (eq. 14) is not Hurwitz: λ3 has the wrong sign for U")
    return why


def _sosmo_causes(conditions: pd.DataFrame, case: str) -> list[str]:
    why = []
    g = _failed(conditions, case, "sosmo", "24")
    if g is not None:
        why.append(
            f"β = {g['lhs'].iloc[0]:.3g} rad/s² is below the perturbation this run meets, "
            f"max|Φ| = r·max|Fx|/J up to {g['rhs'].max():.3g} rad/s² on "
            f"{', '.join(g['wheel'].astype(str))} (eqs. 24, 27): the sliding mode is "
            "lost while the force is that large and the estimate saturates at β/|U|"
        )
    g = _failed(conditions, case, "sosmo", "28")
    if g is not None:
        why.append(
            f"α = {g['lhs'].iloc[0]:.3g} is far below the bound of eq. (28) "
            f"({g['rhs'].max():.3g} with f_max, p = 0.5): with so little α the "
            "super-twisting loop is weakly damped and circles the origin slowly"
        )
    return why


def _ripple_cause(metrics: pd.DataFrame | None, case: str, dt: float | None) -> str:
    beta, tau = _gain(metrics, case, "sosmo", "beta"), _gain(metrics, case, "sosmo", "tau")
    l3 = _gain(metrics, case, "fosmo", "lambda3")
    bits = (
        f"SOSMO's force estimate is U⁻¹·LPF_τ(z2) with z2 = ±β: the low-pass (τ = "
        f"{tau * 1e3:.3g} ms) only thins a ±β = ±{beta:.3g} rad/s² square wave"
        if np.isfinite(beta) and np.isfinite(tau)
        else "SOSMO's force estimate is a low-passed switching signal"
    )
    if np.isfinite(l3) and dt:
        bits += (
            f", whereas FOSMO's x̂3 is an integral that moves by |λ3|·dt = "
            f"{l3 * dt:.3g} N per sample"
        )
    return bits


def _violations(conditions: pd.DataFrame) -> list[str]:
    """The paper's conditions our runs violate (its proofs then do not cover the run)."""
    lines = []
    skip = {"lambda3-rule", "19-20", "28"}  # reported in the table; see smo.conditions
    for (case, observer), grp in conditions.groupby(["case", "observer"], sort=False):
        parts = []
        for name, g in grp.groupby("condition", sort=False):
            if name in skip or g["holds"].all():
                continue
            bad = g[~g["holds"].astype(bool)]
            part = (
                f"({name}) {g['text'].iloc[0]}: {g['lhs'].iloc[0]:.3g} vs up to "
                f"{bad['rhs'].max():.3g} ({len(bad)}/{len(g)} wheels"
            )
            if "share_held" in g.columns and g["share_held"].notna().any():
                part += f"; held on {100 * float(g['share_held'].min()):.3g} % of the samples"
            parts.append(part + ")")
        if parts:
            lines.append(
                f"{str(observer).upper()} at {case} violates the paper's "
                + "; ".join(parts)
                + ". Its convergence proof does not cover this run, whatever the measured result."
            )
    return lines
