r"""The ground-truth car: loading ``car.xml``, its parameters, and its names resolved once.

``car.xml`` (beside this file) holds the geometry, the suspension, the wheels and the
sensors; :class:`CarParams` holds what a study varies (total mass, the road-load terms,
the effective rolling radius). :func:`build_model` turns both into an ``MjModel`` through
``mujoco.MjSpec`` (so a mass variant is the same model with other numbers), and
:class:`CarLayout` resolves every joint, body, actuator and sensor the simulation needs
**by name** once, as slices of MuJoCo's flat arrays.

Static equilibrium
------------------
The suspension spring references are set from the static corner loads so that the car
at rest sits at suspension travel ``q = 0`` for any mass: for a corner carrying the sprung
load :math:`F_s` on a spring of stiffness :math:`k`,

.. math:: q_{ref} = -F_s / k, \qquad
          F_{s,front} = \tfrac12 m_s g \frac{x_{cg} - x_r}{x_f - x_r}, \quad
          F_{s,rear} = \tfrac12 m_s g \frac{x_f - x_{cg}}{x_f - x_r}

with the sprung (chassis) mass :math:`m_s` and the axle positions :math:`x_f, x_r`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import limits
from .errors import InputError
from .validate import check_choice

#: The MJCF shipped with the package.
CAR_XML: Path = Path(__file__).with_name("car.xml")

#: Corner prefixes in the order of ``models.WHEELS`` (FL, FR, RL, RR).
CORNERS: tuple[str, ...] = ("fl", "fr", "rl", "rr")

GRAVITY = 9.81
ROLLING_RESISTANCE_MODES = ("body", "wheel")


@dataclass(frozen=True)
class CarParams:
    """What a study varies about the car (the rest lives in ``car.xml``).

    Parameters
    ----------
    mass : float
        Total vehicle mass [kg], in [500, 3000] and > the unsprung mass of the model
        (140 kg). The chassis mass (and its inertia, proportionally) absorbs the
        difference.
    radius : float
        Effective rolling radius ``r`` [m], in [0.2, 0.4]: the slip kinematics use
        ``omega r`` and the tire force is applied ``r`` below the hub, so ``r`` is also
        the exact moment arm of ``fx`` about the spin axis.
    drag_area : float
        ``c_d A`` [m^2], in [0, 2], aerodynamic drag ``F = 1/2 rho c_d A v^2`` on the
        chassis.
    air_density : float
        ``rho`` [kg/m^3], in [0.5, 1.5].
    rolling_resistance : float
        ``f_rr`` [-], in [0, 0.05]; ``None`` takes the tire's
        ``TireParams.rolling_resistance``.

    The ranges and their reasons: :data:`models.limits.RANGES`.
    rolling_resistance_on : str
        ``"wheel"`` (default): the moment ``f_rr fz r`` acts on each spin joint
        (``models.tire.rolling_moment``), as the tire's hysteresis does: the contact
        force ``fx`` (the truth an estimator is scored on) of a free-rolling wheel is
        then about ``-f_rr fz`` (-29 N on a 2.4 kN rear wheel). The observers' nominal
        model carries the moment with the static load (:func:`static_loads`,
        ``smo.wheel_model``), so only ``f_rr (fz - fz_static)`` is unmodelled.
        ``"body"``: rolling resistance ``f_rr sum(fz)`` is part of the road load on the
        chassis (the coast-down model), so a free-rolling wheel carries no force and
        the observers' model has no moment (docs/ring.md, "Rolling resistance on the
        wheel").
    """

    mass: float = 1200.0
    radius: float = 0.29
    drag_area: float = 0.64
    air_density: float = 1.2
    rolling_resistance: float | None = None
    rolling_resistance_on: str = "wheel"

    def __post_init__(self) -> None:
        for name in ("mass", "radius", "drag_area", "air_density", "rolling_resistance"):
            limits.check("CarParams", name, getattr(self, name))
        modes = ROLLING_RESISTANCE_MODES
        check_choice("CarParams", "rolling_resistance_on", self.rolling_resistance_on, modes)


def read_xml(path: str | os.PathLike[str] | None = None) -> tuple[Path, bytes]:
    """The MJCF file's path and bytes; a missing file raises ``InputError`` naming it."""
    p = CAR_XML if path is None else Path(path)
    try:
        return p, p.read_bytes()
    except OSError as exc:
        raise InputError(f"car model {str(p)!r} cannot be read: {exc.strerror}") from None


def xml_sha256(data: bytes) -> str:
    """Hex sha256 of the model XML bytes (recorded in ``Trajectory.meta``)."""
    return hashlib.sha256(data).hexdigest()


