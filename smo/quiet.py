r"""Quiet samples (docs/metrics.md): where the truth leaves a lane's error alone.

The fast part is :math:`\tilde e = e - \mathrm{LP}(e) = (1 - H) e`, the complement of the
2nd-order Butterworth at ``fc`` (it passes 29 % at 2 Hz, 73 % at 5 Hz and 122 % at 10 Hz:
docs/metrics.md). v2's chattering (its RMS from ``t_conv`` on) measured lag: an
estimator that lags a brake step carries the step's own fast content in its error. v3
takes the chattering only where the *truth* is quiet, so it is the estimate's own ripple
(switching, quantisation, noise); tracking at events is ``t_recover``'s and
``nrmse_force``'s. The mask comes from the truth alone, the same for every estimator but
for the start (``k >= k_conv``, which each lane adds).

Per wheel, sample ``k`` is quiet by the truth unless

* it lies in ``[t_ev - pre, t_ev + hold + post]`` of a force event ``t_ev``
  (:func:`smo.events.event_times`, every event, merged or not; ``pre`` 50 ms, ``post``
  0.1 s, ``hold`` the band's), or
* it lies within ``margin`` (0.1 s) of a sample where the wheel's own fast content is
  above the floor, :math:`|F_k - \mathrm{LP}(F)_k| > \max(f_{abs}, f_{rel} S)`
  (2 N, 0.5 % of the force scale :math:`S`; LP the error split's Butterworth at ``fc``
  from a zero state, so the filter's start transient is not quiet either).

A lane's quiet samples are :math:`Q = \{k \ge k_{conv}\} \cap` that mask; ``quiet_s`` is
their time :math:`|Q| \Delta t`, and ``chattering`` is :math:`\sqrt{\mathrm{mean}_Q \tilde
e^2}`, undefined (NaN) when ``quiet_s`` < ``quiet_min`` (1 s).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from models.trajectory import Trajectory

from .events import event_times
from .metric_options import MetricOptions, force_scale, lowpass_sos, sample_step


@dataclasses.dataclass(frozen=True)
class QuietRule:
    """The constants of the quiet mask (module docstring; docs/metrics.md).

    Attributes
    ----------
    pre, post : float
        Left out before an event and after its hold [s] (0.05, 0.1).
    margin : float
        Left out around a sample of the truth's own fast content [s] (0.1).
    floor_abs, floor_rel : float
        The fast-content floor ``max(floor_abs, floor_rel S)`` [N, -] (2, 0.005).
    quiet_min : float
        Least quiet time for a defined chattering [s] (1).
    """

    pre: float = 0.05
    post: float = 0.1
    margin: float = 0.1
    floor_abs: float = 2.0
    floor_rel: float = 0.005
    quiet_min: float = 1.0


QUIET = QuietRule()


def dilate(mask: np.ndarray, n: int) -> np.ndarray:
    """``mask`` (shape ``(N, ...)``) widened by ``n`` samples on each side along axis 0."""
    if n <= 0 or not mask.any():
        return mask.copy()
    c = np.concatenate([np.zeros((1, *mask.shape[1:]), dtype=np.int64), np.cumsum(mask, 0)])
    N = mask.shape[0]
    k = np.arange(N)
    hi = np.minimum(k + n + 1, N)
    lo = np.maximum(k - n, 0)
    return (c[hi] - c[lo]) > 0


def truth_quiet(
    traj: Trajectory, options: MetricOptions | None = None, rule: QuietRule = QUIET
) -> np.ndarray:
    """The samples the truth of ``traj`` leaves quiet, per wheel (:func:`quiet_mask` with
    the trajectory's events, :func:`smo.events.event_times`); shape (N, 4), bool."""
    opts = MetricOptions.coerce(options)
    return quiet_mask(traj.t, traj.fx, event_times(traj, opts), opts, rule)


def quiet_mask(
    t: np.ndarray,
    fx: np.ndarray,
    events: np.ndarray | tuple[float, ...],
    options: MetricOptions | None = None,
    rule: QuietRule = QUIET,
) -> np.ndarray:
    """The samples the truth leaves quiet, per wheel (module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,)
    fx : ndarray, shape (N, 4) -- the true force [N].
    events : force-event times on the clock of ``t`` [s].

    Returns
    -------
    ndarray of bool, shape (N, 4)
    """
    from scipy import signal  # lazy: startup

    opts = MetricOptions.coerce(options)
    dt = sample_step(t)
    fx = np.asarray(fx, dtype=float)
    S = force_scale(fx)
    fast = np.abs(fx - signal.sosfilt(lowpass_sos(opts.fc, dt), fx, axis=0))
    loud = dilate(fast > max(rule.floor_abs, rule.floor_rel * S), int(round(rule.margin / dt)))
    quiet = ~loud
    tol = 1e-9 * dt
    for ev in np.asarray(events, dtype=float):  # on the clock of t, as the metrics take them
        quiet[(t >= ev - rule.pre - tol) & (t <= ev + opts.hold + rule.post + tol)] = False
    return quiet


def quiet_count(quiet: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Quiet samples from sample ``j`` to the end, per lane: ``quiet`` (N, 4) and ``j``
    (4, B) of first samples; returns (4, B) counts."""
    c = np.concatenate([np.zeros((1, 4), dtype=np.int64), np.cumsum(quiet, axis=0)])
    w = np.arange(4)[:, None]
    return c[-1][:, None] - c[j, w]
