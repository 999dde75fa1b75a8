r"""The car's slip control in the vehicle step: ABS and TCS of ``n`` runs at once.

:class:`SlipControl` holds the controllers' states for the ``(n, 4)`` wheels of a
:class:`~models.vehicle.VehicleRun` and sits between the driver and the wheels: each step
it turns the driver's drive torque ``Cm`` and brake demand ``T_cmd`` into what the
engine and the calipers deliver (:mod:`models.abs`, :mod:`models.tcs`), and logs what the
controllers did. A scenario switches them on (``Scenario.slip_control``: ``"off"``,
``"abs"``, ``"tcs"``, ``"abs+tcs"``); their parameters are the driver's
(``Driver.abs``, ``Driver.tcs``). Both decide once per ECU loop: the loop of ``loop``
seconds is ``round(loop / dt)`` simulation steps (at least one), the decision at the steps
``k`` that are multiples of it, so a batch member and the serial run decide at the same
steps.

What the controllers did goes to ``Trajectory.meta["slip_control"]`` (:meth:`meta`), so
later work can split a run into its regimes: per wheel the intervals ``[t_on, t_off]``
[s] where ABS was active (from its first hold or dump until the driver released the brake
or the car fell below ``v_off``) and the instants where each dump began (one per ABS
cycle), and per driven wheel the intervals where TCS held the drive torque below the
driver's (``g < 1``).
"""

from __future__ import annotations

import numpy as np

from .abs import BUILD, DUMP, AbsParams, abs_phase, brake_slip, caliper_step, caliper_target
from .tcs import TcsParams, drive_slip, tcs_factor, tcs_rate
from .trajectory import WHEELS


