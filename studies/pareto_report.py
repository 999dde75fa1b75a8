"""The report of ``kind = "pareto"``: :class:`~studies.pareto.ParetoFrames` into prose, CSV,
figures and presets (per estimator its front, trials and generalisation; then "The
estimators compared", the matched-t_settle table, the search against the random sweep)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import claims_report, plots
from . import estimators as est
from .claims import ZERO_LABEL
from .estimators_report import comparison_sentences
from .pareto import ObserverFrames, ParetoFrames

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report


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
        "over wheels and cases): t_settle = max(t_conv, longest recovery after a "
        "force event) [s] (a lane that never settles counts as the run length, an event "
        "not recovered as its whole interval), chattering = RMS of the force error above "
        "10 Hz on the samples where the truth is quiet (after t_conv, away from force "
        "events and from the truth's own fast content) [N]; a diverged lane is the worst "
        "value, a case with under 1 s of quiet samples drops out of the chattering only. "
        "Feasible: nrmse_force ≤ {body.nrmse_max:g} % of the force scale on "
        "every wheel, every wheel settled, nothing diverged. The zero estimator (F̂ ≡ 0) is "
        "scored beside the presets." + test
    )
    if frames.comparison is not None and len(frames.observers) > 1:
        _write_comparison(frames, report)
    buys = []
    for o in frames.observers:
        with report.section(o.result.label.upper()):
            _write_observer(o, report)
        if len(o.compare):
            buys.extend(_buys(o.result.label, o.compare))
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
                        float(r[f"t_settle_{which}"]),
                        float(r[f"chattering_{which}"]),
                        bool(r[f"feasible_{which}"]),
                    )
        panels = {
            "train": "training suite: feasible Pareto fronts",
            "test": "test suite: the training fronts' points feasible there",
        }
        bad = {
            o.result.label: est.best_infeasible(o.result.trials)
            for o in frames.observers
            if not len(o.result.front)
        }
        fig = plots.fronts(
            {panels[k]: v for k, v in c.fronts.items()},
            knees={panels[k]: v for k, v in knees.items()},
            notes=notes,
            infeasible={panels["train"]: bad},
            title="Convergence time vs chattering of every tuned estimator (★ knee)",
        )
        report.figure(
            "pareto-estimators",
            fig,
            caption="Every estimator's front on the same axes: left, the training fronts "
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
            caption="The zero estimator, the reference presets and the tuned picks of every "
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
        sentences = comparison_sentences(c)
        text = "\n".join(f"- {x}" for x in sentences)
        if text:
            report.text(text)
        for x in sentences:
            report.add_summary(x)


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
            caption=f"{label.upper()}: convergence time vs chattering — trials, "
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
    shown = ["number", *space.names, "t_settle", "chattering", "nrmse_force", "n_unsettled"]
    report.table(
        f"pareto-{label}-front",
        front,
        caption=f"{label.upper()} Pareto front ({len(front)} feasible, non-dominated trials"
        + (", 15 evenly spread shown, all in the CSV" if len(front) > 15 else "")
        + "; t_settle s, chattering N, nrmse_force % of the force scale)",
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
                *("t_settle", "chattering", "nrmse_force", "n_unsettled", "feasible"),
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
            + ". *fastest*: lowest t_settle on the front; *smoothest*: lowest "
            "chattering; *knee*: closest to the utopia point after normalising both "
            "objectives over the front."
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


def _desc(r: Any) -> str:
    """``t_settle 0.1 s, chattering 2 N, nrmse_force 3 % (settles)``."""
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


def _buys(observer: str, cmp: pd.DataFrame) -> list[str]:
    """Sentences with numbers: the knee preset against the best paper preset, and the zero
    estimator beside them (max over wheels and scenarios)."""
    out: list[str] = []
    test = cmp[cmp["suite"] == "test"] if "suite" in cmp else cmp.iloc[0:0]
    cmp = cmp[cmp["suite"] == "train"] if "suite" in cmp else cmp
    paper = cmp[cmp["kind"].isin(["paper", "reference"])]
    tuned = cmp[cmp["kind"].str.startswith("tuned")]
    zero = cmp[cmp["kind"] == ZERO_LABEL]
    if not len(paper) or not len(tuned):
        return out
    # the best paper preset: feasible first, then fastest
    p = paper.sort_values(
        ["feasible", "t_settle", "chattering"], ascending=[False, True, True]
    ).iloc[0]
    knee = tuned[tuned["kind"] == "tuned (knee)"]
    k = knee.iloc[0] if len(knee) else tuned.iloc[0]
    gain = ""
    if all(
        np.isfinite(float(r[m])) and float(r[m]) > 0
        for r in (k, p)
        for m in ("t_settle", "chattering")
    ):

        def rel(paper: float, knee: float, less: str, more: str) -> str:
            r = paper / knee
            return f"{r:.2g}× {less}" if r >= 1 else f"{1 / r:.2g}× {more}"

        gain = (
            f" Against `{p['preset']}` the knee settles "
            f"{rel(p['t_settle'], k['t_settle'], 'faster', 'slower')} and chatters "
            f"{rel(p['chattering'], k['chattering'], 'less', 'more')}."
        )
    elif np.isfinite(float(k["t_settle"])):
        gain = f" Unlike `{p['preset']}`, the knee settles on every wheel and scenario."
    z = f"; {ZERO_LABEL}: {_desc(zero.iloc[0])}" if len(zero) else ""
    kt = test[test["preset"] == k["preset"]]
    on_test = f" On the test suite the knee has {_desc(kt.iloc[0])}." if len(kt) else ""
    out.append(
        f"{observer.upper()}: `{k['preset']}` ({k['kind']}): {_desc(k)}; best reference "
        f"preset `{p['preset']}`: {_desc(p)}{z} (training cases, worst case over wheels "
        f"and cases).{gain}{on_test}"
    )
    return out
