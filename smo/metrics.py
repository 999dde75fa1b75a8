r"""Metrics v3 (docs/metrics.md): the definitions, and :func:`evaluate`.

A *lane* is one wheel of one estimate (one gain setting). :func:`evaluate` scores any
estimate history with these definitions on whole arrays, an oracle written apart on
purpose; the streaming accumulator of :func:`smo.observe` (:mod:`smo.streaming` and the
compiled :mod:`smo.kernel`, both on the per-sample laws of :mod:`smo.laws`) computes the
same numbers in O(lanes) memory, and the tests hold them equal to 1e-9. The options and
what they fix for a trajectory live in :mod:`smo.metric_options`, the force events in
:mod:`smo.events` (both importable from here).

Samples and the error split
---------------------------
The run has N samples :math:`t_0 .. t_{N-1}`, evenly spaced by
:math:`\Delta t = (t_{N-1} - t_0)/(N-1)`; the estimate at sample k is the observer state
at :math:`t_k`. Times below are seconds after :math:`t_0`; :math:`T = t_{N-1} - t_0` is
the run length. Per lane, with the true force :math:`F_k` and the estimate
:math:`\hat F_k`:

.. math::

    e_k = \hat F_k - F_k, \qquad \bar e = \mathrm{LP}(e), \qquad \tilde e = e - \bar e

where LP is the 2nd-order Butterworth low-pass at ``fc`` (``scipy.signal.butter(2, fc,
fs=1/dt, output="sos")`` run causally by ``sosfilt`` from a zero initial state; ``fc``
must be below the Nyquist rate), so :math:`\bar e_0 = b_0 e_0`: an error present at
:math:`t_0` enters :math:`\bar e` as a step, and :math:`\tilde e` starts with it (a
start transient of about ``1/(2 fc)``, which ``window_start`` leaves out of the scores of
a lane that never converges).

The fast part :math:`\tilde e = (1 - H) e` is the *complement* of that Butterworth, not a
Butterworth high-pass: with :math:`x = f/f_c`,
:math:`|1 - H| = x\sqrt{x^2 + 2}/\sqrt{1 + x^4}`, which at the default 10 Hz passes 29 %
of a 2 Hz error, 73 % of a 5 Hz one, 122 % at 10 Hz and peaks at 127 % near 12.7 Hz
(computed from the filter at 1 kHz in docs/metrics.md, and tested): slow errors reach
``chattering`` and ``fast_rms`` in proportion, not only the ripple above ``fc``.

``force_scale`` :math:`S` [N]
    :math:`\sqrt{\mathrm{mean}_{k,w} F_{k,w}^2}` over the N samples and the four wheels:
    one number per trajectory (a rear wheel that only rolls does not blow up a ratio).
``band`` [N]
    :math:`\max(` ``band_abs`` :math:`,` ``band_rel`` :math:`\cdot S)`, per trajectory
    (``band_abs`` when :math:`S = 0`).
*in band*
    sample k with :math:`|\bar e_k| \le` ``band`` (a non-finite error is divergence,
    below, not a band question).
*holds from j*
    samples :math:`j .. j + H` are all in band, :math:`H` = ``round(hold / dt)`` (so the
    band holds over ``hold`` seconds). The window must lie inside the run,
    :math:`j + H \le N - 1`, and, for an event's recovery, inside the event's interval.
``t_conv`` [s], ``converged``
    :math:`t_{j_c} - t_0` for the first :math:`j_c` the band holds from; ``converged`` =
    such a :math:`j_c` exists. Otherwise ``t_conv`` = :math:`T` and ``converged`` False
    (a run shorter than ``hold`` never converges). Events do not interrupt this search.

Force events and recovery
-------------------------
Event times [s, on the trajectory's clock ``t``] come from :func:`event_times`:
``traj.meta["events"]`` when the key is there (an empty list means "none"), else
:func:`detect_events` on the true force (``MetricOptions.events`` can force either, or
none). :func:`event_samples` maps them onto samples:

* time :math:`\tau` -> :math:`k` = the first sample with :math:`t_k \ge \tau` (to
  1e-9 dt, so an event on a sample time is that sample);
* events at :math:`k = 0` are dropped (the start-up is ``t_conv``'s), and so are events
  with :math:`k + H > N - 1` (closer than ``hold`` to the end: their recovery cannot be
  judged);
* an event less than ``hold`` after the previous kept one (:math:`k - k_{prev} \le H`)
  is merged into it (dropped): its interval could not hold the window.

The kept events :math:`k_1 < \dots < k_n` (``n_events``) split the run into intervals
:math:`I_i = [k_i, e_i]`, :math:`e_i = k_{i+1} - 1` (:math:`e_n = N - 1`).

``t_recover`` of event i [s]
    :math:`t_j - t_{k_i}` for the first :math:`j \ge k_i` the band holds from with
    :math:`j + H \le e_i`: the estimate has caught up before the next event. If there is
    none the event is *not recovered* and counts its whole interval,
    :math:`t_{k_{i+1}} - t_{k_i}` (the last: :math:`t_{N-1} - t_{k_i}`).
``t_recover_max`` [s]
    The largest ``t_recover`` (0 without events).
``events_recovered``
    How many events are recovered.
``t_settle`` [s]
    :math:`\max(` ``t_conv`` :math:`,` ``t_recover_max`` :math:`)`: the convergence time
    tuning minimises (:math:`T` for a lane that never converged).
``settled``
    ``converged`` and every event recovered.

Errors after convergence
------------------------
The *scoring window* is :math:`k \ge j_0`, :math:`j_0 = j_c` for a converged lane, else
the first sample with :math:`t_k - t_0 \ge` ``window_start`` (a window start past the
run's last sample is refused).

``chattering`` [N] (v3)
    :math:`\sqrt{\mathrm{mean}_{k \in Q} \tilde e_k^2}` over the lane's *quiet samples*
    :math:`Q = \{k \ge j_c\} \cap` the truth's quiet mask (:mod:`smo.quiet`: no force
    event within ``[t_ev - 50 ms, t_ev + hold + 0.1 s]``, no fast content of the truth's
    own within 0.1 s): the estimate's own ripple (switching, quantisation, noise), not
    its lag at force steps. Undefined (NaN) when ``quiet_s`` < 1 s, and for a lane that
    never converges (its :math:`Q` is empty).
``quiet_s`` [s]
    :math:`|Q| \Delta t` (0 for a lane that never converges).
``fast_rms`` [N]
    :math:`\sqrt{\mathrm{mean}_{k \ge j_0} \tilde e_k^2}`: v2's "chattering", kept for
    continuity. It measures how well the truth's fast content is followed (a lag at a
    brake step is in it), not chattering.
``rmse_force`` [N]
    :math:`\sqrt{\mathrm{mean}_{k \ge j_0} e_k^2}`, transients after events included
    (lag costs).
``nrmse_force`` [%]
    ``100 rmse_force / S`` (NaN when :math:`S = 0`). See :data:`NRMSE_LIMIT`.
``nrmse_load`` [%]
    ``100 rmse_force / mean_k Fz`` of the wheel (the v1 ``nrmse_force``; NaN when the
    mean load is not > 0).
``rmse_omega`` [rad/s]
    :math:`\sqrt{\mathrm{mean}_k (\hat\omega_k - \omega_k)^2}` over the whole run (NaN
    when :func:`evaluate` gets no ``omega_hat``).

Divergence
----------
A lane diverges at its first sample with a non-finite :math:`\hat F`, :math:`|e| >`
``force_bound`` (:math:`\max(` ``force_bound_factor`` :math:`\max_k F_z,`
``force_bound_min`` :math:`)` of the wheel) or, with an :math:`\hat\omega`, a
non-finite one or :math:`|\hat\omega - \omega| >` ``omega_bound``
(``omega_bound_factor`` :math:`\max_k |\omega| +` ``omega_bound_abs``). Then
``diverged`` = True, ``t_diverged`` = that sample's time, ``converged`` = ``settled`` =
False, ``t_conv`` = ``t_settle`` = :math:`T`, ``events_recovered`` = 0 and every other
metric NaN (``force_scale``, ``band`` and ``n_events`` describe the trajectory and
stay). :func:`smo.observe` freezes such a lane; its neighbours are untouched.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas loads on first use
    import pandas as pd  # lazy: pandas

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory

from .events import detect_events, event_samples, event_times
from .metric_options import (
    EVENT_SOURCES,
    MetricOptions,
    band_of,
    divergence_bounds,
    force_scale,
    hold_samples,
    lowpass_sos,
    sample_step,
    window_sample,
)
from .quiet import QUIET, truth_quiet

__all__ = [
    "METRIC_COLUMNS",
    "NRMSE_LIMIT",
    "EVENT_SOURCES",
    "MetricOptions",
    "band_of",
    "divergence_bounds",
    "detect_events",
    "evaluate",
    "evaluate_events",
    "event_samples",
    "event_times",
    "force_scale",
    "hold_samples",
    "lowpass_sos",
    "sample_step",
    "window_sample",
]

#: per-lane metric columns of :func:`evaluate` and ``Result.metrics`` (after ``setting,
#: wheel``): the public contract (docs/architecture.md) first, then the extras
METRIC_COLUMNS: tuple[str, ...] = (
    "t_conv",
    "t_recover_max",
    "t_settle",
    "chattering",
    "quiet_s",
    "fast_rms",
    "rmse_force",
    "nrmse_force",
    "nrmse_load",
    "force_scale",
    "rmse_omega",
    "converged",
    "diverged",
    "settled",
    "n_events",
    "events_recovered",
    "band",
    "t_diverged",
)

#: Default "tracks Fx" limit on ``nrmse_force`` [% of the force scale S], for tuning's
#: constraint and the claims: a lane tracks Fx if its ``nrmse_force`` is at most this.
#: Measured with v2 on the ten shipped scenarios (dt = 1 ms, ideal encoder):
#:
#: * the zero estimator: 135-147 % on the worst wheel of every scenario (it must be about
#:   100 % or more: S is the RMS over the wheels, so one wheel's RMS is at least S), and
#:   >= 40 % on every wheel whose RMS force exceeds 100 N (drive-cycle's rear wheels);
#: * the truth delayed by 20 ms: <= 7.1 %; by 50 ms: <= 15.7 %; by 100 ms: 26-28 % on
#:   brake, drive-cycle and brake-in-turn (<= 14 % elsewhere): lag on a brake edge costs;
#: * the paper presets where they converge (chicanes, straight-60; init as in the preset
#:   or ls-slope): FOSMO-60 1.7-3.0 %, FOSMO-80 6.4-11.7 %, SOSMO-80 7.0-15.1 %, Levant's
#:   rule 3.5-6.9 %; SOSMO-60 never converges (47-451 %). On the braking scenarios every
#:   paper preset diverges on some wheel.
#:
#: 20 % fails the zero estimator by a factor of 2 on every loaded wheel and of 7 on the
#: worst one, passes an estimate that lags by 50 ms everywhere and every converging
#: paper preset on the chicanes, and fails a 100 ms lag on hard braking.
NRMSE_LIMIT: float = 20.0


# -- the direct (whole-array) reference ------------------------------------------------
def _as_lanes(name: str, x: Any, n: int) -> np.ndarray:
    """``(N, 4)`` or ``(N, B, 4)`` -> ``(N, B, 4)`` float array."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 2:
        a = a[:, None, :]
    if a.ndim != 3 or a.shape[0] != n or a.shape[2] != 4:
        raise InputError(f"{name} must have shape ({n}, 4) or ({n}, B, 4), got {a.shape}")
    return a


