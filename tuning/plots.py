"""The Pareto-front plot: tuned front, all trials, paper presets, random-sweep baseline."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from models.fileio import atomic_path

from .objective import OBJECTIVES
from .pareto import front as pareto_front


def plot_pareto(
    trials,
    path: str | Path,
    *,
    baseline=None,
    picks: Mapping[str, int] | None = None,
    title: str = "",
    hv: Mapping[str, Any] | None = None,
) -> Path:
    """Convergence time against chattering for a study, written atomically to ``path``.

    Parameters
    ----------
    trials : DataFrame -- completed trials (objectives, ``feasible``, ``preset``).
    baseline : DataFrame, optional -- random-sweep rows (objectives and ``feasible``).
    picks : ``{"fastest"|"smoothest"|"knee": row in the trials' front}``, optional.
    hv : output of :func:`tuning.pareto.compare_hypervolume`, shown in the legend.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y = OBJECTIVES
    fig, ax = plt.subplots(figsize=(8.0, 5.6), constrained_layout=True)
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
        bf = pareto_front(baseline)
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
            label=f"trials violating a constraint ({len(infeas)})",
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
    fr = pareto_front(trials)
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
    for kind, marker in (("fastest", ">"), ("smoothest", "v"), ("knee", "D")):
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
    presets = trials[trials["preset"].astype(str) != ""] if "preset" in trials else trials[:0]
    for i, (_, r) in enumerate(presets.iterrows()):
        ok = bool(r["feasible"])
        ax.scatter(
            [r[x]],
            [r[y]],
            s=140,
            marker="*",
            zorder=6,
            facecolor=f"C{(i + 2) % 10}" if ok else "white",
            edgecolor=f"C{(i + 2) % 10}" if not ok else "k",
            lw=1.2,
            label=f"{r['preset']}" + ("" if ok else " (infeasible)"),
        )
    ax.set_xlabel("convergence time t_conv, max over wheels and scenarios [s]")
    ax.set_ylabel("chattering, mean over wheels and scenarios [N]")
    vals = np.r_[feas[y].to_numpy(float), presets[y].to_numpy(float)]
    vals = vals[np.isfinite(vals) & (vals > 0) & (vals < 1e5)]
    if vals.size and vals.max() / max(vals.min(), 1e-12) > 30:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or "Pareto front: convergence time vs chattering")
    ax.legend(fontsize=7.5, loc="upper right", framealpha=0.9)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130)
    plt.close(fig)
    return path


def _hv_label(hv: Mapping[str, Any] | None, key: str) -> str:
    if not hv or hv.get(key) is None:
        return ""
    return f", HV {hv[key]:.3f}"
