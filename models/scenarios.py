r"""Driving scenarios as data, in a registry (dm_control's task-registry pattern).

A :class:`Scenario` says what the driver is asked to do and on which road: the target
speed profile (:class:`SpeedPhase` list), the path to follow (:class:`Straight`,
:class:`Chicane`), the road surface along the road (``surfaces``), the starting speed
and the car's mass. Variants are the same scenario with other numbers
(:meth:`Scenario.replace`, or ``models.simulate(name, mass=..., mu=..., speed=...)``).

Registered: ``chicane-60``, ``chicane-80`` (the paper's test, sec. 5.2: a chicane at
constant 60 / 80 km/h on a plane road), ``chicane-100`` (the same at 100 km/h, with
longer transitions), ``straight-60``, ``accelerate``, ``brake``, ``mu-step``,
``drive-cycle`` (stop-and-go: throttle and brake steps at 0.15-0.45 g) and
``brake-in-turn`` (0.4 g braking in a 150 m radius turn, 1.6 s after turn-in); and the
slip-control manoeuvres, where the car's ABS or traction control cycles the slip
(``models.slip_control``): ``abs-dry``, ``abs-wet``, ``abs-mu-jump``, ``abs-split``
(split mu, the driver holding the lane) and ``tcs-ice`` (a launch on ice).

Force events
------------
:meth:`Scenario.events` lists the instants [s] where the scenario changes the tire force
on purpose: every change of the target acceleration (a speed phase starting, a ramp
reaching its ``v_stop``, the target speed reaching 0) and every change of the road's
friction (a surface boundary with another peak mu, at the time the target-speed profile
puts the car's origin there; the front wheels cross about 1 m earlier). They are the
instants the *driver* or the *road* changes; the force follows within the torque
actuator's lag (0.05 s), later where the drive torque saturates (``accelerate``: the car
reaches 100 km/h ~0.2 s after its target does). The simulation writes them to
``Trajectory.meta["events"]`` (``smo.metrics`` scores the recovery after each).

Rolling resistance
------------------
The rolling-resistance moment acts on each spin joint by default
(``rolling_resistance_on="wheel"``, ``models.car.CarParams``): a free-rolling wheel's
contact force is about ``-f_rr fz``. The observers' model knows the moment at the
wheel's static load (``smo.wheel_model``), so what is left of it in the unmodelled term
:math:`\mu` of the paper's wheel model :math:`\dot\omega = f + U F_x - \mu` is the load
transfer's share, :math:`f_{rr}(F_z - F_{z,static})`. The override
``rolling_resistance_on="body"`` (``smo-tune simulate --set rolling_resistance_on=body``)
puts it on the chassis instead, and the observers' model then has none.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import limits
from .errors import InputError
from .tire import surface
from .validate import check_choice

#: Values of :attr:`Scenario.slip_control` (``models.slip_control``).
SLIP_CONTROL = ("off", "abs", "tcs", "abs+tcs")

KMH = 1.0 / 3.6


@dataclass(frozen=True)
class Straight:
    """A straight road along +x (``y = 0``)."""

    def lateral(self, x: np.ndarray) -> np.ndarray:
        """Path offset ``y(x)`` [m], shape of ``x``."""
        return np.zeros_like(x)


@dataclass(frozen=True)
class Chicane:
    r"""A lane change out and back along +x (a double lane change).

    Raised-cosine transitions of length ``transition`` from ``y = 0`` to ``y = offset``
    starting at ``x = start``, a ``hold`` at the offset, and back:

    .. math:: y(s) = \tfrac{w}{2}\,\big(1 - \cos(\pi s / L)\big), \quad 0 \le s \le L

    whose peak curvature :math:`\tfrac{w}{2}(\pi/L)^2` sets the peak lateral
    acceleration :math:`v^2 \tfrac{w}{2} (\pi/L)^2` (2.6 m/s^2 at 60 km/h, 4.6 at 80
    km/h for the defaults).

    Parameters
    ----------
    start, transition, hold : float
        [m], ``start >= 0``, ``5 <= transition <= 1000``, ``hold >= 0``.
    offset : float
        Lateral offset ``w`` [m] (positive to the left), ``|w| <= 20``.
    """

    start: float = 30.0
    transition: float = 40.0
    hold: float = 20.0
    offset: float = 3.0

    def __post_init__(self) -> None:
        for name in ("start", "transition", "hold", "offset"):
            limits.check("Chicane", name, getattr(self, name), f"Chicane.{name}")

    def lateral(self, x: np.ndarray) -> np.ndarray:
        """Path offset ``y(x)`` [m], shape of ``x``."""
        x = np.asarray(x, dtype=float)
        L, w = self.transition, self.offset
        s1 = np.minimum(np.maximum((x - self.start) * (1.0 / L), 0.0), 1.0)
        s2 = np.minimum(np.maximum((x - (self.start + L + self.hold)) * (1.0 / L), 0.0), 1.0)
        return 0.5 * w * (np.cos(np.pi * s2) - np.cos(np.pi * s1))

    def peak_curvature(self) -> float:
        """:math:`\\tfrac{w}{2}(\\pi/L)^2` [1/m]."""
        return 0.5 * abs(self.offset) * (math.pi / self.transition) ** 2


@dataclass(frozen=True)
class Turn:
    r"""A straight, then a constant-radius turn to the left, then the arc's tangent.

    With :math:`s = x - x_0` (``start``) and :math:`s_1 = R \sin\theta` (``radius``,
    ``angle``):

    .. math::

        y(s) = R - \sqrt{R^2 - \min(s, s_1)^2} + \max(s - s_1, 0)\tan\theta,
        \quad s \ge 0

    (0 before ``start``): curvature :math:`1/R` over the arc, lateral acceleration
    :math:`v^2 / R` (3.3 m/s^2 at 80 km/h for the default 150 m).

    Parameters
    ----------
    start : float
        Turn-in point [m], >= 0.
    radius : float
        ``R`` [m], in [5, 1e4] (``models.limits``).
    angle : float
        Heading change over the arc [rad], in (0, 1.2].
    """

    start: float = 30.0
    radius: float = 150.0
    angle: float = 0.8

    def __post_init__(self) -> None:
        for name in ("start", "radius", "angle"):
            limits.check("Turn", name, getattr(self, name), f"Turn.{name}")

    def lateral(self, x: np.ndarray) -> np.ndarray:
        """Path offset ``y(x)`` [m], shape of ``x``."""
        R = self.radius
        s = np.maximum(np.asarray(x, dtype=float) - self.start, 0.0)
        s1 = R * math.sin(self.angle)
        sa = np.minimum(s, s1)
        return (R - np.sqrt(R * R - sa * sa)) + (s - sa) * math.tan(self.angle)

    def peak_curvature(self) -> float:
        """:math:`1/R` [1/m]."""
        return 1.0 / self.radius


PATHS: dict[str, type] = {"straight": Straight, "chicane": Chicane, "turn": Turn}


def coerce_path(value: object) -> Straight | Chicane | Turn:
    """A path from a path object or a table ``{"kind": "Chicane", "offset": 2.0, ...}``
    (``kind`` one of Straight, Chicane, Turn; the other keys its fields, defaults for
    the rest): the form :meth:`Scenario.to_dict` writes and a ``--set path=...`` takes."""
    if isinstance(value, (Straight, Chicane, Turn)):
        return value
    form = '{"kind": "Straight" | "Chicane" | "Turn", <field>: <value>, ...}'
    if not isinstance(value, dict) or str(value.get("kind", "")).lower() not in PATHS:
        raise InputError(f"a path must be {form}, got {value!r}")
    cls = PATHS[str(value["kind"]).lower()]
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(value) - fields - {"kind"})
    if unknown:
        raise InputError(
            f"a {cls.__name__} path has no field {', '.join(map(repr, unknown))}; valid: "
            f"{', '.join(sorted(fields)) or 'none'}"
        )
    return cls(**{k: v for k, v in value.items() if k != "kind"})


@dataclass(frozen=True)
class SpeedPhase:
    """From ``t_start`` on, change the target speed at ``accel`` until it reaches ``v_stop``.

    Parameters
    ----------
    t_start : float
        [s], >= 0.
    accel : float
        Target acceleration [m/s^2] (negative: braking), within +-2 g.
    v_stop : float or None
        Target speed [m/s] at which the ramp ends, in [0, 70]; ``None``: no end (until
        the next phase).
    """

    t_start: float
    accel: float
    v_stop: float | None = None

    def __post_init__(self) -> None:
        for name in ("t_start", "accel", "v_stop"):
            limits.check("SpeedPhase", name, getattr(self, name), f"phases.{name}")

    @classmethod
    def coerce(cls, value: object) -> SpeedPhase:
        """A phase from a :class:`SpeedPhase`, ``[t_start, accel(, v_stop)]`` or a table
        ``{t_start, accel, v_stop}`` (the forms of a ``--set`` or a study file)."""
        if isinstance(value, SpeedPhase):
            return value
        if isinstance(value, (list, tuple)) and len(value) in (2, 3):
            return cls(*value)
        if isinstance(value, dict) and {"t_start", "accel"} <= set(value) <= {
            "t_start",
            "accel",
            "v_stop",
        }:
            return cls(**value)
        raise InputError(
            f"a phase must be [t_start, accel] or [t_start, accel, v_stop], got {value!r}"
        )


@dataclass(frozen=True)
class Scenario:
    """A driving scenario (module docstring).

    Every number is checked against its range in :data:`models.limits.RANGES` (the
    reasons are there; ``smo-tune simulate --ranges`` prints them).

    Parameters
    ----------
    name, description : str
        Registry key and a one-line description.
    duration : float
        Simulated time [s], > 0 (``models.simulate`` caps ``duration / dt`` samples).
    speed : float
        Initial and initial target speed [m/s], in [0, 70]: the car starts rolling at it
        (wheels spinning at ``speed / r``). The target profile stays within 70 m/s too.
    phases : tuple of SpeedPhase
        Target-speed changes; none: constant ``speed``. Lists ``[t_start, accel]`` or
        ``[t_start, accel, v_stop]`` are accepted and become :class:`SpeedPhase`.
    path : Straight, Chicane or Turn
        The line the steering follows (pure pursuit); a table ``{"kind": "Chicane",
        "offset": 2.0}`` is accepted (:func:`coerce_path`).
    surfaces : tuple of (x_start, surface name)
        Road surface from ``x_start`` [m] (>= 0) on (sorted); names from
        ``models.tire.SURFACES``.
    mu : float or None
        If set, one friction coefficient for the whole road, replacing ``surfaces``, in
        [0.05, 1.5].
    mass : float
        Total vehicle mass [kg], in [500, 3000].
    initial_height : float
        Start the car this far above its static ride height [m] (a drop test), in
        [0, 0.15].
    mu_noise : float
        Relative standard deviation of a random friction texture along the road (1 m
        cells, drawn from ``seed``), in [0, 0.5); 0 (default) gives the deterministic road.
    mu_split : float
        The friction of the road's right half (``y < 0``, right of the straight path's
        line) as a share of the left's, in [0.05, 1]: a split-mu road (``abs-split``);
        1 (default): one friction across the road.
    slip_control : str
        The car's slip controllers in this run (:mod:`models.slip_control`): ``"off"``
        (default), ``"abs"``, ``"tcs"`` or ``"abs+tcs"``.
    """

    name: str
    description: str
    duration: float
    speed: float
    phases: tuple[SpeedPhase, ...] = ()
    path: Straight | Chicane | Turn = field(default_factory=Straight)
    surfaces: tuple[tuple[float, str], ...] = ((0.0, "dry"),)
    mu: float | None = None
    mass: float = 1200.0
    initial_height: float = 0.0
    mu_noise: float = 0.0
    mu_split: float = 1.0
    slip_control: str = "off"

    def __post_init__(self) -> None:
        own = f"Scenario({self.name!r})"

        def bad(name: str, valid: str, value: object) -> InputError:
            return InputError(f"{own}.{name} must be {valid}, got {value!r}")

        for name in ("duration", "speed", "mass", "mu", "mu_noise", "initial_height", "mu_split"):
            limits.check(own, name, getattr(self, name))
        check_choice(own, "slip_control", self.slip_control, SLIP_CONTROL)
        # lists from a --set or a study file become the tuples / objects of the fields
        try:
            path = coerce_path(self.path)
        except InputError as exc:
            raise InputError(f"{own}.path: {exc}") from None
        if not isinstance(self.phases, (list, tuple)):
            raise bad(
                "phases", "a list of [t_start, accel] or [t_start, accel, v_stop]", self.phases
            )
        phases = []
        for i, ph in enumerate(self.phases):
            try:
                phases.append(SpeedPhase.coerce(ph))
            except InputError as exc:
                raise InputError(f"{own}.phases[{i}]: {exc}") from None
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "phases", tuple(phases))
        object.__setattr__(self, "surfaces", _surfaces(own, self.surfaces))
        v_peak, t_peak = self.peak_target_speed()
        if v_peak > limits.SPEED_MAX:
            raise InputError(
                f"{own}: the target speed reaches {v_peak:.4g} m/s ({v_peak * 3.6:.0f} km/h) "
                f"at t = {t_peak:.4g} s; at most {limits.SPEED_MAX:g} m/s (252 km/h)"
            )

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-able parameters (for ``Trajectory.meta`` and the cache key)."""
        d = dataclasses.asdict(self)
        d["path"] = {"kind": type(self.path).__name__, **dataclasses.asdict(self.path)}
        return d

    # -- derived profiles ----------------------------------------------------------
    def _ramps(self) -> list[tuple[float, float, float, float]]:
        """``(t_start, t_end, v_start, accel)`` of each phase in time order (closed form):
        the target ramps at ``accel`` from ``t_start`` until ``t_end`` (its ``v_stop`` or
        the next phase, ``inf`` for the last without ``v_stop``), then holds."""
        phases = sorted(self.phases, key=lambda p: p.t_start)
        out = []
        v0 = float(self.speed)
        for i, ph in enumerate(phases):
            t1 = phases[i + 1].t_start if i + 1 < len(phases) else math.inf
            if ph.accel != 0 and ph.v_stop is not None:
                t_end = min(t1, ph.t_start + max(0.0, (ph.v_stop - v0) / ph.accel))
            else:
                t_end = t1
            out.append((ph.t_start, t_end, v0, ph.accel))
            dur = (t_end if math.isfinite(t_end) else t1) - ph.t_start
            if math.isfinite(dur):
                v0 = v0 + ph.accel * dur
        return out

    def target_speed(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Target speed ``v_ref`` [m/s] and its slope ``a_ref`` [m/s^2] at times ``t`` (N,).

        The ramps are integrated in closed form per phase, so the profile does not
        depend on the sampling.
        """
        t = np.asarray(t, dtype=float)
        v = np.full_like(t, self.speed)
        a = np.zeros_like(t)
        for t_start, t_end, v0, accel in self._ramps():
            m = t >= t_start
            tau = np.clip(t[m] - t_start, 0.0, t_end - t_start)
            v[m] = v0 + accel * tau
            a[m] = np.where(t[m] < t_end, accel, 0.0)
        np.maximum(v, 0.0, out=v)
        a[v <= 0.0] = 0.0
        return v, a

    def peak_target_speed(self) -> tuple[float, float]:
        """The highest target speed [m/s] over ``[0, duration]`` and when [s] (exact: the
        profile is piecewise linear between its ramps' ends)."""
        cands = {0.0, float(self.duration)}
        for t_start, t_end, _, _ in self._ramps():
            cands.update(t for t in (t_start, t_end) if 0.0 <= t <= self.duration)
        times = np.array(sorted(cands))
        v, _ = self.target_speed(times)
        k = int(np.argmax(v))
        return float(v[k]), float(times[k])

    def events(self) -> tuple[float, ...]:
        """Force events [s] in ``(0, duration)``, sorted (module docstring, "Force events").

        Target-acceleration changes: the candidates ``t_start`` and ``t_end`` of every
        ramp and the instant a falling target reaches 0, kept where :meth:`target_speed`'s
        ``a_ref`` differs 1 us before and after. Friction changes: the surface boundaries
        whose peak mu differs from the surface before (none when ``mu`` is set), at the
        time ``x_ref(t) = x_start`` for the distance ``x_ref`` travelled at the target
        speed (trapezoidal integral on a 1 ms grid, interpolated).
        """
        cands: set[float] = set()
        for t_start, t_end, v0, accel in self._ramps():
            cands.update((t_start, t_end))
            if accel < 0 and v0 > 0:
                cands.add(t_start - v0 / accel)
        eps = 1e-6
        times = sorted(c for c in cands if 0.0 < c < self.duration)
        if times:
            _, a_before = self.target_speed(np.array(times) - eps)
            _, a_after = self.target_speed(np.array(times) + eps)
            times = [c for c, b, a in zip(times, a_before, a_after) if a != b]
        if self.mu is None and len(self.surfaces) > 1:
            grid = np.linspace(0.0, self.duration, int(round(self.duration / 1e-3)) + 1)
            v, _ = self.target_speed(grid)
            x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(grid))])
            mus = [surface(name).mu for _, name in self.surfaces]
            for (x_s, _), mu_prev, mu in zip(self.surfaces[1:], mus, mus[1:]):
                if mu != mu_prev and 0.0 < x_s < x[-1]:
                    t_x = float(np.interp(x_s, x, grid))
                    if 0.0 < t_x < self.duration:
                        times.append(t_x)
        return tuple(sorted(float(t) for t in times))


