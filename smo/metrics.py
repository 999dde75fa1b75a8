r"""Metrics v2 (DESIGN.md, "Metrics (v2)"): the definitions, and :func:`evaluate`.

A *lane* is one wheel of one estimate (one gain setting). :func:`evaluate` scores any
estimate history with these definitions on whole arrays; the streaming accumulator of
:func:`smo.observe` (:mod:`smo.streaming`) computes the same numbers chunk by chunk in
O(lanes) memory, and the tests hold the two equal to 1e-9.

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

``chattering`` [N]
    :math:`\sqrt{\mathrm{mean}_{k \ge j_0} \tilde e_k^2}`: the estimate's fast ripple
    around the truth (the truth's own fast content cancels in :math:`e`).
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

import dataclasses
import functools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas loads on first use
    import pandas as pd

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory
from models.validate import check_choice, check_number, check_positive

__all__ = [
    "METRIC_COLUMNS",
    "NRMSE_LIMIT",
    "EVENT_SOURCES",
    "MetricOptions",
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
#: wheel``): the DESIGN.md contract first, then the extras
METRIC_COLUMNS: tuple[str, ...] = (
    "t_conv",
    "t_recover_max",
    "t_settle",
    "chattering",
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

#: where :func:`event_times` takes the events from (``MetricOptions.events``)
EVENT_SOURCES: tuple[str, ...] = ("auto", "meta", "detect", "none")


@dataclasses.dataclass(frozen=True)
class MetricOptions:
    """Metric definitions (module docstring; defaults from DESIGN.md).

    Attributes
    ----------
    fc : float
        Cutoff of the error split :math:`\\bar e = LP(e)` [Hz] (10); below Nyquist.
    band_abs : float
        Absolute convergence band [N] (20).
    band_rel : float
        Band relative to the force scale S [-] (0.05).
    hold : float
        Time the band must hold [s] (0.5).
    window_start : float
        Start of the scoring window of a lane that never converges [s after t_0] (0.5:
        leaves out the start transient of the error filter's zero initial state).
    force_bound_factor, force_bound_min : float
        Divergence when ``|F_hat - F| > max(force_bound_factor * max Fz, force_bound_min)``
        of the wheel (10, 1e4 N: no tire force reaches 10x the load).
    omega_bound_factor, omega_bound_abs : float
        Divergence when ``|omega_hat - omega| > omega_bound_factor * max |omega| +
        omega_bound_abs`` of the wheel (10, 100 rad/s).
    events : str
        Source of the force events: ``"auto"`` (``meta["events"]`` if present, else
        :func:`detect_events`), ``"meta"`` (required), ``"detect"`` or ``"none"``.
    event_rate, event_fc, event_gap : float
        :func:`detect_events`' threshold [1/s] (2), low-pass cutoff [Hz] (5) and minimum
        gap [s] (0.5).
    """

    fc: float = 10.0
    band_abs: float = 20.0
    band_rel: float = 0.05
    hold: float = 0.5
    window_start: float = 0.5
    force_bound_factor: float = 10.0
    force_bound_min: float = 1e4
    omega_bound_factor: float = 10.0
    omega_bound_abs: float = 100.0
    events: str = "auto"
    event_rate: float = 2.0
    event_fc: float = 5.0
    event_gap: float = 0.5

    def __post_init__(self) -> None:
        own = "MetricOptions"
        check_positive(own, "fc", self.fc, unit="Hz")
        check_number(own, "band_abs", self.band_abs, lo=0.0, unit="N")
        check_number(own, "band_rel", self.band_rel, lo=0.0)
        check_number(own, "hold", self.hold, lo=0.0, unit="s")
        check_number(own, "window_start", self.window_start, lo=0.0, unit="s")
        check_positive(own, "force_bound_factor", self.force_bound_factor)
        check_number(own, "force_bound_min", self.force_bound_min, lo=0.0, unit="N")
        check_positive(own, "omega_bound_factor", self.omega_bound_factor)
        check_number(own, "omega_bound_abs", self.omega_bound_abs, lo=0.0, unit="rad/s")
        check_choice(own, "events", self.events, EVENT_SOURCES)
        check_positive(own, "event_rate", self.event_rate, unit="1/s")
        check_positive(own, "event_fc", self.event_fc, unit="Hz")
        check_number(own, "event_gap", self.event_gap, lo=0.0, unit="s")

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


# -- sample-level helpers shared with smo.streaming ------------------------------------
def sample_step(t: np.ndarray) -> float:
    """``dt = (t[-1] - t[0]) / (N - 1)`` of an evenly spaced time axis (N >= 2).

    Raises
    ------
    InputError
        Non-finite or non-increasing ``t``, or a step off the median by more than 1e-6
        (relative), naming the first such step.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"trajectory time t must have shape (N,) with N >= 2, got {t.shape}")
    d = np.diff(t)
    dt = float((t[-1] - t[0]) / (t.size - 1))
    if not np.all(np.isfinite(t)) or not dt > 0:
        raise InputError("trajectory time t must be finite and increasing")
    ref = float(np.median(d))
    bad = np.nonzero(np.abs(d - ref) > 1e-6 * ref)[0]
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"trajectory time steps must be even (median step {ref:g} s, relative "
            f"tolerance 1e-6); step {k}->{k + 1} at t={t[k]:g} s is {d[k]:.9g} s"
        )
    return dt


