"""``kind = "pareto"``: one Optuna tuning study per observer on the paper's scenarios.

Each observer's study is ``tuning.search.tune`` (NSGA-II by default, paper presets
enqueued first, a random sweep of the same budget as the baseline, fastest / knee /
smoothest presets exported from the front). Its folder is cached under
``$SMO_TUNE_CACHE/studies/`` keyed by the study settings and the code of ``models``,
``smo`` and ``tuning``: a rerun reuses it, a change recomputes it (an interrupted run
continues from its journal). The report gets the Pareto plot, the fronts and trials as
CSV, the hypervolume against the random sweep, the recommended presets (copied into
``presets/``) and what they buy against the paper presets, per scenario.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.fileio import atomic_path, write_text

from .runner import cache_dir, code_hash
from .spec import Source

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report
    from .runner import Context
    from .spec import ParetoStudy, Spec

log = logging.getLogger("studies")

PICKS = ("fastest", "knee", "smoothest")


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
    """Hash of everything one observer's tuning result depends on."""
    fields = dataclasses.asdict(body)
    fields.pop("observers")
    fields.pop("baseline_presets")
    src = {
        "observer": observer,
        "study": spec.name,
        "fields": fields,
        "code": code_hash("models", "smo", "tuning"),
    }
    return hashlib.sha256(json.dumps(src, sort_keys=True, default=str).encode()).hexdigest()[:16]


def tune_observer(
    spec: Spec, body: ParetoStudy, observer: str, trajs: dict, ctx: Context
) -> ObserverResult:
    """Run (or reuse from cache) the tuning study of one observer."""
    import pandas as pd

    from tuning.study import StudyConfig
    from tuning.tune import tune

    folder = cache_dir() / "studies" / f"{spec.name}-{observer}-{cache_key(spec, body, observer)}"
    done = folder / "done.json"
    cached = done.is_file()
    if not cached:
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
        )
        out = tune(
            config,
            body.trials,
            folder,
            trajectories=trajs,
            baseline=body.random_sweep,
            progress=not ctx.quiet,
        )
        with atomic_path(folder / "trials-frame.csv") as tmp:
            out.trials.to_csv(tmp, index=False)
        write_text(
            done,
            json.dumps(
                {
                    "presets": {k: str(v.name) for k, v in out.presets.items()},
                    "hypervolume": out.hypervolume,
                    "seconds": out.result.seconds,
                },
                indent=2,
                default=str,
            )
            + "\n",
        )
    else:
        log.info("tuning %s: cached (%s)", observer, folder)
    info = json.loads(done.read_text())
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


def compare(res: ObserverResult, trajs: dict, body: ParetoStudy) -> pd.DataFrame:
    """The paper presets and the recommended presets, evaluated per scenario.

    Returns
    -------
    pandas.DataFrame
        One row per preset: ``preset, kind (paper|tuned), gains..., t_conv,
        chattering, nrmse, n_unconverged, n_diverged, feasible`` and per scenario
        ``t_conv@S, chattering@S, nrmse@S`` (``tuning.objective.Evaluator``).
    """
    import pandas as pd

    from smo import presets as presets_mod
    from tuning.objective import BIG, Evaluator
    from tuning.search import preset_params
    from tuning.space import SearchSpace

    space = SearchSpace.default(res.observer)
    first = next(iter(trajs.values()))
    names, kinds, rows = [], [], []
    wanted = [p for p in body.baseline_presets if f"-{res.observer}-" in p] or [
        p for p in presets_mod.names() if p.startswith(f"paper-{res.observer}-")
    ]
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
    ev = Evaluator(space, trajs, body.nrmse_max)(settings)
    ev.insert(0, "kind", kinds)
    ev.insert(0, "preset", names)
    ev["feasible"] = (ev["c_nrmse"] <= 0) & (ev["c_diverged"] <= 0) & (ev["c_converged"] <= 0)
    # tuning's finite stand-in for "undefined" (diverged / never converged) -> NaN here
    num = ev.select_dtypes("number").columns
    ev[num] = ev[num].mask(ev[num] >= BIG)
    return ev


