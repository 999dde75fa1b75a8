r"""The ceilings of the adaptive laws from physics: ``alpha_max`` and ``lambda1_max``.

An adaptive gain (:mod:`smo.sosmo_adaptive`, :mod:`smo.fosmo_adaptive`) rises while
sliding is lost and falls while it holds, within ``[floor, ceiling]``. The ceiling is
not a tuning choice: it is the gain that covers the largest perturbation the vehicle
can produce, so it follows from the car the observer knows, never from the cases a
search happened to see (docs/physics.md, "The ceiling").

The perturbation bound ``P`` [rad/s^2], per wheel
-------------------------------------------------
*Plain form* (the force state rebuilds all of ``Fx``): the injection covers
:math:`|U F_x| \le \mu_{max} F_{z,max}\,\hat r/\hat J`, with

* :math:`\mu_{max} = D_x \max_s \mu_s`: the tire's peak factor times the largest
  friction of the road surfaces (:data:`models.tire.SURFACES`, dry asphalt: 1.0);
* :math:`F_{z,max} = F_{z,static} + \tfrac12 m\,\mu_{max} g\,h / L`: the wheel's static
  load plus its share of the longitudinal load transfer at :math:`\mu_{max} g`
  (braking for a front wheel, accelerating for a rear one), from the nominal car:
  mass ``m`` (``Trajectory.meta["car"]``), centre of gravity (its height ``h`` and
  position between the axles) and wheelbase ``L`` of ``car.xml`` at its static ride
  height. Never the true ``Fz`` history.

*Feedforward form* (:math:`\hat F = \hat F_{qs} + \hat d`; the torque cancels and the
injection covers the wheel's own acceleration :math:`|\dot\omega|`): from
:math:`J\dot\omega = (C_m - T) - r F_x` and the tire force opposing the net torque
(:math:`F_x` has the sign of the slip, which the net torque drives),

* the spin-up once the brake is released (:math:`C_m - T \to 0`, the wheel still
  slipping) is at most :math:`r\mu_{max}F_{z,max}/J`, the tire's peak moment;
* the deceleration (or a driven wheel's spin-up) is the net torque less the tire's
  moment, at most the net torque itself, :math:`|C_m - T|/J`: beyond the tire's peak
  the wheel spins down by the torque in excess of the peak moment, and the ECU knows
  the torque (``torque``, what :func:`smo.observe` feeds forward).

So :math:`P_{ff} = \max(\mu_{max}F_{z,max}\hat r/\hat J,\ \max_t|C_m - T|/\hat J)`: never
below the plain bound (the tire's peak moment bounds the spin-up in either form), above
it where the torque exceeds the tire's peak moment (a wheel locking, ABS). The form's
gain is that the adapted gain stays low where :math:`|\dot\omega|` is small, not a
lower ceiling.

From the bound to the ceiling (:data:`MARGIN` ``k`` on ``P``)
--------------------------------------------------------------
* ``sosmo-adaptive``: the super-twisting condition (24) of :mod:`smo.conditions`,
  :math:`\beta > \max|\Phi|`, at the ceiling, with :math:`\beta(\alpha) = 2\varepsilon
  \alpha + \lambda + 4\varepsilon^2`:
  :math:`\alpha_{max} = \max\big(\alpha_{min}, (k P - \lambda - 4\varepsilon^2) /
  (2\varepsilon)\big)`.
* ``fosmo-adaptive``: the velocity injection :math:`\lambda_2 = r_{21}\lambda_1` must
  exceed the perturbation :math:`|U\tilde x_3| \le P` of the :math:`\tilde x_2` channel,
  and on the sliding surface :math:`\tilde x_2` is that perturbation low-passed at
  :math:`r_{21}`, so (13) :math:`\lambda_1 > |\tilde x_2|` asks the same:
  :math:`\lambda_{1,max} = \max(\lambda_{1,min}, k P / r_{21})`.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np

from models.errors import InputError
from models.tire import SURFACES, TireParams
from models.trajectory import Trajectory
from models.validate import check_choice

from .gains import AdaptiveFOSMOGains, AdaptiveSOSMOGains

__all__ = [
    "FORMS",
    "MARGIN",
    "ceiling",
    "mu_max",
    "perturbation_bound",
    "plain_bound",
    "wheel_load_max",
    "with_ceiling",
]

#: the observer forms whose bound :func:`perturbation_bound` knows
FORMS: tuple[str, ...] = ("plain", "feedforward")
#: factor on the bound: the load transfer's overshoot under ABS (pitch, a split road's
#: lateral transfer: Fz up to 1.16 x Fz_max) and the observer's radius and inertia errors
#: (the suites' 0.98-1.02, 0.9-1.1); max|Phi| reaches 1.24 P on the shipped suites
#: (docs/physics.md, "The ceiling")
MARGIN = 1.5
#: the ceiling field of each adaptive gains kind (``alpha_max``, ``lambda1_max``)
CEILING_FIELDS: dict[str, str] = {
    c.kind: c.adapted[4] for c in (AdaptiveSOSMOGains, AdaptiveFOSMOGains) if c.adapted
}


def mu_max(traj: Trajectory | None = None) -> float:
    """The largest friction coefficient the tire model allows [-]: the longitudinal peak
    factor ``D`` (``meta["tire"]``, else :class:`models.tire.TireParams`' default) times
    the largest surface friction (:data:`models.tire.SURFACES`, the dry road's 1.0)."""
    D = TireParams().longitudinal.D
    tire = (traj.meta.get("tire") if traj is not None else None) or {}
    if isinstance(tire, dict) and isinstance(tire.get("longitudinal"), dict):
        D = float(tire["longitudinal"].get("D", D))
    return D * max(s.mu for s in SURFACES.values())


def wheel_load_max(mass: float, mu: float, model_file: str | None = None) -> np.ndarray:
    r"""The largest normal load of each wheel [N], shape ``(4,)`` (FL, FR, RL, RR).

    :math:`F_{z,max} = F_{z,static} + \tfrac12 m \mu g h / L` (module docstring), the
    static loads and ``h`` from the car of ``model_file`` (default the shipped
    ``car.xml``) at ``mass`` [kg], at its static ride height (rigid-body axle loads).
    """
    p = _model_path(model_file)
    fz, dfz = _loads(float(mass), str(p))
    return np.asarray(fz) + mu * np.asarray(dfz)


def plain_bound(
    mass: float | None,
    radius: Any,
    inertia: Any,
    *,
    model_file: str | None = None,
    mu: float | None = None,
) -> np.ndarray:
    r"""The plain form's bound :math:`\mu_{max}F_{z,max}\hat r/\hat J` [rad/s^2], ``(4,)``,
    for a car of ``mass`` [kg] (None: the shipped car's, ``models.car.CarParams``) on
    ``model_file`` (default ``car.xml``) and the observer's wheel radius [m] and inertia
    [kg m^2] (scalars or ``(4,)``); ``mu`` default :func:`mu_max`."""
    from models.car import CarParams  # lazy: mujoco

    mass = CarParams().mass if mass is None else float(mass)
    mu = mu_max() if mu is None else float(mu)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (4,))
    J = np.broadcast_to(np.asarray(inertia, dtype=float), (4,))
    return mu * wheel_load_max(mass, mu, model_file) * r / J


def _model_path(model_file: str | None) -> Path:
    from models.car import CAR_XML  # lazy: mujoco

    if model_file and Path(model_file).is_file():
        return Path(model_file)
    return CAR_XML


@functools.lru_cache(maxsize=32)
def _loads(mass: float, path: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Static loads and load transfer per unit ``mu`` of each wheel [N] (cached)."""
    import mujoco  # lazy: startup

    from models.car import CORNERS, GRAVITY, CarParams, build_model  # lazy: mujoco

    model = build_model(CarParams(mass=mass), path)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # qpos0: the static ride height (models.car)
    root = model.body("chassis").id
    x_cg, z_cg = float(data.subtree_com[root][0]), float(data.subtree_com[root][2])
    x = [float(data.xpos[model.body(f"{c}_corner").id][0]) for c in CORNERS]
    x_f, x_r = 0.5 * (x[0] + x[1]), 0.5 * (x[2] + x[3])
    L, W = x_f - x_r, mass * GRAVITY
    front = 0.5 * W * (x_cg - x_r) / L
    rear = 0.5 * W * (x_f - x_cg) / L
    dfz = 0.5 * W * z_cg / L  # per wheel, at 1 g: braking on the front, driving on the rear
    return (front, front, rear, rear), (dfz,) * 4


def _vehicle(traj: Trajectory) -> tuple[float, str | None]:
    """Mass [kg] and model file of the trajectory's car; the shipped car's defaults when
    ``meta`` has none (a synthetic trajectory)."""
    from models.car import CarParams  # lazy: mujoco

    car = traj.meta.get("car")
    mass = CarParams().mass
    if isinstance(car, dict) and "mass" in car:
        mass = float(car["mass"])
    f = traj.meta.get("model_file")
    return mass, f if isinstance(f, str) else None


def perturbation_bound(
    traj: Trajectory,
    *,
    form: str = "plain",
    radius: Any = None,
    inertia: Any = None,
    torque: Any = None,
) -> np.ndarray:
    r"""The bound ``P`` [rad/s^2] on the perturbation the injection covers, shape ``(4,)``.

    Parameters
    ----------
    traj : Trajectory
        Gives the car (``meta["car"]["mass"]``, ``meta["model_file"]``, ``meta["tire"]``),
        the plant's radius and inertia and, in the feedforward form, the torques.
    form : {"plain", "feedforward"}
        ``plain``: :math:`\mu_{max}F_{z,max}\hat r/\hat J`; ``feedforward``: also
        :math:`\max_t|C_m - T|/\hat J` (module docstring).
    radius, inertia : array_like, shape (4,), optional
        The observer's :math:`\hat r` [m], :math:`\hat J` [kg m^2] (default the plant's).
    torque : array_like, shape (N, 4), optional
        The net torque :math:`C_m - T` the ECU knows [N m] (default the trajectory's).
    """
    check_choice("perturbation_bound", "form", form, FORMS)
    r = np.broadcast_to(np.asarray(traj.radius if radius is None else radius, float), (4,))
    J = np.broadcast_to(np.asarray(traj.inertia if inertia is None else inertia, float), (4,))
    mass, model_file = _vehicle(traj)
    P = plain_bound(mass, r, J, model_file=model_file, mu=mu_max(traj))
    if form == "feedforward":
        net = traj.drive_torque - traj.brake_torque if torque is None else torque
        net = np.asarray(net, dtype=float)
        if net.ndim != 2 or net.shape[1] != 4:
            raise InputError(f"torque must have shape (N, 4), got {net.shape}")
        P = np.maximum(P, np.max(np.abs(net), axis=0) / J)
    return P


def ceiling(gains: Any, bound: Any, margin: float = MARGIN) -> np.ndarray:
    r"""The physics ceiling of an adaptive gain set, ``(B, 4)``, in the gain's own units.

    ``alpha_max`` [rad^0.5/s] of :class:`smo.AdaptiveSOSMOGains` or ``lambda1_max``
    [rad/s] of :class:`smo.AdaptiveFOSMOGains` (module docstring: the maps), for the
    perturbation bound ``bound`` [rad/s^2], shape ``(4,)`` (:func:`perturbation_bound`);
    never below the floor.
    """
    if not isinstance(gains, AdaptiveSOSMOGains | AdaptiveFOSMOGains):
        raise InputError(
            f"a ceiling from physics is for {', '.join(CEILING_FIELDS)} gains, "
            f"got {type(gains).__name__}"
        )
    P = margin * np.broadcast_to(np.asarray(bound, dtype=float), (4,))
    n = gains.n_settings

    def field(name: str) -> np.ndarray:
        return np.broadcast_to(getattr(gains, name), (n, 4))

    if isinstance(gains, AdaptiveSOSMOGains):
        eps, lam, lo = field("eps"), field("lam"), field("alpha_min")
        return np.maximum(lo, (P - lam - 4.0 * eps * eps) / (2.0 * eps))
    return np.maximum(field("lambda1_min"), P / field("r21"))


def with_ceiling(gains: Any, traj: Trajectory, **bound_options: Any) -> Any:
    """``gains`` with an absent ceiling filled from physics (:func:`ceiling` of
    :func:`perturbation_bound` with ``bound_options``); any other gains unchanged."""
    name = CEILING_FIELDS.get(getattr(gains, "kind", ""))
    if name is None or getattr(gains, name) is not None:
        return gains
    top = ceiling(gains, perturbation_bound(traj, **bound_options))
    return gains.replace(**{name: top})
