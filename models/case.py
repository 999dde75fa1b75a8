"""One fully specified simulation run: a scenario after its overrides, and its cache key.

:func:`make_case` turns the arguments of :func:`models.simulate` (a scenario name or
object, ``dt``, ``seed``, the model file, tire and driver parameters and the
``**overrides``) into a validated :class:`Case`; bad input raises one ``InputError``
line naming the field and what is valid. :attr:`Case.key` is the content hash of
everything that determines the run's result (:mod:`models.cache`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import cache, limits
from . import car as carmod
from .car import CarParams
from .driver import Driver
from .errors import InputError
from .limits import DT_MAX as DT_MAX  # re-exported
from .scenarios import Scenario
from .scenarios import scenario as get_scenario
from .tire import TireParams, surface

_SCENARIO_FIELDS: tuple[str, ...] = (
    "duration",
    "speed",
    "phases",
    "path",
    "surfaces",
    "mu",
    "mass",
)
_SCENARIO_FIELDS += ("initial_height", "mu_noise", "mu_split", "slip_control")
_CAR_FIELDS: tuple[str, ...] = ("radius", "drag_area", "air_density", "rolling_resistance")
_CAR_FIELDS += ("rolling_resistance_on",)
#: Names :func:`models.simulate` accepts as ``**overrides``: scenario fields, ``surface``
#: (one road surface for the whole road) and car fields.
OVERRIDES: tuple[str, ...] = _SCENARIO_FIELDS + ("surface",) + _CAR_FIELDS

#: What the overrides that are not one number take (the numbers: ``models.limits``).
_FORMS = {
    "phases": "list of [t_start, accel] or [t_start, accel, v_stop] [s, m/s^2, m/s]",
    "path": '{"kind": "Straight"|"Chicane"|"Turn", <field>: <value>, ...}',
    "surfaces": "list of [x_start, surface name], sorted by x_start [m]",
    "surface": "one road surface for the whole road: dry, wet, snow, ice",
    "rolling_resistance_on": "wheel (default: the moment on the spin joints, the contact "
    "force carries -f_rr Fz) or body (part of the road load on the chassis)",
    "slip_control": "off, abs, tcs or abs+tcs: the car's ABS / traction control",
}
#: A valid value of every override, as a ``--set KEY=VALUE`` spells it (JSON or a word).
EXAMPLES = {
    "duration": "2.0",
    "speed": "20.0",
    "phases": "[[0.5,-4.0,10.0]]",
    "path": '{"kind":"Chicane","offset":2.0}',
    "surfaces": '[[0,"dry"],[20,"wet"]]',
    "mu": "0.7",
    "mass": "1400",
    "initial_height": "0.05",
    "mu_noise": "0.1",
    "mu_split": "0.5",
    "slip_control": "abs",
    "surface": "wet",
    "radius": "0.3",
    "drag_area": "0.7",
    "air_density": "1.1",
    "rolling_resistance": "0.012",
    "rolling_resistance_on": "body",
}


def override_table() -> list[tuple[str, str, str, str]]:
    """``(key, what it takes, an example, why)`` of every name of :data:`OVERRIDES`."""
    rows = []
    for key in OVERRIDES:
        r = limits.RANGES.get(key)
        what = _FORMS[key] if r is None else r.text()
        rows.append((key, what, EXAMPLES[key], "" if r is None else r.why))
    return rows


@functools.lru_cache(maxsize=1)
def models_code_sha256() -> str:
    """sha256 of the ``models`` package's source (part of every key; once per process)."""
    return cache.code_sha256(Path(__file__).parent)


