"""Observer gains as data: validated, broadcast to ``(B, 4)``, turned into frames.

A gain field is anything broadcastable to ``([B or 1] x [4 or 1])``: a scalar (one value
for every setting and wheel), a ``(4,)`` vector (per wheel, shared by all settings), a
``(B, 1)`` column (one value per setting) or a full ``(B, 4)`` array. ``B`` is the number
of gain settings run side by side by :func:`smo.observe`; fields may mix leading sizes
``1`` and ``B``.

FOSMO (paper eq. 10) uses ``lambda1`` [rad/s], ``lambda2`` [rad/s^2] and ``lambda3``
[N/s]; with the design's ``U = -r/J`` (forces in newtons) ``lambda3`` has the sign of
``U``, i.e. it is **negative** (docs/physics.md, "The wheel model"). SOSMO (eqs. 21-22, 32) uses
``alpha`` [rad^0.5/s], ``beta`` [rad/s^2] and the low-pass time constant ``tau`` [s] of
the force estimate; ``tau >= dt`` (euler scheme) is checked by :func:`smo.observe`,
which knows ``dt``.
The adaptive-gain SOSMO (:mod:`smo.sosmo_adaptive`) uses ``alpha_min``, ``alpha_max``
[rad^0.5/s] (the adapted gain's bounds), ``rate`` [rad^0.5/s^2], ``eps`` [rad^0.5/s],
``lam`` [rad/s^2], ``mu`` [rad] and ``tau`` [s].
The Kalman baseline (docs/physics.md, "The Kalman baseline"; :mod:`smo.kalman`) uses the force
random-walk intensity ``q`` [N^2/s], the angle measurement variance ``r`` [rad^2] and an
optional process noise on the wheel speed ``q_omega`` [rad^2/s^3].
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from models.errors import InputError
from models.trajectory import WHEELS

if TYPE_CHECKING:
    import pandas as pd  # lazy: pandas

__all__ = [
    "FOSMOGains",
    "SOSMOGains",
    "AdaptiveSOSMOGains",
    "AdaptiveFOSMOGains",
    "KalmanGains",
    "Gains",
    "gains_from_dict",
]


def _as_field(cls_name: str, name: str, value: Any) -> np.ndarray:
    """``value`` as a float array of shape ``(1 or B, 1 or 4)``; errors name the field."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{cls_name}.{name} must be numeric, broadcastable to ([B or 1] x [4 or 1]); "
            f"got {value!r}"
        ) from None
    shape = arr.shape
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] not in (1, 4) or arr.shape[0] < 1:
        raise InputError(
            f"{cls_name}.{name} must be broadcastable to ([B or 1] x [4 or 1]), got shape {shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{cls_name}.{name} must be finite, got non-finite values (shape {shape})")
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class Gains:
    """Common machinery of :class:`FOSMOGains`, :class:`SOSMOGains` and
    :class:`KalmanGains` (not used directly).

    Each field is stored as a float array of shape ``(1 or B, 1 or 4)``.
    """

    kind: ClassVar[str] = ""
    fields: ClassVar[tuple[str, ...]] = ()
    #: field -> ("positive" | "nonnegative" | "nonzero") sign rule checked at construction
    rules: ClassVar[dict[str, str]] = {}
    #: fields that may be left out (of a frame or a dict) and their value then
    defaults: ClassVar[dict[str, float]] = {}
    #: an adapted gain's ``(name, symbol, unit, floor field, ceiling field)`` (plots);
    #: None for fixed gains
    adapted: ClassVar[tuple[str, str, str, str, str] | None] = None
    #: fields that may be None: the adaptive ceiling, then from physics for the
    #: trajectory's car when :func:`smo.observe` runs (:mod:`smo.ceilings`)
    optional: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        name = type(self).__name__
        lead = 1
        for f in self.fields:
            if f in self.optional and getattr(self, f) is None:
                continue
            arr = _as_field(name, f, getattr(self, f))
            rule = self.rules.get(f)
            if rule == "positive" and np.any(arr <= 0):
                raise InputError(
                    f"{name}.{f} must be > 0, got min {arr.min():g} (shape {arr.shape})"
                )
            if rule == "nonnegative" and np.any(arr < 0):
                raise InputError(
                    f"{name}.{f} must be >= 0, got min {arr.min():g} (shape {arr.shape})"
                )
            if rule == "nonzero" and np.any(arr == 0):
                raise InputError(f"{name}.{f} must be nonzero, got a zero (shape {arr.shape})")
            if arr.shape[0] != 1:
                if lead not in (1, arr.shape[0]):
                    raise InputError(
                        f"{name}.{f} has {arr.shape[0]} settings but another field has {lead}; "
                        f"leading sizes must be 1 or a common B"
                    )
                lead = arr.shape[0]
            object.__setattr__(self, f, arr)
        object.__setattr__(self, "_n", lead)

    # -- shapes ------------------------------------------------------------------------
    @property
    def n_settings(self) -> int:
        """Number of gain settings ``B`` (1 when every field has leading size 1)."""
        return int(self._n)  # type: ignore[attr-defined]

    def __len__(self) -> int:
        return self.n_settings

    def broadcast(self, B: int | None = None) -> dict[str, np.ndarray]:
        """Every field as a contiguous ``(B, 4)`` float64 array.

        Parameters
        ----------
        B : int, optional
            Number of settings; defaults to :attr:`n_settings`. Must equal it unless
            ``n_settings == 1`` (then the single setting is repeated).
        """
        B = self.n_settings if B is None else int(B)
        if self.n_settings not in (1, B):
            raise InputError(f"cannot broadcast {self.n_settings} gain settings to B={B}")
        # a copy, always: a (B, 4) field comes back from broadcast_to as a read-only view,
        # which parameters built on it would share (a diverged lane could not be frozen)
        return {
            f: np.array(np.broadcast_to(getattr(self, f), (B, 4)), order="C") for f in self.given
        }

    @property
    def given(self) -> tuple[str, ...]:
        """The fields that are set (all but an absent :attr:`optional` ceiling)."""
        return tuple(f for f in self.fields if getattr(self, f) is not None)

    def replace(self, **changes: Any) -> Gains:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def take(self, indices: int | Sequence[int] | np.ndarray) -> Gains:
        """The settings at ``indices`` (in that order) as a new gains object."""
        idx = np.atleast_1d(np.asarray(indices))
        if idx.dtype.kind not in "iu" or idx.ndim != 1:
            raise InputError(f"gain setting indices must be integers, got {indices!r}")
        B = self.n_settings
        if idx.size and (idx.min() < -B or idx.max() >= B):
            raise InputError(f"gain setting index out of range 0..{B - 1}: {idx.tolist()}")
        out: dict[str, Any] = {}
        for f in self.fields:
            arr = getattr(self, f)
            out[f] = None if arr is None else np.broadcast_to(arr, (B, arr.shape[1]))[idx]
        return type(self)(**out)

    @classmethod
    def concat(cls, items: Sequence[Gains]) -> Gains:
        """Stack several gain objects of this class into one with the summed ``B``."""
        if not items:
            raise InputError(f"{cls.__name__}.concat needs at least one gains object")
        for g in items:
            if not isinstance(g, cls):
                raise InputError(f"{cls.__name__}.concat got a {type(g).__name__}")
        out: dict[str, Any] = {}
        for f in cls.fields:
            unset = [getattr(g, f) is None for g in items]
            if all(unset):
                out[f] = None
            elif any(unset):
                raise InputError(
                    f"{cls.__name__}.concat: {f} is set in some gains and absent (from "
                    "physics) in others; set it in all or none"
                )
            else:
                out[f] = np.concatenate([g.broadcast()[f] for g in items], axis=0)
        return cls(**out)

    # -- reporting ---------------------------------------------------------------------
    def to_frame(self) -> pd.DataFrame:
        """One row per setting (column ``setting``), one column per field.

        A field that is equal on the four wheels of every setting gives one column named
        after it (``lambda1``); otherwise four columns ``lambda1_FL`` ... ``lambda1_RR``.
        :meth:`from_frame` reads both forms back.
        """
        import pandas as pd  # lazy: pandas

        full = self.broadcast()
        cols: dict[str, Any] = {"setting": np.arange(self.n_settings)}
        for f, arr in full.items():
            if np.all(arr == arr[:, :1]):
                cols[f] = arr[:, 0].copy()
            else:
                for j, w in enumerate(WHEELS):
                    cols[f"{f}_{w}"] = arr[:, j].copy()
        return pd.DataFrame(cols)

    def lane_frame(self) -> pd.DataFrame:
        """One row per setting x wheel (columns ``setting``, ``wheel`` and each field)."""
        import pandas as pd  # lazy: pandas

        full = self.broadcast()
        B = self.n_settings
        cols: dict[str, Any] = {
            "setting": np.repeat(np.arange(B), 4),
            "wheel": np.tile(np.array(WHEELS, dtype=object), B),
        }
        for f, arr in full.items():
            cols[f] = arr.reshape(-1).copy()
        return pd.DataFrame(cols)

    def as_dict(self) -> dict[str, Any]:
        """Plain-Python form (``kind`` plus each field as a float or nested lists).

        A field constant over settings and wheels becomes a float, one constant over
        settings a list of four, else a ``B x (1 or 4)`` nested list. TOML/JSON friendly;
        :func:`gains_from_dict` inverts it.
        """
        out: dict[str, Any] = {"kind": self.kind}
        for f in self.given:
            arr = getattr(self, f)
            if np.all(arr == arr.flat[0]):
                out[f] = float(arr.flat[0])
            elif arr.shape[0] == 1:
                out[f] = [float(v) for v in np.broadcast_to(arr, (1, 4))[0]]
            else:
                out[f] = arr.tolist()
        return out

    @classmethod
    def from_frame(cls, frame: Any) -> Gains:
        """Build from a DataFrame or a mapping of columns (one row per setting).

        Each field is read from a column named after it (``lambda1``: same value on all
        wheels) or from four columns ``lambda1_FL`` ... ``lambda1_RR``. Other columns are
        ignored, so a tuning population or :meth:`to_frame` output can be passed as is; a
        field with a default (:attr:`defaults`, e.g. ``KalmanGains.q_omega``) or an
        :attr:`optional` ceiling (then None: from physics) may be absent.
        """
        cols = frame if isinstance(frame, Mapping) else {c: frame[c] for c in frame.columns}
        out: dict[str, np.ndarray | None] = {}
        for f in cls.fields:
            wheel_cols = [f"{f}_{w}" for w in WHEELS]
            if f in cols:
                out[f] = np.asarray(cols[f], dtype=float).reshape(-1, 1)
            elif all(c in cols for c in wheel_cols):
                out[f] = np.stack([np.asarray(cols[c], dtype=float) for c in wheel_cols], axis=1)
            elif f in cls.defaults:
                out[f] = np.full((1, 1), cls.defaults[f])
            elif f in cls.optional:
                out[f] = None
            else:
                raise InputError(
                    f"{cls.__name__}.from_frame: no column {f!r} (or {wheel_cols[0]!r}..); "
                    f"columns: {', '.join(map(str, cols))}"
                )
        return cls(**out)

    def __repr__(self) -> str:
        parts = ", ".join(f"{f}={_short(getattr(self, f))}" for f in self.fields)
        return f"{type(self).__name__}({parts}; B={self.n_settings})"