def _parse(data: bytes, p: Path) -> mujoco.MjSpec:
    """``MjSpec`` of the XML; parse errors become ``InputError`` naming the file."""
    try:
        spec = mujoco.MjSpec.from_string(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        msg = " ".join(str(exc).split())
        raise InputError(f"car model {str(p)!r} is not valid MJCF: {msg}") from None
    spec.modelfiledir = str(p.parent)
    return spec


@functools.lru_cache(maxsize=8)
def _base_info(data: bytes, path: str) -> dict:
    """Masses, axle positions and spring rates of the model as written (compiled once)."""
    p = Path(path)
    spec = _parse(data, p)
    try:
        base = spec.compile()
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        raise InputError(f"car model {str(p)!r} is not valid MJCF: {msg}") from None
    try:
        cid = base.body("chassis").id
        corners = {c: base.body(f"{c}_corner").id for c in CORNERS}
        k = {c: float(base.jnt_stiffness[base.joint(f"{c}_susp").id]) for c in CORNERS}
    except KeyError as exc:
        raise InputError(f"car model {str(p)!r} lacks the element {exc}") from None
    return {
        "total": float(mujoco.mj_getTotalmass(base)),
        "m_chassis": float(base.body_mass[cid]),
        "x_cg": float(base.body_ipos[cid][0]),
        "x_f": float(base.body_pos[corners["fl"]][0]),
        "x_r": float(base.body_pos[corners["rl"]][0]),
        "k": k,
        "unsprung": {c: float(base.body_subtreemass[i]) for c, i in corners.items()},
    }


def build_model(
    car: CarParams, path: str | os.PathLike[str] | None = None, *, dt: float = 1e-3
) -> mujoco.MjModel:
    """Compile the car for ``car`` and time step ``dt``.

    Parameters
    ----------
    car : CarParams
        Mass and the rest; the chassis mass and inertia are scaled to give ``car.mass``.
    path : path, optional
        An MJCF other than the shipped ``car.xml``; it must define the names of
        :class:`CarLayout`.
    dt : float
        ``opt.timestep`` [s].

    Returns
    -------
    mujoco.MjModel

    Raises
    ------
    InputError
        The file is missing or MuJoCo cannot parse/compile it (the message names the
        file and quotes MuJoCo), a required name is missing, or the mass is not above
        the unsprung mass.
    """
    p, data = read_xml(path)
    info = _base_info(data, str(p))
    spec = _parse(data, p)
    unsprung = info["total"] - info["m_chassis"]
    if car.mass <= unsprung:
        raise InputError(
            f"mass must be > the unsprung mass {unsprung:.0f} kg of {p.name}, got {car.mass!r}"
        )
    m_chassis = car.mass - unsprung
    chassis = spec.body("chassis")
    chassis.mass = m_chassis
    chassis.inertia = np.asarray(chassis.inertia) * (m_chassis / info["m_chassis"])
    # static corner loads -> spring references (equilibrium at q = 0)
    for c, load in zip(CORNERS, _sprung_loads(info, m_chassis)):
        spec.joint(f"{c}_susp").springref = -load / info["k"][c]
    spec.option.timestep = dt
    try:
        return spec.compile()
    except ValueError as exc:  # pragma: no cover - the base compiled already
        raise InputError(f"car model {str(p)!r}: {' '.join(str(exc).split())}") from None


def _sprung_loads(info: dict, m_chassis: float) -> np.ndarray:
    """The static sprung load ``F_s`` [N] on each corner (FL, FR, RL, RR): module docstring."""
    share_f = (info["x_cg"] - info["x_r"]) / (info["x_f"] - info["x_r"])
    share = np.array([share_f, share_f, 1.0 - share_f, 1.0 - share_f])
    return 0.5 * m_chassis * GRAVITY * share


def static_loads(car: CarParams, path: str | os.PathLike[str] | None = None) -> np.ndarray:
    r"""The static normal load of each wheel (FL, FR, RL, RR) of the car at rest [N].

    .. math:: F_{z,static} = F_s + m_{u} g

    with the sprung corner load :math:`F_s` of the module docstring and the corner's
    unsprung mass :math:`m_u` (corner, knuckle and wheel bodies of the MJCF). What an ECU
    knows of the loads from the nominal mass and the axle distribution alone: the
    observers' nominal rolling-resistance moment uses it (:mod:`smo.wheel_model`), not
    the dynamic ``fz``.

    Returns
    -------
    ndarray, shape (4,)
    """
    p, data = read_xml(path)
    info = _base_info(data, str(p))
    m_chassis = car.mass - (info["total"] - info["m_chassis"])
    unsprung = np.array([info["unsprung"][c] for c in CORNERS])
    return _sprung_loads(info, m_chassis) + unsprung * GRAVITY


def _block(model: mujoco.MjModel, kind: str, names: list[str]) -> slice:
    """Slice of the flat array for ``names`` (contiguous, in this order), resolved by name."""
    if kind == "sensor":
        adr = [int(model.sensor(n).adr[0]) for n in names]
        dim = [int(model.sensor(n).dim[0]) for n in names]
    elif kind == "actuator":
        adr = [int(model.actuator(n).id) for n in names]
        dim = [1] * len(names)
    else:  # pragma: no cover
        raise ValueError(kind)
    for a0, d0, a1 in zip(adr, dim, adr[1:]):
        if a1 != a0 + d0:
            raise InputError(
                f"car model: {kind}s {', '.join(names)} must be declared consecutively"
            )
    return slice(adr[0], adr[-1] + dim[-1])


@dataclass(frozen=True)
class CarLayout:
    """Names of ``car.xml`` resolved to array slices/ids once (never raw indices in logic).

    Attributes are slices into ``sensordata`` (``s_*``), ``ctrl`` (``a_*``), ids of bodies
    and the spin-joint constants ``radius`` and ``inertia`` (4,). ``inertia`` is the
    spin joint's diagonal of the mass matrix (``dof_M0``), i.e. the wheel inertia about
    its own hinge axis.
    """

    s_phi: slice
    s_omega: slice
    s_heading: slice
    s_hub_vel: slice
    s_hub_pos: slice
    s_delta: slice
    s_chassis: slice
    s_chassis_pos: slice
    s_rear_axle: slice
    s_chassis_heading: slice
    s_chassis_vel: slice
    s_chassis_quat: slice
    s_fz: slice
    s_acc: slice
    s_fz_acc: slice
    a_steer: slice
    a_torque: slice
    wheel_bodies: tuple[int, ...]
    chassis_body: int
    spin_qpos: tuple[int, ...]
    spin_dof: tuple[int, ...]
    inertia: np.ndarray
    wheelbase: float
    total_mass: float
    unsprung_mass: float

    @classmethod
    def of(cls, model: mujoco.MjModel) -> CarLayout:
        """Resolve the layout of a compiled car model."""
        try:

            def s(name: str) -> slice:
                return _block(model, "sensor", [f"{c}_{name}" for c in CORNERS])

            chassis_names = [
                "chassis_pos",
                "rear_axle_pos",
                "chassis_heading",
                "chassis_vel",
                "chassis_quat",
            ]
            one = {n: _block(model, "sensor", [n]) for n in chassis_names + ["chassis_acc"]}
            s_fz = s("fz")
            s_acc = one["chassis_acc"]
            if s_acc.start != s_fz.stop:
                raise InputError("car model: sensor chassis_acc must follow the *_fz sensors")
            spin = [model.joint(f"{c}_spin") for c in CORNERS]
            dof = tuple(int(j.dofadr[0]) for j in spin)
            front = model.body("fl_corner").pos[0]
            rear = model.body("rl_corner").pos[0]
            cid = model.body("chassis").id
            total = float(mujoco.mj_getTotalmass(model))
            return cls(
                s_phi=s("phi"),
                s_omega=s("omega"),
                s_heading=s("heading"),
                s_hub_vel=s("hub_vel"),
                s_hub_pos=s("hub_pos"),
                s_delta=_block(model, "sensor", ["fl_delta", "fr_delta"]),
                s_chassis=_block(model, "sensor", chassis_names),
                s_chassis_pos=one["chassis_pos"],
                s_rear_axle=one["rear_axle_pos"],
                s_chassis_heading=one["chassis_heading"],
                s_chassis_vel=one["chassis_vel"],
                s_chassis_quat=one["chassis_quat"],
                s_fz=s_fz,
                s_acc=s_acc,
                s_fz_acc=slice(s_fz.start, s_acc.stop),
                a_steer=_block(model, "actuator", ["fl_steer_servo", "fr_steer_servo"]),
                a_torque=_block(model, "actuator", [f"{c}_torque" for c in CORNERS]),
                wheel_bodies=tuple(int(model.body(f"{c}_wheel").id) for c in CORNERS),
                chassis_body=int(cid),
                spin_qpos=tuple(int(j.qposadr[0]) for j in spin),
                spin_dof=dof,
                inertia=np.array([model.dof_M0[i] for i in dof]),
                wheelbase=float(front - rear),
                total_mass=total,
                unsprung_mass=total - float(model.body_mass[cid]),
            )
        except KeyError as exc:
            raise InputError(f"car model lacks the named element {exc}") from None


def with_params(car: CarParams, **changes: Any) -> CarParams:
    """A copy of ``car`` with some fields replaced (validated again)."""
    return dataclasses.replace(car, **changes)
