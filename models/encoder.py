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
``random_phase``, else 0) and ``n`` is drawn once per tick; phases, noise and a ring's
pattern (below) come from three independent streams spawned from ``seed``. An incremental
encoder counts edges, hence the floor: the quantisation error ``phi - y`` (noise-free)
lies in ``[0, q)``. ``counts_per_rev=None`` means no quantisation.

Edge timing (``timer_rate``: an ABS unit's capture timer)
---------------------------------------------------------
ABS units do not count teeth at the sample instant: a capture timer time-stamps every
edge of the tone ring, and the angle at ``t_k`` is rebuilt from the last edge and the
last edge period. Edges sit at :math:`A_m = m q - \theta_j + d_{j,m}`, the ring's pattern
``d`` of pitch errors and runout (:mod:`models.ring`; zero for an ideal ring, e.g.
``abs-48-ideal``); the angle crosses edge ``m`` at :math:`t_m` (linear interpolation
between the trajectory's samples: its error is :math:`|\ddot\varphi| dt^2 / 8`, about
1e-5 rad at 100 rad/s^2 and 1 ms); the timer latches
:math:`\hat t_m = \lfloor t_m f \rfloor / f` (``f = timer_rate``). With the last two
edges ``a`` (at :math:`\hat t_a`) and ``b`` before it crossed in one direction ``s = +-1``
(a direction-sensing active sensor),

.. math::

    y_k = \operatorname{clip}\Big(A^0_a + s\,q\,\frac{t_k - \hat t_a}{\hat t_a - \hat t_b},
          \; q c_k - \theta_j, \; q (c_k + 1) - \theta_j\Big),

where ``c_k`` is the tooth the angle is in (the count of real edges crossed) and the
unit assigns edge ``a`` its nominal angle :math:`A^0_a = a q - \theta_j` (it assumes equal
pitch): the rebuilt angle never passes the next edge, nor goes back past the last one.
Before two edges, after a reversal (the last two crossings in opposite directions) and
for a zero period, ``y_k`` is the floor count :math:`q c_k - \theta_j`. On an ideal ring
(``d = 0``) at constant speed ``omega`` the error is below
``2 omega / f`` (each of the two time stamps is late by less than ``1 / f``); with
:math:`|\dot\omega| \le a` it is below :math:`a\,\tau (P + \tau / 2) + 2\omega/f`
(``P`` the last period, ``tau = t_k - t_a``): the period gives the mean speed over the
last tooth, and the angle is extrapolated from it. With a pattern ``d``, at constant
speed and before the clip, the error is exactly

.. math:: y_k - \varphi_k = -d_a - (\varphi_k - A_a)\,\frac{d_a - d_b}{q + d_a - d_b}

(within ``2 omega / f``): the edge's own offset, plus the period's error carried over
the tooth. Without ``timer_rate`` the sensor counts edges at the sample instant (the
floor above, at the real edges).

Start-up and steady state (:func:`angle_error`)
-----------------------------------------------
Before two edges the rebuild is the floor count, off by up to a tooth: those few
samples hold nearly all of an ideal ring's error variance over a whole run (21-65 % of
the ring as made's, ``docs/ring.md``). The error is therefore
reported in two parts, the start-up (the samples before each wheel's second edge) and
the steady state (the rest), and a Kalman filter's ``r`` is the steady state's
(:func:`steady_variance`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import limits, ring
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
    pitch_error : float
        Standard deviation of the ring's single pitch error as a fraction of the pitch, in
        ``[0, 0.02]`` (:mod:`models.ring`); each wheel's pattern is drawn from ``seed``.
    runout : float
        Amplitude of the ring's once-per-revolution angle error [rad], in ``[0, 0.02]``
        (``e / R``, :mod:`models.ring`).
    """

    counts_per_rev: int | None = None
    noise_std: float = 0.0
    rate: float | None = None
    seed: int = 0
    random_phase: bool = True
    timer_rate: float | None = None
    pitch_error: float = 0.0
    runout: float = 0.0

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
        limits.check("Encoder", "pitch_error", self.pitch_error, "Encoder.pitch_error")
        limits.check("Encoder", "runout", self.runout, "Encoder.runout")
        if (self.pitch_error or self.runout) and c is None:
            raise InputError("Encoder.pitch_error and runout need counts_per_rev (a ring)")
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
        rng_noise = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(2)[1])
        q = self.resolution
        th = theta = self.phases()
        d = self.pattern()
        tick = self.ticks(t)
        held = np.flatnonzero(tick)
        if self.timer_rate is not None:
            y = np.stack(
                [
                    edge_timed(phi[:, j], t, q, float(th[j]), self.timer_rate, d[j])
                    for j in range(4)
                ],
                axis=1,
            )[held]
        elif q > 0:
            c = np.stack([tooth(phi[held, j], q, float(th[j]), d[j]) for j in range(4)], axis=1)
            y = q * c - theta
        else:
            y = phi[held]
        if self.noise_std > 0:
            y = y + rng_noise.normal(0.0, self.noise_std, size=y.shape)
        last = np.cumsum(tick) - 1  # index into the ticks of the last tick <= k
        return y[last]

    def phases(self) -> np.ndarray:
        """Each wheel's edge phase ``theta``, shape ``(4,)`` [rad]: uniform in ``[0, q)``
        from the first stream spawned from ``seed`` when ``random_phase``, else 0."""
        q = self.resolution
        if not (q > 0 and self.random_phase):
            return np.zeros(4)
        rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(2)[0])
        return rng.uniform(0.0, q, size=4)

    def pattern(self) -> list[np.ndarray | None]:
        """Each wheel's ring pattern ``d``, shape ``(counts_per_rev,)`` [rad]
        (:func:`models.ring.edge_offsets`, from the third stream spawned from ``seed``), or
        None per wheel for an ideal ring."""
        if not (self.pitch_error or self.runout):
            return [None] * 4
        rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(3)[2])
        n = int(self.counts_per_rev)  # type: ignore[arg-type]  # checked with the errors
        return list(ring.edge_offsets(n, self.pitch_error, self.runout, rng))

    def apply(self, traj: Trajectory) -> Trajectory:
        """``traj`` with ``phi`` replaced by the measured angles; ``meta["encoder"]`` set."""
        measured = self.measure(traj.phi, traj.t)
        return traj.replace(phi=measured, meta={**traj.meta, "encoder": self.to_meta()})


def tooth(phi: np.ndarray, q: float, theta: float, d: np.ndarray | None = None) -> np.ndarray:
    """The tooth ``c`` each angle is in: ``A_c <= phi < A_(c+1)`` with the ring's edges
    :math:`A_m = m q - \theta + d_{m \bmod n}` (module docstring), shape of ``phi``.

    ``d=None``: the nominal edges, ``floor((phi + theta) / q)``. A pattern moves no edge by
    half a pitch (:func:`models.ring.edge_offsets`), so the real tooth is the nominal one or
    a neighbour.
    """
    c = np.floor((phi + theta) / q)
    if d is None:
        return c
    n = d.size
    below = phi < _edge(c, q, theta, d, n)
    above = phi >= _edge(c + 1.0, q, theta, d, n)
    return c - below + above


def _edge(m: np.ndarray, q: float, theta: float, d: np.ndarray, n: int) -> np.ndarray:
    """The real angle of edge ``m`` (float array of integers)."""
    return m * q - theta + d[m.astype(np.int64) % n]


def edge_timed(
    phi: np.ndarray,
    t: np.ndarray,
    q: float,
    theta: float,
    f: float,
    d: np.ndarray | None = None,
) -> np.ndarray:
    """The angle an ABS unit rebuilds from time-stamped edges (module docstring).

    Parameters
    ----------
    phi : ndarray, shape (N,)
        True angle of one wheel at the sample times [rad].
    t : ndarray, shape (N,)
        Sample times [s], increasing.
    q : float
        Nominal edge pitch ``2 pi / counts_per_rev`` [rad].
    theta : float
        The wheel's edge phase in ``[0, q)`` [rad].
    f : float
        Capture timer rate [Hz].
    d : ndarray, shape (counts_per_rev,), optional
        The ring's edge offsets [rad] (:mod:`models.ring`); None: an ideal ring.

    Returns
    -------
    ndarray, shape (N,)
        The rebuilt angle at each sample [rad].
    """
    c = tooth(phi, q, theta, d)  # the tooth the angle is in (real edges crossed)
    dc = np.diff(c)
    k = np.flatnonzero(dc)  # intervals [t_k, t_k+1] in which edges are crossed
    n = np.abs(dc[k]).astype(np.int64)
    iv = np.repeat(k, n)  # the interval of each crossing, in time order
    j = np.arange(iv.size) - np.repeat(np.cumsum(n) - n, n)  # 0, 1, .. within an interval
    s = np.sign(dc[iv])
    m = np.where(s > 0, c[iv] + 1.0 + j, c[iv] - j)  # forward: c+1, c+2..; back: c, c-1..
    a = m * q - theta  # the edges' nominal angles (what the unit assumes)
    real = a if d is None else _edge(m, q, theta, d, d.size)  # where the edges are
    te = t[iv] + (real - phi[iv]) / (phi[iv + 1] - phi[iv]) * (t[iv + 1] - t[iv])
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


@dataclass(frozen=True)
class AngleError:
    """A sensor's angle error ``y - phi`` on one run, start-up and steady state apart.

    Each wheel's steady-state mean is removed from all its samples (a constant offset of
    the angle is no error for a wheel-speed observer).

    Attributes
    ----------
    startup_rms : float -- RMS over the start-up samples of all wheels [rad] (NaN: none).
    steady_rms : float -- ``sqrt(steady_var)`` [rad].
    steady_var : float -- the wheels' mean of each wheel's mean square [rad^2].
    startup_samples : float -- start-up samples per wheel (mean of the four).
    startup_share : float -- the start-up's part of the run's total square error [-].
    """

    startup_rms: float
    steady_rms: float
    steady_var: float
    startup_samples: float
    startup_share: float


def startup(enc: Encoder, phi: np.ndarray) -> np.ndarray:
    """Boolean ``(N, 4)``: the samples before each wheel's second edge crossing, where
    an edge-timed rebuild is the floor count (module docstring); all False for a sensor
    without edges. The edges are the real ones (:func:`tooth`)."""
    phi = np.asarray(phi, dtype=float)
    if enc.counts_per_rev is None:
        return np.zeros(phi.shape, dtype=bool)
    q, th, d = enc.resolution, enc.phases(), enc.pattern()
    c = np.stack([tooth(phi[:, j], q, float(th[j]), d[j]) for j in range(4)], axis=1)
    crossed = np.cumsum(np.abs(np.diff(c, axis=0, prepend=c[:1])), axis=0)
    return crossed < 2


def angle_error(enc: Encoder, phi: np.ndarray, t: np.ndarray) -> AngleError:
    """The error of ``enc``'s reading of the true angles ``phi`` ``(N, 4)`` at ``t``
    ``(N,)``: start-up (:func:`startup`) and steady state (the other samples) apart."""
    phi = np.asarray(phi, dtype=float)
    e = enc.measure(phi, t) - phi
    start = startup(enc, phi)
    steady = ~start
    if not steady.any(axis=0).all():
        raise InputError("angle_error: a wheel never passes its start-up (two edges)")
    mean = np.array([e[steady[:, j], j].mean() for j in range(4)])
    sq = (e - mean) ** 2
    var = float(np.mean([sq[steady[:, j], j].mean() for j in range(4)]))
    total = float(sq.sum())
    return AngleError(
        startup_rms=float(np.sqrt(sq[start].mean())) if start.any() else math.nan,
        steady_rms=math.sqrt(var),
        steady_var=var,
        startup_samples=float(start.sum()) / 4.0,
        startup_share=float(sq[start].sum()) / total if total > 0 else 0.0,
    )


def steady_variance(
    enc: Encoder, trajectories: Sequence[Trajectory], seeds: Sequence[int] = range(4)
) -> float:
    """The steady-state error variance [rad^2] of ``enc``, averaged over ``trajectories``
    and the encoder ``seeds`` (edge phases, ring patterns): a Kalman filter's ``r`` for
    the sensor class (``smo/presets/kalman-abs48.toml``)."""
    v = [
        angle_error(dataclasses.replace(enc, seed=s), tr.phi, tr.t).steady_var
        for tr in trajectories
        for s in seeds
    ]
    return float(np.mean(v))


#: Named sensors (docs/sensors.md, "Sensor classes"): an ideal one; ``abs-48``, an
#: ABS tone ring of 48 teeth as made (pitch errors 0.3 % and 3 mrad runout,
#: :mod:`models.ring`) read as ABS units read it (edges time-stamped by a 1 MHz capture
#: timer, the angle rebuilt from the last edge period assuming equal pitch);
#: ``abs-48-ideal``, the same ring without errors (a labelled reference); ``enc-2048``, an optical
#: encoder counting 2048 edges at the sample instant (quantisation only). Labelled stress
#: cases: ``abs-48-count`` (the ring's teeth counted at the sample instant: a sawtooth of
#: up to one tooth), ``abs-96`` (both edges counted) and ``enc-2048-noisy`` (1 mrad white
#: noise, more than its 0.89 mrad quantisation).
ENCODERS: dict[str, Encoder] = {
    "ideal": Encoder(),
    "abs-48": Encoder(
        counts_per_rev=48, timer_rate=1e6, pitch_error=ring.PITCH_ERROR, runout=ring.RUNOUT
    ),
    "abs-48-ideal": Encoder(counts_per_rev=48, timer_rate=1e6),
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
