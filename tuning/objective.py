"""The batched tuning objective: a population of gain settings -> objectives and constraints.

For ``B`` settings and scenarios ``s`` (trajectories), one ``smo.observe`` call per
scenario (and per chunk of at most ``chunk`` settings, which bounds memory) gives the
per-lane metrics (one lane = one wheel of one setting, DESIGN.md "Metrics"). They are
aggregated, explicitly and by name, per setting:

=================  ==========================================================  ========
column             aggregate                                                   role
=================  ==========================================================  ========
``t_conv``         max over wheels and scenarios of the convergence time; a    minimise
                   lane that never converges (or diverged) counts as the
                   scenario's run length [s]
``chattering``     mean over wheels and scenarios of the RMS of the            minimise
                   high-passed force estimate [N] (diverged lanes left out)
``nrmse``          max over wheels and scenarios of the force NRMSE after      <= limit
                   ``t_conv`` (over the whole run if it never converged)
                   [% of mean normal load]; a diverged lane counts as :data:`BIG`
``n_diverged``     number of diverged lanes over all scenarios                 == 0
=================  ==========================================================  ========

plus per-scenario columns ``t_conv@NAME``, ``chattering@NAME``, ``nrmse@NAME``.

The Optuna constraints (feasible when ``<= 0``, :meth:`optuna.trial.Trial.set_constraint`)
are ``nrmse = nrmse - nrmse_limit`` (percentage points), ``diverged = n_diverged`` and,
unless ``require_convergence=False``, ``converged = n_unconverged`` (lanes that never
entered and held the band). Why the last one: the NRMSE is a share of the normal load,
so a limit of 10 % (~400 N on a 4 kN wheel) is met by an observer whose gains are too
small to move at all when the forces are a few hundred newtons (a chicane); such an
observer has near-zero chattering and would own the smooth end of every front
(measured on chicane-like synthetic runs: it was the whole FOSMO front). With the
constraint, the front trades convergence time against chattering among observers that
converge; the ``allow unconverged`` variant keeps the issue's two constraints only.

Every ``smo.observe`` call starts the observer from one initial state, ``init`` (a name of
``smo.INITS``). Its default is the init the observer's paper presets declare
(:func:`default_init`): ``"finite-difference"`` for FOSMO (with the paper's
``x2_hat(0) = 0``, condition (13) ``lambda1 > |x2_tilde|`` fails at t = 0 and the paper's
``lambda1 = 1.2`` diverges), ``"paper"`` for SOSMO; so tuned and paper gains are compared
from the same start.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import models
import smo
from models.errors import InputError
from models.scenarios import list_scenarios
from models.trajectory import WHEELS, Trajectory
from models.validate import check_choice, check_number

from .space import SearchSpace

if TYPE_CHECKING:
    import pandas as pd

#: Objective names, both minimised, in the order told to Optuna.
OBJECTIVES: tuple[str, ...] = ("t_conv", "chattering")
#: Constraint names (``trial.set_constraint``), feasible when <= 0.
CONSTRAINTS: tuple[str, ...] = ("nrmse", "diverged", "converged")
#: Stand-in for an undefined or unbounded value (finite, so storages and dashboards
#: that speak strict JSON keep working).
BIG = 1.0e6
DEFAULT_SCENARIOS: tuple[str, ...] = ("chicane-60", "chicane-80")
DEFAULT_NRMSE_LIMIT = 10.0
#: Settings per ``smo.observe`` call: bounds the observer's (B, 4) working memory.
DEFAULT_CHUNK = 4096


#: the packaged preset whose ``init`` is each observer's default (the Kalman baseline has
#: no paper preset: its own presets start from the encoder difference)
INIT_PRESET: dict[str, str] = {
    "fosmo": "paper-fosmo-60",
    "sosmo": "paper-sosmo-60",
    "kalman": "kalman-enc2048",
}


def default_init(observer: str) -> str:
    """The initial state the reference presets of ``observer`` declare
    (``smo.presets.load(INIT_PRESET[observer]).init``, e.g. ``paper-sosmo-60``): the
    tuner's default ``init``."""
    check_choice("", "observer", observer, tuple(INIT_PRESET))
    return smo.presets.load(INIT_PRESET[observer]).init


def check_init(init: str | None, observer: str | None = None, *, owner: str = "") -> str:
    """``init`` if it is a name of ``smo.INITS`` (``None``: :func:`default_init` of
    ``observer``), else :class:`~models.errors.InputError` listing the valid names
    (``models.validate.check_choice``; ``owner`` names the object in the message)."""
    if init is None:
        if observer is None:
            raise InputError("--init: no init given and no observer to take the default from")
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


def _per_lane_arrays(
    metrics: pd.DataFrame, n_settings: int, duration: float
) -> dict[str, np.ndarray]:
    """Per-lane metric arrays of shape ``(B, 4)`` from a ``Result.metrics`` frame
    (setting-major, wheels in ``models.WHEELS`` order, as ``smo.observe`` documents)."""
    m = metrics
    if len(m) != n_settings * 4:
        raise RuntimeError(f"observer returned {len(m)} metric rows, expected {n_settings * 4}")
    if (m["setting"].to_numpy()[::4] != np.arange(n_settings)).any() or (
        m["wheel"].to_numpy()[:4].tolist() != list(WHEELS)
    ):
        m = m.assign(_w=m["wheel"].map({w: i for i, w in enumerate(WHEELS)}))
        m = m.sort_values(["setting", "_w"], kind="stable")

    def col(name: str) -> np.ndarray:
        return m[name].to_numpy(dtype=float).reshape(n_settings, 4)

    diverged = m["diverged"].to_numpy(dtype=bool).reshape(n_settings, 4)
    t_conv = col("t_conv")
    if "converged" in m:
        converged = m["converged"].to_numpy(dtype=bool).reshape(n_settings, 4).copy()
    else:
        converged = np.isfinite(t_conv)
    converged &= ~diverged & np.isfinite(t_conv)
    nrmse = col("nrmse_force")
    return {
        # smo.metrics: an unconverged lane has t_conv = run length and nrmse over the run
        "t_conv": np.where(converged, t_conv, duration),
        "chattering": np.where(
            diverged | ~np.isfinite(col("chattering")), np.nan, col("chattering")
        ),
        "nrmse": np.where(~diverged & np.isfinite(nrmse), nrmse, BIG),
        "diverged": diverged,
        "converged": converged,
    }


