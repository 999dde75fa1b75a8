"""The perturbation bounds a tuned preset must cover, over its training cases.

Every exported preset records in ``[notes]`` the largest perturbation of its form met on
the cases it was tuned on (:func:`smo.conditions.bounds`, worst case over wheels and
cases, each case with its own observer model and the study's start):

* ``suite_phi_max_rad_s2``: ``max|Phi|``, what SOSMO's ``beta`` must exceed (condition
  (24)) and Levant's rule is built on: ``r |Fx| / J`` in the plain form, ``|omega_dot|``
  on the residual in the feedforward form;
* ``suite_omega_dot_max_rad_s2``: ``max|omega_dot|``, the feedforward form's bound, in
  either form (what the torque feedforward would leave to the injection).

``smo-tune presets show`` checks the gains against them (``smo.cli``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

import smo
from models.trajectory import Trajectory
from smo import conditions

__all__ = ["NOTE_PHI", "NOTE_OMEGA_DOT", "suite_bounds"]

#: the notes' keys (``smo.conditions``, which ``presets show`` reads them with)
NOTE_PHI, NOTE_OMEGA_DOT = conditions.NOTE_PHI, conditions.NOTE_OMEGA_DOT


def suite_bounds(
    trajectories: Mapping[str, Trajectory],
    *,
    form: str = "plain",
    init: str = "paper",
    mismatches: Mapping[str, Any] | None = None,
) -> dict[str, float]:
    """``{NOTE_PHI: ..., NOTE_OMEGA_DOT: ...}`` [rad/s^2] over ``trajectories``, each
    case observed with its own model (``mismatches[case]``, :class:`smo.Mismatch`)."""
    own, ff = [], []
    for name, traj in trajectories.items():
        mm = smo.Mismatch.coerce((mismatches or {}).get(name))
        kw = {"r": traj.radius * mm.radius, "J": traj.inertia * mm.inertia, "x2_hat0": init}
        ff.append(conditions.bounds(traj, **kw, form="feedforward"))
        own.append(ff[-1] if form == "feedforward" else conditions.bounds(traj, **kw, form=form))
    return {
        NOTE_PHI: float(np.max(conditions.worst(own).phi_max)),
        NOTE_OMEGA_DOT: float(np.max(conditions.worst(ff).phi_max)),
    }