def hold_samples(opts: MetricOptions, dt: float) -> int:
    """``H = round(hold / dt)``: the band must hold at samples ``j .. j + H``."""
    return int(round(opts.hold / dt))


def force_scale(fx: np.ndarray) -> float:
    """``S = sqrt(mean(fx**2))`` over all samples and wheels [N]; ``fx`` (N, 4)."""
    fx = np.asarray(fx, dtype=float)
    return float(np.sqrt(np.mean(fx * fx)))


def band_of(opts: MetricOptions, scale: float) -> float:
    """``max(band_abs, band_rel * S)`` [N]."""
    return max(opts.band_abs, opts.band_rel * scale)


def lowpass_sos(fc: float, dt: float, order: int = 2) -> np.ndarray:
    """Butterworth low-pass at ``fc`` [Hz] for the step ``dt`` as second-order sections.

    Raises
    ------
    InputError
        ``fc`` at or above the Nyquist rate ``1 / (2 dt)``.
    """
    nyq = 0.5 / dt
    if not fc < nyq:
        raise InputError(f"fc {fc:g} Hz must be below the Nyquist rate {nyq:g} Hz of dt={dt:g} s")
    return _butter(float(fc), float(dt), int(order)).copy()


@functools.lru_cache(maxsize=64)
def _butter(fc: float, dt: float, order: int) -> np.ndarray:
    """``scipy.signal.butter`` (~8 ms a call: once per (fc, dt, order) and process)."""
    from scipy import signal  # lazy: startup

    return signal.butter(order, fc, btype="lowpass", fs=1.0 / dt, output="sos")


def window_sample(t: np.ndarray, window_start: float) -> int:
    """First sample with ``t_k - t_0 >= window_start`` (to 1e-9 dt).

    Raises
    ------
    InputError
        No such sample (the window would be empty).
    """
    dt = (t[-1] - t[0]) / (t.size - 1)
    k = int(np.searchsorted(t - t[0], window_start - 1e-9 * dt))
    if k >= t.size:
        raise InputError(
            f"MetricOptions.window_start {window_start:g} s leaves no samples in a run of "
            f"{t[-1] - t[0]:g} s"
        )
    return k


