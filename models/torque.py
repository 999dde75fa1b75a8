r"""Torque measurement classes: the drive and brake torques an ECU knows.

Every estimator that uses the wheel balance ``J omega' = Cm - T - r Fx`` needs the drive
torque ``Cm`` and the brake torque ``T`` (DESIGN "Measurements as a car has them"). The
plant logs the true ones (:class:`~models.trajectory.Trajectory`); a car's ECU knows
them only through its own models. This module turns the truth into what a class of ECU
reports; the truth itself is never changed. The model in prose, with its numbers and
their reasons: ``docs/torque.md``.

Per wheel ``j`` and sample ``k`` (``dt`` the sample step; ``LP_tau`` a first-order lag
with time constant ``tau``, exact for inputs held over a step,
:math:`y_{k+1} = a y_k + (1 - a) u_k`, :math:`a = e^{-dt/\tau}`, :math:`y_0 = u_0`):

.. math::

    \hat C_{m,k} = g_d \, LP_{\tau_d}(C_m)_k, \qquad
    \hat T_k = \max\big(0,\; g_{b,j}\,(1 + \kappa_j \Delta\Theta_{j,k})\,
               LP_{\tau_{b,j}}(T)_k + n_{j,k}\big),

with the brake disc's temperature rise from the brake work done before ``t_k``
(heat capacity ``C_j`` of the front or rear disc; cooling, with time constants of minutes,
is left out over runs of seconds)

.. math:: \Delta\Theta_{j,k} = \frac{1}{C_j} \sum_{i<k} T_{i,j}\,|\omega_{i,j}|\,dt,

and :math:`n \sim \mathcal N(0, \sigma_b^2)` the pressure sensor's noise as a torque,
added where the noiseless reading is above a dead band (an ECU reads a released brake as
zero) and clipped at 0 (the ECU's torque opposes the spin). Drawn per case from ``seed``
(:meth:`TorqueModel.draw`), uniformly: the pad gain :math:`g_{b,j} \in [1 - \gamma_b,
1 + \gamma_b]` and the caliper lag :math:`\tau_{b,j}` per wheel (each caliper has its own
pads and line), the temperature coefficient :math:`\kappa_j \in [-\kappa, \kappa]` per
wheel, the map's gain :math:`g_d \in [1 - \gamma_d, 1 + \gamma_d]` and the driveline
lag :math:`\tau_d` once per car (one engine or motor drives both front wheels through an
open differential, so its error is common to them).

The lag stands for the dynamics between the torque the ECU computes and the torque at
the pad or the hub. Whether the ECU's value leads (a master-cylinder pressure ahead of
the caliper) or lags, the error is :math:`\mp\tau\dot T` to first order: the same size,
and a lag is causal and stable to apply.

Classes (:data:`TORQUES`): ``exact`` (the paper's assumption: the true torques, bit for
bit), ``production`` (brake torque from a modelled pressure times a pad friction
coefficient, drive torque from an engine map) and ``ev`` (drive torque from a motor's
current; friction brakes as ``production``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .trajectory import Trajectory

#: the seed stream of the torque draws, apart from the encoder's (``SeedSequence(seed)``)
_STREAM = 0x746F7271  # "torq"


@dataclass(frozen=True)
class TorqueDraw:
    """One case's drawn torque errors (module docstring); every field shape ``(4,)``.

    Attributes
    ----------
    brake_gain : ndarray -- ``g_b`` per wheel [-].
    brake_tau : ndarray -- caliper lag ``tau_b`` per wheel [s].
    kappa : ndarray -- pad gain per kelvin of disc temperature rise [1/K].
    drive_gain : ndarray -- ``g_d``, the same on every wheel [-].
    drive_tau : ndarray -- driveline lag ``tau_d``, the same on every wheel [s].
    """

    brake_gain: np.ndarray
    brake_tau: np.ndarray
    kappa: np.ndarray
    drive_gain: np.ndarray
    drive_tau: np.ndarray


@dataclass(frozen=True)
class TorqueModel:
    """What an ECU reports of the drive and brake torques (module docstring for the law).

    Parameters
    ----------
    brake_gain : float
        Half-width ``gamma_b`` of the pad gain's range ``[1 - gamma_b, 1 + gamma_b]``,
        in ``[0, 1)``.
    brake_lag : (float, float)
        Range ``[lo, hi]`` of the caliper lag ``tau_b`` [s], ``0 <= lo <= hi <= 1``.
    brake_drift : float
        Largest ``|kappa|`` [1/K], the pad gain's change per kelvin of disc temperature.
    brake_noise : float
        ``sigma_b`` [N m], the pressure sensor's noise as a brake torque.
    deadband : float
        Noiseless brake readings below it [N m] are reported as 0.
    heat_capacity : (float, float)
        ``C`` of a front and a rear brake disc [J/K].
    drive_gain : float
        Half-width ``gamma_d`` of the drive gain's range, in ``[0, 1)``.
    drive_lag : (float, float)
        Range of the driveline lag ``tau_d`` [s].
    seed : int
        Seed of the draws and the noise (``numpy.random.SeedSequence([seed, stream])``,
        apart from the encoder's streams of the same seed).
    """

    brake_gain: float = 0.0
    brake_lag: tuple[float, float] = (0.0, 0.0)
    brake_drift: float = 0.0
    brake_noise: float = 0.0
    deadband: float = 0.0
    heat_capacity: tuple[float, float] = (3.2e3, 1.8e3)
    drive_gain: float = 0.0
    drive_lag: tuple[float, float] = (0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("brake_gain", "drive_gain"):
            _check(name, getattr(self, name), 0.0, 1.0, "[0, 1)", hi_open=True)
        for name in ("brake_lag", "drive_lag"):
            lo, hi = _pair(name, getattr(self, name))
            _check(f"{name}[0]", lo, 0.0, 1.0, "[0, 1] s")
            _check(f"{name}[1]", hi, lo, 1.0, f"[{lo:g}, 1] s")
        _check("brake_drift", self.brake_drift, 0.0, 0.1, "[0, 0.1] 1/K")
        _check("brake_noise", self.brake_noise, 0.0, 1e4, "[0, 1e4] N m")
        _check("deadband", self.deadband, 0.0, 1e4, "[0, 1e4] N m")
        for c in _pair("heat_capacity", self.heat_capacity):
            _check("heat_capacity", c, 1.0, 1e7, "(0, 1e7] J/K")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise InputError(f"TorqueModel.seed must be an integer, got {self.seed!r}")

    @property
    def exact(self) -> bool:
        """True when the model reports the true torques (no error of any kind)."""
        return (
            self.brake_gain == 0
            and max(self.brake_lag) == 0
            and self.brake_drift == 0
            and self.brake_noise == 0
            and self.deadband == 0
            and self.drive_gain == 0
            and max(self.drive_lag) == 0
        )

    def to_meta(self) -> dict[str, Any]:
        """JSON-able description."""
        meta = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in meta.items()}

    def _rngs(self) -> list[np.random.Generator]:
        seq = np.random.SeedSequence([int(self.seed), _STREAM])
        return [np.random.default_rng(s) for s in seq.spawn(2)]  # draws, noise

    def draw(self) -> TorqueDraw:
        """The case's errors (module docstring): per wheel for the brakes, one per car
        for the drive; the same for a given ``seed`` whatever the trajectory."""
        rng = self._rngs()[0]
        one = np.ones(4)
        return TorqueDraw(
            brake_gain=rng.uniform(1 - self.brake_gain, 1 + self.brake_gain, 4),
            brake_tau=rng.uniform(*self.brake_lag, 4),
            kappa=rng.uniform(-self.brake_drift, self.brake_drift, 4),
            drive_gain=rng.uniform(1 - self.drive_gain, 1 + self.drive_gain) * one,
            drive_tau=rng.uniform(*self.drive_lag) * one,
        )

    def disc_heating(self, traj: Trajectory) -> np.ndarray:
        r"""Temperature rise :math:`\Delta\Theta` [K] of each brake disc, shape ``(N, 4)``:
        the brake work done before ``t_k`` over the disc's heat capacity."""
        dt = np.diff(traj.t)[:, None]
        power = traj.brake_torque[:-1] * np.abs(traj.omega[:-1])
        work = np.concatenate([np.zeros((1, 4)), np.cumsum(power * dt, axis=0)])
        c = np.array(self.heat_capacity)[[0, 0, 1, 1]]
        return work / c

    def measure(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        """The ECU's drive and brake torques for ``traj`` (module docstring).

        Returns
        -------
        drive, brake : ndarray, shape (N, 4)
            Measured ``Cm`` and ``T`` [N m]; for an :attr:`exact` model the trajectory's
            own arrays.
        """
        if self.exact:
            return traj.drive_torque, traj.brake_torque
        d = self.draw()
        dt = float(np.median(np.diff(traj.t)))
        drive = d.drive_gain * lag(traj.drive_torque, d.drive_tau, dt)
        gain = d.brake_gain * (1.0 + d.kappa * self.disc_heating(traj))
        brake = gain * lag(traj.brake_torque, d.brake_tau, dt)
        if self.brake_noise > 0:
            noise = self._rngs()[1].normal(0.0, self.brake_noise, brake.shape)
            brake = np.where(brake > self.deadband, brake + noise, 0.0)
        else:
            brake = np.where(brake > self.deadband, brake, 0.0)
        return drive, np.maximum(brake, 0.0)


def lag(u: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    r"""First-order lag of each column, exact for ``u`` held over each step.

    .. math:: y_0 = u_0, \qquad y_{k+1} = a\,y_k + (1 - a)\,u_k, \qquad a = e^{-dt/\tau}

    Parameters
    ----------
    u : ndarray, shape (N, 4)
    tau : ndarray, shape (4,)
        Time constants [s]; 0: no lag (``y = u``).
    dt : float
        Sample step [s].

    Returns
    -------
    ndarray, shape (N, 4)
    """
    from scipy.signal import lfilter  # lazy: startup

    y = np.array(u, dtype=float)
    for j in np.flatnonzero(np.asarray(tau) > 0):
        a = math.exp(-dt / float(tau[j]))
        y[:, j] = u[0, j] + lfilter([0.0, 1.0 - a], [1.0, -a], u[:, j] - u[0, j])
    return y


def measured(traj: Trajectory, torque: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """The drive and brake torques ``(Cm, T)``, each ``(N, 4)`` [N m], that every estimator
    of ``traj`` is given: ``torque.measure(traj)``, or the truth when ``torque`` is None.

    The one place where a torque class enters an estimate (``smo.observe``, the
    torque-only estimate ``(Cm - T) / r``).
    """
    if torque is None:
        return traj.drive_torque, traj.brake_torque
    if not hasattr(torque, "measure"):
        raise InputError(f"torque must have a .measure(traj) method, got {type(torque).__name__}")
    drive, brake = torque.measure(traj)
    for name, v in (("drive", drive), ("brake", brake)):
        if np.shape(v) != traj.fx.shape or not np.all(np.isfinite(v)):
            raise InputError(
                f"torque.measure must return finite {name} torques of shape {traj.fx.shape}"
            )
    return np.asarray(drive, dtype=float), np.asarray(brake, dtype=float)


def _pair(name: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, (tuple, list)) or len(v) != 2:
        raise InputError(f"TorqueModel.{name} must be a pair (lo, hi), got {v!r}")
    return float(v[0]), float(v[1])


def _check(name: str, v: Any, lo: float, hi: float, valid: str, hi_open: bool = False) -> None:
    ok = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
    if ok:
        x = float(v)
        ok = math.isfinite(x) and lo <= x and (x < hi if hi_open else x <= hi)
    if not ok:
        raise InputError(f"TorqueModel.{name} must be a number in {valid}, got {v!r}")


#: Named torque classes (DESIGN "Measurements as a car has them"; the numbers' reasons in
#: ``docs/torque.md``). ``exact``: the true torques. ``production``: pad gain within
#: +-20 % per wheel, +-0.1 %/K of disc heating, caliper lag 10-30 ms, 12 N m (0.5 bar)
#: pressure noise above a 5 N m dead band; engine map within +-8 % with a 20-60 ms
#: driveline lag. ``ev``: motor current within +-3 %, no lag at 1 kHz (a current loop
#: closes in well under a millisecond); the friction brakes as ``production``.
_BRAKES: dict[str, Any] = {
    "brake_gain": 0.20,
    "brake_lag": (0.010, 0.030),
    "brake_drift": 1e-3,
    "brake_noise": 12.0,
    "deadband": 5.0,
}
TORQUES: dict[str, TorqueModel] = {
    "exact": TorqueModel(),
    "production": TorqueModel(**_BRAKES, drive_gain=0.08, drive_lag=(0.020, 0.060)),
    "ev": TorqueModel(**_BRAKES, drive_gain=0.03),
}
#: the default class: the paper's assumption, so existing suites and presets are unchanged
DEFAULT_TORQUE = "exact"


def torque(name: str) -> TorqueModel:
    """The class called ``name``; an unknown name raises ``InputError`` listing them."""
    try:
        return TORQUES[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown torque class {name!r}; valid: {', '.join(TORQUES)}") from None
