"""Ground truth: the MuJoCo car with Magic Formula tires, driver, scenarios, encoder."""

from . import scenarios
from .car import CarParams
from .driver import Driver
from .errors import InputError, SimulationError
from .scenarios import Chicane, Scenario, SpeedPhase, Straight, list_scenarios, scenario

# ``simulate`` names both the submodule and the function; this import binds the function.
from .simulate import simulate, simulate_batch
from .trajectory import WHEELS, Trajectory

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
    "list_scenarios",
    "scenario",
    "scenarios",
    "simulate",
    "simulate_batch",
]
