r"""Adaptive-gain super-twisting observer (``sosmo-adaptive``), batched.

The observer of :mod:`smo.sosmo` (eqs. 21-22, 32) whose gains follow the perturbation:
the adaptive-gain super-twisting law of Shtessel, Taleb & Plestan, *A novel
adaptive-gain supertwisting sliding mode controller: Methodology and application*,
Automatica 48(5), 759-769, 2012 (eqs. 10-12 there; the Lyapunov design first in
Shtessel, Moreno, Plestan, Fridman & Poznyak, IEEE CDC 2010), applied to the
observer's output error :math:`\sigma = e = \hat x_1 - y`:

.. math::

    \dot{\hat x}_1 &= \hat x_2 - \alpha(t) |e|^{1/2} \operatorname{sign} e, \qquad
    \dot{\hat x}_2 = \hat f - \beta(t) \operatorname{sign} e, \\
    \dot\alpha &= \omega_1 \sqrt{\gamma_1 / 2}\; \operatorname{sign}(|e| - \mu),
        \qquad \alpha \in [\alpha_{min}, \alpha_{max}], \\
    \beta(t) &= 2 \varepsilon \alpha(t) + \lambda + 4 \varepsilon^2

and the force is the low-passed equivalent injection, as in :mod:`smo.sosmo`:
:math:`\hat F_x = U^{-1} \bar z_2`, :math:`\tau \dot{\bar z}_2 = -\beta \operatorname{sign}
e - \bar z_2`. While the real sliding mode :math:`|e| \le \mu` holds the gain decreases
(it is not over-estimated: the paper's point), while it is lost the gain grows, both at
the rate :math:`\omega_1\sqrt{\gamma_1/2}`, which appears only as this product and is
the one gain ``rate`` here. Deviations from the paper, on purpose: the paper keeps
:math:`\alpha \ge \alpha_m` by switching to :math:`\dot\alpha = \eta > 0` below
:math:`\alpha_m`; here :math:`\alpha` is clipped to :math:`[\alpha_{min}, \alpha_{max}]`
(the same floor, and a ceiling: the adapted gain is bounded by construction, which the
paper proves only for a bounded perturbation derivative). :math:`\alpha(0) =
\alpha_{min}`.

The threshold :math:`\mu` [rad] (``AdaptiveSOSMOGains.mu``) is where "sliding is lost"
starts, so it must exceed what the error does while the observer *is* sliding:
the measured angle's error (quantisation up to one count :math:`q = 2\pi/\text{counts}`,
noise) and the Euler step's own real-sliding accuracy, :math:`O(\beta\,\Delta t^2)`
(Levant 2003: the discrete super-twisting keeps :math:`|e| \le c\,\beta \Delta t^2`).
The rule of :func:`mu_rule`: :math:`\mu = k_\mu \max(q, \beta_{max} \Delta t^2)`,
:math:`k_\mu = 2` by default (two counts of the sensor; for the ideal sensor the
discretisation floor with the largest gain :math:`\beta_{max} = \beta(\alpha_{max})`).

State: a stacked, wheel-major ``(4, 4, B)`` block ``[e, x2_hat, z2_bar, alpha]``: the
adapted gain is the lane's fourth state (frozen and zeroed with the lane when it
diverges; ``Result.history["gain"]`` records it).

Discretisation: forward Euler (docs/physics.md, "Discretisations"), every state from the state at
:math:`t_k` (simultaneous update: the injections of step k use :math:`\alpha_k`, and
:math:`\alpha_{k+1}` is decided by :math:`|e_k|`), the sign as the IEEE sign bit of ``e``
(``copysign``; :math:`\operatorname{sign}(|e| - \mu)` is +1 at :math:`|e| = \mu`), the
low-pass exact for the injection held over the step (:math:`a = e^{-\Delta t/\tau}`, as
in :mod:`smo.sosmo`). One step, in this exact order of floating-point operations
(:func:`smo.laws.sosmo_adaptive_step`; mirrored by ``tests/reference.py``), with the
pre-scaled :math:`k_\beta = \Delta t (2\varepsilon)`, :math:`k_\tau = (1-a)(2\varepsilon)`,
:math:`c_\beta = \Delta t\,\ell`, :math:`c_\tau = (1-a)\,\ell`,
:math:`\ell = \lambda + 4(\varepsilon\varepsilon)`, :math:`r = \Delta t\,\mathrm{rate}`:

.. math::

    c_1 &= \operatorname{copysign}((\Delta t\,\alpha_k) \sqrt{|e_k|}, e_k), \quad
        b_\beta = k_\beta \alpha_k + c_\beta, \quad b_\tau = k_\tau \alpha_k + c_\tau \\
    e_{k+1} &= \big((e_k - c_1) + \Delta t\,\hat x_{2,k}\big) + (-\Delta y_k) \\
    \hat x_{2,k+1} &= (\hat x_{2,k} - b_\beta s_k) + \Delta t \hat f_k, \qquad
        \bar z_{2,k+1} = a\,\bar z_{2,k} - b_\tau s_k \\
    \alpha_{k+1} &= \min\big(\max(\alpha_k + \operatorname{copysign}(r, |e_k| - \mu),
        \alpha_{min}), \alpha_{max}\big)

and :math:`\hat F_{x,k} = \bar z_{2,k} / U`. The implicit scheme of the same law is
:mod:`smo.sosmo_adaptive_implicit` (``scheme="implicit"``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import laws
from .gains import AdaptiveSOSMOGains
from .laws import lane

__all__ = [
    "AdaptiveSOSMOParams",
    "prescale",
    "step",
    "mu_rule",
    "STATES",
]

#: stacked state rows: e [rad], omega_hat [rad/s], z2_bar [rad/s^2], alpha [rad^0.5/s]
STATES: tuple[str, ...] = ("e", "x2", "zf", "g")


@dataclasses.dataclass(eq=False)
class AdaptiveSOSMOParams:
    """Pre-scaled adaptive-SOSMO parameters, wheel-major, each ``(4, B)`` (stacks noted).

    Attributes
    ----------
    K : ndarray, shape (2, 4, B)
        ``[dt (2 eps), (1 - a)(2 eps)]``: the injections' slopes in ``alpha``.
    C : ndarray, shape (2, 4, B)
        ``[dt l, (1 - a) l]``, ``l = lam + 4 (eps eps)``: their offsets.
    r : ndarray
        ``dt rate``: the gain's change per step.
    g_lo, g_hi : ndarray
        ``alpha_min``, ``alpha_max``.
    mu : ndarray
        Sliding-loss threshold [rad].
    a : ndarray
        Low-pass pole ``exp(-dt / tau)`` (libm, as :func:`smo.sosmo.prescale`).
    U : ndarray
        ``U_hat = -r_hat / J_hat``.
    dt : float
    """

    K: np.ndarray
    C: np.ndarray
    r: np.ndarray
    g_lo: np.ndarray
    g_hi: np.ndarray
    mu: np.ndarray
    a: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero injections and gain (the
        bounds ``[0, 0]``), hold the filter."""
        w, b = lanes
        for arr in (self.r, self.g_lo, self.g_hi):
            arr[w, b] = 0.0
        self.K[:, w, b] = 0.0
        self.C[:, w, b] = 0.0
        self.a[w, b] = 1.0


