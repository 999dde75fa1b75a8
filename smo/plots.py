"""Real vs estimated wheel signals in the manner of the paper's Figs. 6–13.

One figure per signal: the four wheels as a 2×2 grid (FL, FR / RL, RR, the paper's
layout), each wheel with a wide panel over the whole run and a narrow zoom on the start
(default the first 2 s, where the paper points out the chattering). Truth is a thick
black line, each estimate a thin coloured one. The functions take plain arrays so any
part (CLI, studies) can reuse them; files are written atomically. Figures are built as
:class:`matplotlib.figure.Figure` objects, outside pyplot: no backend is chosen and no
global figure state is touched.

The signals are dense (12 000 samples over a panel a few hundred pixels wide), so each is
drawn as a :class:`ColumnLine`: at draw time it keeps, per pixel column, the first, last,
lowest and highest sample (:func:`column_extrema`, the "M4" reduction), which rasterises
like the full line (it differs only in the anti-aliasing at the edges of a stroke) at a
fraction of the cost. The panels sit on a fixed grid whose margins come from the measured
sizes of the texts (:func:`_layout`): one measure of each, where constrained layout
measures every artist on each of its passes (it took half the time of a figure).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, overload

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.textpath import text_to_path
from scipy.signal import butter, sosfiltfilt

from models.errors import InputError
from models.fileio import atomic_path
from models.trajectory import WHEELS

__all__ = [
    "plot_wheels",
    "plot_result",
    "Level",
    "legend_columns",
    "write_png",
    "column_extrema",
    "ColumnLine",
]

_WHEEL_NAMES = {"FL": "front left", "FR": "front right", "RL": "rear left", "RR": "rear right"}


class Level(NamedTuple):
    """A constant per wheel drawn across every panel of :func:`plot_wheels` (a bound, a
    threshold): one horizontal line per wheel, one legend entry (none if ``label`` is
    empty). Its values count in the y range of the panels; a NaN is not drawn."""

    label: str
    value: Any  #: shape (4,), per wheel FL, FR, RL, RR, in the y axis' unit; NaN: none
    style: Mapping[str, Any]  #: Line2D properties, e.g. ``{"ls": "--", "color": "0.4"}``


def column_extrema(px: np.ndarray, y: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Indices of the samples a line needs at pixel resolution (the M4 reduction).

    The samples are grouped into runs of one pixel column ``floor(px)`` and one kind
    (finite or NaN); columns left of ``lo`` or right of ``hi`` count as one column each.
    Of every finite run the first, last, lowest and highest sample are kept, of a NaN run
    (a gap) its first and last. The polyline through the kept samples covers the same
    range in every column and joins neighbouring columns by the same segments, so it
    rasterises like the full line.

    Parameters
    ----------
    px : ndarray, shape (N,)
        Sample positions in display pixels, non-decreasing.
    y : ndarray, shape (N,)
        Sample values (NaN: a gap).
    lo, hi : float
        Pixel range of the axes.

    Returns
    -------
    ndarray of int, shape (M,)
        Increasing indices into ``y``, ``M <= N``; the first and the last sample included.
    """
    n = y.size
    if n < 5:
        return np.arange(n)
    col = np.clip(np.floor(px), np.floor(lo) - 1, np.floor(hi) + 1)
    nan = np.isnan(y)
    cut = np.flatnonzero((col[1:] != col[:-1]) | (nan[1:] != nan[:-1])) + 1
    first = np.concatenate(([0], cut))
    last = np.concatenate((cut - 1, [n - 1]))
    run = np.repeat(np.arange(first.size), np.diff(np.concatenate((first, [n]))))
    order = np.lexsort((np.where(nan, 0.0, y), run))  # by run, then by value
    keep = np.zeros(n, dtype=bool)
    keep[first] = keep[last] = True
    keep[order[first]] = keep[order[last]] = True  # each run's lowest and highest
    return np.flatnonzero(keep)


class ColumnLine(Line2D):
    """A :class:`~matplotlib.lines.Line2D` over increasing x that draws only the samples
    :func:`column_extrema` keeps at the renderer's resolution, recomputed from the full
    data at each draw (a changed view, size or dpi stays exact). The data limits come
    from the full data (the kept samples have the same extremes anyway); after a draw
    ``get_data()`` returns the samples drawn."""

    def __init__(self, x: np.ndarray, y: np.ndarray, **kw: Any) -> None:
        super().__init__(x, y, **kw)
        self._full = (np.asarray(x, dtype=float), np.asarray(y, dtype=float))

    def draw(self, renderer: Any) -> None:
        if self.axes is not None:
            x, y = self._full
            box = self.axes.bbox
            px = self.get_transform().transform(np.column_stack((x, np.zeros_like(x))))[:, 0]
            keep = column_extrema(px, y, box.x0, box.x1)
            self.set_data(x[keep], y[keep])
        super().draw(renderer)


