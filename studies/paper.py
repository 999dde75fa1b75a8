"""``kind = "paper"``: Section 5 of the paper on our car, with its claims checked.

For each case (the chicane at 60 and at 80 km/h) the FOSMO and SOSMO presets of Tables
1–2 run on the ground truth's wheel angles, both from one start (default
``smo.DEFAULT_COMPARISON_INIT``; the paper's own start is a labelled rerun,
``compare_inits``). The report gets the vehicle states (Fig. 5), ω and Fx real vs
estimated on the four wheels per observer and speed (Figs. 6–13), the v2 metrics per
observer, speed and wheel with the zero estimator (F̂ ≡ 0, ``smo.metrics.evaluate``) beside
them, the paper's convergence conditions evaluated on our trajectories (condition (13)
also along the run, condition (24) for every SOSMO preset on every case), and the claims
(:mod:`studies.claims`) with their verdicts and numbers.

:func:`compute` runs everything into :class:`PaperFrames` (one frame per table and
figure); :func:`write` turns the frames into the report's prose, CSV and PNG.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory
from smo import conditions as cond
from smo import presets as presets_mod
from smo.gains import FOSMOGains, SOSMOGains
from smo.metrics import evaluate as evaluate_estimate
from smo.runs import run_presets

from . import claims as claims_mod
from . import plots
from .claims import ZERO, ZERO_LABEL, Claim
from .schema import PaperCase, PaperClaims, PaperStudy, Spec

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report
    from .runner import Context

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

#: the per-case figures of the summary and of the presets-vs-zero table (max over wheels)
HEADLINE = ("t_settle", "chattering", "nrmse_force")

#: the report.md metrics table: METRIC_COLUMNS led by observer and case, without the
#: scenario and preset names (the CSV keeps them)
MD_METRIC_COLUMNS = ("observer", "case") + tuple(
    c for c in METRIC_COLUMNS if c not in ("case", "scenario", "observer", "preset")
)

#: the paper's figure numbers of the first case (the second case is the next figure)
FIGURE_NUMBERS = {
    ("fosmo", "omega"): 6,
    ("fosmo", "fx"): 8,
    ("sosmo", "omega"): 10,
    ("sosmo", "fx"): 12,
}

INIT_TEXT = {
    "paper": "x̂2(0) = 0, force 0, the paper's Sec. 4.2 start",
    "finite-difference": "x̂2(0) from the first two angle samples, force 0",
    "ls-slope": "x̂2(0) from the least-squares slope of the angle over 20 ms, force 0",
    "truth": "x̂2(0) = ω(0) and force estimate = Fx(0)",
}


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
        Condition (24) of every SOSMO preset on every case (:func:`beta_table`).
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
    import pandas as pd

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
    zeros = np.zeros_like(traj.fx, dtype=float)
    m = evaluate_estimate(traj, zeros)
    early, late = claims_mod.chattering_split(
        traj.t, zeros, traj.fx, th.chattering_window, start=th.chattering_start
    )
    m["chatter_early"] = early
    m["chatter_late"] = late
    m["observer"] = ZERO
    m["preset"] = ZERO_LABEL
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
    import pandas as pd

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


def beta_table(
    presets: dict[str, presets_mod.Preset], trajs: dict[str, Trajectory]
) -> pd.DataFrame:
    """Condition (24) β > max|Φ| of every SOSMO preset on every trajectory.

    ``smo.conditions.beta_margin`` per wheel, summarised per preset and trajectory:
    ``case, preset, beta`` [rad/s², mean over wheels], ``phi_max`` [rad/s², worst wheel]
    and its ``wheel``, ``beta_over_phi`` (its smallest ratio), ``fx_covered_N`` (β/|U|,
    the largest force the sliding mode follows, smallest over wheels), ``fx_max_N`` (the
    run's max|Fx|), ``holds_on`` (``"k/4 wheels"``) and ``holds`` (on every wheel). Empty
    without SOSMO presets.
    """
    import pandas as pd

    rows = []
    for label, tr in trajs.items():
        b = cond.bounds(tr)
        for name, p in presets.items():
            if p.observer != "sosmo":
                continue
            gains = p.gains_for(tr)
            assert isinstance(gains, SOSMOGains)  # an observer "sosmo" preset
            m = cond.beta_margin(gains, b)
            k = int(m["phi_max"].to_numpy().argmax())
            rows.append(
                {
                    "case": label,
                    "preset": name,
                    "beta": float(m["beta"].mean()),
                    "phi_max": float(m["phi_max"].iloc[k]),
                    "wheel": str(m["wheel"].iloc[k]),
                    "beta_over_phi": float(m["beta_over_phi"].min()),
                    "fx_covered_N": float(m["fx_covered_N"].min()),
                    "fx_max_N": float(m["fx_max_N"].max()),
                    "holds_on": f"{int(m['holds'].sum())}/{len(m)} wheels",
                    "holds": bool(m["holds"].all()),
                }
            )
    cols = [
        "case",
        "preset",
        "beta",
        "phi_max",
        "wheel",
        "beta_over_phi",
        "fx_covered_N",
        "fx_max_N",
        "holds_on",
        "holds",
    ]
    return pd.DataFrame(rows, columns=cols)


def cases_frame(trajs: dict[str, Trajectory]) -> pd.DataFrame:
    """One row per case: duration [s], speed mean / min / max [km/h], largest steering
    angle [deg], largest |Fx| and mean Fz per wheel [N]."""
    import pandas as pd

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
    """``t`` and per wheel ``omega_W, omega_hat_W, fx_W, fx_hat_W`` (truth beside estimate)."""
    import pandas as pd

    cols = {"t": traj.t}
    for j, w in enumerate(WHEELS):
        cols[f"omega_{w}"] = traj.omega[:, j]
        cols[f"omega_hat_{w}"] = omega_hat[:, j]
        cols[f"fx_{w}"] = traj.fx[:, j]
        cols[f"fx_hat_{w}"] = fx_hat[:, j]
    return pd.DataFrame(cols)


def compute(spec: Spec, ctx: Context) -> PaperFrames:
    """Run the paper study: ground truth, both observers per case, conditions, claims."""
    import pandas as pd

    body = spec.body
    assert isinstance(body, PaperStudy)
    th = body.claims
    trajs = {}
    for case in ctx.progress(body.cases, desc="ground truth", unit="case"):
        trajs[case.label] = ctx.trajectory(case.source)
    frames, conds, estimates, names = [], [], {}, {}
    zeros = {c.label: zero_case(trajs[c.label], c, th) for c in body.cases}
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
        beta=beta_table(sosmo, trajs),
        claims=claims_mod.evaluate(metrics, th),
        alternatives=alternatives,
        dt=first.dt,
    )


# ---------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------
def write(frames: PaperFrames, report: Report) -> None:
    """Turn :class:`PaperFrames` into the report's sections, CSV and figures."""
    _write_summary(frames, report)
    _write_states(frames, report)
    for obs in OBSERVERS:
        _write_estimates(frames, obs, report)
    _write_metrics(frames, report)
    _write_claims(frames, report)
    _write_differences(frames, report)


def _start_text(frames: PaperFrames) -> str:
    starts = frames.starts
    if len(set(starts.values())) == 1:
        i = next(iter(starts.values()))
        return f"'{i}' for both observers ({INIT_TEXT.get(i, i)})"
    return ", ".join(f"{o.upper()} '{i}' ({INIT_TEXT.get(i, i)})" for o, i in starts.items())


def headline(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per case and estimator (each observer's preset, then the zero estimator): the
    :data:`HEADLINE` metrics as the max over wheels (``nrmse_force`` NaN if a wheel's is
    undefined), ``settled`` on how many wheels and ``diverged`` on any."""
    import pandas as pd

    rows = []
    for (case, obs), g in metrics.groupby(["case", "observer"], sort=False):
        row = {"case": case, "estimator": str(g["preset"].iloc[0]), "observer": obs}
        for m in HEADLINE:
            v = g[m].to_numpy(float)
            row[f"{m}_max"] = float(v.max()) if np.isfinite(v).all() else float("nan")
        row["settled"] = f"{int(g['settled'].sum())}/{len(g)}"
        row["diverged"] = bool(g["diverged"].any())
        rows.append(row)
    return pd.DataFrame(rows)


def _figures(r: Any) -> str:
    def num(v: float, unit: str) -> str:
        return f"{v:.3g} {unit}" if np.isfinite(v) else "undefined"

    return (
        f"t_settle {num(r['t_settle_max'], 's')}, chattering {num(r['chattering_max'], 'N')}, "
        f"nrmse_force {num(r['nrmse_force_max'], '%')}" + (", diverged" if r["diverged"] else "")
    )


def _write_summary(frames: PaperFrames, report: Report) -> None:
    verdicts = frames.claims
    report.add_summary(
        f"Paper claims: {sum(c.holds for c in verdicts)} of {len(verdicts)} hold on our car "
        f"with the paper's gains (metrics v2; observer starts: {_start_text(frames)}; "
        "section 'The paper's claims, checked'):"
    )
    by_claim: dict[str, list[str]] = {}
    for c in verdicts:
        by_claim.setdefault(c.paper, []).append(f"{c.case} {c.verdict}")
    for paper_text, cases in by_claim.items():
        report.add_summary(f"  {paper_text}: " + "; ".join(cases))
    for init, alt in frames.alternatives.items():
        report.add_summary(
            f"With the observer start '{init}' ({INIT_TEXT.get(init, init)}): "
            f"{sum(c.holds for c in alt)} of {len(alt)} claims hold."
        )
    limit = frames.study.claims.nrmse_max
    for case, g in headline(frames.metrics).groupby("case", sort=False):
        report.add_summary(
            f"{case}, max over wheels: "
            + "; ".join(f"`{r.estimator}` {_figures(r._asdict())}" for r in g.itertuples())
            + f' ("tracks Fx" needs nrmse_force < {limit:g} % on every wheel).'
        )


def _write_states(frames: PaperFrames, report: Report) -> None:
    cases = frames.cases
    own = frames.study.init == "preset"
    with report.section("The test: vehicle states"):
        report.text(
            f"{len(cases)} cases, {cases['duration_s'].iloc[0]:.1f} s each at dt = "
            f"{frames.dt * 1e3:g} ms; the observers measure only the wheel angles φ. "
            f"Observer starts: {_start_text(frames)}"
            + (
                " — each preset's own (`smo-tune presets show NAME` says why; the paper "
                "states a start only for SOSMO, Sec. 4.2)."
                if own
                else "."
            )
            + " Compare with the paper's Fig. 5."
        )
        report.figure(
            "paper-vehicle-states",
            plots.vehicle_states(frames.states, title="Vehicle states (paper Fig. 5)"),
            caption="Steering, longitudinal acceleration, speed and path of each case",
        )
        report.table(
            "paper-cases",
            cases,
            caption="The cases",
            columns=[
                "case",
                "duration_s",
                "vx_mean_kmh",
                "vx_min_kmh",
                "vx_max_kmh",
                "steer_max_deg",
                "fx_max_abs_FL_N",
                "fx_max_abs_RL_N",
            ],
        )
        for label, df in frames.states.items():
            report.csv(f"paper-vehicle-states-{slug(label)}", df)


def _write_estimates(frames: PaperFrames, obs: str, report: Report) -> None:
    import matplotlib

    window = frames.study.claims.chattering_window
    with report.section(f"{obs.upper()}: ω and Fx, real vs estimated"):
        for k, case in enumerate(frames.study.cases):
            est = frames.estimates[(obs, case.label)]
            name = frames.presets[(obs, case.label)]
            m = frames.metrics
            note = _divergence_note(m[(m["case"] == case.label) & (m["observer"] == obs)])
            for q, what, ylabel in (
                ("omega", "wheel speed ω", "ω [rad/s]"),
                ("fx", "longitudinal force Fx", "Fx [N]"),
            ):
                # a 15-inch-wide figure shown at page width: larger type keeps it readable
                with matplotlib.rc_context({"font.size": 13}):
                    fig = plots.wheels_from_frame(
                        est,
                        q,
                        f"{obs.upper()} estimate ({name})",
                        ylabel=ylabel,
                        title=f"{obs.upper()}, {case.label}: {what}, real vs estimated "
                        f"(as paper Fig. {FIGURE_NUMBERS[(obs, q)] + k})",
                        zoom=window,
                    )
                report.figure(
                    f"paper-{obs}-{q}-{slug(case.label)}",
                    fig,
                    caption=f"{obs.upper()} at {case.label}: {what} real vs estimated, "
                    f"four wheels (right: the first {window:g} s){note}",
                )
            report.csv(f"paper-{obs}-estimates-{slug(case.label)}", est)


def _divergence_note(sub: pd.DataFrame) -> str:
    """``"; the estimate diverged on 2 wheels from t = 1.23 s (blank after that)"``."""
    if not sub["diverged"].any():
        return ""
    t_div = sub["t_diverged"].min() if "t_diverged" in sub else np.nan
    return (
        f"; the estimate diverged on {int(sub['diverged'].sum())} wheels"
        + (f" from t = {t_div:.2f} s" if np.isfinite(t_div) else "")
        + " (blank after that)"
    )


def _write_metrics(frames: PaperFrames, report: Report) -> None:
    th = frames.study.claims
    metrics = frames.metrics
    with report.section("Metrics per observer, speed and wheel"):
        report.text(
            "Metrics v2 (`smo.metrics`): the force error e = F̂x − Fx is split by a 10 Hz "
            "low-pass into ē and the fast part ẽ. t_conv: first time |ē| stays inside the "
            "band (max(20 N, 5 % of the force scale S, the RMS of Fx over the run and the "
            "wheels)) for 0.5 s; t_settle: the larger of t_conv and the longest recovery "
            "after a force event; chattering: RMS of ẽ from t_conv on, and split into "
            f"[{th.chattering_start:g}, {th.chattering_window:g} s] (start-up included) and "
            "after (chatter_early / chatter_late); nrmse_force: force RMSE from t_conv on "
            "as a % of S. The zero estimator (F̂ ≡ 0) is scored with the same definitions "
            "(`smo.metrics.evaluate`); a 'tracks Fx' limit it also met would be no test."
        )
        report.table(
            "paper-vs-zero",
            headline(metrics),
            caption="Each preset and the zero estimator per case, max over wheels "
            "(t_settle s, chattering N, nrmse_force % of the force scale)",
        )
        report.table(
            "paper-metrics",
            metrics,
            caption="Metrics [t_settle, t_conv, t_recover_max s; chattering and RMSE N; "
            "nrmse_force % of the force scale; rmse_omega rad/s]",
            columns=[c for c in MD_METRIC_COLUMNS if c in metrics.columns],
            md=metrics.sort_values(["observer", "case"], kind="stable"),
        )


def _write_claims(frames: PaperFrames, report: Report) -> None:
    th = frames.study.claims
    with report.section("The paper's claims, checked"):
        report.text(
            "Each claim is computed from the metrics above with the thresholds of the study "
            f"file (chattering window [{th.chattering_start:g}, {th.chattering_window:g} s] vs "
            f"after, early/late ratio ≥ {th.chattering_ratio_min:g}, nrmse_force < "
            f"{th.nrmse_max:g} % of the force scale on every wheel while the zero estimator "
            "is not); every aggregate over the wheels is the max (the worst wheel). 'SOSMO "
            "reduces the chattering' is checked here at the paper's gains only; the pareto "
            "study compares the two observers at matched convergence time on their fronts."
        )
        report.text(
            "\n".join(
                f"- **{c.verdict.upper()}** — {c.paper} ({c.case}): {c.detail}"
                for c in frames.claims
            )
        )
        report.csv("paper-claims", claims_mod.to_frame(frames.claims))


def _write_differences(frames: PaperFrames, report: Report) -> None:
    with report.section("Where our result differs from the paper's, and why"):
        report.text(
            "The paper's convergence conditions (eqs. 13, 19–20, 24–28) evaluated on our "
            "trajectories (smo.conditions); lhs is the gain, rhs the bound it must exceed."
        )
        report.table(
            "paper-conditions",
            frames.conditions,
            caption="Convergence conditions per observer and case (CSV: per wheel); "
            "13-run: (13) at every sample of the run",
            md=conditions_summary(frames.conditions),
        )
        if len(frames.beta):
            report.table(
                "paper-beta-vs-perturbation",
                frames.beta,
                caption="Condition (24) β > max|Φ| for every SOSMO preset on every case "
                "(β, Φ rad/s²; fx_covered_N = β/|U|, the largest force the sliding mode "
                "follows)",
            )
        n_hold = sum(c.holds for c in frames.claims)
        for init, alt in frames.alternatives.items():
            report.text(
                f"**The start, tested.** The same runs with the start '{init}' "
                f"({INIT_TEXT.get(init, init)}) for both observers: "
                f"{sum(c.holds for c in alt)} of {len(alt)} claims hold, against {n_hold} above."
            )
            report.table(
                f"paper-claims-init-{init}",
                claims_against(frames.claims, alt, init),
                caption=f"Claims with the observer starts above vs '{init}' for both observers",
                columns=[
                    "claim",
                    "case",
                    "verdict",
                    f"verdict ({init})",
                    "value",
                    f"value ({init})",
                    "unit",
                ],
            )
        diff = claims_mod.differences(
            frames.claims, frames.conditions, frames.metrics, frames.alternatives, frames.dt
        )
        report.text(
            "\n".join(f"- {d}" for d in diff)
            if diff
            else "- Every claim holds and every paper condition is met on our car."
        )
        report.text(
            "- The paper gives neither FOSMO's λ3 nor SOSMO's filter time constant τ; the "
            "presets state the values used and why (`smo-tune presets show NAME`). The "
            "paper's own rule Λ3 = Uᵀ Λ1 is reported above as `lambda3-rule`, next to the "
            "value the presets use (eq. 14 damping rule)."
        )


def claims_against(claims: list[Claim], alt: list[Claim], init: str) -> pd.DataFrame:
    """The claims beside the same claims with the start ``init``: ``claim, case, verdict,
    value, unit``, then ``verdict (init)``, ``value (init)``, ``detail (init)``."""
    cmp = claims_mod.to_frame(claims)[["claim", "case", "verdict", "value", "unit"]]
    other = claims_mod.to_frame(alt)
    cmp[f"verdict ({init})"] = other["verdict"].to_numpy()
    cmp[f"value ({init})"] = other["value"].to_numpy()
    cmp[f"detail ({init})"] = other["detail"].to_numpy()
    return cmp


def conditions_summary(conds: pd.DataFrame) -> pd.DataFrame:
    """One row per case x observer x condition: the worst wheel, held on how many wheels."""
    import pandas as pd

    rows = []
    run = "share_held" in conds.columns
    for (case, obs, name), g in conds.groupby(["case", "observer", "condition"], sort=False):
        row = {
            "case": case,
            "observer": obs,
            "condition": name,
            "text": g["text"].iloc[0],
            "lhs": float(g["lhs"].iloc[0]),
            "rhs (max over wheels)": float(g["rhs"].max()),
            "holds on": f"{int(g['holds'].sum())}/{len(g)} wheels",
        }
        if run:
            row["along the run"] = _along(g)
        rows.append(row)
    return pd.DataFrame(rows)


def _along(g: pd.DataFrame) -> str:
    """``"held on 99.7 % of samples (worst wheel); fails 0–0.21 s"`` for a 13-run group."""
    share = g["share_held"].to_numpy(float)
    if not np.isfinite(share).any():
        return ""
    text = f"held on {100 * float(np.nanmin(share)):.4g} % of samples (worst wheel)"
    first, last = g["t_first_violation"].min(), g["t_last_violation"].max()
    if np.isfinite(first):
        text += f"; fails between {first:.3g} and {last:.3g} s"
    return text


def slug(label: str) -> str:
    """A file-name part of a case label: ``"60 km/h"`` -> ``"60-km-h"``."""
    return (
        "".join(ch if ch.isalnum() else "-" for ch in label.lower()).strip("-").replace("--", "-")
    )