def _surfaces(own: str, value: object) -> tuple[tuple[float, str], ...]:
    """``surfaces`` checked and as a tuple of ``(x_start, name)``."""

    form = "a non-empty list of [x_start, surface name], sorted by x_start"
    if not isinstance(value, (list, tuple)) or not value:
        raise InputError(f"{own}.surfaces must be {form}, got {value!r}")
    out = []
    for i, item in enumerate(value):
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise InputError(f"{own}.surfaces[{i}] must be [x_start, surface name], got {item!r}")
        x = limits.check(own, f"surfaces[{i}].x_start", item[0], "surfaces.x_start")
        surface(item[1])
        out.append((float(x), str(item[1])))  # type: ignore[arg-type]
    if [x for x, _ in out] != sorted(x for x, _ in out):
        raise InputError(f"{own}.surfaces must be {form}, got {value!r}")
    return tuple(out)


def _chicane(kmh: float, path: Chicane | None = None, note: str = "") -> Scenario:
    return Scenario(
        name=f"chicane-{kmh:.0f}",
        description=(
            f"paper sec. 5.2: chicane (3 m out and back{note}) at constant {kmh:.0f} km/h, "
            "plane dry road, 12 s"
        ),
        duration=12.0,
        speed=kmh * KMH,
        path=path or Chicane(),
    )


