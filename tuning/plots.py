"""The Pareto-front plot: tuned front, all trials, paper presets, random-sweep baseline.

:func:`pareto_figure` builds a :class:`matplotlib.figure.Figure` directly (no pyplot, no
backend chosen for the caller); :func:`plot_pareto` writes it atomically.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.fileio import atomic_path

from .objective import BIG
from .pareto import front as pareto_front
from .regime import DEFAULT_REGIME, REGIMES, Regime

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure


def pareto_figure(
    trials: pd.DataFrame,
    *,
    baseline: pd.DataFrame | None = None,
    picks: Mapping[str, int] | None = None,
    title: str = "",
    hv: Mapping[str, Any] | None = None,
    regime: Regime = REGIMES[DEFAULT_REGIME],
    reference: pd.DataFrame | None = None,
) -> Figure:
    """Settling time against chattering for a study (the objectives, metrics v3; under
    the slip regime nrmse_force against the error's fast part, :mod:`tuning.regime`).

    Parameters
    ----------
    trials : DataFrame -- completed trials (objectives, ``feasible``, ``preset``).
    baseline : DataFrame, optional -- random-sweep rows (objectives and ``feasible``).
    picks : ``{"fastest"|"smoothest"|"knee": row in the trials' front}``, optional.
    title : str -- the figure title, wrapped (default: a generic one).
    hv : output of :func:`tuning.pareto.compare_hypervolume`, shown in the legend.
    regime : what the front trades (its two objectives are the axes).
    reference : DataFrame, optional -- one row of the torque-only estimate's aggregates on
        the same cases (:func:`tuning.objective.quasi_static_estimator`): a black cross,
        the point an observer must beat, its figures in the legend (off the axes when
        undefined there, e.g. a chattering the quiet samples do not define).
    """
    # heavy; only when a figure is drawn
    from matplotlib.figure import Figure  # lazy: matplotlib

    x, y = regime.objectives
    fig = Figure(figsize=(10.5, 5.8), layout="constrained")
    ax = fig.add_subplot()
    feas = trials[trials["feasible"].astype(bool)]
    infeas = trials[~trials["feasible"].astype(bool)]
    if baseline is not None and len(baseline):
        bfeas = baseline[baseline["feasible"].astype(bool)]
        ax.scatter(
            bfeas[x],
            bfeas[y],
            s=6,
            c="0.75",
            marker=".",
            lw=0,
            label=f"random sweep, feasible ({len(bfeas)} of {len(baseline)})",
        )
        bf = pareto_front(baseline, regime.objectives)
        if len(bf):
            ax.step(
                bf[x],
                bf[y],
                where="post",
                color="0.35",
                ls="--",
                lw=1.2,
                label="random-sweep front" + _hv_label(hv, "hv_baseline"),
            )
    if len(infeas):
        shown = infeas[(infeas[x] < 1e5) & (infeas[y] < 1e5)]
        ax.scatter(
            shown[x],
            shown[y],
            s=8,
            c="tab:red",
            marker="x",
            lw=0.6,
            alpha=0.35,
            label=f"trials violating a constraint ({len(infeas)}"
            + (";\nnever settled: at the run length)" if x == "t_settle" else ")"),
        )
    ax.scatter(
        feas[x],
        feas[y],
        s=10,
        c="tab:blue",
        alpha=0.35,
        lw=0,
        label=f"feasible trials ({len(feas)})",
    )
    fr = pareto_front(trials, regime.objectives)
    if len(fr):
        ax.step(
            fr[x],
            fr[y],
            where="post",
            color="tab:blue",
            lw=1.8,
            label=f"tuned Pareto front ({len(fr)} points)" + _hv_label(hv, "hv_search"),
        )
        ax.scatter(fr[x], fr[y], s=22, c="tab:blue", edgecolor="k", lw=0.5, zorder=3)
    for kind, marker in zip((*regime.picks, "knee"), (">", "v", "D"), strict=True):
        if picks and kind in picks and len(fr):
            r = fr.iloc[picks[kind]]
            ax.scatter(
                [r[x]],
                [r[y]],
                s=90,
                marker=marker,
                facecolor="gold",
                edgecolor="k",
                zorder=5,
                label=f"exported: {kind}",
            )
    ref = np.full(2, np.nan)  # the torque-only estimate's point, where both are defined
    if reference is not None and len(reference):
        r = reference.iloc[0]
        ref = np.array([float(r[x]), float(r[y])])
        lab = f"torque-only estimate (Cm − T)/r̂: {x} {ref[0]:.3g}, {y} {ref[1]:.3g}"
        if np.isfinite(ref).all() and (ref < BIG).all():
            ax.scatter([ref[0]], [ref[1]], s=110, marker="X", c="k", zorder=6, label=lab)
        else:
            ref[:] = np.nan
    presets = trials[trials["preset"].astype(str) != ""] if "preset" in trials else trials[:0]
    presets = presets.drop_duplicates("preset")  # one per preset, not one per search seed
    on_scale = presets[presets[y] < BIG]
    ax.set_xlabel(AXIS_LABELS[x])
    ax.set_ylabel(AXIS_LABELS[y])
    # axes from the feasible points and the presets, not from the infeasible cloud
    vals = [feas[y].to_numpy(float), on_scale[y].to_numpy(float), ref[1:]]
    if baseline is not None and len(baseline):
        vals.append(baseline.loc[baseline["feasible"].astype(bool), y].to_numpy(float))
    v = np.concatenate(vals)
    v = v[np.isfinite(v) & (v > 0) & (v < 1e5)]
    if v.size:
        log = v.max() / v.min() > 30
        if log:
            ax.set_yscale("log")
            ax.set_ylim(v.min() / 1.6, v.max() * 1.6)
        else:
            pad = 0.08 * (v.max() - v.min() or v.max())
            ax.set_ylim(max(0.0, v.min() - pad), v.max() + pad)
    # the x range: every trial's where x is bounded by the run (t_settle), else the
    # feasible points' (a broken trial's nrmse of 2000 % would squeeze the front to a line)
    xsrc = trials if x == "t_settle" else feas
    xs = np.append(xsrc[x].to_numpy(float), ref[0])
    if x != "t_settle" and baseline is not None and len(baseline):
        xs = np.append(xs, baseline.loc[baseline["feasible"].astype(bool), x].to_numpy(float))
    xs = xs[np.isfinite(xs) & (xs < BIG)]
    if xs.size:
        ax.set_xlim(0.0, xs.max() * 1.03)
    # paper presets last, so that those off the scale (diverged) sit on the top edge
    top = ax.get_ylim()[1]
    n_off = 0
    for i, (_, r) in enumerate(presets.iterrows()):
        ok = bool(r["feasible"])
        off = not (r[y] < top)
        n_off += off  # off-scale markers share a spot: shrink each next one to keep all seen
        why = "" if ok else (" (diverged: off scale)" if off else " (infeasible)")
        color = f"C{(i + 2) % 10}"
        ax.scatter(
            [r[x]],
            [top if off else r[y]],
            s=max(40, 220 - 70 * (n_off - 1)) if off else 140,
            marker="^" if off else "*",
            zorder=6,
            facecolor=color if ok else "white",
            edgecolor="k" if ok else color,
            lw=1.2,
            clip_on=False,
            label=f"{r.get('preset_label') or r['preset']}{why}",
        )
    ax.set_ylim(top=top)
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.12)
    # over the figure (the axes and its legend), wrapped: a study's title is ~140 characters
    fig.suptitle(textwrap.fill(title or f"Pareto front: {x} vs {y}", 100))
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    return fig


#: axis label of each objective (max over wheels and scenarios, metrics v3)
AXIS_LABELS: dict[str, str] = {
    "t_settle": "settling time t_settle, max over wheels and scenarios [s]",
    "chattering": "chattering (force error above 10 Hz), max over wheels and scenarios [N]",
    "nrmse_force": "force error nrmse_force, max over wheels and scenarios [% of the force scale]",
    "fast_rms": "fast part of the force error (1 − H, 10 Hz), max over wheels and scenarios [N]",
}


def plot_pareto(
    trials: pd.DataFrame,
    path: str | Path,
    *,
    baseline: pd.DataFrame | None = None,
    picks: Mapping[str, int] | None = None,
    title: str = "",
    hv: Mapping[str, Any] | None = None,
    regime: Regime = REGIMES[DEFAULT_REGIME],
    reference: pd.DataFrame | None = None,
) -> Path:
    """:func:`pareto_figure` written atomically to ``path`` (PNG at 130 dpi); returns it."""
    fig = pareto_figure(
        trials,
        baseline=baseline,
        picks=picks,
        title=title,
        hv=hv,
        regime=regime,
        reference=reference,
    )
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130)
    return path


def _hv_label(hv: Mapping[str, Any] | None, key: str) -> str:
    if not hv or hv.get(key) is None:
        return ""
    return f", HV {hv[key]:.3f}"


#: the panels of :func:`generalisation_figure`: (metric, axis label)
GAP_PANELS: tuple[tuple[str, str], ...] = (
    ("t_settle", "t_settle [s]"),
    ("chattering", "chattering [N]"),
    ("nrmse_force", "nrmse_force [%]"),
)


def generalisation_figure(
    gap: pd.DataFrame,
    *,
    picks: Mapping[str, int] | None = None,
    nrmse_limit: float | None = None,
    title: str = "",
    ratio: float = 1.5,
) -> Figure:
    """Train against test for every point of the Pareto front: the generalisation gap.

    One panel per metric of :data:`GAP_PANELS`, each point a front setting at
    ``(train, test)``; the diagonal is "as on the training suite", the dashed line
    ``test = ratio * train`` (``t_settle`` only) the 1.5x target. Points whose test
    figures break a constraint are drawn hollow in red.

    Parameters
    ----------
    gap : DataFrame -- one row per front point, columns ``{m}_train``, ``{m}_test`` and
        ``feasible_test`` (:func:`tuning.tune.generalisation_frame`).
    picks : ``{"fastest"|"smoothest"|"knee": row of gap}``, optional, labelled.
    nrmse_limit : the constraint [%], drawn on the NRMSE panel.
    """
    from matplotlib.figure import Figure  # lazy: matplotlib

    fig = Figure(figsize=(13.5, 5.0), layout="constrained")
    axes = fig.subplots(1, len(GAP_PANELS))
    ok = gap["feasible_test"].to_numpy(bool) if len(gap) else np.zeros(0, bool)
    for ax, (m, label) in zip(axes, GAP_PANELS):
        x = np.minimum(gap[f"{m}_train"].to_numpy(float), BIG)
        y = np.minimum(gap[f"{m}_test"].to_numpy(float), BIG)
        ax.scatter(x[ok], y[ok], s=22, c="C0", label=f"generalises ({ok.sum()})")
        ax.scatter(
            x[~ok],
            y[~ok],
            s=26,
            facecolors="none",
            edgecolors="C3",
            label=f"breaks a constraint on test ({(~ok).sum()})",
        )
        finite = np.r_[x, y][np.r_[x, y] < BIG]
        hi = float(finite.max()) * 1.08 if finite.size else 1.0
        lo = 0.0
        ax.plot([lo, hi], [lo, hi], color="0.4", lw=0.8, label="test = train")
        if m == "t_settle":
            ax.plot(
                [lo, hi],
                [lo, ratio * hi],
                "--",
                color="0.4",
                lw=0.8,
                label=f"test = {ratio:g} x train",
            )
        if m == "nrmse_force" and nrmse_limit is not None:
            ax.axhline(nrmse_limit, color="C3", lw=0.8, ls=":", label=f"limit {nrmse_limit:g} %")
            ax.axvline(nrmse_limit, color="C3", lw=0.8, ls=":")
        by_row: dict[int, list[str]] = {}
        for kind, i in (picks or {}).items():  # one label per point ("fastest, knee")
            by_row.setdefault(int(i), []).append(kind)
        for i, kinds in by_row.items():
            if 0 <= i < len(gap) and x[i] < BIG and y[i] < BIG:
                ax.annotate(
                    ", ".join(kinds),
                    (x[i], y[i]),
                    textcoords="offset points",
                    xytext=(5, 4),
                    fontsize=8,
                )
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, max(hi, ratio * hi if m == "t_settle" else hi))
        ax.set_xlabel(f"{label}, training suite")
        ax.set_ylabel(f"{label}, test suite")
        ax.grid(True, alpha=0.3)
    entries: dict[str, Any] = {}  # one legend for the panels, below them: it hides no point
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(lab, h)
    fig.legend(
        list(entries.values()),
        list(entries),
        loc="outside lower center",
        ncol=len(entries),
        fontsize=8,
    )
    fig.suptitle(title or "Generalisation: every front point on the training and the test suite")
    return fig


def plot_generalisation(gap: pd.DataFrame, path: str | Path, **kwargs: Any) -> Path:
    """:func:`generalisation_figure` written atomically to ``path`` (PNG, 130 dpi)."""
    fig = generalisation_figure(gap, **kwargs)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130)
    return path
