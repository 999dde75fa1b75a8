"""``kind = "robustness"``: presets under sensor, road, model and scenario changes.

One thing changes at a time against the baseline (the base scenario, ideal angle sensor,
exact wheel model):

* encoders (``models.encoder.encoder(name)``: quantisation, e.g. a 48-tooth ABS ring),
* white noise on the measured angle (``models.encoder.Encoder(noise_std=...)``),
* road surfaces (``simulate(..., surface=name)``),
* model mismatch (``smo.observe(mismatch=...)``: the observer's r and J as factors),
* harder scenarios (``brake``, ``accelerate``, ``mu-step``);

and, with a ``[torque]`` table, what the torque class (``models.torque``) costs each
estimator over a test suite (:mod:`studies.torque_cost`).

Every preset (the paper's, plus the knee presets of a Pareto study when ``tuned_from``
is set) runs on every condition from one start (``init``, default
``smo.DEFAULT_COMPARISON_INIT``; ``"preset"``: each preset's own), with the zero
estimator (F̂ ≡ 0, ``smo.metrics.evaluate``) scored beside them; results per condition ×
preset × wheel go to CSV and are summarised with the v3 metrics (t_settle, chattering and
nrmse_force, each the max over wheels) in tables and bar charts. Condition (24) β >
max|Φ| is computed for every SOSMO preset on every trajectory. A gain heatmap (e.g. α ×
β for SOSMO) shows where the presets sit, and a Monte Carlo set of vehicle variants from
the batched simulator gives spreads (median, IQR, 5–95 %).

:func:`compute` runs everything into :class:`RobustnessFrames`;
:func:`studies.robustness_report.write` turns the
frames into the report's prose, CSV and PNG.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from models.encoder import Encoder, encoder
from models.errors import InputError
from models.trajectory import Trajectory
from smo import Mismatch, SOSMOGains, observe, registry
from smo import conditions as cond
from smo import presets as presets_mod
from smo.gains import Gains
from smo.metrics import evaluate as evaluate_estimate
from smo.presets import Preset
from smo.quasi_static import quasi_static
from smo.runs import run_presets

from . import torque_cost
from .claims import BASELINES, QS_LABEL, ZERO_LABEL
from .schema import Heatmap, MonteCarlo, RobustnessStudy, Source, Spec

if TYPE_CHECKING:
    import pandas as pd

    from .context import Context

log = logging.getLogger("studies")

SUMMARY = ("t_settle", "chattering", "nrmse_force")
GAIN_LABELS = {
    "alpha": "α [rad^½/s]",
    "beta": "β [rad/s²]",
    "tau": "τ [s]",
    "lambda1": "λ1 [rad/s]",
    "lambda2": "λ2 [rad/s²]",
    "lambda3": "λ3 [N/s]",
}


@dataclasses.dataclass(frozen=True)
class Condition:
    """One change against the baseline: its group, label, ground truth and sensor/model."""

    group: str
    label: str
    source: Source
    encoder: Encoder | None = None
    mismatch: Mismatch | None = None


@dataclasses.dataclass
class HeatmapFrames:
    """One gain map: the grid axes, one row per cell, and where the presets sit."""

    heatmap: Heatmap
    x: np.ndarray
    y: np.ndarray
    cells: pd.DataFrame
    marks: dict[str, tuple[float, float]]
    fixed_text: str


@dataclasses.dataclass
class MonteCarloFrames:
    """The vehicle variants, every preset's metrics on each, and their spreads."""

    montecarlo: MonteCarlo
    variants: pd.DataFrame
    per_wheel: pd.DataFrame
    summary: pd.DataFrame
    spreads: pd.DataFrame


@dataclasses.dataclass
class RobustnessFrames:
    """The robustness study's results, one frame per table or figure of the report.

    Attributes
    ----------
    presets : dict of str to Preset
        The presets run, by name, in report order.
    per_wheel : pandas.DataFrame
        ``group, condition, preset, init`` and the ``smo.observe`` metrics: one row per
        condition x preset x wheel.
    summary : pandas.DataFrame
        :func:`summarise` of ``per_wheel`` per group, condition and preset.
    init : str
        The start of every preset (``"preset"``: each preset's own).
    start_errors : pandas.DataFrame
        Per start and sensor condition: ``init, condition`` and ``error_max`` [rad/s], the
        largest |x̂2(0) − ω(0)| of the starts that estimate it from the angle.
    beta : pandas.DataFrame or None
        Condition (24) of every SOSMO preset per condition (``smo.conditions.beta_table``).
    heatmaps : list of HeatmapFrames
    montecarlo : MonteCarloFrames or None
    torque : pandas.DataFrame or None
        The ``[torque]`` part (:mod:`studies.torque_cost`): one row per suite x estimator
        x torque class x case x wheel; None without it.
    torque_classes : tuple of str
        Its torque classes, in order.
    """

    presets: dict[str, Preset]
    per_wheel: pd.DataFrame
    summary: pd.DataFrame
    init: str
    start_errors: pd.DataFrame
    beta: pd.DataFrame | None
    heatmaps: list[HeatmapFrames]
    montecarlo: MonteCarloFrames | None
    torque: pd.DataFrame | None = None
    torque_classes: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------