G = 9.81  # [m/s^2] per g of the scenario descriptions

#: stop-and-go: throttle and brake steps between 15 and 70 km/h, 8 force events
_DRIVE_CYCLE = (
    SpeedPhase(1.0, 0.25 * G, 70.0 * KMH),
    SpeedPhase(5.5, -0.45 * G, 25.0 * KMH),
    SpeedPhase(9.5, 0.15 * G, 45.0 * KMH),
    SpeedPhase(14.0, -0.30 * G, 15.0 * KMH),
)

#: a full-pedal stop from 100 km/h to 10 km/h (the target falls at 1.5 g from 0.5 s)
_ABS_STOP = (SpeedPhase(0.5, -1.5 * G, 10.0 * KMH),)


def _abs(name: str, road: str, duration: float, **fields: Any) -> Scenario:
    return Scenario(
        name=name,
        description=f"ABS stop 100 -> 10 km/h, full pedal from 0.5 s, {road}, {duration:g} s",
        duration=duration,
        speed=100.0 * KMH,
        phases=_ABS_STOP,
        slip_control="abs",
        **fields,
    )


_SLIP_CONTROL = (
    _abs("abs-dry", "dry (mu 1)", 3.8),
    _abs("abs-wet", "wet (mu 0.5)", 7.0, mu=0.5),
    _abs(
        "abs-mu-jump",
        "dry, a wet patch (mu 0.7) at x 25-40 m, dry",
        4.0,
        surfaces=((0.0, "dry"), (25.0, "wet"), (40.0, "dry")),
    ),
    _abs(
        "abs-split",
        "split mu: left dry (1.0), right wet (0.5), the driver steering to hold the lane",
        5.0,  # reaches 10 km/h at 4.6 s: rolling resistance adds nothing to a mu-bound stop
        mu_split=0.5,
    ),
    Scenario(
        name="tcs-ice",
        description="traction control: full-throttle launch at 10 km/h on ice (mu 0.15), 5 s",
        duration=5.0,
        speed=10.0 * KMH,
        phases=(SpeedPhase(0.5, 3.0, 60.0 * KMH),),
        mu=0.15,
        slip_control="tcs",
    ),
)

