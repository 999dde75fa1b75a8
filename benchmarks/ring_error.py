"""The wheel-angle sensors' error per scenario, start-up and steady state apart (docs/ring.md).

For every registered scenario (as registered, ``models.simulate``) and every sensor of
``--sensors`` (default: the ring as made ``abs-48``, the ideal ring ``abs-48-ideal``, the
optical ``enc-2048``), the mean over ``--seeds`` encoder seeds (edge phases, ring
patterns) of :func:`models.encoder.angle_error`: the start-up RMS (the samples before
each wheel's second edge) and samples, the steady-state RMS, and the start-up's share of
the run's square error. Then each sensor's ``r`` as ``kalman-abs48`` takes it: the
steady-state variance over the six training scenarios (:func:`models.encoder.steady_variance`).

    .venv/bin/python benchmarks/ring_error.py [--seeds 4] [--sensors abs-48,enc-2048]

Not a benchmark of speed (``make bench`` runs ``bench_*.py`` only).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import pandas as pd

import models
from models.encoder import angle_error, encoder, steady_variance
from models.scenarios import list_scenarios

#: the scenarios kalman-abs48's r is measured on (smo/presets/kalman-abs48.toml)
TRAINING = ("chicane-60", "chicane-80", "brake", "accelerate", "mu-step", "drive-cycle")


def table(sensors: list[str], seeds: int) -> pd.DataFrame:
    """One row per scenario x sensor: start-up and steady-state figures [mrad]."""
    rows = []
    for sc in list_scenarios():
        tr = models.simulate(sc)
        for name in sensors:
            es = [
                angle_error(dataclasses.replace(encoder(name), seed=s), tr.phi, tr.t)
                for s in range(seeds)
            ]
            rows.append(
                {
                    "scenario": sc,
                    "sensor": name,
                    "startup_mrad": 1e3 * np.nanmean([e.startup_rms for e in es]),
                    "startup_samples": np.mean([e.startup_samples for e in es]),
                    "steady_mrad": 1e3 * np.sqrt(np.mean([e.steady_var for e in es])),
                    "startup_share_%": 100 * np.mean([e.startup_share for e in es]),
                }
            )
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4, help="encoder seeds per case (default 4)")
    p.add_argument("--sensors", default="abs-48,abs-48-ideal,enc-2048")
    a = p.parse_args(argv)
    if a.seeds < 1:
        print("ring_error: --seeds must be >= 1, got", a.seeds, file=sys.stderr)
        return 2
    sensors = [s for s in a.sensors.split(",") if s]
    try:
        [encoder(s) for s in sensors]
    except models.InputError as exc:
        print(f"ring_error: {exc}", file=sys.stderr)
        return 2
    df = table(sensors, a.seeds)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    train = [models.simulate(sc) for sc in TRAINING]
    for name in sensors:
        r = steady_variance(encoder(name), train, seeds=range(a.seeds))
        print(f"{name}: steady-state r = {r:.3g} rad^2 ({1e3 * np.sqrt(r):.3g} mrad) on {TRAINING}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
