"""The torque-only estimate on the slip-control scenarios, and how much the wheel moves.

Per scenario (``abs-*``, ``tcs-ice``): the torque-only (quasi-static) estimate
``F_qs = (Cm - T - M_rr_hat) / r`` (``smo.quasi_static``; the true ``r``) scored with
``smo.metrics.evaluate`` (the worst wheel's ``nrmse_force``, ``t_settle`` and
``chattering``, and the zero estimator's ``nrmse_force`` for scale), the RMS of
``J domega/dt / r`` over the force's, and the ABS cycles per second of each wheel (the
meta's dump instants over its active time).

    .venv/bin/python benchmarks/slip_baseline.py [SCENARIO ...]

Not a benchmark of speed (``make bench`` runs ``bench_*.py`` only).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import models  # noqa: E402
from smo.metrics import evaluate  # noqa: E402
from smo.quasi_static import quasi_static  # noqa: E402

SCENARIOS = ("abs-dry", "abs-wet", "abs-mu-jump", "abs-split", "tcs-ice")


def row(name: str) -> dict[str, object]:
    """The figures of one scenario (module docstring)."""
    tr = models.simulate(name)
    qs = quasi_static(tr)
    m = evaluate(tr, qs)
    zero = evaluate(tr, np.zeros_like(qs))
    j_wdot = tr.inertia * np.diff(tr.omega, axis=0) / tr.dt / tr.radius
    out: dict[str, object] = {
        "scenario": name,
        "qs nrmse_force %": m["nrmse_force"].max(),
        "qs t_settle s": m["t_settle"].max(),
        "qs chattering N": m["chattering"].max(),
        "zero nrmse_force %": zero["nrmse_force"].max(),
        "J w'/r / F (RMS)": np.sqrt(np.mean(j_wdot**2) / np.mean(tr.fx[:-1] ** 2)),
    }
    sc = tr.meta.get("slip_control", {})
    if "abs" in sc:
        for w, spans in sc["abs"]["active"].items():
            on = sum(b - a for a, b in spans)
            out[f"ABS Hz {w}"] = len(sc["abs"]["dumps"][w]) / on if on else 0.0
    if "tcs" in sc:
        on = sum(b - a for a, b in sc["tcs"]["active"]["FL"])
        out["TCS cut s"] = on
    return out


def main(argv: list[str] | None = None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or list(SCENARIOS)
    frame = pd.DataFrame([row(n) for n in names]).set_index("scenario")
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(frame.round(3).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
