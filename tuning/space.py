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
``U = -r/J`` (docs/physics.md), so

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

Adaptive-gain SOSMO (:class:`smo.AdaptiveSOSMOGains`, :mod:`smo.sosmo_adaptive`): the
adapted gain's floor ``alpha_min``, the rate, ``beta``'s slope ``eps`` and offset ``lam``
(``beta = 2 eps alpha + lam + 4 eps^2``), the threshold ``mu`` and ``tau``, all log. The
ceiling ``alpha_max`` is not searched: it comes from physics for each case's car when
the gains run (:mod:`smo.ceilings`), so it covers the largest perturbation that car's
tires allow, not the training cases' (a tuned ceiling 1 % above the training suite's
max|Phi| lost sliding on a heavier test car).

* ``alpha_min`` in ``[0.5, 50]``: the gain the gentle cases settle to; the paper's
  ``alpha`` 1.5 / 10 and Levant's ``1.5 sqrt(L)`` for the chicanes' ``max|Phi|`` of
  ~50 rad/s^2 (``alpha`` ~ 11) lie inside, a decade either side.
* ``rate`` in ``[10, 1e5]`` rad^0.5/s^2: a brake application or a full-throttle start
  builds 3 kN in 10-100 ms (``brake``, ``accelerate``; the Kalman ``q`` note), which
  needs ``alpha`` to grow by ~100 within ~50 ms, ~2e3; the low end adapts over tens of
  seconds (never, within a run), the high end changes ``alpha`` by 100 per 1 ms sample
  (the adaptation itself switching at the sample rate).
* ``eps`` in ``[0.1, 30]`` rad^0.5/s: ``beta``'s slope ``2 eps``; with ``alpha`` up to
  ~200, ``eps`` ~ 3 gives the braking ``beta``; ``4 eps^2`` at 30 is 3600 rad/s^2, above
  every shipped scenario's ``max|Phi|``.
* ``lam`` in ``[1, 2000]`` rad/s^2: ``beta``'s floor, from none to above the hardest
  braking's ``max|Phi|`` (then the law is a fixed SOSMO with a slow extra gain).
* ``mu`` in ``[1e-5, 0.3]`` rad: the sliding-loss threshold, tied to the sensor
  (:func:`smo.sosmo_adaptive.mu_rule`): from the Euler step's own sliding accuracy at
  ideal angles (``beta dt^2`` = 1e-5 for ``beta`` = 10 at 1 kHz) through two counts of a
  2048-count encoder (6.1e-3) to ~2 counts of a 48-tooth ring (``q`` = 0.13).
* ``tau`` in ``[0.002, 0.5]`` s: as the fixed SOSMO's (euler; down to ``1e-4`` s under
  ``"implicit"``, as the fixed SOSMO's).

Adaptive-gain FOSMO (:class:`smo.AdaptiveFOSMOGains`, :mod:`smo.fosmo_adaptive`): all
three gains scaled by the adapted ``lambda1``; searched, all log (the ceiling
``lambda1_max`` from physics, :mod:`smo.ceilings`, as ``alpha_max`` above):

