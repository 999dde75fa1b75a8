"""Error types shared by every part of smo-tune.

``InputError`` is bad user input (a file, a flag, a gain, a measurement): the CLI turns
it into one line on stderr and exit code 2. ``RunFailed`` is a run stopped by something
outside its input (one line, exit code 1). ``SimulationError`` is a simulation that went
unstable; its message carries the time and the cause.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: the message names what is wrong and what would be valid."""


class RunFailed(RuntimeError):
    """A run that failed for a cause outside its input (a storage that stopped answering
    mid-run): the CLI prints the message as one line and exits with code 1."""


class SimulationError(RuntimeError):
    """The plant simulation became non-physical (non-finite state, wheel lift-off, ...)."""
