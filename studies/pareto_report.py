"""The report of ``kind = "pareto"``: :class:`~studies.pareto.ParetoFrames` into prose, CSV,
figures and presets (per estimator its front, trials and generalisation; then "The
estimators compared", the matched-t_settle table, the search against the random sweep)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import claims_report, plots
from . import estimators as est
from .claims import QS_LABEL, ZERO_LABEL
from .estimators_report import comparison_sentences, forms_sentence
from .pareto import ObserverFrames, ParetoFrames

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report


#: how the summary names each regime
REGIME_TEXT = {"driving": "Driving", "slip": "Slip control (ABS, TCS)"}
#: what each regime's fronts trade, in the report's words (tuning.regime)
OBJECTIVES_TEXT = {
    "driving": "t_settle = max(t_conv, longest recovery after a force event) [s] (a lane "
    "that never settles counts as the run length, an event not recovered as its whole "
    "interval), chattering = RMS of the force error above 10 Hz on the samples where the "
    "truth is quiet (after t_conv, away from force events and from the truth's own fast "
    "content) [N]; a diverged lane is the worst value, a case with under 1 s of quiet "
    "samples drops out of the chattering only. ",
    "slip": "the slip-control regime (ABS and traction control cycle the slip at 4–12 Hz: "
    "the truth is hardly ever quiet, so the v3 chattering is undefined, and no estimate "
    "holds the band between force events, so t_settle is the whole run for every one, "
    "the torque-only estimate included): nrmse_force = RMS of the force error from t_conv "
    "on [% of the force scale], fast_rms = RMS of the error's fast part e − LP(e) (1 − H "
    "of the 10 Hz Butterworth) from t_conv on [N]: the cycle content an estimate misses "
    "plus the ripple it adds; a diverged lane is the worst value. ",
}


def write(frames: ParetoFrames, report: Report) -> None:
    """Turn :class:`ParetoFrames` into the report's sections, CSV, figures and presets."""
    body = frames.study
    cases = frames.cases
    labels = ", ".join(o.result.label for o in frames.observers)
    if cases is not None and cases.train_suite is not None:
        where = f"the training suite '{cases.train_suite.name}' ({len(cases.train)} cases"
        where += f": {cases.train_suite.description})" if cases.train_suite.description else ")"
    else:
        where = ", ".join(frames.scenarios)
    test = ""
    if cases is not None and cases.test_suite is not None:
        test = (
            f" Every front point and exported preset is then scored on the test suite "
            f"'{cases.test_suite.name}' ({len(cases.test or {})} cases the search never saw: "
            f"{cases.test_suite.description})."
        )
    report.text(
        f"Estimators: {labels}. Budget: {body.trials} trials per estimator ({body.sampler}, "
        f"populations of {body.batch}, seed {body.seed}) on {where}; one gain set for "
        f"all cases and wheels; every trial, preset and sweep setting from the start "
        f"'{body.init}'. Objectives (metrics v3, both minimised, each the {body.aggregate} "
        f"over wheels and cases): {OBJECTIVES_TEXT[frames.regime.name]}"
        f"Feasible: nrmse_force ≤ {body.nrmse_max:g} % of the force scale on every wheel, "
        + ("every wheel settled, " if frames.regime.require_convergence else "")
        + "nothing diverged. The zero estimator (F̂ ≡ 0) and "
        f"the {QS_LABEL} F̂ = (Cm − T)/r̂ (no sensor, no gains, no lag: the estimate an "
        "engineer tries first, and the one an observer must beat to earn its place) are "
        "scored beside the presets." + test
    )
    if frames.comparison is not None and len(frames.observers) > 1:
        _write_comparison(frames, report)
    buys = []
    for o in frames.observers:
        with report.section(o.result.label.upper()):
            _write_observer(o, report)
        if len(o.compare):
            buys.extend(_buys(o.result.label, o.compare, o.config.objectives))
    if frames.matched is not None:
        _write_matched(frames, report)
    if frames.adaptive:
        with report.section("Adaptive-gain SOSMO against the fixed gains"):
            report.text(
                "The adaptive-gain super-twisting observer (Shtessel, Taleb & Plestan 2012, "
                "`smo.sosmo_adaptive`, `smo.sosmo_adaptive_implicit`) against fixed-gain "
                "SOSMO and FOSMO under the same scheme, on the same training cases, "
                "objectives and start (`studies.claims.adaptive_claims`)."
            )
            for c in frames.adaptive:
                report.text(f"- **{c.verdict.upper()}** — {c.paper}: {claims_report.detail(c)}")
                report.add_summary(f"{c.paper}: {c.verdict} ({claims_report.detail(c)}).")
            report.csv("pareto-adaptive-claims", claims_report.to_frame(frames.adaptive))
    with report.section("Search vs random sweep, and what the tuned presets buy"):
        report.table(
            "pareto-hypervolume",
            frames.hypervolume,
            caption="Hypervolume of the search's fronts vs random sweeps of the same budget, "
            "each over several seeds (objectives min-max normalised over every front, "
            "reference point (1.1, 1.1)); the search beats the sweep only when its mean "
            "lies above the sweep's min..max",
        )
        for _, r in frames.hypervolume.iterrows():
            if not r["verdict"]:
                continue
            report.add_summary(
                f"{str(r['estimator']).upper()}: over {r['seeds']} seeds the search "
                f"{r['verdict']} the random sweep (hypervolume {r['hv_search_mean']:.4g} "
                f"[{r['hv_search_min']:.4g}..{r['hv_search_max']:.4g}] vs "
                f"{r['hv_random_sweep_mean']:.4g} [{r['hv_random_sweep_min']:.4g}.."
                f"{r['hv_random_sweep_max']:.4g}])."
            )
        if buys:
            report.text("\n".join(f"- {b}" for b in buys))
            for b in buys:
                report.add_summary(b)