_REGISTRY: dict[str, Scenario] = {
    s.name: s
    for s in (
        _chicane(60.0),
        _chicane(80.0),
        # 60 m transitions keep the peak lateral acceleration at 3.2 m/s^2 (the paper's
        # 40 m would ask for 7.1 m/s^2 at 100 km/h, 0.7 g)
        _chicane(100.0, Chicane(transition=60.0, hold=30.0), ", 60 m transitions"),
        Scenario(
            name="straight-60",
            description="straight line at constant 60 km/h, dry (free rolling), 5 s",
            duration=5.0,
            speed=60.0 * KMH,
        ),
        Scenario(
            name="accelerate",
            description="strong acceleration (drive torque saturated) 20 -> 100 km/h, dry, 8 s",
            duration=8.0,
            speed=20.0 * KMH,
            phases=(SpeedPhase(0.5, 4.0, 100.0 * KMH),),
        ),
        Scenario(
            name="brake",
            description="straight braking at 0.6 g from 100 to 20 km/h on dry asphalt, 6 s",
            duration=6.0,
            speed=100.0 * KMH,
            phases=(SpeedPhase(1.0, -0.6 * 9.81, 20.0 * KMH),),
        ),
        Scenario(
            name="mu-step",
            description="accelerating at 2.5 m/s^2 from 60 km/h over a wet patch (x 60-140 m)",
            duration=7.0,
            speed=60.0 * KMH,
            phases=(SpeedPhase(0.5, 2.5, 130.0 * KMH),),
            surfaces=((0.0, "dry"), (60.0, "wet"), (140.0, "dry")),
        ),
        Scenario(
            name="drive-cycle",
            description=(
                "stop-and-go on a dry straight: 40 -> 70 km/h at 0.25 g, brake to 25 at "
                "0.45 g, 45 at 0.15 g, brake to 15 at 0.3 g; 8 force events, 18 s"
            ),
            duration=18.0,
            speed=40.0 * KMH,
            phases=_DRIVE_CYCLE,
        ),
        Scenario(
            name="brake-in-turn",
            description=(
                "80 km/h into a 150 m radius left turn (3.3 m/s^2), braking at 0.4 g to "
                "30 km/h in the turn, dry, 8 s"
            ),
            duration=8.0,
            speed=80.0 * KMH,
            phases=(SpeedPhase(3.0, -0.4 * G, 30.0 * KMH),),
            path=Turn(start=30.0, radius=150.0, angle=0.8),
        ),
        # slip control: the driver stamps on the brake (1.5 g asked, the demand
        # saturates) or the throttle, and the car's ABS / TCS cycle the slip
        *_SLIP_CONTROL,
    )
}


def list_scenarios() -> list[str]:
    """Registered scenario names, in registration order."""
    return list(_REGISTRY)


def scenario(name: str | Scenario) -> Scenario:
    """The registered scenario ``name`` (a :class:`Scenario` passes through).

    Raises
    ------
    InputError
        Unknown name; the message lists the valid ones.
    """
    if isinstance(name, Scenario):
        return name
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown scenario {name!r}; valid: {', '.join(_REGISTRY)}") from None


def register(sc: Scenario) -> Scenario:
    """Add (or replace) a scenario in the registry; returns it."""
    _REGISTRY[sc.name] = sc
    return sc
