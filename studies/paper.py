"""``kind = "paper"``: Section 5 of the paper on our car, with its claims checked.

For each case (the chicane at 60 and at 80 km/h) the FOSMO and SOSMO presets of Tables
1–2 run on the ground truth's wheel angles. The report gets the vehicle states (Fig. 5),
ω and Fx real vs estimated on the four wheels per observer and speed (Figs. 6–13), the
metrics per observer, speed and wheel, the paper's convergence conditions evaluated on
our trajectories, and the claims (:mod:`studies.claims`) with their verdicts and numbers.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from models.trajectory import WHEELS

from . import claims as claims_mod
from . import plots

if TYPE_CHECKING:
    import pandas as pd

    from models.trajectory import Trajectory

    from .report import Report
    from .runner import Context
    from .spec import PaperClaims, PaperStudy, Spec

log = logging.getLogger("studies")

METRIC_COLUMNS = (
    "case",
    "scenario",
    "observer",
    "preset",
    "wheel",
    "converged",
    "t_conv",
    "chattering",
    "chatter_early",
    "chatter_late",
    "rmse_force",
    "nrmse_force",
    "rmse_omega",
    "diverged",
)

#: the report.md metrics table: METRIC_COLUMNS led by observer and case, without the
#: scenario and preset names (the CSV keeps them)
MD_METRIC_COLUMNS = ("observer", "case") + tuple(
    c for c in METRIC_COLUMNS if c not in ("case", "scenario", "observer", "preset")
)


def observe_case(
    traj: Trajectory, preset_name: str, observer: str, th: PaperClaims, init: str = "paper"
) -> tuple[pd.DataFrame, np.ndarray, np.ndarray, Any]:
    """Run one preset on one trajectory; returns (metrics rows, fx_hat, omega_hat, gains).

    ``init`` is an ``smo.observe`` start or ``"preset"`` (the preset's own ``init``); the
    start used is the rows' ``init`` column.

    ``fx_hat``/``omega_hat`` have shape ``(N, 4)``; the rows carry the design's metrics
    plus the chattering split at ``window`` (:func:`studies.claims.chattering_split`).
    """
    import smo
    from smo import presets

    preset = presets.load(preset_name)
    kind = getattr(preset, "observer", observer)
    if kind != observer:
        from models.errors import InputError

        raise InputError(f"preset {preset_name!r} is a {kind} preset, expected {observer}")
    gains = preset.gains_for(traj)
    init = getattr(preset, "init", "paper") if init == "preset" else init
    res = smo.observe(traj, gains, record=[0], init=init)
    m = res.metrics
    m = m[m["setting"] == 0].copy()
    fx_hat = np.asarray(res.history["fx_hat"])[:, 0, :]
    omega_hat = np.asarray(res.history["omega_hat"])[:, 0, :]
    early, late = claims_mod.chattering_split(
        traj.t, fx_hat, th.chattering_window, start=th.chattering_start
    )
    order = {w: j for j, w in enumerate(WHEELS)}
    idx = [order[str(w)] for w in m["wheel"]]
    m["chatter_early"] = early[idx]
    m["chatter_late"] = late[idx]
    m["observer"] = observer
    m["preset"] = preset_name
    m["init"] = init
    return m, fx_hat, omega_hat, gains


def run(spec: Spec, report: Report, ctx: Context) -> None:
    """Build the paper study into ``report`` (see the module docstring)."""
    import matplotlib.pyplot as plt
    import pandas as pd

    from smo import conditions as cond
    from smo import plots as smo_plots

    body: PaperStudy = spec.body  # type: ignore[assignment]
    th = body.claims
    trajs = {}
    for case in ctx.progress(body.cases, desc="ground truth", unit="case"):
        trajs[case.label] = ctx.trajectory(case.source)

    frames, cond_frames, hist = [], [], {}
    jobs = [(c, obs) for c in body.cases for obs in ("fosmo", "sosmo")]
    for case, obs in ctx.progress(jobs, desc="observers", unit="run"):
        tr = trajs[case.label]
        name = case.fosmo if obs == "fosmo" else case.sosmo
        m, fx_hat, omega_hat, gains = observe_case(tr, name, obs, th, body.init)
        m["case"] = case.label
        m["scenario"] = case.source.label
        frames.append(m)
        hist[(case.label, obs)] = (fx_hat, omega_hat, name)
        b = cond.bounds(tr, x2_hat0=_x2_hat0(tr, str(m["init"].iloc[0])))
        c = cond.check_fosmo(gains, b) if obs == "fosmo" else cond.check_sosmo(gains, b)
        c = c[c["setting"] == 0].drop(columns="setting")
        c.insert(0, "observer", obs)
        c.insert(0, "case", case.label)
        cond_frames.append(c)
        log.info("  %s %s (%s): done", case.label, obs, name)
    metrics = pd.concat(frames, ignore_index=True)
    cols = [c for c in METRIC_COLUMNS if c in metrics.columns]
    metrics = metrics[cols + [c for c in metrics.columns if c not in cols and c != "setting"]]
    conds = pd.concat(cond_frames, ignore_index=True)
    verdicts = claims_mod.evaluate(metrics, th)

    alt = {}
    for init in body.compare_inits:
        rows = []
        for case, obs in ctx.progress(jobs, desc=f"observers, init {init}", unit="run"):
            name = case.fosmo if obs == "fosmo" else case.sosmo
            m, *_ = observe_case(trajs[case.label], name, obs, th, init)
            m["case"] = case.label
            m["scenario"] = case.source.label
            rows.append(m)
        alt[init] = claims_mod.evaluate(pd.concat(rows, ignore_index=True), th)

    # -- report ----------------------------------------------------------------------
    starts = {
        obs: str(metrics.loc[metrics["observer"] == obs, "init"].iloc[0])
        for obs in ("fosmo", "sosmo")
        if (metrics["observer"] == obs).any()
    }
    start_txt = ", ".join(f"{o.upper()} '{i}' ({_INIT_TEXT.get(i, i)})" for o, i in starts.items())
    n_hold = sum(c.holds for c in verdicts)
    report.add_summary(
        f"Paper claims: {n_hold} of {len(verdicts)} hold on our car with the paper's gains "
        f"(observer starts: {start_txt}; section 'The paper's claims, checked'):"
    )
    by_claim: dict[str, list[str]] = {}
    for c in verdicts:
        by_claim.setdefault(c.paper, []).append(f"{c.case} {c.verdict}")
    for paper_text, cases in by_claim.items():
        report.add_summary(f"  {paper_text}: " + "; ".join(cases))
    for init, alt_verdicts in alt.items():
        report.add_summary(
            f"With the observer start '{init}' ({_INIT_TEXT.get(init, init)}): "
            f"{sum(c.holds for c in alt_verdicts)} of {len(alt_verdicts)} claims hold."
        )
    with report.section("The test: vehicle states"):
        first = next(iter(trajs.values()))
        report.text(
            f"{len(trajs)} cases, {first.duration:.1f} s each at dt = {first.dt * 1e3:g} ms; "
            f"the observers measure only the wheel angles φ. Observer starts: {start_txt}"
            + (
                " — each preset's own (`smo-tune presets show NAME` says why; the paper "
                "states a start only for SOSMO, Sec. 4.2)."
                if body.init == "preset"
                else "."
            )
            + " Compare with the paper's Fig. 5."
        )
        report.figure(
            "paper-vehicle-states",
            plots.vehicle_states(trajs, title="Vehicle states (paper Fig. 5)"),
            caption="Steering, longitudinal acceleration, speed and path of each case",
        )
        states = []
        for label, tr in trajs.items():
            states.append(
                {
                    "case": label,
                    "duration_s": tr.duration,
                    "vx_mean_kmh": float(np.mean(tr.vx) * 3.6),
                    "vx_min_kmh": float(np.min(tr.vx) * 3.6),
                    "vx_max_kmh": float(np.max(tr.vx) * 3.6),
                    "steer_max_deg": float(np.degrees(np.max(np.abs(tr.steer))))
                    if tr.steer is not None
                    else float("nan"),
                    **{
                        f"fx_max_abs_{w}_N": float(np.max(np.abs(tr.fx[:, j])))
                        for j, w in enumerate(WHEELS)
                    },
                    **{f"fz_mean_{w}_N": float(np.mean(tr.fz[:, j])) for j, w in enumerate(WHEELS)},
                }
            )
        report.table(
            "paper-cases",
            pd.DataFrame(states),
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
        for label, tr in trajs.items():
            df = tr.to_pandas()
            keep = ["t", "vx", "steer", "ax", "x", "y"] + [f"fz_{w}" for w in WHEELS]
            report.csv(f"paper-vehicle-states-{_slug(label)}", df[[c for c in keep if c in df]])

    fig_no = {
        ("fosmo", "omega"): 6,
        ("fosmo", "fx"): 8,
        ("sosmo", "omega"): 10,
        ("sosmo", "fx"): 12,
    }
    for obs in ("fosmo", "sosmo"):
        with report.section(f"{obs.upper()}: ω and Fx, real vs estimated"):
            for k, case in enumerate(body.cases):
                tr = trajs[case.label]
                fx_hat, omega_hat, name = hist[(case.label, obs)]
                for q, truth, est, ylabel in (
                    ("omega", tr.omega, omega_hat, "ω [rad/s]"),
                    ("fx", tr.fx, fx_hat, "Fx [N]"),
                ):
                    what = "wheel speed ω" if q == "omega" else "longitudinal force Fx"
                    # a 15-inch-wide figure shown at page width: larger type keeps it
                    # readable at the displayed size
                    with plt.rc_context({"font.size": 13}):
                        fig = smo_plots.plot_wheels(
                            tr.t,
                            truth,
                            {f"{obs.upper()} estimate ({name})": est},
                            ylabel=ylabel,
                            title=f"{obs.upper()}, {case.label}: {what}, real vs estimated "
                            f"(as paper Fig. {fig_no[(obs, q)] + k})",
                            zoom=th.chattering_window,
                        )
                    sub = metrics[(metrics["case"] == case.label) & (metrics["observer"] == obs)]
                    note = ""
                    if sub["diverged"].any():
                        t_div = sub["t_diverged"].min() if "t_diverged" in sub else np.nan
                        note = (
                            f"; the estimate diverged on {int(sub['diverged'].sum())} wheels"
                            + (f" from t = {t_div:.2f} s" if np.isfinite(t_div) else "")
                            + " (blank after that)"
                        )
                    report.figure(
                        f"paper-{obs}-{q}-{_slug(case.label)}",
                        fig,
                        caption=f"{obs.upper()} at {case.label}: {what} real vs estimated, "
                        f"four wheels (right: the first {th.chattering_window:g} s){note}",
                    )
                report.csv(
                    f"paper-{obs}-estimates-{_slug(case.label)}",
                    _estimates_frame(tr, fx_hat, omega_hat),
                )

    with report.section("Metrics per observer, speed and wheel"):
        report.text(
            "t_conv: first time the force error stays inside the band (max(50 N, 5 % of "
            "max|Fx|)) for 0.5 s; chattering: RMS of the 10 Hz high-passed force "
            f"estimate from 0.5 s on, and split into [{th.chattering_start:g}, "
            f"{th.chattering_window:g} s] and after "
            "(chatter_early / chatter_late); NRMSE: force RMSE after t_conv as a % of the "
            "wheel's mean normal load."
        )
        shown = [c for c in MD_METRIC_COLUMNS if c in metrics.columns]
        report.table(
            "paper-metrics",
            metrics,
            caption="Metrics [t_conv s, chattering and RMSE N, NRMSE %, rmse_omega rad/s]",
            columns=shown,
            md=metrics.sort_values(["observer", "case"], kind="stable"),
        )

    with report.section("The paper's claims, checked"):
        cf = claims_mod.to_frame(verdicts)
        report.text(
            "Each claim is computed from the metrics above with the thresholds of the study "
            f"file (chattering window [{th.chattering_start:g}, {th.chattering_window:g} s] vs "
            f"after, early/late ratio ≥ "
            f"{th.chattering_ratio_min:g}, NRMSE < {th.nrmse_max:g} %)."
        )
        lines = [f"- **{c.verdict.upper()}** — {c.paper} ({c.case}): {c.detail}" for c in verdicts]
        report.text("\n".join(lines))
        report.csv("paper-claims", cf)

    with report.section("Where our result differs from the paper's, and why"):
        report.text(
            "The paper's convergence conditions (eqs. 13, 19–20, 24–28) evaluated on our "
            "trajectories (smo.conditions); lhs is the gain, rhs the bound it must exceed."
        )
        report.table(
            "paper-conditions",
            conds,
            caption="Convergence conditions per observer and case (CSV: per wheel)",
            md=_conds_summary(conds),
        )
        for init, alt_verdicts in alt.items():
            cmp = claims_mod.to_frame(verdicts)[["claim", "case", "verdict", "value", "unit"]]
            other = claims_mod.to_frame(alt_verdicts)
            cmp[f"verdict ({init})"] = other["verdict"].to_numpy()
            cmp[f"value ({init})"] = other["value"].to_numpy()
            cmp["detail ({init})".replace("{init}", init)] = other["detail"].to_numpy()
            n_alt = sum(c.holds for c in alt_verdicts)
            report.text(
                f"**The start, tested.** The same runs with the start '{init}' "
                f"({_INIT_TEXT.get(init, init)}) for both observers: {n_alt} of "
                f"{len(alt_verdicts)} claims hold, against {n_hold} above."
            )
            report.table(
                f"paper-claims-init-{init}",
                cmp,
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
        diff = claims_mod.differences(verdicts, conds, metrics, alt, first.dt)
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


_INIT_TEXT = {
    "paper": "x̂2(0) = 0, force 0, the paper's Sec. 4.2 start",
    "finite-difference": "x̂2(0) from the first two angle samples, force 0",
    "truth": "x̂2(0) = ω(0) and force estimate = Fx(0)",
}


def _x2_hat0(tr: Trajectory, init: str) -> np.ndarray:
    """The observer's initial velocity estimate for ``init`` (for condition (13))."""
    if init == "truth":
        return tr.omega[0]
    if init == "finite-difference":
        return (tr.phi[1] - tr.phi[0]) / (tr.t[1] - tr.t[0])
    return np.zeros(4)


def _slug(label: str) -> str:
    return (
        "".join(ch if ch.isalnum() else "-" for ch in label.lower()).strip("-").replace("--", "-")
    )


def _estimates_frame(tr: Trajectory, fx_hat: np.ndarray, omega_hat: np.ndarray) -> pd.DataFrame:
    import pandas as pd

    cols = {"t": tr.t}
    for j, w in enumerate(WHEELS):
        cols[f"omega_{w}"] = tr.omega[:, j]
        cols[f"omega_hat_{w}"] = omega_hat[:, j]
        cols[f"fx_{w}"] = tr.fx[:, j]
        cols[f"fx_hat_{w}"] = fx_hat[:, j]
    return pd.DataFrame(cols)


def _conds_summary(conds: pd.DataFrame) -> pd.DataFrame:
    """One row per case × observer × condition: worst wheel, held on how many wheels."""
    rows = []
    for (case, obs, name), g in conds.groupby(["case", "observer", "condition"], sort=False):
        rows.append(
            {
                "case": case,
                "observer": obs,
                "condition": name,
                "text": g["text"].iloc[0],
                "lhs": float(g["lhs"].iloc[0]),
                "rhs (max over wheels)": float(g["rhs"].max()),
                "holds on": f"{int(g['holds'].sum())}/{len(g)} wheels",
            }
        )
    import pandas as pd

    return pd.DataFrame(rows)