def _short(arr: np.ndarray | None) -> str:
    if arr is None:
        return "physics"
    if np.all(arr == arr.flat[0]):
        return f"{arr.flat[0]:g}"
    return f"array{arr.shape}"


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class FOSMOGains(Gains):
    """First-order sliding-mode observer gains (paper eq. 10, Table 1).

    Parameters
    ----------
    lambda1 : array_like, ([B or 1] x [4 or 1])
        Position-injection gain [rad/s], > 0.
    lambda2 : array_like, ([B or 1] x [4 or 1])
        Velocity-injection gain [rad/s^2], > 0.
    lambda3 : array_like, ([B or 1] x [4 or 1])
        Force-injection gain [N/s], nonzero; it must have the sign of ``U = -r/J``
        (negative) for the force loop to be stable. See :meth:`from_damping`.
    """

    lambda1: Any
    lambda2: Any
    lambda3: Any

    kind: ClassVar[str] = "fosmo"
    fields: ClassVar[tuple[str, ...]] = ("lambda1", "lambda2", "lambda3")
    rules: ClassVar[dict[str, str]] = {
        "lambda1": "positive",
        "lambda2": "positive",
        "lambda3": "nonzero",
    }

    @classmethod
    def from_damping(cls, lambda1: Any, lambda2: Any, zeta: Any, U: Any) -> FOSMOGains:
        r"""Gains whose averaged force loop has damping ratio ``zeta``.

        On the sliding surface the force loop is
        :math:`s^2 + (\lambda_2/\lambda_1)s + U\lambda_3/\lambda_1 = 0`, so

        .. math:: \lambda_3 = \frac{\lambda_1 (\lambda_2/\lambda_1)^2}{4\zeta^2 U}

        (docs/physics.md, "The wheel model"), which has the sign of ``U``.

        Parameters
        ----------
        lambda1, lambda2 : array_like, ([B or 1] x [4 or 1])
        zeta : array_like, ([B or 1] x [4 or 1])
            Damping ratio, > 0.
        U : array_like, ([B or 1] x [4 or 1])
            Input gain ``-r/J`` [rad/(N s^2)] of each wheel (e.g. ``-traj.radius/traj.inertia``).
        """
        l1 = _as_field(cls.__name__, "lambda1", lambda1)
        l2 = _as_field(cls.__name__, "lambda2", lambda2)
        z = _as_field(cls.__name__, "zeta", zeta)
        u = _as_field(cls.__name__, "U", U)
        if np.any(z <= 0):
            raise InputError(f"FOSMOGains.from_damping: zeta must be > 0, got min {z.min():g}")
        if np.any(u == 0):
            raise InputError("FOSMOGains.from_damping: U must be nonzero")
        if np.any(l1 <= 0):
            raise InputError(f"FOSMOGains.lambda1 must be > 0, got min {l1.min():g}")
        try:
            l3 = l1 * (l2 / l1) ** 2 / (4.0 * z**2 * u)
        except ValueError:
            raise InputError("FOSMOGains.from_damping: inputs do not broadcast together") from None
        return cls(lambda1=l1, lambda2=l2, lambda3=l3)


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class SOSMOGains(Gains):
    """Second-order (super-twisting) sliding-mode observer gains (eqs. 21-22, 32, Table 2).

    Parameters
    ----------
    alpha : array_like, ([B or 1] x [4 or 1])
        Gain of the ``|e|^(1/2)`` injection [rad^0.5/s], > 0.
    beta : array_like, ([B or 1] x [4 or 1])
        Gain of the discontinuous injection [rad/s^2], > 0; must exceed the largest
        ``|f - f_hat + U Fx + mu|`` (about ``r |Fx| / J``).
    tau : array_like, ([B or 1] x [4 or 1])
        Time constant [s] of the first-order low-pass that turns ``z2`` into the force
        (eq. 32); > 0 here; under the euler scheme ``>= dt``, checked by
        :func:`smo.observe` (the implicit scheme takes any ``tau > 0``).
    """

    alpha: Any
    beta: Any
    tau: Any

    kind: ClassVar[str] = "sosmo"
    fields: ClassVar[tuple[str, ...]] = ("alpha", "beta", "tau")
    rules: ClassVar[dict[str, str]] = {"alpha": "positive", "beta": "positive", "tau": "positive"}


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class AdaptiveSOSMOGains(Gains):
    r"""Adaptive-gain super-twisting observer gains (:mod:`smo.sosmo_adaptive`; Shtessel,
    Taleb & Plestan, Automatica 48(5), 2012): the gain ``alpha`` is a state that grows
    at ``rate`` while ``|e| >= mu`` and decreases at ``rate`` while ``|e| < mu``, within
    ``[alpha_min, alpha_max]``, and :math:`\beta = 2\varepsilon\alpha + \lambda +
    4\varepsilon^2`.

    Parameters
    ----------
    alpha_min : array_like, ([B or 1] x [4 or 1])
        Floor of the adapted gain [rad^0.5/s], > 0; ``alpha(0) = alpha_min``.
    alpha_max : array_like, ([B or 1] x [4 or 1]) or None
        Ceiling [rad^0.5/s], ``>= alpha_min``. None (default): from physics when
        :func:`smo.observe` runs, for the trajectory's car (:mod:`smo.ceilings`:
        ``beta(alpha_max)`` covers the largest perturbation the tire allows).
    rate : array_like, ([B or 1] x [4 or 1])
        Adaptation rate ``omega1 sqrt(gamma1 / 2)`` [rad^0.5/s^2], > 0.
    eps : array_like, ([B or 1] x [4 or 1])
        ``beta``'s slope over ``2 alpha`` [rad^0.5/s], > 0.
    lam : array_like, ([B or 1] x [4 or 1])
        ``beta``'s offset [rad/s^2], >= 0.
    mu : array_like, ([B or 1] x [4 or 1])
        Sliding-loss threshold on ``|e|`` [rad], > 0; the rule
        :func:`smo.sosmo_adaptive.mu_rule` ties it to the sensor's resolution.
    tau : array_like, ([B or 1] x [4 or 1])
        Force low-pass time constant [s], ``>= dt`` (checked by :func:`smo.observe`).
    """

    alpha_min: Any
    rate: Any
    eps: Any
    lam: Any
    mu: Any
    tau: Any
    alpha_max: Any = dataclasses.field(default=None, kw_only=True)

    kind: ClassVar[str] = "sosmo-adaptive"
    optional: ClassVar[tuple[str, ...]] = ("alpha_max",)
    adapted: ClassVar[tuple[str, str, str, str, str] | None] = (
        "alpha", "α", "rad$^{1/2}$/s", "alpha_min", "alpha_max",
    )  # fmt: skip
    fields: ClassVar[tuple[str, ...]] = (
        "alpha_min",
        "alpha_max",
        "rate",
        "eps",
        "lam",
        "mu",
        "tau",
    )
    rules: ClassVar[dict[str, str]] = {
        "alpha_min": "positive",
        "alpha_max": "positive",
        "rate": "positive",
        "eps": "positive",
        "lam": "nonnegative",
        "mu": "positive",
        "tau": "positive",
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.alpha_max is None:
            return
        lo, hi = np.broadcast_arrays(self.alpha_min, self.alpha_max)
        if np.any(lo > hi):
            raise InputError(
                "AdaptiveSOSMOGains.alpha_min must be <= alpha_max, got "
                f"alpha_min {self.alpha_min.max():g} > alpha_max {self.alpha_max.min():g} "
                f"(shapes {self.alpha_min.shape}, {self.alpha_max.shape})"
            )

    def beta_at(self, alpha: Any) -> np.ndarray:
        """``beta = 2 eps alpha + lam + 4 eps^2`` [rad/s^2] at gain ``alpha`` (broadcast
        with the fields)."""
        return 2.0 * self.eps * np.asarray(alpha, dtype=float) + self.lam + 4.0 * self.eps**2

    @property
    def beta_max(self) -> np.ndarray:
        """``beta`` at ``alpha_max`` [rad/s^2], shape ``(1 or B, 1 or 4)``."""
        if self.alpha_max is None:
            raise InputError(
                "AdaptiveSOSMOGains.alpha_max is not set (from physics for a trajectory: "
                "smo.ceilings.with_ceiling)"
            )
        return self.beta_at(self.alpha_max)


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class AdaptiveFOSMOGains(Gains):
    r"""Adaptive-gain FOSMO gains (:mod:`smo.fosmo_adaptive`; Plestan, Shtessel, Bregeault
    & Poznyak, Int. J. Control 83(9), 2010): ``lambda1`` is a state that grows at
    ``rate |e|`` while ``|e| >= mu`` and decreases at ``rate |e|`` while ``|e| < mu``,
    within ``[lambda1_min, lambda1_max]``; ``lambda2 = r21 lambda1`` and ``lambda3`` by
    the damping rule, so the averaged force loop
    :math:`s^2 + r_{21} s + U\lambda_3/\lambda_1` keeps its poles while ``lambda1``
    adapts.

    Parameters
    ----------
    lambda1_min : array_like, ([B or 1] x [4 or 1])
        Floor of the adapted ``lambda1`` [rad/s], > 0; ``lambda1(0) = lambda1_min``.
    lambda1_max : array_like, ([B or 1] x [4 or 1]) or None
        Ceiling [rad/s], ``>= lambda1_min``. None (default): from physics when
        :func:`smo.observe` runs, for the trajectory's car (:mod:`smo.ceilings`:
        ``lambda2 = r21 lambda1_max`` covers the largest perturbation the tire allows).
    r21 : array_like, ([B or 1] x [4 or 1])
        ``lambda2 / lambda1`` [1/s], > 0: the averaged force loop's ``2 zeta omega_n``.
    zeta : array_like, ([B or 1] x [4 or 1])
        Damping ratio of the averaged force loop, > 0:
        :math:`\lambda_3/\lambda_1 = r_{21}^2 / (4\zeta^2 U)`.
    rate : array_like, ([B or 1] x [4 or 1])
        Adaptation gain ``K_bar`` [1/s^2], > 0: ``d(lambda1)/dt = rate |e| sign(|e| - mu)``.
    mu : array_like, ([B or 1] x [4 or 1])
        Sliding-loss threshold on ``|e|`` [rad], > 0: ``2 max(q, lambda1_max dt)`` by the
        rule of :mod:`smo.fosmo_adaptive` (``q`` the sensor's count).
    """

    lambda1_min: Any
    r21: Any
    zeta: Any
    rate: Any
    mu: Any
    lambda1_max: Any = dataclasses.field(default=None, kw_only=True)

    kind: ClassVar[str] = "fosmo-adaptive"
    optional: ClassVar[tuple[str, ...]] = ("lambda1_max",)
    adapted: ClassVar[tuple[str, str, str, str, str] | None] = (
        "lambda1", "λ1", "rad/s", "lambda1_min", "lambda1_max",
    )  # fmt: skip
    fields: ClassVar[tuple[str, ...]] = (
        "lambda1_min",
        "lambda1_max",
        "r21",
        "zeta",
        "rate",
        "mu",
    )
    rules: ClassVar[dict[str, str]] = {f: "positive" for f in fields}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.lambda1_max is None:
            return
        lo, hi = np.broadcast_arrays(self.lambda1_min, self.lambda1_max)
        if np.any(lo > hi):
            raise InputError(
                "AdaptiveFOSMOGains.lambda1_min must be <= lambda1_max, got lambda1_min "
                f"{self.lambda1_min.max():g} > lambda1_max {self.lambda1_max.min():g} "
                f"(shapes {self.lambda1_min.shape}, {self.lambda1_max.shape})"
            )


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class KalmanGains(Gains):
    r"""Steady-state Kalman filter baseline (:mod:`smo.kalman`; docs/physics.md, "The Kalman
    baseline").

    The filter's model is the wheel's, with the force as a random walk:
    :math:`\dot\varphi = \omega`, :math:`\dot\omega = \hat f + U F_x + w_\omega`,
    :math:`\dot F_x = w`, measured :math:`y = \varphi + v`; the gains below are the
    noise intensities, from which :func:`smo.kalman.prescale` solves for the gain.

    Parameters
    ----------
    q : array_like, ([B or 1] x [4 or 1])
        Intensity of the force random walk ``w`` [N^2/s], > 0: the force's variance grows
        by ``q dt`` per step (e.g. ``dF^2 / dT`` for a change ``dF`` expected within ``dT``).
    r : array_like, ([B or 1] x [4 or 1])
        Variance of one angle sample ``v`` [rad^2], > 0 (``q_enc^2 / 12`` for an encoder
        with count size ``q_enc = 2 pi / counts``).
    q_omega : array_like, ([B or 1] x [4 or 1]), optional
        Intensity of a process noise ``w_omega`` on the wheel speed [rad^2/s^3], >= 0
        (default 0: the speed follows the model exactly).
    """

    q: Any
    r: Any
    q_omega: Any = 0.0

    kind: ClassVar[str] = "kalman"
    fields: ClassVar[tuple[str, ...]] = ("q", "r", "q_omega")
    rules: ClassVar[dict[str, str]] = {"q": "positive", "r": "positive", "q_omega": "nonnegative"}
    defaults: ClassVar[dict[str, float]] = {"q_omega": 0.0}


#: every gains class by its ``kind`` (the classes above; :data:`smo.registry.KINDS`
#: lists the same, in the registry's order)
_KINDS: dict[str, type[Gains]] = {c.kind: c for c in Gains.__subclasses__()}


def gains_from_dict(data: Mapping[str, Any], kind: str | None = None) -> Gains:
    """Gains from a mapping with ``kind`` (``fosmo``/``sosmo``/``kalman``) and its fields.

    Inverse of :meth:`Gains.as_dict`; extra keys are an error naming them; fields with a
    default (``KalmanGains.q_omega``) may be left out.
    """
    kind = kind or data.get("kind")
    if kind not in _KINDS:
        raise InputError(f"unknown observer kind {kind!r}; valid: {', '.join(_KINDS)}")
    cls = _KINDS[kind]
    extra = sorted(set(data) - set(cls.fields) - {"kind"})
    missing = [
        f for f in cls.fields if f not in data and f not in cls.defaults and f not in cls.optional
    ]
    if missing or extra:
        raise InputError(
            f"{cls.__name__} needs fields {', '.join(cls.fields)}; "
            f"missing: {', '.join(missing) or '-'}; unknown: {', '.join(extra) or '-'}"
        )
    return cls(**{f: data[f] for f in cls.fields if f in data})
