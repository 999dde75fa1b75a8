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
    ``chatter_cutoff`` Hz, initial filter state zero: the filter of
    ``scipy.signal.sosfilt``, equal to it up to rounding, run along time by
    :class:`HighPass` with its state carried across chunks), over the evaluation window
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


def chunk_size(requested: int | None, lanes: int, hold: int, budget: int = 1 << 17) -> int:
    """Samples per chunk.

    Default: about ``budget`` lane-samples per chunk (1 MiB per float64 state row block,
    so the chunk stays in the L2 cache), between 8 and 512. Always at most ``hold + 1``
    (exact streaming ``t_conv``, see the module docstring).
    """
    c = requested if requested is not None else max(8, min(512, budget // max(lanes, 1)))
    if c < 1:
        raise InputError(f"chunk must be >= 1 samples, got {c}")
    return int(min(c, hold + 1))


class HighPass:
    r"""Cascaded biquads run along time, chunk by chunk, for ``(4, B)`` lanes.

    Direct form I per section, with the numerator normalised by its first coefficient
    (:math:`b_0`, folded into :attr:`gain`):

    .. math:: y_i = x_i + r_1 x_{i-1} + r_2 x_{i-2} - a_1 y_{i-1} - a_2 y_{i-2}

    (for a Butterworth high-pass :math:`r_1 = -2, r_2 = 1`, so the input's level cancels
    before the recursion). Input and output of a section are interleaved in one buffer,
    ``Z[i] = [x_i, y_i]``, so the five terms of one sample are five consecutive rows
    ``Z[i-2], Z[i-1], x_i`` and the sample is a single matrix-vector product (BLAS
    ``gemv``) over all lanes. Same transfer function and zero initial state as
    ``scipy.signal.sosfilt(sos, x, zi=0)``; equal to it up to rounding.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
    shape : tuple
        Lane shape, ``(4, B)``.
    chunk : int
        Largest chunk length.
    """

    def __init__(self, sos: np.ndarray, shape: tuple[int, ...], chunk: int) -> None:
        self.shape = tuple(shape)
        self.sections = []
        self.gain = 1.0
        for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=float):
            self.gain *= b0 / a0
            # coefficients of the rows [x_-2, y_-2, x_-1, y_-1, x_0]
            coef = np.array([b2 / b0, -a2 / a0, b1 / b0, -a1 / a0, 1.0])
            self.sections.append((coef, np.zeros((chunk + 2, 2) + self.shape)))

    def input_buffer(self, m: int) -> np.ndarray:
        """Where the caller writes the next ``m`` input samples, ``(m,) + shape`` (a
        strided view; avoids a copy)."""
        return self.sections[0][1][2 : 2 + m, 0]

    def run(self, m: int) -> np.ndarray:
        """Filter the ``m`` samples in :meth:`input_buffer`; returns ``y / gain``,
        ``(m,) + shape``.

        The returned array is a view, valid until the next call.
        """
        dot, L = np.dot, int(np.prod(self.shape))
        prev = None
        for coef, Z in self.sections:
            if prev is not None:
                Z[2 : 2 + m, 0] = prev[2 : 2 + m, 1]
            flat = Z.reshape(Z.shape[0] * 2, L)  # rows x_0, y_0, x_1, y_1, ... (a view)
            for i in range(m):
                # y_i from rows x_{i-2}, y_{i-2}, x_{i-1}, y_{i-1}, x_i (buffer index i + 2)
                dot(coef, flat[2 * i : 2 * i + 5], out=flat[2 * i + 5])
            prev = Z
        out = prev[2 : 2 + m, 1]
        for _, Z in self.sections:
            Z[:2] = Z[m : m + 2]  # carry the last two inputs and outputs
        return out


class StreamingMetrics:
    """Accumulates the metrics of ``L = 4 B`` lanes chunk by chunk.

    ``dense_ratio``: when more than ``1/dense_ratio`` of the lanes need the whole chunk
    scanned for their last out-of-band sample (pending lanes in band at the chunk's last
    sample), the scan runs over all lanes at once, else on the gathered columns of
    those lanes (same result).

    Cost per chunk (what the design of :meth:`update` minimises, each a pass over the
    ``(m, 4, B)`` chunk): one difference each for omega and force, one sum of squares
    for both, the high-pass (one BLAS ``gemv`` per sample, see :class:`HighPass`) and
    its sum of squares; the band and divergence tests touch only one row or the few
    lanes that need more.

    Lanes are wheel-major: chunk arrays are ``(m, 4, B)``; per-lane results ``(4, B)``.

    Parameters
    ----------
    t : ndarray, shape (N,)
    fx, omega, fz : ndarray, shape (N, 4)
        Truth: force [N], spin rate [rad/s], normal load [N].
    B : int
        Number of settings.
    opts : MetricOptions
    chunk : int
        Largest chunk length passed to :meth:`update` (``<= H + 1``).
    """

    dense_ratio: int = 8

    def __init__(
        self,
        t: np.ndarray,
        fx: np.ndarray,
        omega: np.ndarray,
        fz: np.ndarray,
        B: int,
        opts: MetricOptions,
        chunk: int,
    ) -> None:
        from scipy import signal

        self.opts = opts
        self.t = t
        self.N = N = t.size
        self.dt = dt = float((t[-1] - t[0]) / (N - 1))
        self.fx, self.omega = fx, omega
        self.B = B
        self.H = hold_samples(opts, dt)
        if chunk > self.H + 1:
            raise InputError(f"chunk {chunk} must be <= hold/dt + 1 = {self.H + 1}")
        self.band = np.maximum(opts.band_abs, opts.band_rel * np.max(np.abs(fx), axis=0))
        self.band2 = (self.band**2)[:, None]
        self.mean_fz = np.mean(fz, axis=0)
        self.force_bound = np.maximum(
            opts.force_bound_factor * np.max(fz, axis=0), opts.force_bound_min
        )
        self.omega_bound = (
            opts.omega_bound_factor * np.max(np.abs(omega), axis=0) + opts.omega_bound_abs
        )
        self.fbound2 = (self.force_bound**2)[:, None]
        self.obound = self.omega_bound[:, None]
        # screen for the chunk's sum of squared omega errors: sum <= this implies every
        # |d| < obound despite the rounding of d^2 (see :meth:`update`)
        self.obound2_screen = self.obound**2 * (1.0 - 8.0 * np.finfo(float).eps)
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
        self.hp = HighPass(self.sos, shape, chunk)
        self._E = np.empty((chunk, 2) + shape)  # errors [omega, force]
        self._sq = np.empty((chunk,) + shape)
        self._bad = np.empty((chunk,) + shape, dtype=bool)
        self.s0 = np.zeros(shape, dtype=np.int64)
        self.conv = np.full(shape, -1, dtype=np.int64)
        self.streak_sum = np.zeros(shape)
        self.post_sum = np.zeros(shape)
        self.total_sq = np.zeros(shape)
        self.omega_sq = np.zeros(shape)
        self.chatter_sq = np.zeros(shape)
        self.diverged = np.zeros(shape, dtype=bool)
        self.div_idx = np.full(shape, -1, dtype=np.int64)

    def force_buffer(self, m: int) -> np.ndarray:
        """``(m, 4, B)`` array to write the chunk's force estimate into before :meth:`update`."""
        return self.hp.input_buffer(m)

    def update(self, c0: int, omega_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Consume samples ``c0 .. c0 + m - 1``.

        The force estimate of those samples must already be in :meth:`force_buffer`.

        Parameters
        ----------
        c0 : int
            Global index of the chunk's first sample.
        omega_hat : ndarray, shape (m, 4, B)
            Spin-rate estimate at those samples; ``m <= chunk``.

        Returns
        -------
        (wheel_idx, setting_idx) : tuple of ndarray
            Lanes that diverged in this chunk (to be frozen by the caller).

        Notes
        -----
        The errors of omega and force share one ``(m, 2, 4, B)`` buffer: one difference
        pass each and one sum-of-squares pass for both; the squared force error is
        formed only where the band bookkeeping needs it. The divergence bounds are
        screened on the chunk sums of squares: a sum of non-negative terms rounds to at
        least its largest term, so a lane whose sum is within the bound (the omega bound
        shrunk by a few ulps for the square) has no sample beyond it. Only the lanes
        that fail the screen are checked sample by sample, with the exact per-sample
        test.
        """
        m = omega_hat.shape[0]
        fx_hat = self.hp.input_buffer(m)
        E = self._E[:m]
        with np.errstate(all="ignore"):
            np.subtract(omega_hat, self.omega[c0 : c0 + m, :, None], out=E[:, 0])
            np.subtract(fx_hat, self.fx[c0 : c0 + m, :, None], out=E[:, 1])
            flat = E.reshape(m, -1)
            sums = np.einsum("ij,ij->j", flat, flat).reshape(E.shape[1:])  # [d^2, eF^2]
            ef, csum = E[:, 1], sums[1]
            self.omega_sq += sums[0]
            self.total_sq += csum
            screen = ~(sums[1] <= self.fbound2) | ~(sums[0] <= self.obound2_screen)
            newly = screen & ~self.diverged
            if newly.any():
                wi, bi = np.nonzero(newly)
                d = omega_hat[:, wi, bi] - self.omega[c0 : c0 + m, wi]
                e = ef[:, wi, bi]
                cond = ~(e * e <= self.fbound2[wi, 0]) | ~(np.abs(d) <= self.obound[wi, 0])
                hit = cond.any(axis=0)
                wi, bi, cond = wi[hit], bi[hit], cond[:, hit]
                self.div_idx[wi, bi] = c0 + np.argmax(cond, axis=0)
                self.diverged[wi, bi] = True
                newly = (wi, bi)
            else:
                newly = (np.empty(0, np.int64), np.empty(0, np.int64))
            # chattering: high-passed estimate over the window
            y = self.hp.run(m)
            r0 = max(0, self.k_chatter - c0)
            if r0 < m:
                h = y[r0:]
                self.chatter_sq += np.einsum("ijk,ijk->jk", h, h)
            self._band_update(c0, m, ef, csum)
        return newly

    def _band_update(self, c0: int, m: int, ef: np.ndarray, csum: np.ndarray) -> None:
        """Run-length test of the band over the chunk (exact for ``m <= H + 1``).

        ``ef`` is the chunk's force error ``(m, 4, B)``, ``csum`` its sum of squares.
        A sample is out of band when ``ef * ef > band**2``.

        Only what the streak bookkeeping needs is computed: a lane out of band at the
        chunk's last sample restarts there (one row tested); the full-chunk test is
        run only for the pending lanes in band at that sample (on all lanes at once
        when many, else on their gathered columns) and for the lanes whose hold
        window ends inside the chunk.
        """
        done = self.conv >= 0
        np.add(self.post_sum, csum, out=self.post_sum, where=done)
        nc = ~done & ~self.diverged
        if not nc.any():  # every lane converged or diverged: no band test needed
            return
        band2 = self.band2
        rows = np.arange(m)[:, None]
        # streaks whose hold window ends inside this chunk: converged if no bad sample
        # up to the window end
        cand = nc & (self.s0 + self.H < c0 + m)
        rest = nc
        if cand.any():
            wi, bi = np.nonzero(cand)
            r_end = self.s0[wi, bi] + self.H - c0
            e = ef[:, wi, bi]
            ok = ~((e * e > band2[wi, 0]) & (rows <= r_end)).any(axis=0)
            wi, bi = wi[ok], bi[ok]
            self.conv[wi, bi] = self.s0[wi, bi]
            self.post_sum[wi, bi] = self.streak_sum[wi, bi] + csum[wi, bi]
            rest = nc & (self.conv < 0)
        # out of band at the last sample: the streak restarts after the chunk
        last_bad = np.greater(ef[m - 1] * ef[m - 1], band2)
        end_bad = rest & last_bad
        self.s0[end_bad] = c0 + m
        self.streak_sum[end_bad] = 0.0
        # in band at the last sample: 1 + index of the last out-of-band sample (0: none)
        scan = rest & ~last_bad
        n_scan = int(np.count_nonzero(scan))
        if not n_scan:
            return
        if n_scan * self.dense_ratio > scan.size:  # many lanes: one pass over the chunk
            sq = np.multiply(ef, ef, out=self._sq[:m])
            bad = np.greater(sq, band2, out=self._bad[:m])
            rank = np.arange(1, m + 1, dtype=np.uint16 if m > 255 else np.uint8)[:, None, None]
            lfp1 = np.multiply(bad, rank, dtype=rank.dtype).max(axis=0)
            cont = scan & (lfp1 == 0)
            mid = scan & (lfp1 > 0)
            self.streak_sum[cont] += csum[cont]
            if mid.any():
                after = np.arange(m, dtype=rank.dtype)[:, None, None] >= lfp1
                # sum of sq over rows >= lfp1, row by row (x + 0.0 * ... adds exactly 0);
                # several times faster than np.sum(where=)
                tail = np.einsum("ijk,ijk->jk", sq, after)
                self.streak_sum[mid] = tail[mid]
                self.s0[mid] = c0 + lfp1[mid].astype(np.int64)
        else:  # few lanes: gather their columns
            wi, bi = np.nonzero(scan)
            sq = ef[:, wi, bi]
            sq *= sq
            bad = sq > band2[wi, 0]
            lfp1 = np.where(bad.any(axis=0), m - np.argmax(bad[::-1], axis=0), 0)
            c = lfp1 == 0
            self.streak_sum[wi[c], bi[c]] += csum[wi[c], bi[c]]
            wi, bi, start = wi[~c], bi[~c], lfp1[~c]
            if wi.size:
                keep = ~c
                self.streak_sum[wi, bi] = np.sum(sq[:, keep], axis=0, where=rows >= start)
                self.s0[wi, bi] = c0 + start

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
            chattering = abs(self.hp.gain) * np.sqrt(self.chatter_sq / (N - self.k_chatter))
        dv = self.diverged
        nan = np.nan
        return {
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
