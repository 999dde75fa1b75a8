r"""The metrics of :mod:`smo.metrics` (v3), streamed: O(lanes) memory, updated per chunk.

:func:`smo.observe` advances the observers a chunk of ``m`` samples at a time; after
each chunk :meth:`StreamingMetrics.update` folds that chunk into per-lane accumulators,
and :meth:`StreamingMetrics.finalize` returns the same numbers as
:func:`smo.metrics.evaluate` on the full history (to rounding; tested to 1e-9, times to
the same sample). Lanes are wheel-major: chunk arrays are ``(m, 4, B)``, per-lane
results ``(4, B)``.

The per-sample laws are those of :mod:`smo.laws`, the compiled kernel's too: the errors
(:func:`~smo.laws.force_error`, :func:`~smo.laws.rate_error`), the fast part, the
divergence test (:func:`~smo.laws.within_bounds`), the band test
(:func:`~smo.laws.out_of_band`) and the scores from the sums (:func:`~smo.laws.scores`)
are called on whole ``(m, 4, B)`` chunks, since none of them recurs in time. What does
recur is streamed in chunk form here, the kernel doing it sample by sample: the biquad
of the error split (:func:`~smo.laws.lowpass`; here one BLAS ``gemv`` per sample over
all lanes, the same five products summed), and the streak searches of ``t_conv`` and the
recoveries (:func:`~smo.laws.startup`, :func:`~smo.laws.recovery`; here per segment,
below).

How the definitions stream
--------------------------
* The error split runs along time in :class:`SOSFilter` with its state carried across
  chunks: the force error is written into the filter's input buffer and the filter
  yields :math:`\bar e`.
* One number per lane carries the band test: ``lb``, the last out-of-band sample seen
  (-1: none). The start-up streak starts at ``lb + 1`` and the current event's at
  ``max(lb + 1, k_i)``; a streak that starts at ``j`` is held once sample ``j + H`` is
  reached in band. Each chunk is cut at the event samples and at the window start
  (segments); the test is exact when a segment holds at most ``H + 1`` samples, which
  :func:`chunk_size` guarantees: a streak that starts inside a segment cannot also end
  in it, so each streak end is checked in exactly one segment, against the first
  out-of-band row of that segment.
* Sums of :math:`e^2`, :math:`\tilde e^2` and :math:`\tilde e^2` on the truth's quiet
  samples (:mod:`smo.quiet`; v3's chattering) are kept from the streak start (reset to
  the sum after the last out-of-band row) and from ``t_conv`` on once converged; those of
  :math:`e^2` and :math:`\tilde e^2` from ``window_start`` on for lanes that never
  converge. The quiet samples from ``t_conv`` on are counted from the mask at the end.
"""

from __future__ import annotations

import numpy as np

from models.errors import InputError

from . import laws
from .events import event_samples
from .metric_options import (
    MetricOptions,
    band_of,
    divergence_bounds,
    force_scale,
    hold_samples,
    lowpass_sos,
    window_sample,
)
from .quiet import QUIET, quiet_count, quiet_mask

__all__ = ["SOSFilter", "StreamingMetrics", "chunk_size"]


