"""The preset file's rules: which keys, which observers and rules, which ``[gains]``
for each (from the gains classes of :mod:`smo.registry`), and the one-line errors that
name the file, the key and what is valid. :mod:`smo.presets` reads and writes the
files; this module only checks them."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from models.errors import InputError
from models.trajectory import WHEELS
from models.validate import check_choice, check_number

from ..gains import FOSMOGains
from ..initial import INITS
from ..registry import DIRECT, FORMS, KINDS, SCHEMES, is_direct

#: the observer kinds of :mod:`smo.registry`, then its closed-form estimates (no gains)
OBSERVERS = (*KINDS, *DIRECT)
RULES = ("levant",)
#: the regimes a preset is tuned for; what a study's fronts trade in each is
#: ``tuning.regime`` (tests/test_tuning_regime.py keeps the two lists equal)
REGIMES = ("driving", "slip")
_TOP_KEYS = (
    "name",
    "observer",
    "rule",
    "init",
    "scheme",
    "form",
    "sensor",
    "torque",
    "regime",
    "description",
    "source",
    "gains",
    "notes",
    "validated",
)
#: a preset name (it names files): fullmatch, so no trailing newline slips through ``$``
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,127}")
_GAIN_KEYS: dict[tuple[str, str | None], tuple[tuple[str, ...], tuple[str, ...]]] = {
    # (observer, rule): (required keys, optional keys): its gains class's fields, those
    # with a default (KalmanGains.q_omega) or from physics (the adaptive ceilings)
    # optional ...
    **{
        (kind, None): (
            tuple(f for f in cls.fields if f not in cls.defaults and f not in cls.optional),
            tuple(f for f in cls.fields if f in cls.defaults or f in cls.optional),
        )
        for kind, cls in KINDS.items()
    },
    # ... but for the two written by a rule: FOSMO's lambda3 or zeta (the damping rule)
    # and Levant's rule for SOSMO
    (FOSMOGains.kind, None): (("lambda1", "lambda2"), ("lambda3", "zeta")),
    ("sosmo", "levant"): (("L", "tau"), ()),
    # a closed-form estimate has none
    **{(kind, None): ((), ()) for kind in DIRECT},
}
_NEGATIVE = {"lambda3"}  # has the sign of U = -r/J < 0
_NONNEGATIVE = {"q_omega", "lam"}  # may be 0

#: a gain as written: one value for every wheel, or four (FL, FR, RL, RR)
GainValue = float | tuple[float, ...]


#: unit of each ``[gains]`` key, shown in error messages
_UNITS = {
    "lambda1": "rad/s",
    "lambda2": "rad/s^2",
    "lambda3": "N/s (the sign of U = -r/J)",
    "zeta": "",
    "alpha": "rad^0.5/s",
    "beta": "rad/s^2",
    "tau": "s",
    "L": "rad/s^2",
    "q": "N^2/s",
    "r": "rad^2",
    "q_omega": "rad^2/s^3",
    "alpha_min": "rad^0.5/s",
    "alpha_max": "rad^0.5/s",
    "rate": "rad^0.5/s^2",
    "lam": "rad/s^2",
    "mu": "rad",
    "lambda1_min": "rad/s",
    "lambda1_max": "rad/s",
    "r21": "1/s",
    "eps": "rad^0.5/s",
}


def _check_header(name: Any, observer: Any, rule: Any, where: str) -> None:
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise InputError(
            f"{where}: 'name' must be 1 to 128 letters, digits, '-', '_', '.' (starting with a "
            f"letter or digit), got {name!r}"
        )
    check_choice("", f"{where}: 'observer'", observer, OBSERVERS)
    if rule is not None:
        check_choice("", f"{where}: 'rule'", rule, RULES)
    if (observer, rule) not in _GAIN_KEYS:
        raise InputError(f"{where}: rule {rule!r} is not defined for observer {observer!r}")


def _check_init(init: Any, where: str) -> None:
    check_choice("", f"{where}: 'init'", init, tuple(INITS))


def _check_form(form: Any, observer: Any, where: str) -> None:
    if form not in FORMS:
        raise InputError(f"{where}: 'form' must be one of {', '.join(FORMS)}, got {form!r}")
    if form != "plain" and is_direct(observer):
        raise InputError(f"{where}: 'form' applies to an observer, not to {observer!r}")


def _check_scheme(scheme: Any, where: str) -> None:
    if scheme not in SCHEMES:
        raise InputError(f"{where}: 'scheme' must be one of {', '.join(SCHEMES)}, got {scheme!r}")


def _check_value(key: str, value: Any, where: str) -> GainValue:
    """A gain value: a finite number (> 0; ``lambda3`` < 0) or four of them."""
    unit = _UNITS.get(key, "")

    def num(label: str, v: Any) -> float:
        if isinstance(v, np.integer | np.floating):
            v = v.item()
        if key in _NONNEGATIVE:
            out = check_number("", label, v, lo=0.0, unit=unit)
        elif key in _NEGATIVE:
            out = check_number("", label, v, hi=0.0, hi_open=True, unit=unit)
        else:
            out = check_number("", label, v, lo=0.0, lo_open=True, unit=unit)
        assert out is not None
        return out

    label = f"{where}: [gains].{key}"
    if isinstance(value, list | tuple | np.ndarray):
        if len(value) != 4:
            raise InputError(f"{label} has {len(value)} values; expected 1 or 4 (FL, FR, RL, RR)")
        return tuple(num(f"{label}[{WHEELS[j]}]", v) for j, v in enumerate(value))
    return num(label, value)


def _check_gains(params: Any, observer: str, rule: str | None, where: str) -> dict[str, GainValue]:
    if not isinstance(params, Mapping):
        raise InputError(f"{where}: [gains] must be a table, got {type(params).__name__}")
    required, optional = _GAIN_KEYS[(observer, rule)]
    label = observer if rule is None else f"{observer} (rule {rule})"
    unknown = [k for k in params if k not in required + optional]
    if unknown:
        raise InputError(
            f"{where}: unknown [gains] key {unknown[0]!r} for {label}; "
            f"valid: {', '.join(required + optional)}"
        )
    missing = [k for k in required if k not in params]
    if missing:
        raise InputError(
            f"{where}: [gains] is missing {', '.join(missing)} (needed for {label}: "
            f"{', '.join(required)})"
        )
    if observer == FOSMOGains.kind and ("lambda3" in params) == ("zeta" in params):
        raise InputError(
            f"{where}: [gains] for fosmo needs exactly one of lambda3 (< 0) or zeta (> 0, "
            "damping rule)"
        )
    order = [k for k in required + optional if k in params]
    out = {k: _check_value(k, params[k], where) for k in order}
    if is_direct(observer):  # no gains at all (an unknown key was refused above)
        return out
    cls = KINDS[observer]
    if rule is None and set(out) <= set(cls.fields):
        try:  # the rules between fields (the adaptive bounds in order)
            cls(**{k: np.asarray(v, dtype=float) for k, v in out.items()})
        except InputError as exc:
            raise InputError(f"{where}: [gains]: {exc}") from None
    return out
