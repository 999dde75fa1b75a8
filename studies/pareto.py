"""``kind = "pareto"``: one Optuna tuning study per observer on the paper's scenarios.

Each observer's study is ``tuning.tune.tune`` (metrics v2 objectives ``t_settle`` and
``chattering``, max over wheels and scenarios; NSGA-II by default, paper presets
enqueued first, a random sweep of the same budget as the baseline, fastest / knee /
smoothest presets exported from the front), every trial of both observers from one start
(``init``, default ``smo.DEFAULT_COMPARISON_INIT``). Its folder is cached under
``$SMO_TUNE_CACHE/studies/`` keyed by the study settings and the code of ``models``,
``smo`` and ``tuning``: a rerun reuses it, a change recomputes it (an interrupted run
continues from its journal). The report gets the Pareto plot, the fronts and trials as
CSV, the hypervolume against the random sweep, the recommended presets (copied into
``presets/``), what they buy against the paper presets and the zero estimator (F̂ ≡ 0,
``tuning.objective.zero_estimator``), per scenario, and the claim "SOSMO reduces the
chattering of FOSMO" at matched convergence time on the two fronts
(:func:`studies.claims.matched_chattering`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.fileio import atomic_path, write_text
from models.trajectory import Trajectory
from smo import presets as presets_mod
from tuning.objective import BIG, Evaluator, feasible, zero_estimator
from tuning.search import paper_presets, preset_params
from tuning.space import SearchSpace
from tuning.study import StudyConfig
from tuning.tune import tune

from . import cache
from . import claims as claims_mod
from .claims import ZERO_LABEL, Claim
from .schema import ParetoStudy, Source, Spec

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report
    from .runner import Context

log = logging.getLogger("studies")

PICKS = ("fastest", "knee", "smoothest")
#: the packages whose code a tuning result depends on (part of its cache key)
CODE = ("models", "smo", "tuning")


@dataclasses.dataclass
class ObserverResult:
    """One observer's tuning outputs, as read back from its cache folder."""

    observer: str
    folder: Path
    trials: pd.DataFrame
    front: pd.DataFrame
    baseline: pd.DataFrame | None
    hypervolume: dict[str, Any]
    presets: dict[str, Path]
    cached: bool


def cache_key(spec: Spec, body: ParetoStudy, observer: str) -> str:
    """Hash of everything one observer's tuning result depends on: the observer, the
    study's name and settings (not its observer list or baseline presets) and the code
    of :data:`CODE`."""
    fields = dataclasses.asdict(body)
    fields.pop("observers")
    fields.pop("baseline_presets")
    return cache.key(
        {
            "observer": observer,
            "study": spec.name,
            "fields": fields,
            "code": cache.code_hash(*CODE),
        }
    )


def tune_observer(
    spec: Spec, body: ParetoStudy, observer: str, trajs: dict[str, Trajectory], ctx: Context
) -> ObserverResult:
    """Run (or reuse from cache) the tuning study of one observer."""
    key = cache_key(spec, body, observer)
    folder = cache.folder("studies", f"{spec.name}-{observer}-{key}")
    cached = (folder / "done.json").is_file()
    if cached:
        log.info("tuning %s: cached (%s)", observer, folder)
    else:
        _tune(spec, body, observer, trajs, folder, progress=not ctx.quiet)
    return read_result(folder, observer, cached=cached)


