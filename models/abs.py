r"""Anti-lock braking (ABS): a per-wheel threshold controller and a hydraulic caliper.

The controller is the classic threshold logic of production ABS units (Bosch,
*Automotive Handbook*, "Antilock braking system", the control cycle on a high-friction
road; van Zanten, Erhardt & Lutz, *Measurement and simulation of transients in
longitudinal and lateral tire forces*, SAE 900210): each wheel's brake pressure is
built, held or dumped from two signals, the wheel's circumferential acceleration
:math:`a_w = r\,\dot\omega` and its brake slip

.. math:: \lambda = \frac{v_x - \omega r}{\max(v_x, v_\epsilon)}

(``v_x`` the hub's true speed along the wheel heading: the controller is part of the
plant, so it may use what a real ECU estimates from all four wheels and the
accelerometer). It decides once per ECU loop ``loop`` (5 ms), ``a_w`` taken as the
difference of ``omega`` over the loop. Phases (codes of :data:`PHASES`):

========  ====================================================  =====================
phase     leaves when                                           to
========  ====================================================  =====================
BUILD     ``a_w < -decel_hold`` (the wheel decelerates faster    HOLD
          than the car can: the slip nears the tire's peak)
BUILD,    ``lambda > slip_dump`` (past the peak)                 DUMP
HOLD
HOLD      ``a_w > -decel_hold / 2`` (a false alarm)              BUILD
DUMP      ``a_w > accel_reapply`` or ``lambda < slip_release``   RECOVER
          (the wheel runs up again on the stable branch)
RECOVER   ``a_w < accel_reapply / 2`` (the run-up is over)       BUILD
========  ====================================================  =====================

The hysteresis is in the pairs of thresholds (``-decel_hold`` in, ``-decel_hold / 2``
out; ``accel_reapply`` in, half of it out; ``slip_dump`` in, ``slip_release`` out).
The controller is *active* from its first HOLD or DUMP until the driver releases the
pedal or the car is slower than ``v_off``; while inactive the caliper follows the
driver's demand as without ABS.

Caliper (hydraulic modulator and brake, first order with rate limits)
---------------------------------------------------------------------
.. math::

    \dot T = \operatorname{clip}\!\Big(\frac{T^* - T}{t_c}, -R_{dump}, R_{build}\Big),
    \qquad T^* = \begin{cases} T_{demand} & \text{BUILD} \\ T & \text{HOLD, RECOVER}
    \\ 0 & \text{DUMP} \end{cases}

stepped exactly for the first-order part, :math:`\Delta T = (1 - e^{-dt/t_c})(T^* - T)`,
then clipped to :math:`[-R_{dump} dt, R_{build} dt]`; the applied torque is
:math:`\min(T, T_{demand})`: ABS never brakes harder than the driver asks. The build
rate ``R_build`` (5-10 kN m/s: the pump and inlet valve against the caliper's
compliance) and the dump rate ``R_dump`` (15-30 kN m/s: the outlet valve to the
low-pressure accumulator) are DESIGN's ranges for a passenger car. With
``rear_select_low`` both rear wheels get the lower of their two applied torques, and the
higher front torque is at most the lower one plus :math:`\Delta T`, which grows at
``yaw_torque_rate`` from 0 while ABS is active on the front axle (the yaw-moment
build-up delay).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .validate import check_number, check_positive

#: Phase codes of the controller, in the order of the module docstring's table.
PHASES = ("build", "hold", "dump", "recover")
BUILD, HOLD, DUMP, RECOVER = range(len(PHASES))


@dataclass(frozen=True)
class AbsParams:
    """Thresholds of the ABS logic and the caliper's dynamics (module docstring).

    Parameters
    ----------
    loop : float
        ECU cycle [s]: the phase is decided every ``loop`` (5 ms, as production units;
        at least one simulation step).
    decel_hold : float
        Wheel deceleration ``-a_w`` [m/s^2] beyond which BUILD holds (Bosch's ``-a``
        threshold). 40 m/s^2 is 4 g: far more than a car decelerates on any road, so
        only a wheel running into the tire's peak reaches it.
    accel_reapply : float
        Wheel acceleration ``a_w`` [m/s^2] beyond which a DUMP ends (Bosch's ``+a``):
        the wheel has turned back onto the stable side of the slip curve. The two
        wheel-acceleration thresholds set the depth of the cycle (with the defaults the
        wheel's ``J domega/dt`` is 15-40 % of ``r fx``, RMS, on the ``abs-*`` scenarios).
    slip_dump : float
        Brake slip [-] beyond which the pressure is dumped; above the tire's peak slip
        (0.11 for ``TireParams``' longitudinal curve), where the force falls again.
    slip_release : float
        Brake slip [-] below which a DUMP ends (the slip's hysteresis), < ``slip_dump``.
    build_rate, dump_rate : float
        ``R_build``, ``R_dump`` [N m/s]: the caliper's rate limits.
    caliper_lag : float
        ``t_c`` [s]: the first-order time constant of pressure in the caliper.
    v_off : float
        [m/s]: below this speed ABS hands the brake back to the driver (wheels may lock
        at walking pace, as in production units).
    v_eps : float
        [m/s]: the slip's denominator is at least this, so below ``v_eps`` the slip
        thresholds become speed differences (``slip_dump v_eps`` = 0.9 m/s): production
        units widen their slip thresholds at low speed, else the controller cycles
        ever faster as the car slows (measured: 30-40 Hz below 30 km/h with 1 m/s).
    rear_select_low : bool
        Both rear wheels get the lower of their two torques (one rear channel, "select
        low", as production units do): on a split-mu road the rear axle then keeps its
        side force and the car its lane; on a uniform road it changes little.
    yaw_torque_rate : float
        [N m/s], the yaw-moment build-up delay of the front axle (Bosch's "GMA"): while
        ABS is active on a front wheel, the front wheels' torque difference may grow at
        most at this rate from 0, so on a split-mu road the driver has time to steer
        against the yaw moment; a large value (1e9) turns the delay off.
    """

    loop: float = 0.005
    decel_hold: float = 40.0
    accel_reapply: float = 30.0
    slip_dump: float = 0.15
    slip_release: float = 0.08
    build_rate: float = 8000.0
    dump_rate: float = 25000.0
    caliper_lag: float = 0.01
    v_off: float = 2.0
    v_eps: float = 6.0
    rear_select_low: bool = True
    yaw_torque_rate: float = 1000.0

    def __post_init__(self) -> None:
        own = "AbsParams"
        for name, unit in (
            ("loop", "s"),
            ("decel_hold", "m/s^2"),
            ("accel_reapply", "m/s^2"),
            ("build_rate", "N m/s"),
            ("dump_rate", "N m/s"),
            ("caliper_lag", "s"),
            ("v_eps", "m/s"),
            ("yaw_torque_rate", "N m/s"),
        ):
            check_positive(own, name, getattr(self, name), unit=unit)
        check_number(own, "v_off", self.v_off, lo=0.0, unit="m/s")
        if not isinstance(self.rear_select_low, bool):
            raise InputError(
                f"{own}.rear_select_low must be true or false, got {self.rear_select_low!r}"
            )
        check_number(own, "slip_dump", self.slip_dump, lo=0.0, hi=1.0, lo_open=True)
        check_number(
            own, "slip_release", self.slip_release, lo=0.0, hi=self.slip_dump, hi_open=True
        )


def brake_slip(omega: np.ndarray, vx: np.ndarray, radius: float, v_eps: float) -> np.ndarray:
    r""":math:`\lambda = (v_x - \omega r) / \max(v_x, v_\epsilon)`, shape of ``omega``."""
    return (vx - omega * radius) / np.maximum(vx, v_eps)


def abs_phase(
    phase: np.ndarray, slip: np.ndarray, a_w: np.ndarray, params: AbsParams
) -> np.ndarray:
    """The next phase of every wheel (module docstring's table), shape of ``phase``.

    Parameters
    ----------
    phase : ndarray of int, shape (n, 4)
        Codes of :data:`PHASES`.
    slip : ndarray, shape (n, 4)
        Brake slip ``lambda`` [-].
    a_w : ndarray, shape (n, 4)
        Wheel circumferential acceleration ``r domega/dt`` over the last loop [m/s^2].
    params : AbsParams
    """
    p = params
    over = slip > p.slip_dump
    new = phase.copy()
    new[(phase == BUILD) & (a_w < -p.decel_hold)] = HOLD
    new[(phase == HOLD) & (a_w > -0.5 * p.decel_hold)] = BUILD
    new[((phase == BUILD) | (phase == HOLD)) & over] = DUMP
    new[(phase == DUMP) & ((a_w > p.accel_reapply) | (slip < p.slip_release))] = RECOVER
    new[(phase == RECOVER) & (a_w < 0.5 * p.accel_reapply)] = BUILD
    return new


def caliper_step(
    torque: np.ndarray, target: np.ndarray, dt: float, params: AbsParams
) -> np.ndarray:
    r"""One step of the caliper: :math:`T + \operatorname{clip}((1 - e^{-dt/t_c})(T^* - T),
    -R_{dump} dt, R_{build} dt)` [N m], shapes ``(n, 4)``."""
    gain = -math.expm1(-dt / params.caliper_lag)
    d = gain * (target - torque)
    return torque + np.minimum(np.maximum(d, -params.dump_rate * dt), params.build_rate * dt)


def caliper_target(phase: np.ndarray, torque: np.ndarray, demand: np.ndarray) -> np.ndarray:
    """:math:`T^*`: the demand in BUILD, ``T`` in HOLD and RECOVER, 0 in DUMP, ``(n, 4)``."""
    hold = (phase == HOLD) | (phase == RECOVER)
    return np.where(phase == BUILD, demand, np.where(hold, torque, 0.0))