* ``lambda1_min`` in ``[0.1, 30]`` rad/s: the FOSMO ``lambda1`` range above (the
  paper's 1.2 inside).
* ``r21 = lambda2 / lambda1`` in ``[5, 500]`` 1/s: the averaged force loop's ``2 zeta
  omega_n``; the paper's ``75 / 1.2 = 62`` and ``150 / 1.2 = 125`` inside, a decade
  either side (a force bandwidth of ~0.5 Hz to ~80 Hz at ``zeta = 1``).
* ``zeta`` in ``[0.05, 5]``: as the FOSMO space's.
* ``rate`` in ``[1e2, 1e6]`` 1/s^2: ``d(lambda1)/dt = rate |e|`` with ``|e|`` of 1e-2 rad
  while sliding is lost (a few ``lambda1 dt``): 1 to 1e4 rad/s per second, i.e. from a
  span crossed in seconds to one crossed within a few samples.
* ``mu`` in ``[1e-4, 0.5]`` rad: ``2 max(q, lambda1_max dt)`` (:mod:`smo.fosmo_adaptive`)
  for ``lambda1_max`` of 0.1-3000 rad/s at 1 kHz and every sensor class (a 48-tooth
  ring's ``q`` = 0.13 rad).

Kalman baseline (docs/physics.md, "The Kalman baseline", :class:`smo.KalmanGains`): the force
random-walk intensity ``q`` [N^2/s] and the angle sample variance ``r`` [rad^2], log-uniform, and,
only when asked (:data:`OPTIONAL_PARAMS`, ``--ranges q_omega``), the speed process noise
``q_omega`` [rad^2/s^3] (else 0). The default bounds come from the sensors and the forces
of the shipped scenarios:

* ``r`` in ``[1e-12, 1e-2]``: an encoder's quantisation variance ``d^2/12`` (count size
  ``d = 2 pi / counts``) spans ``7.8e-7`` (2048 counts, ``enc-2048``) to ``1.4e-3`` (an
  ABS ring of 48 teeth counted at the sample, ``abs-48-count``); the ring read by edge
  timing errs by ``4.7e-6`` in steady state as made (``abs-48``: pitch errors and runout,
  measured, ``kalman-abs48``) and ``6e-9`` ideal (``abs-48-ideal``); the low end is
  the noise-free encoder (``kalman-ideal``: 1 urad^2,
  above the float rounding of angles of ~1e3 rad), the high end ~7 x the 48-tooth
  variance (tooth-pitch errors; a slowly turning wheel's quantisation error is not white).
* ``q`` in ``[1e1, 1e10]``: ``(dF)^2 / dT`` of the truth's force changes, measured on the
  shipped scenarios (``models.simulate``, any wheel): the chicanes' wander 3e2-1.2e3
  (windows of 0.3-1 s), a brake application or a full-throttle start 3-6e7 (3 kN in 10-100
  ms, ``brake``, ``accelerate``, ``drive-cycle``), the mu step 5.8e8 (one 1 ms sample).
  The low end is a decade below the chicanes (a filter slower than every force change:
  smooth under coarse encoders, at the price of lag), the high end a 3 kN jump followed
  within one sample (9e9: the deadbeat end).
* ``q_omega`` in ``[1e-4, 1e4]`` (optional): unmodelled wheel accelerations ``da`` as
  ``da^2 T``, from 0.1 rad/s^2 (a 0.1 N m bearing-drag change) over 10 ms to 100 rad/s^2
  (a 10 % inertia error under a 1 kN m brake torque) over 1 s.

With ``q_omega = 0`` the steady-state gain depends on ``q`` and ``r`` only through
``rho = q dt^5 U^2 / r`` (:mod:`smo.kalman`): every ``(q, r)`` with one ratio is the same
filter, so the default two-gain box is a one-parameter family (``rho`` from ~1e-16, a
force pole at 0.997, to ~1e6, deadbeat) and its front a curve in ``q / r``. Searching both
keeps the issue's parametrisation and each gain's physical reading; ``q_omega`` adds the
second real degree of freedom.

Schemes (docs/physics.md, "Discretisations"; ``observe(scheme=...)``): the default ranges are the
``"euler"`` ones; under ``"implicit"`` (:data:`SCHEME_PARAMS`) the SOSMO ``tau`` range
(fixed and adaptive)
goes down to ``1e-4`` s (``dt/10`` at 1 kHz): the implicit step keeps ``x2_hat`` and the
force bounded for any ``tau > 0``, and ``tau -> 0`` is its unfiltered estimate
``-beta s / U`` (the pole ``exp(-dt/tau) = 4.5e-5`` at ``dt/10``), so the search can choose
no filter at all. Unfiltered is not chattering-free: the implicit step removes the
switching at the sample rate on exact angles, but the set-valued sign ``s`` follows every
quantisation step and noise sample of the measured angle, so on real sensors the
unfiltered force is mostly measurement (with 1 mrad of angle noise its force NRMSE
reached 1800-3400 %); the search finds that out itself. The explicit scheme needs
``tau >= dt`` and keeps
``[0.002, 0.5]``. The FOSMO and Kalman ranges do not depend on the scheme (the Kalman
filter is linear: it has the ``"euler"`` scheme only).

Forms (``observe(form=...)``; docs/physics.md, "The feedforward form"): in the
``"feedforward"`` form the injection covers only ``|omega_dot|`` (95-250 rad/s^2 outside
slip control, up to ~1100 under ABS) instead of ``r |F_x| / J`` (830-1165 on 0.65 g
stops), so :data:`FORM_PARAMS` moves the ranges of the gains that must exceed it (FOSMO
``lambda2``, SOSMO ``beta``, the adaptive SOSMO's offset ``lam``) and the Kalman force
noise ``q`` down: their ceilings at about half the plain ones' and their floors two
decades lower, towards zero injection, where the observer is the torque-only estimate.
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
from smo import registry

if TYPE_CHECKING:
    import optuna
    import pandas as pd

#: the observer kinds of the registry (``smo.registry.KINDS``); every one has a row in
#: :data:`DEFAULT_PARAMS` (``tests/test_registry.py``)
OBSERVERS: tuple[str, ...] = tuple(registry.KINDS)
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
    # adaptive-gain SOSMO: the rate from the shipped scenarios; the ceiling from physics
    "sosmo-adaptive": (
        Param("alpha_min", 0.5, 50.0, "rad^0.5/s"),
        Param("rate", 10.0, 1e5, "rad^0.5/s^2"),
        Param("eps", 0.1, 30.0, "rad^0.5/s"),
        Param("lam", 1.0, 2000.0, "rad/s^2"),
        Param("mu", 1e-5, 0.3, "rad"),
        Param("tau", 0.002, 0.5, "s"),
    ),
    # adaptive-gain FOSMO: lambda1's floor, the loop's r21 and zeta (docstring)
    "fosmo-adaptive": (
        Param("lambda1_min", 0.1, 30.0, "rad/s"),
        Param("r21", 5.0, 500.0, "1/s"),
        Param("zeta", 0.05, 5.0, "-"),
        Param("rate", 1e2, 1e6, "1/s^2"),
        Param("mu", 1e-4, 0.5, "rad"),
    ),
    # Kalman: from encoder quantisation variances and measured force rates (docstring)
    "kalman": (
        Param("q", 1e1, 1e10, "N^2/s"),
        Param("r", 1e-12, 1e-2, "rad^2"),
    ),
}
#: Gains a space may add to its observer's :data:`DEFAULT_PARAMS` (``--ranges NAME``);
#: left out, they take the gain class's default (``KalmanGains.q_omega = 0``).
OPTIONAL_PARAMS: dict[str, tuple[Param, ...]] = {
    "kalman": (Param("q_omega", 1e-4, 1e4, "rad^2/s^3"),),
}
#: Default ranges that differ under a scheme: ``(observer, scheme) -> params``.
SCHEME_PARAMS: dict[tuple[str, str], tuple[Param, ...]] = {
    ("sosmo", "implicit"): (Param("tau", 1e-4, 0.5, "s"),),
    ("sosmo-adaptive", "implicit"): (Param("tau", 1e-4, 0.5, "s"),),
}


#: Default ranges that differ in a form: ``(observer, form) -> params`` (module docstring).
FORM_PARAMS: dict[tuple[str, str], tuple[Param, ...]] = {
    ("fosmo", "feedforward"): (Param("lambda2", 0.05, 2500.0, "rad/s^2"),),
    ("sosmo", "feedforward"): (Param("beta", 0.1, 2500.0, "rad/s^2"),),
    ("sosmo-adaptive", "feedforward"): (Param("lam", 0.01, 1000.0, "rad/s^2"),),
    ("kalman", "feedforward"): (Param("q", 1e-1, 1e10, "N^2/s"),),
}


def default_params(
    observer: str, scheme: str = "euler", optional: Sequence[str] = (), form: str = "plain"
) -> tuple[Param, ...]:
    """The default ranges of ``observer`` under ``scheme`` in ``form`` (:data:`DEFAULT_PARAMS`
    with :data:`SCHEME_PARAMS` and :data:`FORM_PARAMS` applied), plus the ``optional``
    gains named (:data:`OPTIONAL_PARAMS`)."""
    check_choice("SearchSpace", "observer", observer, OBSERVERS)
    check_choice("SearchSpace", "form", form, registry.FORMS)
    over = {p.name: p for p in SCHEME_PARAMS.get((observer, scheme), ())}
    over.update({p.name: p for p in FORM_PARAMS.get((observer, form), ())})
    params = [over.get(p.name, p) for p in DEFAULT_PARAMS[observer]]
    extra = {p.name: p for p in OPTIONAL_PARAMS.get(observer, ())}
    for name in optional:
        if name not in extra:
            valid = ", ".join(extra) or "none"
            raise InputError(f"{observer} has no optional gain {name!r}; optional: {valid}")
        if name not in {p.name for p in params}:
            params.append(extra[name])
    return tuple(params)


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
    observer : a name of :data:`OBSERVERS`
    params : tuple of Param -- the observer's gains (see the module docstring), each of
        :data:`DEFAULT_PARAMS` once, plus any of :data:`OPTIONAL_PARAMS`.
    split : ``"shared"`` or ``"front-rear"``
    """

    observer: str
    params: tuple[Param, ...]
    split: str = "shared"

    def __post_init__(self) -> None:
        check_choice("SearchSpace", "observer", self.observer, OBSERVERS)
        check_choice("SearchSpace", "split", self.split, SPLITS)
        want = [p.name for p in DEFAULT_PARAMS[self.observer]]
        extra = [p.name for p in OPTIONAL_PARAMS.get(self.observer, ())]
        got = [p.name for p in self.params]
        if len(set(got)) != len(got) or not set(want) <= set(got) <= set(want + extra):
            opt = f" (optional: {', '.join(extra)})" if extra else ""
            raise InputError(
                f"{self.observer} search space must have gains {', '.join(want)}{opt}, got "
                f"{', '.join(got) or 'none'}"
            )

    @classmethod
    def default(
        cls,
        observer: str,
        split: str = "shared",
        *,
        scheme: str = "euler",
        optional: Sequence[str] = (),
        form: str = "plain",
    ) -> SearchSpace:
        """The default space of ``observer`` under ``scheme`` in ``form`` with ``split``
        (:func:`default_params`), plus the ``optional`` gains named."""
        return cls(observer, default_params(observer, scheme, optional, form), split)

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

    def outside(self, params: Mapping[str, float]) -> list[str]:
        """The names of :attr:`names` whose value in ``params`` is missing or outside its
        range, as ``"name=value"`` (empty: ``params`` is a point of the space)."""
        out = []
        for n in self.names:
            v, p = params.get(n), self.param(n)
            if v is None or not (p.low <= float(v) <= p.high):
                out.append(f"{n}={v if v is None else format(float(v), 'g')}")
        return out

    def distributions(self) -> dict[str, optuna.distributions.FloatDistribution]:
        """``{name: FloatDistribution(low, high, log=...)}`` for ``study.ask``."""
        # heavy; only when asked
        from optuna.distributions import FloatDistribution  # lazy: startup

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
        import pandas as pd  # lazy: startup

        rng = np.random.default_rng(seed)
        cols = {}
        for name in self.names:
            p = self.param(name)
            if p.log:
                cols[name] = np.exp(rng.uniform(math.log(p.low), math.log(p.high), n))
            else:
                cols[name] = rng.uniform(p.low, p.high, n)
        return pd.DataFrame(cols)

    def from_unit(self, u: np.ndarray) -> pd.DataFrame:
        """Settings from points ``u`` of the unit cube, shape ``(n, P)`` in :attr:`names`
        order: ``low * (high / low) ** u`` for a log range (log-uniform for uniform ``u``,
        as :meth:`sample_random`), ``low + u (high - low)`` otherwise."""
        import pandas as pd  # lazy: startup

        u = np.asarray(u, dtype=float).reshape(-1, len(self.names))
        cols = {}
        for j, name in enumerate(self.names):
            p = self.param(name)
            if p.log:
                x = np.exp(math.log(p.low) + u[:, j] * (math.log(p.high) - math.log(p.low)))
            else:
                x = p.low + u[:, j] * (p.high - p.low)
            cols[name] = np.clip(x, p.low, p.high)  # exp/log rounding stays in the range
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
    ) -> smo.gains.Gains:
        """Observer gains for ``B`` settings on trajectory ``traj``.

        Parameters
        ----------
        settings : DataFrame or mapping of ``(B,)`` arrays keyed by :attr:`names`
        traj : models.Trajectory -- gives ``U = -r/J`` per wheel (FOSMO only).

        Returns
        -------
        ``smo.FOSMOGains``, ``smo.SOSMOGains``, ``smo.AdaptiveSOSMOGains``,
        ``smo.AdaptiveFOSMOGains`` (their ceilings unset: from physics when they run,
        :mod:`smo.ceilings`) or ``smo.KalmanGains`` with fields of shape ``(B, 4)``
        (a Kalman space without ``q_omega`` gives ``q_omega = 0``).
        """
        self.validate_frame(settings)
        cls = registry.KINDS[self.observer]
        g = {p.name: self.wheel_array(settings, p.name) for p in self.params}
        if "zeta" in g and "lambda3" in cls.fields:  # FOSMO: lambda3 by the damping rule
            U = -np.asarray(traj.radius, dtype=float) / np.asarray(traj.inertia, dtype=float)
            g["lambda3"] = lambda3_from_zeta(g["lambda1"], g["lambda2"], g.pop("zeta"), U)
        return cls(**g)  # a gain not searched takes its default (KalmanGains.q_omega = 0)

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


def settings_from_params(space: SearchSpace, rows: Sequence[Mapping[str, float]]) -> pd.DataFrame:
    """A settings frame from a list of ``{name: value}`` dicts (e.g. trial params)."""
    import pandas as pd  # lazy: startup

    frame = pd.DataFrame(list(rows), columns=space.names)
    space.validate_frame(frame)
    return frame