def _tune(
    spec: Spec,
    body: ParetoStudy,
    observer: str,
    trajs: dict[str, Trajectory],
    folder: Path,
    *,
    progress: bool,
) -> None:
    """``tuning.tune.tune`` into ``folder``, then its trials frame and ``done.json``."""
    log.info(
        "tuning %s: %d trials on %s (batch %d, %s) -> %s",
        observer,
        body.trials,
        ", ".join(body.scenarios),
        body.batch,
        body.sampler,
        folder,
    )
    config = StudyConfig(
        observer=observer,
        scenarios=tuple(trajs),
        sampler=body.sampler,
        seed=body.seed,
        nrmse_limit=body.nrmse_max,
        batch=body.batch,
        study_name=f"{spec.name}-{observer}",
        init=body.init,
    )
    out = tune(
        config,
        body.trials,
        folder,
        trajectories=trajs,
        baseline=body.random_sweep,
        seeds=body.seeds,
        progress=progress,
    )
    with atomic_path(folder / "trials-frame.csv") as tmp:
        out.trials.to_csv(tmp, index=False)
    done = {
        "presets": {k: str(v.name) for k, v in out.presets.items()},
        "hypervolume": out.hypervolume,
        "seconds": out.result.seconds,
    }
    write_text(folder / "done.json", json.dumps(done, indent=2, default=str) + "\n")


def read_result(folder: Path, observer: str, *, cached: bool) -> ObserverResult:
    """An observer's tuning outputs from its (finished) folder."""
    import pandas as pd

    info = json.loads((folder / "done.json").read_text())
    trials = pd.read_csv(
        folder / "trials-frame.csv", keep_default_na=False, na_values=["", "nan", "NaN"]
    )
    trials["preset"] = trials["preset"].astype(str).replace("nan", "")
    front = (
        pd.read_csv(folder / "pareto.csv")
        if (folder / "pareto.csv").is_file()
        else trials.iloc[0:0]
    )
    base = pd.read_csv(folder / "baseline.csv") if (folder / "baseline.csv").is_file() else None
    presets = {k: folder / "presets" / v for k, v in info["presets"].items()}
    return ObserverResult(
        observer, folder, trials, front, base, info["hypervolume"], presets, cached
    )


def compare(res: ObserverResult, trajs: dict[str, Trajectory], body: ParetoStudy) -> pd.DataFrame:
    """The paper presets, the recommended presets and the zero estimator, evaluated per
    scenario from the study's ``init``, like the trials.

    Returns
    -------
    pandas.DataFrame
        One row per preset: ``preset, kind (paper|tuned (pick)|zero estimator),
        gains..., t_settle, chattering, nrmse_force, n_unsettled, n_diverged, feasible``
        and per scenario ``t_settle@S, chattering@S, nrmse_force@S``
        (``tuning.objective.Evaluator``; the zero estimator from
        ``tuning.objective.zero_estimator``, no gains). Undefined values are NaN.
    """
    import pandas as pd

    space = SearchSpace.default(res.observer)
    first = next(iter(trajs.values()))
    names, kinds, rows = [], [], []
    wanted = [p for p in body.baseline_presets if f"-{res.observer}-" in p] or paper_presets(
        res.observer
    )
    for p in wanted:
        names.append(p)
        kinds.append("paper")
        rows.append(preset_params(space, presets_mod.load(p), first))
    for k in PICKS:
        if k in res.presets and res.presets[k].is_file():
            names.append(res.presets[k].stem)
            kinds.append(f"tuned ({k})")
            rows.append(preset_params(space, presets_mod.load(res.presets[k]), first))
    if not rows:
        return pd.DataFrame()
    settings = pd.DataFrame(rows)[space.names]
    ev = Evaluator(space, trajs, body.nrmse_max, init=body.init)(settings)
    ev.insert(0, "kind", kinds)
    ev.insert(0, "preset", names)
    zero = zero_estimator(trajs, body.nrmse_max).drop(columns="feasible")
    zero.insert(0, "kind", ZERO_LABEL)
    zero.insert(0, "preset", ZERO_LABEL)
    ev = pd.concat([ev, zero], ignore_index=True)
    ev["feasible"] = feasible(ev)
    # tuning's finite stand-in for "undefined" (diverged / never converged) -> NaN here
    num = ev.select_dtypes("number").columns
    ev[num] = ev[num].mask(ev[num] >= BIG)
    return ev


