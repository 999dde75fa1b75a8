"""The observer's model of a wheel as factors of the plant's: :class:`Mismatch`.

The observer knows ``r_hat = k_r r`` and ``J_hat = k_J J`` (docs/physics.md); a
robustness study or a suite case sets ``k_r``, ``k_J`` to see what a model error costs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from models.errors import InputError

__all__ = ["Mismatch"]


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """Observer model error as factors of the plant's values.

    Attributes
    ----------
    radius : float or (4,) array
        ``r_hat = radius * r`` (1 = exact).
    inertia : float or (4,) array
        ``J_hat = inertia * J`` (1 = exact).
    """

    radius: Any = 1.0
    inertia: Any = 1.0

    def __post_init__(self) -> None:
        for name in ("radius", "inertia"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape not in ((), (1,), (4,)):
                raise InputError(f"mismatch.{name} must be a scalar or (4,), got shape {v.shape}")
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise InputError(f"mismatch.{name} must be finite and > 0, got {v.tolist()}")
            object.__setattr__(self, name, np.broadcast_to(v, (4,)).copy())

    @classmethod
    def coerce(cls, value: Mismatch | dict[str, Any] | None) -> Mismatch:
        """``None`` -> exact model; a dict with keys ``radius``/``inertia``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            bad = sorted(set(value) - {"radius", "inertia"})
            if bad:
                raise InputError(
                    f"unknown mismatch key(s) {', '.join(bad)}; valid: radius, inertia"
                )
            return cls(**value)
        raise InputError(f"mismatch must be a Mismatch or a dict, got {type(value).__name__}")
