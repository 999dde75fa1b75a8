r"""SOSMO (super-twisting, eqs. 21-22, 32) with the implicit, set-valued step, batched.

Same observer, state layout and interface as :mod:`smo.sosmo` (stacked wheel-major
``(3, 4, B)`` block ``[e, x2_hat, z2_bar]``, inputs ``[-dy_k, dt f_hat_k]``); only the
discretisation differs (Brogliato, Polyakov & Efimov, IEEE TAC 65(8), 2020: implicit
super-twisting). With :math:`e = \hat x_1 - y`, :math:`h = \Delta t`, the set-valued sign
:math:`\operatorname{Sgn}(0) = [-1, 1]`, the multiplier :math:`s_{k+1}` and
:math:`|e|^{1/2}` are taken at :math:`e_{k+1}`, and :math:`\hat x_2` enters :math:`e`
implicitly too:

.. math::

    \hat x_{2,k+1} &= \hat x_{2,k} + h\hat f_k - h\beta s_{k+1} \\
    e_{k+1} &= e_k + h\big(\hat x_{2,k+1} - \alpha |e_{k+1}|^{1/2} s_{k+1}\big) - \Delta y_k,
        \qquad s_{k+1} \in \operatorname{Sgn}(e_{k+1}).

Substituting the first line with the injection-free predictions
:math:`w_k = \hat x_{2,k} + h\hat f_k` and :math:`v_k = e_k + h w_k - \Delta y_k`:

.. math:: e_{k+1} + h\alpha |e_{k+1}|^{1/2} s_{k+1} + h^2\beta s_{k+1} = v_k,

a strictly increasing set-valued map of :math:`e_{k+1}`, so exactly one solution:

* :math:`|v_k| \le h^2\beta` (sliding): :math:`e_{k+1} = 0`,
  :math:`s_{k+1} = v_k / (h^2\beta)`;
* else :math:`s_{k+1} = \operatorname{sign} v_k` and :math:`\rho = |e_{k+1}|^{1/2} \ge 0`
  solves :math:`\rho^2 + h\alpha\rho - u = 0` with :math:`u = |v_k| - h^2\beta > 0`:
  :math:`\rho = 2u / \big(h\alpha + \sqrt{h^2\alpha^2 + 4u}\big)` (the root without
  cancellation), :math:`e_{k+1} = s_{k+1}\rho^2`.

At :math:`|v_k| = h^2\beta` both give ``e = 0``, ``s = sign v`` (continuous; the map
:math:`v \mapsto (e, s)` is Lipschitz: a rounding difference in ``v`` never makes a whole
sign flip).

The force is the equivalent injection :math:`z_2 = -\beta s_{k+1}` through the low-pass of
eq. (32), discretised exactly for ``z2`` held over the step as in :mod:`smo.sosmo`:
:math:`\bar z_{2,k+1} = a\bar z_{2,k} + (1-a) z_2`, :math:`a = e^{-h/\tau}`,
:math:`\hat F_x = \bar z_2 / U`. Under this scheme :math:`\tau` may be below ``dt``:
for :math:`\tau \le h/750` the pole rounds to :math:`a = 0`, :math:`1 - a = 1` and
:math:`\hat F_{x,k+1} = -\beta s_{k+1} / U` (no filter).

A sliding step (``e_{k+1} = 0``) is deadbeat in the speed,
:math:`\hat x_{2,k+1} = (\Delta y_k - e_k)/h`, and with ``e_k = 0``

.. math:: -\beta s_{k+1} = (\Delta y_k/h - \hat x_{2,k})/h - \hat f_k,

so once ``e_{k-1} = e_k = e_{k+1} = 0`` (from the third sample on the set) the force is
the angle's second difference :math:`(\Delta y_k - \Delta y_{k-1})/h^2` minus the known
input, over ``U``: :math:`F_x` exactly for a constant force, an exact model and ideal
angles (up to the rounding of a second difference, ~ eps max|phi| / (h^2 |U|)). The set
is kept while that second difference minus :math:`\hat f_k` stays within
:math:`\pm\beta` (the discrete form of the condition on :math:`\beta`).

One step, in this exact order of floating-point operations
(:func:`smo.laws.sosmo_implicit_step`; ``tests/reference.py`` mirrors it), with
:math:`b_\alpha = \Delta t\,\alpha`, :math:`b_\beta = \Delta t\,\beta`,
:math:`c = \Delta t\,b_\beta`, :math:`b_\tau = (1-a)\beta`:

.. math::

    w &= \hat x_{2,k} + \Delta t\,\hat f_k, \qquad
    v = (e_k + \Delta t\,w) + (-\Delta y_k) \\
    p &= \min(\max(v, -c), c), \qquad u = v - p, \qquad s = p / c \\
    \rho &= (|u| + |u|) / \big(b_\alpha + \sqrt{b_\alpha b_\alpha + 4|u|}\big), \qquad
        e_{k+1} = \operatorname{copysign}(\rho\rho, u) \\
    \hat x_{2,k+1} &= w - b_\beta s, \qquad \bar z_{2,k+1} = a\bar z_{2,k} - b_\tau s

(on the sliding set ``p = v`` exactly, so ``u = 0`` and ``e_{k+1}`` is exactly 0;
outside it ``s = ±1`` exactly).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import laws, sosmo
from .gains import SOSMOGains
from .laws import lane
from .sosmo import STATES

__all__ = ["SOSMOImplicitParams", "prescale", "step", "STATES"]


@dataclasses.dataclass(eq=False)
class SOSMOImplicitParams:
    """Pre-scaled implicit-SOSMO parameters, wheel-major, each ``(4, B)`` (stacks noted).

    Attributes
    ----------
    b_alpha, b_alpha2 : ndarray
        ``dt alpha`` and its square ``b_alpha * b_alpha``.
    c, neg_c : ndarray
        ``dt (dt beta)`` and its negative: the projection interval of ``h^2 beta s``.
    Bbt : ndarray, shape (2, 4, B)
        ``[dt beta, (1 - a) beta]`` (``x2`` and low-pass injections per unit ``s``).
    a : ndarray
        Low-pass pole ``exp(-dt / tau)`` (libm, as :func:`smo.sosmo.prescale`).
    U : ndarray
        ``U_hat = -r_hat / J_hat``.
    dt : float
    """

    b_alpha: np.ndarray
    b_alpha2: np.ndarray
    c: np.ndarray
    neg_c: np.ndarray
    Bbt: np.ndarray
    a: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: no injection into x2, hold the
        filter; the projection and root keep unit constants so every step stays finite."""
        w, b = lanes
        for arr, value in ((self.b_alpha, 1.0), (self.b_alpha2, 1.0), (self.c, 1.0)):
            arr[w, b] = value
        self.neg_c[w, b] = -1.0
        self.Bbt[:, w, b] = 0.0
        self.a[w, b] = 1.0


