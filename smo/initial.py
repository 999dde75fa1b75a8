r"""How an observer starts: :class:`InitialState`, the named starts :data:`INITS`.

``x1_hat(0) = y(0)`` always (the output error starts at 0); ``x2_hat(0)`` is 0
(``"paper"``, the paper's sec. 4.2 start and :func:`smo.observe`'s default), the
two-sample difference ``(y_1 - y_0)/dt`` (``"finite-difference"``), the least-squares
slope of ``y`` over the first ``window`` seconds (``"ls-slope"``, :func:`ls_slope`,
:data:`DEFAULT_COMPARISON_INIT`) or the true ``omega(0)`` (``"truth"``, with the true
force too).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from models.errors import InputError
from models.validate import check_number

__all__ = [
    "OMEGA_STARTS",
    "InitialState",
    "INITS",
    "DEFAULT_COMPARISON_INIT",
    "ls_slope",
    "resolve",
    "omega_start",
]

OMEGA_STARTS: tuple[str, ...] = ("zero", "finite-difference", "ls-slope", "truth")


@dataclasses.dataclass(frozen=True)
class InitialState:
    """How the observer starts (``x1_hat(0) = y(0)`` always).

    Attributes
    ----------
    omega : {"zero", "finite-difference", "ls-slope", "truth"}
        ``x2_hat(0)``: 0 (paper), ``(y_1 - y_0) / dt``, the least-squares slope of the
        measured angle over the first ``window`` seconds (:func:`ls_slope`), or the true
        ``omega(0)``.
    force : {"zero", "truth"}
        Initial force state: 0 (paper; in the feedforward form the correction ``d_hat``, so
        the estimate starts at the torque-only one) or the true ``Fx(0)``.
    window : float
        Length of the ``"ls-slope"`` fit [s] (> 0; default 0.02).
    """

    omega: str = "zero"
    force: str = "zero"
    window: float = 0.02

    def __post_init__(self) -> None:
        if self.omega not in OMEGA_STARTS:
            raise InputError(f"init omega {self.omega!r} unknown; valid: {', '.join(OMEGA_STARTS)}")
        if self.force not in ("zero", "truth"):
            raise InputError(f"init force {self.force!r} unknown; valid: zero, truth")
        check_number("InitialState", "window", self.window, lo=0.0, lo_open=True, unit="s")


#: named initial states; ``"paper"`` is :func:`observe`'s default (x2_hat(0) = 0, force 0)
INITS: dict[str, InitialState] = {
    "paper": InitialState("zero", "zero"),
    "finite-difference": InitialState("finite-difference", "zero"),
    "ls-slope": InitialState("ls-slope", "zero", window=0.02),
    "truth": InitialState("truth", "truth"),
}

#: the start for comparing observers (docs/sensors.md, "Suites"): it also works on
#: quantised encoders (``tests/test_observe.py``); :func:`observe` keeps ``"paper"``
DEFAULT_COMPARISON_INIT: str = "ls-slope"


def ls_slope(y: np.ndarray, dt: float, window: float) -> np.ndarray:
    r"""Least-squares slope of the measured angle over the first ``window`` seconds.

    With the :math:`n = \max(2, \mathrm{round}(w / \Delta t) + 1)` samples
    :math:`y_0 .. y_{n-1}` (at most N) and :math:`c_k = t_k - \bar t`:

    .. math:: \hat x_2(0) = \frac{\sum_k c_k y_k}{\sum_k c_k^2}

    It estimates :math:`\omega` at the window's centre (a bias of
    :math:`\dot\omega w / 2` against :math:`\omega(0)`) and uses ``window`` seconds of
    future samples. On an encoder with resolution :math:`q` (quantisation error in
    :math:`[0, q)`) its error is below :math:`q \sum_{c_k > 0} c_k / \sum c_k^2 \approx
    1.5 q / w` plus that bias, where the two-sample difference can be off by
    :math:`q / \Delta t`: for a 48-tooth ring at 1 kHz and the default 20 ms (n = 21),
    9.4 rad/s against 131 rad/s.

    Parameters
    ----------
    y : ndarray, shape (N, 4)
        Measured angle [rad].
    dt : float
        Sample step [s].
    window : float
        Fit length [s], > 0.

    Returns
    -------
    ndarray, shape (4,)
        Slope [rad/s].
    """
    n = min(y.shape[0], max(2, int(round(window / dt)) + 1))
    c = (np.arange(n) - 0.5 * (n - 1)) * dt
    return c @ (y[:n] - y[0]) / (c @ c)


def resolve(init: Any) -> InitialState:
    """``init`` as an :class:`InitialState`: a name of :data:`INITS` or one already.

    Raises
    ------
    InputError
        An unknown name or another type.
    """
    if isinstance(init, str):
        if init not in INITS:
            raise InputError(f"unknown init {init!r}; valid: {', '.join(INITS)}")
        return INITS[init]
    if isinstance(init, InitialState):
        return init
    raise InputError(f"init must be a name or an InitialState, got {type(init).__name__}")


def omega_start(init: InitialState, y: np.ndarray, dt: float, omega0: np.ndarray) -> np.ndarray:
    """``x2_hat(0)`` per wheel, shape (4,) [rad/s], from the measured angles ``y`` (N, 4)
    and the true ``omega(0)`` (4,) (used by ``"truth"`` only)."""
    if init.omega == "zero":
        return np.zeros(4)
    if init.omega == "finite-difference":
        return (y[1] - y[0]) / dt
    if init.omega == "ls-slope":
        return ls_slope(y, dt, init.window)
    return np.asarray(omega0, dtype=float)
