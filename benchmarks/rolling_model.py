"""What the rolling-resistance model costs or saves: every packaged preset, three models.

Per scenario of ``--scenarios`` (default the free-rolling ``straight-60``, the paper's
chicanes and the preset scores' ``brake`` and ``drive-cycle``) and per packaged preset
(``smo.presets``, the torque-only ``quasi-static`` among them; each from ``--init``,
default ``smo.DEFAULT_COMPARISON_INIT``, on the true angle, under its own scheme), the worst
wheel's ``nrmse_force`` [%] (``smo.metrics``; ``div`` where a wheel diverges) in three
set-ups:

- ``body``: rolling resistance on the chassis (``rolling_resistance_on="body"``), the
  wheel carries no moment and the observers' model has none;
- ``wheel-unmodelled``: the moment on the wheel (the default), the observers' model
  without it (``Mismatch(rolling=0)``);
- ``wheel-modelled``: the moment on the wheel, the observers' nominal moment at the
  static load (``smo.wheel_model``, ``Mismatch(rolling=1)``).

Then, per scenario, what stays unmodelled of the moment in ``wheel-modelled``: the load
transfer ``f_rr (Fz - Fz_static)`` [N], its largest value and RMS over the wheels and
samples.

    .venv/bin/python benchmarks/rolling_model.py [--scenarios a,b] [--csv out.csv]

Not a benchmark of speed (``make bench`` runs ``bench_*.py`` only).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

import models
import smo
from smo import presets as presets_mod
from smo.runs import run_presets

SCENARIOS = ("straight-60", "chicane-60", "chicane-80", "brake", "drive-cycle")
#: label -> (where the plant puts rolling resistance, the model's factor k_rr)
SETUPS = {
    "body": ("body", 1.0),
    "wheel-unmodelled": ("wheel", 0.0),
    "wheel-modelled": ("wheel", 1.0),
}


def score(scenarios: tuple[str, ...], init: str) -> pd.DataFrame:
    """One row per scenario x set-up x preset: the worst wheel's ``nrmse_force``."""
    names = presets_mod.names()
    rows = []
    for scen in scenarios:
        for label, (on, k_rr) in SETUPS.items():
            traj = models.simulate(scen, rolling_resistance_on=on)
            m = run_presets(traj, names, init=init, mismatch={"rolling": k_rr}).metrics
            for name, g in m.groupby("preset", sort=False):
                v = g["nrmse_force"].to_numpy(float)
                worst = float(v.max()) if not g["diverged"].any() else np.inf
                rows.append({"scenario": scen, "setup": label, "preset": name, "nrmse": worst})
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame) -> str:
    """Presets as rows; per scenario the three set-ups as ``body / unmodelled / modelled``."""
    scen = list(dict.fromkeys(df["scenario"]))
    head = "| preset | " + " | ".join(scen) + " |"
    lines = [head, "| --- |" + " --- |" * len(scen)]
    for preset, g in df.groupby("preset", sort=False):
        cells = []
        for s in scen:
            v = [g[(g["scenario"] == s) & (g["setup"] == k)]["nrmse"].iloc[0] for k in SETUPS]
            cells.append(" / ".join("div" if not np.isfinite(x) else f"{x:.3g}" for x in v))
        lines.append(f"| {preset} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def transfer(scenarios: tuple[str, ...]) -> str:
    """The load transfer's rolling force ``f_rr (Fz - Fz_static)`` per scenario, Markdown."""
    lines = ["| scenario | max abs [N] | RMS [N] |", "| --- | --- | --- |"]
    for scen in scenarios:
        tr = models.simulate(scen)
        d = tr.meta["car"]["rolling_resistance"] * (tr.fz - np.asarray(tr.meta["static_fz"]))
        lines.append(f"| {scen} | {np.abs(d).max():.2g} | {np.sqrt(np.mean(d**2)):.2g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), metavar="A,B")
    ap.add_argument("--init", default=smo.DEFAULT_COMPARISON_INIT)
    ap.add_argument("--csv", default=None, help="also write the long table here")
    args = ap.parse_args(argv)
    df = score(tuple(args.scenarios.split(",")), args.init)
    if args.csv:
        df.to_csv(args.csv, index=False)
    print(
        f"nrmse_force [%], the worst wheel; init {args.init}, true angle; each cell "
        f"{' / '.join(SETUPS)}\n"
    )
    print(markdown(df))
    print("\nf_rr (Fz - Fz_static), the rolling moment's part the model leaves out\n")
    print(transfer(tuple(args.scenarios.split(","))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
