"""``kind = "robustness"``: presets under sensor, road, model and scenario changes.

One thing changes at a time against the baseline (the base scenario, ideal angle sensor,
exact wheel model):

* encoders (``models.encoder.encoder(name)``: quantisation, e.g. a 48-tooth ABS ring),
* white noise on the measured angle (``models.encoder.Encoder(noise_std=...)``),
* road surfaces (``simulate(..., surface=name)``),
* model mismatch (``smo.observe(mismatch=...)``: the observer's r and J as factors),
* harder scenarios (``brake``, ``accelerate``, ``mu-step``).

Every preset (the paper's, plus the knee presets of a Pareto study when ``tuned_from``
is set) runs on every condition; results per condition × preset × wheel go to CSV and are
summarised (t_conv max, chattering mean, NRMSE max over wheels) in tables and bar charts.
A gain heatmap (e.g. α × β for SOSMO) shows where the presets sit, and a Monte Carlo set
of vehicle variants from the batched simulator gives spreads (median, IQR, 5–95 %).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import InputError

from . import plots
from .spec import Source

if TYPE_CHECKING:
    import pandas as pd

    from .report import Report
    from .runner import Context
    from .spec import Heatmap, RobustnessStudy, Spec

log = logging.getLogger("studies")

SUMMARY = ("t_conv", "chattering", "nrmse_force")
UNITS = {"t_conv": "s", "chattering": "N", "nrmse_force": "% of mean Fz"}
LABELS = {
    "t_conv": "convergence time t_conv, max over wheels [s]",
    "chattering": "chattering, mean over wheels [N]",
    "nrmse_force": "force NRMSE, max over wheels [% of mean Fz]",
}


def stack_gains(gain_list: list[Any]) -> Any:
    """One gains object holding several presets' settings as rows ``(B, 4)``."""
    from smo import FOSMOGains, SOSMOGains

    kinds = {g.kind for g in gain_list}
    if len(kinds) != 1:
        raise ValueError("stack_gains needs gains of one observer")
    cls = FOSMOGains if kinds == {"fosmo"} else SOSMOGains
    rows = [g.broadcast(1) for g in gain_list]
    return cls(**{k: np.concatenate([r[k] for r in rows], axis=0) for k in cls.fields})


def observe_presets(
    traj: Any,
    presets: dict[str, Any],
    *,
    encoder: Any = None,
    mismatch: dict[str, float] | None = None,
) -> pd.DataFrame:
    """Metrics of every preset on one trajectory, each from its own ``init``.

    One ``smo.observe`` call per observer and start (the presets of a group are stacked
    as gain settings).

    Returns
    -------
    pandas.DataFrame
        ``smo.observe`` metrics rows (preset × wheel) with a ``preset`` column.
    """
    import pandas as pd

    import smo

    out = []
    groups: dict[tuple[str, str], list[str]] = {}
    for n, p in presets.items():  # one call per observer and start (each preset's own)
        groups.setdefault((p.observer, getattr(p, "init", "paper")), []).append(n)
    for (_, init), names in groups.items():
        gains = stack_gains([presets[n].gains_for(traj) for n in names])
        res = smo.observe(traj, gains, encoder=encoder, mismatch=mismatch, init=init)
        m = res.metrics.copy()
        m["preset"] = [names[int(s)] for s in m["setting"]]
        m["init"] = init
        out.append(m)
    order = {n: i for i, n in enumerate(presets)}
    df = pd.concat(out, ignore_index=True)
    return df.sort_values(
        ["preset", "wheel"], key=lambda c: c.map(order) if c.name == "preset" else c, kind="stable"
    ).reset_index(drop=True)