def _write_comparison(frames: ParetoFrames, report: Report) -> None:
    """The estimators on one figure, the side-by-side table and the sentences."""
    c = frames.comparison
    assert c is not None
    reg = frames.regime
    ox, oy = reg.objectives
    with report.section("The estimators compared"):
        notes = {}
        for o in frames.observers:
            if not len(o.result.front):
                notes[o.result.label] = "no feasible gain set"
        knees: dict[str, dict[str, tuple[float, float, bool]]] = {}
        for o in frames.observers:
            g = o.result.gap
            if g is None or not len(g) or "pick" not in g:
                continue
            k = g[g["pick"].astype(str).str.contains("knee", na=False)]
            if len(k):
                r = k.iloc[0]
                for which in ("train", "test"):
                    knees.setdefault(which, {})[o.result.label] = (
                        float(r[f"{ox}_{which}"]),
                        float(r[f"{oy}_{which}"]),
                        bool(r[f"feasible_{which}"]),
                    )
        panels = {
            "train": "training suite: feasible Pareto fronts",
            "test": "test suite: the training fronts' points feasible there",
        }
        bad = {
            o.result.label: est.best_infeasible(o.result.trials, reg.objectives)
            for o in frames.observers
            if not len(o.result.front)
        }
        refs = {}
        for which in c.fronts:
            qs = c.overview[c.overview["kind"] == QS_LABEL] if len(c.overview) else c.overview
            if len(qs) and f"{ox}_{which}" in qs:
                r = qs.iloc[0]
                x, y, nr = (float(r[f"{m}_{which}"]) for m in (ox, oy, "nrmse_force"))
                refs[panels[which]] = {QS_LABEL: (x, y, nr)}
        fig = plots.fronts(
            {panels[k]: v for k, v in c.fronts.items()},
            knees={panels[k]: v for k, v in knees.items()},
            notes=notes,
            infeasible={panels["train"]: bad},
            references=refs,
            title=f"{ox} vs {oy} of every tuned estimator (★ knee)"
            if reg.name != "driving"
            else "Convergence time vs chattering of every tuned estimator (★ knee)",
            objectives=reg.objectives,
            units=reg.units,
        )
        report.figure(
            "pareto-estimators",
            fig,
            caption=f"Every estimator's front ({ox} against {oy}) on the same axes: left, "
            "the training fronts "
            "(an estimator without a feasible gain set: its best infeasible trials, hollow); "
            "right, the same points scored on the test suite (only those that stay feasible "
            "there, non-dominated); the knee of each estimator starred",
        )
        cols = ["estimator", "preset", "kind"]
        for which in ("train", "test"):
            cols += [f"{m}_{which}" for m in est.FIGS] + [f"feasible_{which}"]
        report.table(
            "pareto-overview",
            c.overview,
            caption="The zero estimator, the torque-only estimate, the reference presets and "
            "the tuned picks of every "
            "estimator on the training and the test suite (worst case over wheels and cases "
            "under the study's aggregate; t_settle s, chattering N, nrmse_force % of the "
            "force scale; feasible: the study's constraints hold)",
            columns=[x for x in cols if x in c.overview.columns],
        )
        for which, dom in c.dominance.items():
            if len(dom):
                report.table(
                    f"pareto-dominance-{which}",
                    dom,
                    caption=f"Who has the least chattering at matched t_settle on the {which} "
                    "fronts (`studies.estimators.dominance`: each front's attainment curve, "
                    "the lowest wins; s and N)",
                )
        if c.winners is not None and len(c.winners):
            report.table(
                "pareto-test-cases",
                c.winners,
                caption="Per test case (worst wheel), each knee's figures and the best knee "
                "by each (sensor; model = the observer's r̂/r, Ĵ/J)",
                columns=["case", "sensor", "noise_mrad", "model"]
                + [x for x in c.winners.columns if x.startswith("best_")]
                + ["diverged"],
            )
        if c.split is not None and len(c.split):
            report.text(
                "How much of the chattering is discretisation and how much measurement: "
                "fixed gains (the paper preset and each scheme's knee) run under the Euler and "
                "the implicit scheme, with ideal angles and with a 2048-count encoder "
                "(quantisation only), on the test cases with their observer models "
                "(`studies.estimators.chattering_split`). Discretisation = what the implicit "
                "scheme removes under the encoder, measurement = what the encoder adds to "
                "the implicit scheme, the rest remains with ideal angles."
            )
            report.table(
                "pareto-chattering-split",
                c.split,
                caption="Fixed gains under both schemes and both sensors on the test "
                "cases (median and max over cases of the worst wheel)",
            )
            if c.shares is not None:
                report.table(
                    "pareto-chattering-shares",
                    c.shares,
                    caption="Shares of the chattering under Euler with the encoder "
                    "(median test case)",
                )
        if c.torque_only is not None and len(c.torque_only):
            report.table(
                "pareto-torque-only",
                c.torque_only,
                caption=f"Each knee against the {QS_LABEL} (Cm − T)/r̂ per case: on how many "
                "cases its nrmse_force (worst wheel) is lower, and the ratio knee / "
                f"{QS_LABEL} over the cases (median, worst, best; a diverged knee counts as "
                "∞). An observer works on a case only where it beats this estimate",
            )
            lines = torque_only_sentences(c.torque_only, _suite_names(frames))
            for i, line in enumerate(lines):
                line = f"{REGIME_TEXT[reg.name]}: {line[0].lower()}{line[1:]}"
                report.text(f"- {line}")
                report.add_summary(line, lead=i == 0)  # the held-out cases lead
        if c.forms is not None and len(c.forms):
            report.table(
                "pareto-forms",
                c.forms,
                caption="Each estimator in both forms: plain (the paper's) against "
                "feedforward (F̂ = F̂_qs + d̂), by its knee's ratio to the "
                f"{QS_LABEL} per case (median, worst) and the cases it beats it on",
            )
            for suite in ("test", "train"):
                line = forms_sentence(c.forms, suite)
                if line:
                    line = f"{REGIME_TEXT[reg.name]}: {line[0].lower()}{line[1:]}"
                    report.text(f"- {line}")
                    report.add_summary(line)
        sentences = comparison_sentences(c)
        text = "\n".join(f"- {line}" for line in sentences)
        if text:
            report.text(text)
        for line in sentences:
            report.add_summary(line)


