"""The ground-truth record every observer is judged against.

A :class:`Trajectory` holds, for N time samples and the four wheels in the order
FL, FR, RL, RR (``WHEELS``):

=================  ===========  =====================================================
field              shape        meaning [unit]
=================  ===========  =====================================================
``t``              (N,)         time [s], evenly spaced
``phi``            (N, 4)       wheel spin angle [rad] (the encoder's true value)
``omega``          (N, 4)       wheel spin rate [rad/s]
``fx``             (N, 4)       longitudinal tire force, wheel frame [N]
``fz``             (N, 4)       normal load [N]
``drive_torque``   (N, 4)       drive torque Cm on the wheel [N m]
``brake_torque``   (N, 4)       brake torque T [N m], >= 0, opposing rotation
``radius``         (4,)         effective rolling radius r [m]
``inertia``        (4,)         wheel spin inertia J [kg m^2]
``vx``             (N,)         chassis longitudinal speed [m/s]
``meta``           dict         scenario, parameters, versions, model hash (JSON-able)
=================  ===========  =====================================================

Optional extras (``None`` when a source does not provide them): ``fy`` (N, 4) lateral
force [N], ``slip_ratio`` (N, 4) [-], ``slip_angle`` (N, 4) [rad], ``steer`` (N,)
road-wheel steering angle [rad], ``xy`` (N, 2) chassis position [m], ``ax``/``ay`` (N,)
chassis accelerations in the body frame [m/s^2].

The wheel spin dynamics the observers assume (docs/physics.md, "The wheel model") are
``J * d(omega)/dt = drive_torque - brake_torque - r * fx - (unmodelled)``; each sample k
holds the state at ``t[k]`` and the inputs applied over ``[t[k], t[k+1])``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import limits
from .errors import InputError
from .fileio import atomic_path
from .validate import distinct

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

WHEELS: tuple[str, ...] = ("FL", "FR", "RL", "RR")

_REQUIRED_N4 = ("phi", "omega", "fx", "fz", "drive_torque", "brake_torque")
_OPTIONAL_N4 = ("fy", "slip_ratio", "slip_angle")
_OPTIONAL_N = ("steer", "ax", "ay")
_REQUIRED = frozenset(("t", "radius", "inertia", "vx", *_REQUIRED_N4))
#: Largest deviation of a time step from the median step, relative to it, that a loaded
#: trajectory may have (``smo.metrics.sample_step`` uses the same).
STEP_RTOL = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """Ground-truth trajectory; see the module docstring for fields and shapes."""

    t: np.ndarray
    phi: np.ndarray
    omega: np.ndarray
    fx: np.ndarray
    fz: np.ndarray
    drive_torque: np.ndarray
    brake_torque: np.ndarray
    radius: np.ndarray
    inertia: np.ndarray
    vx: np.ndarray
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    fy: np.ndarray | None = None
    slip_ratio: np.ndarray | None = None
    slip_angle: np.ndarray | None = None
    steer: np.ndarray | None = None
    xy: np.ndarray | None = None
    ax: np.ndarray | None = None
    ay: np.ndarray | None = None

    def __post_init__(self) -> None:
        conv = {}
        for f in dataclasses.fields(self):
            if f.name == "meta":
                continue
            v = getattr(self, f.name)
            if v is not None:
                conv[f.name] = np.asarray(v, dtype=float)
        for k, v in conv.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "meta", dict(self.meta or {}))
        t = self.t
        if t.ndim != 1 or t.size < 2:
            raise InputError(f"Trajectory.t must have shape (N,) with N >= 2, got {t.shape}")
        n = t.size
        for name in _REQUIRED_N4 + _OPTIONAL_N4:
            v = getattr(self, name)
            if v is not None and v.shape != (n, 4):
                raise InputError(f"Trajectory.{name} must have shape ({n}, 4), got {v.shape}")
        for name in ("vx",) + _OPTIONAL_N:
            v = getattr(self, name)
            if v is not None and v.shape != (n,):
                raise InputError(f"Trajectory.{name} must have shape ({n},), got {v.shape}")
        if self.xy is not None and self.xy.shape != (n, 2):
            raise InputError(f"Trajectory.xy must have shape ({n}, 2), got {self.xy.shape}")
        for name in ("radius", "inertia"):
            v = np.broadcast_to(getattr(self, name), (4,)).copy()
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise InputError(f"Trajectory.{name} must be finite and > 0, got {v}")
            object.__setattr__(self, name, v)

    # -- convenience -------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of samples N."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sample step [s] (mean of ``diff(t)``)."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    def replace(self, **changes: Any) -> Trajectory:
        """A copy with some fields replaced (e.g. measured ``phi`` from an encoder)."""
        return dataclasses.replace(self, **changes)

    def slice(self, start: int = 0, stop: int | None = None, step: int = 1) -> Trajectory:
        """Samples ``start:stop:step`` (``step > 1`` resamples to a slower rate)."""
        sl = np.s_[start:stop:step]
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("meta", "radius", "inertia") or v is None:
                continue
            changes[f.name] = v[sl]
        return dataclasses.replace(self, **changes)

    # -- files -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Arrays by field name (``None`` extras left out) plus ``meta``."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = v
        return out

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write an ``.npz`` (one array per field, ``meta`` as JSON) atomically."""
        path = Path(path)
        if path.suffix != ".npz":
            raise InputError(f"trajectory file must end in .npz, got {str(path)!r}")
        arrays = {k: v for k, v in self.to_dict().items() if k != "meta"}
        arrays["meta"] = np.array(json.dumps(self.meta, sort_keys=True, default=str))
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Trajectory:
        """Read a file written by :meth:`save`, validated whole before use.

        The checks, each failure one line naming the file, the key and what is expected:
        before anything is inflated, every array's ``.npy`` header within the size limits
        (:func:`models.limits.check_npz`: at most ``MAX_SAMPLES`` samples); every array is
        a known field (``t``, ``phi``, ... of the module docstring) and the required ones
        are there; each holds real numbers of its shape (``(N,)``,
        ``(N, 4)``, ``(N, 2)`` for ``xy``, ``(4,)`` for ``radius`` and ``inertia``, with
        ``N >= 2``), all finite; ``radius`` and ``inertia`` are > 0; ``t`` is strictly
        increasing and evenly spaced (every step within :data:`STEP_RTOL` = 1e-6 of the
        median step, the tolerance of ``smo.metrics.sample_step``); ``meta``, if present,
        is a JSON object (a string array as :meth:`save` writes it).

        Raises
        ------
        InputError
            Missing, unreadable or malformed file (see above).
        """
        path = Path(path)
        where = repr(str(path))
        if not path.is_file():
            raise InputError(f"trajectory file {where} does not exist")
        limits.check_npz(str(path), where)  # from the headers, before inflating anything
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile/pickle/format errors all mean "not ours"
            raise InputError(f"{where} is not a trajectory .npz file: {exc}") from None
        fields = [f.name for f in dataclasses.fields(cls) if f.name != "meta"]
        unknown = sorted(set(data) - set(fields) - {"meta"})
        if unknown:
            raise InputError(
                f"{where}: unknown array {unknown[0]!r}; a trajectory file holds "
                f"{', '.join(fields)} and meta"
            )
        missing = [k for k in fields if k in _REQUIRED and k not in data]
        if missing:
            raise InputError(f"{where} is missing trajectory arrays: {', '.join(missing)}")
        meta = _load_meta(where, data.pop("meta", None))
        _check_arrays(where, data)
        try:
            return cls(meta=meta, **data)
        except InputError as exc:  # pragma: no cover - _check_arrays covers these
            raise InputError(f"{where}: {exc}") from None

    def to_pandas(self) -> pd.DataFrame:
        """Wide frame: one row per sample, columns ``t``, ``vx``, ``fx_FL``, ..."""
        import pandas as pd  # lazy: startup

        cols: dict[str, np.ndarray] = {"t": self.t, "vx": self.vx}
        for name in _OPTIONAL_N:
            v = getattr(self, name)
            if v is not None:
                cols[name] = v
        if self.xy is not None:
            cols["x"], cols["y"] = self.xy[:, 0], self.xy[:, 1]
        for name in _REQUIRED_N4 + _OPTIONAL_N4:
            v = getattr(self, name)
            if v is not None:
                for j, w in enumerate(WHEELS):
                    cols[f"{name}_{w}"] = v[:, j]
        return pd.DataFrame(cols)


