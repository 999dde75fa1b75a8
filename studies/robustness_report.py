"""The report of ``kind = "robustness"``: :class:`~studies.robustness.RobustnessFrames` into
prose, CSV and figures (the conditions table and figures, beta against the perturbation,
the alpha x beta heatmaps, the Monte Carlo spreads)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import plots, torque_cost
from .claims import BASELINES, QS_LABEL, ZERO_LABEL
from .robustness import GAIN_LABELS, SUMMARY, HeatmapFrames, MonteCarloFrames, RobustnessFrames
from .schema import Source

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report


LABELS = {
    "t_settle": "settling time t_settle, max over wheels [s]",
    "chattering": "chattering (force error above 10 Hz), max over wheels [N]",
    "nrmse_force": "force NRMSE, max over wheels [% of the force scale]",
}


def write(frames: RobustnessFrames, report: Report) -> None:
    """Turn :class:`RobustnessFrames` into the report's sections, CSV and figures."""
    presets = frames.presets
    start = (
        "each from its own start"
        if frames.init == "preset"
        else f"all from the start '{frames.init}'"
    )
    report.text(
        "Presets: "
        + ", ".join(f"`{n}` ({p.observer.upper()})" for n, p in presets.items())
        + f", {start}, the {ZERO_LABEL} (F̂ ≡ 0, the reference a tracking estimate "
        f"must beat) and the {QS_LABEL} (F̂ = (Cm − T)/r̂ with the condition's observer "
        "radius, no sensor: the estimate an observer must beat to earn its place). "
        "Summaries per condition (metrics v3, each the max over the wheels): "
        "t_settle [s] (the run length when a wheel never settles), chattering [N] (RMS of "
        "the force error above 10 Hz), nrmse_force [% of the force scale]; '—' where "
        "undefined (a wheel diverged)."
    )
    with report.section("One change at a time"):
        _write_conditions(frames, report)
    if frames.beta is not None:
        _write_beta(frames.beta, report)
    for hm in frames.heatmaps:
        _write_heatmap(hm, report)
    if frames.montecarlo is not None:
        _write_montecarlo(frames.montecarlo, report)
    if frames.torque is not None:
        _write_torque(frames.torque, frames.torque_classes, report)


def _write_torque(per_wheel: pd.DataFrame, classes: tuple[str, ...], report: Report) -> None:
    summary = torque_cost.summarise(per_wheel)
    with report.section("What the torque class costs each estimator"):
        report.text(
            "Every estimator is given the drive and brake torques; a torque class "
            "(`models.torque`, `docs/torque.md`) is what an ECU knows of them: "
            + ", ".join(f"`{c}`" for c in classes)
            + ". Each preset runs on the test suite of its sensor class, each case with its "
            "own draw of the class's errors; the torque-only estimate (Ĉm − T̂)/r̂ is scored "
            "on the same torques. Worst over cases and wheels."
        )
        report.csv("torque-cost-per-wheel", per_wheel)
        report.csv("torque-cost", summary)
        report.table(
            "torque-cost-table",
            torque_cost.table(summary, classes),
            caption="nrmse_force [% of the force scale] and t_settle [s] per torque class, "
            "worst over the suite's cases and wheels (diverged: the number of lanes)",
        )
        report.table(
            "torque-cost-median",
            torque_cost.table(summary, classes, torque_cost.MEDIAN),
            caption="nrmse_force [%] per torque class, the median over the suite's cases of "
            "the worst wheel (the worst case of a quantised sensor is often a chicane, "
            "where the force scale is small)",
        )
        line = torque_verdict(summary, classes)
        if line:
            report.text(line)
            report.add_summary(line)


