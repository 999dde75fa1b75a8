r"""Road friction along the road: surfaces over distance and an optional μ texture.

A scenario's road is a piecewise-constant friction profile over the road's ``x``
coordinate, either one ``mu`` for the whole road or ``surfaces = ((x_0, name_0),
(x_1, name_1), ...)`` with ``x_0 = 0`` read as ``-inf`` (the surface a car starts on
extends backwards). With ``mu_noise = s > 0`` a random texture multiplies it: 1 m cells
over ``[-50, 1950]`` m with values ``max(1 + s z_j, 0.05)``, ``z_j`` standard normal
drawn from the run's ``seed``, interpolated linearly between cell edges,

.. math:: \mu(x) = \mu_{seg(x)} \, \big(\tau_i + f (\tau_{i+1} - \tau_i)\big),
          \quad u = x + 50, \; i = \lfloor u \rfloor, \; f = u - i,

clamped to the texture's ends outside it. Each wheel reads the friction at its own hub
``x``, so a μ step reaches the front wheels before the rear ones. On a split-μ road
(``mu_split = q < 1``) a hub right of the line ``y = 0`` (``y < 0``) reads ``q μ(x)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .scenarios import Scenario
from .tire import surface

#: The texture's first cell edge [m] and its number of 1 m cells.
TEXTURE_X0 = -50.0
TEXTURE_CELLS = 2000
#: Smallest texture factor (no cell loses all its grip).
TEXTURE_MIN = 0.05


def friction_profile(sc: Scenario) -> tuple[tuple[float, float], ...]:
    """The scenario's ``((x_start, mu), ...)`` pieces, sorted by ``x_start`` [m]."""
    if sc.mu is not None:
        return ((0.0, float(sc.mu)),)
    return tuple((float(x), surface(name).mu) for x, name in sc.surfaces)


def texture(mu_noise: float, seed: int) -> np.ndarray:
    """Texture factors at the ``TEXTURE_CELLS + 1`` cell edges, shape ``(2001,)``.

    ``max(1 + mu_noise z, 0.05)`` with ``z ~ N(0, 1)`` from ``default_rng(seed)``; all
    ones for ``mu_noise = 0``.
    """
    if mu_noise <= 0:
        return np.ones(TEXTURE_CELLS + 1)
    rng = np.random.default_rng(seed)
    z = rng.standard_normal(TEXTURE_CELLS + 1)
    return np.clip(1.0 + mu_noise * z, TEXTURE_MIN, None)


class RoadFriction:
    """The friction lookup of ``n`` runs, called each step on the wheels' hub ``x``.

    Parameters
    ----------
    scenarios : sequence of Scenario, length n
        Their ``mu``, ``surfaces``, ``mu_noise`` and ``mu_split``.
    seeds : sequence of int, length n
        Texture seeds (used where ``mu_noise > 0``).

    Attributes
    ----------
    constant : ndarray, shape (n, 4) or None
        The friction when it does not depend on the position (one piece, no texture,
        no split).
    """

    def __init__(self, scenarios: Sequence[Scenario], seeds: Sequence[int]) -> None:
        prof = [friction_profile(s) for s in scenarios]
        noisy = [s.mu_noise > 0 for s in scenarios]
        split = np.array([[s.mu_split] for s in scenarios])
        self._split = None if np.all(split == 1.0) else split  # (n, 1)
        self.constant: np.ndarray | None = None
        if all(len(p) == 1 for p in prof) and not any(noisy) and self._split is None:
            self.constant = np.repeat(np.array([[p[0][1]] for p in prof]), 4, axis=1)
            return
        n, k = len(prof), max(len(p) for p in prof)
        starts = np.full((n, k), np.inf)
        mus = np.zeros((n, k))
        for i, p in enumerate(prof):
            starts[i, : len(p)] = [x for x, _ in p]
            starts[i, 0] = -np.inf
            mus[i, : len(p)] = [m for _, m in p]
        self._starts = starts[:, None, :]  # (n, 1, k)
        self._values = mus
        self._texture: np.ndarray | None = None
        if any(noisy):
            self._texture = np.stack(
                [texture(s.mu_noise, seed) for s, seed in zip(scenarios, seeds)]
            )

    def __call__(self, x: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
        """Friction ``mu`` [-] at hub positions ``x`` (and ``y``) [m], ``(n, 4)`` -> ``(n, 4)``.

        ``y`` is needed on a split-μ road only. The constant case returns
        :attr:`constant` itself (do not write into it).
        """
        if self.constant is not None:
            return self.constant
        mu = self._along(x)
        if self._split is not None:
            if y is None:
                raise ValueError("a split-mu road needs the hubs' y")
            mu = np.where(y < 0.0, self._split * mu, mu)
        return mu

    def _along(self, x: np.ndarray) -> np.ndarray:
        """The friction along the road at ``x``, before the split, ``(n, 4)``."""
        seg = (x[..., None] >= self._starts).sum(axis=-1) - 1
        mu = np.take_along_axis(self._values, seg, axis=1)
        tex = self._texture
        if tex is not None:
            u = np.clip(x - TEXTURE_X0, 0.0, tex.shape[1] - 1.000001)
            i = u.astype(int)
            f = u - i
            t0 = np.take_along_axis(tex, i, axis=1)
            t1 = np.take_along_axis(tex, i + 1, axis=1)
            mu = mu * (t0 + f * (t1 - t0))
        return mu