@dataclasses.dataclass
class Evaluator:
    """Evaluate populations of settings of ``space`` on fixed ``trajectories``.

    Parameters
    ----------
    space : SearchSpace
    trajectories : mapping ``{scenario name: models.Trajectory}``
    nrmse_limit : float -- constraint on :data:`nrmse` [%].
    chunk : int -- most settings per ``smo.observe`` call.
    require_convergence : bool -- make ``converged`` a real constraint (else always 0).
    init : str, optional -- observer initial state, a name of ``smo.INITS``; default
        :func:`default_init` of ``space.observer``.
    scheme : str -- discretisation passed to ``smo.observe`` (``"euler"``, ``"implicit"``).
    """

    space: SearchSpace
    trajectories: Mapping[str, Trajectory]
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT
    chunk: int = DEFAULT_CHUNK
    require_convergence: bool = True
    init: str | None = None
    scheme: str = "euler"

    def __post_init__(self) -> None:
        self.init = check_init(self.init, self.space.observer, owner="Evaluator")
        if not self.trajectories:
            raise InputError("at least one scenario is needed")
        check_number("Evaluator", "nrmse_limit", self.nrmse_limit, lo=0, lo_open=True, unit="%")
        check_number("Evaluator", "chunk", self.chunk, lo=1)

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
        DataFrame, shape ``(B, ...)``: the ``settings`` columns, then ``t_conv``,
        ``chattering``, ``nrmse``, ``n_diverged``, ``n_unconverged``, the constraint
        columns ``c_nrmse``, ``c_diverged``, ``c_converged`` and per-scenario ``t_conv@NAME``,
        ``chattering@NAME``, ``nrmse@NAME``.
        """
        import pandas as pd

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
        cols = [
            *self.space.names,
            "t_conv",
            "chattering",
            "nrmse",
            "n_diverged",
            "n_unconverged",
            "c_nrmse",
            "c_diverged",
            "c_converged",
        ]
        for s in self.scenarios:
            cols += [f"t_conv@{s}", f"chattering@{s}", f"nrmse@{s}"]
        return cols

    def _evaluate_chunk(self, settings: pd.DataFrame) -> pd.DataFrame:
        import pandas as pd

        assert self.init is not None  # resolved in __post_init__
        B = len(settings)
        per: dict[str, dict[str, np.ndarray]] = {}
        for name, traj in self.trajectories.items():
            gains = self.space.to_gains(settings, traj)
            result = smo.observe(traj, gains, init=self.init, scheme=self.scheme)
            per[name] = _per_lane_arrays(result.metrics, B, traj.duration)
        t_conv = np.stack([p["t_conv"] for p in per.values()], axis=1)  # (B, S, 4)
        chat = np.stack([p["chattering"] for p in per.values()], axis=1)
        nrmse = np.stack([p["nrmse"] for p in per.values()], axis=1)
        div = np.stack([p["diverged"] for p in per.values()], axis=1)
        conv = np.stack([p["converged"] for p in per.values()], axis=1)
        with np.errstate(invalid="ignore"), _quiet_nanmean():
            chat_mean = np.nanmean(chat.reshape(B, -1), axis=1)
        out = {n: settings[n].to_numpy(dtype=float) for n in self.space.names}
        out["t_conv"] = t_conv.reshape(B, -1).max(axis=1)
        out["chattering"] = np.where(np.isfinite(chat_mean), chat_mean, BIG)
        out["nrmse"] = np.minimum(nrmse.reshape(B, -1).max(axis=1), BIG)
        out["n_diverged"] = div.reshape(B, -1).sum(axis=1).astype(int)
        out["n_unconverged"] = (~conv).reshape(B, -1).sum(axis=1).astype(int)
        out["c_nrmse"] = out["nrmse"] - self.nrmse_limit
        out["c_diverged"] = out["n_diverged"].astype(float)
        out["c_converged"] = (
            out["n_unconverged"].astype(float) if self.require_convergence else np.zeros(B)
        )
        for k, s in enumerate(self.trajectories):
            out[f"t_conv@{s}"] = t_conv[:, k].max(axis=1)
            with _quiet_nanmean():
                c = np.nanmean(chat[:, k], axis=1)
            out[f"chattering@{s}"] = np.where(np.isfinite(c), c, BIG)
            out[f"nrmse@{s}"] = np.minimum(nrmse[:, k].max(axis=1), BIG)
        return pd.DataFrame(out)


@contextmanager
def _quiet_nanmean() -> Iterator[None]:
    """Silence numpy's 'Mean of empty slice' for settings whose every lane diverged."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        yield


def feasible(frame: pd.DataFrame) -> np.ndarray:
    """Boolean mask of rows whose constraint columns ``c_*`` are all ``<= 0``."""
    cols = [f"c_{c}" for c in CONSTRAINTS if f"c_{c}" in frame]
    return np.all(frame[cols].to_numpy(float) <= 0, axis=1)
