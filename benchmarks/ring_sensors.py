"""Is the ABS ring still the easier sensor? Reference presets per sensor over a suite.

Every preset of ``--presets`` (default: the Kalman references ``kalman-abs48`` and
``kalman-enc2048``, the adaptive-gain ``adaptive-sosmo-enc2048``, Levant's rule
``levant``, the paper's ``paper-sosmo-60``) runs on every case of ``--suite`` (default
``test-abs-48``, the held-out cases) read by each sensor of ``--sensors`` (default
``abs-48``, the ring as made; ``abs-48-ideal``; ``enc-2048``), each case's encoder
seeded with the case's seed and the observer given the case's r/J model, from one start
(``--init``, default ``smo.DEFAULT_COMPARISON_INIT``). Per preset and sensor: the worst
and the median over the cases of each case's worst wheel, for ``nrmse_force`` [%],
``chattering`` [N] and ``t_settle`` [s] (``smo.metrics``; a diverged case counts as
infinite), and how many cases diverged. The torque-only estimate
``(Cm - T - M_rr_hat) / r_hat`` (``smo.quasi_static``) needs no sensor: it is scored
once (``smo.metrics.evaluate``). ``--rolling body`` puts the rolling resistance on the
chassis (``docs/ring.md``, "Rolling resistance on the wheel").

    .venv/bin/python benchmarks/ring_sensors.py [--suite test-abs-48] [--presets a,b]

Not a benchmark of speed (``make bench`` runs ``bench_*.py`` only).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import pandas as pd

import smo
from models.encoder import ENCODERS
from models.errors import InputError
from smo import presets as presets_mod
from smo.metrics import evaluate
from smo.quasi_static import quasi_static
from tuning import suite_file

METRICS = ("nrmse_force", "chattering", "t_settle")


def _worst(m: pd.DataFrame) -> dict[str, float]:
    """The case's worst wheel per metric (a diverged wheel: inf), and whether it diverged."""
    if m["diverged"].any():
        return {**{k: np.inf for k in METRICS}, "diverged": 1}
    return {**{k: float(m[k].max()) for k in METRICS}, "diverged": 0}


def table(
    suite_name: str, presets: list[str], sensors: list[str], init: str, rolling: str | None
) -> pd.DataFrame:
    suite = suite_file.load(suite_name)
    if rolling is not None:  # every case's rolling resistance put where --rolling says
        cases = tuple(
            dataclasses.replace(c, overrides={**c.overrides, "rolling_resistance_on": rolling})
            for c in suite
        )
        suite = dataclasses.replace(suite, cases=cases)
    truth = suite.trajectories()
    rows: list[dict[str, object]] = []
    for case in suite:
        tr = truth[case.label]
        qs = quasi_static(tr, mismatch=dict(case.mismatch))
        rows.append({"estimator": "torque-only", "sensor": "-", **_worst(evaluate(tr, qs))})
        for name in presets:
            p = presets_mod.load(name)
            for sensor in sensors:
                enc = dataclasses.replace(ENCODERS[sensor], seed=case.encoder.seed)
                res = smo.observe(
                    tr, p.gains_for(tr), encoder=enc, init=init, mismatch=dict(case.mismatch)
                )
                rows.append({"estimator": name, "sensor": sensor, **_worst(res.metrics)})
    df = pd.DataFrame(rows)
    out = df.groupby(["estimator", "sensor"], sort=False).agg(
        **{f"{k}_max": (k, "max") for k in METRICS},
        **{f"{k}_median": (k, "median") for k in METRICS},
        diverged=("diverged", "sum"),
        cases=("diverged", "size"),
    )
    return out.reset_index()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="test-abs-48")
    p.add_argument(
        "--presets",
        default="kalman-abs48,kalman-enc2048,adaptive-sosmo-enc2048,levant,paper-sosmo-60",
    )
    p.add_argument("--sensors", default="abs-48,abs-48-ideal,enc-2048")
    p.add_argument("--init", default=smo.DEFAULT_COMPARISON_INIT)
    p.add_argument(
        "--rolling",
        choices=("wheel", "body"),
        help="put every case's rolling resistance there (default: the suite's own)",
    )
    a = p.parse_args(argv)
    presets = [s for s in a.presets.split(",") if s]
    sensors = [s for s in a.sensors.split(",") if s]
    try:
        for s in sensors:
            if s not in ENCODERS:
                raise InputError(f"unknown sensor {s!r}; valid: {', '.join(ENCODERS)}")
        for name in presets:
            presets_mod.load(name)
        suite_file.load(a.suite)
    except InputError as exc:
        print(f"ring_sensors: {exc}", file=sys.stderr)
        return 2
    df = table(a.suite, presets, sensors, a.init, a.rolling)
    where = f", rolling resistance on the {a.rolling}" if a.rolling else ""
    print(f"suite {a.suite}{where}, init {a.init}: over the cases, each case's worst wheel")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
