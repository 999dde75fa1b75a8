r"""Every estimator, declared once: :data:`ESTIMATORS`.

An *estimator* is an observer kind (the class of its gains: ``fosmo``, ``sosmo``, ...)
under one discretisation ``scheme`` (``euler`` or ``implicit``) and one ``form``
(:data:`FORMS`: ``plain``, the paper's, or ``feedforward``, whose force state corrects the
torque-only estimate). Its :class:`Estimator` entry holds everything the layers need:

* the gains class (:mod:`smo.gains`) and the pre-scaled parameters its ``prescale``
  builds (a dataclass of wheel-major ``(4, B)`` arrays and ``(k, 4, B)`` stacks);
* the *binding* of its laws (:mod:`smo.laws`): ``step(p, w, b, e, x2, s3, g, mdy, dtf)
  -> (e, x2, s3, g)`` and ``force(p, w, b, s3) -> F_hat``, plain functions that pick
  lane ``(w, b)`` of each parameter with :func:`smo.laws.lane` and call one law. The
  same source runs on both backends: the NumPy loop of :mod:`smo.backend` calls it on
  whole ``(4, B)`` arrays (``lane`` is the identity there), the compiled driver of
  :mod:`smo.kernel` inlines it per lane (``lane`` is ``x[w, b]``, :mod:`smo.compiled`);
* ``start``: the force state of an initial force estimate; ``states``: the names of the
  state rows (a fourth row ``g`` is an adapted gain, starting at the parameters'
  ``g_lo``);
* the reference presets (the name prefix of the packaged presets a tuning study of it
  evaluates first) and the warm-up preset (the gains :mod:`smo.warmup` compiles it with).

Every layer reads this table: the CLI's choices and help, the backend dispatch, the
warm-up, the search spaces (``tuning.space``, its ranges keyed by :attr:`Estimator.kind`),
the study schema and its plot styles (keyed by :attr:`Estimator.name`), the benchmarks
and ``docs/architecture.md``; ``tests/test_registry.py`` walks it and fails for a layer
that misses an entry. How to add one: ``docs/architecture.md``, "How to add an estimator".
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from models.errors import InputError

from . import (
    fosmo,
    fosmo_adaptive,
    fosmo_implicit,
    kalman,
    quasi_static,
    sosmo,
    sosmo_adaptive,
    sosmo_adaptive_implicit,
    sosmo_implicit,
)
from .gains import (
    AdaptiveFOSMOGains,
    AdaptiveSOSMOGains,
    FOSMOGains,
    Gains,
    KalmanGains,
    SOSMOGains,
)

__all__ = [
    "BINDINGS",
    "DIRECT",
    "Direct",
    "ESTIMATORS",
    "FORMS",
    "KINDS",
    "SCHEMES",
    "Estimator",
    "by_name",
    "estimator",
    "forms_help",
    "is_direct",
    "kinds_help",
    "names",
    "schemes_of",
]

#: discretisations (docs/physics.md, "Discretisations"): ``"euler"`` forward Euler,
#: simultaneous update (the default); ``"implicit"`` the set-valued sign at ``e_{k+1}``
SCHEMES: tuple[str, ...] = ("euler", "implicit")
#: forms of an observer (docs/physics.md, "The feedforward form"): ``"plain"`` (the
#: paper's: the force state is the whole force, the model's input ``f_hat`` the torques)
#: and ``"feedforward"`` (``F_hat = F_qs + d_hat``: the torques enter as the torque-only
#: estimate F_qs, the model's input is 0 and the force state ``d_hat`` covers only
#: ``-J omega_dot / r``; every law and binding unchanged)
FORMS: tuple[str, ...] = ("plain", "feedforward")
#: the name suffix of each form (``sosmo-implicit-ff``)
FORM_SUFFIX: dict[str, str] = {"plain": "", "feedforward": "-ff"}


@dataclasses.dataclass(frozen=True)
class Estimator:
    """One estimator: an observer kind under one scheme and form (module docstring).

    Attributes
    ----------
    kind : str
        The observer kind, :attr:`smo.gains.Gains.kind` of :attr:`gains` (a preset's
        ``observer``, ``smo-tune tune --observer``).
    scheme : str
        A name of :data:`SCHEMES`.
    gains : type
        Its gains class.
    params : type
        The parameter dataclass ``prescale`` returns (its type picks the compiled driver).
    prescale : callable
        ``prescale(gains, U, dt, B) -> params``: gains ``(B, 4)`` and ``U_hat`` ``(4,)``
        as pre-scaled wheel-major arrays.
    step, force : callable
        The binding of its laws (module docstring).
    start : callable
        ``start(params, fx0) -> (4, B)``: the force state for an initial force ``fx0``.
    states : tuple of str
        Names of the state rows: 3, or 4 with an adapted gain ``g``.
    reference : str
        Name prefix of its reference presets (:mod:`smo.presets`), e.g. ``paper-fosmo-``.
    warmup : str
        The packaged preset :mod:`smo.warmup` compiles it with.
    check : callable or None
        ``check(gains, U, dt, B)``: refuses, before any run, gains ``prescale`` would
        refuse only after the work has started (the Kalman ``q/r`` outside the range its
        gain is solved in); None: nothing to check.
    tau_at_least_dt : bool
        Its gains' ``tau`` must be ``>= dt`` (a low-pass discretised explicitly).
    form : str
        A name of :data:`FORMS`.
    """

    kind: str
    scheme: str
    gains: type[Gains]
    params: type
    prescale: Callable[..., Any]
    step: Callable[..., Any]
    force: Callable[..., Any]
    start: Callable[..., Any]
    states: tuple[str, ...]
    reference: str
    warmup: str
    check: Callable[..., Any] | None = None
    tau_at_least_dt: bool = False
    form: str = "plain"

    @property
    def name(self) -> str:
        """``kind``, then ``-scheme`` unless Euler, then ``-ff`` in the feedforward form
        (``sosmo``, ``sosmo-implicit``, ``sosmo-implicit-ff``, ...): the estimator's name in
        studies, tables, plots and benchmarks."""
        base = self.kind if self.scheme == "euler" else f"{self.kind}-{self.scheme}"
        return base + FORM_SUFFIX[self.form]

    @property
    def feedforward(self) -> bool:
        """Whether the torques enter as the torque-only estimate (``F_hat = F_qs + d_hat``)."""
        return self.form == "feedforward"

    @property
    def plain(self) -> Estimator:
        """Its twin in the plain form (itself when plain): the same binding."""
        return estimator(self.kind, self.scheme)

    @property
    def adaptive(self) -> bool:
        """Whether it carries an adapted gain (a fourth state row)."""
        return len(self.states) > 3


#: one entry per binding of the laws (the plain form): what the compiled kernel, its cache
#: key and the warm-up walk (the feedforward form runs the same bindings)
BINDINGS: tuple[Estimator, ...] = (
    Estimator(
        "fosmo", "euler", FOSMOGains, fosmo.FOSMOParams, fosmo.prescale, fosmo.step,
        fosmo.force, fosmo.start, fosmo.STATES, "paper-fosmo-", "paper-fosmo-60",
    ),
    Estimator(
        "fosmo", "implicit", FOSMOGains, fosmo_implicit.FOSMOImplicitParams,
        fosmo_implicit.prescale, fosmo_implicit.step, fosmo.force, fosmo.start,
        fosmo.STATES, "paper-fosmo-", "paper-fosmo-60",
    ),
    Estimator(
        "sosmo", "euler", SOSMOGains, sosmo.SOSMOParams, sosmo.prescale, sosmo.step,
        sosmo.force, sosmo.start, sosmo.STATES, "paper-sosmo-", "paper-sosmo-60",
        tau_at_least_dt=True,
    ),
    Estimator(
        "sosmo", "implicit", SOSMOGains, sosmo_implicit.SOSMOImplicitParams,
        sosmo_implicit.prescale, sosmo_implicit.step, sosmo.force, sosmo.start,
        sosmo.STATES, "paper-sosmo-", "paper-sosmo-60",
    ),
    Estimator(
        "sosmo-adaptive", "euler", AdaptiveSOSMOGains, sosmo_adaptive.AdaptiveSOSMOParams,
        sosmo_adaptive.prescale, sosmo_adaptive.step, sosmo.force, sosmo.start,
        sosmo_adaptive.STATES, "adaptive-sosmo-", "adaptive-sosmo-enc2048",
        tau_at_least_dt=True,
    ),
    Estimator(
        "sosmo-adaptive", "implicit", AdaptiveSOSMOGains,
        sosmo_adaptive_implicit.AdaptiveSOSMOImplicitParams,
        sosmo_adaptive_implicit.prescale, sosmo_adaptive_implicit.step, sosmo.force,
        sosmo.start, sosmo_adaptive.STATES, "adaptive-sosmo-", "adaptive-sosmo-enc2048",
    ),
    Estimator(
        "fosmo-adaptive", "euler", AdaptiveFOSMOGains, fosmo_adaptive.AdaptiveFOSMOParams,
        fosmo_adaptive.prescale, fosmo_adaptive.step, fosmo.force, fosmo.start,
        fosmo_adaptive.STATES, "adaptive-fosmo-", "adaptive-fosmo-enc2048",
    ),
    Estimator(
        "kalman", "euler", KalmanGains, kalman.KalmanParams, kalman.prescale, kalman.step,
        kalman.force, kalman.start, kalman.STATES, "kalman-", "kalman-ideal",
        check=kalman.check_gains,
    ),
)  # fmt: skip

#: every estimator, in the order the layers list them: each binding in each form
ESTIMATORS: tuple[Estimator, ...] = tuple(
    dataclasses.replace(e, form=f) for f in FORMS for e in BINDINGS
)


@dataclasses.dataclass(frozen=True)
class Direct:
    """An estimate in closed form, with no observer state and no gains: computed on the
    whole trajectory and scored with :func:`smo.metrics.evaluate` (a preset of it has no
    ``[gains]``; :func:`smo.run_presets` runs it beside the observers).

    Attributes
    ----------
    kind : str
        Its name (a preset's ``observer``).
    label : str
        How reports name it.
    estimate : callable
        ``estimate(traj, *, mismatch=None, torques=None) -> fx_hat`` ``(N, 4)`` [N]:
        from the observer's model (``mismatch``) and the torques it knows.
    """

    kind: str
    label: str
    estimate: Callable[..., Any]


#: the closed-form estimates: the torque-only estimate (Cm - T)/r_hat
#: (:mod:`smo.quasi_static`), the estimate every observer must beat
DIRECT: dict[str, Direct] = {
    quasi_static.NAME: Direct(quasi_static.NAME, quasi_static.LABEL, quasi_static.quasi_static)
}


def is_direct(kind: str) -> bool:
    """Whether ``kind`` names a closed-form estimate of :data:`DIRECT` (no gains)."""
    return kind in DIRECT


_BY_KEY: dict[tuple[str, str, str], Estimator] = {(e.kind, e.scheme, e.form): e for e in ESTIMATORS}
_BY_NAME: dict[str, Estimator] = {e.name: e for e in ESTIMATORS}
#: observer kind -> its gains class, in the order of :data:`ESTIMATORS`
KINDS: dict[str, type[Gains]] = {e.kind: e.gains for e in ESTIMATORS}


def kinds_help() -> str:
    """Every observer kind with its schemes, for help texts:
    ``fosmo (euler, implicit), ..., kalman (euler)``."""
    return ", ".join(f"{k} ({', '.join(schemes_of(k))})" for k in KINDS)


def forms_help() -> str:
    """The forms for help texts: ``plain (the paper's), feedforward (F_hat = F_qs +
    d_hat)``."""
    return "plain (the paper's), feedforward (F_hat = F_qs + d_hat, the torques fed forward)"


def names() -> tuple[str, ...]:
    """Every estimator's :attr:`Estimator.name`, in registry order."""
    return tuple(_BY_NAME)


def by_name(name: str) -> Estimator:
    """The estimator called ``name`` (``sosmo-implicit``); InputError listing the valid."""
    if name not in _BY_NAME:
        raise InputError(f"unknown estimator {name!r}; valid: {', '.join(_BY_NAME)}")
    return _BY_NAME[name]


def schemes_of(kind: str) -> tuple[str, ...]:
    """The schemes of :data:`SCHEMES` observer ``kind`` has (the Kalman filter, linear,
    and the adaptive-gain FOSMO: ``("euler",)``)."""
    return tuple(s for s in SCHEMES if (kind, s, "plain") in _BY_KEY)


def estimator(kind: str, scheme: str = "euler", form: str = "plain") -> Estimator:
    """The estimator of observer ``kind`` under ``scheme`` and ``form``.

    Raises
    ------
    InputError
        An unknown kind, scheme or form, or a scheme the kind does not have (the message
        lists the valid ones).
    """
    if kind not in KINDS:
        raise InputError(f"unknown observer {kind!r}; valid: {', '.join(KINDS)}")
    if scheme not in SCHEMES:
        raise InputError(f"unknown scheme {scheme!r}; valid: {', '.join(SCHEMES)}")
    if form not in FORMS:
        raise InputError(f"unknown form {form!r}; valid: {', '.join(FORMS)}")
    if (kind, scheme, form) not in _BY_KEY:
        valid = ", ".join(schemes_of(kind))
        raise InputError(f"scheme {scheme!r} does not apply to {kind}; valid: {valid}")
    return _BY_KEY[(kind, scheme, form)]
