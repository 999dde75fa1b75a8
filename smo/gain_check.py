"""What gains must satisfy before an observer runs them, checked without a run.

:func:`smo.observe` refuses, before any work, gains whose scheme does not apply, an Euler
SOSMO ``tau`` below the sample step, and gains whose **pre-scaled** form (what the law
multiplies with each sample: ``dt alpha``, ``dt beta``, the adaptive law's ``dt (lam + 4
eps^2)``, FOSMO's ``lambda3`` from the damping rule, the Kalman gain) is not finite or
so large that the product of two such numbers (every law forms one) overflows: a gain of
1e308 would otherwise overflow in the first steps, print numpy warnings and be reported
as a diverged lane. :func:`check_gains` runs the same checks for a search space's corner
settings (``tuning.space_check``), so a range that cannot run is refused before an output
folder is made.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np

from models.errors import InputError

from . import registry
from .gains import Gains

#: largest magnitude of a gain or a pre-scaled gain: the square root of the largest float,
#: so that the product of two is finite
MAX_GAIN = sys.float_info.max**0.5


def check_scheme_step(gains: Gains, scheme: str, dt: float) -> None:
    """Refuse a ``scheme`` that ``gains``' observer does not have
    (:func:`smo.registry.estimator`), and a ``tau`` below the sample step where the
    estimator discretises its low-pass explicitly (Euler SOSMO; one
    :class:`~models.errors.InputError` line)."""
    est = registry.estimator(gains.kind, scheme)
    if not est.tau_at_least_dt:
        return
    if np.any(gains.tau < dt * (1 - 1e-9)):  # type: ignore[attr-defined]
        raise InputError(
            f"{type(gains).__name__}.tau must be >= dt={dt:g} s under scheme 'euler' (any tau > 0 "
            f"under 'implicit'), got min {gains.tau.min():g} s "  # type: ignore[attr-defined]
            f"(shape {gains.tau.shape})"  # type: ignore[attr-defined]
        )


def prescaled(gains: Gains, scheme: str, U: np.ndarray, dt: float, B: int) -> Any:
    """The estimator's ``prescale(gains, U, dt, B)`` (:mod:`smo.registry`), refused in one
    line when a
    field or a pre-scaled array is not finite or exceeds :data:`MAX_GAIN` (no numpy
    overflow warning is left behind)."""
    name = type(gains).__name__
    for field in gains.fields:
        _check_finite(f"{name}.{field}", getattr(gains, field))
    with np.errstate(over="ignore", invalid="ignore"):
        p = registry.estimator(gains.kind, scheme).prescale(gains, U, dt, B)
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if isinstance(v, np.ndarray):
            _check_finite(f"{name}: the pre-scaled {f.name} (dt={dt:g} s)", v)
    return p


def _check_finite(what: str, v: np.ndarray) -> None:
    big = ~(np.abs(v) <= MAX_GAIN)  # NaN and inf too
    if big.any():
        raise InputError(
            f"{what} must be finite and at most {MAX_GAIN:.3g} in magnitude (the product of "
            f"two must not overflow), got {v[big].flat[0]:g}; lower the gains"
        )


def check_gains(gains: Gains, scheme: str, dt: float, U: np.ndarray, B: int | None = None) -> None:
    """Refuse, without a run, what :func:`smo.observe` would refuse in ``gains`` on a
    trajectory of step ``dt`` observed with ``U = -r_hat / J_hat`` ``(4,)``: the scheme,
    ``tau``, a pre-scaled gain that overflows (:func:`prescaled`), a Kalman ``q/r`` out of
    its solvable range (the registry's ``check``, e.g. :func:`smo.kalman.check_gains`,
    nothing solved)."""
    B = gains.n_settings if B is None else B
    if gains.adapted is not None and getattr(gains, gains.adapted[4]) is None:
        # a ceiling from physics, set when it runs (smo.ceilings), is finite and >= the
        # floor: check the rest with the floor in its place
        gains = gains.replace(**{gains.adapted[4]: getattr(gains, gains.adapted[3])})
    check_scheme_step(gains, scheme, dt)
    check = registry.estimator(gains.kind, scheme).check
    if check is not None:  # its own range first (Kalman q/r): the line says what to change
        check(gains, U, dt, B)
        for field in gains.fields:
            _check_finite(f"{type(gains).__name__}.{field}", getattr(gains, field))
    else:
        prescaled(gains, scheme, U, dt, B)
