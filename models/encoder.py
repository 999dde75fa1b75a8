r"""Wheel encoder model: sampling, quantisation and noise of the measured spin angle.

The observers see only the wheel angle ``phi`` (paper sec. 2); this module turns the
true angle of a :class:`~models.trajectory.Trajectory` into what a sensor reports.

Per wheel ``j`` and sample ``k`` (``q = 2 pi / counts_per_rev``):

.. math::

    y_k = q \left\lfloor \frac{\varphi(t_{k'}) + \theta_j}{q} \right\rfloor - \theta_j
          + n_{k'}, \qquad n \sim \mathcal N(0, \sigma^2),

where ``k'`` is the last sensor tick at or before ``k`` (sample-and-hold at ``rate``; every
sample is a tick when ``rate`` is None), ``theta_j`` in ``[0, q)`` is the wheel's edge phase
(where the ring's first edge sits relative to ``phi = 0``; drawn from ``seed`` when
``random_phase``, else 0) and ``n`` is drawn once per tick; phases and noise come from
two independent streams spawned from ``seed``. An incremental
encoder counts edges, hence the floor: the quantisation error ``phi - y`` (noise-free)
lies in ``[0, q)``. ``counts_per_rev=None`` means no quantisation.

Edge timing (``timer_rate``: an ABS unit's capture timer)
---------------------------------------------------------
ABS units do not count teeth at the sample instant: a capture timer time-stamps every
edge of the tone ring, and the angle at ``t_k`` is rebuilt from the last edge and the
last edge period. Edges sit at :math:`A_m = m q - \theta_j`; the angle crosses edge ``m``
at :math:`t_m` (linear interpolation between the trajectory's samples: its error is
:math:`|\ddot\varphi| dt^2 / 8`, about 1e-5 rad at 100 rad/s^2 and 1 ms); the timer
latches :math:`\hat t_m = \lfloor t_m f \rfloor / f` (``f = timer_rate``). With the last
two edges ``a`` (at :math:`\hat t_a`) and ``b`` before it crossed in one direction
``s = +-1`` (a direction-sensing active sensor),

.. math::

    y_k = \operatorname{clip}\Big(A_a + s\,q\,\frac{t_k - \hat t_a}{\hat t_a - \hat t_b},
          \; q c_k - \theta_j, \; q (c_k + 1) - \theta_j\Big),

where ``c_k`` is the tooth the angle is in (the floor count): the rebuilt angle never
passes the next edge, nor goes back past the last one. Before two edges, after a reversal
(the last two crossings in opposite directions) and for a zero period, ``y_k`` is the
floor count :math:`q c_k - \theta_j`. At constant speed ``omega`` the error is below
``2 omega / f`` (each of the two time stamps is late by less than ``1 / f``); with
:math:`|\dot\omega| \le a` it is below :math:`a\,\tau (P + \tau / 2) + 2\omega/f`
(``P`` the last period, ``tau = t_k - t_a``): the period gives the mean speed over the
last tooth, and the angle is extrapolated from it. Without ``timer_rate`` the sensor
counts edges at the sample instant (the floor above).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import limits
from .errors import InputError
from .trajectory import Trajectory


@dataclass(frozen=True)
class Encoder:
    """An angle sensor on each of the four wheels (module docstring for the law).

    Parameters
    ----------
    counts_per_rev : int or None
        Edges per revolution, in ``[1, 2**24]``, e.g. 48 for an ABS tone ring, 2048 for an
        optical encoder; None: no quantisation.
    noise_std : float
        Standard deviation of additive white Gaussian noise [rad], in ``[0, pi]``.
    rate : float or None
        Sample rate [Hz], in ``(0, 1e6]`` and at most the trajectory's rate ``1 / dt``;
        the value is held between ticks. None: every trajectory sample.

    The ranges and their reasons: :data:`models.limits.RANGES`.
    seed : int
        Seed of the noise and the edge phases (``numpy.random.default_rng``).
    random_phase : bool
        Draw each wheel's edge phase uniformly in ``[0, q)`` (True) or put an edge at
        ``phi = 0`` on every wheel (False).
    timer_rate : float or None
        Rate [Hz] of the capture timer that time-stamps each edge, in ``[1e3, 1e9]``; the
        angle is then rebuilt from the last edge and the last edge period (module
        docstring, "Edge timing"). None: edges counted at the sample instant.
    """

    counts_per_rev: int | None = None
    noise_std: float = 0.0
    rate: float | None = None
    seed: int = 0
    random_phase: bool = True
    timer_rate: float | None = None

    def __post_init__(self) -> None:
        c = self.counts_per_rev
        top = int(limits.RANGES["Encoder.counts_per_rev"].hi or 0)
        if c is not None and (
            isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 1 <= c <= top
        ):
            raise InputError(
                f"Encoder.counts_per_rev must be an integer in [1, {top}] or None, got {c!r}"
            )
        limits.check("Encoder", "noise_std", self.noise_std, "Encoder.noise_std")
        limits.check("Encoder", "rate", self.rate, "Encoder.rate")
        limits.check("Encoder", "timer_rate", self.timer_rate, "Encoder.timer_rate")
        if self.timer_rate is not None and c is None:
            raise InputError("Encoder.timer_rate needs counts_per_rev (edges to time-stamp)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise InputError(f"Encoder.seed must be an integer, got {self.seed!r}")

    @property
    def resolution(self) -> float:
        """Angle per count ``q = 2 pi / counts_per_rev`` [rad] (0 without quantisation)."""
        return 0.0 if self.counts_per_rev is None else 2.0 * math.pi / self.counts_per_rev

    def to_meta(self) -> dict[str, Any]:
        """JSON-able description (recorded in ``Trajectory.meta["encoder"]``)."""
        return dataclasses.asdict(self)

    def ticks(self, t: np.ndarray) -> np.ndarray:
        """Boolean ``(N,)`` mask of the samples at which the sensor takes a new reading.

        Sample 0 is always a tick; with a ``rate``, sample ``k`` is a tick when
        ``floor((t_k - t_0) rate)`` has grown since sample ``k - 1`` (a guard of 1e-6 of a
        sensor period absorbs round-off in ``t``).
        """
        t = np.asarray(t, dtype=float)
        if self.rate is None:
            return np.ones(t.shape, dtype=bool)
        idx = np.floor((t - t[0]) * self.rate + 1e-6)
        tick = np.empty(t.shape, dtype=bool)
        tick[0] = True
        tick[1:] = idx[1:] > idx[:-1]
        return tick

    def measure(self, phi: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Measured angles for true angles ``phi`` sampled at times ``t``.

        Parameters
        ----------
        phi : ndarray, shape (N, 4)
            True wheel angle [rad].
        t : ndarray, shape (N,)
            Sample times [s], increasing.

        Returns
        -------
        ndarray, shape (N, 4)
            The encoder's reading [rad] (module docstring).
        """
        phi = np.asarray(phi, dtype=float)
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.size < 1:
            raise InputError(f"encoder t must have shape (N,) with N >= 1, got {t.shape}")
        if phi.shape != (t.size, 4):
            raise InputError(f"encoder phi must have shape ({t.size}, 4), got {phi.shape}")
        dt = float(np.min(np.diff(t))) if t.size > 1 else math.inf
        if dt <= 0:
            raise InputError("encoder t must be strictly increasing")
        if self.rate is not None and t.size > 1:
            if self.rate > (1.0 + 1e-9) / dt:
                raise InputError(
                    f"Encoder.rate must be <= the trajectory's sample rate {1.0 / dt:g} Hz, "
                    f"got {self.rate:g}"
                )
        rng_phase, rng_noise = (
            np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(2)
        )
        q = self.resolution
        theta = rng_phase.uniform(0.0, q, size=4) if (q > 0 and self.random_phase) else 0.0
        tick = self.ticks(t)
        held = np.flatnonzero(tick)
        if self.timer_rate is not None:
            th = np.broadcast_to(theta, (4,))
            y = np.stack(
                [edge_timed(phi[:, j], t, q, float(th[j]), self.timer_rate) for j in range(4)],
                axis=1,
            )[held]
        elif q > 0:
            y = q * np.floor((phi[held] + theta) / q) - theta
        else:
            y = phi[held]
        if self.noise_std > 0:
            y = y + rng_noise.normal(0.0, self.noise_std, size=y.shape)
        last = np.cumsum(tick) - 1  # index into the ticks of the last tick <= k
        return y[last]

    def apply(self, traj: Trajectory) -> Trajectory:
        """``traj`` with ``phi`` replaced by the measured angles; ``meta["encoder"]`` set."""
        measured = self.measure(traj.phi, traj.t)
        return traj.replace(phi=measured, meta={**traj.meta, "encoder": self.to_meta()})


