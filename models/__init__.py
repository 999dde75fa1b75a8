"""Ground truth: the MuJoCo car with Magic Formula tires, driver, scenarios, encoder.

Only :mod:`models.errors` is imported eagerly; every other name (``simulate``,
``simulate_batch``, ``scenario``, ``CarParams``, ``Trajectory``, ...) is loaded on first
use (module ``__getattr__``, PEP 562), so ``import models`` -- which every ``smo-tune``
command does through ``models.errors`` -- does not pay for importing MuJoCo.
``from models import X`` works for every name in ``__all__``.

Submodules, one concept each: ``scenarios``, ``car`` (+ ``car.xml``), ``tire``,
``driver``, ``road``, ``vehicle`` (the step kernel), ``case`` (a run and its key),
``cache``, ``rollout`` (``simulate`` and ``simulate_batch``), ``trajectory``,
``encoder``, ``synthetic``, ``plots``, ``fileio``, ``validate``, ``cli``. No submodule
is called ``simulate``: ``models.simulate`` is the function (``models.rollout.simulate``).
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import TYPE_CHECKING, Any

from .errors import InputError, SimulationError

if TYPE_CHECKING:  # pragma: no cover
    from . import scenarios
    from .car import CarParams
    from .driver import Driver
    from .rollout import simulate, simulate_batch
    from .scenarios import (
        Chicane,
        Scenario,
        SpeedPhase,
        Straight,
        Turn,
        list_scenarios,
        scenario,
    )
    from .trajectory import WHEELS, Trajectory

#: name -> (submodule, attribute; ``None`` for the submodule itself)
_LAZY: dict[str, tuple[str, str | None]] = {
    "WHEELS": ("trajectory", "WHEELS"),
    "Trajectory": ("trajectory", "Trajectory"),
    "CarParams": ("car", "CarParams"),
    "Driver": ("driver", "Driver"),
    "scenarios": ("scenarios", None),
    "Chicane": ("scenarios", "Chicane"),
    "Scenario": ("scenarios", "Scenario"),
    "SpeedPhase": ("scenarios", "SpeedPhase"),
    "Straight": ("scenarios", "Straight"),
    "Turn": ("scenarios", "Turn"),
    "list_scenarios": ("scenarios", "list_scenarios"),
    "scenario": ("scenarios", "scenario"),
    "simulate": ("rollout", "simulate"),
    "simulate_batch": ("rollout", "simulate_batch"),
}

__all__ = [
    "WHEELS",
    "CarParams",
    "Chicane",
    "Driver",
    "InputError",
    "Scenario",
    "SimulationError",
    "SpeedPhase",
    "Straight",
    "Trajectory",
    "Turn",
    "list_scenarios",
    "scenario",
    "scenarios",
    "simulate",
    "simulate_batch",
]


#: the submodules (``models.tire``, ``models.encoder``, ...), also loaded on first use
_SUBMODULES = frozenset(m.name for m in pkgutil.iter_modules(__path__))


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module, attr = _LAZY[name]
    elif name in _SUBMODULES:
        module, attr = name, None
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    mod = importlib.import_module(f".{module}", __name__)
    value = mod if attr is None else getattr(mod, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY, *_SUBMODULES})
