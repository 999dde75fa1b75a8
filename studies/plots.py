"""Study figures from study frames: vehicle states (the paper's Fig. 5), per-wheel
estimates (Figs. 6–13, drawn by ``smo.plots.plot_wheels``), gain heatmaps, robustness
bars and spreads. The Pareto front comes from ``tuning.plots``.

Every function takes DataFrames (or arrays) and returns a
:class:`matplotlib.figure.Figure` built directly, outside pyplot (no backend is chosen,
no global figure state), with axes labelled in units and legends;
:meth:`studies.report.Report.figure` saves it. matplotlib is imported on first use, so
importing :mod:`studies` stays light.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from models.trajectory import WHEELS
from smo.registry import FORM_SUFFIX

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

WHEEL_COLORS = dict(zip(WHEELS, ("tab:blue", "tab:orange", "tab:green", "tab:red"), strict=True))
LINESTYLES = ("-", "--", ":", "-.")


def _figure(figsize: tuple[float, float]) -> Figure:
    """A new constrained-layout figure, not registered with pyplot."""
    from matplotlib.figure import Figure  # lazy: matplotlib

    return Figure(figsize=figsize, layout="constrained")


def vehicle_states(states: Mapping[str, pd.DataFrame], *, title: str = "") -> Figure:
    """Steering, longitudinal acceleration, speed and path of each case (paper Fig. 5).

    Parameters
    ----------
    states : mapping label -> pandas.DataFrame
        Per case the columns ``t`` [s], ``vx`` [m/s] and, where recorded, ``steer``
        [rad], ``ax`` [m/s²] (else the derivative of ``vx``), ``x``, ``y`` [m]. One line
        style per case (solid, dashed, ...), as the paper's Fig. 5 (``—`` 60 km/h,
        ``--`` 80 km/h).
    """
    fig = _figure((10, 6.5))
    axes = fig.subplots(2, 2)
    (a_steer, a_ax), (a_v, a_xy) = axes
    ax_lims: list[tuple[float, float, float]] = []
    for k, (label, df) in enumerate(states.items()):
        kw = dict(ls=LINESTYLES[k % len(LINESTYLES)], color=f"C{k}", lw=1.3, label=label)
        t, vx = df["t"].to_numpy(float), df["vx"].to_numpy(float)
        if "steer" in df:
            a_steer.plot(t, np.degrees(df["steer"].to_numpy(float)), **kw)
        ax = df["ax"].to_numpy(float) if "ax" in df else np.gradient(vx, t)
        a_ax.plot(t, ax, **kw)
        late = t >= t[0] + 0.5  # the start-up settling would dwarf the chicane
        if late.sum() > 2:
            ax_lims.append((np.min(ax[late]), np.max(ax[late]), np.max(np.abs(ax[~late]))))
        a_v.plot(t, vx * 3.6, **kw)
        if "x" in df and "y" in df:
            a_xy.plot(df["x"].to_numpy(float), df["y"].to_numpy(float), **kw)
    a_steer.set(xlabel="time t [s]", ylabel="road-wheel steering angle δ [deg]")
    a_steer.set_title("(a) steering", loc="left")
    a_ax.set(xlabel="time t [s]", ylabel="longitudinal acceleration aₓ [m/s²]")
    a_ax.set_title("(b) longitudinal acceleration", loc="left")
    if ax_lims:
        lo = min(v[0] for v in ax_lims)
        hi = max(v[1] for v in ax_lims)
        pad = max(0.15 * (hi - lo), 0.02)
        if max(v[2] for v in ax_lims) > max(abs(lo), abs(hi)) + pad:
            a_ax.set_ylim(lo - pad, hi + pad)
            a_ax.set_title(
                "(b) longitudinal acceleration (start-up t < 0.5 s off scale)",
                loc="left",
                fontsize=10,
            )
    a_v.set(xlabel="time t [s]", ylabel="speed vₓ [km/h]")
    a_v.set_title("(c) speed", loc="left")
    a_xy.set(xlabel="x [m]", ylabel="y [m]")
    a_xy.set_title("(d) path", loc="left")
    for a in axes.flat:
        a.grid(True, alpha=0.3)
        if a.lines:
            a.legend(fontsize=8)
        else:
            a.text(0.5, 0.5, "not recorded", ha="center", va="center", transform=a.transAxes)
    if title:
        fig.suptitle(title)
    return fig


def wheels_from_frame(
    estimates: pd.DataFrame,
    quantity: str,
    label: str,
    *,
    ylabel: str,
    title: str,
    zoom: float | None = 2.0,
) -> Figure:
    """Real vs estimated ``quantity`` (``"omega"`` or ``"fx"``) on the four wheels, and the
    torque-only estimate dashed where the frame has it (``{quantity}_qs_W``).

    Parameters
    ----------
    estimates : pandas.DataFrame
        Columns ``t`` and per wheel W ``{quantity}_W`` (truth) and ``{quantity}_hat_W``
        (estimate), as :func:`studies.paper.estimates_frame` builds them.
    label : str
        Legend label of the estimate.
    ylabel, title, zoom
        As :func:`smo.plots.plot_wheels`.
    """
    from smo.plots import plot_wheels  # lazy: matplotlib

    truth = estimates[[f"{quantity}_{w}" for w in WHEELS]].to_numpy(float)
    est = estimates[[f"{quantity}_hat_{w}" for w in WHEELS]].to_numpy(float)
    refs = {}
    if all(f"{quantity}_qs_{w}" in estimates for w in WHEELS):  # the torque-only estimate
        qs = estimates[[f"{quantity}_qs_{w}" for w in WHEELS]].to_numpy(float)
        refs["torque-only estimate (Cm − T)/r"] = qs
    return plot_wheels(
        estimates["t"].to_numpy(float),
        truth,
        {label: est},
        ylabel=ylabel,
        title=title,
        zoom=zoom,
        references=refs,
    )


def heatmap(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    *,
    xlabel: str,
    ylabel: str,
    zlabel: str,
    title: str = "",
    marks: Mapping[str, tuple[float, float]] | None = None,
    log_z: bool = False,
    invalid: np.ndarray | None = None,
) -> Figure:
    """A metric over a log-spaced gain grid, with reference presets marked.

    Parameters
    ----------
    x : ndarray, shape (nx,)
    y : ndarray, shape (ny,)
    z : ndarray, shape (ny, nx)
        Metric per grid cell; NaN cells (and ``invalid``) are grey and hatched.
    marks : mapping label -> (x, y), optional
        Points drawn on top (e.g. the paper presets).
    """
    from matplotlib.colors import LogNorm  # lazy: matplotlib

    z = np.asarray(z, dtype=float).copy()
    bad = ~np.isfinite(z)
    if invalid is not None:
        bad |= np.asarray(invalid, dtype=bool)
    zm = np.ma.masked_array(z, mask=bad)
    fig = _figure((6.4, 5))
    ax = fig.subplots()
    ax.set_facecolor("0.85")
    norm = None
    if log_z and np.any(zm.compressed() > 0):
        pos = zm.compressed()[zm.compressed() > 0]
        norm = LogNorm(vmin=pos.min(), vmax=pos.max())
    xe, ye = _log_edges(np.asarray(x, float)), _log_edges(np.asarray(y, float))
    mesh = ax.pcolormesh(xe, ye, zm, shading="flat", cmap="viridis", norm=norm)
    if bad.any():
        from matplotlib.collections import PatchCollection  # lazy: matplotlib
        from matplotlib.patches import Rectangle  # lazy: matplotlib

        cells = [
            Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j])
            for j, i in zip(*np.nonzero(bad), strict=True)
        ]
        ax.add_collection(
            PatchCollection(cells, facecolor="0.85", edgecolor="0.55", hatch="xx", lw=0)
        )
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(xlabel=xlabel, ylabel=ylabel)
    cb = fig.colorbar(mesh, ax=ax)
    cb.set_label(zlabel)
    handles: list[Any] = []
    if marks:
        for k, (label, (mx, my)) in enumerate(marks.items()):
            handles += ax.plot(
                mx,
                my,
                marker="*^sDvP"[k % 6],
                ms=13,
                color=("white", "tab:red", "tab:orange", "tab:cyan", "magenta", "yellow")[k % 6],
                mec="black",
                ls="none",
                label=label,
            )
    if bad.any():
        from matplotlib.patches import Patch  # lazy: matplotlib

        handles.append(Patch(facecolor="0.85", hatch="xx", label="not converged / diverged"))
    if handles:  # below the map, outside it: it hid the cells of its upper left corner
        fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=2)
    if title:
        ax.set_title(title)
    return fig


#: figures at or above this are tuning's stand-in for undefined or diverged (BIG = 1e6)
OFF_CHART = 1.0e6


def _positive(v: Any) -> bool:
    """Whether ``v`` holds a finite value > 0 (a log axis needs one)."""
    a = np.asarray(v, dtype=float)
    return bool(np.any(np.isfinite(a) & (a > 0)))


def _log_edges(c: np.ndarray) -> np.ndarray:
    """Cell edges of log-spaced centres ``c`` (geometric midpoints, ends mirrored)."""
    if c.size == 1:
        return np.array([c[0] / 1.5, c[0] * 1.5])
    mid = np.sqrt(c[:-1] * c[1:])
    return np.concatenate([[c[0] ** 2 / mid[0]], mid, [c[-1] ** 2 / mid[-1]]])


def spreads(
    df: pd.DataFrame,
    *,
    group: str,
    hue: str,
    value: str,
    ylabel: str,
    title: str = "",
    log_y: bool = False,
) -> Figure:
    """Box plots of ``value`` per ``group`` (x) and ``hue`` (colour): median, IQR box,
    5–95 % whiskers, so a reader sees spreads, not single numbers.

    Parameters
    ----------
    df : pandas.DataFrame
        Long frame with columns ``group``, ``hue`` and ``value``.
    """
    groups = list(dict.fromkeys(df[group]))
    same = group == hue  # one box per group, coloured by group
    hues = groups if same else list(dict.fromkeys(df[hue]))
    width = 0.6 if same else 0.8 / max(len(hues), 1)
    fig = _figure(
        (min(15.0, max(6.4, 1.6 + (1.0 if same else 0.5 * len(hues)) * len(groups))), 4.6)
    )
    ax = fig.subplots()
    for k, h in enumerate(hues):
        data, pos = [], []
        for i, g in enumerate(groups):
            if same and g != h:
                continue
            v = df.loc[(df[group] == g) & (df[hue] == h), value].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if v.size:
                data.append(v)
                pos.append(i if same else i - 0.4 + width * (k + 0.5))
            else:
                ax.text(
                    i if same else i - 0.4 + width * (k + 0.5),
                    0.03,
                    "no value\n(diverged or\nundefined)",
                    transform=ax.get_xaxis_transform(),
                    ha="center",
                    fontsize=7,
                    color=f"C{k}",
                )
        if not data:
            continue
        bp = ax.boxplot(
            data,
            positions=pos,
            widths=width * 0.9,
            whis=(5, 95),
            patch_artist=True,
            showfliers=False,
            manage_ticks=False,
        )
        for b in bp["boxes"]:
            b.set(facecolor=f"C{k}", alpha=0.6)
        for m in bp["medians"]:
            m.set(color="black")
        if not same:
            ax.plot([], [], color=f"C{k}", lw=8, alpha=0.6, label=str(h))
    ax.set_xticks(range(len(groups)), [str(g) for g in groups], rotation=20, ha="right")
    ax.set_xlim(-0.6, len(groups) - 0.4)
    ax.set_ylabel(ylabel)
    if log_y and _positive(df[value]):  # an all-undefined metric has no log axis
        ax.set_yscale("log")
    ax.grid(True, axis="y", alpha=0.3)
    if not same:
        ax.legend(fontsize=8, title=hue, title_fontsize=8)
    ax.set_title(title or f"{ylabel.split(' [')[0]}: median, IQR box, 5–95 % whiskers", fontsize=10)
    return fig


def bars(
    df: pd.DataFrame,
    *,
    group: str,
    hue: str,
    value: str,
    ylabel: str,
    title: str = "",
    log_y: bool = False,
    missing: Sequence[tuple[str, str]] = (),
) -> Figure:
    """Grouped bars of one number per (``group``, ``hue``); ``missing`` pairs get an ``×``
    (not converged / diverged) instead of a bar."""
    groups = list(dict.fromkeys(df[group]))
    hues = list(dict.fromkeys(df[hue]))
    width = 0.8 / max(len(hues), 1)
    fig = _figure((min(15.0, max(6.4, 1.6 + 0.22 * len(hues) * len(groups))), 4.8))
    ax = fig.subplots()
    miss = set(missing)
    for k, h in enumerate(hues):
        xs, ys, xm = [], [], []
        for i, g in enumerate(groups):
            x = i - 0.4 + width * (k + 0.5)
            row = df[(df[group] == g) & (df[hue] == h)]
            v = float(row[value].iloc[0]) if len(row) else float("nan")
            if (g, h) in miss or not np.isfinite(v):
                xm.append(x)
            else:
                xs.append(x)
                ys.append(v)
        ax.bar(xs, ys, width=width * 0.9, color=f"C{k}", label=str(h))
        if xm:
            ax.plot(
                xm,
                [0] * len(xm),
                "x",
                color=f"C{k}",
                ms=9,
                mew=2,
                transform=ax.get_xaxis_transform(),
                clip_on=False,
            )
    ax.set_xticks(range(len(groups)), [str(g) for g in groups], rotation=20, ha="right")
    ax.set_ylabel(ylabel)
    if log_y and _positive(df[value]):  # an all-undefined metric has no log axis
        ax.set_yscale("log")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(
        fontsize=8,
        title=hue + "\n(× = diverged)",
        title_fontsize=8,
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
    )
    if title:
        ax.set_title(title)
    return fig


#: one colour and marker per tuned estimator on the front figures, keyed by
#: :attr:`smo.registry.Estimator.name` (every registered one: ``tests/test_registry.py``)
ESTIMATOR_STYLE: dict[str, tuple[str, str]] = {
    "fosmo": ("tab:blue", "o"),
    "fosmo-implicit": ("tab:cyan", "s"),
    "sosmo": ("tab:red", "^"),
    "sosmo-implicit": ("tab:orange", "v"),
    "sosmo-adaptive": ("tab:purple", "P"),
    "sosmo-adaptive-implicit": ("tab:pink", "p"),
    "fosmo-adaptive": ("tab:brown", "X"),
    "kalman": ("tab:green", "D"),
    # the feedforward form: its plain twin's colour, another marker, a dashed front
    "fosmo-ff": ("tab:blue", "h"),
    "fosmo-implicit-ff": ("tab:cyan", "d"),
    "sosmo-ff": ("tab:red", "<"),
    "sosmo-implicit-ff": ("tab:orange", ">"),
    "sosmo-adaptive-ff": ("tab:purple", "*"),
    "sosmo-adaptive-implicit-ff": ("tab:pink", "H"),
    "fosmo-adaptive-ff": ("tab:brown", "8"),
    "kalman-ff": ("tab:green", "d"),
}


def fronts(
    panels: Mapping[str, Mapping[str, pd.DataFrame]],
    *,
    knees: Mapping[str, Mapping[str, tuple[float, float, bool]]] | None = None,
    notes: Mapping[str, str] | None = None,
    infeasible: Mapping[str, Mapping[str, pd.DataFrame]] | None = None,
    references: Mapping[str, Mapping[str, tuple[float, float, float]]] | None = None,
    title: str = "",
    objectives: tuple[str, str] = ("t_settle", "chattering"),
    units: tuple[str, str] = ("s", "N"),
) -> Figure:
    """The Pareto fronts of several estimators on shared axes, one panel per suite.

    Parameters
    ----------
    panels : ``{panel title: {estimator: front}}``, each front with ``t_settle`` [s] and
        ``chattering`` [N] (drawn as a staircase: the attainment curve), e.g. the
        training fronts and the same points' test figures.
    knees : ``{panel title: {estimator: (t_settle, chattering, feasible)}}``, marked with
        a star (hollow where the knee breaks the constraints in that panel).
    notes : ``{estimator: text}`` for the legend, e.g. ``"no feasible gain set"``.
    infeasible : ``{panel title: {estimator: points}}``: for an estimator with no
        feasible point there, its best infeasible trials (non-dominated, constraints
        ignored), drawn hollow and dotted so the reader sees where it stands.
    references : ``{panel title: {name: (x, y, nrmse_force)}}``: estimates with no gains
        (the torque-only estimate), each one black cross with its figures in the legend;
        an x of 0 is drawn at 1 ms on a log axis.
    objectives, units : the two front columns (x, y) and their units: ``t_settle`` [s]
        and ``chattering`` [N] (driving), ``nrmse_force`` [%] and ``fast_rms`` [N] under
        slip control (:mod:`tuning.regime`).
    """
    ox, oy = objectives
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter  # lazy: matplotlib

    from smo.plots import legend_columns  # lazy: matplotlib

    fig = _figure((13.0, 6.6))
    # a row of panels over a row of legend holders: each panel's legend below it, outside
    # (it never hides a point), the panels of one height whatever their legends' lengths
    grid = fig.add_gridspec(2, len(panels), height_ratios=(1.0, 1e-3))
    axes = [fig.add_subplot(grid[0, i]) for i in range(len(panels))]
    notes = notes or {}
    for ax, (name, fr) in zip(axes, panels.items(), strict=True):
        xs: list[float] = []
        ys: list[float] = []
        for est, f in fr.items():
            color, marker = ESTIMATOR_STYLE.get(est, ("0.3", "o"))
            label = est.upper()
            if est in notes:
                label += f" ({notes[est]})"
            elif f is None or not len(f):
                label += " (no point feasible here)"
            if f is not None and len(f):
                f = f.sort_values(ox)
                x, y = f[ox].to_numpy(float), f[oy].to_numpy(float)
                ls = "--" if est.endswith(FORM_SUFFIX["feedforward"]) else "-"
                ax.step(
                    x, np.minimum.accumulate(y), where="post", color=color, lw=1.2, alpha=0.8, ls=ls
                )
                label += f", {len(f)} point" + ("s" if len(f) > 1 else "")
                ax.plot(x, y, marker=marker, ms=6, ls="none", color=color, label=label, zorder=3)
                xs += list(x)
                ys += list(y)
            else:
                bad = (infeasible or {}).get(name, {}).get(est)
                if bad is not None and len(bad):
                    bad = bad.sort_values(ox)
                    x, y = bad[ox].to_numpy(float), bad[oy].to_numpy(float)
                    label += "; hollow: its best infeasible trials"
                    ax.step(x, np.minimum.accumulate(y), where="post", color=color, lw=1, ls=":")
                    ax.plot(
                        x, y, marker=marker, ms=6, mfc="none", ls="none", color=color, label=label
                    )
                    xs += list(x)
                    ys += list(y)
                else:
                    ax.plot([], [], color=color, marker=marker, ls="none", label=label)
            k = (knees or {}).get(name, {}).get(est)
            # a knee whose figure is tuning's BIG stand-in (diverged: the worst value) is
            # off the chart; its table row says "diverged"
            if k is not None and all(np.isfinite(v) and v < OFF_CHART for v in k[:2]):
                face = color if k[2] else "none"
                ax.plot(k[0], k[1], marker="*", ms=16, mfc=face, mec=color, mew=1.5, ls="none")
                ax.plot(k[0], k[1], marker="*", ms=16, mfc="none", mec="k", mew=0.6, ls="none")
                xs.append(k[0])
                ys.append(k[1])
        for ref, (t, c, nr) in (references or {}).get(name, {}).items():
            if np.isfinite(t) and np.isfinite(c) and t < OFF_CHART and c < OFF_CHART:
                lab = f"{ref}: {ox} {t:.3g} {units[0]}, {oy} {c:.3g} {units[1]}"
                lab += "" if ox == "nrmse_force" else f", nrmse {nr:.3g} %"
                ax.plot(max(t, 1e-3), c, marker="X", ms=11, color="k", ls="none", label=lab)
                xs.append(max(t, 1e-3))
                ys.append(c)
        for axis, v in ((ax.xaxis, xs), (ax.yaxis, ys)):
            v = [q for q in v if q > 0]
            if v and max(v) / min(v) > 20:  # log only where the range asks for it
                (ax.set_xscale if axis is ax.xaxis else ax.set_yscale)("log")
                axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))  # 0.2, 0.5, 1, 2
                axis.set_major_formatter(ScalarFormatter())
                axis.set_minor_formatter(NullFormatter())  # no crowded 3x10^-1 labels
        ax.set_xlabel(f"{ox} [{units[0]}] (worst case)")
        ax.set_ylabel(f"{oy} [{units[1]}] (worst case)")
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
    for i, ax in enumerate(axes):
        holder = fig.add_subplot(grid[1, i], label=f"legend {i}")
        holder.axis("off")
        handles, labels = ax.get_legend_handles_labels()
        holder.legend(
            handles,
            labels,
            loc="upper center",
            ncol=legend_columns(labels, 13.0 * 72 / len(axes), most=3, size=8),
            fontsize=8,
            title="estimator (★ knee; hollow: infeasible here)",
            title_fontsize=8,
        )
    if title:
        fig.suptitle(title)
    return fig
