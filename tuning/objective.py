"""The batched tuning objective: a population of gain settings -> objectives and constraints.

For ``B`` settings and scenarios ``s`` (trajectories), one ``smo.observe`` call per
scenario (and per chunk of at most ``chunk`` settings, which bounds memory) gives the
per-lane v3 metrics (one lane = one wheel of one setting; docs/metrics.md,
:mod:`smo.metrics`). They are aggregated per setting, explicitly and by name
(:data:`AGGREGATES`), over the wheels and the scenarios:

=================  ==========================================================  ========
column             aggregate                                                   role
=================  ==========================================================  ========
``t_settle``       **max** of ``t_settle = max(t_conv, t_recover_max)`` [s]:   minimise
                   the start-up and the recovery after every force event; a
                   lane that never converges or diverged counts as the run
                   length, an event not recovered as its whole interval
``chattering``     **max** of the RMS of the fast part of the force error      minimise
                   (above the metrics' 10 Hz split) [N]; a diverged lane
                   counts as :data:`BIG` (the worst, never left out); a lane
                   whose chattering is undefined (NaN) drops out, and a case
                   with no defined lane (``chattering_cases`` counts those
                   left)
``nrmse_force``    **max** of the force NRMSE [% of the force scale S] after   <= limit
                   ``t_conv`` (from ``window_start`` if never converged); a
                   diverged lane counts as :data:`BIG`
``chattering_      the cases the ``chattering`` aggregate covers (with a       report
cases``            defined lane)
``n_diverged``     number of diverged lanes                                    == 0
``n_unsettled``    number of lanes not ``settled`` (converged and every event  == 0
                   recovered; a diverged lane is not settled)
=================  ==========================================================  ========

plus per-scenario columns ``t_settle@NAME``, ``chattering@NAME``, ``nrmse_force@NAME``
(the same aggregates over the four wheels of one scenario). A max, never a mean: one
bad wheel or one bad scenario is what a user of the estimate meets.

The Optuna constraints (feasible when ``<= 0``, :meth:`optuna.trial.Trial.set_constraint`)
are ``nrmse_force = nrmse_force - nrmse_limit`` (percentage points), ``diverged =
n_diverged`` and, unless ``require_convergence=False`` (``--allow-unconverged``), ``settled =
n_unsettled``.

The limit's default is ``smo.NRMSE_LIMIT`` (20 % of the force scale), taken from the
measurements in its docstring (:data:`smo.metrics.NRMSE_LIMIT`): the zero estimator
scores 135-147 % on the worst wheel of every shipped scenario, so it fails by a factor of
7, and >= 40 % on every wheel with an RMS force above 100 N; an estimate that lags the
truth by 50 ms scores <= 15.7 % everywhere and passes, one lagging by 100 ms scores
26-28 % on the braking scenarios and fails. So the constraint binds: an observer that
does not follow the force is infeasible whatever its chattering. The ``settled``
constraint adds that the band must be reached and held after every force event; without
it (``--allow-unconverged``) a setting that tracks within the NRMSE limit but never holds
the band can still be feasible.

Every ``smo.observe`` call starts the observer from one initial state, ``init`` (a name
of ``smo.INITS``), the same for every setting, the paper presets and the baseline sweep:
by default ``smo.DEFAULT_COMPARISON_INIT`` (``"ls-slope"``, the least-squares slope of
the angle over 20 ms) for both observers, because it also works on quantised encoders
(the two-sample difference is off by up to one encoder count per sample, e.g.
131 rad/s on a 48-tooth ring at 1 kHz) and
meets FOSMO's condition (13) at t = 0 on the ideal encoder, where the paper's
``x2_hat(0) = 0`` does not. ``init = "paper"`` is a labelled case.

:func:`score_estimates` applies the same aggregates to any estimate history scored with
``smo.metrics.evaluate`` (the zero estimator :func:`zero_estimator`, a user's own
estimator), so reports put them beside the tuned and paper presets.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import models
import smo
from models.errors import InputError
from models.scenarios import list_scenarios
from models.torque import measured as measured_torques
from models.trajectory import WHEELS, Trajectory
from models.validate import check_choice, check_number
from smo.metrics import evaluate
from smo.quasi_static import quasi_static

from .aggregate import (
    DEFAULT_AGGREGATE,
    allowed_unsettled,
    check_aggregate,
    combine,
    defined_cases,
    defined_wheel,
    unsettled_cases,
    worst_wheel,
)
from .regime import DEFAULT_REGIME, REGIMES
from .space import OBSERVERS, SearchSpace

if TYPE_CHECKING:
    import pandas as pd

#: Objective names of the driving regime, both minimised, in the order told to Optuna
#: (a study's own are its regime's, :mod:`tuning.regime`).
OBJECTIVES: tuple[str, ...] = REGIMES[DEFAULT_REGIME].objectives
#: Constraint names (``trial.set_constraint``), feasible when <= 0.
CONSTRAINTS: tuple[str, ...] = ("nrmse_force", "diverged", "settled")
#: How each aggregate column is made from the per-lane metrics, over wheels and scenarios
#: (module docstring): part of a study's identity.
AGGREGATES: dict[str, str] = {
    "t_settle": "max",
    "chattering": "max",
    "nrmse_force": "max",
    "n_diverged": "count",
    "n_unsettled": "count",
}
#: bit of each wheel (FL, FR, RL, RR) in the per-case ``diverged_wheels@S`` mask
WHEEL_BITS = np.array([1, 2, 4, 8])


def diverged_wheels(mask: float) -> str:
    """``"FL, FR"`` from a ``diverged_wheels@S`` mask (``""`` for none)."""
    m = int(mask) if np.isfinite(mask) else 0
    return ", ".join(w for w, b in zip(WHEELS, WHEEL_BITS) if m & int(b))


#: Stand-in for an undefined or unbounded value (finite, so storages and dashboards
#: that speak strict JSON keep working).
BIG = 1.0e6
DEFAULT_SCENARIOS: tuple[str, ...] = ("chicane-60", "chicane-80")
#: The ``nrmse_force`` limit [% of the force scale]: ``smo.NRMSE_LIMIT`` (module docstring).
DEFAULT_NRMSE_LIMIT: float = smo.NRMSE_LIMIT
#: Settings per ``smo.observe`` call: bounds the observer's (B, 4) working memory.
DEFAULT_CHUNK = 4096


def default_init(observer: str | None = None) -> str:
    """The tuner's default ``init``: ``smo.DEFAULT_COMPARISON_INIT`` (``"ls-slope"``) for
    every observer (the Kalman baseline included), so tuned and reference gains of all
    observers are compared from one start (module docstring). ``observer``, when given,
    must be one of :data:`tuning.space.OBSERVERS`."""
    if observer is not None:
        check_choice("", "observer", observer, OBSERVERS)
    return smo.DEFAULT_COMPARISON_INIT


def check_init(init: str | None, observer: str | None = None, *, owner: str = "") -> str:
    """``init`` if it is a name of ``smo.INITS`` (``None``: :func:`default_init`), else
    :class:`~models.errors.InputError` listing the valid names
    (``models.validate.check_choice``; ``owner`` names the object in the message)."""
    if init is None:
        return default_init(observer)
    return check_choice(owner, "init", init, tuple(smo.INITS))


def parse_scenarios(spec: str | Sequence[str]) -> list[str]:
    """``"chicane-60,chicane-80"`` -> ``["chicane-60", "chicane-80"]`` (no duplicates)."""
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [n for n in names if n]
    if not names:
        raise InputError("--scenarios: give at least one scenario name or .npz trajectory file")
    if len(set(names)) != len(names):
        raise InputError(f"--scenarios: duplicate names in {','.join(names)}")
    return names


def load_scenarios(
    names: Sequence[str], *, dt: float = 1e-3, seed: int = 0
) -> dict[str, Trajectory]:
    """Ground-truth trajectories by scenario name (``models.simulate``, cached on disk;
    MuJoCo loads on the first simulation) or by ``.npz`` path (``Trajectory.load``).

    This is the single place the tuner gets trajectories from; tests monkeypatch it.

    Returns
    -------
    dict ``{name: models.Trajectory}`` in the order of ``names``.
    """
    out = {}
    for name in names:
        if name.endswith(".npz") or os.sep in name:
            out[name] = Trajectory.load(Path(name))
        else:
            out[name] = models.simulate(name, dt=dt, seed=seed)
    return out


def scenario_names_valid() -> list[str]:
    """Names ``models.simulate`` accepts."""
    return list(list_scenarios())


def lane_arrays(metrics: pd.DataFrame, n_settings: int) -> dict[str, np.ndarray]:
    """Per-lane arrays of shape ``(B, 4)`` from a metrics frame (``Result.metrics`` or
    ``smo.metrics.evaluate``: setting-major, wheels in ``models.WHEELS`` order).

    Returns
    -------
    dict with ``t_settle`` [s] (the run length for a diverged lane, as the metrics give),
    ``chattering`` [N] (:data:`BIG` where diverged: the worst; NaN where undefined),
    ``nrmse_force`` [%] (:data:`BIG` where diverged or undefined), ``diverged`` and
    ``fast_rms`` [N] (:data:`BIG` where diverged or undefined), ``settled`` (bool).
    """
    m = metrics
    if len(m) != n_settings * 4:
        raise RuntimeError(f"observer returned {len(m)} metric rows, expected {n_settings * 4}")
    if (m["setting"].to_numpy()[::4] != np.arange(n_settings)).any() or (
        m["wheel"].to_numpy()[:4].tolist() != list(WHEELS)
    ):
        m = m.assign(_w=m["wheel"].map({w: i for i, w in enumerate(WHEELS)}))
        m = m.sort_values(["setting", "_w"], kind="stable")

    names = ("t_settle", "chattering", "nrmse_force", "fast_rms", "diverged", "settled")
    return lane_objectives({k: m[k].to_numpy().reshape(n_settings, 4) for k in names})


def lane_objectives(lanes: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """:func:`lane_arrays` from ``(B, 4)`` metric arrays (``smo.observe``'s
    ``Result.lanes``, no frame in between)."""
    diverged = np.asarray(lanes["diverged"], dtype=bool)
    settled = np.asarray(lanes["settled"], dtype=bool) & ~diverged
    chat, nrmse, t_settle, fast = (
        np.asarray(lanes[k], dtype=float)
        for k in ("chattering", "nrmse_force", "t_settle", "fast_rms")
    )
    return {
        "t_settle": t_settle,
        "chattering": np.where(diverged, BIG, np.where(np.isnan(chat), np.nan, chat)),
        "nrmse_force": np.where(~diverged & np.isfinite(nrmse), nrmse, BIG),
        "fast_rms": np.where(~diverged & np.isfinite(fast), fast, BIG),
        "diverged": diverged,
        "settled": settled,
    }


def column_rules(how: str = DEFAULT_AGGREGATE) -> dict[str, str]:
    """How each aggregate column is made under the aggregate ``how``
    (:mod:`tuning.aggregate`): the study identity's ``aggregates`` record.
    ``column_rules("max") == AGGREGATES``."""
    check_aggregate(how, "aggregate")
    if how == DEFAULT_AGGREGATE:
        return dict(AGGREGATES)
    return {
        "t_settle": how,
        "chattering": how,
        "nrmse_force": how,
        "n_diverged": "count",
        "n_unsettled": f"count; feasible with unsettled lanes on at most {how} cases",
    }


def aggregate(
    per: Mapping[str, Mapping[str, np.ndarray]],
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT,
    *,
    require_convergence: bool = True,
    how: str = DEFAULT_AGGREGATE,
) -> dict[str, np.ndarray]:
    """The aggregate and constraint columns of :data:`AGGREGATES` from per-lane arrays.

    Parameters
    ----------
    per : ``{scenario: lane_arrays(...)}``, each array of shape ``(B, 4)``
    nrmse_limit : float -- the ``nrmse_force`` limit [%].
    require_convergence : bool -- make ``settled`` a real constraint (else ``c_settled = 0``).
    how : ``"max"`` (default: over wheels and scenarios) or a quantile over the scenarios
        of the worst wheel (``"q90"``, ``"q75"``, ``"median"``, :mod:`tuning.aggregate`);
        under a quantile ``c_settled`` is the number of scenarios with an unsettled lane
        beyond the ``floor((1 - q) S)`` allowed.

    Returns
    -------
    dict of ``(B,)`` arrays: ``t_settle``, ``chattering``, ``nrmse_force``,
    ``fast_rms``, ``n_diverged``, ``n_unsettled`` (lanes), ``c_nrmse_force``,
    ``c_diverged``, ``c_settled`` and per scenario ``t_settle@S``, ``chattering@S``,
    ``nrmse_force@S``, ``fast_rms@S`` (worst wheel), ``diverged@S`` (diverged lanes),
    ``settled@S`` (1 if every wheel settled, else 0), ``diverged_wheels@S`` (which: a
    mask of :data:`WHEEL_BITS`, :func:`diverged_wheels` names them).
    """
    if not per:
        raise InputError("at least one scenario is needed")
    stack = {k: np.stack([p[k] for p in per.values()], axis=1) for k in next(iter(per.values()))}
    B = stack["t_settle"].shape[0]  # each (B, S, 4)
    out: dict[str, np.ndarray] = {
        "t_settle": combine(stack["t_settle"], how),
        "chattering": combine(stack["chattering"], how, drop_undefined=True),
        "chattering_cases": defined_cases(stack["chattering"]),
        "nrmse_force": combine(stack["nrmse_force"], how),
        "fast_rms": combine(stack["fast_rms"], how),
        "n_diverged": stack["diverged"].reshape(B, -1).sum(axis=1).astype(int),
        "n_unsettled": (~stack["settled"]).reshape(B, -1).sum(axis=1).astype(int),
    }
    out["c_nrmse_force"] = out["nrmse_force"] - float(nrmse_limit)
    out["c_diverged"] = out["n_diverged"].astype(float)
    if not require_convergence:
        out["c_settled"] = np.zeros(B)
    elif how == DEFAULT_AGGREGATE:
        out["c_settled"] = out["n_unsettled"].astype(float)
    else:
        allowed = allowed_unsettled(len(per), how)
        out["c_settled"] = (unsettled_cases(stack["settled"]) - allowed).astype(float)
    for k, s in enumerate(per):
        for name in ("t_settle", "chattering", "nrmse_force", "fast_rms"):
            per_wheel = defined_wheel if name == "chattering" else worst_wheel  # NaN: undefined
            out[f"{name}@{s}"] = per_wheel(stack[name][:, k])
        out[f"diverged@{s}"] = stack["diverged"][:, k].sum(axis=1).astype(float)
        out[f"settled@{s}"] = stack["settled"][:, k].all(axis=1).astype(float)
        out[f"diverged_wheels@{s}"] = (stack["diverged"][:, k] * WHEEL_BITS).sum(axis=1) * 1.0
    return out


def aggregate_columns(scenarios: Sequence[str]) -> list[str]:
    """The columns :func:`aggregate` returns, in order."""
    cols = [
        "t_settle",
        "chattering",
        "chattering_cases",
        "nrmse_force",
        "fast_rms",
        "n_diverged",
        "n_unsettled",
        "c_nrmse_force",
        "c_diverged",
        "c_settled",
    ]
    for s in scenarios:
        cols += [f"t_settle@{s}", f"chattering@{s}", f"nrmse_force@{s}", f"fast_rms@{s}"]
        cols += [f"diverged@{s}", f"settled@{s}", f"diverged_wheels@{s}"]
    return cols


@dataclasses.dataclass
class Evaluator:
    """Evaluate populations of settings of ``space`` on fixed ``trajectories``.

    Parameters
    ----------
    space : SearchSpace
    trajectories : mapping ``{scenario name: models.Trajectory}``
    nrmse_limit : float -- constraint on ``nrmse_force`` [% of the force scale].
    chunk : int -- most settings per ``smo.observe`` call.
    require_convergence : bool -- make ``settled`` a real constraint (else always 0).
    init : str, optional -- observer initial state, a name of ``smo.INITS``; default
        :func:`default_init` (``"ls-slope"``).
    scheme : str -- discretisation passed to ``smo.observe`` (``"euler"``, ``"implicit"``).
    form : str -- the observer's form passed to ``smo.observe`` (``"plain"``,
        ``"feedforward"``).
    encoders : mapping ``{scenario: encoder}``, optional -- the sensor of each scenario
        (``smo.observe(encoder=)``; a suite case's own, :meth:`tuning.suite.Suite.encoders`);
        a scenario not named is measured ideally. Each is applied once, not per batch.
    torques : mapping ``{scenario: torque class}``, optional -- what the observer knows
        of each scenario's drive and brake torques (``smo.observe(torque=)``; a suite
        case's own, :meth:`tuning.suite.Suite.torques`); a scenario not named gets the
        true torques.
    mismatches : mapping ``{scenario: {"radius": k_r, "inertia": k_J}}``, optional --
        the observer's model of each scenario's wheel (``smo.observe(mismatch=)``); FOSMO's
        ``lambda3`` follows from ``zeta`` with the observer's ``U = -r_hat/J_hat``.
    aggregate : ``"max"`` (default) or a quantile name (:func:`aggregate`).
    """

    space: SearchSpace
    trajectories: Mapping[str, Trajectory]
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT
    chunk: int = DEFAULT_CHUNK
    require_convergence: bool = True
    init: str | None = None
    scheme: str = "euler"
    encoders: Mapping[str, Any] | None = None
    mismatches: Mapping[str, Any] | None = None
    aggregate: str = DEFAULT_AGGREGATE
    torques: Mapping[str, Any] | None = None
    form: str = "plain"

    def __post_init__(self) -> None:
        self.init = check_init(self.init, self.space.observer, owner="Evaluator")
        if not self.trajectories:
            raise InputError("at least one scenario is needed")
        check_number("Evaluator", "nrmse_limit", self.nrmse_limit, lo=0, lo_open=True, unit="%")
        check_number("Evaluator", "chunk", self.chunk, lo=1)
        check_aggregate(self.aggregate, "Evaluator.aggregate")
        named = (("encoders", self.encoders), ("mismatches", self.mismatches))
        for what, m in (*named, ("torques", self.torques)):
            unknown = sorted(set(m or {}) - set(self.trajectories))
            if unknown:
                raise InputError(f"Evaluator.{what} names unknown scenarios {unknown}")
        self._sensors = {
            name: _Measured(enc, self.trajectories[name])
            for name, enc in (self.encoders or {}).items()
            if enc is not None
        }
        self._torques = {
            name: _MeasuredTorque(tq, self.trajectories[name])
            for name, tq in (self.torques or {}).items()
            if tq is not None
        }
        self._models = {}
        for name, traj in self.trajectories.items():
            mm = smo.Mismatch.coerce((self.mismatches or {}).get(name))
            self._models[name] = (
                mm,
                traj.replace(radius=traj.radius * mm.radius, inertia=traj.inertia * mm.inertia),
            )

    @property
    def scenarios(self) -> list[str]:
        """The scenario names, in the order of :attr:`trajectories`."""
        return list(self.trajectories)

    def __call__(self, settings: pd.DataFrame) -> pd.DataFrame:
        """Objectives, constraints and per-scenario aggregates for each row of ``settings``.

        Parameters
        ----------
        settings : DataFrame, shape ``(B, P)``, columns :attr:`SearchSpace.names`

        Returns
        -------
        DataFrame, shape ``(B, ...)``: the ``settings`` columns, then the columns of
        :func:`aggregate` (module docstring).
        """
        import pandas as pd  # lazy: startup

        self.space.validate_frame(settings)
        settings = settings.reset_index(drop=True)[self.space.names]
        parts = [
            self._evaluate_chunk(settings.iloc[i : i + self.chunk])
            for i in range(0, len(settings), self.chunk)
        ]
        if not parts:
            return pd.DataFrame(columns=self.columns)
        return pd.concat(parts, ignore_index=True)

    @property
    def columns(self) -> list[str]:
        """Columns of the frame :meth:`__call__` returns."""
        return [*self.space.names, *aggregate_columns(self.scenarios)]

    def _evaluate_chunk(self, settings: pd.DataFrame) -> pd.DataFrame:
        import pandas as pd  # lazy: startup

        assert self.init is not None  # resolved in __post_init__
        per: dict[str, dict[str, np.ndarray]] = {}
        for name, traj in self.trajectories.items():
            mm, model = self._models[name]
            gains = self.space.to_gains(settings, model)
            result = smo.observe(
                traj,
                gains,
                init=self.init,
                scheme=self.scheme,
                form=self.form,
                encoder=self._sensors.get(name),
                torque=self._torques.get(name),
                mismatch=mm,
            )
            per[name] = lane_objectives(result.lanes)
        out = {n: settings[n].to_numpy(dtype=float) for n in self.space.names}
        out.update(
            aggregate(
                per,
                self.nrmse_limit,
                require_convergence=self.require_convergence,
                how=self.aggregate,
            )
        )
        return pd.DataFrame(out)


class _Measured:
    """An encoder whose reading of one trajectory is computed once (``.apply`` as the
    encoder's for that trajectory, the cached copy every later call)."""

    def __init__(self, encoder: Any, traj: Trajectory) -> None:
        if not hasattr(encoder, "apply"):
            raise InputError(
                f"encoder must have an .apply(traj) method, got {type(encoder).__name__}"
            )
        self.encoder = encoder
        self.traj = traj
        self.reading = encoder.apply(traj)

    def apply(self, traj: Trajectory) -> Trajectory:
        return self.reading if traj is self.traj else self.encoder.apply(traj)


class _MeasuredTorque:
    """A torque class whose torques of one trajectory are computed once (``.measure`` as
    ``models.torque.measured`` for that trajectory, the cached pair every later call)."""

    def __init__(self, torque: Any, traj: Trajectory) -> None:
        self.torque = torque
        self.traj = traj
        self.reading = measured_torques(traj, torque)

    def measure(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        return self.reading if traj is self.traj else measured_torques(traj, self.torque)


def score_estimates(
    trajectories: Mapping[str, Trajectory],
    estimates: Mapping[str, np.ndarray],
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT,
    *,
    require_convergence: bool = True,
) -> pd.DataFrame:
    """Any estimator's force histories, scored and aggregated like the tuner's settings.

    Parameters
    ----------
    trajectories : ``{scenario: Trajectory}``
    estimates : ``{scenario: fx_hat}``, each of shape ``(N, 4)`` or ``(N, B, 4)`` (the
        same ``B`` for every scenario); scored with ``smo.metrics.evaluate``.

    Returns
    -------
    DataFrame, shape ``(B, ...)``: the columns of :func:`aggregate` and ``feasible``.
    """
    import pandas as pd  # lazy: startup

    if list(estimates) != list(trajectories):
        raise InputError(
            f"estimates for {list(estimates)} do not match the scenarios {list(trajectories)}"
        )
    per = {}
    for name, traj in trajectories.items():
        fx_hat = np.asarray(estimates[name], dtype=float)
        B = 1 if fx_hat.ndim == 2 else fx_hat.shape[1]
        per[name] = lane_arrays(evaluate(traj, fx_hat), B)
    frame = pd.DataFrame(aggregate(per, nrmse_limit, require_convergence=require_convergence))
    frame["feasible"] = feasible(frame)
    return frame


def zero_estimator(
    trajectories: Mapping[str, Trajectory], nrmse_limit: float = DEFAULT_NRMSE_LIMIT
) -> pd.DataFrame:
    """:func:`score_estimates` of the zero estimator (``F_hat = 0`` on every wheel), the
    reference every "tracks Fx" verdict must beat (docs/metrics.md): one row."""
    zeros = {n: np.zeros_like(t.fx, dtype=float) for n, t in trajectories.items()}
    return score_estimates(trajectories, zeros, nrmse_limit)


def quasi_static_estimator(
    trajectories: Mapping[str, Trajectory],
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT,
    mismatches: Mapping[str, Any] | None = None,
    torques: Mapping[str, Any] | None = None,
) -> pd.DataFrame:
    """:func:`score_estimates` of the torque-only estimate ``F_hat = (Cm - T)/r_hat``
    (:func:`smo.quasi_static.quasi_static`, each scenario's observer model from
    ``mismatches`` and its measured torques from ``torques``, a torque class per
    scenario, as in :class:`Evaluator`), the estimate an observer must beat to earn its
    place: one row."""
    mm, tq = mismatches or {}, torques or {}
    for what, m in (("mismatches", mm), ("torques", tq)):
        unknown = sorted(set(m) - set(trajectories))
        if unknown:
            raise InputError(f"quasi_static_estimator: {what} name unknown scenarios {unknown}")
    qs = {
        n: quasi_static(
            t,
            mismatch=mm.get(n),
            torques=measured_torques(t, tq[n]) if tq.get(n) is not None else None,
        )
        for n, t in trajectories.items()
    }
    return score_estimates(trajectories, qs, nrmse_limit)


def feasible(frame: pd.DataFrame) -> np.ndarray:
    """Boolean mask of rows whose constraint columns ``c_*`` are all ``<= 0``."""
    cols = [f"c_{c}" for c in CONSTRAINTS if f"c_{c}" in frame]
    return np.all(frame[cols].to_numpy(float) <= 0, axis=1)
