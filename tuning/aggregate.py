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

A diverged lane is the worst value of every figure (:data:`BIG`, set by
:func:`tuning.objective.lane_objectives`), never left out. A NaN lane is an *undefined*
figure (docs/metrics.md: chattering where a lane has under 1 s of quiet samples):
:func:`combine` with ``drop_undefined`` leaves it out of its case's wheel maximum, and a
case with no defined lane out of the aggregate (:func:`defined_cases` says how many
cases it covers; none at all: :data:`BIG`); without it, as for every other figure, a
case whose every lane is NaN counts as :data:`BIG`. The same rule makes the settling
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


def defined_wheel(x: np.ndarray) -> np.ndarray:
    """``max`` over the last axis ignoring NaN; NaN where every entry is NaN (an undefined
    case), values clipped to :data:`BIG`. ``x``: shape ``(..., 4)``."""
    x = np.asarray(x, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)  # all-NaN slices
        v = np.nanmax(x, axis=-1)
    return np.where(np.isnan(v), np.nan, np.minimum(v, BIG))


def defined_cases(x: np.ndarray) -> np.ndarray:
    """Cases with at least one defined (non-NaN) lane, per setting: how many cases an
    aggregate with ``drop_undefined`` covers. ``x``: shape ``(B, C, 4)``; returns ``(B,)``."""
    return (~np.isnan(np.asarray(x, dtype=float))).any(axis=2).sum(axis=1).astype(int)


def combine(
    x: np.ndarray, how: str = DEFAULT_AGGREGATE, *, drop_undefined: bool = False
) -> np.ndarray:
    """The aggregate ``how`` of per-lane figures (module docstring).

    Parameters
    ----------
    x : ndarray, shape ``(B, C, 4)`` -- settings x cases x wheels.
    how : a name of :data:`QUANTILES`.
    drop_undefined : bool
        NaN lanes drop out (and cases with no defined lane), instead of a case of NaN
        lanes counting as :data:`BIG`; a setting with no defined case gets :data:`BIG`.

    Returns
    -------
    ndarray, shape ``(B,)``
    """
    q = QUANTILES[check_aggregate(how)]
    x = np.asarray(x, dtype=float)
    if not drop_undefined:
        per_case = worst_wheel(x)  # (B, C)
        if q >= 1.0:
            return per_case.max(axis=1)
        return np.quantile(per_case, q, axis=1)
    per_case = defined_wheel(x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)  # no defined case
        v = np.nanmax(per_case, axis=1) if q >= 1.0 else np.nanquantile(per_case, q, axis=1)
    return np.where(np.isnan(v), BIG, v)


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