def torque_verdict(summary: pd.DataFrame, classes: tuple[str, ...]) -> str | None:
    """One sentence from the figures: how much each non-exact class raises the median-case
    and the worst-case nrmse_force of the presets that never diverge (median over them and
    range) and of the torque-only estimate; None without ``exact`` to compare with."""
    if "exact" not in classes:
        return None
    ok = summary.groupby(["suite", "preset"])["n_diverged"].transform("sum") == 0
    wide = summary[ok].pivot_table(
        index=["suite", "preset"], columns="torque", values=["nrmse_median", "nrmse_force"]
    )
    names = wide.index.get_level_values("preset")
    obs = wide[~names.isin([ZERO_LABEL, torque_cost.TORQUE_ONLY])]
    qs = wide[names == torque_cost.TORQUE_ONLY].iloc[:1]  # the same on every suite

    def rise(metric: str, c: str) -> str:
        d = (obs[(metric, c)] - obs[(metric, "exact")]).to_numpy(float)
        return f"{np.median(d):+.3g} points ({d.min():+.3g} to {d.max():+.3g})"

    bits = []
    for c in classes:
        if c == "exact":
            continue
        q = {m: (float(qs[(m, "exact")].iloc[0]), float(qs[(m, c)].iloc[0])) for m in
             ("nrmse_median", "nrmse_force")}  # fmt: skip
        bits.append(
            f"`{c}` raises the nrmse_force of the {len(obs)} presets that never diverge by "
            f"{rise('nrmse_median', c)} in the median case and {rise('nrmse_force', c)} in "
            f"the worst, the torque-only estimate's from {q['nrmse_median'][0]:.3g} to "
            f"{q['nrmse_median'][1]:.3g} % (median case) and from "
            f"{q['nrmse_force'][0]:.3g} to {q['nrmse_force'][1]:.3g} % (worst)"
        )
    return "Torque classes against exact torques: " + "; ".join(bits) + "."


def _write_conditions(frames: RobustnessFrames, report: Report) -> None:
    summ = frames.summary
    report.csv("robustness-conditions-per-wheel", frames.per_wheel)
    report.table(
        "robustness-conditions",
        summ,
        caption="Each preset, the zero estimator and the torque-only estimate under each "
        "condition, max over wheels "
        "(t_settle s, chattering N, nrmse_force % of the force scale)",
    )
    for start, g in frames.start_errors.groupby("init", sort=False):
        notes = [f"{r.condition}: up to {r.error_max:.3g} rad/s" for r in g.itertuples()]
        how = (
            "the first two measured angles"
            if start == "finite-difference"
            else "the least-squares slope of the measured angle over 20 ms"
        )
        report.text(
            f"The start '{start}' takes x̂2(0) from {how}; its error |x̂2(0) − ω(0)| "
            "(eq. 13 asks FOSMO for less than λ1) with each sensor: " + "; ".join(notes) + "."
        )
    miss = [(r.condition, r.preset) for r in summ.itertuples() if r.n_diverged > 0]
    for metric in SUMMARY:
        report.figure(
            f"robustness-{metric.replace('_', '-')}",
            plots.bars(
                summ,
                group="condition",
                hue="preset",
                value=metric,
                ylabel=LABELS[metric],
                log_y=metric != "t_settle",
                missing=miss,
                title=f"{LABELS[metric].split(',')[0]} per condition",
            ),
            caption=f"{LABELS[metric]} per condition and preset (× = undefined: diverged)",
        )
    for n in [*frames.presets, *BASELINES]:
        line = preset_verdict(summ, n)
        if line:
            report.add_summary(line)


def preset_verdict(summ: pd.DataFrame, name: str) -> str | None:
    """One summary line: how a preset does in the baseline and where it fails to converge
    or diverges (None if the baseline did not run it)."""
    base = summ[summ["group"] == "baseline"].set_index("preset")
    if name not in base.index:
        return None
    b = base.loc[name]
    others = summ[(summ["preset"] == name) & (summ["group"] != "baseline")]
    div = others[others["n_diverged"] > 0]["condition"].tolist()
    unc = others[(others["n_unsettled"] > 0) & (others["n_diverged"] == 0)]["condition"].tolist()
    if b["n_diverged"] > 0:
        bits = ["diverges already in the baseline"]
    elif b["n_unsettled"] > 0:
        bits = ["does not settle in the baseline"]
    else:
        bits = [
            f"baseline t_settle {b['t_settle']:.3g} s, chattering {b['chattering']:.3g} N, "
            f"nrmse_force {b['nrmse_force']:.3g} %"
        ]
    if div:
        bits.append("diverges under " + ", ".join(div))
    if unc:
        bits.append("does not settle under " + ", ".join(unc))
    if not div and not unc and not (b["n_diverged"] or b["n_unsettled"]):
        bits.append(
            f"settles under every condition (t_settle up to {others['t_settle'].max():.3g} s)"
        )
    return f"`{name}`: " + "; ".join(bits) + "."