def prescale(
    gains: AdaptiveSOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> AdaptiveSOSMOParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays (the
    module docstring's :math:`k, c, r`)."""
    g = {k: v.T for k, v in gains.broadcast(B).items()}
    x = (-dt / g["tau"]).ravel().tolist()  # libm, element by element (smo.sosmo)
    a = np.array([math.exp(v) for v in x]).reshape(4, B)
    one_minus_a = np.array([-math.expm1(v) for v in x]).reshape(4, B)
    two_eps = 2.0 * g["eps"]
    ell = g["lam"] + 4.0 * (g["eps"] * g["eps"])
    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))

    def arr(v: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(v, dtype=dtype)

    return AdaptiveSOSMOParams(
        K=arr(np.stack([dt * two_eps, one_minus_a * two_eps])),
        C=arr(np.stack([dt * ell, one_minus_a * ell])),
        r=arr(dt * g["rate"]),
        g_lo=arr(g["alpha_min"]),
        g_hi=arr(g["alpha_max"]),
        mu=arr(g["mu"]),
        a=arr(a),
        U=arr(Ub),
        dt=float(dt),
    )


def step(p, w, b, e, x2, zf, g, mdy, dtf):
    """The binding of :func:`smo.laws.sosmo_adaptive_step` (both backends,
    :mod:`smo.registry`); the state ``(e, x2, zf, alpha)``. Force and start: those of
    :mod:`smo.sosmo`; the gain starts at ``alpha(0) = alpha_min`` (``g_lo``)."""
    K, C, r = lane(p.K, w, b), lane(p.C, w, b), lane(p.r, w, b)
    lo, hi, mu, a = lane(p.g_lo, w, b), lane(p.g_hi, w, b), lane(p.mu, w, b), lane(p.a, w, b)
    return laws.sosmo_adaptive_step(e, x2, zf, g, mdy, dtf, K, C, r, lo, hi, mu, a, p.dt)


def mu_rule(q: float, dt: float, beta_max: float, k_mu: float = 2.0) -> float:
    r"""The default sliding-loss threshold [rad]: :math:`k_\mu \max(q, \beta_{max}
    \Delta t^2)` (module docstring).

    Parameters
    ----------
    q : float
        The sensor's angle resolution [rad] (``2 pi / counts``; 0 for ideal angles).
    dt : float
        Sample step [s].
    beta_max : float
        The largest ``beta``, ``2 eps alpha_max + lam + 4 eps^2`` [rad/s^2].
    k_mu : float
        Multiple, default 2.
    """
    return float(k_mu * max(q, beta_max * dt * dt))