@dataclasses.dataclass
class ObserverFrames:
    """One observer's part of the report: its tuning result and the preset comparison."""

    result: ObserverResult
    space: SearchSpace
    compare: pd.DataFrame


@dataclasses.dataclass
class ParetoFrames:
    """The Pareto study's results, one frame per table or figure of the report.

    Attributes
    ----------
    study : ParetoStudy
    scenarios : list of str
        Labels of the tuning scenarios.
    observers : list of ObserverFrames
        In the study's order.
    hypervolume : pandas.DataFrame
        One row per observer: trials, feasible trials, front sizes and the hypervolume of
        the search's front against the random sweep's.
    matched : Claim or None
        "SOSMO reduces the chattering of FOSMO" at matched convergence time on the two
        fronts (None unless both observers were tuned).
    """

    study: ParetoStudy
    scenarios: list[str]
    observers: list[ObserverFrames]
    hypervolume: pd.DataFrame
    matched: Claim | None = None


def hypervolume_row(res: ObserverResult) -> dict[str, Any]:
    """Trials, feasible trials, front sizes and hypervolumes of one observer's search."""
    hv = res.hypervolume or {}
    search, sweep = hv.get("search", {}), hv.get("sweep", {})
    return {
        "observer": res.observer,
        "trials": int(len(res.trials)),  # over every search seed
        "feasible_trials": int(res.trials["feasible"].astype(bool).sum()),
        "front_size": int(len(res.front)),
        "seeds": len(hv.get("hv_search", [])),
        "hv_search_mean": search.get("mean", np.nan),
        "hv_search_min": search.get("min", np.nan),
        "hv_search_max": search.get("max", np.nan),
        "hv_random_sweep_mean": sweep.get("mean", np.nan),
        "hv_random_sweep_min": sweep.get("min", np.nan),
        "hv_random_sweep_max": sweep.get("max", np.nan),
        "verdict": hv.get("verdict", ""),
    }


def compute(spec: Spec, ctx: Context) -> ParetoFrames:
    """Tune (or reuse) each observer and compare its picks with the paper presets."""
    import warnings

    import optuna
    import pandas as pd

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    body = spec.body
    assert isinstance(body, ParetoStudy)
    trajs = {}
    for name in ctx.progress(body.scenarios, desc="ground truth", unit="scenario"):
        src = Source.of(name, dt=body.dt, t_end=body.t_end)
        trajs[src.label] = ctx.trajectory(src)
    observers = []
    for observer in body.observers:
        res = tune_observer(spec, body, observer, trajs, ctx)
        observers.append(
            ObserverFrames(res, SearchSpace.default(observer), compare(res, trajs, body))
        )
    hv = pd.DataFrame([hypervolume_row(o.result) for o in observers])
    fronts = {o.result.observer: o.result.front for o in observers}
    matched = None
    if {"fosmo", "sosmo"} <= set(fronts):
        matched = claims_mod.matched_chattering(fronts, ", ".join(trajs), init=body.init)
    return ParetoFrames(body, list(trajs), observers, hv, matched)