@dataclasses.dataclass(frozen=True)
class Case:
    """One fully specified run (after overrides), and its cache key.

    Attributes
    ----------
    scenario : Scenario
        With the overrides applied.
    car : CarParams
        Mass from the scenario, ``rolling_resistance`` resolved from the tire.
    tire : TireParams
    driver : Driver
    dt : float
        Time step [s].
    seed : int
        Seed of the road texture.
    xml_path : Path
        The MJCF file.
    xml_bytes : bytes
        Its content (hashed into the key).
    """

    scenario: Scenario
    car: CarParams
    tire: TireParams
    driver: Driver
    dt: float
    seed: int
    xml_path: Path
    xml_bytes: bytes

    def params(self) -> dict[str, Any]:
        """JSON-able parameters of the run (``Trajectory.meta`` and the cache key)."""
        return {
            "scenario": self.scenario.to_dict(),
            "car": dataclasses.asdict(self.car),
            "tire": dataclasses.asdict(self.tire),
            "driver": dataclasses.asdict(self.driver),
            "dt": self.dt,
            "seed": self.seed,
        }

    def versions(self) -> dict[str, str]:
        """Hashes of the model file and the code, and the library versions."""
        return {
            "model_sha256": carmod.xml_sha256(self.xml_bytes),
            "code_sha256": models_code_sha256(),
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
        }

    def identity(self) -> dict[str, Any]:
        """What this run's trajectory ``meta`` holds of its key, scenario and parameters
        (as a saved file reads them back): a cache entry is checked against it."""
        params = self.params()
        ident = {
            "cache_key": self.key,
            "scenario": self.scenario.name,
            "scenario_params": params.pop("scenario"),
            **params,
        }
        return json.loads(json.dumps(ident, default=str))

    @functools.cached_property
    def key(self) -> str:
        """sha256 of :meth:`params` and :meth:`versions` (:func:`models.cache.key`)."""
        return cache.key({**self.params(), **self.versions()})

    @property
    def cache_path(self) -> Path:
        """This run's trajectory file in the cache (:func:`models.cache.trajectory_path`)."""
        return cache.trajectory_path(self.scenario.name, self.key)


def make_case(
    scenario: str | Scenario,
    *,
    dt: float = 1e-3,
    seed: int = 0,
    model_xml: str | os.PathLike[str] | None = None,
    tire: TireParams | None = None,
    driver: Driver | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Case:
    """Validate the arguments of :func:`models.simulate` and build the :class:`Case`.

    Parameters
    ----------
    scenario : str or Scenario
        A registered name or a scenario object.
    dt : float
        Time step [s], ``0 < dt <= DT_MAX``; ``duration / dt + 1`` at most
        :data:`models.limits.MAX_SAMPLES`.
    seed : int
        Road-texture seed, in ``[0, 2**32)`` (:func:`models.limits.check_seed`).
    model_xml : path, optional
        Another MJCF than the shipped ``models/car.xml``.
    tire, driver : optional
        Defaults ``TireParams()``, ``Driver()``.
    overrides : mapping, optional
        Names from :data:`OVERRIDES` (:func:`override_table`: what each takes, its range
        and the reason of the range).

    Raises
    ------
    InputError
        Unknown scenario or override, a bad number (names the field), a missing or
        malformed model file.
    """
    limits.check("simulate", "dt", dt)
    limits.check_seed("simulate.seed", seed)
    overrides = dict(overrides or {})
    sc = get_scenario(scenario)
    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise InputError(
            f"unknown override {', '.join(map(repr, unknown))}; valid: {', '.join(OVERRIDES)}"
        )
    sc_changes = {k: v for k, v in overrides.items() if k in _SCENARIO_FIELDS}
    if "surface" in overrides:
        surface(overrides["surface"])
        sc_changes["surfaces"] = ((0.0, overrides["surface"]),)
    # ints as floats, so that mass=1300 and mass=1300.0 share a key (the scenario checks)
    sc_changes = {
        k: float(v) if isinstance(v, int) and not isinstance(v, bool) else v
        for k, v in sc_changes.items()
    }
    sc = sc.replace(**sc_changes)
    limits.check_samples(sc.duration, float(dt))  # before any memory is taken
    car_changes = {k: v for k, v in overrides.items() if k in _CAR_FIELDS}
    car = CarParams(mass=sc.mass, **car_changes)
    tire = tire if tire is not None else TireParams()
    if car.rolling_resistance is None:
        car = dataclasses.replace(car, rolling_resistance=tire.rolling_resistance)
    path, data = carmod.read_xml(model_xml)
    return Case(sc, car, tire, driver or Driver(), float(dt), int(seed), path, data)
