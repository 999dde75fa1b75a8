r"""The ABS tone ring as made: a per-tooth pitch error pattern and runout (``docs/ring.md``).

A ring of ``n`` teeth has its edges at the nominal angles :math:`m q - \theta`
(``q = 2 pi / n``, ``theta`` the wheel's edge phase, :mod:`models.encoder`). A ring as
made has them at

.. math::

    A_m = m q - \theta + d_{m \bmod n}, \qquad
    d_m = \sigma_e \left(z_m - \bar z\right) + \rho \sin\!\left(\frac{2 \pi m}{n} + \beta\right),

one fixed pattern ``d`` per ring (per wheel), drawn from the encoder's seed:

Pitch errors, :math:`z_m \sim \mathcal N(0, 1)` i.i.d. per edge
    A sintered or fine-blanked ring is made in one die: each edge's position error is its
    own and the errors do not accumulate around the ring (a once-per-revolution
    accumulation is the runout's, below). The single pitch error
    :math:`p_m = A_{m+1} - A_m - q = d_{m+1} - d_m` then has the standard deviation
    :math:`\sigma_p = \sqrt 2 \sigma_e` (neighbouring pitches correlated by -1/2), and the
    pitches close the ring: :math:`\sum_m p_m = 0` for every draw. The mean :math:`\bar z`
    is removed: a common shift of all edges is the edge phase's, not an error.
    **sigma_p = 0.3 % of the pitch** (:data:`PITCH_ERROR`; 0.39 mrad = 0.022 deg at
    48 teeth). Why: tone rings are toleranced on the single pitch at about +-1 % of the
    pitch; read as +-3 sigma of a capable process that is sigma_p = 0.33 %. It is a
    judgement, not a measurement of one ring: the ring's error figures are stated per
    term (``docs/ring.md``) so that another sigma can be read off.

Runout, :math:`\rho = e / R`
    A ring whose centre sits ``e`` off the spin axis (radius ``R``, the sensor fixed on
    the knuckle) shows a point at ring angle ``alpha`` at the spin angle
    :math:`\alpha + (e/R) \sin(\alpha - \beta') + O((e/R)^2)`: a once-per-revolution
    angle error of amplitude ``e / R``. **rho = 3 mrad** (:data:`RUNOUT`): ``e`` =
    0.15 mm on ``R`` = 50 mm, a 48-tooth ring of 6.5 mm pitch on the hub. Its phase
    ``beta`` is uniform in ``[0, 2 pi)`` per ring. At road speed it falls at
    ``omega / 2 pi`` = 9.1 Hz at 60 km/h and 15.2 Hz at 100 km/h (``r`` = 0.29 m). The
    air gap changes with it as well, and a passive sensor's switching point with the
    gap; that second-order effect is not modelled.

An ABS unit's rebuild assumes the nominal pitch (:func:`models.encoder.edge_timed`): the
edges it times are the real ones, the angles it assigns them the nominal ones.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

#: Standard deviation of the single pitch error, as a fraction of the pitch (module
#: docstring: a +-1 % tolerance read as +-3 sigma)
PITCH_ERROR = 0.003
#: Once-per-revolution angle error [rad] of a ring 0.15 mm off centre on a 50 mm radius
RUNOUT = 3e-3


def edge_offsets(
    n: int, pitch_error: float, runout: float, rng: np.random.Generator, wheels: int = 4
) -> np.ndarray:
    r"""Each ring's edge offsets :math:`d_m` [rad] (module docstring).

    Parameters
    ----------
    n : int
        Teeth (edges) per revolution.
    pitch_error : float
        :math:`\sigma_p` as a fraction of the pitch ``2 pi / n``.
    runout : float
        :math:`\rho` [rad].
    rng : numpy.random.Generator
        Draws ``z`` (shape ``(wheels, n)``), then ``beta`` (shape ``(wheels,)``).
    wheels : int
        Rings to draw.

    Returns
    -------
    ndarray, shape (wheels, n)
        ``d[j, m]``: edge ``m`` of ring ``j`` sits at ``m q - theta_j + d[j, m]``.

    Raises
    ------
    InputError
        A drawn pattern moves an edge by half a pitch or more (only for errors far beyond
        a real ring's: the rebuild needs the edges in order).
    """
    q = 2.0 * math.pi / n
    z = rng.standard_normal((wheels, n))
    beta = rng.uniform(0.0, 2.0 * math.pi, size=wheels)
    sigma_e = pitch_error * q / math.sqrt(2.0)
    d = sigma_e * (z - z.mean(axis=1, keepdims=True))
    d += runout * np.sin(2.0 * math.pi * np.arange(n) / n + beta[:, None])
    if np.abs(d).max(initial=0.0) >= 0.5 * q:
        raise InputError(
            f"ring pattern moves an edge by {np.abs(d).max():.3g} rad, half a pitch or more "
            f"({0.5 * q:.3g} rad): lower pitch_error or runout"
        )
    return d


def pitch_errors(d: np.ndarray) -> np.ndarray:
    """Single pitch errors :math:`p_m = d_{m+1} - d_m` [rad] around each ring, shape of ``d``."""
    return np.roll(d, -1, axis=-1) - d
