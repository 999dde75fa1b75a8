"""Batched sliding-mode observers (FOSMO, SOSMO) with streaming metrics.

``smo.observe(traj, gains)`` runs B gain settings x 4 wheels at once; gains are
``smo.FOSMOGains`` / ``smo.SOSMOGains``; ``smo.run_presets(traj, presets)`` runs named
presets (:mod:`smo.runs`). Only numpy is imported eagerly (pandas and
scipy load on first use).
"""

from . import conditions, presets  # light: numpy, tomllib, tomli_w
from .gains import FOSMOGains, SOSMOGains
from .metrics import MetricOptions
from .observe import AGGREGATES, INITS, InitialState, Mismatch, Result, observe
from .runs import PresetRuns, run_presets

__all__ = [
    "AGGREGATES",
    "FOSMOGains",
    "INITS",
    "InitialState",
    "MetricOptions",
    "Mismatch",
    "PresetRuns",
    "Result",
    "SOSMOGains",
    "conditions",
    "presets",
    "observe",
    "run_presets",
]