def _suite_names(frames: ParetoFrames) -> dict[str, str]:
    """``{"train"|"test": "the test suite 'main-test'"}``."""
    cases = frames.cases
    out = {"train": "the training cases", "test": "the test cases"}
    if cases is not None:
        for which, suite in (("train", cases.train_suite), ("test", cases.test_suite)):
            if suite is not None:
                out[which] = (
                    f"the {'training' if which == 'train' else 'test'} suite '{suite.name}'"
                )
    return out


def torque_only_sentences(vs: pd.DataFrame, names: dict[str, str]) -> list[str]:
    """One sentence per suite (test first): which knees beat the torque-only estimate on
    how many cases, and by how much (median and worst ratio of nrmse_force)."""
    out = []
    for which in ("test", "train"):
        sub = vs[vs["suite"] == which]
        if not len(sub):
            continue
        parts = []
        for _, r in sub.sort_values(["beats", "median_ratio"], ascending=[False, True]).iterrows():
            parts.append(
                f"{str(r['estimator']).upper()} {int(r['beats'])} of {int(r['cases'])} "
                f"(ratio median {_ratio(r['median_ratio'])}, worst {_ratio(r['worst_ratio'])})"
            )
        any_beats = bool((sub["beats"] > 0).any())
        lead = (
            f"On {names[which]}, the knees that beat the {QS_LABEL} (Cm − T)/r̂ in "
            "nrmse_force, on how many cases: "
            if any_beats
            else f"On {names[which]}, no knee beats the {QS_LABEL} (Cm − T)/r̂ in "
            "nrmse_force on any case: "
        )
        out.append(lead + "; ".join(parts) + ".")
    return out


