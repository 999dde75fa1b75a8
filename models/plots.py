"""Plots of a ground-truth trajectory (the paper's Fig. 5 and more).

:func:`plot_trajectory` draws, from ``Trajectory.to_pandas()``: speed, road-wheel
steering angle, longitudinal/lateral acceleration, the x/y path, and per wheel the
longitudinal force ``Fx``, the normal load ``Fz``, the lateral force ``Fy`` and the slip
ratio. The figure is a :class:`matplotlib.figure.Figure` drawn without ``pyplot``, so
the user's backend and open figures are left alone; the file is written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .errors import InputError
from .fileio import atomic_path
from .trajectory import WHEELS, Trajectory

#: One colour and line style per wheel (FL, FR, RL, RR), readable in grey scale too.
WHEEL_STYLE = {
    "FL": dict(color="tab:blue", ls="-"),
    "FR": dict(color="tab:orange", ls="--"),
    "RL": dict(color="tab:green", ls="-."),
    "RR": dict(color="tab:red", ls=":"),
}


def plot_trajectory(
    traj: Trajectory, path: str | os.PathLike[str], *, title: str | None = None
) -> Path:
    """Write a 4 x 2 panel PNG of ``traj`` to ``path`` and return the path.

    Parameters
    ----------
    traj : Trajectory
        With the optional fields ``steer``, ``xy``, ``ax``, ``ay``, ``fy``,
        ``slip_ratio`` (panels for missing ones say so).
    path : path
        ``.png`` file, written atomically.
    title : str, optional
        Figure title (default: the scenario name from ``meta``).
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"plot file must end in .png, got {str(path)!r}")
    df = traj.to_pandas()
    t = df["t"].to_numpy()
    fig = Figure(figsize=(12, 12), layout="constrained")
    axes = fig.subplots(4, 2, sharex=False)
    (a_v, a_d), (a_a, a_xy), (a_fx, a_fz), (a_fy, a_k) = axes

    a_v.plot(t, df["vx"] * 3.6, color="k")
    a_v.set(ylabel="speed $v_x$ [km/h]", title="(a) longitudinal speed")
    _min_span(a_v, df["vx"].to_numpy() * 3.6, 4.0)

    if "steer" in df:
        a_d.plot(t, np.degrees(df["steer"]), color="k")
        _min_span(a_d, np.degrees(df["steer"].to_numpy()), 1.0)
    a_d.set(ylabel="steering angle $\\delta$ [deg]", title="(b) road-wheel steering angle")

    if "ax" in df:
        a_a.plot(t, df["ax"], color="k", label="$a_x$ (longitudinal)")
    if "ay" in df:
        a_a.plot(t, df["ay"], color="tab:purple", ls="--", label="$a_y$ (lateral)")
    acc = [df[c].to_numpy() for c in ("ax", "ay") if c in df]
    if acc:
        _min_span(a_a, np.concatenate(acc), 1.0)
    a_a.set(ylabel="acceleration [m/s$^2$]", title="(c) chassis acceleration, body frame")
    if acc:
        a_a.legend(loc="best", fontsize="small")

    if "x" in df:
        a_xy.plot(df["x"], df["y"], color="k")
        a_xy.plot(df["x"].iloc[0], df["y"].iloc[0], "o", color="tab:green", label="start")
        a_xy.plot(df["x"].iloc[-1], df["y"].iloc[-1], "s", color="tab:red", label="end")
        a_xy.legend(loc="best", fontsize="small")
        _min_span(a_xy, df["y"].to_numpy(), 2.0)
    a_xy.set(xlabel="x [m]", ylabel="y [m]", title="(d) path of the CoM (axes not to scale)")

    for ax, name, label, panel, span in (
        (a_fx, "fx", "$F_x$ [N]", "(e) longitudinal tire force", 100.0),
        (a_fz, "fz", "$F_z$ [N]", "(f) normal load", 200.0),
        (a_fy, "fy", "$F_y$ [N]", "(g) lateral tire force", 100.0),
        (a_k, "slip_ratio", "slip ratio $\\kappa$ [%]", "(h) longitudinal slip ratio", 0.5),
    ):
        scale = 100.0 if name == "slip_ratio" else 1.0
        ys = []
        for w in WHEELS:
            col = f"{name}_{w}"
            if col in df:
                ax.plot(t, df[col] * scale, label=w, lw=1.0, **WHEEL_STYLE[w])
                ys.append(df[col].to_numpy() * scale)
        ax.set(ylabel=label, title=panel)
        if ys:
            _min_span(ax, np.concatenate(ys), span)
            ax.legend(loc="best", fontsize="small", ncol=4)

    for ax in (a_v, a_d, a_a, a_fx, a_fz, a_fy, a_k):
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
    a_xy.grid(alpha=0.3)
    meta = traj.meta
    name = title or meta.get("scenario", "trajectory")
    sub = f"dt = {traj.dt * 1e3:g} ms"
    if "car" in meta:
        sub += f", mass {meta['car'].get('mass', float('nan')):.0f} kg"
    fig.suptitle(f"{name}  ({sub})")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    return path


def _min_span(ax: Axes, y: np.ndarray, span: float) -> None:
    """Show at least ``span`` of y, so that rounding noise on a constant is not magnified."""
    lo, hi = float(np.nanmin(y)), float(np.nanmax(y))
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)
