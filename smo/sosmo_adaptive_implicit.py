r"""Adaptive-gain super-twisting observer under the implicit scheme
(``sosmo-adaptive``, ``scheme="implicit"``), batched.

The observer and adaptation law of :mod:`smo.sosmo_adaptive` (Shtessel, Taleb & Plestan,
Automatica 48(5), 2012, on :math:`\sigma = e`), discretised as :mod:`smo.sosmo_implicit`
discretises the fixed-gain one (Brogliato, Polyakov & Efimov, IEEE TAC 65(8), 2020): the
set-valued multiplier :math:`s_{k+1} \in \operatorname{Sgn}(e_{k+1})` and
:math:`|e_{k+1}|^{1/2}` at :math:`t_{k+1}`. With :math:`h = \Delta t`:

.. math::

    e_{k+1} + h\alpha_k |e_{k+1}|^{1/2} s_{k+1} + h^2\beta(\alpha_k) s_{k+1} &= v_k,
        \qquad v_k = e_k + h(\hat x_{2,k} + h\hat f_k) - \Delta y_k \\
    \hat x_{2,k+1} &= \hat x_{2,k} + h\hat f_k - h\beta(\alpha_k) s_{k+1} \\
    \alpha_{k+1} &= \Pi_{[\alpha_{min}, \alpha_{max}]}\big(\alpha_k + h\,\mathrm{rate}\,
        \operatorname{sign}(|e_{k+1}| - \mu)\big),
        \qquad \beta(\alpha) = 2\varepsilon\alpha + \lambda + 4\varepsilon^2

solved in closed form exactly as in :mod:`smo.sosmo_implicit` (projection on
:math:`[-h^2\beta, h^2\beta]`, then the root of :math:`\rho^2 + h\alpha\rho = |v| -
h^2\beta`).

**Decisions.**

* *The gain is explicit in the step.* The injections of step ``k`` use :math:`\alpha_k`;
  only the multiplier is implicit. Taking :math:`\alpha_{k+1}` inside the inclusion would
  couple it with :math:`\operatorname{sign}(|e_{k+1}| - \mu)`, a second discontinuity
  with no closed form; the gain moves by at most ``h rate`` per step (a few per mille of
  it), so the explicit gain changes the step by as little.
* *Sliding loss is read on* :math:`e_{k+1}`, the error the implicit step leaves, not on
  :math:`e_k` as under Euler. On the sliding set the step ends exactly at
  :math:`e_{k+1} = 0` and the gain decreases; it grows once the perturbation outruns
  :math:`h^2\beta` by enough to leave an error above :math:`\mu`
  (:math:`|v_k| - h^2\beta > \mu + h\alpha\sqrt\mu`). Under this scheme the Euler
  step's own chattering (:math:`O(\beta h^2)`) is gone, so :math:`\mu` needs to cover
  the sensor only; :func:`smo.sosmo_adaptive.mu_rule` still gives the Euler floor, which
  is safe (the threshold is only higher).

State, parameters, force and start are those of :mod:`smo.sosmo_adaptive`: the block
``[e, x2_hat, z2_bar, alpha]``, :math:`\alpha(0) = \alpha_{min}`,
:math:`\hat F_x = \bar z_2 / U`; :math:`\tau` may be below ``dt`` here (as in
:mod:`smo.sosmo_implicit`: :math:`a \to 0` is the unfiltered equivalent injection). One
step in this exact order of floating-point operations
(:func:`smo.laws.sosmo_adaptive_implicit_step`, mirrored by ``tests/reference.py``), with
:math:`k_\beta, k_\tau, c_\beta, c_\tau, r` of :mod:`smo.sosmo_adaptive` and the zero
offsets :math:`z_\alpha, z_c` (1 on a frozen lane):

.. math::

    b_\alpha &= h\alpha_k + z_\alpha, \quad b_\beta = k_\beta\alpha_k + c_\beta, \quad
        b_\tau = k_\tau\alpha_k + c_\tau, \quad c = h b_\beta + z_c \\
    w &= \hat x_{2,k} + h\hat f_k, \qquad v = (e_k + h w) + (-\Delta y_k) \\
    p &= \min(\max(v, -c), c), \qquad u = v - p, \qquad s = p / c \\
    \rho &= (|u| + |u|) / \big(b_\alpha + \sqrt{b_\alpha b_\alpha + 4|u|}\big), \qquad
        e_{k+1} = \operatorname{copysign}(\rho\rho, u) \\
    \hat x_{2,k+1} &= w - b_\beta s, \qquad \bar z_{2,k+1} = a\bar z_{2,k} - b_\tau s \\
    \alpha_{k+1} &= \min\big(\max(\alpha_k + \operatorname{copysign}(r, |e_{k+1}| - \mu),
        \alpha_{min}), \alpha_{max}\big)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import laws, sosmo_adaptive
from .gains import AdaptiveSOSMOGains
from .laws import lane
from .sosmo_adaptive import STATES  # the same state layout

__all__ = [
    "AdaptiveSOSMOImplicitParams",
    "prescale",
    "step",
    "STATES",
]


@dataclasses.dataclass(eq=False)
class AdaptiveSOSMOImplicitParams(sosmo_adaptive.AdaptiveSOSMOParams):
    """:class:`smo.sosmo_adaptive.AdaptiveSOSMOParams` plus the offsets ``Z``.

    Attributes
    ----------
    Z : ndarray, shape (2, 4, B)
        ``[z_alpha, z_c]``: 0, and 1 on a frozen lane (module docstring).
    """

    Z: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((2, 4, 0)))

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero injections and gain, hold
        the filter; the offsets make the projection and root constants 1 (finite steps)."""
        super().freeze(lanes)
        w, b = lanes
        self.Z[:, w, b] = 1.0


def prescale(
    gains: AdaptiveSOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> AdaptiveSOSMOImplicitParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays: those of
    :func:`smo.sosmo_adaptive.prescale` (same bits) and ``Z = 0``."""
    p = sosmo_adaptive.prescale(gains, U, dt, B, dtype)
    fields = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    return AdaptiveSOSMOImplicitParams(**fields, Z=np.zeros((2, 4, B), dtype=dtype))


def step(p, w, b, e, x2, zf, g, mdy, dtf):
    """The binding of :func:`smo.laws.sosmo_adaptive_implicit_step` (both backends,
    :mod:`smo.registry`); the state ``(e, x2, zf, alpha)``, force and start as
    :mod:`smo.sosmo_adaptive`."""
    K, C, Z, r = lane(p.K, w, b), lane(p.C, w, b), lane(p.Z, w, b), lane(p.r, w, b)
    lo, hi, mu, a = lane(p.g_lo, w, b), lane(p.g_hi, w, b), lane(p.mu, w, b), lane(p.a, w, b)
    return laws.sosmo_adaptive_implicit_step(
        e, x2, zf, g, mdy, dtf, K, C, Z, r, lo, hi, mu, a, p.dt
    )
