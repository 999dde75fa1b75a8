"""Per-case t_settle and force NRMSE of presets on a suite, with the ceiling each used.

Each preset runs on every case of the suite as the tuning scores it (the case's sensor,
observer r/J model and torque class; the preset's init and scheme); per case the worst
wheel's ``t_settle`` (``settled`` false: the lane never settled) and ``nrmse_force``,
and for an adaptive preset the largest ceiling it ran with (``alpha_max`` /
``lambda1_max``: the preset's own, or from physics for the case's car, smo.ceilings)::

    .venv/bin/python benchmarks/knee_per_case.py --suite main-test OUT/presets/*-knee.toml
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

import smo
from smo import presets
from smo.ceilings import CEILING_FIELDS
from tuning.suite_file import load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="+", help="preset names or .toml files")
    ap.add_argument("--suite", default="main-test")
    args = ap.parse_args()
    suite = load(args.suite)
    trajs = suite.trajectories()
    rows = []
    for name in args.presets:
        p = presets.load(name)
        for c in suite:
            tr = trajs[c.label]
            res = smo.observe(
                tr,
                p.gains_for(tr),
                encoder=c.encoder,
                torque=c.torque,
                mismatch=c.mismatch,
                init=p.init,
                scheme=p.scheme,
            )
            m = res.metrics
            top = CEILING_FIELDS.get(res.gains.kind)
            rows.append(
                {
                    "preset": p.name,
                    "case": c.label,
                    "t_settle_s": float(m["t_settle"].max()),
                    "settled": bool(m["settled"].all()),
                    "nrmse_pct": float(m["nrmse_force"].max()),
                    "ceiling": float(np.max(getattr(res.gains, top))) if top else np.nan,
                }
            )
    pd.set_option("display.width", 200)
    print(pd.DataFrame(rows).to_string(index=False, float_format=lambda v: f"{v:.4g}"))


if __name__ == "__main__":
    main()
