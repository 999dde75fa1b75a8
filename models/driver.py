r"""The driver: a speed controller and a path follower, as pure array functions.

Every function works on arrays of ``n`` simulations at once (shape ``(n,)`` for car
quantities, ``(n, 4)`` for wheels, order FL, FR, RL, RR), so the serial run (``n = 1``)
and a ``mujoco.batch`` run evaluate the very same arithmetic.

Speed controller (PI with feed-forward and anti-windup)
-------------------------------------------------------
.. math::

    e = v_{ref} - v, \qquad a_{cmd} = a_{ref} + k_p e + k_i I, \qquad
    \tau = r\,(m\,a_{cmd} + F_{road}(v)) + \frac{\sum J}{r} a_{cmd}

is the total wheel torque demand, saturated to ``[-T_max, Cm_max]`` and applied through
a first-order actuator lag ``t_a`` (engine torque build-up, brake pressure); :math:`\dot I = e`
except while the demand is saturated and ``e`` would drive it further (conditional
integration). A positive demand is drive torque through an open differential to the
front wheels (equal torque on FL and FR); a negative one is brake torque with a
front/rear split (``brake_front_share`` on the front axle, half per wheel).

Brake law
---------
A brake caliper gives a torque of magnitude ``T_cmd`` against the spin; at standstill
a Coulomb law would chatter, so the applied torque is the smooth saturated friction law

.. math:: T = T_{cmd} \tanh(\omega / \omega_b)

(``T = T_cmd`` to 1e-12 above ``15 omega_b``). ``T`` is what the simulation applies and
logs as ``brake_torque``; it is >= 0 while the wheel rolls forward.

Path follower (pure pursuit, Coulter 1992)
------------------------------------------
From the rear-axle centre ``(x_r, y_r)`` with yaw ``psi``, the target point on the path
``y = y_path(x)`` at ``x_t = x_r + L_d``, ``L_d = max(L_min, t_la v)``:

.. math:: \alpha = \operatorname{atan2}(y_t - y_r, x_t - x_r) - \psi, \qquad
          \delta = \arctan\frac{2 L \sin\alpha}{\ell_d}

with the wheelbase ``L`` and ``l_d`` the distance to the target point; both front wheels
get ``delta`` (parallel steering).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .abs import AbsParams
from .tcs import TcsParams
from .validate import check_number, check_positive


class LateralPath(Protocol):
    """A path to follow: its lateral offset ``y(x)`` [m] (``Straight``, ``Chicane``)."""

    def lateral(self, x: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SpeedControllerParams:
    """Gains and limits of the speed controller (module docstring).

    Parameters
    ----------
    kp : float
        Proportional gain [1/s] (m/s^2 of acceleration demand per m/s of error).
    ki : float
        Integral gain [1/s^2].
    max_drive_torque : float
        Total drive torque at the front wheels [N m] (engine x gear); the default keeps
        each front wheel below ~85 % of its dry traction limit (no traction control).
    max_brake_torque : float
        Total brake torque [N m].
    brake_front_share : float
        Share of the brake torque on the front axle, in [0, 1].
    brake_omega : float
        ``omega_b`` [rad/s] of the smooth brake law.
    torque_lag : float
        Time constant ``t_a`` [s] of the torque actuators (engine torque build-up,
        brake pressure), :func:`torque_actuator`; 0: the demand is applied at once.
    """

    kp: float = 2.0
    ki: float = 1.0
    max_drive_torque: float = 1400.0
    max_brake_torque: float = 8000.0
    brake_front_share: float = 0.7
    brake_omega: float = 1.0
    torque_lag: float = 0.05

    def __post_init__(self) -> None:
        own = "SpeedControllerParams"
        for name, unit in (
            ("kp", "1/s"),
            ("ki", "1/s^2"),
            ("max_drive_torque", "N m"),
            ("max_brake_torque", "N m"),
            ("torque_lag", "s"),
        ):
            check_number(own, name, getattr(self, name), lo=0.0, unit=unit)
        check_positive(own, "brake_omega", self.brake_omega, unit="rad/s")
        check_number(own, "brake_front_share", self.brake_front_share, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class PathFollowerParams:
    """Pure-pursuit look-ahead and steering limit.

    Parameters
    ----------
    lookahead_min : float
        ``L_min`` [m].
    lookahead_time : float
        ``t_la`` [s]: ``L_d = max(L_min, t_la v)``.
    max_steer : float
        Road-wheel steering limit [rad].
    """

    lookahead_min: float = 6.0
    lookahead_time: float = 0.7
    max_steer: float = 0.55


@dataclass(frozen=True)
class Driver:
    """The controllers' parameters (a variant is a copy with other numbers).

    ``abs`` and ``tcs`` are the car's slip controllers (:mod:`models.slip_control`),
    in effect where the scenario switches them on (``Scenario.slip_control``).
    """

    speed: SpeedControllerParams = SpeedControllerParams()
    path: PathFollowerParams = PathFollowerParams()
    abs: AbsParams = AbsParams()
    tcs: TcsParams = TcsParams()


def speed_control(
    v: np.ndarray,
    v_ref: np.ndarray,
    a_ref: np.ndarray,
    integ: np.ndarray,
    dt: float,
    *,
    mass: np.ndarray,
    radius: float,
    road_load: np.ndarray,
    wheel_inertia: np.ndarray | float,
    params: SpeedControllerParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Total wheel torque demand and the next integrator state (module docstring).

    Parameters
    ----------
    v, v_ref, a_ref : ndarray, shape (n,)
        Speed, target speed [m/s] and target acceleration [m/s^2].
    integ : ndarray, shape (n,)
        Integrator ``I`` [m] (integral of the speed error).
    dt : float
        Step [s].
    mass, road_load : ndarray, shape (n,) or scalar
        Vehicle mass [kg] and estimated road load ``F_road`` [N] (drag + rolling).
    radius : float
        ``r`` [m].
    wheel_inertia : ndarray, shape (n,) or float
        ``sum J`` over the four wheels [kg m^2].
    params : SpeedControllerParams

    Returns
    -------
    tau : ndarray, shape (n,)
        Total wheel torque demand [N m], > 0 drive, < 0 brake, saturated.
    integ_new : ndarray, shape (n,)
    """
    e = v_ref - v
    a_cmd = a_ref + params.kp * e + params.ki * integ
    tau_raw = radius * (mass * a_cmd + road_load) + (wheel_inertia / radius) * a_cmd
    tau = np.minimum(np.maximum(tau_raw, -params.max_brake_torque), params.max_drive_torque)
    integ_new = integ + dt * e
    if np.any(tau != tau_raw):  # saturated somewhere (or NaN)
        # conditional integration: freeze I while saturated in the direction e pushes
        wind = ((tau_raw > params.max_drive_torque) & (e > 0)) | (
            (tau_raw < -params.max_brake_torque) & (e < 0)
        )
        integ_new = np.where(wind, integ, integ_new)
    return tau, integ_new