def run(spec: Spec, report: Report, ctx: Context) -> None:
    """Build the Pareto study into ``report`` (see the module docstring)."""
    import warnings

    import optuna
    import pandas as pd

    from tuning.space import SearchSpace

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    body: ParetoStudy = spec.body  # type: ignore[assignment]
    trajs = {}
    for name in ctx.progress(body.scenarios, desc="ground truth", unit="scenario"):
        src = Source.of(name, dt=body.dt, t_end=body.t_end)
        trajs[src.label] = ctx.trajectory(src)
    report.text(
        f"Budget: {body.trials} trials per observer ({body.sampler}, populations of "
        f"{body.batch}, seed {body.seed}) on {', '.join(trajs)}; one gain set for "
        f"all scenarios and wheels. Objectives (both minimised): t_conv = max over wheels "
        f"and scenarios of the convergence time [s] (a lane that never converges counts as "
        f"the run length), chattering = mean RMS of the 10 Hz high-passed force estimate "
        f"[N]. Feasible: force NRMSE < {body.nrmse_max:g} % of mean Fz on every wheel, every "
        "wheel converged, nothing diverged."
    )
    hv_rows, buys = [], []
    for observer in body.observers:
        res = tune_observer(spec, body, observer, trajs, ctx)
        space = SearchSpace.default(observer)
        with report.section(f"{observer.upper()}"):
            report.text(
                f"Search space: {space.describe()}." + (" (cached result)" if res.cached else "")
            )
            png = res.folder / "pareto.png"
            if png.is_file():
                report.image(
                    f"figures/pareto-{observer}.png",
                    png,
                    caption=f"{observer.upper()}: convergence time vs chattering — trials, "
                    "Pareto front, random sweep of the same budget, paper presets",
                )
            report.csv(f"pareto-{observer}-trials", res.trials)
            shown = [
                c
                for c in ["number", *space.names, "t_conv", "chattering", "nrmse", "n_unconverged"]
                if c in res.front.columns
            ]
            report.table(
                f"pareto-{observer}-front",
                res.front,
                caption=f"{observer.upper()} Pareto front ({len(res.front)} feasible, "
                "non-dominated trials"
                + (", 15 evenly spread shown, all in the CSV" if len(res.front) > 15 else "")
                + "; t_conv s, chattering N, nrmse %)",
                columns=shown,
                md=res.front if len(res.front) <= 15 else _thin(res.front, 15),
            )
            if res.baseline is not None:
                report.csv(f"pareto-{observer}-random-sweep", res.baseline)
            hv = res.hypervolume or {}
            hv_rows.append(
                {
                    "observer": observer,
                    "trials": int(len(res.trials)),
                    "feasible_trials": int(res.trials["feasible"].astype(bool).sum()),
                    "front_size": int(hv.get("n_front_search", len(res.front))),
                    "hv_search": hv.get("hv_search", np.nan),
                    "hv_random_sweep": hv.get("hv_baseline", np.nan),
                    "random_front_size": hv.get("n_front_baseline", np.nan),
                }
            )
            cmp = compare(res, trajs, body)
            if len(cmp):
                scen_cols = [c for c in cmp.columns if "@" in c]
                report.table(
                    f"pareto-{observer}-presets",
                    cmp,
                    caption=f"{observer.upper()}: paper presets vs recommended presets on the "
                    "same scenarios (t_conv s, chattering N, nrmse %)",
                    columns=[
                        "preset",
                        "kind",
                        *space.names,
                        "t_conv",
                        "chattering",
                        "nrmse",
                        "n_unconverged",
                        "feasible",
                        *scen_cols,
                    ],
                )
                buys.extend(_buys(observer, cmp))
            for k, path in res.presets.items():
                if path.is_file():
                    report.copy(f"presets/{path.name}", path)
            if res.presets:
                report.text(
                    "Recommended presets (in `presets/`; use with `smo-tune observe --preset "
                    "PATH`): "
                    + ", ".join(f"`{p.name}` ({k})" for k, p in res.presets.items())
                    + ". *fastest*: lowest t_conv on the front; *smoothest*: lowest "
                    "chattering; *knee*: closest to the utopia point after normalising both "
                    "objectives over the front."
                )
    with report.section("Search vs random sweep, and what the tuned presets buy"):
        hvf = pd.DataFrame(hv_rows)
        report.table(
            "pareto-hypervolume",
            hvf,
            caption="Hypervolume of the search's front vs a random sweep of the same budget "
            "(objectives min-max normalised over both fronts, reference point (1.1, 1.1))",
        )
        for _, r in hvf.iterrows():
            better = r["hv_search"] > r["hv_random_sweep"]
            line = (
                f"{str(r['observer']).upper()}: the search's front "
                f"{'beats' if better else 'does not beat'} the random sweep "
                f"(hypervolume {r['hv_search']:.4g} vs {r['hv_random_sweep']:.4g})."
            )
            report.add_summary(line)
        if buys:
            report.text("\n".join(f"- {b}" for b in buys))
            for b in buys:
                report.add_summary(b)


