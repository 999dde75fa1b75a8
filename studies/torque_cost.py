"""What the torque class costs each estimator: the ``[torque]`` part of a robustness study.

Every estimator that uses the wheel balance is given the drive and brake torques; a
torque class (:mod:`models.torque`) says what an ECU knows of them. Each preset runs on
the test suite of its own sensor class (``tuning.suite.SENSOR_SUITES``; ``ideal``
presets on the default suite's cases with the true angle, presets of no class on the
default suite) once per torque class, each case with its own seeded draw
(:meth:`tuning.suite.Suite.with_torque`), from the study's start. Beside them, on each
suite, the torque-only estimate :math:`\\hat F = (\\hat C_m - \\hat T)/\\hat r` of the
same measured torques and the zero estimator, scored with ``smo.metrics.evaluate``.

:func:`compute` gives one row per suite × estimator × class × case × wheel;
:func:`summarise` the worst over cases and wheels, and :func:`table` the report's table
(one row per estimator, nrmse_force and t_settle per class).
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING

import numpy as np

from models.trajectory import Trajectory
from smo import presets as presets_mod
from smo.metrics import evaluate
from smo.quasi_static import quasi_static
from smo.runs import run_presets
from tuning.suite import SENSOR_SUITES, Suite, SuiteCase
from tuning.suite_file import load as load_suite

from .claims import ZERO_LABEL
from .schema import TorqueCost

if TYPE_CHECKING:
    import pandas as pd

    from .context import Context

log = logging.getLogger("studies")

#: the label of the torque-only estimate in the tables
TORQUE_ONLY = "torque-only (Cm − T)/r"


def groups(tc: TorqueCost) -> dict[tuple[str, str], list[str]]:
    """``{(suite, sensor): [preset names]}``: each preset on its sensor class's test suite
    (``sensor`` ``ideal``: the default suite read with the true angle; ``""``: the suite's
    own sensor)."""
    out: dict[tuple[str, str], list[str]] = {}
    for name in tc.presets:
        sensor = presets_mod.load(name).sensor
        if sensor in SENSOR_SUITES:
            key = (SENSOR_SUITES[sensor][1], sensor)
        else:
            key = (tc.suite, "ideal" if sensor == "ideal" else "")
        out.setdefault(key, []).append(name)
    return out


def cases(name: str, nominal_only: bool) -> Suite:
    """The suite ``name``, only the nominal variant of each entry with ``nominal_only``."""
    suite = load_suite(name)
    if nominal_only:
        suite = dataclasses.replace(suite, cases=tuple(c for c in suite if c.variant == 0))
    return suite


def compute(tc: TorqueCost, init: str, ctx: Context) -> pd.DataFrame:
    """Every preset of ``tc`` under every torque class, and the torque-only and zero
    estimates: ``suite, sensor, torque, case, preset`` and the metrics, one row per wheel."""
    import pandas as pd  # lazy: startup

    rows = []
    done: set[str] = set()
    for (suite_name, sensor), names in groups(tc).items():
        suite = cases(suite_name, tc.nominal_only)
        trajs = suite.trajectories(progress=not ctx.quiet)
        label = sensor or suite.sensor
        log.info("torque classes: %s on %s (%s)", ", ".join(names), suite_name, label)
        for cls in tc.classes:
            for c in ctx.progress(suite.with_torque(cls), desc=f"torque {cls}", unit="case"):
                tr = trajs[c.label]
                enc = None if sensor == "ideal" else c.encoder
                m = run_presets(
                    tr,
                    names,
                    encoder=enc,
                    torque=c.torque,
                    mismatch=c.mismatch,
                    init=None if init == "preset" else init,
                ).metrics
                parts = [m]
                if suite_name not in done:  # the sensor-free estimates once per suite
                    parts += [_torque_only(c, tr), _zero(tr)]
                for p in parts:
                    p = p.assign(suite=suite_name, sensor=label, torque=cls, case=c.label)
                    rows.append(p)
        done.add(suite_name)
    return pd.concat(rows, ignore_index=True)


def _torque_only(case: SuiteCase, tr: Trajectory) -> pd.DataFrame:
    m = evaluate(tr, quasi_static(tr, mismatch=dict(case.mismatch), torques=case.torques(tr)))
    m.insert(0, "preset", TORQUE_ONLY)
    return m


def _zero(tr: Trajectory) -> pd.DataFrame:
    m = evaluate(tr, np.zeros_like(tr.fx, dtype=float))
    m.insert(0, "preset", ZERO_LABEL)
    return m


def summarise(per_wheel: pd.DataFrame) -> pd.DataFrame:
    """Per suite, sensor, estimator and torque class: the worst over cases and wheels of
    ``nrmse_force`` [%] and ``t_settle`` [s] (a diverged lane counts as the worst, as in
    every table), ``nrmse_median`` (the median over cases of the worst wheel; +inf where
    more than half the cases have a diverged lane), how many lanes diverged, over how
    many cases, and in how many cases a lane diverged."""
    keys = ["suite", "sensor", "preset", "torque"]
    diverged = per_wheel["diverged"].astype(bool)
    per_wheel = per_wheel.assign(  # a diverged lane's NaN is the worst figure: +inf
        nrmse_force=per_wheel["nrmse_force"].where(~diverged, np.inf)
    )
    per_case = per_wheel.groupby([*keys, "case"], sort=False)["nrmse_force"].max()
    g = per_wheel.groupby(keys, sort=False)
    out = g.agg(
        nrmse_force=("nrmse_force", "max"),
        t_settle=("t_settle", "max"),
        n_diverged=("diverged", lambda x: int(x.astype(bool).sum())),
        cases=("case", "nunique"),
    )
    out["nrmse_median"] = per_case.groupby(keys, sort=False).median()
    out["cases_diverged"] = (~np.isfinite(per_case)).groupby(keys, sort=False).sum()
    return out.reset_index()


#: the columns of the report's two tables: (summary column, unit)
WORST = (("nrmse_force", "%"), ("t_settle", "s"))
MEDIAN = (("nrmse_median", "%"),)


def table(
    summary: pd.DataFrame,
    classes: tuple[str, ...],
    metrics: tuple[tuple[str, str], ...] = WORST,
) -> pd.DataFrame:
    """One row per estimator: ``<metric> [unit] <class>`` for every metric and class, then
    ``suite`` and ``sensor``; a worst figure with a diverged lane shows as
    ``diverged (n lanes)``, a median one of diverged cases as ``diverged (k/n cases)``."""
    import pandas as pd  # lazy: startup

    rows = []
    for (suite, sensor, preset), g in summary.groupby(["suite", "sensor", "preset"], sort=False):
        row: dict[str, object] = {"estimator": preset}
        by = g.set_index("torque")
        for metric, unit in metrics:
            for cls in classes:
                r = by.loc[cls]
                v = float(r[metric])
                if metric == "nrmse_median" and not np.isfinite(v):
                    text = f"diverged ({int(r['cases_diverged'])}/{int(r['cases'])} cases)"
                elif metric != "nrmse_median" and r["n_diverged"]:
                    text = f"diverged ({int(r['n_diverged'])} lanes)"
                else:
                    text = f"{v:.3g}"
                row[f"{metric} [{unit}] {cls}"] = text
        row["suite"] = suite
        row["sensor"] = sensor
        rows.append(row)
    return pd.DataFrame(rows)