def _line(ax: Any, x: np.ndarray, y: np.ndarray, **kw: Any) -> Line2D:
    """``ax.plot(x, y, **kw)`` as one :class:`ColumnLine`."""
    line = ColumnLine(x, y, **kw)
    ax.add_line(line)
    ax.autoscale_view()
    return line


@overload
def plot_wheels(
    t: np.ndarray,
    truth: np.ndarray | None,
    estimates: Mapping[str, np.ndarray],
    *,
    ylabel: str,
    title: str,
    path: None = None,
    zoom: float | None = 2.0,
    truth_label: str = "real",
    smooth: float | None = None,
    levels: Sequence[Level] = (),
    references: Mapping[str, np.ndarray] | None = None,
) -> Figure: ...


@overload
def plot_wheels(
    t: np.ndarray,
    truth: np.ndarray | None,
    estimates: Mapping[str, np.ndarray],
    *,
    ylabel: str,
    title: str,
    path: str | os.PathLike[str],
    zoom: float | None = 2.0,
    truth_label: str = "real",
    smooth: float | None = None,
    levels: Sequence[Level] = (),
    references: Mapping[str, np.ndarray] | None = None,
) -> Path: ...


def plot_wheels(
    t: np.ndarray,
    truth: np.ndarray | None,
    estimates: Mapping[str, np.ndarray],
    *,
    ylabel: str,
    title: str,
    path: str | os.PathLike[str] | None = None,
    zoom: float | None = 2.0,
    truth_label: str = "real",
    smooth: float | None = None,
    levels: Sequence[Level] = (),
    references: Mapping[str, np.ndarray] | None = None,
) -> Figure | Path:
    """Plot a per-wheel signal, real vs estimated, on a 2×2 grid of wheels.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time [s].
    truth : ndarray, shape (N, 4), or None
        The real signal per wheel (FL, FR, RL, RR); None to plot estimates only.
    estimates : mapping of str to ndarray, shape (N, 4)
        Legend label → estimated signal. NaN samples (a diverged lane) are left blank.
    ylabel : str
        Y axis label with unit, e.g. ``"Fx [N]"``.
    title : str
        Figure title.
    path : path, optional
        Where to write the PNG (atomically).
    zoom : float or None
        Length [s] of the zoom panel on the start; None or >= the run: no zoom panel.
    truth_label : str
        Legend label of the truth.
    smooth : float, optional
        Also draw each estimate low-passed at this cutoff [Hz] (2nd-order Butterworth,
        zero-phase, so it adds no lag): with 10 Hz, the cutoff of the metrics' error
        split (``chattering`` is the RMS of the error's part above it, ``smo.metrics``).
        The raw estimate is drawn lighter.
    levels : sequence of Level
        Constants per wheel drawn as horizontal lines on every panel, in the legend after
        the signals.
    references : mapping of str to ndarray, shape (N, 4), optional
        Label → a reference estimate drawn dashed grey and never smoothed, after the
        estimates (e.g. the torque-only estimate :mod:`smo.quasi_static` on a force plot).

    Returns
    -------
    matplotlib.figure.Figure or pathlib.Path
        The figure when ``path`` is None, else the path written (the figure is then
        dropped).
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"plot_wheels: t must have shape (N,) with N >= 2, got {t.shape}")
    n = t.size
    series = {} if truth is None else {truth_label: np.asarray(truth, dtype=float)}
    for label, est in estimates.items():
        series[label] = np.asarray(est, dtype=float)
    refs = frozenset(references or {})
    for label, ref in (references or {}).items():
        series[label] = np.asarray(ref, dtype=float)
    for label, arr in series.items():
        if arr.shape != (n, 4):
            raise InputError(f"plot_wheels: {label!r} must have shape ({n}, 4), got {arr.shape}")
    levels = [lv._replace(value=np.asarray(lv.value, dtype=float)) for lv in levels]
    for lv in levels:
        if lv.value.shape != (4,) or np.any(np.isinf(lv.value)):
            raise InputError(f"plot_wheels: level {lv.label!r} must be 4 finite or NaN values")
    zoom = zoom if zoom is not None and 0 < zoom < t[-1] - t[0] else None
    fig = Figure(figsize=(15, 8.5) if zoom else (12, 8.5))
    texts = [fig.suptitle(title, fontsize=13, va="top")]
    panels, handles = [], []
    for j in range(4):
        w = WHEELS[j]
        texts.append(fig.text(0, 0, f"{w} ({_WHEEL_NAMES[w]})", fontsize=11, ha="center", va="top"))
        axes, h = _wheel_panel(
            fig,
            j,
            t,
            series,
            truth is not None,
            ylabel=ylabel,
            zoom=zoom,
            smooth=smooth,
            levels=levels,
            refs=refs,
        )
        panels.append(axes)
        handles += h if j == 0 else []
    handles += [Line2D([], [], label=lv.label, **_level_style(lv)) for lv in levels if lv.label]
    ncol = legend_columns([h.get_label() for h in handles], fig.get_figwidth() * 72)
    legend = fig.legend(
        handles=handles, loc="lower center", ncol=ncol, frameon=False, borderaxespad=0
    )
    _layout(fig, texts, panels, legend, rows=-(-len(handles) // ncol))
    return fig if path is None else write_png(fig, path)


def write_png(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Write ``fig`` as a PNG at ``path`` (110 dpi), atomically; returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path


def _wheel_panel(
    fig: Figure,
    j: int,
    t: np.ndarray,
    series: dict[str, np.ndarray],
    has_truth: bool,
    *,
    ylabel: str,
    zoom: float | None,
    smooth: float | None,
    levels: Sequence[Level] = (),
    refs: frozenset[str] = frozenset(),
) -> tuple[list[Any], list[Any]]:
    """Wheel ``j``: the run (and a zoom on the start), the ``levels``; its axes and the
    signals' legend handles. The axes are placed by :func:`_layout`."""
    w = WHEELS[j]
    ax = fig.add_axes((0, 0, 1, 1), label=f"{w} run")
    axz = fig.add_axes((0, 0, 1, 1), label=f"{w} zoom") if zoom else None
    k = int(np.searchsorted(t, t[0] + zoom, side="right")) if zoom else t.size
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    handles = []
    for i, (label, arr) in enumerate(series.items()):
        is_truth = has_truth and i == 0
        colour = "black" if is_truth else colours[(i - has_truth) % len(colours)]
        if is_truth:
            style = {"color": colour, "lw": 2.2, "zorder": 3}
        elif label in refs:
            style = {"color": "0.4", "lw": 1.0, "ls": "--", "zorder": 2.5}
        elif smooth:
            style = {"color": colour, "lw": 0.7, "alpha": 0.35, "zorder": 2}
        else:
            style = {"color": colour, "lw": 0.9}
        handles.append(_line(ax, t, arr[:, j], label=label, **style))
        if axz is not None:
            _line(axz, t[:k], arr[:k, j], **style)
        if smooth and not is_truth and label not in refs:
            lp = _lowpass(arr[:, j], t[1] - t[0], smooth)
            lstyle = {"color": colour, "lw": 1.1, "zorder": 4}
            handles.append(_line(ax, t, lp, label=f"{label}, {smooth:g} Hz low-pass", **lstyle))
            if axz is not None:
                _line(axz, t[:k], lp[:k], **lstyle)
    for lv in (lv for lv in levels if np.isfinite(lv.value[j])):
        for a in (ax,) if axz is None else (ax, axz):
            a.axhline(lv.value[j], **_level_style(lv))
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.set_xlim(t[0], t[-1])
    if axz is None:
        return [ax], handles
    axz.set_xlabel("t [s]")
    axz.set_title(f"first {zoom:g} s", fontsize=9)
    axz.grid(alpha=0.3)
    axz.set_xlim(t[0], t[0] + zoom)
    # main panel: y range of the run after the zoom window, and of the levels
    after = [a[k:, j] for a in series.values()] + [lv.value[j : j + 1] for lv in levels]
    if _set_ylim(ax, after, [a[:k, j] for a in series.values()]):
        ax.text(
            0.01,
            0.02,
            "start off scale: see zoom",
            transform=ax.transAxes,
            fontsize=8,
            color="0.3",
            va="bottom",
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.5},
        )
    return [ax, axz], handles