def _ratio(v: float) -> str:
    return "∞ (diverged)" if not np.isfinite(v) else f"{v:.2f}×"


def _write_observer(o: ObserverFrames, report: Report) -> None:
    res, space, cmp = o.result, o.space, o.compare
    label = res.label
    report.text(
        f"Search space: {space.describe()}; scheme {res.scheme}."
        + (" (cached result)" if res.cached else "")
    )
    if not len(res.front) and res.closest:
        report.text(f"No feasible trial, so no front and no presets: {res.closest}.")
    png = res.folder / "pareto.png"
    if png.is_file():
        report.image(
            f"figures/pareto-{label}.png",
            png,
            caption=f"{label.upper()}: {' vs '.join(o.config.objectives)} — trials, "
            "Pareto front, random sweep of the same budget, reference presets",
        )
    gpng = res.folder / "generalisation.png"
    if gpng.is_file():
        report.image(
            f"figures/generalisation-{label}.png",
            gpng,
            caption=f"{label.upper()}: every front point on the training suite against "
            "the test suite",
        )
    if res.gap is not None:
        report.csv(f"pareto-{label}-generalisation", res.gap)
    report.csv(f"pareto-{label}-trials", res.trials)
    front = res.front
    objectives = o.config.objectives
    shown = list(dict.fromkeys(["number", *space.names, *objectives, "nrmse_force"]))
    shown.append("n_unsettled")
    report.table(
        f"pareto-{label}-front",
        front,
        caption=f"{label.upper()} Pareto front ({len(front)} feasible, non-dominated trials"
        + (", 15 evenly spread shown, all in the CSV" if len(front) > 15 else "")
        + "; t_settle s, chattering and fast_rms N, nrmse_force % of the force scale)",
        columns=[c for c in shown if c in front.columns],
        md=front if len(front) <= 15 else _thin(front, 15),
    )
    if res.baseline is not None:
        report.csv(f"pareto-{label}-random-sweep", res.baseline)
    if len(cmp):
        per_case = [c for c in cmp.columns if "@" in c]
        report.table(
            f"pareto-{label}-presets",
            cmp,
            caption=f"{label.upper()}: reference presets, recommended presets and the zero "
            "estimator, on the training and the test cases (worst case over wheels and "
            "cases; t_settle s, chattering N, nrmse_force % of the force scale; per case "
            "in the CSV)",
            columns=[
                "preset",
                "kind",
                "suite",
                *space.names,
                *dict.fromkeys([*objectives, "t_settle", "nrmse_force", "n_unsettled", "feasible"]),
                *(per_case if len(per_case) <= 6 else []),
            ],
        )
    for path in res.presets.values():
        if path.is_file():
            report.copy(f"presets/{path.name}", path)
    if res.presets:
        report.text(
            "Recommended presets (in `presets/`; use with `smo-tune observe --preset "
            "PATH`): "
            + ", ".join(f"`{p.name}` ({k})" for k, p in res.presets.items())
            + f". *{o.config_regime.picks[0]}*: lowest {objectives[0]} on the front; "
            f"*{o.config_regime.picks[1]}*: lowest {objectives[1]}; *knee*: closest to the "
            "utopia point after normalising both objectives over the front."
        )


