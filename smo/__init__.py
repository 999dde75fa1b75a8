"""Batched sliding-mode observers (FOSMO, SOSMO) with streaming metrics.

``smo.observe(traj, gains)`` runs B gain settings x 4 wheels at once; gains are
``smo.FOSMOGains`` / ``smo.SOSMOGains``, or ``smo.KalmanGains`` for the Kalman
baseline. Only numpy is imported eagerly (pandas and scipy load on first use).
"""

from . import conditions, presets  # light: numpy + tomllib only
from .gains import FOSMOGains, KalmanGains, SOSMOGains
from .metrics import MetricOptions
from .observe import AGGREGATES, INITS, InitialState, Mismatch, Result, observe

__all__ = [
    "AGGREGATES",
    "FOSMOGains",
    "INITS",
    "InitialState",
    "KalmanGains",
    "MetricOptions",
    "Mismatch",
    "Result",
    "SOSMOGains",
    "conditions",
    "presets",
    "observe",
]
