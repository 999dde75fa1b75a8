"""Error types shared by every part of smo-tune.

``InputError`` is bad user input (a file, a flag, a gain, a measurement): the CLI turns
it into one line on stderr and exit code 2. ``SimulationError`` is a simulation that went
unstable; its message carries the time and the cause.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: the message names what is wrong and what would be valid."""


class SimulationError(RuntimeError):
    """The plant simulation became non-physical (non-finite state, wheel lift-off, ...)."""
