r"""Driving scenarios as data, in a registry (dm_control's task-registry pattern).

A :class:`Scenario` says what the driver is asked to do and on which road: the target
speed profile (:class:`SpeedPhase` list), the path to follow (:class:`Straight`,
:class:`Chicane`), the road surface along the road (``surfaces``), the starting speed
and the car's mass. Variants are the same scenario with other numbers
(:meth:`Scenario.replace`, or ``models.simulate(name, mass=..., mu=..., speed=...)``).

Registered: ``chicane-60``, ``chicane-80`` (the paper's test, sec. 5.2: a chicane at
constant 60 / 80 km/h on a plane road), ``accelerate``, ``brake``, ``mu-step``,
``straight-60``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError
from .validate import check_number, check_positive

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
        [m], ``start >= 0``, ``transition > 0``, ``hold >= 0``.
    offset : float
        Lateral offset ``w`` [m] (positive to the left).
    """

    start: float = 30.0
    transition: float = 40.0
    hold: float = 20.0
    offset: float = 3.0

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
class SpeedPhase:
    """From ``t_start`` on, change the target speed at ``accel`` until it reaches ``v_stop``.

    Parameters
    ----------
    t_start : float
        [s], >= 0.
    accel : float
        Target acceleration [m/s^2] (negative: braking).
    v_stop : float or None
        Target speed [m/s] at which the ramp ends; ``None``: no end (until the next phase).
    """

    t_start: float
    accel: float
    v_stop: float | None = None


@dataclass(frozen=True)
class Scenario:
    """A driving scenario (module docstring).

    Parameters
    ----------
    name, description : str
        Registry key and a one-line description.
    duration : float
        Simulated time [s], > 0.
    speed : float
        Initial and initial target speed [m/s], >= 0: the car starts rolling at it
        (wheels spinning at ``speed / r``).
    phases : tuple of SpeedPhase
        Target-speed changes; none: constant ``speed``.
    path : Straight or Chicane
        The line the steering follows (pure pursuit).
    surfaces : tuple of (x_start, surface name)
        Road surface from ``x_start`` [m] on (sorted); names from ``models.tire.SURFACES``.
    mu : float or None
        If set, one friction coefficient for the whole road, replacing ``surfaces``.
    mass : float
        Total vehicle mass [kg].
    initial_height : float
        Start the car this far above its static ride height [m] (a drop test).
    mu_noise : float
        Relative standard deviation of a random friction texture along the road (1 m
        cells, drawn from ``seed``); 0 (default) gives the deterministic road.
    """

    name: str
    description: str
    duration: float
    speed: float
    phases: tuple[SpeedPhase, ...] = ()
    path: Straight | Chicane = field(default_factory=Straight)
    surfaces: tuple[tuple[float, str], ...] = ((0.0, "dry"),)
    mu: float | None = None
    mass: float = 1200.0
    initial_height: float = 0.0
    mu_noise: float = 0.0

    def __post_init__(self) -> None:
        own = f"Scenario({self.name!r})"

        def bad(name: str, valid: str, value: object) -> InputError:
            return InputError(f"{own}.{name} must be {valid}, got {value!r}")

        check_positive(own, "duration", self.duration, unit="s")
        check_number(own, "speed", self.speed, lo=0.0, unit="m/s")
        check_positive(own, "mass", self.mass, unit="kg")
        check_number(own, "mu", self.mu, lo=0.0, lo_open=True, allow_none=True)
        check_number(own, "mu_noise", self.mu_noise, lo=0.0, hi=0.5, hi_open=True)
        check_number(own, "initial_height", self.initial_height, lo=0.0, unit="m")
        if not self.surfaces:
            raise bad("surfaces", "a non-empty list of (x_start, surface)", self.surfaces)
        from .tire import surface

        xs = [float(x) for x, _ in self.surfaces]
        if xs != sorted(xs):
            raise bad("surfaces", "sorted by x_start", self.surfaces)
        for _, s in self.surfaces:
            surface(s)
        for ph in self.phases:
            if not (_num(ph.t_start) and ph.t_start >= 0 and _num(ph.accel)):
                raise bad("phases", "SpeedPhase(t_start >= 0, accel, v_stop)", ph)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-able parameters (for ``Trajectory.meta`` and the cache key)."""
        d = dataclasses.asdict(self)
        d["path"] = {"kind": type(self.path).__name__, **dataclasses.asdict(self.path)}
        return d

    # -- derived profiles ----------------------------------------------------------
    def target_speed(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Target speed ``v_ref`` [m/s] and its slope ``a_ref`` [m/s^2] at times ``t`` (N,).

        The ramps are integrated in closed form per phase, so the profile does not
        depend on the sampling.
        """
        t = np.asarray(t, dtype=float)
        v = np.full_like(t, self.speed)
        a = np.zeros_like(t)
        phases = sorted(self.phases, key=lambda p: p.t_start)
        v0 = float(self.speed)
        for i, ph in enumerate(phases):
            t1 = phases[i + 1].t_start if i + 1 < len(phases) else math.inf
            if ph.accel != 0 and ph.v_stop is not None:
                t_end = min(t1, ph.t_start + max(0.0, (ph.v_stop - v0) / ph.accel))
            else:
                t_end = t1
            m = t >= ph.t_start
            tau = np.clip(t[m] - ph.t_start, 0.0, t_end - ph.t_start)
            v[m] = v0 + ph.accel * tau
            a[m] = np.where(t[m] < t_end, ph.accel, 0.0)
            dur = (t_end if math.isfinite(t_end) else t1) - ph.t_start
            if math.isfinite(dur):
                v0 = v0 + ph.accel * dur
        np.maximum(v, 0.0, out=v)
        a[v <= 0.0] = 0.0
        return v, a


def _num(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _chicane(kmh: float) -> Scenario:
    return Scenario(
        name=f"chicane-{kmh:.0f}",
        description=(
            f"paper sec. 5.2: chicane (3 m out and back) at constant {kmh:.0f} km/h, "
            "plane dry road, 12 s"
        ),
        duration=12.0,
        speed=kmh * KMH,
        path=Chicane(),
    )


_REGISTRY: dict[str, Scenario] = {
    s.name: s
    for s in (
        _chicane(60.0),
        _chicane(80.0),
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
