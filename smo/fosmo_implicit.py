r"""FOSMO (paper eq. 10) with the implicit, set-valued sign (scheme ``"implicit"``), batched.

Same observer, state layout and interface as :mod:`smo.fosmo` (stacked wheel-major
``(3, 4, B)`` block ``[e, x2_hat, q]`` with :math:`q = \sigma \hat x_3`,
:math:`\sigma = \operatorname{sign}\lambda_3`, inputs ``[-dy_k, dt f_hat_k]``); only the
discretisation of the sign differs (Acary & Brogliato, Systems & Control Letters 59,
2010). With :math:`e = \hat x_1 - y`, :math:`h = \Delta t` and the set-valued sign
:math:`\operatorname{Sgn}(0) = [-1, 1]`, the multiplier :math:`s_{k+1}` of the step
``k -> k+1`` is taken in :math:`\operatorname{Sgn}(e_{k+1})` instead of
:math:`\operatorname{sign} e_k`:

.. math::

    e_{k+1} &= v_k - h\lambda_1 s_{k+1}, \quad s_{k+1} \in \operatorname{Sgn}(e_{k+1}),
        \qquad v_k = e_k + h\hat x_{2,k} - \Delta y_k \\
    \hat x_{2,k+1} &= \hat x_{2,k} + h(\hat f_k + U\hat x_{3,k}) - h\lambda_2 s_{k+1} \\
    \hat x_{3,k+1} &= \hat x_{3,k} - h\lambda_3 s_{k+1}

where :math:`v_k` is the injection-free prediction of the error. The first line is
:math:`e_{k+1} + h\lambda_1\operatorname{Sgn}(e_{k+1}) \ni v_k`, whose unique solution (the
resolvent of the maximal monotone :math:`h\lambda_1\operatorname{Sgn}`) is a projection:

.. math::

    h\lambda_1 s_{k+1} = \Pi_{[-h\lambda_1,\, h\lambda_1]}(v_k), \qquad
    e_{k+1} = v_k - \Pi_{[-h\lambda_1,\, h\lambda_1]}(v_k),

i.e. :math:`e_{k+1} = 0`, :math:`s_{k+1} = v_k/(h\lambda_1)` when
:math:`|v_k| \le h\lambda_1` (sliding), else :math:`s_{k+1} = \operatorname{sign} v_k`
and :math:`e_{k+1} = v_k - h\lambda_1 s_{k+1}`. Both branches give ``e = 0``,
``s = sign v`` at :math:`|v_k| = h\lambda_1`, and the map :math:`v \mapsto (e, s)` is
Lipschitz (constants 1 and :math:`1/(h\lambda_1)`): a rounding difference in ``v``
moves the step by as little, never by a whole sign flip (``2 h lambda``) as in euler.
The same :math:`s_{k+1}` drives :math:`\hat x_2` and :math:`\hat x_3`, so the
equivalent injection is explicit.

**Decision: only the multiplier is implicit.** :math:`\hat x_2` enters :math:`e` and
:math:`\hat x_3` enters :math:`\hat x_2` at ``k``, as in the euler scheme (simultaneous
update): the set-valued part needs nothing else to stay closed form, and the two schemes
then differ in the sign alone. On the sliding set (``e_k = 0``)
:math:`s_{k+1} = (\hat x_{2,k} - \Delta y_k/h)/\lambda_1` and the step is forward Euler of
the averaged force loop :math:`s^2 + (\lambda_2/\lambda_1)s + U\lambda_3/\lambda_1 = 0`
(docs/physics.md), which stays on the set while :math:`|\hat x_{2,k} - \Delta y_k/h| \le
\lambda_1` (the discrete form of condition (13)). With a constant force and an exact
model its fixed point is :math:`\hat x_2 = \Delta y/h`, :math:`\hat x_3 = F_x` exactly.

One step, in this exact order of floating-point operations
(:func:`smo.laws.fosmo_implicit_step`; ``tests/reference.py`` mirrors it), with
:math:`a_{1,2} = \Delta t\,\lambda_{1,2}`, :math:`a_3 = |\Delta t\,\lambda_3|` as in
:mod:`smo.fosmo`:

.. math::

    v &= (e_k + \Delta t\,\hat x_{2,k}) + (-\Delta y_k) \\
    p &= \min(\max(v, -a_1), a_1), \qquad e_{k+1} = v - p, \qquad s = p / a_1 \\
    \hat x_{2,k+1} &= \big((\hat x_{2,k} - a_2 s) + (\Delta t\,U\sigma)\,q_k\big)
        + \Delta t\,\hat f_k \\
    q_{k+1} &= q_k - a_3 s

(on the sliding set ``p = v`` exactly, so ``e_{k+1}`` is exactly 0; outside it
``p = ±a_1`` and ``s = ±1`` exactly); then :math:`\hat x_3 = \sigma q`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import fosmo, laws
from .fosmo import STATES, FOSMOParams
from .gains import FOSMOGains
from .laws import lane

__all__ = ["FOSMOImplicitParams", "prescale", "step", "STATES"]


@dataclasses.dataclass(eq=False)
class FOSMOImplicitParams(FOSMOParams):
    """:class:`smo.fosmo.FOSMOParams` plus the projection bound ``-a1``.

    Attributes
    ----------
    neg_a1 : ndarray, shape (4, B)
        ``-dt lambda1``, the lower end of the projection interval.
    """

    neg_a1: np.ndarray = dataclasses.field(default_factory=lambda: np.empty(0))

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: no injection into x2 and q, no
        coupling; the projection keeps ``a1 = 1`` so ``s = p / a1`` stays finite."""
        w, b = lanes
        self.A[0, w, b] = 1.0
        self.neg_a1[w, b] = -1.0
        self.A[1:, w, b] = 0.0
        self.K[1, w, b] = 0.0


def prescale(
    gains: FOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> FOSMOImplicitParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays.

    The same arrays as :func:`smo.fosmo.prescale` (``A = [dt lambda1, dt lambda2,
    |dt lambda3|]``, ``K = [dt, dt U sigma]``) plus ``neg_a1 = -dt lambda1``.
    """
    p = fosmo.prescale(gains, U, dt, B, dtype)
    return FOSMOImplicitParams(
        A=p.A, K=p.K, sigma=p.sigma, U=p.U, dt=p.dt, neg_a1=np.negative(p.A[0])
    )


def step(p, w, b, e, x2, q, g, mdy, dtf):
    """The binding of :func:`smo.laws.fosmo_implicit_step` (both backends,
    :mod:`smo.registry`); ``g`` unused, passed through. Force and start: those of
    :mod:`smo.fosmo`."""
    a1, na1, A23, k2 = (
        lane(p.A, w, b)[0],
        lane(p.neg_a1, w, b),
        lane(p.A, w, b)[1:],
        lane(p.K, w, b)[1],
    )
    e, x2, q = laws.fosmo_implicit_step(e, x2, q, mdy, dtf, a1, na1, A23, p.dt, k2)
    return e, x2, q, g
