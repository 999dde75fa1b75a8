"""The options of the metrics and what they fix for a trajectory (:mod:`smo.metrics` has
the definitions): :class:`MetricOptions`, and the sample step, hold, force scale, band,
error-split filter, scoring window and divergence bounds they give. Shared by the
whole-array oracle :func:`smo.metrics.evaluate`, the streaming accumulator
(:mod:`smo.streaming`) and the force events (:mod:`smo.events`)."""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from models.errors import InputError
from models.validate import check_choice, check_number, check_positive, distinct

__all__ = [
    "EVENT_SOURCES",
    "MetricOptions",
    "sample_step",
    "hold_samples",
    "force_scale",
    "band_of",
    "lowpass_sos",
    "window_sample",
    "divergence_bounds",
]

#: where :func:`event_times` takes the events from (``MetricOptions.events``)
EVENT_SOURCES: tuple[str, ...] = ("auto", "meta", "detect", "none")


@dataclasses.dataclass(frozen=True)
class MetricOptions:
    """Metric definitions (module docstring; defaults from docs/metrics.md).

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
        ref_s, dk_s = distinct(ref, float(d[k]))
        raise InputError(
            f"trajectory time steps must be even (median step {ref_s} s, relative "
            f"tolerance 1e-6); step {k}->{k + 1} at t={t[k]:g} s is {dk_s} s"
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
    from scipy import signal  # lazy: scipy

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


def check_run(t: np.ndarray, opts: MetricOptions) -> float:
    """Refuse a time base the metrics cannot score (uneven steps, a cutoff at or above
    the Nyquist rate, a window with no samples) before any run; returns the step ``dt``.

    Raises
    ------
    InputError
        As :func:`sample_step`, :func:`lowpass_sos` and :func:`window_sample`.
    """
    dt = sample_step(t)
    lowpass_sos(opts.fc, dt)
    window_sample(np.asarray(t, dtype=float), opts.window_start)
    return dt


def divergence_bounds(
    opts: MetricOptions, omega: np.ndarray, fz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-wheel ``(force_bound, omega_bound)``, each (4,) (module docstring)."""
    fb = np.maximum(opts.force_bound_factor * np.max(fz, axis=0), opts.force_bound_min)
    ob = opts.omega_bound_factor * np.max(np.abs(omega), axis=0) + opts.omega_bound_abs
    return fb, ob
