"""Batched sliding-mode observers (FOSMO, SOSMO) with streaming metrics.

``smo.observe(traj, gains)`` runs B gain settings x 4 wheels at once; gains are
``smo.FOSMOGains`` / ``smo.SOSMOGains`` / ``smo.AdaptiveSOSMOGains`` /
``smo.AdaptiveFOSMOGains`` (or
``smo.KalmanGains``, the Kalman baseline);
``smo.run_presets(traj, presets)`` runs named presets (:mod:`smo.runs`). Every observer
step and force and every per-sample metric is written once, in :mod:`smo.laws`, and run
by both backends (NumPy, and the numba kernel :mod:`smo.kernel`). Metrics v3
(their definitions, ``smo.metrics.evaluate`` for any estimate history,
``smo.NRMSE_LIMIT``) live in :mod:`smo.metrics`. Only numpy is imported eagerly (pandas
and scipy load on first use).
"""

from . import ceilings, conditions, metrics, presets, quasi_static  # light: numpy, tomllib, tomli_w
from .gains import AdaptiveFOSMOGains, AdaptiveSOSMOGains, FOSMOGains, KalmanGains, SOSMOGains
from .metrics import NRMSE_LIMIT, MetricOptions
from .observe import (
    AGGREGATES,
    DEFAULT_COMPARISON_INIT,
    INITS,
    InitialState,
    Mismatch,
    Result,
    observe,
)
from .runs import PresetRuns, run_presets

__all__ = [
    "AGGREGATES",
    "AdaptiveFOSMOGains",
    "AdaptiveSOSMOGains",
    "DEFAULT_COMPARISON_INIT",
    "FOSMOGains",
    "INITS",
    "InitialState",
    "KalmanGains",
    "MetricOptions",
    "Mismatch",
    "NRMSE_LIMIT",
    "PresetRuns",
    "Result",
    "SOSMOGains",
    "ceilings",
    "conditions",
    "metrics",
    "presets",
    "quasi_static",
    "observe",
    "run_presets",
]