# computation
# ---------------------------------------------------------------------------------------
def observe_presets(
    traj: Trajectory,
    presets: dict[str, Preset],
    *,
    encoder: Any = None,
    mismatch: Mismatch | None = None,
    init: str = "preset",
    zero: bool = True,
) -> pd.DataFrame:
    """Metrics of every preset on one trajectory from ``init`` (``"preset"``: each its own),
    then the zero estimator's and the torque-only estimate's.

    :func:`smo.runs.run_presets`: ``preset, init`` and the ``smo.observe`` metrics, one
    row per preset × wheel; with ``zero``, four rows ``preset = "zero estimator"``
    (:func:`zero_rows`: F̂ ≡ 0 does not depend on the sensor or the model) and four
    rows ``preset = "torque-only estimate"`` (:func:`quasi_static_rows`: no sensor,
    the observer's radius from ``mismatch``).
    """
    import pandas as pd  # lazy: startup

    m = run_presets(
        traj,
        presets.values(),
        encoder=encoder,
        mismatch=mismatch,
        init=None if init == "preset" else init,
    ).metrics
    if not zero:
        return m
    return pd.concat([m, zero_rows(traj), quasi_static_rows(traj, mismatch)], ignore_index=True)


def zero_rows(traj: Trajectory) -> pd.DataFrame:
    """The zero estimator (F̂ ≡ 0) on ``traj``, ``smo.metrics.evaluate``: four rows with
    ``preset = "zero estimator"`` and an empty ``init``."""
    m = evaluate_estimate(traj, np.zeros_like(traj.fx, dtype=float))
    m.insert(0, "init", "")
    m.insert(0, "preset", ZERO_LABEL)
    return m


def quasi_static_rows(traj: Trajectory, mismatch: Mismatch | None = None) -> pd.DataFrame:
    """The torque-only estimate (Cm − T)/r̂ (:mod:`smo.quasi_static`) on ``traj``,
    ``smo.metrics.evaluate``: four rows with ``preset = "torque-only estimate"``."""
    m = evaluate_estimate(traj, quasi_static(traj, mismatch=mismatch))
    m.insert(0, "init", "")
    m.insert(0, "preset", QS_LABEL)
    return m


