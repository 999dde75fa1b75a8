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
    """

    counts_per_rev: int | None = None
    noise_std: float = 0.0
    rate: float | None = None
    seed: int = 0
    random_phase: bool = True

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
        y = phi[held]
        if q > 0:
            y = q * np.floor((y + theta) / q) - theta
        if self.noise_std > 0:
            y = y + rng_noise.normal(0.0, self.noise_std, size=y.shape)
        last = np.cumsum(tick) - 1  # index into the ticks of the last tick <= k
        return y[last]

    def apply(self, traj: Trajectory) -> Trajectory:
        """``traj`` with ``phi`` replaced by the measured angles; ``meta["encoder"]`` set."""
        measured = self.measure(traj.phi, traj.t)
        return traj.replace(phi=measured, meta={**traj.meta, "encoder": self.to_meta()})


#: Named sensors: an ideal one, ABS tone rings (48 teeth; 96 counting both edges) and a
#: 2048-count optical encoder, plus a noisy 2048 variant (1 mrad white noise).
ENCODERS: dict[str, Encoder] = {
    "ideal": Encoder(),
    "abs-48": Encoder(counts_per_rev=48),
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
