"""The report of ``kind = "paper"``: :class:`~studies.paper.PaperFrames` into prose, CSV and
figures (the summary, the vehicle states of Fig. 5, the estimates of Figs. 6-13, the
metrics tables, the claims and the differences from the paper, with their causes)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import claims_report, plots
from .claims import Claim
from .paper import METRIC_COLUMNS, OBSERVERS, PaperFrames

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report


#: the per-case figures of the summary and of the presets-vs-zero table (max over wheels)
HEADLINE = ("t_settle", "chattering", "nrmse_force")


#: the report.md metrics table: METRIC_COLUMNS led by observer and case, without the
#: scenario and preset names (the CSV keeps them)
MD_METRIC_COLUMNS = ("observer", "case") + tuple(
    c for c in METRIC_COLUMNS if c not in ("case", "scenario", "observer", "preset")
)


#: the paper's figure numbers of the first case (the second case is the next figure)
FIGURE_NUMBERS = {
    ("fosmo", "omega"): 6,
    ("fosmo", "fx"): 8,
    ("sosmo", "omega"): 10,
    ("sosmo", "fx"): 12,
}


INIT_TEXT = {
    "paper": "x̂2(0) = 0, force 0, the paper's Sec. 4.2 start",
    "finite-difference": "x̂2(0) from the first two angle samples, force 0",
    "ls-slope": "x̂2(0) from the least-squares slope of the angle over 20 ms, force 0",
    "truth": "x̂2(0) = ω(0) and force estimate = Fx(0)",
}


def write(frames: PaperFrames, report: Report) -> None:
    """Turn :class:`PaperFrames` into the report's sections, CSV and figures."""
    _write_summary(frames, report)
    _write_states(frames, report)
    for obs in OBSERVERS:
        _write_estimates(frames, obs, report)
    _write_metrics(frames, report)
    _write_claims(frames, report)
    _write_differences(frames, report)


def _start_text(frames: PaperFrames) -> str:
    starts = frames.starts
    if len(set(starts.values())) == 1:
        i = next(iter(starts.values()))
        return f"'{i}' for both observers ({INIT_TEXT.get(i, i)})"
    return ", ".join(f"{o.upper()} '{i}' ({INIT_TEXT.get(i, i)})" for o, i in starts.items())