def summarise(m: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per ``by`` group: t_conv max, chattering mean, nrmse_force max over wheels, and the
    number of wheels that never converged or diverged (undefined metrics stay NaN)."""
    g = m.groupby(by, sort=False)
    s = g.agg(
        t_conv=("t_conv", "max"),
        chattering=("chattering", "mean"),
        nrmse_force=("nrmse_force", lambda x: x.max() if x.notna().all() else np.nan),
        n_unconverged=("converged", lambda x: int((~x.astype(bool)).sum())),
        n_diverged=("diverged", lambda x: int(x.astype(bool).sum())),
    ).reset_index()
    return s


def load_presets(body: RobustnessStudy, ctx: Context, quick: bool) -> dict[str, Any]:
    """The paper presets and (with ``tuned_from``) the knee preset of each observer."""
    from smo import presets as presets_mod

    out = {n: presets_mod.load(n) for n in body.presets}
    if body.tuned_from:
        from . import pareto
        from . import spec as spec_mod

        pspec = spec_mod.load(body.tuned_from, quick=quick)
        if pspec.kind != "pareto":
            raise InputError(
                f"[presets] tuned_from: expected a pareto study, got {body.tuned_from!r} "
                f"({pspec.kind})"
            )
        pb = pspec.body
        srcs = [Source.of(s, dt=pb.dt, t_end=pb.t_end) for s in pb.scenarios]
        trajs = {src.label: ctx.trajectory(src) for src in srcs}
        for obs in pb.observers:
            res = pareto.tune_observer(pspec, pb, obs, trajs, ctx)
            knee = res.presets.get("knee")
            if knee is not None and knee.is_file():
                p = presets_mod.load(knee)
                out[p.name] = p
    return out


def conditions(body: RobustnessStudy) -> list[dict[str, Any]]:
    """The condition list: ``{group, label, source, encoder, mismatch}``."""
    from models.encoder import Encoder, encoder

    base = Source.of(body.scenario, dt=body.dt, t_end=body.t_end)
    out = [
        dict(
            group="baseline",
            label=f"{base.label}, ideal sensor",
            source=base,
            encoder=None,
            mismatch=None,
        )
    ]
    for name in body.encoders:
        out.append(
            dict(group="encoder", label=name, source=base, encoder=encoder(name), mismatch=None)
        )
    for sd in body.angle_noise:
        out.append(
            dict(
                group="angle noise",
                label=f"noise {sd:g} rad",
                source=base,
                encoder=Encoder(noise_std=sd, seed=0),
                mismatch=None,
            )
        )
    for s in body.surfaces:
        src = Source.of(body.scenario, dt=body.dt, t_end=body.t_end, surface=s)
        out.append(dict(group="road", label=f"road {s}", source=src, encoder=None, mismatch=None))
    for m in body.mismatch:
        out.append(
            dict(
                group="model mismatch",
                label=m.label,
                source=base,
                encoder=None,
                mismatch={"radius": m.radius, "inertia": m.inertia},
            )
        )
    for sc in body.scenarios:
        out.append(
            dict(
                group="scenario",
                label=Source.of(sc).label,
                source=Source.of(sc, dt=body.dt, t_end=body.t_end),
                encoder=None,
                mismatch=None,
            )
        )
    return out


def heatmap_grid(hm: Heatmap, traj: Any) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """Run the log-spaced ``hm.x`` × ``hm.y`` grid in one ``smo.observe`` call.

    Returns
    -------
    x : ndarray, shape (nx,)
    y : ndarray, shape (ny,)
    frame : pandas.DataFrame
        One row per grid cell (``x``, ``y`` values, the summary metrics).
    """
    import smo

    nx, ny = hm.n
    x = np.geomspace(*hm.x_range, nx)
    y = np.geomspace(*hm.y_range, ny)
    X, Y = np.meshgrid(x, y)  # (ny, nx), row-major: setting = iy * nx + ix
    cls = smo.FOSMOGains if hm.observer == "fosmo" else smo.SOSMOGains
    fields: dict[str, Any] = {}
    init = "paper"
    if hm.fixed_from:
        from smo import presets as presets_mod

        p = presets_mod.load(hm.fixed_from)
        if p.observer != hm.observer:
            raise InputError(
                f"heatmap fixed_from: {hm.fixed_from!r} is a {p.observer} preset, the map is "
                f"{hm.observer}"
            )
        g = p.gains_for(traj).broadcast(1)
        fields.update({k: float(np.mean(v)) for k, v in g.items()})
        init = getattr(p, "init", "paper")
    fields.update(hm.fixed)
    fields[hm.x] = X.ravel()[:, None]
    fields[hm.y] = Y.ravel()[:, None]
    missing = [f for f in cls.fields if f not in fields]
    if missing:
        raise InputError(
            f"heatmap of {hm.observer}: set {', '.join(missing)} in 'fixed' (gains are "
            f"{', '.join(cls.fields)}; x = {hm.x!r}, y = {hm.y!r})"
        )
    unknown = [f for f in fields if f not in cls.fields]
    if unknown:
        raise InputError(
            f"heatmap of {hm.observer}: unknown gain {unknown[0]!r}; valid: {', '.join(cls.fields)}"
        )
    res = smo.observe(traj, cls(**fields), init=init)
    s = summarise(res.metrics, ["setting"])
    s[hm.x] = X.ravel()[s["setting"].to_numpy()]
    s[hm.y] = Y.ravel()[s["setting"].to_numpy()]
    for k, v in fields.items():
        if k not in (hm.x, hm.y):
            s[k] = float(v)
    return x, y, s


def run(spec: Spec, report: Report, ctx: Context) -> None:
    """Build the robustness study into ``report`` (see the module docstring)."""
    import pandas as pd

    body: RobustnessStudy = spec.body  # type: ignore[assignment]
    presets = load_presets(body, ctx, spec.quick)
    names = list(presets)
    report.text(
        "Presets: "
        + ", ".join(f"`{n}` ({presets[n].observer.upper()})" for n in names)
        + ". Summaries per condition: t_conv max over wheels [s] (the run length when a "
        "wheel never converges), chattering mean over wheels [N], force NRMSE max over "
        "wheels [% of mean Fz]; '—' where undefined (a wheel diverged)."
    )
    # -- one thing at a time ---------------------------------------------------------
    rows = []
    for c in ctx.progress(conditions(body), desc="conditions", unit="condition"):
        tr = ctx.trajectory(c["source"])
        m = observe_presets(tr, presets, encoder=c["encoder"], mismatch=c["mismatch"])
        m.insert(0, "condition", c["label"])
        m.insert(0, "group", c["group"])
        rows.append(m)
        log.info("  condition %s: done", c["label"])
    per_wheel = pd.concat(rows, ignore_index=True)
    summ = summarise(per_wheel, ["group", "condition", "preset"])
    with report.section("One change at a time"):
        report.csv("robustness-conditions-per-wheel", per_wheel)
        report.table(
            "robustness-conditions",
            summ,
            caption="Each preset under each condition (t_conv s, chattering N, NRMSE %)",
        )
        fd = [n for n, p in presets.items() if getattr(p, "init", "paper") == "finite-difference"]
        if fd:
            notes = []
            for c in conditions(body):
                if c["encoder"] is None:
                    continue
                tr = ctx.trajectory(c["source"])
                y = c["encoder"].apply(tr).phi
                err = np.abs((y[1] - y[0]) / (tr.t[1] - tr.t[0]) - tr.omega[0])
                notes.append(f"{c['label']}: up to {float(err.max()):.3g} rad/s")
            if notes:
                report.text(
                    f"Presets that start from a finite difference ({', '.join(fd)}) take "
                    "x̂2(0) from the first two measured angles; its error |x̂2(0) − ω(0)| "
                    "(eq. 13 asks for less than λ1) with each sensor: "
                    + "; ".join(notes)
                    + ". A coarse or noisy sensor spoils that start."
                )
        miss = [(r.condition, r.preset) for r in summ.itertuples() if r.n_diverged > 0]
        for metric in SUMMARY:
            report.figure(
                f"robustness-{metric.replace('_', '-')}",
                plots.bars(
                    summ,
                    group="condition",
                    hue="preset",
                    value=metric,
                    ylabel=LABELS[metric],
                    log_y=metric != "t_conv",
                    missing=miss,
                    title=f"{LABELS[metric].split(',')[0]} per condition",
                ),
                caption=f"{LABELS[metric]} per condition and preset (× = undefined: diverged)",
            )
        base = summ[summ["group"] == "baseline"].set_index("preset")
        for n in names:
            if n not in base.index:
                continue
            b = base.loc[n]
            others = summ[(summ["preset"] == n) & (summ["group"] != "baseline")]
            div = others[others["n_diverged"] > 0]["condition"].tolist()
            unc = others[(others["n_unconverged"] > 0) & (others["n_diverged"] == 0)][
                "condition"
            ].tolist()
            if b["n_diverged"] > 0:
                bits = ["diverges already in the baseline"]
            elif b["n_unconverged"] > 0:
                bits = ["does not converge in the baseline"]
            else:
                bits = [f"baseline t_conv {b['t_conv']:.3g} s, chattering {b['chattering']:.3g} N"]
            if div:
                bits.append("diverges under " + ", ".join(div))
            if unc:
                bits.append("does not converge under " + ", ".join(unc))
            if not div and not unc and not (b["n_diverged"] or b["n_unconverged"]):
                bits.append(
                    f"converges under every condition (t_conv up to {others['t_conv'].max():.3g} s)"
                )
            report.add_summary(f"`{n}`: " + "; ".join(bits) + ".")

    # -- why the harder scenarios fail: SOSMO's beta against the perturbation -------
    sos = [n for n in names if presets[n].observer == "sosmo"]
    if sos:
        from smo import conditions as cond

        rows = []
        for c in conditions(body):
            if c["group"] not in ("baseline", "scenario", "road"):
                continue
            tr = ctx.trajectory(c["source"])
            b = cond.bounds(tr)
            for n in sos:
                beta = float(np.mean(presets[n].gains_for(tr).broadcast(1)["beta"]))
                rows.append(
                    {
                        "condition": c["label"],
                        "fx_max_abs_N": float(np.max(b.x3_max)),
                        "phi_max_rad_s2": float(np.max(b.phi_max)),
                        "preset": n,
                        "beta_rad_s2": beta,
                        "beta_covers_phi": bool(beta > np.max(b.phi_max)),
                    }
                )
        bf = pd.DataFrame(rows)
        with report.section("Why the harder scenarios are hard for SOSMO"):
            report.text(
                "SOSMO keeps its sliding mode only while β exceeds the perturbation "
                "|Φ| = |f̂ − f − U·Fx + μ| ≈ r·|Fx|/J (eqs. 24, 27; `smo.conditions.bounds`). "
                "Braking and accelerating hard need several times the β that the chicane "
                "needs; where β does not cover max|Φ| the estimate saturates at β/|U| and "
                "the lane may run away."
            )
            report.table(
                "robustness-beta-vs-perturbation",
                bf,
                caption="SOSMO presets: β against the largest perturbation per "
                "condition (Fx N, Φ and β rad/s²)",
            )

    # -- heatmaps --------------------------------------------------------------------
    for hm in body.heatmaps:
        tr = ctx.trajectory(Source.of(hm.scenario, dt=body.dt, t_end=body.t_end))
        log.info("heatmap %s: %s x %s, %d x %d settings", hm.observer, hm.x, hm.y, *hm.n)
        x, y, s = heatmap_grid(hm, tr)
        marks = {}
        other = [
            f
            for f in s.columns
            if f in ("alpha", "beta", "tau", "lambda1", "lambda2", "lambda3")
            and f not in (hm.x, hm.y)
        ]
        fixed_txt = ", ".join(f"{k} = {float(s[k].iloc[0]):.3g}" for k in other)
        for n, p in presets.items():
            if p.observer != hm.observer:
                continue
            g = p.gains_for(tr).broadcast(1)
            rest = ", ".join(f"{k} = {float(np.mean(g[k])):.3g}" for k in other)
            label = n + (f" ({rest})" if rest and rest != fixed_txt else "")
            marks[label] = (float(np.mean(g[hm.x])), float(np.mean(g[hm.y])))
        stem = f"robustness-heatmap-{hm.observer}-{hm.x}-{hm.y}"
        with report.section(
            f"{hm.observer.upper()} gain map: {hm.x} × {hm.y} on {Source.of(hm.scenario).label}"
        ):
            src = f" from {hm.fixed_from}" if hm.fixed_from else ""
            report.text(
                f"{hm.n[0]} × {hm.n[1]} log-spaced settings ({fixed_txt} fixed{src}), all four "
                "wheels each; hatched cells: a wheel never converged or diverged. A preset "
                "whose other gains differ from the map's says so in the legend."
            )
            report.csv(stem, s)
            for metric in hm.metrics:
                if metric not in s.columns:
                    raise InputError(f"heatmap metric {metric!r}; valid: {', '.join(SUMMARY)}")
                z = s[metric].to_numpy(float).reshape(hm.n[1], hm.n[0])
                bad = (s["n_unconverged"].to_numpy() > 0).reshape(hm.n[1], hm.n[0])
                report.figure(
                    f"{stem}-{metric.replace('_', '-')}",
                    plots.heatmap(
                        x,
                        y,
                        np.where(bad, np.nan, z),
                        xlabel=_gain_label(hm.x),
                        ylabel=_gain_label(hm.y),
                        zlabel=LABELS[metric],
                        title=f"{hm.observer.upper()} on {Source.of(hm.scenario).label}: "
                        f"{LABELS[metric].split(',')[0]}",
                        marks=marks,
                        log_z=metric != "t_conv",
                        invalid=bad,
                    ),
                    caption=f"{hm.observer.upper()} {hm.x} × {hm.y}: {LABELS[metric]}",
                )

    # -- Monte Carlo -----------------------------------------------------------------
    mc = body.montecarlo
    if mc is not None:
        from models.rollout import simulate_batch

        rng = np.random.default_rng(mc.seed)
        variants = pd.DataFrame(
            {k: rng.uniform(lo, hi, mc.n) for k, (lo, hi) in mc.variations.items()}
        )
        log.info(
            "Monte Carlo: %d variants of %s (%s) through the batched simulator",
            mc.n,
            mc.scenario,
            ", ".join(mc.variations),
        )
        trajs = simulate_batch(mc.scenario, variants, dt=body.dt, progress=not ctx.quiet)
        rows = []
        for i, tr in enumerate(ctx.progress(trajs, desc="Monte Carlo", unit="variant")):
            if body.t_end is not None:
                tr = tr.slice(0, int((tr.t <= tr.t[0] + body.t_end).sum()))
            m = observe_presets(tr, presets)
            m.insert(0, "variant", i)
            rows.append(m)
        mcw = pd.concat(rows, ignore_index=True)
        ms = summarise(mcw, ["variant", "preset"]).merge(
            variants.reset_index(names="variant"), on="variant"
        )
        spread = _spreads(ms, names)
        with report.section(f"Monte Carlo over {mc.n} vehicle variants ({mc.scenario})"):
            rng_txt = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in mc.variations.items())
            report.text(
                f"Uniform draws (seed {mc.seed}): {rng_txt} (mass kg, mu -, speed m/s), "
                "simulated at once by `models.simulate_batch`; each preset on each variant."
            )
            report.csv("robustness-montecarlo-variants", variants.reset_index(names="variant"))
            report.csv("robustness-montecarlo-per-wheel", mcw)
            report.csv("robustness-montecarlo", ms)
            report.table(
                "robustness-montecarlo-spreads",
                spread,
                caption="Spread over the variants: median, interquartile range and 5–95 % "
                "(t_conv s, chattering N, NRMSE %); converged / diverged: share of variants",
            )
            for metric in SUMMARY:
                report.figure(
                    f"robustness-montecarlo-{metric.replace('_', '-')}",
                    plots.spreads(
                        ms,
                        group="preset",
                        hue="preset",
                        value=metric,
                        ylabel=LABELS[metric],
                        log_y=metric != "t_conv",
                    ),
                    caption=f"Monte Carlo spread of {LABELS[metric]} per preset "
                    "(box: IQR, line: median, whiskers: 5–95 %)",
                )


def _spreads(ms: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    import pandas as pd

    rows = []
    for n in names:
        sub = ms[ms["preset"] == n]
        row: dict[str, Any] = {
            "preset": n,
            "variants": len(sub),
            "converged": float((sub["n_unconverged"] == 0).mean()),
            "diverged": float((sub["n_diverged"] > 0).mean()),
        }
        for metric in SUMMARY:
            v = sub[metric].to_numpy(float)
            v = v[np.isfinite(v)]
            q = np.percentile(v, [5, 25, 50, 75, 95]) if v.size else [np.nan] * 5
            row[f"{metric}_median"] = q[2]
            row[f"{metric}_iqr"] = f"{q[1]:.3g}–{q[3]:.3g}" if v.size else "—"
            row[f"{metric}_p5_p95"] = f"{q[0]:.3g}–{q[4]:.3g}" if v.size else "—"
        rows.append(row)
    return pd.DataFrame(rows)


def _gain_label(name: str) -> str:
    return {
        "alpha": "α [rad^½/s]",
        "beta": "β [rad/s²]",
        "tau": "τ [s]",
        "lambda1": "λ1 [rad/s]",
        "lambda2": "λ2 [rad/s²]",
        "lambda3": "λ3 [N/s]",
    }.get(name, name)
