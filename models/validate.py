"""One wording for every "bad number" error: ``Owner.field must be ..., got ...``.

Every dataclass ``__post_init__`` and every command-line check in smo-tune validates its
numbers through :func:`check_number`, so a user sees the same kind of line whichever part
refused the input, and the line names the field, the valid range and the bad value.
"""

from __future__ import annotations

import math
from numbers import Real

from .errors import InputError


def _bound(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    lo_s = None if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
    hi_s = None if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
    if lo_s and hi_s:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    return lo_s or hi_s or "finite"


def check_number(
    owner: str,
    name: str,
    value: object,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
    allow_none: bool = False,
) -> float | None:
    """Return ``value`` as a float if it is a finite real number within the bounds.

    Parameters
    ----------
    owner, name : str
        Where the number lives (``"CarParams"``, ``"mass"``); both appear in the error.
    value : object
        The candidate. ``bool`` is refused (``True`` is not a mass).
    lo, hi : float or None
        Bounds; ``lo_open`` / ``hi_open`` make them strict (``> lo``, ``< hi``).
    unit : str
        Appended to the bound in the message (``"kg"``).
    allow_none : bool
        ``None`` passes through unchanged.

    Raises
    ------
    InputError
        ``"CarParams.mass must be a finite number > 0 kg, got -3"``.
    """
    if value is None and allow_none:
        return None
    bound = _bound(lo, hi, lo_open, hi_open)
    what = f"a finite number {bound}" if bound != "finite" else "a finite number"
    if unit:
        what = f"{what} {unit}"
    ok = isinstance(value, Real) and not isinstance(value, bool)
    try:
        ok = ok and math.isfinite(value)  # type: ignore[arg-type]
    except OverflowError:  # an integer beyond the float range
        ok = False
    if ok:
        v = float(value)  # type: ignore[arg-type]
        ok = (lo is None or (v > lo if lo_open else v >= lo)) and (
            hi is None or (v < hi if hi_open else v <= hi)
        )
    if not ok:
        label = f"{owner}.{name}" if owner else name
        raise InputError(f"{label} must be {what}, got {show(value)}")
    return float(value)  # type: ignore[arg-type]


def show(value: object) -> str:
    """``repr(value)``; an integer of more than 30 digits as ``an integer of ~400 digits``
    (``repr`` of a huge one is a wall of digits, or an error past 4300)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 100:
        return f"an integer of ~{int(value.bit_length() * math.log10(2)) + 1} digits"
    return repr(value)


def distinct(a: float, b: float) -> tuple[str, str]:
    """``a`` and ``b`` with the fewest significant digits (at least 6, ``%g``) that show
    them apart, so that "median 0.001 s ... is 0.001 s" cannot be printed; equal numbers
    come back equal."""
    for digits in range(6, 18):
        sa, sb = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if sa != sb:
            return sa, sb
    return repr(float(a)), repr(float(b))


def check_positive(owner: str, name: str, value: object, *, unit: str = "") -> float:
    """:func:`check_number` with ``> 0``."""
    out = check_number(owner, name, value, lo=0.0, lo_open=True, unit=unit)
    assert out is not None
    return out


def check_choice(owner: str, name: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, else one line listing them."""
    if value not in choices:
        label = f"{owner}.{name}" if owner else name
        raise InputError(f"{label} must be one of {', '.join(choices)}; got {value!r}")
    return str(value)
