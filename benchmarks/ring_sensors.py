"""Is the ABS ring still the easier sensor? Reference presets per sensor over a suite.

Every preset of ``--presets`` (default: the Kalman references ``kalman-abs48`` and
``kalman-enc2048``, Levant's differentiator rule ``levant``, the paper's
``paper-sosmo-60``) runs on every case of ``--suite`` (default ``test-abs-48``, the
held-out cases) read by each sensor of ``--sensors`` (default ``abs-48``, the ring as made;
``abs-48-ideal``; ``enc-2048``), each case's encoder seeded with the case's seed and the
observer given the case's r/J model, from one start (``--init``, default
``smo.DEFAULT_COMPARISON_INIT``). Per preset and sensor: the worst and the median over
the cases of each case's worst wheel, for ``nrmse_force`` [%], ``chattering`` [N] and
``t_settle`` [s] (``smo.metrics``; a diverged case counts as infinite). The torque-only
estimate ``(Cm - T) / r_hat`` needs no sensor: it is scored once (``smo.metrics.evaluate``).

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
from tuning import suite_file

METRICS = ("nrmse_force", "chattering", "t_settle")


def _worst(m: pd.DataFrame) -> dict[str, float]:
    """The case's worst wheel per metric (a diverged wheel: inf)."""
    if m["diverged"].any():
        return {k: np.inf for k in METRICS}
    return {k: float(m[k].max()) for k in METRICS}


def table(suite_name: str, presets: list[str], sensors: list[str], init: str) -> pd.DataFrame:
    suite = suite_file.load(suite_name)
    truth = suite.trajectories()
    rows: list[dict[str, object]] = []
    for case in suite:
        tr = truth[case.label]
        k_r = case.mismatch.get("radius", 1.0)
        qs = (tr.drive_torque - tr.brake_torque) / (k_r * tr.radius)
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
    )
    return out.reset_index()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="test-abs-48")
    p.add_argument("--presets", default="kalman-abs48,kalman-enc2048,levant,paper-sosmo-60")
    p.add_argument("--sensors", default="abs-48,abs-48-ideal,enc-2048")
    p.add_argument("--init", default=smo.DEFAULT_COMPARISON_INIT)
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
    df = table(a.suite, presets, sensors, a.init)
    print(f"suite {a.suite}, init {a.init}: worst and median over the cases of the worst wheel")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
