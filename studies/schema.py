"""Study definitions as data: one frozen dataclass per study kind (the schema).

:mod:`studies.spec` reads a study TOML file into these classes and validates it; the
study modules (:mod:`studies.paper`, :mod:`studies.pareto`, :mod:`studies.robustness`)
take them as input. Nothing here reads files.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from models.errors import InputError
from smo import DEFAULT_COMPARISON_INIT, NRMSE_LIMIT, Mismatch, registry
from smo import INITS as SMO_INITS
from smo.registry import schemes_of

KINDS = ("paper", "pareto", "robustness", "composite")
#: the paper's two observers (its Section 5, a heatmap's, a pareto study's default)
OBSERVERS = ("fosmo", "sosmo")
#: what a pareto study can tune: every observer kind of the registry (``smo.registry``)
TUNED_OBSERVERS = tuple(registry.KINDS)
#: discretisations (``smo.observe(scheme=)``); the Kalman filter has Euler only
SCHEMES = registry.SCHEMES
#: the observers' forms a pareto study tunes each in (``smo.registry.FORMS``)
FORMS = registry.FORMS
#: Observer initial states: "preset" = each preset's own ``init``; the others are
#: ``smo.INITS`` names ("paper": x2_hat(0) = 0, force 0, the paper's Sec. 4.2 start).
INITS = ("preset", *SMO_INITS)

__all__ = [
    "INITS",
    "KINDS",
    "MAX_HEATMAP",
    "MAX_VARIANTS",
    "OBSERVERS",
    "SCHEMES",
    "TUNED_OBSERVERS",
    "CompositeStudy",
    "Heatmap",
    "MonteCarlo",
    "PaperCase",
    "PaperClaims",
    "PaperStudy",
    "ParetoStudy",
    "RobustnessStudy",
    "Source",
    "Spec",
    "estimator_label",
]


@dataclasses.dataclass(frozen=True)
class Source:
    """Where a case's ground truth comes from: a simulated scenario or a ``.npz`` file.

    ``overrides`` go to ``models.simulate`` (e.g. ``surface = "wet"``); ``t_end`` [s]
    truncates the trajectory (quick runs).
    """

    scenario: str | None = None
    trajectory: Path | None = None
    dt: float = 1e-3
    seed: int = 0
    t_end: float | None = None
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def of(
        cls, name: str, *, dt: float = 1e-3, t_end: float | None = None, **overrides: Any
    ) -> Source:
        """A scenario name, or a ``.npz`` trajectory path (then no overrides)."""
        if name.endswith(".npz"):
            if overrides:
                raise InputError(
                    f"{name}: a trajectory file cannot take simulate overrides "
                    f"({', '.join(overrides)}); give a scenario name"
                )
            return cls(trajectory=Path(name), dt=dt, t_end=t_end)
        return cls(scenario=name, dt=dt, t_end=t_end, overrides=dict(overrides))

    @property
    def label(self) -> str:
        """Scenario name, or the trajectory file's stem."""
        return self.scenario if self.scenario else Path(str(self.trajectory)).stem


@dataclasses.dataclass(frozen=True)
class PaperCase:
    """One speed of the paper's test: a source and the FOSMO / SOSMO preset to run."""

    label: str
    source: Source
    fosmo: str
    sosmo: str


@dataclasses.dataclass(frozen=True)
class PaperClaims:
    """Thresholds that turn the paper's wording into checks (see ``studies.claims``).

    ``chattering_window`` [s]: FOSMO's "chattering for t in [0, 2 s]" compares the RMS of
    the fast part of the force error (the v2 split at 10 Hz) in ``[chattering_start,
    window]`` with the rest of the run; it holds when the ratio is at least
    ``chattering_ratio_min``. ``chattering_start`` defaults to 0: the start-up is part of
    "[0, 2 s]". ``nrmse_max`` [% of the force scale, default ``smo.NRMSE_LIMIT``]:
    "tracks Fx" holds when every wheel's ``nrmse_force`` is below it and the zero
    estimator's is not.
    """

    chattering_window: float = 2.0
    chattering_start: float = 0.0
    chattering_ratio_min: float = 2.0
    nrmse_max: float = NRMSE_LIMIT