def _thin(front: pd.DataFrame, n: int) -> pd.DataFrame:
    idx = np.unique(np.linspace(0, len(front) - 1, n).round().astype(int))
    return front.iloc[idx]


def _write_matched(frames: ParetoFrames, report: Report) -> None:
    """The two fronts compared at matched convergence time (one line in the summary)."""
    c = frames.matched
    assert c is not None
    with report.section("SOSMO against FOSMO at matched convergence time"):
        report.text(
            "The paper's 'SOSMO reduces the chattering of FOSMO' compares the two at its own "
            "gains, with a τ it does not state. Here both tuned fronts (same scenarios, "
            "same objectives, same start) are compared at the same t_settle: each front's "
            "least chattering among its points with t_settle ≤ t (a step curve: settings "
            "between two trials were never run), at every t_settle of either front inside "
            "the range both reach (`studies.claims.matched_chattering`)."
        )
        report.text(f"- **{c.verdict.upper()}** — {c.paper}: {claims_report.detail(c)}")
        report.csv("pareto-claims", claims_report.to_frame([c]))
    report.add_summary(f"{c.paper}: {c.verdict} ({claims_report.detail(c)}).")


def _desc(r: Any, objectives: tuple[str, str] = ("t_settle", "chattering")) -> str:
    """``t_settle 0.1 s, chattering 2 N, nrmse_force 3 % (settles)``; under the slip
    regime (``objectives`` ``nrmse_force, fast_rms``) ``nrmse_force 20 %, fast_rms 500 N``
    (nothing settles there by definition)."""
    if objectives[0] == "nrmse_force":
        bad = f"diverged ({int(r['n_diverged'])} lanes)" if r["n_diverged"] else "undefined"
        nr, fast = (float(r[m]) for m in ("nrmse_force", "fast_rms"))
        return (
            f"nrmse_force {f'{nr:.3g} %' if np.isfinite(nr) else bad}, "
            f"fast_rms {f'{fast:.3g} N' if np.isfinite(fast) else bad}"
        )
    conv = (
        "settles"
        if r["n_unsettled"] == 0 and r["n_diverged"] == 0
        else (
            f"{int(r['n_unsettled'])} lanes never settle"
            + (f", {int(r['n_diverged'])} diverge" if r["n_diverged"] else "")
        )
    )

    # a diverged lane is the worst value (docs/metrics.md), not an undefined one
    missing = f"diverged ({int(r['n_diverged'])} lanes)" if r["n_diverged"] else "undefined"

    def num(v: float, unit: str) -> str:
        return f"{v:.3g} {unit}" if np.isfinite(v) else missing

    chat = num(r["chattering"], "N")
    keys = [k for k in getattr(r, "keys", lambda: [])() if str(k).startswith("t_settle@")]
    n_cases = sum(1 for k in keys if np.isfinite(float(r[k])))  # this row's suite's cases
    covered = r.get("chattering_cases") if hasattr(r, "get") else None
    shown = np.isfinite(r["chattering"])
    if shown and n_cases and covered is not None and np.isfinite(covered) and covered < n_cases:
        chat += f" (over the {int(covered)} of {n_cases} cases with a quiet second)"
    return (
        f"t_settle {num(r['t_settle'], 's')}, chattering {chat}, "
        f"nrmse_force {num(r['nrmse_force'], '%')} ({conv})"
    )