def prescale(
    gains: SOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> SOSMOImplicitParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays.

    ``b_alpha``, ``dt beta``, ``(1 - a) beta``, ``a`` and ``U`` are those of
    :func:`smo.sosmo.prescale` (same bits); ``c = dt * (dt beta)``.
    """
    p = sosmo.prescale(gains, U, dt, B, dtype)
    c = np.multiply(p.dt, p.Bbt[0], dtype=dtype)
    return SOSMOImplicitParams(
        b_alpha=p.b_alpha,
        b_alpha2=p.b_alpha * p.b_alpha,
        c=c,
        neg_c=np.negative(c),
        Bbt=p.Bbt,
        a=np.ascontiguousarray(p.M[2]),
        U=p.U,
        dt=p.dt,
    )


def step(p, w, b, e, x2, zf, g, mdy, dtf):
    """The binding of :func:`smo.laws.sosmo_implicit_step` (both backends,
    :mod:`smo.registry`); ``g`` unused, passed through. Force and start: those of
    :mod:`smo.sosmo`."""
    ba, ba2, c, nc = (
        lane(p.b_alpha, w, b),
        lane(p.b_alpha2, w, b),
        lane(p.c, w, b),
        lane(p.neg_c, w, b),
    )
    Bbt, a = lane(p.Bbt, w, b), lane(p.a, w, b)
    e, x2, zf = laws.sosmo_implicit_step(e, x2, zf, mdy, dtf, ba, ba2, c, nc, Bbt, a, p.dt)
    return e, x2, zf, g
