"""Search spaces as data: log-scale ranges for each observer's gains.

A :class:`SearchSpace` is an observer name, a tuple of :class:`Param` (one gain each, with
a log-scale range) and a wheel ``split``:

* ``shared`` -- one value per gain for all four wheels (the paper's tables use equal
  gains on every wheel), so an Optuna parameter is named after the gain (``alpha``);
* ``front-rear`` -- one value for the front axle (FL, FR) and one for the rear axle
  (RL, RR), parameters ``alpha_front`` / ``alpha_rear``.

Which gains are searched
------------------------
SOSMO (paper eqs. 21-22, 32): ``alpha`` [rad^0.5/s], ``beta`` [rad/s^2] and the force
low-pass time constant ``tau`` [s].

FOSMO (paper eq. 10): ``lambda1`` [rad/s], ``lambda2`` [rad/s^2] and the damping ratio
``zeta`` [-] of the averaged force loop instead of ``lambda3`` itself. On the sliding
surface the force loop is ``s^2 + (lambda2/lambda1) s + U lambda3 / lambda1 = 0`` with
``U = -r/J`` (DESIGN.md), so

.. math::

    \\lambda_3 = \\frac{\\lambda_1 (\\lambda_2/\\lambda_1)^2}{4 \\zeta^2 U}.

Searching ``zeta`` is chosen over ``lambda3`` because (i) the useful ``lambda3`` range
moves by decades with ``lambda2/lambda1`` (it scales as ``lambda2^2/lambda1``), so a
box in ``(lambda1, lambda2, lambda3)`` is mostly unstable or over-damped corners, while
``zeta`` in ``[0.05, 5]`` is meaningful for every ``(lambda1, lambda2)``; (ii) ``lambda3``
carries the sign and the size of ``U`` (it differs between front and rear wheels and
between cars), ``zeta`` is dimensionless and transfers between scenarios; (iii) presets
already document their ``zeta``. The wheel's ``U`` is taken from each trajectory's
``radius`` and ``inertia`` when gains are built (:meth:`SearchSpace.to_gains`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

import smo
from models.errors import InputError
from models.trajectory import Trajectory
from models.validate import check_choice, check_number

if TYPE_CHECKING:
    import optuna
    import pandas as pd

OBSERVERS: tuple[str, ...] = ("fosmo", "sosmo")
SPLITS: tuple[str, ...] = ("shared", "front-rear")
#: Wheel columns of each axle in ``models.WHEELS`` order (FL, FR, RL, RR).
AXLES: dict[str, tuple[int, ...]] = {"front": (0, 1), "rear": (2, 3)}


@dataclasses.dataclass(frozen=True)
class Param:
    """One searched gain: a name from the paper, a range ``[low, high]`` and a unit.

    ``log`` ranges are sampled uniformly in ``log(value)`` (Optuna ``log=True``).
    """

    name: str
    low: float
    high: float
    unit: str
    log: bool = True

    def __post_init__(self) -> None:
        # a log range needs low > 0; every range needs low < high
        check_number(
            "Param", f"{self.name}.low", self.low, lo=0 if self.log else None, lo_open=True
        )
        check_number("Param", f"{self.name}.high", self.high, lo=self.low, lo_open=True)


#: Default ranges: a decade or more either side of the paper's tables (FOSMO lambda1 = 1.2,
#: lambda2 = 75 / 150; SOSMO alpha = 1.5 / 10, beta = 150) and of Levant's rule.
DEFAULT_PARAMS: dict[str, tuple[Param, ...]] = {
    "fosmo": (
        Param("lambda1", 0.1, 300.0, "rad/s"),
        Param("lambda2", 5.0, 5000.0, "rad/s^2"),
        Param("zeta", 0.05, 5.0, "-"),
    ),
    "sosmo": (
        Param("alpha", 0.1, 100.0, "rad^0.5/s"),
        Param("beta", 10.0, 5000.0, "rad/s^2"),
        Param("tau", 0.002, 0.5, "s"),
    ),
}


def lambda3_from_zeta(
    lambda1: np.ndarray, lambda2: np.ndarray, zeta: np.ndarray, U: np.ndarray
) -> np.ndarray:
    """FOSMO ``lambda3`` that gives the averaged force loop damping ratio ``zeta``.

    .. math:: \\lambda_3 = \\lambda_1 (\\lambda_2/\\lambda_1)^2 / (4 \\zeta^2 U)

    Parameters
    ----------
    lambda1, lambda2, zeta : ndarray, broadcastable to ``(B, 4)``
    U : ndarray, shape ``(4,)`` -- ``-r/J`` per wheel [1/(kg m)].

    Returns
    -------
    ndarray, shape ``(B, 4)`` -- ``lambda3`` [N/s], with the sign of ``U``.
    """
    lambda1, lambda2, zeta = (np.asarray(a, dtype=float) for a in (lambda1, lambda2, zeta))
    return lambda1 * (lambda2 / lambda1) ** 2 / (4.0 * zeta**2 * np.asarray(U, dtype=float))


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """The gains searched for one observer, their ranges and the wheel split.

    Parameters
    ----------
    observer : ``"fosmo"`` or ``"sosmo"``
    params : tuple of Param -- the observer's gains (see the module docstring).
    split : ``"shared"`` or ``"front-rear"``
    """

    observer: str
    params: tuple[Param, ...]
    split: str = "shared"

    def __post_init__(self) -> None:
        check_choice("SearchSpace", "observer", self.observer, OBSERVERS)
        check_choice("SearchSpace", "split", self.split, SPLITS)
        want = [p.name for p in DEFAULT_PARAMS[self.observer]]
        got = [p.name for p in self.params]
        if sorted(got) != sorted(want):
            raise InputError(
                f"{self.observer} search space must have gains {', '.join(want)}, got "
                f"{', '.join(got) or 'none'}"
            )

    @classmethod
    def default(cls, observer: str, split: str = "shared") -> SearchSpace:
        """The default space of ``observer`` (``DEFAULT_PARAMS``) with ``split``."""
        check_choice("SearchSpace", "observer", observer, OBSERVERS)
        return cls(observer, DEFAULT_PARAMS[observer], split)

    # -- names and distributions ---------------------------------------------------------
    @property
    def groups(self) -> tuple[str, ...]:
        """Wheel groups: ``("",)`` when shared, ``("front", "rear")`` when split."""
        return ("",) if self.split == "shared" else ("front", "rear")

    @property
    def names(self) -> list[str]:
        """Optuna parameter names, e.g. ``["alpha", "beta", "tau"]`` or ``alpha_front``..."""
        return [self._name(p.name, g) for p in self.params for g in self.groups]

    @staticmethod
    def _name(base: str, group: str) -> str:
        return f"{base}_{group}" if group else base

    def param(self, name: str) -> Param:
        """The :class:`Param` behind an Optuna parameter name (``alpha_front`` -> alpha)."""
        base = name.rsplit("_", 1)[0] if name.endswith(("_front", "_rear")) else name
        for p in self.params:
            if p.name == base:
                return p
        raise InputError(f"unknown gain {name!r}; valid: {', '.join(self.names)}")

    def distributions(self) -> dict[str, optuna.distributions.FloatDistribution]:
        """``{name: FloatDistribution(low, high, log=...)}`` for ``study.ask``."""
        from optuna.distributions import FloatDistribution  # heavy; only when asked

        return {
            n: FloatDistribution(self.param(n).low, self.param(n).high, log=self.param(n).log)
            for n in self.names
        }

    def suggest(self, trial: optuna.Trial) -> dict[str, float]:
        """Suggest every parameter on an Optuna ``trial``; returns ``{name: value}``."""
        out = {}
        for n in self.names:
            p = self.param(n)
            out[n] = trial.suggest_float(n, p.low, p.high, log=p.log)
        return out

    # -- sampling ------------------------------------------------------------------------
    def sample_random(self, n: int, seed: int | None = 0) -> pd.DataFrame:
        """``n`` settings drawn independently, log-uniform in each range (as Optuna's
        ``RandomSampler`` does); a frame with one column per name, shape ``(n, P)``."""
        import pandas as pd

        rng = np.random.default_rng(seed)
        cols = {}
        for name in self.names:
            p = self.param(name)
            if p.log:
                cols[name] = np.exp(rng.uniform(math.log(p.low), math.log(p.high), n))
            else:
                cols[name] = rng.uniform(p.low, p.high, n)
        return pd.DataFrame(cols)

    def validate_frame(self, settings: pd.DataFrame | Mapping[str, Any]) -> None:
        """Raise :class:`InputError` unless ``settings`` has every name, finite and > 0."""
        missing = [n for n in self.names if n not in settings]
        if missing:
            raise InputError(
                f"settings are missing gains {', '.join(missing)}; needed: {', '.join(self.names)}"
            )
        for n in self.names:
            v = np.asarray(settings[n], dtype=float).reshape(-1)
            bad = ~(np.isfinite(v) & (v > 0))
            if bad.any():  # the first bad value, in the one wording
                check_number("settings", n, float(v[bad][0]), lo=0, lo_open=True)

    # -- gains ---------------------------------------------------------------------------
    def wheel_array(self, settings: Mapping[str, Any], base: str) -> np.ndarray:
        """Gain ``base`` per setting and wheel, shape ``(B, 4)``, from ``settings``
        (a frame or a dict of ``(B,)`` arrays keyed by :attr:`names`)."""
        if self.split == "shared":
            v = np.asarray(settings[base], dtype=float).reshape(-1, 1)
            return np.repeat(v, 4, axis=1)
        front = np.asarray(settings[f"{base}_front"], dtype=float).reshape(-1)
        rear = np.asarray(settings[f"{base}_rear"], dtype=float).reshape(-1)
        out = np.empty((front.size, 4))
        out[:, list(AXLES["front"])] = front[:, None]
        out[:, list(AXLES["rear"])] = rear[:, None]
        return out

    def to_gains(
        self, settings: pd.DataFrame | Mapping[str, Any], traj: Trajectory
    ) -> smo.FOSMOGains | smo.SOSMOGains:
        """Observer gains for ``B`` settings on trajectory ``traj``.

        Parameters
        ----------
        settings : DataFrame or mapping of ``(B,)`` arrays keyed by :attr:`names`
        traj : models.Trajectory -- gives ``U = -r/J`` per wheel (FOSMO only).

        Returns
        -------
        ``smo.FOSMOGains`` or ``smo.SOSMOGains`` with fields of shape ``(B, 4)``.
        """
        self.validate_frame(settings)
        if self.observer == "sosmo":
            return smo.SOSMOGains(
                alpha=self.wheel_array(settings, "alpha"),
                beta=self.wheel_array(settings, "beta"),
                tau=self.wheel_array(settings, "tau"),
            )
        lambda1 = self.wheel_array(settings, "lambda1")
        lambda2 = self.wheel_array(settings, "lambda2")
        zeta = self.wheel_array(settings, "zeta")
        U = -np.asarray(traj.radius, dtype=float) / np.asarray(traj.inertia, dtype=float)
        return smo.FOSMOGains(lambda1, lambda2, lambda3_from_zeta(lambda1, lambda2, zeta, U))

    # -- identity (stored in the study's user_attrs) -------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description; two spaces are the same search iff these are equal."""
        return {
            "observer": self.observer,
            "split": self.split,
            "params": [dataclasses.asdict(p) for p in self.params],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SearchSpace:
        """Inverse of :meth:`to_dict`."""
        return cls(d["observer"], tuple(Param(**p) for p in d["params"]), d.get("split", "shared"))

    def describe(self) -> str:
        """One line, e.g. ``sosmo/shared: alpha in [0.1, 100] rad^0.5/s (log), ...``."""
        parts = [
            f"{p.name} in [{p.low:g}, {p.high:g}] {p.unit}{' (log)' if p.log else ''}"
            for p in self.params
        ]
        return f"{self.observer}/{self.split}: " + ", ".join(parts)

    def fingerprint(self) -> str:
        """Canonical JSON of :meth:`to_dict` (sorted keys)."""
        return json.dumps(self.to_dict(), sort_keys=True)


def parse_ranges(observer: str, spec: str | None, split: str = "shared") -> SearchSpace:
    """A space from ``"alpha=0.5:50,beta=50:2000"``: override some default ranges.

    Items not mentioned keep :data:`DEFAULT_PARAMS`; ``name=low:high[:lin]`` (log unless
    ``lin``).
    """
    space = SearchSpace.default(observer, split)
    if not spec:
        return space
    params = {p.name: p for p in space.params}
    for item in _split_items(spec, "--ranges"):
        name, _, rng = item.partition("=")
        name = name.strip()
        if name not in params:
            raise InputError(
                f"--ranges: unknown gain {name!r} for {observer}; valid: {', '.join(params)}"
            )
        fields = rng.split(":")
        if len(fields) not in (2, 3) or (len(fields) == 3 and fields[2] not in ("log", "lin")):
            raise InputError(f"--ranges: {item!r} must be NAME=LOW:HIGH[:log|lin]")
        low, high = (_float(f, "--ranges", item) for f in fields[:2])
        log = len(fields) == 2 or fields[2] == "log"
        params[name] = dataclasses.replace(params[name], low=low, high=high, log=log)
    return SearchSpace(observer, tuple(params.values()), split)


def _split_items(spec: str, what: str) -> list[str]:
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if not items:
        raise InputError(f"{what}: empty specification")
    return items


def _float(text: str, what: str, item: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{what}: {text!r} in {item!r} is not a number") from None


def parse_grid(space: SearchSpace, spec: str) -> pd.DataFrame:
    """A dense grid of settings from a spec such as
    ``alpha=0.5:50:log:64,beta=50:2000:log:64,tau=0.03``.

    Each item is ``NAME=VALUE`` (fixed) or ``NAME=LOW:HIGH:log|lin:COUNT``. ``NAME`` is a
    parameter name of ``space`` (``alpha_front``) or, with the front-rear split, a gain
    name (``alpha``) that sets both axles. Every parameter must be given.

    Returns
    -------
    DataFrame, shape ``(prod(COUNT), P)`` -- the Cartesian product, first name slowest.
    """
    import pandas as pd

    axes: dict[str, np.ndarray] = {}
    for item in _split_items(spec, "--grid"):
        name, eq, rng = item.partition("=")
        name = name.strip()
        if not eq:
            raise InputError(f"--grid: {item!r} must be NAME=VALUE or NAME=LOW:HIGH:log|lin:COUNT")
        targets = (
            [name]
            if name in space.names
            else [n for n in space.names if space.param(n).name == name]
            if name in {p.name for p in space.params}
            else []
        )
        if not targets:
            raise InputError(
                f"--grid: unknown gain {name!r} for {space.observer}/{space.split}; "
                f"valid: {', '.join(space.names)}"
            )
        fields = rng.split(":")
        if len(fields) == 1:
            values = np.array([_float(fields[0], "--grid", item)])
        elif len(fields) == 4 and fields[2] in ("log", "lin"):
            low, high = (_float(f, "--grid", item) for f in fields[:2])
            try:
                count = int(fields[3])
            except ValueError:
                count = 0
            if count < 1:
                raise InputError(f"--grid: COUNT in {item!r} must be an integer >= 1")
            if fields[2] == "log":
                if low <= 0 or high <= 0:
                    raise InputError(f"--grid: log range in {item!r} needs LOW, HIGH > 0")
                values = np.geomspace(low, high, count)
            else:
                values = np.linspace(low, high, count)
        else:
            raise InputError(f"--grid: {item!r} must be NAME=VALUE or NAME=LOW:HIGH:log|lin:COUNT")
        for v in values[~(np.isfinite(values) & (values > 0))][:1]:
            check_number("", f"--grid {name}", float(v), lo=0, lo_open=True)
        for t in targets:
            if t in axes:
                raise InputError(f"--grid: {t} given twice")
            axes[t] = values
    missing = [n for n in space.names if n not in axes]
    if missing:
        raise InputError(
            f"--grid: missing {', '.join(missing)}; every gain of "
            f"{space.observer}/{space.split} needs a value: {', '.join(space.names)}"
        )
    size = math.prod(v.size for v in axes.values())
    if size > MAX_SWEEP:
        raise InputError(f"--grid: {size} settings exceed the limit of {MAX_SWEEP}")
    mesh = np.meshgrid(*(axes[n] for n in space.names), indexing="ij")
    return pd.DataFrame({n: m.reshape(-1) for n, m in zip(space.names, mesh)})


#: Largest sweep (grid size or ``--random N``).
MAX_SWEEP = 100_000


def settings_from_params(space: SearchSpace, rows: Sequence[Mapping[str, float]]) -> pd.DataFrame:
    """A settings frame from a list of ``{name: value}`` dicts (e.g. trial params)."""
    import pandas as pd

    frame = pd.DataFrame(list(rows), columns=space.names)
    space.validate_frame(frame)
    return frame