class _Setup:
    """What every lane of one trajectory shares (scale, band, H, events, window, bounds)."""

    def __init__(self, traj: Trajectory, opts: MetricOptions) -> None:
        t = traj.t
        self.t, self.N = t, t.size
        self.dt = sample_step(t)
        self.T = float(t[-1] - t[0])
        self.scale = force_scale(traj.fx)
        self.band = band_of(opts, self.scale)
        self.H = hold_samples(opts, self.dt)
        self.sos = lowpass_sos(opts.fc, self.dt)
        self.k_window = window_sample(t, opts.window_start)
        self.events = event_samples(t, event_times(traj, opts), self.H)
        self.ends = np.append(self.events[1:] - 1, self.N - 1).astype(np.int64)
        self.mean_fz = np.mean(traj.fz, axis=0)
        self.force_bound, self.omega_bound = divergence_bounds(opts, traj.omega, traj.fz)
        self.quiet = truth_quiet(traj, opts)  # (N, 4): the truth's quiet samples


def _first_hold(held: np.ndarray, lo: int, hi: int) -> int:
    """First ``j`` in ``[lo, hi]`` with ``held[j]``, else -1."""
    if hi < lo:
        return -1
    seg = held[lo : hi + 1]
    return lo + int(np.argmax(seg)) if seg.any() else -1


