r"""Streaming per-lane metrics (DESIGN.md, "Metrics"): O(lanes) memory, updated per chunk.

A lane is one wheel of one gain setting. The run has N samples at ``t_0 .. t_{N-1}``;
the estimate at sample k is the observer state at ``t_k``. With the force error
:math:`e_F = \hat F_x - F_x`:

``t_conv`` [s]
    First time ``t_j - t_0`` such that :math:`|e_F| \le` ``band`` at every sample
    ``j .. j + H`` (``H = round(hold / dt)``, so the band holds for ``hold`` seconds),
    ``band = max(band_abs, band_rel * max_k |F_x|)`` of that wheel. The whole hold
    window must lie inside the run. A lane that never converges gets
    ``converged = False`` and ``t_conv`` = the run length ``t_{N-1} - t_0``.
``rmse_force`` [N]
    RMS of :math:`e_F` over samples ``j .. N-1`` (from ``t_conv`` to the end, whatever
    happens after the hold window). For a lane that never converged: over the whole run
    (then it is the same as ``rmse_force_all``).
``rmse_force_all`` [N]
    RMS of :math:`e_F` over the whole run.
``nrmse_force`` [%]
    ``100 * rmse_force / mean_k F_z`` of that wheel.
``rmse_omega`` [rad/s]
    RMS of :math:`\hat\omega - \omega` over the whole run.
``chattering`` [N]
    RMS of :math:`\hat F_x` high-passed by a Butterworth filter (``chatter_order``,
    ``chatter_cutoff`` Hz, initial filter state zero, run as ``scipy.signal.sosfilt``
    along time with its state carried across chunks), over the evaluation window
    ``t - t_0 >= chatter_start``.
``diverged``
    A sample with a non-finite estimate, :math:`|e_F| >` ``force_bound`` or
    :math:`|\hat\omega - \omega| >` ``omega_bound`` (see :class:`MetricOptions`).
    ``t_diverged`` is the time of the first such sample. All other metrics of a diverged
    lane are NaN, except ``t_conv`` (run length) and ``converged`` (False).

Streaming exactness: the current in-band streak start ``s0`` and the sum of
:math:`e_F^2` since ``s0`` are carried per lane; when the streak reaches ``H + 1``
samples, ``j = s0`` and the sum from ``s0`` continues to the end. This is exact (up to
summation order) provided a chunk holds at most ``H + 1`` samples, which
:func:`chunk_size` guarantees.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from models.errors import InputError

__all__ = ["MetricOptions", "StreamingMetrics", "chunk_size", "METRIC_COLUMNS"]

#: per-lane metric columns produced by :meth:`StreamingMetrics.finalize`
METRIC_COLUMNS: tuple[str, ...] = (
    "t_conv",
    "converged",
    "chattering",
    "rmse_force",
    "rmse_force_all",
    "nrmse_force",
    "rmse_omega",
    "diverged",
    "t_diverged",
    "band",
)


@dataclasses.dataclass(frozen=True)
class MetricOptions:
    """Metric definitions (defaults from DESIGN.md).

    Attributes
    ----------
    band_abs : float
        Absolute convergence band [N] (50).
    band_rel : float
        Band relative to the wheel's ``max |Fx|`` [-] (0.05).
    hold : float
        Time the error must stay in the band [s] (0.5).
    chatter_cutoff : float
        High-pass cutoff for ``chattering`` [Hz] (10).
    chatter_order : int
        Butterworth order (2).
    chatter_start : float
        Start of the chattering window, seconds after ``t_0`` (0.5: the filter's and the
        observer's start-up transient are not chattering).
    force_bound_factor : float
        Divergence when ``|Fx_hat - Fx| > force_bound_factor * max_k Fz`` of the wheel
        (10; no tire force can reach 10x the load).
    force_bound_min : float
        Floor of that force bound [N] (1e4), for wheels with tiny loads.
    omega_bound_factor, omega_bound_abs : float
        Divergence when ``|omega_hat - omega| > omega_bound_factor * max_k |omega| +
        omega_bound_abs`` (10 and 100 rad/s).
    """

    band_abs: float = 50.0
    band_rel: float = 0.05
    hold: float = 0.5
    chatter_cutoff: float = 10.0
    chatter_order: int = 2
    chatter_start: float = 0.5
    force_bound_factor: float = 10.0
    force_bound_min: float = 1e4
    omega_bound_factor: float = 10.0
    omega_bound_abs: float = 100.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"metric option {f.name} must be a finite number, got {v!r}")
        for name in ("band_abs", "band_rel", "hold", "chatter_start"):
            if getattr(self, name) < 0:
                raise InputError(f"metric option {name} must be >= 0, got {getattr(self, name)}")
        for name in ("chatter_cutoff", "force_bound_factor", "omega_bound_factor"):
            if getattr(self, name) <= 0:
                raise InputError(f"metric option {name} must be > 0, got {getattr(self, name)}")
        if int(self.chatter_order) != self.chatter_order or self.chatter_order < 1:
            raise InputError(
                f"metric option chatter_order must be an integer >= 1, got {self.chatter_order}"
            )

    @classmethod
    def coerce(cls, value: MetricOptions | dict[str, Any] | None) -> MetricOptions:
        """``None`` -> defaults, a dict -> fields (unknown keys named), or as is."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            valid = {f.name for f in dataclasses.fields(cls)}
            bad = sorted(set(value) - valid)
            if bad:
                raise InputError(
                    f"unknown metric option(s) {', '.join(bad)}; valid: {', '.join(sorted(valid))}"
                )
            return cls(**value)
        raise InputError(f"metrics must be a MetricOptions or a dict, got {type(value).__name__}")


def hold_samples(opts: MetricOptions, dt: float) -> int:
    """``H = round(hold / dt)``: the band must hold at samples ``j .. j + H``."""
    return int(round(opts.hold / dt))


def chunk_size(requested: int | None, lanes: int, hold: int, budget: int = 1 << 21) -> int:
    """Samples per chunk: at most ``hold + 1`` (exact streaming ``t_conv``), about
    ``budget`` elements per chunk buffer (memory), between 1 and 512."""
    c = requested if requested is not None else max(16, min(512, budget // max(lanes, 1)))
    if c < 1:
        raise InputError(f"chunk must be >= 1 samples, got {c}")
    return int(min(c, hold + 1))


class StreamingMetrics:
    """Accumulates the metrics of ``L = 4 B`` lanes chunk by chunk.

    Lanes are wheel-major: chunk arrays are ``(m, 4, B)``; per-lane results ``(4, B)``.

    Parameters
    ----------
    t : ndarray, shape (N,)
    fx, omega, fz : ndarray, shape (N, 4)
        Truth: force [N], spin rate [rad/s], normal load [N].
    B : int
        Number of settings.
    opts : MetricOptions
    """

    def __init__(
        self,
        t: np.ndarray,
        fx: np.ndarray,
        omega: np.ndarray,
        fz: np.ndarray,
        B: int,
        opts: MetricOptions,
    ) -> None:
        from scipy import signal

        self.opts = opts
        self.t = t
        self.N = N = t.size
        self.dt = dt = float((t[-1] - t[0]) / (N - 1))
        self.fx, self.omega = fx, omega
        self.B = B
        self.H = hold_samples(opts, dt)
        self.band = np.maximum(opts.band_abs, opts.band_rel * np.max(np.abs(fx), axis=0))
        self.band2 = (self.band**2)[:, None]
        self.mean_fz = np.mean(fz, axis=0)
        fb = np.maximum(opts.force_bound_factor * np.max(fz, axis=0), opts.force_bound_min)
        ob = opts.omega_bound_factor * np.max(np.abs(omega), axis=0) + opts.omega_bound_abs
        self.fbound2 = (fb**2)[:, None]
        self.obound2 = (ob**2)[:, None]
        nyq = 0.5 / dt
        if opts.chatter_cutoff >= nyq:
            raise InputError(
                f"chatter_cutoff {opts.chatter_cutoff} Hz must be below the Nyquist rate "
                f"{nyq:g} Hz of dt={dt:g} s"
            )
        self.sos = signal.butter(
            int(opts.chatter_order),
            opts.chatter_cutoff,
            btype="highpass",
            fs=1.0 / dt,
            output="sos",
        )
        self.k_chatter = int(np.searchsorted(t - t[0], opts.chatter_start - 1e-9 * dt))
        if self.k_chatter >= N:
            raise InputError(
                f"chatter_start {opts.chatter_start} s leaves no samples in a run of "
                f"{t[-1] - t[0]:g} s"
            )
        shape = (4, B)
        self.zi = np.zeros((self.sos.shape[0], 2, 4 * B))
        self.s0 = np.zeros(shape, dtype=np.int64)
        self.conv = np.full(shape, -1, dtype=np.int64)
        self.streak_sum = np.zeros(shape)
        self.post_sum = np.zeros(shape)
        self.total_sq = np.zeros(shape)
        self.omega_sq = np.zeros(shape)
        self.chatter_sq = np.zeros(shape)
        self.diverged = np.zeros(shape, dtype=bool)
        self.div_idx = np.full(shape, -1, dtype=np.int64)

    def update(
        self, c0: int, fx_hat: np.ndarray, omega_hat: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Consume samples ``c0 .. c0 + m - 1``.

        Parameters
        ----------
        c0 : int
            Global index of the chunk's first sample.
        fx_hat, omega_hat : ndarray, shape (m, 4, B)
            Estimates at those samples; ``m <= H + 1``.

        Returns
        -------
        (wheel_idx, setting_idx) : tuple of ndarray
            Lanes that diverged in this chunk (to be frozen by the caller).
        """
        from scipy import signal

        m = fx_hat.shape[0]
        B = self.B
        L = 4 * B
        fx_c = self.fx[c0 : c0 + m, :, None]
        om_c = self.omega[c0 : c0 + m, :, None]
        with np.errstate(all="ignore"):
            # chattering: high-pass of the estimate, zi carried
            hp, self.zi = signal.sosfilt(self.sos, fx_hat.reshape(m, L), axis=0, zi=self.zi)
            r0 = max(0, self.k_chatter - c0)
            if r0 < m:
                h = hp[r0:]
                self.chatter_sq += np.einsum("ij,ij->j", h, h).reshape(4, B)
            del hp
            # omega error
            d = np.subtract(omega_hat, om_c)
            np.multiply(d, d, out=d)
            self.omega_sq += d.sum(axis=0)
            dmax = d.max(axis=0)
            # force error
            sq = np.subtract(fx_hat, fx_c)
            np.multiply(sq, sq, out=sq)
            bad = ~(sq <= self.band2)
            smax = sq.max(axis=0)
            newly = ~self.diverged & (~(smax <= self.fbound2) | ~(dmax <= self.obound2))
            if newly.any():
                wi, bi = np.nonzero(newly)
                cond = ~(sq[:, wi, bi] <= self.fbound2[wi, 0]) | ~(
                    d[:, wi, bi] <= self.obound2[wi, 0]
                )
                self.div_idx[wi, bi] = c0 + np.argmax(cond, axis=0)
                self.diverged[wi, bi] = True
            del d
            np.cumsum(sq, axis=0, out=sq)
            cs = sq
            last = cs[-1]
            self.total_sq += last
            # lanes converged before this chunk: everything counts
            done = self.conv >= 0
            self.post_sum[done] += last[done]
            # band / hold run-length test for the others
            nc = ~done & ~self.diverged
            anyb = bad.any(axis=0)
            ff = np.argmax(bad, axis=0)
            lf = m - 1 - np.argmax(bad[::-1], axis=0)
            we = self.s0 + self.H  # global index where the current streak's window ends
            conv_now = nc & (we < c0 + m) & (~anyb | (ff > we - c0))
            self.conv[conv_now] = self.s0[conv_now]
            self.post_sum[conv_now] = self.streak_sum[conv_now] + last[conv_now]
            restart = nc & ~conv_now & anyb
            cont = nc & ~conv_now & ~anyb
            self.streak_sum[cont] += last[cont]
            if restart.any():
                wi, bi = np.nonzero(restart)
                lfi = lf[wi, bi]
                self.streak_sum[wi, bi] = last[wi, bi] - cs[lfi, wi, bi]
                self.s0[wi, bi] = c0 + lfi + 1
        return np.nonzero(newly)

    def finalize(self) -> dict[str, np.ndarray]:
        """Per-lane metrics, each ``(4, B)``; see the module docstring."""
        N, t = self.N, self.t
        T = float(t[-1] - t[0])
        conv = self.conv >= 0
        j = np.where(conv, self.conv, 0)
        with np.errstate(all="ignore"):
            t_conv = np.where(conv, t[j] - t[0], T)
            rmse_all = np.sqrt(self.total_sq / N)
            rmse_force = np.where(conv, np.sqrt(self.post_sum / (N - j)), rmse_all)
            nrmse = 100.0 * rmse_force / self.mean_fz[:, None]
            rmse_omega = np.sqrt(self.omega_sq / N)
            chattering = np.sqrt(self.chatter_sq / (N - self.k_chatter))
        dv = self.diverged
        nan = np.nan
        out = {
            "t_conv": np.where(dv, T, t_conv),
            "converged": conv & ~dv,
            "chattering": np.where(dv, nan, chattering),
            "rmse_force": np.where(dv, nan, rmse_force),
            "rmse_force_all": np.where(dv, nan, rmse_all),
            "nrmse_force": np.where(dv, nan, nrmse),
            "rmse_omega": np.where(dv, nan, rmse_omega),
            "diverged": dv.copy(),
            "t_diverged": np.where(dv, t[np.maximum(self.div_idx, 0)] - t[0], nan),
            "band": np.broadcast_to(self.band[:, None], dv.shape).copy(),
        }
        return out
