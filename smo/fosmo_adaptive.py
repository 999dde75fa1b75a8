r"""Adaptive-gain first-order sliding-mode observer (``fosmo-adaptive``), batched.

The observer of :mod:`smo.fosmo` (paper eq. 10) with the adaptive gain of Plestan,
Shtessel, Bregeault & Poznyak, *New methodologies for adaptive sliding mode control*,
Int. J. Control 83(9), 1907-1919, 2010 (their eq. 8 there:
:math:`\dot K = \bar K |\sigma| \operatorname{sign}(|\sigma| - \epsilon)`, held above a
small floor) applied to :math:`\sigma = e = \hat x_1 - y` and to the whole injection
vector: :math:`[\lambda_1, \lambda_2, \lambda_3] = \lambda_1(t)\,[1, c_2, c_3]`.

Why scale all three (docs/physics.md, "The wheel model"): on the sliding surface the averaged force
loop is :math:`s^2 + (\lambda_2/\lambda_1)s + U\lambda_3/\lambda_1 = 0`. A perturbation
(a brake application) does not break FOSMO's force loop, which is linear once ``e``
slides; it breaks the sliding itself, :math:`\lambda_1 > |\tilde x_2|` (condition 13),
when the loop's transient in :math:`\tilde x_2` exceeds :math:`\lambda_1`. So
:math:`\lambda_1` is the gain to adapt, and :math:`\lambda_2, \lambda_3` follow it in
proportion: the loop's poles (``r21 = c_2``, ``zeta``) stay put while only the sliding
margin (and with it the switching ripple ``dt lambda``) follows the perturbation.
Adapting :math:`\lambda_1` alone would move the poles with it (a larger :math:`\lambda_1`
a slower loop, just when the force changes).

.. math::

    \dot{\hat x}_1 &= \hat x_2 - \lambda_1 \operatorname{sign} e, \quad
    \dot{\hat x}_2 = \hat f + U \hat x_3 - c_2\lambda_1 \operatorname{sign} e, \quad
    \dot{\hat x}_3 = -c_3\lambda_1 \operatorname{sign} e, \\
    \dot\lambda_1 &= \bar K |e| \operatorname{sign}(|e| - \mu), \quad
    \lambda_1 \in [\lambda_{1,min}, \lambda_{1,max}], \quad
    c_3 = c_2^2 / (4\zeta^2 U)

(``rate`` is :math:`\bar K`; the paper's floor is ``lambda1_min``, here a clip, with a
ceiling ``lambda1_max`` too; :math:`\lambda_1(0) = \lambda_{1,min}`). The threshold
:math:`\mu` (the paper's :math:`\epsilon`, named as in :mod:`smo.sosmo_adaptive`) must
exceed the error while sliding: the sensor's resolution
and the Euler step's own sliding band, :math:`|e| \le \lambda_1 \Delta t` for FOSMO, so
:math:`\mu = k_\mu \max(q, \lambda_{1,max} \Delta t)`, :math:`k_\mu = 2` (as
:func:`smo.sosmo_adaptive.mu_rule`, with FOSMO's band as the floor). Below
:math:`\lambda_{1,max}\Delta t` the gain, once at its ceiling, stays there: its own
switching reads as sliding lost.

State: ``(4, 4, B)`` ``[e, x2_hat, q, lambda1]`` (``q = sign(lambda3) x3_hat`` as in
:mod:`smo.fosmo`). Forward Euler, simultaneous update (the injections of step k use
:math:`\lambda_{1,k}`; :math:`\lambda_{1,k+1}` from :math:`|e_k|`), the sign as the IEEE
sign bit of ``e``. One step, in this exact order (:func:`smo.laws.fosmo_adaptive_step`;
``tests/reference.py`` mirrors it), with :math:`k_2 = \Delta t\,c_2`,
:math:`k_3 = |\Delta t\,c_3|`, :math:`k_U = \Delta t\,U\sigma`,
:math:`r = \Delta t\,\bar K`, :math:`g = \lambda_{1,k}`, :math:`s = \operatorname{sign} e_k`:

.. math::

    e_{k+1} &= \big((e_k - (\Delta t\,g)s) + \Delta t\,\hat x_{2,k}\big) + (-\Delta y_k) \\
    \hat x_{2,k+1} &= \big((\hat x_{2,k} - (k_2 g)s) + k_U q_k\big) + \Delta t\hat f_k,
        \qquad q_{k+1} = q_k - (k_3 g) s \\
    \lambda_{1,k+1} &= \min\big(\max(g + \operatorname{copysign}(r|e_k|, |e_k| - \mu),
        \lambda_{1,min}), \lambda_{1,max}\big)

and :math:`\hat x_3 = \sigma q`, :math:`\sigma = \operatorname{sign} U`.

**Euler only, by design.** Under the implicit scheme (:mod:`smo.fosmo_implicit`) the
step ends exactly on the sliding set, :math:`e_{k+1} = 0`, whenever the gain suffices
(:math:`|v_k| \le \Delta t\,\lambda_1`). This law's decrease is proportional to
:math:`|e|`, so it vanishes there: once a transient has raised :math:`\lambda_1`, the
gain stays up for as long as sliding holds, the one time it should come down. The law
only lowers the gain through the Euler step's own switching band (:math:`0 < |e| <
\mu`), which the implicit step removes, so it does not apply as it stands; the
super-twisting law's constant rate does (:mod:`smo.sosmo_adaptive_implicit`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import laws
from .gains import AdaptiveFOSMOGains
from .laws import lane

__all__ = ["AdaptiveFOSMOParams", "prescale", "step", "STATES"]

#: stacked state rows: e [rad], omega_hat [rad/s], q [N], lambda1 [rad/s]
STATES: tuple[str, ...] = ("e", "x2", "q", "g")


@dataclasses.dataclass(eq=False)
class AdaptiveFOSMOParams:
    """Pre-scaled adaptive-FOSMO parameters, wheel-major, each ``(4, B)`` (stacks noted).

    Attributes
    ----------
    Kc : ndarray, shape (2, 4, B)
        ``[dt c2, |dt c3|]``: the ``x2`` and ``q`` injections per unit ``lambda1``.
    kU : ndarray
        ``dt U sigma``: ``x2 += kU q``.
    sigma : ndarray
        ``sign(lambda3) = sign(U)``; ``x3_hat = sigma q``.
    r : ndarray
        ``dt rate``.
    g_lo, g_hi : ndarray
        ``lambda1_min``, ``lambda1_max``.
    mu : ndarray
        Sliding-loss threshold [rad].
    U : ndarray
    dt : float
    """

    Kc: np.ndarray
    kU: np.ndarray
    sigma: np.ndarray
    r: np.ndarray
    g_lo: np.ndarray
    g_hi: np.ndarray
    mu: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero injections, coupling, gain."""
        w, b = lanes
        for arr in (self.kU, self.r, self.g_lo, self.g_hi):
            arr[w, b] = 0.0
        self.Kc[:, w, b] = 0.0