def _lane(
    s: _Setup, e: np.ndarray, ebar: np.ndarray, d: np.ndarray | None, w: int
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """Metrics of one lane from its whole history (module docstring, literally).

    ``e`` force error (N,), ``ebar`` its low-pass, ``d`` the spin-rate error (N,) or
    None, ``w`` the wheel. Returns the row, ``t_recover`` and ``recovered`` per event.
    """
    t, N, H, T = s.t, s.N, s.H, s.T
    n_ev = s.events.size
    bad = ~np.isfinite(e) | ~(np.abs(e) <= s.force_bound[w])
    if d is not None:
        bad |= ~(np.abs(d) <= s.omega_bound[w])
    if bad.any():
        k = int(np.argmax(bad))
        nan = math.nan
        row = dict.fromkeys(METRIC_COLUMNS, nan)
        row.update(
            t_conv=T, t_settle=T, converged=False, diverged=True, settled=False,
            n_events=n_ev, events_recovered=0, t_diverged=float(t[k] - t[0]), quiet_s=0.0,
            force_scale=s.scale, band=s.band,
        )  # fmt: skip
        return row, np.full(n_ev, nan), np.zeros(n_ev, dtype=bool)
    # held[j]: the band holds on samples j .. j + H (j = 0 .. N - 1 - H)
    out = np.concatenate([[0], np.cumsum(~(np.abs(ebar) <= s.band))])
    held = out[H + 1 :] == out[: N - H] if N > H else np.zeros(0, dtype=bool)
    j_c = _first_hold(held, 0, N - 1 - H)
    converged = j_c >= 0
    t_conv = float(t[j_c] - t[0]) if converged else T
    t_rec = np.empty(n_ev)
    rec = np.zeros(n_ev, dtype=bool)
    for i, (k, end) in enumerate(zip(s.events.tolist(), s.ends.tolist())):
        j = _first_hold(held, k, end - H)
        rec[i] = j >= 0
        stop = j if rec[i] else (end + 1 if i + 1 < n_ev else N - 1)
        t_rec[i] = t[stop] - t[k]
    t_rec_max = float(t_rec.max()) if n_ev else 0.0
    j0 = j_c if converged else s.k_window
    et = e - ebar
    rmse = math.sqrt(np.mean(e[j0:] ** 2))
    q = s.quiet[j_c:, w] if converged else np.zeros(0, dtype=bool)
    quiet_s = float(q.sum()) * s.dt
    defined = quiet_s >= QUIET.quiet_min - 1e-9 * s.dt
    chattering = math.sqrt(np.mean(et[j_c:][q] ** 2)) if converged and defined else math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        row = {
            "t_conv": t_conv,
            "t_recover_max": t_rec_max,
            "t_settle": max(t_conv, t_rec_max),
            "chattering": chattering,
            "quiet_s": quiet_s,
            "fast_rms": math.sqrt(np.mean(et[j0:] ** 2)),
            "rmse_force": rmse,
            "nrmse_force": 100.0 * rmse / s.scale if s.scale > 0 else math.nan,
            "nrmse_load": 100.0 * rmse / s.mean_fz[w] if s.mean_fz[w] > 0 else math.nan,
            "force_scale": s.scale,
            "rmse_omega": math.sqrt(np.mean(d**2)) if d is not None else math.nan,
            "converged": converged,
            "diverged": False,
            "settled": converged and bool(rec.all()),
            "n_events": n_ev,
            "events_recovered": int(rec.sum()),
            "band": s.band,
            "t_diverged": math.nan,
        }
    return row, t_rec, rec


def _run(traj: Trajectory, fx_hat: Any, omega_hat: Any, options: Any):
    from scipy import signal  # lazy: scipy

    if not isinstance(traj, Trajectory):
        raise InputError(f"traj must be a models.Trajectory, got {type(traj).__name__}")
    opts = MetricOptions.coerce(options)
    s = _Setup(traj, opts)
    F = _as_lanes("fx_hat", fx_hat, s.N)
    W = None if omega_hat is None else _as_lanes("omega_hat", omega_hat, s.N)
    if W is not None and W.shape != F.shape:
        raise InputError(f"omega_hat must have the shape of fx_hat {F.shape}, got {W.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        E = F - traj.fx[:, None, :]
        Ebar = signal.sosfilt(s.sos, np.where(np.isfinite(E), E, 0.0), axis=0)
        D = None if W is None else W - traj.omega[:, None, :]
    lanes = []
    for b in range(F.shape[1]):
        for w in range(4):
            d = None if D is None else D[:, b, w]
            lanes.append((b, w, *_lane(s, E[:, b, w], Ebar[:, b, w], d, w)))
    return s, lanes


def evaluate(
    traj: Trajectory,
    fx_hat: np.ndarray,
    omega_hat: np.ndarray | None = None,
    *,
    options: MetricOptions | dict[str, Any] | None = None,
) -> pd.DataFrame:
    """Score any estimate history with the v3 metrics (module docstring).

    The plain whole-array implementation: per lane, ``scipy.signal.sosfilt`` for the
    error split and run lengths from a cumulative count of out-of-band samples. It is
    the reference :func:`smo.observe`'s streaming metrics are tested against.

    Parameters
    ----------
    traj : Trajectory
        Ground truth (``fx``, ``omega``, ``fz``, ``meta["events"]``).
    fx_hat : ndarray, shape (N, 4) or (N, B, 4)
        Force estimate [N] of B settings (B = 1 for ``(N, 4)``).
    omega_hat : ndarray, same shape, optional
        Spin-rate estimate [rad/s]; without it ``rmse_omega`` is NaN and only the force
        can diverge.
    options : MetricOptions or dict, optional

    Returns
    -------
    pandas.DataFrame
        One row per setting x wheel (setting-major, wheels FL, FR, RL, RR): ``setting,
        wheel`` and :data:`METRIC_COLUMNS`, as ``Result.metrics``.

    Examples
    --------
    >>> evaluate(traj, np.zeros_like(traj.fx))  # the zero estimator  # doctest: +SKIP
    """
    import pandas as pd  # lazy: pandas

    _, lanes = _run(traj, fx_hat, omega_hat, options)
    rows = [{"setting": b, "wheel": WHEELS[w], **row} for b, w, row, _, _ in lanes]
    return _typed(pd.DataFrame(rows, columns=["setting", "wheel", *METRIC_COLUMNS]))


def evaluate_events(
    traj: Trajectory,
    fx_hat: np.ndarray,
    omega_hat: np.ndarray | None = None,
    *,
    options: MetricOptions | dict[str, Any] | None = None,
) -> pd.DataFrame:
    """Per-event recovery of :func:`evaluate`'s lanes.

    Returns
    -------
    pandas.DataFrame
        One row per setting x wheel x kept event: ``setting, wheel, event`` (0-based),
        ``t_event`` [s after t_0], ``t_recover`` [s], ``recovered`` (module docstring;
        NaN / False for a diverged lane). Empty without events.
    """
    import pandas as pd  # lazy: pandas

    s, lanes = _run(traj, fx_hat, omega_hat, options)
    t_ev = s.t[s.events] - s.t[0]
    rows = [
        {
            "setting": b,
            "wheel": WHEELS[w],
            "event": i,
            "t_event": float(t_ev[i]),
            "t_recover": float(tr[i]),
            "recovered": bool(ok[i]),
        }
        for b, w, _, tr, ok in lanes
        for i in range(t_ev.size)
    ]
    cols = ["setting", "wheel", "event", "t_event", "t_recover", "recovered"]
    return pd.DataFrame(rows, columns=cols)


def _typed(df: pd.DataFrame) -> pd.DataFrame:
    """Column dtypes shared by :func:`evaluate` and ``Result.metrics``."""
    for c in ("converged", "diverged", "settled"):
        df[c] = df[c].astype(bool)
    for c in ("n_events", "events_recovered"):
        df[c] = df[c].astype(np.int64)
    return df
