"""Real vs estimated wheel signals in the manner of the paper's Figs. 6–13.

One figure per signal: the four wheels as a 2×2 grid (FL, FR / RL, RR, the paper's
layout), each wheel with a wide panel over the whole run and a narrow zoom on the start
(default the first 2 s, where the paper points out the chattering). Truth is a thick
black line, each estimate a thin coloured one. The functions take plain arrays so any
part (CLI, studies) can reuse them; files are written atomically. Figures are built as
:class:`matplotlib.figure.Figure` objects, outside pyplot: no backend is chosen and no
global figure state is touched.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, overload

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from models.errors import InputError
from models.fileio import atomic_path
from models.trajectory import WHEELS

__all__ = ["plot_wheels", "plot_result"]

_WHEEL_NAMES = {"FL": "front left", "FR": "front right", "RL": "rear left", "RR": "rear right"}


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
    for label, arr in series.items():
        if arr.shape != (n, 4):
            raise InputError(f"plot_wheels: {label!r} must have shape ({n}, 4), got {arr.shape}")
    zoom = zoom if zoom is not None and 0 < zoom < t[-1] - t[0] else None
    fig = Figure(figsize=(15, 8.5) if zoom else (12, 8.5), layout="constrained")
    fig.suptitle(title, fontsize=13)
    subs: Any = fig.subfigures(2, 2, wspace=0.03, hspace=0.03)  # (2, 2) array
    handles: list[Any] = []
    for j, sf in enumerate(subs.ravel()):
        h = _wheel_panel(
            sf, j, t, series, truth is not None, ylabel=ylabel, zoom=zoom, smooth=smooth
        )
        handles += h if j == 0 else []
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncol=min(len(handles), 6),
        frameon=False,
    )
    if path is None:
        return fig
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path


def _wheel_panel(
    sf: Any,
    j: int,
    t: np.ndarray,
    series: dict[str, np.ndarray],
    has_truth: bool,
    *,
    ylabel: str,
    zoom: float | None,
    smooth: float | None,
) -> list[Any]:
    """Wheel ``j`` on subfigure ``sf``: the run (and a zoom on the start); its handles."""
    w = WHEELS[j]
    if zoom:
        ax, axz = sf.subplots(1, 2, width_ratios=[3, 1.2])
    else:
        ax, axz = sf.subplots(1, 1), None
    sf.suptitle(f"{w} ({_WHEEL_NAMES[w]})", fontsize=11)
    k = int(np.searchsorted(t, t[0] + zoom, side="right")) if zoom else t.size
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    handles = []
    for i, (label, arr) in enumerate(series.items()):
        is_truth = has_truth and i == 0
        colour = "black" if is_truth else colours[(i - has_truth) % len(colours)]
        if is_truth:
            style = {"color": colour, "lw": 2.2, "zorder": 3}
        elif smooth:
            style = {"color": colour, "lw": 0.7, "alpha": 0.35, "zorder": 2}
        else:
            style = {"color": colour, "lw": 0.9}
        handles += ax.plot(t, arr[:, j], label=label, **style)
        if axz is not None:
            axz.plot(t[:k], arr[:k, j], **style)
        if smooth and not is_truth:
            lp = _lowpass(arr[:, j], t[1] - t[0], smooth)
            lstyle = {"color": colour, "lw": 1.1, "zorder": 4}
            handles += ax.plot(t, lp, label=f"{label}, {smooth:g} Hz low-pass", **lstyle)
            if axz is not None:
                axz.plot(t[:k], lp[:k], **lstyle)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.set_xlim(t[0], t[-1])
    if axz is None:
        return handles
    axz.set_xlabel("t [s]")
    axz.set_title(f"first {zoom:g} s", fontsize=9)
    axz.grid(alpha=0.3)
    axz.set_xlim(t[0], t[0] + zoom)
    # main panel: y range of the run after the zoom window
    if _set_ylim(ax, [a[k:, j] for a in series.values()], [a[:k, j] for a in series.values()]):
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
    return handles


def _lowpass(x: np.ndarray, dt: float, fc: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass of the finite prefix of ``x``."""
    from scipy.signal import butter, sosfiltfilt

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
) -> list[Path]:
    """The paper's pair of figures for one observer run: ω and Fx, real vs estimated.

    Writes ``out_dir/<stem>-omega.png`` (as Figs. 6, 7, 10, 11) and
    ``out_dir/<stem>-fx.png`` (as Figs. 8, 9, 12, 13).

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

    Returns
    -------
    list of Path
        The two files written.
    """
    out = Path(out_dir)
    return [
        plot_wheels(
            t,
            truth_omega,
            omega_hat,
            ylabel="ω [rad/s]",
            title=f"{title}: wheel speed, real vs estimated",
            path=out / f"{stem}-omega.png",
            zoom=zoom,
            smooth=smooth,
        ),
        plot_wheels(
            t,
            truth_fx,
            fx_hat,
            ylabel="Fx [N]",
            title=f"{title}: longitudinal tire force, real vs estimated",
            path=out / f"{stem}-fx.png",
            zoom=zoom,
            smooth=smooth,
        ),
    ]
