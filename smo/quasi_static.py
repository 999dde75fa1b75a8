r"""The torque-only (quasi-static) estimate: the estimate every observer must beat.

The wheel balance :math:`J\dot\omega = C_m - T - r F_x - M_{rr}` with
:math:`\dot\omega = 0` gives the force from the torques alone, with the observer's
(possibly mismatched) radius and its nominal rolling-resistance moment
(:func:`smo.wheel_model.known_torque`):

.. math:: \hat F_{qs} = \frac{C_m - T - \hat M_{rr}}{\hat r}, \qquad \hat r = k_r\, r

No sensor, no gains, no lag. It misses exactly :math:`J\dot\omega/r` (plus the moments
the model leaves out, :math:`f_{rr}(F_z - F_{z,static})` among them): where the wheel
speed moves slowly it is within a few percent of the force scale, and an observer adds
only noise and lag to it; under ABS or traction control (slip cycled at 4-12 Hz)
:math:`J\dot\omega/r` is a large part of the force, and there an observer earns its
place. "An observer works" on a case means it beats this estimate there
(``docs/metrics.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.trajectory import Trajectory

from .mismatch import Mismatch
from .wheel_model import known_torque

__all__ = ["NAME", "LABEL", "quasi_static"]

#: the estimator's name (CLI, presets, frames)
NAME = "quasi-static"
#: how reports name it
LABEL = "torque-only estimate"


def quasi_static(
    traj: Trajectory,
    *,
    mismatch: Any = None,
    torques: tuple[np.ndarray, np.ndarray] | None = None,
    phi: np.ndarray | None = None,
) -> np.ndarray:
    """The torque-only force estimate of every wheel.

    Parameters
    ----------
    traj : Trajectory
        The torques ``drive_torque`` :math:`C_m` and ``brake_torque`` :math:`T` [N m],
        shape (N, 4), and the radius ``r`` (4,) [m].
    mismatch : smo.Mismatch or dict, optional
        The observer's model, ``r_hat = mismatch.radius * r`` and ``rolling``
        (``inertia`` plays no part).
    torques : (drive, brake), each of shape (N, 4), optional
        The torques the estimator knows (a torque measurement class); default the
        trajectory's own.
    phi : ndarray, shape (N, 4), optional
        Measured angles, whose wheel speed sets the nominal moment's sign near
        standstill (:func:`smo.wheel_model.measured_speed`); default the true angle.

    Returns
    -------
    ndarray, shape (N, 4)
        :math:`\\hat F_{qs}` [N].
    """
    mm = Mismatch.coerce(mismatch)
    net = known_torque(traj, mismatch=mm, torques=torques, phi=phi)
    return net / (traj.radius * mm.radius)
