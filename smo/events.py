"""Force events (:mod:`smo.metrics`, "Force events and recovery"): where they come from
(:func:`event_times`: ``traj.meta["events"]`` or :func:`detect_events` on the truth) and
the samples they are kept at (:func:`event_samples`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from models.errors import InputError
from models.trajectory import Trajectory
from models.validate import check_number

from .metric_options import MetricOptions, force_scale, lowpass_sos, sample_step

__all__ = ["detect_events", "event_times", "event_samples"]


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
    from scipy import signal  # lazy: scipy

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
