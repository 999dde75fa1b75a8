"""Synthetic chicane-like trajectories for the tuning tests (cheap, deterministic).

Shaped after ``models.simulate("chicane-60"/"chicane-80")``: front-wheel drive force that
steps from 0 to ~130/165 N at the start and wanders by ~15 % while the car weaves, rear
wheels rolling with a few newtons, constant speed (omega0 = v / r), normal loads of the
project car. Built with ``models.synthetic`` (exact wheel-spin integration).
"""

from __future__ import annotations

import numpy as np

from models.synthetic import synthetic

RADIUS = 0.29


def chicane_like(speed_kmh: float = 60.0, *, duration: float = 4.0, dt: float = 1e-3):
    """A ``Trajectory`` resembling the chicane at ``speed_kmh`` (see module docstring)."""
    base = 130.0 if speed_kmh <= 60 else 165.0
    f = 0.25 * speed_kmh / 60.0

    def fx(t: np.ndarray) -> np.ndarray:
        on = (t >= 0.02).astype(float)
        front = on * (base + 0.15 * base * np.sin(2 * np.pi * f * t))
        rear = 2.0 * np.sin(2 * np.pi * 2 * f * t)
        return np.stack([front, front * 1.01, rear, -rear], axis=1)

    return synthetic(
        fx,
        duration=duration,
        dt=dt,
        omega0=speed_kmh / 3.6 / RADIUS,
        radius=RADIUS,
        inertia=0.9,
        fz=[3436.0, 3436.0, 2449.0, 2449.0],
    )


def chicane_pair(duration: float = 4.0) -> dict:
    """``{"syn-60": ..., "syn-80": ...}``."""
    return {
        "syn-60": chicane_like(60.0, duration=duration),
        "syn-80": chicane_like(80.0, duration=duration),
    }


def brake_like(*, duration: float = 3.0, dt: float = 1e-3, t_step: float = 1.5):
    """A force step from 150 N (rolling) to -900 N (braking) at ``t_step`` on every wheel,
    at 60 km/h: the one force event (``meta["events"] == [t_step]``) an estimate must
    recover from, so ``t_settle`` sees lag that the start-up alone would not."""
    return synthetic(
        "step",
        duration=duration,
        dt=dt,
        fx=-900.0,
        fx_offset=150.0,
        t_step=t_step,
        omega0=60.0 / 3.6 / RADIUS,
        radius=RADIUS,
        inertia=0.9,
        fz=[3436.0, 3436.0, 2449.0, 2449.0],
    )
