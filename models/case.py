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
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import cache
from . import car as carmod
from .car import CarParams
from .driver import Driver
from .errors import InputError
from .scenarios import Scenario
from .scenarios import scenario as get_scenario
from .tire import TireParams, surface
from .validate import check_number

#: Largest time step [s] (the tire relaxation and the contact need at least 200 Hz).
DT_MAX = 5e-3

_SCENARIO_FIELDS: tuple[str, ...] = (
    "duration",
    "speed",
    "phases",
    "path",
    "surfaces",
    "mu",
    "mass",
)
_SCENARIO_FIELDS += ("initial_height", "mu_noise")
_CAR_FIELDS: tuple[str, ...] = ("radius", "drag_area", "air_density", "rolling_resistance")
_CAR_FIELDS += ("rolling_resistance_on",)
#: Names :func:`models.simulate` accepts as ``**overrides``: scenario fields, ``surface``
#: (one road surface for the whole road) and car fields.
OVERRIDES: tuple[str, ...] = _SCENARIO_FIELDS + ("surface",) + _CAR_FIELDS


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
        Time step [s], ``0 < dt <= DT_MAX``.
    seed : int
        Road-texture seed.
    model_xml : path, optional
        Another MJCF than the shipped ``models/car.xml``.
    tire, driver : optional
        Defaults ``TireParams()``, ``Driver()``.
    overrides : mapping, optional
        Names from :data:`OVERRIDES`.

    Raises
    ------
    InputError
        Unknown scenario or override, a bad number (names the field), a missing or
        malformed model file.
    """
    check_number("simulate", "dt", dt, lo=0.0, hi=DT_MAX, lo_open=True, unit="s")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise InputError(f"simulate.seed must be an integer, got {seed!r}")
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
    car_changes = {k: v for k, v in overrides.items() if k in _CAR_FIELDS}
    car = CarParams(mass=sc.mass, **car_changes)
    tire = tire if tire is not None else TireParams()
    if car.rolling_resistance is None:
        car = dataclasses.replace(car, rolling_resistance=tire.rolling_resistance)
    path, data = carmod.read_xml(model_xml)
    return Case(sc, car, tire, driver or Driver(), float(dt), int(seed), path, data)
