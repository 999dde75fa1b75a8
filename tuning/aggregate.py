r"""How per-lane figures become one number per setting: the worst case, or a quantile.

A suite gives each setting ``C`` cases (scenarios x variants) of four wheels. Every
aggregate first takes the worst wheel of each case (a case is one trajectory the user
drives), then reduces over the cases (:data:`QUANTILES`):

``max`` (default)
    the worst case: the figure every trajectory of the suite meets;
``q90``, ``q75``, ``median``
    the ``q``-quantile over the cases (numpy's linear interpolation): the figure met on
    a share ``q`` of the trajectories, the rest left out.

.. math::

    A_{\max}(x) = \max_c \max_w x_{cw}, \qquad
    A_q(x) = Q_q\big(\{\max_w x_{cw}\}_{c=1..C}\big)

NaN lanes (diverged: no chattering is defined) are left out of the wheel maximum; a case
whose every lane is NaN counts as :data:`BIG`. The same rule makes the settling
constraint: under ``max`` every lane settles; under ``q`` at most
``floor((1 - q) C)`` cases may hold an unsettled lane (:func:`allowed_unsettled`), so a
quantile figure is always one of settled cases. Divergence is never aggregated away: a
diverged lane is an estimator that broke, whatever the quantile.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from models.errors import InputError

#: aggregate name -> quantile over the cases (``1.0``: the max)
QUANTILES: dict[str, float] = {"max": 1.0, "q90": 0.9, "q75": 0.75, "median": 0.5}
DEFAULT_AGGREGATE = "max"
#: Stand-in for an undefined value (as :data:`tuning.objective.BIG`).
BIG = 1.0e6


def check_aggregate(name: object, owner: str = "--aggregate") -> str:
    """``name`` if it is one of :data:`QUANTILES`, else one :class:`InputError` line."""
    if name not in QUANTILES:
        raise InputError(f"{owner} must be one of {', '.join(QUANTILES)}; got {name!r}")
    return str(name)


def worst_wheel(x: np.ndarray) -> np.ndarray:
    """``max`` over the last axis ignoring NaN; :data:`BIG` where every entry is NaN.

    Parameters
    ----------
    x : ndarray, shape ``(..., 4)``

    Returns
    -------
    ndarray, shape ``(...)``, values clipped to :data:`BIG`.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)  # all-NaN slices
        v = np.nanmax(x, axis=-1)
    return np.where(np.isfinite(v), np.minimum(v, BIG), BIG)


def combine(x: np.ndarray, how: str = DEFAULT_AGGREGATE) -> np.ndarray:
    """The aggregate ``how`` of per-lane figures (module docstring).

    Parameters
    ----------
    x : ndarray, shape ``(B, C, 4)`` -- settings x cases x wheels.
    how : a name of :data:`QUANTILES`.

    Returns
    -------
    ndarray, shape ``(B,)``
    """
    q = QUANTILES[check_aggregate(how)]
    per_case = worst_wheel(np.asarray(x, dtype=float))  # (B, C)
    if q >= 1.0:
        return per_case.max(axis=1)
    return np.quantile(per_case, q, axis=1)


def allowed_unsettled(n_cases: int, how: str = DEFAULT_AGGREGATE) -> int:
    """Cases that may hold an unsettled lane under ``how``: ``floor((1 - q) C)``."""
    q = QUANTILES[check_aggregate(how)]
    return int(math.floor((1.0 - q) * n_cases + 1e-9))


def unsettled_cases(settled: np.ndarray) -> np.ndarray:
    """Number of cases with an unsettled lane, per setting.

    Parameters
    ----------
    settled : ndarray of bool, shape ``(B, C, 4)``

    Returns
    -------
    ndarray of int, shape ``(B,)``
    """
    return (~np.asarray(settled, dtype=bool)).any(axis=2).sum(axis=1).astype(int)


def median_case(x: np.ndarray) -> np.ndarray:
    """The median over the cases of the worst wheel, shape ``(B,)`` (report figure)."""
    return np.median(worst_wheel(np.asarray(x, dtype=float)), axis=1)
