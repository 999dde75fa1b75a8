"""The observer's model of a wheel as factors of the plant's: :class:`Mismatch`.

The observer knows ``r_hat = k_r r``, ``J_hat = k_J J`` and the rolling-resistance
coefficient ``f_rr_hat = k_rr f_rr`` (docs/physics.md, :mod:`smo.wheel_model`); a
robustness study or a suite case sets the factors to see what a model error costs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from models.errors import InputError

__all__ = ["Mismatch"]

#: the factors, in the order a dict or a message names them
FIELDS: tuple[str, ...] = ("radius", "inertia", "rolling")


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """Observer model error as factors of the plant's values.

    Attributes
    ----------
    radius : float or (4,) array
        ``r_hat = radius * r`` (1 = exact), > 0.
    inertia : float or (4,) array
        ``J_hat = inertia * J`` (1 = exact), > 0.
    rolling : float or (4,) array
        ``f_rr_hat = rolling * f_rr`` (1 = exact), >= 0: the nominal rolling-resistance
        moment of :func:`smo.wheel_model.known_torque`; 0 leaves it out of the model.
    """

    radius: Any = 1.0
    inertia: Any = 1.0
    rolling: Any = 1.0

    def __post_init__(self) -> None:
        for name in FIELDS:
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape not in ((), (1,), (4,)):
                raise InputError(f"mismatch.{name} must be a scalar or (4,), got shape {v.shape}")
            zero_ok = name == "rolling"  # 0: the moment left out of the model
            in_range = np.all(v >= 0) if zero_ok else np.all(v > 0)
            if not (np.all(np.isfinite(v)) and in_range):
                valid = ">= 0" if zero_ok else "> 0"
                raise InputError(f"mismatch.{name} must be finite and {valid}, got {v.tolist()}")
            object.__setattr__(self, name, np.broadcast_to(v, (4,)).copy())

    @classmethod
    def coerce(cls, value: Mismatch | dict[str, Any] | None) -> Mismatch:
        """``None`` -> exact model; a dict with keys ``radius``/``inertia``/``rolling``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            bad = sorted(set(value) - set(FIELDS))
            if bad:
                raise InputError(
                    f"unknown mismatch key(s) {', '.join(bad)}; valid: {', '.join(FIELDS)}"
                )
            return cls(**value)
        raise InputError(f"mismatch must be a Mismatch or a dict, got {type(value).__name__}")
