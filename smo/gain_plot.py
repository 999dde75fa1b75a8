r"""The adapted gain of an adaptive observer per wheel: :func:`plot_gain`.

``alpha`` of ``sosmo-adaptive`` or ``lambda1`` of ``fosmo-adaptive``
(``Result.history["gain"]``, :mod:`smo.sosmo_adaptive`, :mod:`smo.fosmo_adaptive`) on
the layout of :func:`smo.plots.plot_wheels`, with its bounds and, for SOSMO, the gain a
fixed-gain observer would need on the run. ``smo-tune observe`` writes it as
``<preset>-gain.png``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from models.errors import InputError
from models.trajectory import WHEELS

from .gains import AdaptiveSOSMOGains, Gains
from .plots import Level, plot_wheels, write_png

__all__ = ["plot_gain", "CEILING_SPAN"]

#: the gain's ceiling is left off a wheel's panel (the legend says so) when it exceeds
#: this multiple of the highest the panel shows otherwise (gain, floor, need): the gain
#: keeps at least a quarter of the panel's height
CEILING_SPAN = 4.0


def _values(v: np.ndarray, fmt: str = "{:.4g}") -> str:
    """``"5"`` for four equal values, else ``"5, 5, 6, 6"`` (FL, FR, RL, RR)."""
    v = np.asarray(v, dtype=float).ravel()
    return fmt.format(v[0]) if np.all(v == v[0]) else ", ".join(fmt.format(x) for x in v)


def plot_gain(
    t: np.ndarray,
    gain: np.ndarray,
    gains: Gains,
    *,
    label: str,
    title: str,
    path: str | os.PathLike[str] | None = None,
    zoom: float | None = 2.0,
    phi_max: Any = None,
) -> Figure | Path:
    r"""The adapted gain of an adaptive observer per wheel, with its bounds.

    ``alpha`` [rad^0.5/s] of ``sosmo-adaptive`` or ``lambda1`` [rad/s] of
    ``fosmo-adaptive`` (``Result.history["gain"]`` of one setting) on the layout of
    :func:`smo.plots.plot_wheels`, its bounds (``alpha_min``/``alpha_max`` or
    ``lambda1_min``/``lambda1_max``) dashed (the ceiling left off a panel where it exceeds
    :data:`CEILING_SPAN` times the rest, as the legend says); the title gives the
    sliding-loss threshold :math:`\mu` (the gain grows while :math:`|e| \ge \mu`, else
    decays).

    With ``phi_max`` (SOSMO only) also the fixed-gain need, dotted: the least
    :math:`\alpha \ge 0` whose :math:`\beta(\alpha) = 2\varepsilon\alpha + \lambda +
    4\varepsilon^2` reaches :math:`\max_t|\Phi|`, the bound of condition (24) that a
    fixed :math:`\beta` needs over the whole run (:attr:`smo.conditions.Bounds.phi_max`,
    :math:`\max|\dot\omega - \hat f|` with a matched model, measured on the truth).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time [s].
    gain : ndarray, shape (N, 4)
        The adapted gain per wheel (NaN from a diverged wheel's divergence on).
    gains : AdaptiveSOSMOGains or AdaptiveFOSMOGains
        The run's gains, one setting (their bounds, ``mu``, and ``eps``, ``lam``).
    label : str
        Legend label of the gain (e.g. the preset's name).
    title : str
        Start of the title (e.g. ``"adaptive-sosmo-enc2048 on brake"``).
    path : path, optional
        Where to write the PNG (atomically); None: return the figure.
    zoom : float or None
        See :func:`smo.plots.plot_wheels`.
    phi_max : array_like, shape (4,), optional
        :math:`\max_t|\Phi|` per wheel [rad/s^2] (:func:`smo.conditions.bounds`).

    Returns
    -------
    matplotlib.figure.Figure or pathlib.Path
        As :func:`smo.plots.plot_wheels`.
    """
    gain = np.asarray(gain, dtype=float)
    if gain.ndim != 2 or gain.shape[1] != 4:
        raise InputError(f"plot_gain: gain must have shape (N, 4), got {gain.shape}")
    g = {k: v[0] for k, v in gains.broadcast(1).items()}  # each (4,)
    if gains.adapted is None:
        raise InputError(f"plot_gain: an adaptive observer's gains, got {type(gains).__name__}")
    name, sym, unit, floor, ceiling = gains.adapted  # smo.gains: the adapted gain's names
    lo, hi = g[floor], g[ceiling]
    levels = []
    top = np.fmax(np.nanmax(np.vstack([gain, lo]), axis=0), lo)  # the highest drawn
    if phi_max is not None:
        if not isinstance(gains, AdaptiveSOSMOGains):
            raise InputError("plot_gain: phi_max (condition (24)) applies to sosmo-adaptive only")
        phi = np.broadcast_to(np.asarray(phi_max, dtype=float), (4,))
        need = np.maximum((phi - g["lam"] - 4.0 * g["eps"] ** 2) / (2.0 * g["eps"]), 0.0)
        top = np.fmax(top, need)
        levels.append(
            Level(
                f"fixed-gain need: least α with β(α) ≥ max|ω̇ − f̂| = {_values(phi, '{:.0f}')} "
                "rad/s² (condition (24), from the truth)",
                need,
                {"color": "tab:red", "ls": ":", "lw": 1.5},
            )
        )
    # a ceiling far above what the gain reaches would flatten it to the panel's bottom
    off = hi > CEILING_SPAN * top
    where = ", ".join(w for w, o in zip(WHEELS, off, strict=True) if o)
    note = f" (above the {where} panels)" if where else ""
    bound = {"color": "0.35", "ls": "--"}
    levels[:0] = [
        Level(f"bounds {name}_min = {_values(lo)}, {name}_max = {_values(hi)}{note}", lo, bound),
        Level("", np.where(off, np.nan, hi), bound),
    ]
    fig = plot_wheels(
        t,
        None,
        {f"{label}: adapted {sym}": gain},
        ylabel=f"{sym} [{unit}]",
        title=f"{title}: adapted gain {sym} (grows while |e| ≥ μ = {_values(g['mu'])} rad)",
        zoom=zoom,
        levels=levels,
    )
    return fig if path is None else write_png(fig, path)
