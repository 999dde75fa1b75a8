r"""First-order sliding-mode observer (FOSMO, paper eq. 10), batched over lanes.

A *lane* is one wheel of one gain setting. The state of one sample time is a stacked,
wheel-major ``(3, 4, B)`` block ``[e, x2_hat, q]`` (C order), so each ufunc runs over
long contiguous rows and one call serves several states; per-sample signals are
``(4,)`` and broadcast down the rows as ``(4, 1)``.

With the output error :math:`e = \hat x_1 - y` the observer is

.. math::

    \dot{\hat x}_1 = \hat x_2 - \lambda_1 \operatorname{sign} e, \qquad
    \dot{\hat x}_2 = \hat f + U \hat x_3 - \lambda_2 \operatorname{sign} e, \qquad
    \dot{\hat x}_3 = -\lambda_3 \operatorname{sign} e

with :math:`U = -\hat r/\hat J` and :math:`\hat f = (C_m - T)/\hat J`; the force estimate
is :math:`\hat x_3` [N].

Discretisation (docs/physics.md, "Discretisations"): forward Euler at the sample step
``dt``, simultaneous update; sample ``k`` (``dy_k = y_{k+1} - y_k`` and ``f_hat_k``) moves
the state from ``t_k`` to ``t_{k+1}``. The state is kept as the error ``e`` rather than
:math:`\hat x_1` (no cancellation against a large angle), gains are pre-scaled by ``dt``, and
:math:`\operatorname{sign}` is the IEEE sign bit, i.e. **sign(+0) = +1, sign(-0) = -1**
(the set-valued sign at 0 is [-1, 1]; any member is valid), applied as
``copysign(a, e)`` on the (non-negative) pre-scaled gains. Because that keeps only a
magnitude, the force state is
stored as :math:`q = \sigma \hat x_3` with :math:`\sigma = \operatorname{sign}\lambda_3`
(exact: a sign flip). One step, in this exact order of floating-point operations
(:func:`smo.laws.fosmo_step`, the one source of both backends; the reference loop
``tests/reference.py`` mirrors it):

.. math::

    e_{k+1} &= \big((e_k - a_1 s_k) + \Delta t\,\hat x_{2,k}\big) + (-\Delta y_k) \\
    \hat x_{2,k+1} &= \big((\hat x_{2,k} - a_2 s_k) + (\Delta t\,U\sigma)\,q_k\big)
        + \Delta t\,\hat f_k \\
    q_{k+1} &= q_k - a_3 s_k

with :math:`s_k = \operatorname{sign} e_k`, :math:`a_{1,2} = \Delta t\,\lambda_{1,2}`,
:math:`a_3 = |\Delta t\,\lambda_3|`; then :math:`\hat x_3 = \sigma q`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import laws
from .gains import FOSMOGains
from .laws import lane

__all__ = ["FOSMOParams", "prescale", "step", "force", "start", "STATES"]

#: stacked state rows: output error e [rad], omega_hat [rad/s], q = sign(lambda3) x3_hat [N]
STATES: tuple[str, ...] = ("e", "x2", "q")


@dataclasses.dataclass(eq=False)
class FOSMOParams:
    """Pre-scaled FOSMO parameters, wheel-major.

    Attributes
    ----------
    A : ndarray, shape (3, 4, B)
        ``[dt lambda1, dt lambda2, |dt lambda3|]`` (all >= 0: the sign of ``e`` is OR-ed in).
    K : ndarray, shape (2, 4, B)
        Coupling ``[dt, dt U_hat sigma]``: ``e += dt x2``, ``x2 += dt U sigma q``.
    sigma : ndarray, shape (4, B)
        ``sign(lambda3)``; ``x3_hat = sigma q``.
    U : ndarray, shape (4, B)
        ``U_hat = -r_hat / J_hat`` [rad/(N s^2)].
    dt : float
        Sample step [s].
    """

    A: np.ndarray
    K: np.ndarray
    sigma: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero injection and coupling."""
        w, b = lanes
        self.A[:, w, b] = 0.0
        self.K[1, w, b] = 0.0


def prescale(
    gains: FOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> FOSMOParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays.

    Parameters
    ----------
    gains : FOSMOGains
        Broadcast to ``B`` settings.
    U : ndarray, shape (4,)
        Observer input gain ``-r_hat / J_hat`` per wheel.
    dt : float
        Sample step [s].
    B : int
        Number of settings.
    dtype : float dtype
        float64 (default) or float32.
    """
    g = gains.broadcast(B)
    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))
    sigma = np.sign(g["lambda3"]).T
    A = np.stack([dt * g["lambda1"].T, dt * g["lambda2"].T, np.abs(dt * g["lambda3"].T)])
    K = np.stack([np.full((4, B), dt), dt * Ub * sigma])
    return FOSMOParams(
        A=np.ascontiguousarray(A, dtype=dtype),
        K=np.ascontiguousarray(K, dtype=dtype),
        sigma=np.ascontiguousarray(sigma, dtype=dtype),
        U=np.ascontiguousarray(Ub, dtype=dtype),
        dt=float(dt),
    )


def step(p, w, b, e, x2, q, g, mdy, dtf):
    """The binding of :func:`smo.laws.fosmo_step` (both backends, :mod:`smo.registry`):
    lane ``(w, b)`` of ``p`` (:func:`smo.laws.lane`) into the law's arguments; the
    state ``(e, x2, q, g)`` of ``t_k`` to ``t_{k+1}`` (``g`` unused, passed through)."""
    e, x2, q = laws.fosmo_step(e, x2, q, mdy, dtf, lane(p.A, w, b), p.dt, lane(p.K, w, b)[1])
    return e, x2, q, g


def force(p, w, b, q):
    """The binding of :func:`smo.laws.fosmo_force`: ``x3_hat = sigma q`` [N] (every FOSMO)."""
    return laws.fosmo_force(q, lane(p.sigma, w, b))


def start(p: FOSMOParams, fx0: np.ndarray) -> np.ndarray:
    """Force state ``(4, B)`` for an initial force estimate ``fx0`` (4,) [N]: ``q = sigma fx0``
    (every FOSMO)."""
    return p.sigma * np.asarray(fx0, dtype=float)[:, None]