class SlipControl:
    """ABS and/or TCS of ``n`` runs (module docstring).

    Parameters
    ----------
    mode : str
        One of ``models.scenarios.SLIP_CONTROL`` but ``"off"`` (shared by the runs of a batch).
    abs_params : AbsParams
    tcs_params : TcsParams
    n, nstep : int
        Runs and steps.
    dt, radius : float
        Step [s] and rolling radius ``r`` [m].
    driven : ndarray of bool, shape (4,)
        The wheels the engine drives.
    """

    def __init__(
        self,
        mode: str,
        abs_params: AbsParams,
        tcs_params: TcsParams,
        n: int,
        nstep: int,
        dt: float,
        radius: float,
        driven: np.ndarray,
    ) -> None:
        self.abs_on = "abs" in mode
        self.tcs_on = "tcs" in mode
        self.ap, self.tp = abs_params, tcs_params
        self.dt, self.r = dt, radius
        self.n_abs = max(1, int(round(abs_params.loop / dt)))
        self.n_tcs = max(1, int(round(tcs_params.loop / dt)))
        self.driven = np.flatnonzero(driven)
        self.phase = np.full((n, 4), BUILD)
        self.active = np.zeros((n, 4), dtype=bool)
        self.any_active = False
        self.code = np.zeros((n, 4), dtype=np.int8)
        self.torque = np.zeros((n, 4))
        self.omega_tick = np.zeros((n, 4))
        self.yaw_dT = np.zeros((n, 1))  # the front torque difference allowed [N m]
        self.g = np.ones(n)
        self.g_rate = np.zeros(n)
        # per step: 0 inactive, else 1 + the phase code; the TCS factor
        self.abs_log = np.zeros((nstep, n, 4), dtype=np.int8)
        self.tcs_log = np.ones((nstep, n))

    def step(
        self, k: int, cm: np.ndarray, t_cmd: np.ndarray, omega: np.ndarray, vx: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Delivered ``Cm`` and brake ``T_cmd`` over step ``k``, shapes ``(n, 4)``.

        Parameters
        ----------
        k : int
            The step (decisions at multiples of the loops).
        cm, t_cmd : ndarray, shape (n, 4)
            The driver's drive torque and brake demand [N m].
        omega, vx : ndarray, shape (n, 4)
            Spin rates [rad/s] and the hubs' true speeds along the wheel headings [m/s].
        """
        if self.abs_on:
            t_cmd = self._abs(k, t_cmd, omega, vx)
        if self.tcs_on:
            cm = self._tcs(k, cm, omega, vx)
        return cm, t_cmd

    def _abs(self, k: int, demand: np.ndarray, omega: np.ndarray, vx: np.ndarray) -> np.ndarray:
        p = self.ap
        if k % self.n_abs == 0:
            if k == 0:
                self.omega_tick[...] = omega
            a_w = (self.r / (self.n_abs * self.dt)) * (omega - self.omega_tick)
            self.omega_tick[...] = omega
            slip = brake_slip(omega, vx, self.r, p.v_eps)
            phase = abs_phase(self.phase, slip, a_w, p)
            off = (demand <= 0.0) | (vx < p.v_off)
            phase[off] = BUILD
            self.active = (self.active | (phase != BUILD)) & ~off
            self.phase = phase
            self.code = np.where(self.active, phase + 1, 0)  # phase, active: set per loop
            self.any_active = bool(self.active.any())
        self.abs_log[k] = self.code
        if not self.any_active:  # the driver's demand as without ABS
            self.torque = demand
            self.yaw_dT[...] = 0.0
            return demand
        target = caliper_target(self.phase, self.torque, demand)
        self.torque = np.where(self.active, caliper_step(self.torque, target, self.dt, p), demand)
        out = np.minimum(self.torque, demand)
        front = self.active[:, :2].any(axis=1, keepdims=True)  # yaw-moment build-up delay
        self.yaw_dT = np.where(front, self.yaw_dT + p.yaw_torque_rate * self.dt, 0.0)
        low = out[:, :2].min(axis=1, keepdims=True)
        out[:, :2] = np.where(front, np.minimum(out[:, :2], low + self.yaw_dT), out[:, :2])
        if p.rear_select_low:
            out[:, 2:] = out[:, 2:].min(axis=1, keepdims=True)
        return out

    def _tcs(self, k: int, cm: np.ndarray, omega: np.ndarray, vx: np.ndarray) -> np.ndarray:
        p = self.tp
        if k % self.n_tcs == 0:
            s = drive_slip(omega, vx, self.r, p.v_eps)[:, self.driven].max(axis=1)
            self.g_rate = tcs_rate(s, p)
        self.g = tcs_factor(self.g, self.g_rate, self.dt, p)
        self.tcs_log[k] = self.g
        return cm * self.g[:, None]

    def meta(self, i: int, t: np.ndarray) -> dict:
        """What the controllers of run ``i`` did (module docstring), JSON-able.

        ``{"mode", "abs": {"active": {wheel: [[t_on, t_off], ...]}, "dumps": {wheel:
        [t, ...]}}, "tcs": {"active": {wheel: [[t_on, t_off], ...]}}}``, times [s] on the
        sample grid ``t``; ``t_off`` is the first sample after the interval (or the
        last sample).
        """
        out: dict = {"mode": ("abs+tcs" if self.tcs_on else "abs") if self.abs_on else "tcs"}
        if self.abs_on:
            code = self.abs_log[:, i]
            out["abs"] = {
                "active": {w: intervals(code[:, j] > 0, t) for j, w in enumerate(WHEELS)},
                "dumps": {
                    w: [float(t[s]) for s, _ in _runs(code[:, j] == DUMP + 1)]
                    for j, w in enumerate(WHEELS)
                },
            }
        if self.tcs_on:
            cut = intervals(self.tcs_log[:, i] < 1.0, t)
            out["tcs"] = {"active": {WHEELS[j]: cut for j in self.driven}}
        return out


def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` sample indices of each run of True in ``flag`` (N,)."""
    d = np.diff(np.concatenate([[0], flag.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def intervals(flag: np.ndarray, t: np.ndarray) -> list[list[float]]:
    """``[[t_on, t_off], ...]`` [s] of the runs of True in ``flag`` (N,) on the grid ``t``
    (``t_off`` the first sample after a run, or the last sample)."""
    last = len(t) - 1
    return [[float(t[a]), float(t[min(b, last)])] for a, b in _runs(flag)]
