"""Score presets with the v2 metrics on a few scenarios: the before/after table of issue 8.

Every preset runs from one start (``--init``, default ``smo.DEFAULT_COMPARISON_INIT``)
on the ideal encoder, each under its own scheme; per preset and scenario the table gives
``t_settle``, ``chattering`` and ``nrmse_force``, each the max over the four wheels
(``smo.metrics``; a wheel that never settles counts as the run length), with the zero
estimator (F̂ ≡ 0, ``smo.metrics.evaluate``) as the reference row.

    .venv/bin/python benchmarks/score_presets.py \\
        --group before=/tmp/main-report-before/presets/pareto-fosmo-knee.toml,... \\
        --group after=reports/main/presets/pareto-fosmo-knee.toml,...

Presets are names or files; the paper presets are always scored first (group "paper").
Not a benchmark of speed (``make bench`` runs ``bench_*.py`` only).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import pandas as pd

import models
import smo
from smo import presets as presets_mod
from smo.metrics import evaluate
from smo.runs import run_presets

SCENARIOS = ("chicane-60", "brake", "drive-cycle")
PAPER = ("paper-fosmo-60", "paper-fosmo-80", "paper-sosmo-60", "paper-sosmo-80")
METRICS = ("t_settle", "chattering", "nrmse_force")


def worst(m: pd.DataFrame) -> dict[str, float]:
    """Max over the wheels of :data:`METRICS` (NaN if a wheel's is undefined)."""
    out = {}
    for k in METRICS:
        v = m[k].to_numpy(float)
        out[k] = float(v.max()) if np.isfinite(v).all() else float("nan")
    out["settled"] = f"{int(m['settled'].sum())}/{len(m)}"
    out["diverged"] = int(m["diverged"].sum())
    return out


def score(groups: dict[str, list[str]], scenarios: tuple[str, ...], init: str) -> pd.DataFrame:
    """One row per group x preset x scenario (and the zero estimator per scenario)."""
    rows = []
    for scen in scenarios:
        traj = models.simulate(scen)
        z = evaluate(traj, np.zeros_like(traj.fx))
        rows.append(
            {"group": "reference", "preset": "zero estimator", "scenario": scen, **worst(z)}
        )
        for group, names in groups.items():
            for name in names:
                p = presets_mod.load(name)
                p = dataclasses.replace(p, name=f"{group}-{p.name}")
                m = run_presets(traj, [p], init=init).metrics
                rows.append(
                    {"group": group, "preset": name.split("/")[-1], "scenario": scen, **worst(m)}
                )
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame) -> str:
    """The table as Markdown, one row per group x preset, three columns per scenario."""
    scen = list(dict.fromkeys(df["scenario"]))
    head = "| group | preset | " + " | ".join(f"{s} t_settle / chatt. / nrmse" for s in scen)
    lines = [head + " |", "| --- | --- | " + " | ".join("---" for _ in scen) + " |"]
    for (group, preset), g in df.groupby(["group", "preset"], sort=False):
        cells = []
        for s in scen:
            r = g[g["scenario"] == s].iloc[0]
            if r["diverged"]:
                cells.append(f"diverges ({r['diverged']}/4 wheels)")
                continue
            cells.append(
                f"{r['t_settle']:.3g} s / {r['chattering']:.3g} N / {r['nrmse_force']:.3g} %"
            )
        lines.append(f"| {group} | {preset} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--group",
        action="append",
        default=[],
        metavar="LABEL=PRESET,...",
        help="a labelled group of presets (names or .toml files); repeat",
    )
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), metavar="A,B")
    ap.add_argument("--init", default=smo.DEFAULT_COMPARISON_INIT)
    ap.add_argument("--csv", default=None, help="also write the long table here")
    args = ap.parse_args(argv)
    groups = {"paper": list(PAPER)}
    for g in args.group:
        label, _, names = g.partition("=")
        groups[label] = [n for n in names.split(",") if n]
    df = score(groups, tuple(args.scenarios.split(",")), args.init)
    if args.csv:
        df.to_csv(args.csv, index=False)
    print(
        f"v2 metrics, init {args.init}, ideal encoder; each figure the max over the four "
        "wheels (t_settle = run length where a wheel never settles)\n"
    )
    print(markdown(df))
    return 0


if __name__ == "__main__":
    sys.exit(main())