def _thin(front: pd.DataFrame, n: int) -> pd.DataFrame:
    idx = np.unique(np.linspace(0, len(front) - 1, n).round().astype(int))
    return front.iloc[idx]


def _buys(observer: str, cmp: pd.DataFrame) -> list[str]:
    """Sentences with numbers: the knee preset against the best paper preset."""
    out = []
    paper = cmp[cmp["kind"] == "paper"]
    tuned = cmp[cmp["kind"].str.startswith("tuned")]
    if not len(paper) or not len(tuned):
        return out
    # the best paper preset: feasible first, then fastest
    p = paper.sort_values(["feasible", "t_conv", "chattering"], ascending=[False, True, True]).iloc[
        0
    ]
    knee = tuned[tuned["kind"] == "tuned (knee)"]
    k = knee.iloc[0] if len(knee) else tuned.iloc[0]

    def desc(r: Any) -> str:
        conv = (
            "converges"
            if r["n_unconverged"] == 0 and r["n_diverged"] == 0
            else (
                f"{int(r['n_unconverged'])} lanes never converge"
                + (f", {int(r['n_diverged'])} diverge" if r["n_diverged"] else "")
            )
        )

        def num(v: float, unit: str) -> str:
            return f"{v:.3g} {unit}" if np.isfinite(v) else "undefined"

        return (
            f"t_conv {num(r['t_conv'], 's')}, chattering {num(r['chattering'], 'N')}, "
            f"NRMSE {num(r['nrmse'], '%')} ({conv})"
        )

    gain = ""
    if all(
        np.isfinite(float(r[m])) and float(r[m]) > 0
        for r in (k, p)
        for m in ("t_conv", "chattering")
    ):

        def rel(paper: float, knee: float, less: str, more: str) -> str:
            r = paper / knee
            return f"{r:.2g}× {less}" if r >= 1 else f"{1 / r:.2g}× {more}"

        gain = (
            f" Against `{p['preset']}` the knee converges "
            f"{rel(p['t_conv'], k['t_conv'], 'faster', 'slower')} and chatters "
            f"{rel(p['chattering'], k['chattering'], 'less', 'more')}."
        )
    elif np.isfinite(float(k["t_conv"])):
        gain = f" Unlike `{p['preset']}`, the knee converges on every wheel and scenario."
    out.append(
        f"{observer.upper()}: `{k['preset']}` ({k['kind']}): {desc(k)}; best paper preset "
        f"`{p['preset']}`: {desc(p)} (max over wheels and scenarios).{gain}"
    )
    return out