# -- layout ---------------------------------------------------------------------------


def legend_columns(labels: Sequence[str], width: float, most: int = 6, size: Any = None) -> int:
    """The most columns (up to ``most``) a legend of ``labels`` can have within ``width``
    [pt], from the measured label widths at font ``size`` (default the rc legend font)
    and the rc legend spacings; entries fill the columns top to bottom, as in
    :meth:`~matplotlib.figure.Figure.legend`. 1 if no other fits."""
    rc = matplotlib.rcParams
    fs = FontProperties(size=size or rc["legend.fontsize"]).get_size_in_points()
    widths = [_text_size(s, fs)[0] for s in labels]
    entry = (rc["legend.handlelength"] + rc["legend.handletextpad"]) * fs
    frame = 2 * (rc["legend.borderpad"] + rc["legend.borderaxespad"]) * fs
    for ncol in range(min(most, len(labels)), 1, -1):
        rows = -(-len(labels) // ncol)
        cols = [widths[i : i + rows] for i in range(0, len(widths), rows)]
        gaps = (len(cols) - 1) * rc["legend.columnspacing"] * fs
        if sum(entry + max(c) for c in cols) + gaps + frame <= 0.95 * width:
            return ncol
    return 1


#: gap [pt] around each block of text (constrained layout's is 3 pt)
_PAD = 4.0


def _text_size(s: str, size: Any) -> tuple[float, float]:
    """Width and line height [pt] of the one-line text ``s`` at font size ``size``."""
    prop = FontProperties(size=size)
    w = text_to_path.get_text_width_height_descent(s, prop, ismath="$" in s)[0] if s else 0.0
    return w, text_to_path.get_text_width_height_descent("lp", prop, ismath=False)[1]


def _tick_labels(axis: Any) -> tuple[list[str], str]:
    """The major tick labels shown on ``axis`` at its current limits, and its offset text."""
    lo, hi = sorted(axis.get_view_interval())
    locs = axis.get_majorticklocs()
    labels = axis.get_major_formatter().format_ticks(locs)
    tol = 1e-9 * max(hi - lo, 1e-300)
    shown = [s for v, s in zip(locs, labels, strict=True) if lo - tol <= v <= hi + tol]
    return shown, axis.get_major_formatter().get_offset()


def _layout(
    fig: Figure, texts: list[Any], panels: list[list[Any]], legend: Any, *, rows: int
) -> None:
    """Place the figure title ``texts[0]``, the 2 x 2 wheel blocks (title ``texts[1 + j]``,
    run panel and optional zoom ``panels[j]``) and the legend (``rows`` rows), from the
    measured sizes of their texts.

    The same margins for all four blocks, the widest tick labels' (a fixed grid, one
    measure of each text: constrained layout measures every artist on each of its passes
    and each draw). Sizes [pt]: a y axis needs its tick labels, tick and pad, and the
    panel its label; below a panel the x tick labels and label; the last x tick label
    overhangs the panel by half its width.
    """
    rc = matplotlib.rcParams
    W, H = fig.get_figwidth() * 72, fig.get_figheight() * 72
    tick_y = rc["ytick.major.size"] + rc["ytick.major.pad"]
    tick_x = rc["xtick.major.size"] + rc["xtick.major.pad"]
    wy = [0.0] * 2  # widest y tick labels: run, zoom
    over = [0.0] * 2  # half the last x tick label
    off_h = 0.0  # y offset text above a panel
    for axes in panels:
        for i, a in enumerate(axes):
            labels, offset = _tick_labels(a.yaxis)
            wy[i] = max([wy[i]] + [_text_size(s, rc["ytick.labelsize"])[0] for s in labels])
            if offset:
                off_h = max(off_h, _text_size(offset, rc["ytick.labelsize"])[1] + 2)
            xl = _tick_labels(a.xaxis)[0]
            over[i] = max(over[i], _text_size(xl[-1] if xl else "", rc["xtick.labelsize"])[0] / 2)
    h_lab = _text_size("", rc["axes.labelsize"])[1]
    h_xt = _text_size("", rc["xtick.labelsize"])[1]
    h_title = _text_size("", 11)[1]
    h_zoom = _text_size("", 9)[1] + rc["axes.titlepad"] if len(panels[0]) > 1 else 0.0
    # legend rows: text or handle, the spacing between rows and the border pad
    fs = FontProperties(size=rc["legend.fontsize"]).get_size_in_points()
    h_leg = rows * max(_text_size("", fs)[1], rc["legend.handleheight"] * fs)
    h_leg += (rows - 1) * rc["legend.labelspacing"] * fs + 2 * rc["legend.borderpad"] * fs
    # horizontal, within a block of width W / 2
    left = _PAD + h_lab + rc["axes.labelpad"] + wy[0] + tick_y
    right = _PAD + over[-1 if len(panels[0]) > 1 else 0]
    gap = over[0] + 2 * _PAD + wy[1] + tick_y if len(panels[0]) > 1 else 0.0
    width = W / 2 - left - right - gap
    widths = [width * 3 / 4.2, width * 1.2 / 4.2] if len(panels[0]) > 1 else [width]
    # vertical: figure title, then two rows of blocks, then the legend
    top = 2 * _PAD + _text_size("", 13)[1]
    bottom = h_leg + _PAD
    block = (H - top - bottom) / 2
    above = 1.5 * _PAD + h_title + _PAD + max(h_zoom, off_h)  # blocks 3 pads apart
    below = tick_x + h_xt + rc["axes.labelpad"] + h_lab + 1.5 * _PAD
    height = block - above - below
    texts[0].set_y(1 - _PAD / H)
    legend.set_bbox_to_anchor((0.5, _PAD / H), transform=fig.transFigure)
    for j, (axes, name) in enumerate(zip(panels, texts[1:], strict=True)):
        x0 = (j % 2) * W / 2
        y_top = H - top - (j // 2) * block
        name.set_position(((x0 + W / 4) / W, (y_top - 1.5 * _PAD) / H))
        x = x0 + left
        for a, w in zip(axes, widths, strict=True):
            a.set_position((x / W, (y_top - above - height) / H, w / W, height / H))
            x += w + gap


def _level_style(lv: Level) -> dict[str, Any]:
    return {"lw": 1.0, **lv.style}


def _lowpass(x: np.ndarray, dt: float, fc: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass of the finite prefix of ``x``."""
    out = np.full_like(x, np.nan)
    bad = np.flatnonzero(~np.isfinite(x))
    m = int(bad[0]) if bad.size else x.size
    if fc * 2 * dt >= 1 or m < 16:
        out[:m] = x[:m]
        return out
    sos = butter(2, fc, fs=1.0 / dt, output="sos")
    out[:m] = sosfiltfilt(sos, x[:m], padlen=min(3 * 6, m - 1))
    return out


def _set_ylim(ax: Any, after: list[np.ndarray], before: list[np.ndarray]) -> bool:
    """Y range of the ``after`` samples (padded); True if ``before`` samples leave it."""
    vals = np.concatenate([a[np.isfinite(a)] for a in after])
    if vals.size == 0:
        return False
    lo, hi = float(vals.min()), float(vals.max())
    pad = 0.08 * (hi - lo) if hi > lo else max(0.05 * abs(hi), 1e-3)
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    early = np.concatenate([a[np.isfinite(a)] for a in before])
    return bool(early.size and (early.min() < lo or early.max() > hi))


def plot_result(
    t: np.ndarray,
    truth_omega: np.ndarray,
    truth_fx: np.ndarray,
    omega_hat: Mapping[str, np.ndarray],
    fx_hat: Mapping[str, np.ndarray],
    *,
    title: str,
    out_dir: str | os.PathLike[str],
    stem: str,
    zoom: float | None = 2.0,
    smooth: float | None = 10.0,
    fx_reference: Mapping[str, np.ndarray] | None = None,
) -> list[Path]:
    """The paper's pair of figures for one observer run: ω and Fx, real vs estimated.

    Writes ``out_dir/<stem>-omega.png`` (as Figs. 6, 7, 10, 11; not for an empty
    ``omega_hat``) and ``out_dir/<stem>-fx.png`` (as Figs. 8, 9, 12, 13).

    Parameters
    ----------
    t : ndarray, shape (N,)
    truth_omega, truth_fx : ndarray, shape (N, 4)
        Real wheel speed [rad/s] and longitudinal force [N].
    omega_hat, fx_hat : mapping of str to ndarray, shape (N, 4)
        Label → estimate (e.g. one entry per preset).
    title : str
        Start of both titles (e.g. ``"paper-fosmo-60 on chicane-60"``).
    out_dir : path
    stem : str
    zoom, smooth : float or None
        See :func:`plot_wheels`; by default the estimates are also shown low-passed at
        10 Hz, the cutoff of the metrics' error split.
    fx_reference : mapping of str to ndarray, shape (N, 4), optional
        Reference force estimates drawn dashed on the Fx figure (the torque-only
        estimate, the one an observer must beat).

    Returns
    -------
    list of Path
        The two files written.
    """
    out = Path(out_dir)
    speed = (
        []
        if not omega_hat
        else [  # an estimate with no speed (a closed form): none
            plot_wheels(
                t,
                truth_omega,
                omega_hat,
                ylabel="ω [rad/s]",
                title=f"{title}: wheel speed, real vs estimated",
                path=out / f"{stem}-omega.png",
                zoom=zoom,
                smooth=smooth,
            )
        ]
    )
    return speed + [
        plot_wheels(
            t,
            truth_fx,
            fx_hat,
            ylabel="Fx [N]",
            title=f"{title}: longitudinal tire force, real vs estimated",
            path=out / f"{stem}-fx.png",
            zoom=zoom,
            smooth=smooth,
            references=fx_reference,
        ),
    ]