@dataclasses.dataclass(frozen=True)
class PaperStudy:
    """``kind = "paper"``: Section 5 of the paper on our car.

    ``init``: the start of both observers for the claims (default
    ``smo.DEFAULT_COMPARISON_INIT``; ``"preset"`` = each preset's own);
    ``compare_inits``: the claims rerun from each of these starts (labelled cases, e.g.
    the paper's own ``"paper"``).
    """

    cases: tuple[PaperCase, ...]
    claims: PaperClaims
    init: str = DEFAULT_COMPARISON_INIT
    compare_inits: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class ParetoStudy:
    """``kind = "pareto"``: one Optuna tuning study per estimator (observer x scheme) on
    a training suite or a list of scenarios.

    ``baseline_presets`` are drawn on the fronts; the random sweep gets the same budget.
    ``nrmse_max`` [% of the force scale] is the tuning's ``nrmse_force`` limit; ``init``
    the one start of every trial, preset and sweep setting of every observer (a name of
    ``smo.INITS``).
    ``seeds``: the search and the sweep each run with that many seeds (``[baseline]
    seeds``, default 3, :mod:`tuning.baselines`).
    ``suite`` (a shipped suite name or a suite file, :func:`tuning.suite_file.load`) replaces
    ``scenarios``; ``test_suite`` is where every front point and exported preset is
    scored (None: no validation); ``aggregate`` the aggregate over cases
    (:mod:`tuning.aggregate`). ``schemes``: each SMO is tuned under each of them.
    ``workers``: processes that tune estimators side by side (0: one per core; the
    results do not depend on it).
    """

    observers: tuple[str, ...]
    scenarios: tuple[str, ...]
    trials: int
    batch: int
    sampler: str
    seed: int
    nrmse_max: float
    dt: float
    t_end: float | None
    baseline_presets: tuple[str, ...]
    random_sweep: bool
    init: str = DEFAULT_COMPARISON_INIT
    seeds: int = 3
    schemes: tuple[str, ...] = ("euler",)
    suite: str | None = None
    test_suite: str | None = None
    aggregate: str = "max"
    workers: int = 0
    forms: tuple[str, ...] = ("plain",)

    @property
    def estimators(self) -> list[tuple[str, str, str]]:
        """``(observer, scheme, form)`` of every tuning study, in the study's order: each
        form of :attr:`forms`, and in it each observer under each of :attr:`schemes` it
        has (``smo.registry.schemes_of``: the Kalman filter and the adaptive-gain FOSMO
        under Euler only); an observer that has none of them, under its default,
        ``"euler"`` (``schemes = ["implicit"]`` tunes the Kalman filter too)."""
        out = []
        for form in self.forms:
            for obs in self.observers:
                mine = [s for s in self.schemes if s in schemes_of(obs)] or ["euler"]
                for scheme in mine:
                    if (obs, scheme, form) not in out:
                        out.append((obs, scheme, form))
        return out


def estimator_label(observer: str, scheme: str = "euler", form: str = "plain") -> str:
    """``"sosmo"``, ``"sosmo-implicit"``, ``"kalman"``, ``"sosmo-ff"``: one tuned
    estimator's name (:attr:`smo.registry.Estimator.name`)."""
    return registry.estimator(observer, scheme, form).name


#: Most cells of a ``[[heatmaps]]`` map (``nx * ny``): all of them run in one
#: ``smo.observe`` call, memory and time linear in the cells (the shipped map: 24 x 24).
MAX_HEATMAP = 10_000
#: Most ``[montecarlo] n`` variants: one ``models.simulate_batch`` call, whose runs
#: together hold at most ``models.limits.MAX_SAMPLES`` samples (1000 runs of 10 s).
MAX_VARIANTS = 1000


@dataclasses.dataclass(frozen=True)
class Heatmap:
    """A gain grid (log-spaced ``x`` by ``y``) of one observer on one scenario.

    The other gains come from ``fixed`` (numbers) or else from the preset ``fixed_from``
    (resolved on the scenario's trajectory).
    """

    observer: str
    scenario: str
    x: str
    y: str
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    n: tuple[int, int]
    fixed: dict[str, float]
    metrics: tuple[str, ...]
    fixed_from: str | None = None


@dataclasses.dataclass(frozen=True)
class MonteCarlo:
    """Vehicle variants through the batched simulator; spreads of each preset's metrics."""

    scenario: str
    n: int
    seed: int
    variations: dict[str, tuple[float, float]]


@dataclasses.dataclass(frozen=True)
class TorqueCost:
    """What the torque class costs each estimator (``studies.torque_cost``): every preset
    on the test suite of its sensor class (``suite`` for presets of no class) with each
    torque class, worst over cases and wheels; ``nominal_only``: variant 0 of each entry."""

    presets: tuple[str, ...]
    classes: tuple[str, ...]
    suite: str
    nominal_only: bool = False


@dataclasses.dataclass(frozen=True)
class RobustnessStudy:
    """``kind = "robustness"``: presets under sensor, road, model and scenario changes.

    ``mismatch`` maps a condition label (e.g. ``"J +10 %"``) to the observer's model
    error, an :class:`smo.Mismatch`. ``init`` is the start of every preset (default
    ``smo.DEFAULT_COMPARISON_INIT``; ``"preset"`` = each preset's own).
    """

    presets: tuple[str, ...]
    tuned_from: Spec | None  # the pareto study loaded at load time (its knees join presets)
    scenario: str
    dt: float
    t_end: float | None
    encoders: tuple[str, ...]
    angle_noise: tuple[float, ...]
    surfaces: tuple[str, ...]
    mismatch: dict[str, Mismatch]
    scenarios: tuple[str, ...]
    heatmaps: tuple[Heatmap, ...]
    montecarlo: MonteCarlo | None
    init: str = DEFAULT_COMPARISON_INIT
    torque: TorqueCost | None = None


@dataclasses.dataclass(frozen=True)
class CompositeStudy:
    """``kind = "composite"``: several studies in one report (the main job)."""

    parts: tuple[Spec, ...]


@dataclasses.dataclass(frozen=True)
class Spec:
    """A validated study: its identity, its body and the hash of everything it reads."""

    name: str
    kind: str
    title: str
    description: str
    path: Path | None
    quick: bool
    body: PaperStudy | ParetoStudy | RobustnessStudy | CompositeStudy
    digest: str

    def short_hash(self) -> str:
        """First 12 hex digits of :attr:`digest`."""
        return self.digest[:12]