def headline(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per case and estimator (each observer's preset, then the zero estimator): the
    :data:`HEADLINE` metrics as the max over wheels (``nrmse_force`` NaN if a wheel's is
    undefined), ``settled`` on how many wheels and ``diverged`` on any."""
    import pandas as pd  # lazy: startup

    rows = []
    for (case, obs), g in metrics.groupby(["case", "observer"], sort=False):
        row = {"case": case, "estimator": str(g["preset"].iloc[0]), "observer": obs}
        for m in HEADLINE:
            v = g[m].to_numpy(float)
            row[f"{m}_max"] = float(v.max()) if np.isfinite(v).all() else float("nan")
        row["settled"] = f"{int(g['settled'].sum())}/{len(g)}"
        row["diverged"] = bool(g["diverged"].any())
        rows.append(row)
    return pd.DataFrame(rows)


def _figures(r: Any) -> str:
    def num(v: float, unit: str) -> str:
        return f"{v:.3g} {unit}" if np.isfinite(v) else "undefined"

    return (
        f"t_settle {num(r['t_settle_max'], 's')}, chattering {num(r['chattering_max'], 'N')}, "
        f"nrmse_force {num(r['nrmse_force_max'], '%')}" + (", diverged" if r["diverged"] else "")
    )


def _write_summary(frames: PaperFrames, report: Report) -> None:
    verdicts = frames.claims
    report.add_summary(
        f"Paper claims: {sum(c.holds for c in verdicts)} of {len(verdicts)} hold on our car "
        f"with the paper's gains (metrics v3; observer starts: {_start_text(frames)}; "
        "section 'The paper's claims, checked'):"
    )
    by_claim: dict[str, list[str]] = {}
    for c in verdicts:
        by_claim.setdefault(c.paper, []).append(f"{c.case} {c.verdict}")
    for paper_text, cases in by_claim.items():
        report.add_summary(f"  {paper_text}: " + "; ".join(cases))
    for init, alt in frames.alternatives.items():
        report.add_summary(
            f"With the observer start '{init}' ({INIT_TEXT.get(init, init)}): "
            f"{sum(c.holds for c in alt)} of {len(alt)} claims hold."
        )
    limit = frames.study.claims.nrmse_max
    for case, g in headline(frames.metrics).groupby("case", sort=False):
        report.add_summary(
            f"{case}, max over wheels: "
            + "; ".join(f"`{r.estimator}` {_figures(r._asdict())}" for r in g.itertuples())
            + f' ("tracks Fx" needs nrmse_force < {limit:g} % on every wheel).'
        )


def _write_states(frames: PaperFrames, report: Report) -> None:
    cases = frames.cases
    own = frames.study.init == "preset"
    with report.section("The test: vehicle states"):
        report.text(
            f"{len(cases)} cases, {cases['duration_s'].iloc[0]:.1f} s each at dt = "
            f"{frames.dt * 1e3:g} ms; the observers measure only the wheel angles φ. "
            f"Observer starts: {_start_text(frames)}"
            + (
                " — each preset's own (`smo-tune presets show NAME` says why; the paper "
                "states a start only for SOSMO, Sec. 4.2)."
                if own
                else "."
            )
            + " Compare with the paper's Fig. 5."
        )
        report.figure(
            "paper-vehicle-states",
            plots.vehicle_states(frames.states, title="Vehicle states (paper Fig. 5)"),
            caption="Steering, longitudinal acceleration, speed and path of each case",
        )
        report.table(
            "paper-cases",
            cases,
            caption="The cases",
            columns=[
                "case",
                "duration_s",
                "vx_mean_kmh",
                "vx_min_kmh",
                "vx_max_kmh",
                "steer_max_deg",
                "fx_max_abs_FL_N",
                "fx_max_abs_RL_N",
            ],
        )
        for label, df in frames.states.items():
            report.csv(f"paper-vehicle-states-{slug(label)}", df)


def _write_estimates(frames: PaperFrames, obs: str, report: Report) -> None:
    import matplotlib  # lazy: matplotlib

    window = frames.study.claims.chattering_window
    with report.section(f"{obs.upper()}: ω and Fx, real vs estimated"):
        for k, case in enumerate(frames.study.cases):
            est = frames.estimates[(obs, case.label)]
            name = frames.presets[(obs, case.label)]
            m = frames.metrics
            note = _divergence_note(m[(m["case"] == case.label) & (m["observer"] == obs)])
            for q, what, ylabel in (
                ("omega", "wheel speed ω", "ω [rad/s]"),
                ("fx", "longitudinal force Fx", "Fx [N]"),
            ):
                # a 15-inch-wide figure shown at page width: larger type keeps it readable
                with matplotlib.rc_context({"font.size": 13}):
                    fig = plots.wheels_from_frame(
                        est,
                        q,
                        f"{obs.upper()} estimate ({name})",
                        ylabel=ylabel,
                        title=f"{obs.upper()}, {case.label}: {what}, real vs estimated "
                        f"(as paper Fig. {FIGURE_NUMBERS[(obs, q)] + k})",
                        zoom=window,
                    )
                report.figure(
                    f"paper-{obs}-{q}-{slug(case.label)}",
                    fig,
                    caption=f"{obs.upper()} at {case.label}: {what} real vs estimated, "
                    f"four wheels (right: the first {window:g} s){note}",
                )
            report.csv(f"paper-{obs}-estimates-{slug(case.label)}", est)


def _divergence_note(sub: pd.DataFrame) -> str:
    """``"; the estimate diverged on 2 wheels from t = 1.23 s (blank after that)"``."""
    if not sub["diverged"].any():
        return ""
    t_div = sub["t_diverged"].min() if "t_diverged" in sub else np.nan
    return (
        f"; the estimate diverged on {int(sub['diverged'].sum())} wheels"
        + (f" from t = {t_div:.2f} s" if np.isfinite(t_div) else "")
        + " (blank after that)"
    )


def _write_metrics(frames: PaperFrames, report: Report) -> None:
    th = frames.study.claims
    metrics = frames.metrics
    with report.section("Metrics per observer, speed and wheel"):
        report.text(
            "Metrics v3 (`smo.metrics`): the force error e = F̂x − Fx is split by a 10 Hz "
            "low-pass into ē and the fast part ẽ. t_conv: first time |ē| stays inside the "
            "band (max(20 N, 5 % of the force scale S, the RMS of Fx over the run and the "
            "wheels)) for 0.5 s; t_settle: the larger of t_conv and the longest recovery "
            "after a force event; chattering: RMS of ẽ on the quiet samples from t_conv on "
            "(away from force events and the truth's own fast content; undefined under "
            "1 s of them), fast_rms: RMS of ẽ from t_conv on (v2's figure: it holds the "
            "lag at force steps); the v2 split of ẽ into "
            f"[{th.chattering_start:g}, {th.chattering_window:g} s] (start-up included) and "
            "after (chatter_early / chatter_late); nrmse_force: force RMSE from t_conv on "
            "as a % of S. The zero estimator (F̂ ≡ 0) is scored with the same definitions "
            "(`smo.metrics.evaluate`); a 'tracks Fx' limit it also met would be no test."
        )
        report.table(
            "paper-vs-zero",
            headline(metrics),
            caption="Each preset and the zero estimator per case, max over wheels "
            "(t_settle s, chattering N, nrmse_force % of the force scale)",
        )
        report.table(
            "paper-metrics",
            metrics,
            caption="Metrics [t_settle, t_conv, t_recover_max s; chattering and RMSE N; "
            "nrmse_force % of the force scale; rmse_omega rad/s]",
            columns=[c for c in MD_METRIC_COLUMNS if c in metrics.columns],
            md=metrics.sort_values(["observer", "case"], kind="stable"),
        )


def _write_claims(frames: PaperFrames, report: Report) -> None:
    th = frames.study.claims
    with report.section("The paper's claims, checked"):
        report.text(
            "Each claim is computed from the metrics above with the thresholds of the study "
            f"file (chattering window [{th.chattering_start:g}, {th.chattering_window:g} s] vs "
            f"after, early/late ratio ≥ {th.chattering_ratio_min:g}, nrmse_force < "
            f"{th.nrmse_max:g} % of the force scale on every wheel while the zero estimator "
            "is not); every aggregate over the wheels is the max (the worst wheel). 'SOSMO "
            "reduces the chattering' is checked here at the paper's gains only; the pareto "
            "study compares the two observers at matched convergence time on their fronts."
        )
        report.text(
            "\n".join(
                f"- **{c.verdict.upper()}** — {c.paper} ({c.case}): {claims_report.detail(c)}"
                for c in frames.claims
            )
        )
        report.csv("paper-claims", claims_report.to_frame(frames.claims))


def _write_differences(frames: PaperFrames, report: Report) -> None:
    with report.section("Where our result differs from the paper's, and why"):
        report.text(
            "The paper's convergence conditions (eqs. 13, 19–20, 24–28) evaluated on our "
            "trajectories (smo.conditions); lhs is the gain, rhs the bound it must exceed."
        )
        report.table(
            "paper-conditions",
            frames.conditions,
            caption="Convergence conditions per observer and case (CSV: per wheel); "
            "13-run: (13) at every sample of the run",
            md=conditions_summary(frames.conditions),
        )
        if len(frames.beta):
            report.table(
                "paper-beta-vs-perturbation",
                frames.beta,
                caption="Condition (24) β > max|Φ| for every SOSMO preset on every case "
                "(β, Φ rad/s²; fx_covered_N = β/|U|, the largest force the sliding mode "
                "follows)",
            )
        n_hold = sum(c.holds for c in frames.claims)
        for init, alt in frames.alternatives.items():
            report.text(
                f"**The start, tested.** The same runs with the start '{init}' "
                f"({INIT_TEXT.get(init, init)}) for both observers: "
                f"{sum(c.holds for c in alt)} of {len(alt)} claims hold, against {n_hold} above."
            )
            report.table(
                f"paper-claims-init-{init}",
                claims_against(frames.claims, alt, init),
                caption=f"Claims with the observer starts above vs '{init}' for both observers",
                columns=[
                    "claim",
                    "case",
                    "verdict",
                    f"verdict ({init})",
                    "value",
                    f"value ({init})",
                    "unit",
                ],
            )
        diff = claims_report.differences(
            frames.claims, frames.conditions, frames.metrics, frames.alternatives, frames.dt
        )
        report.text(
            "\n".join(f"- {d}" for d in diff)
            if diff
            else "- Every claim holds and every paper condition is met on our car."
        )
        report.text(
            "- The paper gives neither FOSMO's λ3 nor SOSMO's filter time constant τ; the "
            "presets state the values used and why (`smo-tune presets show NAME`). The "
            "paper's own rule Λ3 = Uᵀ Λ1 is reported above as `lambda3-rule`, next to the "
            "value the presets use (eq. 14 damping rule)."
        )


def claims_against(claims: list[Claim], alt: list[Claim], init: str) -> pd.DataFrame:
    """The claims beside the same claims with the start ``init``: ``claim, case, verdict,
    value, unit``, then ``verdict (init)``, ``value (init)``, ``detail (init)``."""
    cmp = claims_report.to_frame(claims)[["claim", "case", "verdict", "value", "unit"]]
    other = claims_report.to_frame(alt)
    cmp[f"verdict ({init})"] = other["verdict"].to_numpy()
    cmp[f"value ({init})"] = other["value"].to_numpy()
    cmp[f"detail ({init})"] = other["detail"].to_numpy()
    return cmp


def conditions_summary(conds: pd.DataFrame) -> pd.DataFrame:
    """One row per case x observer x condition: the worst wheel, held on how many wheels."""
    import pandas as pd  # lazy: startup

    rows = []
    run = "share_held" in conds.columns
    for (case, obs, name), g in conds.groupby(["case", "observer", "condition"], sort=False):
        row = {
            "case": case,
            "observer": obs,
            "condition": name,
            "text": g["text"].iloc[0],
            "lhs": float(g["lhs"].iloc[0]),
            "rhs (max over wheels)": float(g["rhs"].max()),
            "holds on": f"{int(g['holds'].sum())}/{len(g)} wheels",
        }
        if run:
            row["along the run"] = _along(g)
        rows.append(row)
    return pd.DataFrame(rows)


def _along(g: pd.DataFrame) -> str:
    """``"held on 99.7 % of samples (worst wheel); fails 0–0.21 s"`` for a 13-run group."""
    share = g["share_held"].to_numpy(float)
    if not np.isfinite(share).any():
        return ""
    text = f"held on {100 * float(np.nanmin(share)):.4g} % of samples (worst wheel)"
    first, last = g["t_first_violation"].min(), g["t_last_violation"].max()
    if np.isfinite(first):
        text += f"; fails between {first:.3g} and {last:.3g} s"
    return text


def slug(label: str) -> str:
    """A file-name part of a case label: ``"60 km/h"`` -> ``"60-km-h"``."""
    return (
        "".join(ch if ch.isalnum() else "-" for ch in label.lower()).strip("-").replace("--", "-")
    )
