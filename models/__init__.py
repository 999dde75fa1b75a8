"""Ground truth: the MuJoCo car with Magic Formula tires, driver, scenarios, encoder."""

from .errors import InputError, SimulationError
from .trajectory import WHEELS, Trajectory

__all__ = ["WHEELS", "InputError", "SimulationError", "Trajectory"]