#: how a ratio of each objective reads (paper / knee >= 1, < 1)
_BETTER = {
    "t_settle": ("settles", "faster", "slower"),
    "chattering": ("chatters", "less", "more"),
    "nrmse_force": ("errs", "less", "more"),
    "fast_rms": ("has a fast error part", "smaller", "larger"),
}


def _buys(
    observer: str, cmp: pd.DataFrame, objectives: tuple[str, str] = ("t_settle", "chattering")
) -> list[str]:
    """Sentences with numbers: the knee preset against the best paper preset, and the zero
    estimator beside them (max over wheels and scenarios)."""
    out: list[str] = []
    test = cmp[cmp["suite"] == "test"] if "suite" in cmp else cmp.iloc[0:0]
    cmp = cmp[cmp["suite"] == "train"] if "suite" in cmp else cmp
    paper = cmp[cmp["kind"].isin(["paper", "reference"])]
    tuned = cmp[cmp["kind"].str.startswith("tuned")]
    zero = cmp[cmp["kind"] == ZERO_LABEL]
    qs = cmp[cmp["kind"] == QS_LABEL]
    if not len(paper) or not len(tuned):
        return out
    # the best paper preset: feasible first, then fastest
    p = paper.sort_values(["feasible", *objectives], ascending=[False, True, True]).iloc[0]
    knee = tuned[tuned["kind"] == "tuned (knee)"]
    k = knee.iloc[0] if len(knee) else tuned.iloc[0]
    gain = ""
    if all(np.isfinite(float(r[m])) and float(r[m]) > 0 for r in (k, p) for m in objectives):

        def rel(m: str) -> str:
            verb, less, more = _BETTER[m]
            r = float(p[m]) / float(k[m])
            return f"{verb} {r:.2g}× {less}" if r >= 1 else f"{verb} {1 / r:.2g}× {more}"

        gain = f" Against `{p['preset']}` the knee {rel(objectives[0])} and {rel(objectives[1])}."
    elif objectives[0] == "t_settle" and np.isfinite(float(k["t_settle"])):
        gain = f" Unlike `{p['preset']}`, the knee settles on every wheel and scenario."
    z = f"; {ZERO_LABEL}: {_desc(zero.iloc[0], objectives)}" if len(zero) else ""
    z += f"; {QS_LABEL}: {_desc(qs.iloc[0], objectives)}" if len(qs) else ""
    kt = test[test["preset"] == k["preset"]]
    on_test = f" On the test suite the knee has {_desc(kt.iloc[0], objectives)}." if len(kt) else ""
    out.append(
        f"{observer.upper()}: `{k['preset']}` ({k['kind']}): {_desc(k, objectives)}; best "
        f"reference preset `{p['preset']}`: {_desc(p, objectives)}{z} (training cases, worst "
        f"case over wheels and cases).{gain}{on_test}"
    )
    return out
