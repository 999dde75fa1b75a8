r"""The metrics of :mod:`smo.metrics` (v3), streamed: O(lanes) memory, updated per chunk.

:func:`smo.observe` advances the observers a chunk of ``m`` samples at a time; after
each chunk :meth:`StreamingMetrics.update` folds that chunk into per-lane accumulators,
and :meth:`StreamingMetrics.finalize` returns the same numbers as
:func:`smo.metrics.evaluate` on the full history (to rounding; tested to 1e-9, times to
the same sample). Lanes are wheel-major: chunk arrays are ``(m, 4, B)``, per-lane
results ``(4, B)``.

Every formula is a law of :mod:`smo.laws`, the compiled kernel's too; this module only
decides where each law is evaluated:

* the laws without a time recursion (:func:`~smo.laws.force_error`,
  :func:`~smo.laws.rate_error`, :func:`~smo.laws.fast_part`,
  :func:`~smo.laws.quiet_part`, :func:`~smo.laws.out_of_band`,
  :func:`~smo.laws.within_bounds`) on whole ``(m, 4, B)`` chunks;
* the error split's biquad, :func:`~smo.laws.lowpass`, sample by sample on the
  ``(4, B)`` lanes (:class:`SOSFilter`), as the kernel runs it lane by lane: the same
  bits;
* the streak searches of ``t_conv`` and of the recoveries (:func:`~smo.laws.last_bad`,
  :func:`~smo.laws.converged`, :func:`~smo.laws.streak_reset`,
  :func:`~smo.laws.restart`, :func:`~smo.laws.recovery`) and the divergence sample
  (:func:`~smo.laws.diverged_at`) once per segment of a chunk, each at the one sample
  of the segment where it can change its lane's state (below).

How the recursions stream
-------------------------
* The error split runs along time in :class:`SOSFilter` with its state carried across
  chunks.
* Each chunk is cut at the event samples and at the window start (segments), and a
  segment holds at most ``H + 1`` samples (:func:`chunk_size`). One number per lane
  carries the band test: ``lb``, the last out-of-band sample seen (-1: none). Within a
  segment, with its out-of-band rows found by :func:`~smo.laws.out_of_band`:

  - ``lb`` changes last at the segment's last out-of-band row: :func:`~smo.laws.last_bad`
    there gives its value after the segment;
  - a streak that starts at ``j`` holds at ``held_at(j, H)`` if no sample from ``j`` to
    there is out of band. A streak that starts inside the segment (after an
    out-of-band row) cannot hold inside it (it is at most ``H + 1`` samples long), so
    the only one that can is the streak from before the segment (the start-up's from
    ``streak_start(lb)``, the current event's from ``recovery_start(lb, k_i)``), at its
    :func:`~smo.laws.held_at` sample if that lies in the segment before its first
    out-of-band row. :func:`~smo.laws.converged` and :func:`~smo.laws.recovery` are
    evaluated at that sample; at every other sample of the segment they keep their
    lane's state;
  - the streak sums restart at every out-of-band sample of a lane not converged: at the
    last one, :func:`~smo.laws.streak_reset` (after a convergence in the segment, which
    can only come before its first out-of-band row, there is none), the lane's sums
    :func:`~smo.laws.restart` and go on with the rows after it.

* One accumulator per lane holds the sums of :math:`e^2`, :math:`\tilde e^2` and
  :math:`\tilde e^2` on the truth's quiet samples (:mod:`smo.quiet`; v3's chattering)
  from the streak start, and from ``t_conv`` on once converged (as the kernel's);
  another those of :math:`e^2` and :math:`\tilde e^2` from ``window_start`` on for lanes
  that never converge. The quiet samples from ``t_conv`` on are counted from the mask at
  the end. Where a segment's rows of a wheel are all quiet, the quiet part is the fast
  part itself (:func:`~smo.laws.quiet_part` of 1 is the identity) and where none is, it
  is zero (a non-finite error is a diverged lane's, whose sums are discarded): the law
  runs only where the quiet mask changes inside a segment.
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

    Each sample of each section is :func:`smo.laws.lowpass` (direct form I, ``a0``
    divided out) on all lanes at once, the kernel's law:

    .. math:: y_i = b_0 x_i + b_1 x_{i-1} + b_2 x_{i-2} - a_1 y_{i-1} - a_2 y_{i-2}

    Input and output of a section are interleaved in one buffer, ``Z[i] = [x_i, y_i]``,
    so the law's five rows ``x_{i-2}, y_{i-2}, x_{i-1}, y_{i-1}, x_i`` of a sample are
    five consecutive rows of it (one stack, one :func:`smo.laws.dot`); the last two
    inputs and outputs are carried across chunks. Same transfer function and zero
    initial state as ``scipy.signal.sosfilt(sos, x)``, equal to it up to rounding, and to
    the compiled kernel's filter bit for bit.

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
            # the factors of the rows [x_-2, y_-2, x_-1, y_-1, x_0], as the kernel's
            coef = np.array([b2 / a0, -(a2 / a0), b1 / a0, -(a1 / a0), b0 / a0])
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
        lowpass, L = laws.lowpass, int(np.prod(self.shape))
        prev = self.sections[0][1]
        for coef, Z in self.sections:
            if Z is not prev:
                Z[2 : 2 + m, 0] = prev[2 : 2 + m, 1]
            flat = Z.reshape(Z.shape[0] * 2, L)  # rows x_0, y_0, x_1, y_1, ... (a view)
            for i in range(0, 2 * m, 2):
                # y from rows x_-2, y_-2, x_-1, y_-1, x_0 (buffer rows i .. i + 4)
                flat[i + 5] = lowpass(flat[i : i + 5], coef)
            prev = Z
        out = prev[2 : 2 + m, 1]
        for _, Z in self.sections:
            Z[:2] = Z[m : m + 2]  # carry the last two inputs and outputs
        return out


def _sumsq(x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``sum_i x[i]**2`` over the first axis."""
    return np.einsum("i...,i...->...", x, x, out=out)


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
        # the truth's quiet samples (metrics v3), per wheel; as a float to mask products,
        # and counted (quiet samples before k: _nquiet[k])
        self.quiet = quiet_mask(t, fx, events, opts)
        self.quiet_f = self.quiet.astype(float)[:, :, None]
        self._nquiet = np.concatenate([np.zeros((1, 4), np.int64), np.cumsum(self.quiet, 0)])
        self.ends = np.append(self.events[1:] - 1, N - 1).astype(np.int64)
        # segment boundaries: event samples and the window start
        self._cuts = np.unique(np.append(self.events, self.k_window))
        shape = (4, B)
        self.filter = SOSFilter(lowpass_sos(opts.fc, dt), shape, chunk)
        self.lb = np.full(shape, -1, dtype=np.int64)  # last out-of-band sample
        self.conv = np.full(shape, -1, dtype=np.int64)  # j_c, -1: not (yet) converged
        self.rec = np.full((self.events.size,) + shape, -1, dtype=np.int64)  # recovery j
        # sums of [e^2, etilde^2, etilde^2 on quiet samples] since the streak start (since
        # j_c once converged); of [e^2, etilde^2] since window_start
        self.post = np.zeros((3,) + shape)
        self.win = np.zeros((2,) + shape)
        self.omega_sq = np.zeros(shape)
        self.diverged = np.zeros(shape, dtype=bool)
        self.div_idx = np.full(shape, -1, dtype=np.int64)
        self._sums = np.empty((3,) + shape)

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
        for force and spin rate, the filter (:func:`smo.laws.lowpass` per sample), the
        fast part and the sums of squares of the errors; the band test touches only the
        lanes still looking for ``t_conv`` or for the current event's recovery. The
        divergence bounds are screened on the chunk sums of squares: a sum of
        non-negative terms rounds to at least its largest term, so a lane whose sum is
        within the bound (shrunk by a few ulps for the square) has no sample beyond it.
        Only the lanes that fail the screen are checked sample by sample, with
        :func:`smo.laws.within_bounds`, and :func:`smo.laws.diverged_at` at the first
        sample that fails it.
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
            fb, ob = self.fbound[wi, 0], self.obound[wi, 0]
            ok = laws.within_bounds(e[:, wi, bi], d[:, wi, bi], fb, ob)
            hit = ~ok.all(axis=0)
            wi, bi, ok = wi[hit], bi[hit], ok[:, hit]
            first = np.argmin(ok, axis=0)  # the first sample that fails the test
            self.div_idx[wi, bi] = laws.diverged_at(c0 + first, False, self.div_idx[wi, bi])
            self.diverged[wi, bi] = True
        return wi, bi

    def _quiet_sums(self, s0: int, s1: int, et: np.ndarray, out: np.ndarray) -> np.ndarray | None:
        """Sum of the squared quiet part of rows ``et`` (samples ``s0 .. s1``) into ``out``
        ``(4, B)``; returns the quiet part ``(n, 4, B)`` when some wheel's mask changes
        inside the segment (else None: the part is ``et`` or zero, wheel by wheel)."""
        nq = self._nquiet[s1 + 1] - self._nquiet[s0]  # quiet rows per wheel
        if ((nq == 0) | (nq == et.shape[0])).all():
            for w in range(4):
                if nq[w]:  # all quiet: quiet_part(1, et) is et
                    out[w] = self._sums[1, w]
                else:
                    out[w] = 0.0
            return None
        eq = laws.quiet_part(self.quiet_f[s0 : s1 + 1], et)
        _sumsq(eq, out=out)
        return eq

    @staticmethod
    def _before_bad(bad: np.ndarray, s0: int, *ks: np.ndarray) -> list[np.ndarray]:
        """For each array of samples ``k`` (one per lane of ``bad``, ``(n, k)``, rows from
        sample ``s0``): whether ``k`` lies in the rows before the lane's first out-of-band
        one. Only the lanes with some ``k`` in the rows are looked at."""
        n = bad.shape[0]
        inside = [(k >= s0) & (k < s0 + n) for k in ks]
        out = [np.zeros(bad.shape[1], dtype=bool) for _ in ks]
        cand = np.flatnonzero(np.logical_or.reduce(inside))
        if cand.size:
            rows = np.arange(n, 0, -1, dtype=np.int16)[:, None]
            first = n - np.max(np.take(bad, cand, axis=1) * rows, axis=0)  # n: none
            for k, ins, o in zip(ks, inside, out):
                o[cand] = ins[cand] & (k[cand] < s0 + first)
        return out

    def _segment(
        self, c0: int, r0: int, r1: int, e: np.ndarray, et: np.ndarray, ebar: np.ndarray
    ) -> np.ndarray:
        """Band bookkeeping and sums over chunk rows ``r0 .. r1 - 1`` (no event or window
        start strictly inside; at most ``H + 1`` rows). Returns the segment's sum of
        :math:`e^2` per lane, ``(4, B)``."""
        s0, s1 = c0 + r0, c0 + r1 - 1  # global first and last sample
        n = r1 - r0
        sums = self._sums
        _sumsq(e[r0:r1], out=sums[0])
        _sumsq(et[r0:r1], out=sums[1])
        eq = self._quiet_sums(s0, s1, et[r0:r1], sums[2])
        if s0 >= self.k_window:
            self.win += sums[:2]
        i = int(np.searchsorted(self.events, s0, side="right")) - 1  # current event
        need = self.conv < 0
        if i >= 0:
            need |= self.rec[i] < 0
        need &= ~self.diverged
        n_need = int(np.count_nonzero(need))
        post = self.post.reshape(3, -1)
        post += sums.reshape(3, -1)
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
        lb_all, conv_all = self.lb.reshape(-1), self.conv.reshape(-1)
        lb, conv = lb_all[pos], conv_all[pos]
        H = float(self.H)
        # the one sample where a streak from before the segment can hold, its held_at
        # sample, if it lies in the segment before its first out-of-band row
        k_c = laws.held_at(laws.streak_start(lb), H)
        if i >= 0:
            rec, k_ev = self.rec[i].reshape(-1), float(self.events[i])
            rc = rec[pos]
            k_r = laws.held_at(laws.recovery_start(lb, k_ev), H)
            at_c, at_r = self._before_bad(bad, s0, k_c, k_r)
            rec[pos] = laws.select(at_r, laws.recovery(k_r, lb, k_ev, rc, H), rc)
        else:
            (at_c,) = self._before_bad(bad, s0, k_c)
        conv = laws.select(at_c, laws.converged(k_c, lb, conv, H), conv)
        conv_all[pos] = conv
        # the last out-of-band row: lb's last change, where the streak sums restart
        anyb = bad.any(axis=0)
        last = np.full(pos.size, n - 1)
        mid = anyb & ~bad[-1]  # out of band inside, in band at the end
        if mid.any():
            c = np.flatnonzero(mid)
            rows = np.arange(1, n + 1, dtype=np.int16)[:, None]
            last[c] = np.max(np.take(bad, c, axis=1) * rows, axis=0) - 1
        lb_all[pos] = laws.last_bad(anyb, s0 + last, lb)
        # the streak sums restart at the last out-of-band row of a lane not converged and
        # go on with the rows after it
        reset = laws.streak_reset(conv, anyb)
        if reset.any():
            if pos.size < L:  # on every lane (a blend is cheaper than a scatter)
                full = np.zeros(L, dtype=bool)
                full[pos] = reset
                post[...] = laws.restart(full, post)
            else:
                post[...] = laws.restart(reset, post)
            c = np.flatnonzero(reset & mid)
            if c.size:
                pr = pos[c]
                after = np.arange(n)[:, None] > last[c]
                parts = [e[r0:r1], et[r0:r1]] + ([eq] if eq is not None else [])
                for q, x in enumerate(parts):
                    xs = np.take(x.reshape(n, L), pr, axis=1) * after
                    post[q, pr] = _sumsq(xs)
                if eq is None:  # the quiet part of each wheel is et or zero
                    quiet = self._nquiet[s1 + 1] - self._nquiet[s0] > 0
                    post[2, pr] = np.where(quiet[pr // self.B], post[1, pr], 0.0)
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
