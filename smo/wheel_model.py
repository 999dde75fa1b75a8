r"""The observer's nominal wheel model: the net torque it knows, :func:`known_torque`.

A wheel balances (docs/physics.md, "The wheel model")

.. math:: J \dot\omega = C_m - T - r F_x - M_{rr} - (\text{bearing, chassis coupling})

The observer knows the torques (the true ones, or a torque class's, :mod:`models.torque`)
and a nominal rolling-resistance moment of the tire's own form
(:func:`models.tire.rolling_moment`), built from what an ECU knows: the coefficient
:math:`f_{rr}` and the wheel's **static** load of the nominal vehicle (mass and axle
distribution, ``Trajectory.meta["static_fz"]``, :func:`models.car.static_loads`), not
the dynamic :math:`F_z`:

.. math::

    \hat M = \hat C_m - \hat T - \hat M_{rr}, \qquad
    \hat M_{rr} = k_{rr} f_{rr} F_{z,static}\, \hat r\,
                  \mathrm{sat}(\omega_m \hat r / v_{rr})

with :math:`k_{rr}` = ``Mismatch.rolling`` (0 leaves the moment out), :math:`\hat r =
k_r r` and :math:`\omega_m` the wheel speed of the measured angle over the last 20 ms
(:func:`measured_speed`; the saturation only acts within 0.1 m/s of standstill). What
stays unmodelled is :math:`f_{rr} (F_z - F_{z,static})` (the load transfer), and
:math:`(1 - k_{rr}) f_{rr} F_z` of a coefficient error.

A run whose rolling resistance acts on the body (``rolling_resistance_on="body"``), or a
trajectory that does not say where it acts (synthetic ones, files from elsewhere), has
no moment on the wheel, and the model has none either.

Every estimate on the wheel balance is built on :func:`known_torque`: the observers'
:math:`\hat f = \hat M / \hat J` (:func:`smo.observe.observe`), the torque-only
:math:`\hat F_{qs} = \hat M / \hat r` (:func:`smo.quasi_static.quasi_static`) and the
bounds of :func:`smo.conditions.bounds`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.errors import InputError
from models.tire import rolling_moment
from models.trajectory import Trajectory

from .mismatch import Mismatch

__all__ = ["SPEED_WINDOW", "known_torque", "measured_speed", "nominal_rolling_moment"]

#: the span of the measured wheel speed :func:`measured_speed` [s]
SPEED_WINDOW = 0.02


def measured_speed(phi: np.ndarray, t: np.ndarray, window: float = SPEED_WINDOW) -> np.ndarray:
    r"""The wheel speed of a measured angle, a causal difference over ``window``.

    .. math:: \omega_{m,k} = \frac{\varphi_k - \varphi_{k-w}}{w\,\Delta t},
              \quad w = \max(1, \mathrm{round}(\text{window} / \Delta t))

    (shorter at the start, where fewer samples exist; sample 0 takes sample 1's).

    Parameters
    ----------
    phi : ndarray, shape (N, 4)
        Measured wheel angles [rad].
    t : ndarray, shape (N,)
        Evenly spaced times [s], N >= 2.

    Returns
    -------
    ndarray, shape (N, 4)
        [rad/s].
    """
    n = t.size
    dt = (t[-1] - t[0]) / (n - 1)
    w = max(1, int(round(window / dt)))
    k = np.arange(n)
    lag = np.minimum(k, w)
    lag[0] = 1  # no division by 0; row 0 is replaced below
    out = (phi - phi[k - lag]) / (lag * dt)[:, None]
    out[0] = out[1]
    return out


def nominal_rolling_moment(
    traj: Trajectory, mismatch: Any = None, phi: np.ndarray | None = None
) -> np.ndarray:
    r"""The observer's nominal rolling-resistance moment :math:`\hat M_{rr}` [N m].

    Parameters
    ----------
    traj : Trajectory
        ``meta["car"]`` (``rolling_resistance_on``, ``rolling_resistance``) and
        ``meta["static_fz"]`` (4,) [N] of a simulated run.
    mismatch : smo.Mismatch or dict, optional
        ``rolling`` scales :math:`f_{rr}`, ``radius`` the arm.
    phi : ndarray, shape (N, 4), optional
        The measured angles the wheel speed comes from (default the true ``traj.phi``).

    Returns
    -------
    ndarray, shape (N, 4)
        Zero where the run has no moment on the wheel (module docstring).

    Raises
    ------
    InputError
        A run with the moment on the wheel whose ``meta`` lacks a valid ``static_fz``.
    """
    mm = Mismatch.coerce(mismatch)
    car = traj.meta.get("car")
    if not isinstance(car, dict) or car.get("rolling_resistance_on") != "wheel":
        return np.zeros(traj.fx.shape)
    static = np.asarray(traj.meta.get("static_fz", np.nan), dtype=float)
    if static.shape != (4,) or not np.all(np.isfinite(static)) or np.any(static < 0):
        raise InputError(
            "trajectory meta['static_fz'] must be the 4 static wheel loads [N] (finite, "
            f">= 0) of a run with rolling_resistance_on='wheel', got {static.tolist()}; "
            "simulate it again (models.simulate writes it)"
        )
    y = traj.phi if phi is None else np.asarray(phi, dtype=float)
    if y.shape != traj.fx.shape:
        raise InputError(f"measured angles phi must have shape {traj.fx.shape}, got {y.shape}")
    f_rr = mm.rolling * float(car["rolling_resistance"])
    return rolling_moment(measured_speed(y, traj.t), static, f_rr, traj.radius * mm.radius)


def known_torque(
    traj: Trajectory,
    *,
    mismatch: Any = None,
    torques: tuple[np.ndarray, np.ndarray] | None = None,
    phi: np.ndarray | None = None,
) -> np.ndarray:
    r"""The net wheel torque the observer knows, :math:`\hat C_m - \hat T - \hat M_{rr}`.

    Parameters
    ----------
    traj : Trajectory
        Torques ``drive_torque``, ``brake_torque`` (N, 4) [N m], radius, ``meta``.
    mismatch : smo.Mismatch or dict, optional
        The observer's model (``radius``, ``rolling``; ``inertia`` plays no part).
    torques : (drive, brake), each of shape (N, 4), optional
        The torques the estimator knows (a torque class); default the trajectory's own.
    phi : ndarray, shape (N, 4), optional
        Measured angles for :func:`nominal_rolling_moment` (default the true ones).

    Returns
    -------
    ndarray, shape (N, 4)
        [N m].
    """
    drive, brake = (traj.drive_torque, traj.brake_torque) if torques is None else torques
    drive = np.asarray(drive, dtype=float)
    brake = np.asarray(brake, dtype=float)
    if drive.shape != traj.fx.shape or brake.shape != traj.fx.shape:
        raise InputError(
            f"torques must have shape {traj.fx.shape} (N, 4), got {drive.shape} and {brake.shape}"
        )
    return drive - brake - nominal_rolling_moment(traj, mismatch, phi)