def edge_timed(phi: np.ndarray, t: np.ndarray, q: float, theta: float, f: float) -> np.ndarray:
    """The angle an ABS unit rebuilds from time-stamped edges (module docstring).

    Parameters
    ----------
    phi : ndarray, shape (N,)
        True angle of one wheel at the sample times [rad].
    t : ndarray, shape (N,)
        Sample times [s], increasing.
    q : float
        Edge pitch ``2 pi / counts_per_rev`` [rad].
    theta : float
        The wheel's edge phase in ``[0, q)`` [rad].
    f : float
        Capture timer rate [Hz].

    Returns
    -------
    ndarray, shape (N,)
        The rebuilt angle at each sample [rad].
    """
    c = np.floor((phi + theta) / q)  # the tooth the angle is in (floor count)
    dc = np.diff(c)
    k = np.flatnonzero(dc)  # intervals [t_k, t_k+1] in which edges are crossed
    n = np.abs(dc[k]).astype(np.int64)
    iv = np.repeat(k, n)  # the interval of each crossing, in time order
    j = np.arange(iv.size) - np.repeat(np.cumsum(n) - n, n)  # 0, 1, .. within an interval
    s = np.sign(dc[iv])
    m = np.where(s > 0, c[iv] + 1.0 + j, c[iv] - j)  # forward: c+1, c+2..; back: c, c-1..
    a = m * q - theta  # the edges' angles
    te = t[iv] + (a - phi[iv]) / (phi[iv + 1] - phi[iv]) * (t[iv + 1] - t[iv])
    tc = np.floor(te * f) / f  # the capture timer's count at each edge
    floor = q * c - theta
    last = np.searchsorted(iv, np.arange(t.size), side="left") - 1  # last edge before t_k
    y = floor.copy()
    ok = last >= 1
    kk = np.flatnonzero(ok)
    la = last[ok]
    lb = la - 1
    period = tc[la] - tc[lb]
    use = (s[la] == s[lb]) & (period > 0)
    kk, la, period = kk[use], la[use], period[use]
    ext = a[la] + s[la] * q * (t[kk] - tc[la]) / period
    y[kk] = np.minimum(np.maximum(ext, floor[kk]), floor[kk] + q)
    return y