def chunk_size(requested: int | None, lanes: int, hold: int, budget: int = 1 << 17) -> int:
    """Samples per chunk.

    Default: about ``budget`` lane-samples per chunk (1 MiB per float64 state row block,
    so the chunk stays in the L2 cache), between 8 and 512. Always at most ``hold + 1``
    (exact streaming band test, see the module docstring).
    """
    c = requested if requested is not None else max(8, min(512, budget // max(lanes, 1)))
    if c < 1:
        raise InputError(f"chunk must be >= 1 samples, got {c}")
    return int(min(c, hold + 1))


class SOSFilter:
    r"""Cascaded biquads run along time, chunk by chunk, for lanes of one shape.

    Direct form I per section with the coefficients of ``sos`` (``a0`` divided out):

    .. math:: y_i = b_0 x_i + b_1 x_{i-1} + b_2 x_{i-2} - a_1 y_{i-1} - a_2 y_{i-2}

    Input and output of a section are interleaved in one buffer, ``Z[i] = [x_i, y_i]``,
    so the five terms of one sample are five consecutive rows ``Z[i-2], Z[i-1], x_i``
    and the sample is a single matrix-vector product (BLAS ``gemv``) over all lanes. Same
    transfer function and zero initial state as ``scipy.signal.sosfilt(sos, x)``; equal
    to it up to rounding.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
    shape : tuple
        Lane shape, e.g. ``(4, B)``.
    chunk : int
        Largest chunk length.
    """

    def __init__(self, sos: np.ndarray, shape: tuple[int, ...], chunk: int) -> None:
        self.shape = tuple(shape)
        self.sections = []
        for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=float):
            # coefficients of the rows [x_-2, y_-2, x_-1, y_-1, x_0]
            coef = np.array([b2, -a2, b1, -a1, b0]) / a0
            self.sections.append((coef, np.zeros((chunk + 2, 2) + self.shape)))

    def input_buffer(self, m: int) -> np.ndarray:
        """Where the caller writes the next ``m`` input samples, ``(m,) + shape`` (a
        strided view; avoids a copy)."""
        return self.sections[0][1][2 : 2 + m, 0]

    def run(self, m: int) -> np.ndarray:
        """Filter the ``m`` samples in :meth:`input_buffer`; returns the output,
        ``(m,) + shape``.

        The returned array (and the input buffer) are views, valid until the next call.
        """
        dot, L = np.dot, int(np.prod(self.shape))
        prev = self.sections[0][1]
        for coef, Z in self.sections:
            if Z is not prev:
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


def _sumsq(x: np.ndarray) -> np.ndarray:
    """``sum_i x[i]**2`` over the first axis."""
    return np.einsum("i...,i...->...", x, x)


class StreamingMetrics:
    """Accumulates the v3 metrics of ``L = 4 B`` lanes chunk by chunk.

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
    events : sequence of float
        Force-event times on the clock of ``t`` [s]
        (:func:`smo.metrics.event_times`); mapped with
        :func:`smo.metrics.event_samples`.
    """

    def __init__(
        self,
        t: np.ndarray,
        fx: np.ndarray,
        omega: np.ndarray,
        fz: np.ndarray,
        B: int,
        opts: MetricOptions,
        chunk: int,
        events: np.ndarray | tuple[float, ...] = (),
    ) -> None:
        self.opts = opts
        self.t = t
        self.N = N = t.size
        self.dt = dt = float((t[-1] - t[0]) / (N - 1))
        self.fx, self.omega = fx, omega
        self.B = B
        self.H = H = hold_samples(opts, dt)
        if chunk > H + 1:
            raise InputError(f"chunk {chunk} must be <= hold/dt + 1 = {H + 1}")
        self.scale = force_scale(fx)
        self.band = band_of(opts, self.scale)
        self.mean_fz = np.mean(fz, axis=0)
        fbound, obound = divergence_bounds(opts, omega, fz)
        self.fbound, self.obound = fbound[:, None], obound[:, None]
        # screens for the chunk's sums of squared errors: sum <= this implies every
        # |e| < bound despite the rounding of the squares (see :meth:`update`)
        shrink = 1.0 - 8.0 * np.finfo(float).eps
        self.fbound2_screen = self.fbound**2 * shrink
        self.obound2_screen = self.obound**2 * shrink
        self.k_window = window_sample(t, opts.window_start)
        self.events = event_samples(t, events, H)
        # the truth's quiet samples (metrics v3), per wheel; as a float to mask products
        self.quiet = quiet_mask(t, fx, events, opts)
        self.quiet_f = self.quiet.astype(float)[:, :, None]
        self.ends = np.append(self.events[1:] - 1, N - 1).astype(np.int64)
        # segment boundaries: event samples and the window start
        self._cuts = np.unique(np.append(self.events, self.k_window))
        shape = (4, B)
        self.filter = SOSFilter(lowpass_sos(opts.fc, dt), shape, chunk)
        self.lb = np.full(shape, -1, dtype=np.int64)  # last out-of-band sample
        self.conv = np.full(shape, -1, dtype=np.int64)  # j_c, -1: not (yet) converged
        self.rec = np.full((self.events.size,) + shape, -1, dtype=np.int64)  # recovery j
        # sums of [e^2, etilde^2, etilde^2 on quiet samples]: since the streak start and
        # since j_c; of [e^2, etilde^2] since window_start
        self.streak = np.zeros((3,) + shape)
        self.post = np.zeros((3,) + shape)
        self.win = np.zeros((2,) + shape)
        self.omega_sq = np.zeros(shape)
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
            Force [N] and spin-rate [rad/s] estimates at those samples; ``m <= chunk``.

        Returns
        -------
        (wheel_idx, setting_idx) : tuple of ndarray
            Lanes that diverged in this chunk (to be frozen by the caller).

        Notes
        -----
        Cost per chunk, each a pass over the ``(m, 4, B)`` chunk: one difference each
        for force and spin rate, the filter (one BLAS ``gemv`` per sample, see
        :class:`SOSFilter`), the fast part and the sums of squares of the three errors;
        the band test touches only the lanes still looking for ``t_conv`` or for the
        current event's recovery. The divergence bounds are screened on the chunk sums
        of squares: a sum of non-negative terms rounds to at least its largest term, so
        a lane whose sum is within the bound (the omega bound shrunk by a few ulps for
        the square) has no sample beyond it. Only the lanes that fail the screen are
        checked sample by sample, with the exact per-sample test.
        """
        m = omega_hat.shape[0]
        e = self.filter.input_buffer(m)
        with np.errstate(all="ignore"):
            e[...] = laws.force_error(fx_hat, self.fx[c0 : c0 + m, :, None])
            d = laws.rate_error(omega_hat, self.omega[c0 : c0 + m, :, None])
            dsum = _sumsq(d)
            self.omega_sq += dsum
            ebar = self.filter.run(m)
            et = laws.fast_part(e, ebar)
            cuts = self._cuts[(self._cuts > c0) & (self._cuts < c0 + m)] - c0
            bounds = [0, *cuts.tolist(), m]
            esum = np.zeros(self.diverged.shape)
            for r0, r1 in zip(bounds[:-1], bounds[1:]):
                esum += self._segment(c0, r0, r1, e, et, ebar)
            screen = ~(esum <= self.fbound2_screen) | ~(dsum <= self.obound2_screen)
            newly = screen & ~self.diverged
            if not newly.any():
                return np.empty(0, np.int64), np.empty(0, np.int64)
            wi, bi = np.nonzero(newly)
            ee = e[:, wi, bi]
            dd = d[:, wi, bi]
            cond = ~laws.within_bounds(ee, dd, self.fbound[wi, 0], self.obound[wi, 0])
            hit = cond.any(axis=0)
            wi, bi, cond = wi[hit], bi[hit], cond[:, hit]
            self.div_idx[wi, bi] = c0 + np.argmax(cond, axis=0)
            self.diverged[wi, bi] = True
        return wi, bi

    def _segment(
        self, c0: int, r0: int, r1: int, e: np.ndarray, et: np.ndarray, ebar: np.ndarray
    ) -> np.ndarray:
        """Band bookkeeping and sums over chunk rows ``r0 .. r1 - 1`` (no event or window
        start strictly inside; at most ``H + 1`` rows). Returns the segment's sum of
        :math:`e^2` per lane, ``(4, B)``."""
        s0, s1 = c0 + r0, c0 + r1 - 1  # global first and last sample
        n = r1 - r0
        eq = laws.quiet_part(self.quiet_f[s0 : s1 + 1], et[r0:r1])
        sums = np.stack([_sumsq(e[r0:r1]), _sumsq(et[r0:r1]), _sumsq(eq)])  # (3, 4, B)
        if s0 >= self.k_window:
            self.win += sums[:2]
        done = self.conv >= 0
        np.add(self.post, sums, out=self.post, where=done)
        i = int(np.searchsorted(self.events, s0, side="right")) - 1  # current event
        need = ~done
        if i >= 0:
            need |= self.rec[i] < 0
        need &= ~self.diverged
        n_need = int(np.count_nonzero(need))
        if not n_need:
            return sums[0]
        # flat lane views; the lanes that need the band test, gathered when few
        L = need.size
        eb2 = ebar[r0:r1].reshape(n, L)
        if n_need * 4 > L:
            pos = np.arange(L)
        else:
            pos = np.flatnonzero(need)
            eb2 = eb2[:, pos]
        bad = laws.out_of_band(eb2, self.band)  # (n, k)
        anyb = bad.any(axis=0)
        end_bad = bad[-1]
        H = self.H
        lb_all, conv_all = self.lb.reshape(-1), self.conv.reshape(-1)
        lb = lb_all[pos]
        ok = need.reshape(-1)[pos]
        pend = ok & (conv_all[pos] < 0)
        # streaks whose hold window ends (w = start + H) inside this segment: held if no
        # out-of-band row up to w; start-up streak from lb + 1, the current event's from
        # max(lb + 1, k_i)
        w_c = lb + 1 + H
        cand_c = pend & (w_c >= s0) & (w_c <= s1)
        if i >= 0:
            rec = self.rec[i].reshape(-1)
            j_e = np.maximum(lb + 1, self.events[i])
            w_e = j_e + H
            cand_e = ok & (rec[pos] < 0) & (w_e >= s0) & (w_e <= s1)
        else:
            cand_e = np.zeros_like(ok)
        hit = np.zeros_like(ok)
        for cand, w in ((cand_c, w_c), (cand_e, w_e if i >= 0 else w_c)):
            if not cand.any():
                continue
            c = np.flatnonzero(cand)
            rows = np.arange(n)[:, None] <= (w[c] - s0)
            held = ~(bad[:, c] & rows).any(axis=0)
            if cand is cand_c:
                hit[c[held]] = True
            else:
                rec[pos[c[held]]] = j_e[c[held]]
        streak, sums2 = self.streak.reshape(3, -1), sums.reshape(3, -1)
        if hit.any():
            ph = pos[hit]
            conv_all[ph] = lb[hit] + 1
            self.post.reshape(3, -1)[:, ph] = streak[:, ph] + sums2[:, ph]
        # streak sums of the lanes still looking for t_conv: continue; restart after the
        # segment (out of band at its last row); or restart after the last out-of-band row
        pend &= ~hit
        pc = pos[pend & ~anyb]
        streak[:, pc] += sums2[:, pc]
        streak[:, pos[pend & end_bad]] = 0.0
        mid = anyb & ~end_bad  # out of band inside, in band at the end
        last = np.full(pos.shape, n - 1)
        if mid.any():
            c = np.flatnonzero(mid)
            last[c] = n - 1 - np.argmax(bad[::-1, c], axis=0)
            sel = pend[c]
            if sel.any():
                c = c[sel]
                pr = pos[c]
                after = np.arange(n)[:, None] > last[c]
                for q, x in enumerate((e[r0:r1], et[r0:r1], eq)):
                    xs = x.reshape(n, L)[:, pr]
                    streak[q, pr] = np.einsum("ij,ij,ij->j", xs, xs, after)
        lb_all[pos[anyb]] = s0 + last[anyb]
        return sums[0]

    def finalize(self) -> dict[str, np.ndarray]:
        """Per-lane metrics, each ``(4, B)``; see :mod:`smo.metrics`."""
        N, t = self.N, self.t
        T = float(t[-1] - t[0])
        dv = self.diverged
        conv = (self.conv >= 0) & ~dv
        j_c = np.where(conv, self.conv, 0)
        t_conv = np.where(conv, t[j_c] - t[0], T)
        t_rec, recd = self.recovery()
        n_ev = self.events.size
        t_rec_max = t_rec.max(axis=0) if n_ev else np.zeros(dv.shape)
        n_rec = recd.sum(axis=0) if n_ev else np.zeros(dv.shape, dtype=np.int64)
        j0 = np.where(conv, j_c, self.k_window)
        sums = np.where(conv, self.post[:2], self.win)
        nq = np.where(conv, quiet_count(self.quiet, j_c), 0)
        quiet_s = nq * self.dt
        with np.errstate(all="ignore"):
            rmse, fast, nrmse, nrmse_load, rmse_omega = laws.scores(
                sums[0], sums[1], N - j0, self.omega_sq, N, self.scale, self.mean_fz[:, None]
            )
            defined = conv & (quiet_s >= QUIET.quiet_min - 1e-9 * self.dt)
            chat = laws.quiet_rms(self.post[2], nq, defined)
        nan = np.nan
        full = np.full(dv.shape, 1.0)
        return {
            "t_conv": np.where(dv, T, t_conv),
            "t_recover_max": np.where(dv, nan, t_rec_max),
            "t_settle": np.where(dv, T, np.maximum(t_conv, t_rec_max)),
            "chattering": np.where(dv, nan, chat),
            "quiet_s": np.where(dv, 0.0, quiet_s),
            "fast_rms": np.where(dv, nan, fast),
            "rmse_force": np.where(dv, nan, rmse),
            "nrmse_force": np.where(dv, nan, nrmse),
            "nrmse_load": np.where(dv, nan, nrmse_load),
            "force_scale": self.scale * full,
            "rmse_omega": np.where(dv, nan, rmse_omega),
            "converged": conv,
            "diverged": dv.copy(),
            "settled": conv & (n_rec == n_ev),
            "n_events": np.full(dv.shape, n_ev, dtype=np.int64),
            "events_recovered": np.where(dv, 0, n_rec).astype(np.int64),
            "band": self.band * full,
            "t_diverged": np.where(dv, t[np.maximum(self.div_idx, 0)] - t[0], nan),
        }

    def recovery(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t_recover, recovered)`` per kept event, each ``(n_events, 4, B)``
        (NaN / False for diverged lanes)."""
        t, ks = self.t, self.events
        if not ks.size:
            return np.zeros((0,) + self.diverged.shape), np.zeros((0,) + self.diverged.shape, bool)
        stop_unrec = np.append(ks[1:], self.N - 1)[:, None, None]
        recd = (self.rec >= 0) & ~self.diverged
        stop = np.where(self.rec >= 0, self.rec, stop_unrec)
        t_rec = t[stop] - t[ks][:, None, None]
        return np.where(self.diverged, np.nan, t_rec), recd