def _load_meta(where: str, raw: np.ndarray | None) -> dict[str, Any]:
    """``meta`` of a file: a 0-d string array holding a JSON object."""
    if raw is None:
        return {}
    if raw.ndim != 0 or raw.dtype.kind not in "US":
        raise InputError(
            f"{where}: meta must be a JSON object stored as one string, got an array of "
            f"dtype {raw.dtype} and shape {raw.shape}"
        )
    text = raw.item()
    try:
        meta = limits.parse_json(text, f"{where}: meta")
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{where}: meta must be a JSON object, got invalid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise InputError(f"{where}: meta must be a JSON object, got a {type(meta).__name__}")
    return meta


def _check_arrays(where: str, data: dict[str, np.ndarray]) -> None:
    """Dtypes, shapes, finite values and the time axis of a file's arrays (in place:
    the arrays become float)."""
    for k, v in data.items():
        if v.dtype.kind not in "iuf":
            raise InputError(f"{where}: {k} must hold real numbers, got dtype {v.dtype}")
        data[k] = v.astype(float, copy=False)
    t = data["t"]
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"{where}: t must have shape (N,) with N >= 2, got {t.shape}")
    n = t.size
    for k, v in data.items():
        if k in ("radius", "inertia"):
            want: tuple[int, ...] = (4,)
        elif k in _REQUIRED_N4 + _OPTIONAL_N4:
            want = (n, 4)
        elif k == "xy":
            want = (n, 2)
        else:
            want = (n,)
        if v.shape != want:
            of_t = f" (N = {n}: the samples of t)" if want != (4,) else " (one per wheel)"
            raise InputError(f"{where}: {k} must have shape {want}{of_t}, got {v.shape}")
        bad = ~np.isfinite(v)
        if bad.any():
            i = np.unravel_index(int(np.argmax(bad)), v.shape)
            if k == "t":
                at = f"sample {i[0]}"
            elif want == (4,):
                at = f"wheel {i[0]}"
            else:
                at = f"sample {i[0]} (t = {t[i[0]]:g} s)"
            raise InputError(f"{where}: {k} must be finite, got {float(v[i])} at {at}")
    for k in ("radius", "inertia"):
        if np.any(data[k] <= 0):
            raise InputError(f"{where}: {k} must be > 0 on every wheel, got {data[k].tolist()}")
    d = np.diff(t)
    if np.any(d <= 0):
        j = int(np.argmax(d <= 0))
        raise InputError(
            f"{where}: t must be strictly increasing; step {j}->{j + 1} at t = {t[j]:g} s is "
            f"{d[j]:.9g} s"
        )
    ref = float(np.median(d))
    off = np.abs(d - ref) > STEP_RTOL * ref
    if off.any():
        j = int(np.argmax(off))
        ref_s, dj_s = distinct(ref, float(d[j]))
        raise InputError(
            f"{where}: t must be evenly spaced (every step within {STEP_RTOL:g} of the median "
            f"step {ref_s} s); step {j}->{j + 1} at t = {t[j]:g} s is {dj_s} s"
        )
