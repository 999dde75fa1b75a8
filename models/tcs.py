r"""Traction control (TCS): a drive-torque cut on wheel spin, with a ramp back.

Production traction control cuts the engine torque (throttle, ignition retard, injection
cut-off) when a driven wheel spins (Bosch, *Automotive Handbook*, "Traction control
system"), and brings it back along a ramp so the wheel does not spin up again at once.
Here the driver's drive torque ``Cm`` (after its actuator lag) is scaled by a factor
``g`` in ``[g_min, 1]`` common to the driven axle (one engine, an open differential),
decided once per ECU loop from the larger drive slip of the driven wheels,

.. math:: s = \max_{driven} \frac{\omega r - v_x}{\max(v_x, v_\epsilon)}

(the hub's true speed ``v_x``: the controller is part of the plant):

.. math::

    \dot g = \begin{cases} -k_{cut} & s > s_{on} \\ +k_{ramp} & s < s_{off}
    \\ 0 & \text{otherwise (the slip's hysteresis)} \end{cases}, \qquad
    C_m \leftarrow g\,C_m .

``k_cut`` (a full cut in 0.1 s: ignition retard and throttle act within a few engine
revolutions) is ten times ``k_ramp`` (the ramp back over 1 s), as in the handbook's
cycle. The thresholds sit just below the tire's peak slip (0.11 for ``TireParams``) and
close together (0.10 / 0.09): the torque ramps back as soon as the wheel is below the
peak again, and the lag of the wheel and of the tire (relaxation length over speed,
30-50 ms at launch speeds) makes the controller cycle. Measured on ``tcs-ice``: ~7 Hz,
the car accelerating at 67 % of what the front axle's friction allows (``mu sum
F_z,front / m``); with 0.05 for ``slip_off`` the factor rests in the dead band after the
first spin (72 %, but a steady wheel); with a cut and a ramp twice as fast it cycles at
11 Hz into negative slip (35 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validate import check_number, check_positive


@dataclass(frozen=True)
class TcsParams:
    """The traction controller's thresholds and rates (module docstring).

    Parameters
    ----------
    loop : float
        ECU cycle [s] (the decision is taken every ``loop``).
    slip_on : float
        Drive slip [-] beyond which the torque is cut (~0.1, near the tire's peak).
    slip_off : float
        Drive slip [-] below which the torque ramps back, < ``slip_on``.
    cut_rate : float
        ``k_cut`` [1/s]: how fast the factor falls while cutting.
    ramp_rate : float
        ``k_ramp`` [1/s]: how fast it comes back.
    g_min : float
        Smallest factor [-] (what the engine still delivers when fully cut).
    v_eps : float
        [m/s]: the slip's denominator is at least this (a launch from walking pace).
    """

    loop: float = 0.005
    slip_on: float = 0.10
    slip_off: float = 0.09
    cut_rate: float = 10.0
    ramp_rate: float = 1.0
    g_min: float = 0.0
    v_eps: float = 1.0

    def __post_init__(self) -> None:
        own = "TcsParams"
        for name, unit in (
            ("loop", "s"),
            ("cut_rate", "1/s"),
            ("ramp_rate", "1/s"),
            ("v_eps", "m/s"),
        ):
            check_positive(own, name, getattr(self, name), unit=unit)
        check_number(own, "slip_on", self.slip_on, lo=0.0, hi=1.0, lo_open=True)
        check_number(own, "slip_off", self.slip_off, lo=0.0, hi=self.slip_on, hi_open=True)
        check_number(own, "g_min", self.g_min, lo=0.0, hi=1.0, hi_open=True)


def drive_slip(omega: np.ndarray, vx: np.ndarray, radius: float, v_eps: float) -> np.ndarray:
    r""":math:`s = (\omega r - v_x) / \max(v_x, v_\epsilon)`, shape of ``omega``."""
    return (omega * radius - vx) / np.maximum(vx, v_eps)


def tcs_rate(slip: np.ndarray, params: TcsParams) -> np.ndarray:
    r""":math:`\dot g` [1/s] from the driven wheels' largest slip ``s``, shape ``(n,)``."""
    p = params
    return np.where(slip > p.slip_on, -p.cut_rate, np.where(slip < p.slip_off, p.ramp_rate, 0.0))


def tcs_factor(g: np.ndarray, rate: np.ndarray, dt: float, params: TcsParams) -> np.ndarray:
    """One step of the factor, ``clip(g + rate dt, g_min, 1)``, shape ``(n,)``."""
    return np.minimum(np.maximum(g + rate * dt, params.g_min), 1.0)