def prescale(
    gains: AdaptiveFOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> AdaptiveFOSMOParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays."""
    g = {k: v.T for k, v in gains.broadcast(B).items()}
    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))
    c3 = g["r21"] * g["r21"] / (4.0 * g["zeta"] * g["zeta"] * Ub)  # the damping rule
    sigma = np.sign(c3)

    def arr(v: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(v, dtype=dtype)

    return AdaptiveFOSMOParams(
        Kc=arr(np.stack([dt * g["r21"], np.abs(dt * c3)])),
        kU=arr(dt * Ub * sigma),
        sigma=arr(sigma),
        r=arr(dt * g["rate"]),
        g_lo=arr(g["lambda1_min"]),
        g_hi=arr(g["lambda1_max"]),
        mu=arr(g["mu"]),
        U=arr(Ub),
        dt=float(dt),
    )


def step(p, w, b, e, x2, q, g, mdy, dtf):
    """The binding of :func:`smo.laws.fosmo_adaptive_step` (both backends,
    :mod:`smo.registry`); the state ``(e, x2, q, lambda1)``. Force and start: those of
    :mod:`smo.fosmo`; the gain starts at ``lambda1(0) = lambda1_min`` (``g_lo``)."""
    Kc, kU, r = lane(p.Kc, w, b), lane(p.kU, w, b), lane(p.r, w, b)
    lo, hi, mu = lane(p.g_lo, w, b), lane(p.g_hi, w, b), lane(p.mu, w, b)
    return laws.fosmo_adaptive_step(e, x2, q, g, mdy, dtf, Kc, p.dt, kU, r, lo, hi, mu)