def divergence_bounds(
    opts: MetricOptions, omega: np.ndarray, fz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-wheel ``(force_bound, omega_bound)``, each (4,) (module docstring)."""
    fb = np.maximum(opts.force_bound_factor * np.max(fz, axis=0), opts.force_bound_min)
    ob = opts.omega_bound_factor * np.max(np.abs(omega), axis=0) + opts.omega_bound_abs
    return fb, ob


# -- force events ----------------------------------------------------------------------
def detect_events(
    t: np.ndarray,
    fx: np.ndarray,
    *,
    rate: float = 2.0,
    fc: float = 5.0,
    gap: float = 0.5,
) -> np.ndarray:
    r"""Force events found on the true force (for trajectories without ``meta["events"]``).

    The rule: low-pass each wheel's force with a 2nd-order Butterworth at ``fc`` run
    forwards and backwards (``scipy.signal.sosfiltfilt``, no lag), differentiate
    (``numpy.gradient``) and take the largest rate over the wheels relative to the force
    scale :math:`S` (:func:`force_scale`):

    .. math:: r_k = \max_w |\tfrac{d}{dt} \mathrm{LP}(F_{x,w})|_k \,/\, S

    An event is each sample where :math:`r` rises above ``rate`` (from at or below it at
    the sample before; sample 0 never counts), unless it is less than ``gap`` after the
    previous event. The zero-phase filter spreads a step over about ``1/fc``, so the
    event is found *before* a force step, never after it: up to 0.1 s before an ideal
    step, ~0.05 s before the scenarios' brake and throttle steps (whose force rises over
    the actuator lag); recovery is then measured from a little earlier. With the
    defaults (2 S/s, 5 Hz) the shipped scenarios' throttle and brake steps (peak ``r``
    10-15 /s) are found and their steady driving is not (chicanes: ``r`` < 0.6 /s);
    friction steps under a held acceleration demand barely change Fx (``mu-step``:
    ``r`` < 1 /s) and are not found.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Evenly spaced time [s], N >= 2.
    fx : ndarray, shape (N, 4)
        True longitudinal force [N].
    rate : float
        Threshold [1/s] (force-scale units per second), > 0.
    fc : float
        Low-pass cutoff [Hz], below Nyquist.
    gap : float
        Minimum time between two events [s], >= 0.

    Returns
    -------
    ndarray, shape (n_events,)
        Event times on the clock of ``t`` [s], increasing; empty for a constant or zero
        force.
    """
    from scipy import signal  # lazy: startup

    t = np.asarray(t, dtype=float)
    fx = np.asarray(fx, dtype=float)
    check_number("detect_events", "rate", rate, lo=0.0, lo_open=True, unit="1/s")
    check_number("detect_events", "gap", gap, lo=0.0, unit="s")
    dt = sample_step(t)
    if fx.shape != (t.size, 4):
        raise InputError(f"detect_events: fx must have shape ({t.size}, 4), got {fx.shape}")
    scale = force_scale(fx)
    if not scale > 0 or t.size < 16:
        return np.empty(0)
    sos = lowpass_sos(fc, dt)
    lp = signal.sosfiltfilt(sos, fx, axis=0)
    r = np.max(np.abs(np.gradient(lp, dt, axis=0)), axis=1) / scale
    above = r > rate
    onsets = np.flatnonzero(above[1:] & ~above[:-1]) + 1
    out: list[float] = []
    for k in onsets:
        if not out or t[k] - out[-1] >= gap - 1e-9 * dt:
            out.append(float(t[k]))
    return np.array(out)


def event_times(traj: Trajectory, opts: MetricOptions | None = None) -> np.ndarray:
    """The force events [s] of ``traj`` by ``opts.events`` (module docstring).

    Raises
    ------
    InputError
        ``events="meta"`` without the key, or ``meta["events"]`` not a list of finite
        numbers.
    """
    opts = MetricOptions.coerce(opts)
    src = opts.events
    if src == "none":
        return np.empty(0)
    has = "events" in traj.meta
    if src == "meta" and not has:
        raise InputError(
            'MetricOptions.events="meta" but the trajectory has no meta["events"]; '
            'use "auto" or "detect"'
        )
    if has and src in ("auto", "meta"):
        raw = traj.meta["events"]
        try:
            ev = np.asarray(raw, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            ev = np.array([np.nan])
        if not isinstance(raw, (list, tuple, np.ndarray)) or not np.all(np.isfinite(ev)):
            raise InputError(
                f'trajectory meta["events"] must be a list of finite times [s], got {raw!r}'
            )
        return np.sort(ev)
    return detect_events(
        traj.t, traj.fx, rate=opts.event_rate, fc=opts.event_fc, gap=opts.event_gap
    )


def event_samples(t: np.ndarray, times: Sequence[float] | np.ndarray, hold: int) -> np.ndarray:
    """Kept event samples ``k_1 < ... < k_n`` (module docstring, "Force events").

    Parameters
    ----------
    t : ndarray, shape (N,)
    times : sequence of float
        Event times on the clock of ``t`` [s], any order.
    hold : int
        ``H`` [samples].

    Returns
    -------
    ndarray of int64, shape (n,)
    """
    n = t.size
    dt = (t[-1] - t[0]) / (n - 1)
    ks = np.searchsorted(t, np.sort(np.asarray(times, dtype=float)) - 1e-9 * dt)
    kept: list[int] = []
    for k in ks.tolist():
        if k <= 0 or k + hold > n - 1:
            continue
        if kept and k - kept[-1] <= hold:
            continue
        kept.append(int(k))
    return np.array(kept, dtype=np.int64)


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
            n_events=n_ev, events_recovered=0, t_diverged=float(t[k] - t[0]),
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
    with np.errstate(divide="ignore", invalid="ignore"):
        row = {
            "t_conv": t_conv,
            "t_recover_max": t_rec_max,
            "t_settle": max(t_conv, t_rec_max),
            "chattering": math.sqrt(np.mean(et[j0:] ** 2)),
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
    from scipy import signal  # lazy: startup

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
    """Score any estimate history with the v2 metrics (module docstring).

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
    import pandas as pd  # lazy: startup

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
    import pandas as pd  # lazy: startup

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
