r"""Synthetic wheel trajectories with a known longitudinal force (cheap, deterministic).

Each wheel obeys the design's spin law (docs/physics.md, "The wheel model")

.. math:: J \dot\omega = C_m - T - r F_x - \mu, \qquad \dot\varphi = \omega

with the inputs ``Cm``, ``T``, ``Fx`` and the unmodelled torque ``mu`` held constant
over each sample interval ``[t_k, t_{k+1})`` (zero-order hold, the ``Trajectory``
convention). Under that hold the law integrates exactly:

.. math::

    \omega_{k+1} = \omega_k + \Delta t\, a_k, \qquad
    \varphi_{k+1} = \varphi_k + \Delta t\, \omega_k + \tfrac12 \Delta t^2 a_k, \qquad
    a_k = (C_m - T - r F_x - \mu)_k / J,

evaluated with cumulative sums, so the truth is exact at the sample times (up to
rounding). No tire model: ``Fx`` is prescribed, ``vx = r * omega`` (free rolling).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import InputError
from .trajectory import Trajectory
from .validate import check_number, check_positive

__all__ = ["synthetic", "PROFILES"]

PROFILES: tuple[str, ...] = ("constant", "step", "sine")


def _per_wheel(name: str, value: Any) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape not in ((), (1,), (4,)):
        raise InputError(f"synthetic: {name} must be a scalar or (4,), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"synthetic: {name} must be finite, got {v.tolist()}")
    return np.broadcast_to(v, (4,)).astype(float)


def _signal(name: str, value: Any, t: np.ndarray) -> np.ndarray:
    """A scalar, (4,), (N,), (N, 4) or callable ``f(t) -> (N,) | (N, 4)`` as (N, 4)."""
    n = t.size
    v = value(t) if callable(value) else value
    v = np.asarray(v, dtype=float)
    if v.shape in ((), (1,), (4,)):
        v = np.broadcast_to(v, (n, 4))
    elif v.shape == (n,):
        v = np.broadcast_to(v[:, None], (n, 4))
    elif v.shape != (n, 4):
        raise InputError(
            f"synthetic: {name} must give shape (), (4,), ({n},) or ({n}, 4), got {v.shape}"
        )
    if not np.all(np.isfinite(v)):
        raise InputError(f"synthetic: {name} must be finite")
    return np.array(v, dtype=float)


def synthetic(
    fx_profile: str | Callable[[np.ndarray], np.ndarray] = "constant",
    *,
    duration: float = 2.0,
    dt: float = 1e-3,
    omega0: float | Any = 50.0,
    fx: float | Any = 300.0,
    fx_offset: float | Any = 0.0,
    freq: float = 1.0,
    t_step: float = 0.5,
    radius: float | Any = 0.29,
    inertia: float | Any = 0.9,
    fz: float | Any = 3500.0,
    drive_torque: str | float | Any = "balance",
    brake_torque: float | Any = 0.0,
    mu_torque: float | Any = 0.0,
) -> Trajectory:
    """A trajectory whose force is prescribed and whose wheel spin follows from it.

    Parameters
    ----------
    fx_profile : {"constant", "step", "sine"} or callable
        ``constant``: ``Fx = fx``; ``step``: ``fx_offset`` before ``t_step``, ``fx``
        from it on; ``sine``: ``fx_offset + fx * sin(2 pi freq t)``; a callable maps
        ``t`` (N,) to ``(N,)`` or ``(N, 4)`` [N].
    duration, dt : float
        Run length and sample step [s]; ``N = round(duration / dt) + 1`` samples.
    omega0 : float or (4,)
        Initial spin rate [rad/s].
    fx, fx_offset : float or (4,)
        Force amplitude / level and offset [N].
    freq, t_step : float
        Sine frequency [Hz]; step time [s].
    radius, inertia : float or (4,)
        Wheel ``r`` [m] and ``J`` [kg m^2].
    fz : float, (4,), (N,) or (N, 4)
        Normal load [N] (used by the metrics only).
    drive_torque : "balance", scalar, (4,), (N,), (N, 4) or callable
        ``Cm`` [N m]. ``"balance"`` cancels the force torque and the unmodelled torque:
        ``Cm = max(r Fx + mu, 0)`` and ``T = max(-(r Fx + mu), 0) + brake_torque``, so
        ``omega`` stays at ``omega0`` apart from ``brake_torque``.
    brake_torque : same forms
        ``T`` [N m] (added to the balancing brake torque in ``"balance"`` mode).
    mu_torque : same forms
        Unmodelled torque ``mu`` [N m] the observer does not know.

    Returns
    -------
    Trajectory
        With ``meta = {"source": "synthetic", "fx_profile": ..., "events": [...], ...}``:
        ``events`` [s] is ``[t_step]`` for a step inside the run (``smo.metrics``'s force
        events), ``[]`` for ``constant`` and ``sine`` (no deliberate change), and absent
        for a callable profile (``smo.metrics.detect_events`` finds them on the truth).
    """
    check_positive("synthetic", "dt", dt, unit="s")
    check_number("synthetic", "duration", duration, lo=dt, unit="s (at least dt)")
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    r = _per_wheel("radius", radius)
    J = _per_wheel("inertia", inertia)
    if np.any(r <= 0) or np.any(J <= 0):
        raise InputError("synthetic: radius and inertia must be > 0")
    amp = _per_wheel("fx", fx)
    off = _per_wheel("fx_offset", fx_offset)
    if callable(fx_profile):
        F = _signal("fx_profile", fx_profile, t)
    elif fx_profile == "constant":
        F = np.broadcast_to(amp, (n, 4)).copy()
    elif fx_profile == "step":
        F = np.where((t >= t_step)[:, None], amp, off)
    elif fx_profile == "sine":
        F = off + amp * np.sin(2 * np.pi * freq * t)[:, None]
    else:
        raise InputError(
            f"unknown fx_profile {fx_profile!r}; valid: {', '.join(PROFILES)} or a callable"
        )
    mu = _signal("mu_torque", mu_torque, t)
    T = _signal("brake_torque", brake_torque, t)
    if isinstance(drive_torque, str):
        if drive_torque != "balance":
            raise InputError(f"drive_torque {drive_torque!r} unknown; valid: 'balance' or numbers")
        load = r * F + mu
        Cm = np.maximum(load, 0.0)
        T = T + np.maximum(-load, 0.0)
    else:
        Cm = _signal("drive_torque", drive_torque, t)
    acc = (Cm - T - r * F - mu) / J
    w0 = _per_wheel("omega0", omega0)
    omega = np.empty((n, 4))
    omega[0] = w0
    omega[1:] = w0 + np.cumsum(dt * acc[:-1], axis=0)
    phi = np.zeros((n, 4))
    phi[1:] = np.cumsum(dt * omega[:-1] + 0.5 * dt * dt * acc[:-1], axis=0)
    meta: dict[str, Any] = {
        "source": "synthetic",
        "fx_profile": fx_profile if isinstance(fx_profile, str) else "callable",
        "dt": dt,
        "duration": duration,
    }
    if not callable(fx_profile):  # a callable's events are unknown: smo.metrics detects them
        step = fx_profile == "step" and 0.0 < t_step < t[-1] and np.any(amp != off)
        meta["events"] = [float(t_step)] if step else []
    return Trajectory(
        t=t,
        phi=phi,
        omega=omega,
        fx=F,
        fz=_signal("fz", fz, t),
        drive_torque=Cm,
        brake_torque=T,
        radius=r,
        inertia=J,
        vx=r.mean() * omega.mean(axis=1),
        meta=meta,
    )