def summarise(m: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per ``by`` group, each the max over the wheels (the worst wheel): t_settle,
    chattering, nrmse_force (NaN when a wheel's is undefined), and the number of wheels
    that did not settle or diverged."""

    def worst(x: pd.Series) -> float:
        return float(x.max()) if x.notna().all() else np.nan

    g = m.groupby(by, sort=False)
    s = g.agg(
        t_settle=("t_settle", "max"),
        chattering=("chattering", worst),
        nrmse_force=("nrmse_force", worst),
        n_unsettled=("settled", lambda x: int((~x.astype(bool)).sum())),
        n_diverged=("diverged", lambda x: int(x.astype(bool).sum())),
    ).reset_index()
    return s


def load_presets(body: RobustnessStudy, ctx: Context) -> dict[str, Preset]:
    """The paper presets and (with ``tuned_from``) the knee preset of each estimator of
    that pareto study (observer x scheme, the Kalman baseline included), which the runner
    tuned before this part (:func:`studies.runner.build_dependencies`)."""
    out = {n: presets_mod.load(n) for n in body.presets}
    if body.tuned_from is not None:
        out.update(ctx.tuned_presets(body.tuned_from.digest, body.tuned_from.name))
    return out


def conditions(body: RobustnessStudy) -> list[Condition]:
    """The baseline, then one condition per encoder, noise level, road, mismatch and
    scenario of the study."""
    base = Source.of(body.scenario, dt=body.dt, t_end=body.t_end)
    out = [Condition("baseline", f"{base.label}, ideal sensor", base)]
    out += [Condition("encoder", name, base, encoder=encoder(name)) for name in body.encoders]
    out += [
        Condition("angle noise", f"noise {sd:g} rad", base, encoder=Encoder(noise_std=sd, seed=0))
        for sd in body.angle_noise
    ]
    out += [
        Condition(
            "road", f"road {s}", Source.of(body.scenario, dt=body.dt, t_end=body.t_end, surface=s)
        )
        for s in body.surfaces
    ]
    out += [
        Condition("model mismatch", label, base, mismatch=m) for label, m in body.mismatch.items()
    ]
    out += [
        Condition("scenario", Source.of(sc).label, Source.of(sc, dt=body.dt, t_end=body.t_end))
        for sc in body.scenarios
    ]
    return out


def run_conditions(
    conds: list[Condition], presets: dict[str, Preset], ctx: Context, init: str = "preset"
) -> pd.DataFrame:
    """Every preset under every condition from ``init``, and the zero estimator:
    ``group, condition`` + :func:`observe_presets`."""
    import pandas as pd  # lazy: startup

    rows = []
    for c in ctx.progress(conds, desc="conditions", unit="condition"):
        tr = ctx.trajectory(c.source)
        m = observe_presets(tr, presets, encoder=c.encoder, mismatch=c.mismatch, init=init)
        m.insert(0, "condition", c.label)
        m.insert(0, "group", c.group)
        rows.append(m)
        log.info("  condition %s: done", c.label)
    return pd.concat(rows, ignore_index=True)


def start_errors(
    conds: list[Condition], presets: dict[str, Preset], ctx: Context, init: str = "preset"
) -> pd.DataFrame:
    """The largest error |x̂2(0) − ω(0)| [rad/s] of each start that estimates the speed
    from the measured angle (``"finite-difference"``, ``"ls-slope"``), per sensor
    condition (``smo.conditions.start_speed`` on the encoder's angles). The starts are
    ``init``, or with ``"preset"`` the presets' own; empty when none of them does."""
    import pandas as pd  # lazy: startup

    used = [init] if init != "preset" else sorted({p.init for p in presets.values()})
    starts = [s for s in used if s in ("finite-difference", "ls-slope")]
    rows = []
    for start in starts:
        for c in conds:
            if c.encoder is None:
                continue
            tr = ctx.trajectory(c.source)
            meas = c.encoder.apply(tr)
            err = np.abs(cond.start_speed(meas, start) - tr.omega[0])
            rows.append({"init": start, "condition": c.label, "error_max": float(err.max())})
    return pd.DataFrame(rows, columns=["init", "condition", "error_max"])


def beta_against_perturbation(
    conds: list[Condition], presets: dict[str, Preset], ctx: Context
) -> pd.DataFrame | None:
    """Condition (24) β > max|Φ| of every SOSMO preset (``smo.conditions.beta_table``) on the
    baseline, road and scenario conditions (the ones with their own ground truth); None
    without SOSMO presets."""
    if not any(registry.KINDS[p.observer] is SOSMOGains for p in presets.values()):
        return None
    trajs = {
        c.label: ctx.trajectory(c.source)
        for c in conds
        if c.group in ("baseline", "scenario", "road")
    }
    return cond.beta_table(presets, trajs).rename(columns={"case": "condition"})


def heatmap_gains(hm: Heatmap, traj: Trajectory) -> tuple[Gains, str, dict]:
    """The gains of a map's log-spaced grid, the start, and every gain's value (the two
    axes as ``(nx * ny, 1)`` columns, row-major: setting = iy * nx + ix)."""
    nx, ny = hm.n
    X, Y = np.meshgrid(np.geomspace(*hm.x_range, nx), np.geomspace(*hm.y_range, ny))
    cls = registry.KINDS[hm.observer]
    fields: dict[str, Any] = {}
    init = "paper"
    if hm.fixed_from:
        p = presets_mod.load(hm.fixed_from)
        if p.observer != hm.observer:
            raise InputError(
                f"heatmap fixed_from: {hm.fixed_from!r} is a {p.observer} preset, the map is "
                f"{hm.observer}"
            )
        g = p.gains_for(traj).broadcast(1)
        fields.update({k: float(np.mean(v)) for k, v in g.items()})
        init = p.init
    fields.update(hm.fixed)
    fields[hm.x] = X.ravel()[:, None]
    fields[hm.y] = Y.ravel()[:, None]
    missing = [f for f in cls.fields if f not in fields and f not in cls.optional]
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
    return cls(**fields), init, fields


def heatmap_grid(
    hm: Heatmap, traj: Trajectory, init: str = "preset"
) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """Run the log-spaced ``hm.x`` × ``hm.y`` grid in one ``smo.observe`` call, from
    ``init`` (``"preset"``: the ``fixed_from`` preset's, else ``"paper"``).

    Returns
    -------
    x : ndarray, shape (nx,)
    y : ndarray, shape (ny,)
    frame : pandas.DataFrame
        One row per grid cell (``x``, ``y`` values, the summary metrics).
    """
    for metric in hm.metrics:
        if metric not in SUMMARY:
            raise InputError(f"heatmap metric {metric!r}; valid: {', '.join(SUMMARY)}")
    gains, own, fields = heatmap_gains(hm, traj)
    res = observe(traj, gains, init=own if init == "preset" else init)
    s = summarise(res.metrics, ["setting"])
    setting = s["setting"].to_numpy()
    s[hm.x] = fields[hm.x][setting, 0]
    s[hm.y] = fields[hm.y][setting, 0]
    for k, v in fields.items():
        if k not in (hm.x, hm.y):
            s[k] = float(v)
    return np.geomspace(*hm.x_range, hm.n[0]), np.geomspace(*hm.y_range, hm.n[1]), s


def heatmap_frames(
    hm: Heatmap, presets: dict[str, Preset], traj: Trajectory, init: str = "preset"
) -> HeatmapFrames:
    """:func:`heatmap_grid` plus the presets of the map's observer as marks; a preset whose
    other gains differ from the map's says so in its label."""
    x, y, s = heatmap_grid(hm, traj, init)
    other = [f for f in s.columns if f in GAIN_LABELS and f not in (hm.x, hm.y)]
    fixed_txt = ", ".join(f"{k} = {float(s[k].iloc[0]):.3g}" for k in other)
    marks = {}
    for n, p in presets.items():
        if p.observer != hm.observer:
            continue
        g = p.gains_for(traj).broadcast(1)
        rest = ", ".join(f"{k} = {float(np.mean(g[k])):.3g}" for k in other)
        label = n + (f" ({rest})" if rest and rest != fixed_txt else "")
        marks[label] = (float(np.mean(g[hm.x])), float(np.mean(g[hm.y])))
    return HeatmapFrames(hm, x, y, s, marks, fixed_txt)


def montecarlo(
    mc: MonteCarlo, body: RobustnessStudy, presets: dict[str, Preset], ctx: Context
) -> MonteCarloFrames:
    """Uniform vehicle variants (seeded) through ``models.simulate_batch``; every preset on
    every variant, summarised per variant and spread over the variants."""
    import pandas as pd  # lazy: startup

    from models.rollout import simulate_batch  # lazy: mujoco

    rng = np.random.default_rng(mc.seed)
    variants = pd.DataFrame({k: rng.uniform(lo, hi, mc.n) for k, (lo, hi) in mc.variations.items()})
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
        m = observe_presets(tr, presets, init=body.init)
        m.insert(0, "variant", i)
        rows.append(m)
    per_wheel = pd.concat(rows, ignore_index=True)
    variants = variants.reset_index(names="variant")
    summary = summarise(per_wheel, ["variant", "preset"]).merge(variants, on="variant")
    names = [*presets, *BASELINES]
    return MonteCarloFrames(mc, variants, per_wheel, summary, spreads(summary, names))


def spreads(ms: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    """Per preset over the variants: the shares that settled / diverged, and per metric
    the median, the interquartile range and the 5–95 % range (as text)."""
    import pandas as pd  # lazy: startup

    rows = []
    for n in names:
        sub = ms[ms["preset"] == n]
        row: dict[str, Any] = {
            "preset": n,
            "variants": len(sub),
            "settled": float((sub["n_unsettled"] == 0).mean()),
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


def compute(spec: Spec, ctx: Context) -> RobustnessFrames:
    """Run the robustness study: conditions, β check, gain maps, Monte Carlo."""
    body = spec.body
    assert isinstance(body, RobustnessStudy)
    ctx.wait_for_kernels()  # tuning (tuned_from) and the gain maps run the kernel
    presets = load_presets(body, ctx)
    conds = conditions(body)
    per_wheel = run_conditions(conds, presets, ctx, body.init)
    heatmaps = []
    for hm in body.heatmaps:
        log.info("heatmap %s: %s x %s, %d x %d settings", hm.observer, hm.x, hm.y, *hm.n)
        tr = ctx.trajectory(Source.of(hm.scenario, dt=body.dt, t_end=body.t_end))
        heatmaps.append(heatmap_frames(hm, presets, tr, body.init))
    mc = body.montecarlo
    return RobustnessFrames(
        presets=presets,
        per_wheel=per_wheel,
        summary=summarise(per_wheel, ["group", "condition", "preset"]),
        init=body.init,
        start_errors=start_errors(conds, presets, ctx, body.init),
        beta=beta_against_perturbation(conds, presets, ctx),
        heatmaps=heatmaps,
        montecarlo=None if mc is None else montecarlo(mc, body, presets, ctx),
        torque=None if body.torque is None else torque_cost.compute(body.torque, body.init, ctx),
        torque_classes=() if body.torque is None else body.torque.classes,
    )