def _write_beta(beta: pd.DataFrame, report: Report) -> None:
    with report.section("Why the harder scenarios are hard for SOSMO"):
        report.text(
            "SOSMO keeps its sliding mode only while β exceeds the perturbation "
            "|Φ| = |f̂ − f − U·Fx + μ| ≈ r·|Fx|/J (condition (24); eq. 27; "
            "`smo.conditions.beta_margin`). Braking and accelerating hard need several "
            "times the β that the chicane needs; where β does not cover max|Φ| the "
            "estimate saturates at β/|U| (fx_covered_N) and the lane may run away."
        )
        report.table(
            "robustness-beta-vs-perturbation",
            beta,
            caption="Condition (24) for every SOSMO preset on every condition with its own "
            "ground truth (β, Φ rad/s²; fx_covered_N = β/|U|, fx_max_N = max|Fx|)",
        )


def _write_heatmap(h: HeatmapFrames, report: Report) -> None:
    hm, s = h.heatmap, h.cells
    where = Source.of(hm.scenario).label
    stem = f"robustness-heatmap-{hm.observer}-{hm.x}-{hm.y}"
    with report.section(f"{hm.observer.upper()} gain map: {hm.x} × {hm.y} on {where}"):
        src = f" from {hm.fixed_from}" if hm.fixed_from else ""
        report.text(
            f"{hm.n[0]} × {hm.n[1]} log-spaced settings ({h.fixed_text} fixed{src}), all four "
            "wheels each; hatched cells: a wheel never settled or diverged. A preset "
            "whose other gains differ from the map's says so in the legend."
        )
        report.csv(stem, s)
        bad = (s["n_unsettled"].to_numpy() > 0).reshape(hm.n[1], hm.n[0])
        for metric in hm.metrics:
            z = s[metric].to_numpy(float).reshape(hm.n[1], hm.n[0])
            report.figure(
                f"{stem}-{metric.replace('_', '-')}",
                plots.heatmap(
                    h.x,
                    h.y,
                    np.where(bad, np.nan, z),
                    xlabel=GAIN_LABELS.get(hm.x, hm.x),
                    ylabel=GAIN_LABELS.get(hm.y, hm.y),
                    zlabel=LABELS[metric],
                    title=f"{hm.observer.upper()} on {where}: {LABELS[metric].split(',')[0]}",
                    marks=h.marks,
                    log_z=metric != "t_settle",
                    invalid=bad,
                ),
                caption=f"{hm.observer.upper()} {hm.x} × {hm.y}: {LABELS[metric]}",
            )


def _write_montecarlo(mc: MonteCarloFrames, report: Report) -> None:
    spec = mc.montecarlo
    with report.section(f"Monte Carlo over {spec.n} vehicle variants ({spec.scenario})"):
        ranges = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in spec.variations.items())
        report.text(
            f"Uniform draws (seed {spec.seed}): {ranges} (mass kg, mu -, speed m/s), "
            "simulated at once by `models.simulate_batch`; each preset on each variant."
        )
        report.csv("robustness-montecarlo-variants", mc.variants)
        report.csv("robustness-montecarlo-per-wheel", mc.per_wheel)
        report.csv("robustness-montecarlo", mc.summary)
        report.table(
            "robustness-montecarlo-spreads",
            mc.spreads,
            caption="Spread over the variants: median, interquartile range and 5–95 % "
            "(t_settle s, chattering N, nrmse_force %; each the max over wheels); settled / "
            "diverged: share of variants",
        )
        for metric in SUMMARY:
            report.figure(
                f"robustness-montecarlo-{metric.replace('_', '-')}",
                plots.spreads(
                    mc.summary,
                    group="preset",
                    hue="preset",
                    value=metric,
                    ylabel=LABELS[metric],
                    log_y=metric != "t_settle",
                ),
                caption=f"Monte Carlo spread of {LABELS[metric]} per preset "
                "(box: IQR, line: median, whiskers: 5–95 %)",
            )