def write(frames: ParetoFrames, report: Report) -> None:
    """Turn :class:`ParetoFrames` into the report's sections, CSV, figures and presets."""
    body = frames.study
    report.text(
        f"Budget: {body.trials} trials per observer ({body.sampler}, populations of "
        f"{body.batch}, seed {body.seed}) on {', '.join(frames.scenarios)}; one gain set for "
        f"all scenarios and wheels; every trial, preset and sweep setting of both observers "
        f"from the start '{body.init}'. Objectives (metrics v2, both minimised, each the "
        "max over wheels and scenarios): t_settle = max(t_conv, longest recovery after a "
        "force event) [s] (a lane that never settles counts as the run length, an event "
        "not recovered as its whole interval), chattering = RMS of the force error above "
        f"10 Hz [N]. Feasible: nrmse_force ≤ {body.nrmse_max:g} % of the force scale on "
        "every wheel, every wheel settled, nothing diverged. The zero estimator (F̂ ≡ 0) is "
        "scored beside the presets."
    )
    buys = []
    for o in frames.observers:
        with report.section(f"{o.result.observer.upper()}"):
            _write_observer(o, report)
        if len(o.compare):
            buys.extend(_buys(o.result.observer, o.compare))
    if frames.matched is not None:
        _write_matched(frames, report)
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
                f"{str(r['observer']).upper()}: over {r['seeds']} seeds the search "
                f"{r['verdict']} the random sweep (hypervolume {r['hv_search_mean']:.4g} "
                f"[{r['hv_search_min']:.4g}..{r['hv_search_max']:.4g}] vs "
                f"{r['hv_random_sweep_mean']:.4g} [{r['hv_random_sweep_min']:.4g}.."
                f"{r['hv_random_sweep_max']:.4g}])."
            )
        if buys:
            report.text("\n".join(f"- {b}" for b in buys))
            for b in buys:
                report.add_summary(b)


def _write_observer(o: ObserverFrames, report: Report) -> None:
    res, space, cmp = o.result, o.space, o.compare
    observer = res.observer
    report.text(f"Search space: {space.describe()}." + (" (cached result)" if res.cached else ""))
    png = res.folder / "pareto.png"
    if png.is_file():
        report.image(
            f"figures/pareto-{observer}.png",
            png,
            caption=f"{observer.upper()}: convergence time vs chattering — trials, "
            "Pareto front, random sweep of the same budget, paper presets",
        )
    report.csv(f"pareto-{observer}-trials", res.trials)
    front = res.front
    shown = ["number", *space.names, "t_settle", "chattering", "nrmse_force", "n_unsettled"]
    report.table(
        f"pareto-{observer}-front",
        front,
        caption=f"{observer.upper()} Pareto front ({len(front)} feasible, non-dominated trials"
        + (", 15 evenly spread shown, all in the CSV" if len(front) > 15 else "")
        + "; t_settle s, chattering N, nrmse_force % of the force scale)",
        columns=[c for c in shown if c in front.columns],
        md=front if len(front) <= 15 else _thin(front, 15),
    )
    if res.baseline is not None:
        report.csv(f"pareto-{observer}-random-sweep", res.baseline)
    if len(cmp):
        report.table(
            f"pareto-{observer}-presets",
            cmp,
            caption=f"{observer.upper()}: paper presets, recommended presets and the zero "
            "estimator on the same scenarios, max over wheels and scenarios (t_settle s, "
            "chattering N, nrmse_force % of the force scale)",
            columns=[
                "preset",
                "kind",
                *space.names,
                *("t_settle", "chattering", "nrmse_force", "n_unsettled", "feasible"),
                *(c for c in cmp.columns if "@" in c),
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
        report.text(f"- **{c.verdict.upper()}** — {c.paper}: {c.detail}")
        report.csv("pareto-claims", claims_mod.to_frame([c]))
    report.add_summary(f"{c.paper}: {c.verdict} ({c.detail}).")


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

    def num(v: float, unit: str) -> str:
        return f"{v:.3g} {unit}" if np.isfinite(v) else "undefined"

    return (
        f"t_settle {num(r['t_settle'], 's')}, chattering {num(r['chattering'], 'N')}, "
        f"nrmse_force {num(r['nrmse_force'], '%')} ({conv})"
    )


def _buys(observer: str, cmp: pd.DataFrame) -> list[str]:
    """Sentences with numbers: the knee preset against the best paper preset, and the zero
    estimator beside them (max over wheels and scenarios)."""
    out: list[str] = []
    paper = cmp[cmp["kind"] == "paper"]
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
    out.append(
        f"{observer.upper()}: `{k['preset']}` ({k['kind']}): {_desc(k)}; best paper preset "
        f"`{p['preset']}`: {_desc(p)}{z} (max over wheels and scenarios).{gain}"
    )
    return out
