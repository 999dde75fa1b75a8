"""Presets against the torque-only estimate, case by case on a suite.

Each preset runs on every case of the suite as a study scores it (the case's sensor,
torque class and observer model; ``--init``, default ``ls-slope``), beside the
torque-only estimate ``(Cm - T)/r_hat`` (the preset ``quasi-static``). Per case the
ratio ``nrmse_force(preset) / nrmse_force(torque-only)``, each the worst wheel: below 1
the preset beats it there. Prints one row per case and preset and a summary per preset
(median, mean, worst ratio; cases won).

    .venv/bin/python benchmarks/against_torque_only.py --suite test-slip \\
        reports/main/presets/pareto-slip-enc-2048-sosmo-implicit-ff-knee.toml ...

Not a speed benchmark (``make bench`` runs ``bench_*.py`` only).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

from smo import presets as presets_mod
from smo.runs import run_presets
from tuning.suite_file import load as load_suite


def worst_nrmse(m: pd.DataFrame, name: str) -> float:
    """The worst wheel's nrmse_force of preset ``name`` (inf if a wheel diverged)."""
    r = m[m["preset"] == name]
    v = r["nrmse_force"].to_numpy(float)
    return float(v.max()) if np.isfinite(v).all() and not r["diverged"].any() else np.inf


def table(suite_name: str, names: list[str], init: str) -> pd.DataFrame:
    """One row per case and preset: its nrmse, the torque-only one's and their ratio."""
    suite = load_suite(suite_name)
    trajs = suite.trajectories()
    enc, tq, mm = suite.encoders(), suite.torques(), suite.mismatches()
    loaded = [presets_mod.load(n) for n in names]
    rows = []
    for case, traj in trajs.items():
        m = run_presets(
            traj, [*loaded, "quasi-static"], encoder=enc.get(case), torque=tq.get(case),
            mismatch=mm.get(case), init=init,
        ).metrics  # fmt: skip
        qs = worst_nrmse(m, "quasi-static")
        for p in loaded:
            nr = worst_nrmse(m, p.name)
            rows.append(
                {"case": case, "preset": p.name, "nrmse_force": nr, "torque_only": qs,
                 "ratio": nr / qs}
            )  # fmt: skip
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="+", help="preset names or files")
    ap.add_argument("--suite", required=True, help="a shipped suite or a suite file")
    ap.add_argument("--init", default="ls-slope", help="start of every preset")
    args = ap.parse_args(argv)
    t = table(args.suite, args.presets, args.init)
    pd.set_option("display.width", 200)
    print(t.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print()
    for name, g in t.groupby("preset", sort=False):
        r = g["ratio"].to_numpy(float)
        print(
            f"{name}: ratio to the torque-only estimate over {len(r)} cases of {args.suite}: "
            f"median {np.median(r):.3f}, mean {np.mean(r):.3f}, worst {np.max(r):.3f}, "
            f"beats it on {int(np.sum(r < 1))}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
