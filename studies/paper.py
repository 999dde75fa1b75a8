"""``kind = "paper"``: Section 5 of the paper on our car, with its claims checked.

For each case (the chicane at 60 and at 80 km/h) the FOSMO and SOSMO presets of Tables
1–2 run on the ground truth's wheel angles, both from one start (default
``smo.DEFAULT_COMPARISON_INIT``; the paper's own start is a labelled rerun,
``compare_inits``). The report gets the vehicle states (Fig. 5), ω and Fx real vs
estimated on the four wheels per observer and speed (Figs. 6–13), the v3 metrics per
observer, speed and wheel with the zero estimator (F̂ ≡ 0, ``smo.metrics.evaluate``) beside
them, the paper's convergence conditions evaluated on our trajectories (condition (13)
also along the run, condition (24) for every SOSMO preset on every case), and the claims
(:mod:`studies.claims`) with their verdicts and numbers.

:func:`compute` runs everything into :class:`PaperFrames` (one frame per table and
figure); :func:`studies.paper_report.write` turns the frames into the report's prose,
CSV and PNG.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING

import numpy as np

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory
from smo import conditions as cond
from smo import presets as presets_mod
from smo.gains import FOSMOGains, SOSMOGains
from smo.metrics import evaluate as evaluate_estimate
from smo.quasi_static import quasi_static
from smo.runs import run_presets

from . import claims as claims_mod
from .claims import QS, QS_LABEL, ZERO, ZERO_LABEL, Claim
from .schema import PaperCase, PaperClaims, PaperStudy, Spec

if TYPE_CHECKING:
    import pandas as pd

    from .context import Context

log = logging.getLogger("studies")

OBSERVERS = ("fosmo", "sosmo")
GAIN_FIELDS = {"fosmo": FOSMOGains.fields, "sosmo": SOSMOGains.fields}

METRIC_COLUMNS = (
    "case",
    "scenario",
    "observer",
    "preset",
    "wheel",
    "settled",
    "t_settle",
    "t_conv",
    "t_recover_max",
    "chattering",
    "chatter_early",
    "chatter_late",
    "rmse_force",
    "nrmse_force",
    "rmse_omega",
    "diverged",
)


@dataclasses.dataclass
class PaperFrames:
    """The paper study's results, one frame per table or figure of the report.

    Attributes
    ----------
    study : PaperStudy
        The study definition (thresholds and cases, for the prose).
    cases : pandas.DataFrame
        One row per case: duration, speeds, steering, largest |Fx| and mean Fz per wheel.
    states : dict of str to pandas.DataFrame
        Case label -> vehicle states over time (``t, vx, steer, ax, x, y, fz_W``):
        the paper's Fig. 5.
    estimates : dict of (str, str) to pandas.DataFrame
        (observer, case label) -> ``t, omega_W, omega_hat_W, fx_W, fx_hat_W``: Figs. 6–13.
    presets : dict of (str, str) to str
        (observer, case label) -> the preset as the study names it.
    metrics : pandas.DataFrame
        One row per case x observer x wheel: :data:`METRIC_COLUMNS`, then the other
        ``smo.observe`` columns, then ``init`` (the start used). The zero estimator's
        rows have ``observer == studies.claims.ZERO`` (:func:`zero_case`).
    conditions : pandas.DataFrame
        The paper's convergence conditions per case x observer x condition x wheel, with
        (13) along the run (``share_held``, ``t_first_violation``, ``t_last_violation``).
    beta : pandas.DataFrame
        Condition (24) of every SOSMO preset on every case (:func:`smo.conditions.beta_table`).
    claims : list of Claim
        The verdicts with each preset's start.
    alternatives : dict of str to list of Claim
        Start name -> the same claims with that start for both observers.
    dt : float
        Sample step [s] of the first case.
    """

    study: PaperStudy
    cases: pd.DataFrame
    states: dict[str, pd.DataFrame]
    estimates: dict[tuple[str, str], pd.DataFrame]
    presets: dict[tuple[str, str], str]
    metrics: pd.DataFrame
    conditions: pd.DataFrame
    beta: pd.DataFrame
    claims: list[Claim]
    alternatives: dict[str, list[Claim]]
    dt: float

    @property
    def starts(self) -> dict[str, str]:
        """Observer -> the start its presets ran from."""
        return starts_of(self.metrics)


def starts_of(metrics: pd.DataFrame) -> dict[str, str]:
    """Observer -> the start (``init``) of its rows in a metrics frame."""
    m = metrics
    return {
        o: str(m.loc[m["observer"] == o, "init"].iloc[0])
        for o in OBSERVERS
        if (m["observer"] == o).any()
    }


# ---------------------------------------------------------------------------------------
# computation
# ---------------------------------------------------------------------------------------
def observe_case(
    traj: Trajectory, case: PaperCase, th: PaperClaims, init: str = "preset"
) -> tuple[pd.DataFrame, dict[str, dict[str, np.ndarray]]]:
    """Run a case's FOSMO and SOSMO presets on its trajectory (:func:`smo.runs.run_presets`).

    Parameters
    ----------
    traj : Trajectory
    case : PaperCase
    th : PaperClaims
        ``chattering_window`` and ``chattering_start`` split the chattering of the force
        error (:func:`studies.claims.chattering_split`) into ``chatter_early`` and
        ``chatter_late``.
    init : str
        An ``smo.observe`` start for both, or ``"preset"`` (each preset's own ``init``).

    Returns
    -------
    metrics : pandas.DataFrame
        One row per observer x wheel (FOSMO first): :data:`METRIC_COLUMNS`, the other
        ``smo.observe`` columns and ``init`` (FOSMO's gains, ``init``, SOSMO's gains: the
        column union of the two observers' frames; a gain of the other observer is NaN).
    histories : dict
        Observer -> ``{"fx_hat", "omega_hat"}``, each ``(N, 4)``.
    """
    import pandas as pd  # lazy: startup

    names = {"fosmo": case.fosmo, "sosmo": case.sosmo}
    loaded = {obs: presets_mod.load(name) for obs, name in names.items()}
    for obs, p in loaded.items():
        if p.observer != obs:
            raise InputError(f"preset {names[obs]!r} is a {p.observer} preset, expected {obs}")
    runs = run_presets(
        traj, list(loaded.values()), init=None if init == "preset" else init, record=True
    )
    rows, hist = [], {}
    for obs, p in loaded.items():
        m = runs.metrics[runs.metrics["preset"] == p.name]
        m = m.drop(columns=[f for f in GAIN_FIELDS[_other(obs)] if f in m.columns])
        h = runs.histories[p.name]
        early, late = claims_mod.chattering_split(
            traj.t, h["fx_hat"], traj.fx, th.chattering_window, start=th.chattering_start
        )
        idx = [WHEELS.index(str(w)) for w in m["wheel"]]
        m["chatter_early"] = early[idx]
        m["chatter_late"] = late[idx]
        m["preset"] = names[obs]  # as the study file names it
        m["case"] = case.label
        m["scenario"] = case.source.label
        rows.append(_ordered(m))
        hist[obs] = {"fx_hat": h["fx_hat"], "omega_hat": h["omega_hat"]}
    # FOSMO's gain columns, then SOSMO's (each observer's frame ends in its gains, init)
    return pd.concat(rows, ignore_index=True), hist


def _other(observer: str) -> str:
    return "sosmo" if observer == "fosmo" else "fosmo"


def _ordered(metrics: pd.DataFrame) -> pd.DataFrame:
    """:data:`METRIC_COLUMNS`, the other ``smo.observe`` columns, ``init``; no ``setting``."""
    first = [c for c in METRIC_COLUMNS if c in metrics.columns]
    rest = [c for c in metrics.columns if c not in first and c not in ("setting", "init")]
    return metrics[first + rest + ["init"]]


def zero_case(traj: Trajectory, case: PaperCase, th: PaperClaims) -> pd.DataFrame:
    """The zero estimator (F̂ ≡ 0 on every wheel) on a case, scored with
    ``smo.metrics.evaluate`` like the observers (no ω̂: ``rmse_omega`` is NaN).

    Returns
    -------
    pandas.DataFrame
        Four rows in the layout of :func:`observe_case`: ``observer`` =
        :data:`studies.claims.ZERO`, ``preset`` = ``"zero estimator"``, ``init`` empty.
    """
    return _baseline_case(traj, np.zeros_like(traj.fx, dtype=float), ZERO, ZERO_LABEL, case, th)


def quasi_static_case(traj: Trajectory, case: PaperCase, th: PaperClaims) -> pd.DataFrame:
    """The torque-only estimate F̂ = (Cm − T)/r (:mod:`smo.quasi_static`; the paper's
    cases have the exact model) on a case, in the layout of :func:`zero_case` with
    ``observer`` = :data:`studies.claims.QS`."""
    return _baseline_case(traj, quasi_static(traj), QS, QS_LABEL, case, th)


def _baseline_case(
    traj: Trajectory,
    fx_hat: np.ndarray,
    observer: str,
    label: str,
    case: PaperCase,
    th: PaperClaims,
) -> pd.DataFrame:
    m = evaluate_estimate(traj, fx_hat)
    early, late = claims_mod.chattering_split(
        traj.t, fx_hat, traj.fx, th.chattering_window, start=th.chattering_start
    )
    m["chatter_early"] = early
    m["chatter_late"] = late
    m["observer"] = observer
    m["preset"] = label
    m["case"] = case.label
    m["scenario"] = case.source.label
    m["init"] = ""
    return _ordered(m)


def case_conditions(
    traj: Trajectory,
    case: PaperCase,
    starts: dict[str, str],
    histories: dict[str, dict[str, np.ndarray]] | None = None,
) -> pd.DataFrame:
    """The paper's convergence conditions of a case's presets on its trajectory.

    Parameters
    ----------
    starts : dict
        Observer -> the start it ran from (condition (13) at t = 0 needs ``x̂2(0)``,
        ``smo.conditions.start_speed``).
    histories : dict, optional
        Observer -> ``{"omega_hat": (N, 4)}`` of the run (:func:`observe_case`); with
        FOSMO's, condition (13) is also checked along the run
        (``smo.conditions.check_13_along_run``, condition ``"13-run"``).

    Returns
    -------
    pandas.DataFrame
        ``case, observer`` then the columns of ``smo.conditions.check_fosmo`` /
        ``check_sosmo`` (one row per condition x wheel), FOSMO first; the ``"13-run"``
        rows add ``share_held``, ``t_first_violation``, ``t_last_violation``.
    """
    import pandas as pd  # lazy: startup

    out = []
    for obs, name in (("fosmo", case.fosmo), ("sosmo", case.sosmo)):
        gains = presets_mod.load(name).gains_for(traj)
        b = cond.bounds(traj, x2_hat0=starts[obs])
        if isinstance(gains, FOSMOGains):
            c = cond.check_fosmo(gains, b)
        else:
            assert isinstance(gains, SOSMOGains)
            c = cond.check_sosmo(gains, b)
        c = c[c["setting"] == 0].drop(columns="setting")
        if isinstance(gains, FOSMOGains) and histories and obs in histories:
            l1 = gains.broadcast(1)["lambda1"][0]
            run = cond.check_13_along_run(l1, histories[obs]["omega_hat"], traj)
            c = pd.concat([c, run], ignore_index=True)
        c.insert(0, "observer", obs)
        c.insert(0, "case", case.label)
        out.append(c)
    return pd.concat(out, ignore_index=True)


def cases_frame(trajs: dict[str, Trajectory]) -> pd.DataFrame:
    """One row per case: duration [s], speed mean / min / max [km/h], largest steering
    angle [deg], largest |Fx| and mean Fz per wheel [N]."""
    import pandas as pd  # lazy: startup

    rows = []
    for label, tr in trajs.items():
        steer = float(np.degrees(np.max(np.abs(tr.steer)))) if tr.steer is not None else np.nan
        rows.append(
            {
                "case": label,
                "duration_s": tr.duration,
                "vx_mean_kmh": float(np.mean(tr.vx) * 3.6),
                "vx_min_kmh": float(np.min(tr.vx) * 3.6),
                "vx_max_kmh": float(np.max(tr.vx) * 3.6),
                "steer_max_deg": steer,
                **{
                    f"fx_max_abs_{w}_N": float(np.max(np.abs(tr.fx[:, j])))
                    for j, w in enumerate(WHEELS)
                },
                **{f"fz_mean_{w}_N": float(np.mean(tr.fz[:, j])) for j, w in enumerate(WHEELS)},
            }
        )
    return pd.DataFrame(rows)


def states_frame(traj: Trajectory) -> pd.DataFrame:
    """``t, vx, steer, ax, x, y, fz_W`` of a trajectory (the recorded ones)."""
    df = traj.to_pandas()
    keep = ["t", "vx", "steer", "ax", "x", "y"] + [f"fz_{w}" for w in WHEELS]
    return df[[c for c in keep if c in df]]


def estimates_frame(traj: Trajectory, fx_hat: np.ndarray, omega_hat: np.ndarray) -> pd.DataFrame:
    """``t`` and per wheel ``omega_W, omega_hat_W, fx_W, fx_hat_W`` (truth beside estimate)
    and ``fx_qs_W``, the torque-only estimate (Cm − T)/r (:mod:`smo.quasi_static`)."""
    import pandas as pd  # lazy: startup

    qs = quasi_static(traj)
    cols = {"t": traj.t}
    for j, w in enumerate(WHEELS):
        cols[f"omega_{w}"] = traj.omega[:, j]
        cols[f"omega_hat_{w}"] = omega_hat[:, j]
        cols[f"fx_{w}"] = traj.fx[:, j]
        cols[f"fx_hat_{w}"] = fx_hat[:, j]
        cols[f"fx_qs_{w}"] = qs[:, j]
    return pd.DataFrame(cols)


def compute(spec: Spec, ctx: Context) -> PaperFrames:
    """Run the paper study: ground truth, both observers per case, conditions, claims."""
    import pandas as pd  # lazy: startup

    body = spec.body
    assert isinstance(body, PaperStudy)
    th = body.claims
    trajs = {}
    for case in ctx.progress(body.cases, desc="ground truth", unit="case"):
        trajs[case.label] = ctx.trajectory(case.source)
    frames, conds, estimates, names = [], [], {}, {}
    zeros = {
        c.label: pd.concat(
            [zero_case(trajs[c.label], c, th), quasi_static_case(trajs[c.label], c, th)],
            ignore_index=True,
        )
        for c in body.cases
    }
    for case in ctx.progress(body.cases, desc="observers", unit="case"):
        tr = trajs[case.label]
        m, hist = observe_case(tr, case, th, body.init)
        conds.append(case_conditions(tr, case, starts_of(m), hist))
        frames += [m, zeros[case.label]]
        for obs, h in hist.items():
            estimates[(obs, case.label)] = estimates_frame(tr, h["fx_hat"], h["omega_hat"])
            names[(obs, case.label)] = case.fosmo if obs == "fosmo" else case.sosmo
        log.info("  %s: done (%s, %s)", case.label, case.fosmo, case.sosmo)
    metrics = pd.concat(frames, ignore_index=True)
    alternatives = {}
    for init in body.compare_inits:
        rows = []
        for c in ctx.progress(body.cases, desc=f"observers, init {init}", unit="case"):
            rows += [observe_case(trajs[c.label], c, th, init)[0], zeros[c.label]]
        alternatives[init] = claims_mod.evaluate(pd.concat(rows, ignore_index=True), th)
    sosmo = {n: presets_mod.load(n) for c in body.cases for n in (c.sosmo,)}
    first = next(iter(trajs.values()))
    return PaperFrames(
        study=body,
        cases=cases_frame(trajs),
        states={label: states_frame(tr) for label, tr in trajs.items()},
        estimates=estimates,
        presets=names,
        metrics=metrics,
        conditions=pd.concat(conds, ignore_index=True),
        beta=cond.beta_table(sosmo, trajs),
        claims=claims_mod.evaluate(metrics, th),
        alternatives=alternatives,
        dt=first.dt,
    )