_DRIVE_SPLIT = np.array((0.5, 0.5, 0.0, 0.0))  # open differential, front-wheel drive
#: The wheels the engine drives (FL, FR).
DRIVEN = _DRIVE_SPLIT > 0


def torque_actuator(tau_act: np.ndarray, tau: np.ndarray, dt: float, lag: float) -> np.ndarray:
    r"""First-order actuator: :math:`\tau_a \leftarrow \tau_a + \frac{dt}{t_a + dt}(\tau - \tau_a)`.

    Backward Euler of :math:`t_a \dot\tau_a = \tau - \tau_a` (stable for any ``dt``);
    ``lag = 0`` returns ``tau``. Shapes ``(n,)``.
    """
    return tau_act + (dt / (lag + dt)) * (tau - tau_act)


def split_torque(tau: np.ndarray, params: SpeedControllerParams) -> tuple[np.ndarray, np.ndarray]:
    """Drive torque per wheel (open differential, FWD) and brake demand per wheel.

    Parameters
    ----------
    tau : ndarray, shape (n,)
        Total demand from :func:`speed_control`.

    Returns
    -------
    cm, t_cmd : ndarray, shape (n, 4)
        ``Cm`` [N m] (``tau/2`` on FL, FR when ``tau > 0``) and the brake magnitude
        ``T_cmd`` [N m] (``-tau`` split ``share/2, share/2, (1-share)/2, (1-share)/2``).
    """
    tau = tau[..., None]
    cm = np.maximum(tau, 0.0) * _DRIVE_SPLIT
    t_cmd = np.maximum(-tau, 0.0) * _brake_split(params.brake_front_share)
    return cm, t_cmd


@functools.lru_cache(maxsize=64)
def _brake_split(share: float) -> np.ndarray:
    """``(share/2, share/2, (1-share)/2, (1-share)/2)``, read-only."""
    f = 0.5 * share
    r = 0.5 * (1.0 - share)
    out = np.array((f, f, r, r))
    out.flags.writeable = False
    return out


def brake_torque(t_cmd: np.ndarray, omega: np.ndarray, omega_b: float) -> np.ndarray:
    r"""Applied brake torque :math:`T = T_{cmd}\tanh(\omega/\omega_b)` [N m], shape (n, 4)."""
    return t_cmd * np.tanh(omega * (1.0 / omega_b))


def pure_pursuit(
    x_r: np.ndarray,
    y_r: np.ndarray,
    yaw: np.ndarray,
    v: np.ndarray,
    path: LateralPath,
    wheelbase: float,
    params: PathFollowerParams,
) -> np.ndarray:
    """Road-wheel steering angle [rad], shape (n,) (module docstring).

    Parameters
    ----------
    x_r, y_r, yaw, v : ndarray, shape (n,)
        Rear-axle centre [m], yaw [rad] and speed [m/s].
    path : Straight or Chicane
        Anything with ``lateral(x) -> y``.
    wheelbase : float
        ``L`` [m].
    params : PathFollowerParams
    """
    ld = np.maximum(params.lookahead_min, params.lookahead_time * v)
    xt = x_r + ld
    dx = xt - x_r
    dy = path.lateral(xt) - y_r
    alpha = np.arctan2(dy, dx) - yaw
    delta = np.arctan(2.0 * wheelbase * np.sin(alpha) / np.hypot(dx, dy))
    return np.minimum(np.maximum(delta, -params.max_steer), params.max_steer)