#: Named sensors (docs/sensors.md, "Sensor classes"): an ideal one; ``abs-48``, an
#: ABS tone ring of 48 teeth read as ABS units read it (edges time-stamped by a 1 MHz
#: capture timer, the angle rebuilt from the last edge period); ``enc-2048``, an optical
#: encoder counting 2048 edges at the sample instant (quantisation only). Labelled stress
#: cases: ``abs-48-count`` (the ring's teeth counted at the sample instant: a sawtooth of
#: up to one tooth), ``abs-96`` (both edges counted) and ``enc-2048-noisy`` (1 mrad white
#: noise, more than its 0.89 mrad quantisation).
ENCODERS: dict[str, Encoder] = {
    "ideal": Encoder(),
    "abs-48": Encoder(counts_per_rev=48, timer_rate=1e6),
    "abs-48-count": Encoder(counts_per_rev=48),
    "abs-96": Encoder(counts_per_rev=96),
    "enc-2048": Encoder(counts_per_rev=2048),
    "enc-2048-noisy": Encoder(counts_per_rev=2048, noise_std=1e-3),
}


def encoder(name: str) -> Encoder:
    """The preset called ``name``; an unknown name raises ``InputError`` listing them."""
    try:
        return ENCODERS[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown encoder {name!r}; valid: {', '.join(ENCODERS)}") from None
