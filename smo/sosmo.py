r"""Second-order (super-twisting) sliding-mode observer (SOSMO, eqs. 21-22, 32), batched.

The state of one sample time is a stacked, wheel-major ``(3, 4, B)`` block
``[e, x2_hat, z2_bar]`` like :mod:`smo.fosmo`. With :math:`e = \hat x_1 - y`:

.. math::

    z_1 = -\alpha |e|^{1/2} \operatorname{sign} e, \quad z_2 = -\beta \operatorname{sign} e,
    \quad \dot{\hat x}_1 = \hat x_2 + z_1 \;(21), \quad \dot{\hat x}_2 = \hat f + z_2 \;(22)

and the force is the low-passed equivalent injection (eq. 32)

.. math:: \hat F_x = U^{-1} \bar z_2, \qquad \tau \dot{\bar z}_2 = z_2 - \bar z_2 .

Discretisation: forward Euler, simultaneous update, gains pre-scaled by ``dt``, the sign
applied as the IEEE sign bit of ``e`` (``copysign``; sign(+0) = +1). The low-pass is
discretised **exactly** for an injection held over the step (zero-order hold):
:math:`\bar z_{2,k+1} = a \bar z_{2,k} + (1-a) z_{2,k}` with :math:`a = e^{-\Delta t/\tau}`
(``1 - a`` computed as ``-expm1(-dt/tau)``). One step, in this exact order of
floating-point operations (:func:`smo.laws.sosmo_step`; mirrored by
``tests/reference.py``):

.. math::

    c_1 &= \operatorname{copysign}(b_\alpha \sqrt{|e_k|}, e_k), \quad b_\alpha = \Delta t\,\alpha \\
    e_{k+1} &= \big((e_k - c_1) + \Delta t\,\hat x_{2,k}\big) + (-\Delta y_k) \\
    \hat x_{2,k+1} &= (\hat x_{2,k} - b_\beta s_k) + \Delta t \hat f_k,
        \quad b_\beta = \Delta t\,\beta \\
    \bar z_{2,k+1} &= a\,\bar z_{2,k} - b_\tau s_k, \quad b_\tau = (1-a)\beta

and :math:`\hat F_{x,k} = \bar z_{2,k} / U`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import laws
from .gains import SOSMOGains
from .laws import lane

__all__ = ["SOSMOParams", "prescale", "step", "force", "start", "STATES"]

#: stacked state rows: output error e [rad], omega_hat [rad/s], z2_bar [rad/s^2]
STATES: tuple[str, ...] = ("e", "x2", "zf")


@dataclasses.dataclass(eq=False)
class SOSMOParams:
    """Pre-scaled SOSMO parameters, wheel-major.

    Attributes
    ----------
    b_alpha : ndarray, shape (4, B)
        ``dt * alpha``.
    Bbt : ndarray, shape (2, 4, B)
        ``[dt * beta, (1 - a) * beta]`` (>= 0; the sign of ``e`` is OR-ed in).
    M : ndarray, shape (3, 4, B)
        Row factors ``[1, 1, a]`` with the low-pass pole ``a = exp(-dt / tau)``.
    U : ndarray, shape (4, B)
        ``U_hat = -r_hat / J_hat``.
    dt : float
    """

    b_alpha: np.ndarray
    Bbt: np.ndarray
    M: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero injections, hold the filter."""
        w, b = lanes
        self.b_alpha[w, b] = 0.0
        self.Bbt[:, w, b] = 0.0
        self.M[2, w, b] = 1.0


def prescale(
    gains: SOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> SOSMOParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled wheel-major arrays."""
    g = gains.broadcast(B)
    tau = g["tau"].T
    beta = g["beta"].T
    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))
    # libm exp/expm1 element by element (numpy's SIMD exp may differ by an ulp with the
    # array length; the pole must not depend on B)
    x = (-dt / tau).ravel().tolist()
    a = np.array([math.exp(v) for v in x]).reshape(tau.shape)
    one_minus_a = np.array([-math.expm1(v) for v in x]).reshape(tau.shape)
    M = np.stack([np.ones((4, B)), np.ones((4, B)), a])
    return SOSMOParams(
        b_alpha=np.ascontiguousarray(dt * g["alpha"].T, dtype=dtype),
        Bbt=np.ascontiguousarray(np.stack([dt * beta, one_minus_a * beta]), dtype=dtype),
        M=np.ascontiguousarray(M, dtype=dtype),
        U=np.ascontiguousarray(Ub, dtype=dtype),
        dt=float(dt),
    )


def step(p, w, b, e, x2, zf, g, mdy, dtf):
    """The binding of :func:`smo.laws.sosmo_step` (both backends, :mod:`smo.registry`);
    ``g`` unused, passed through."""
    ba, Bbt, a = lane(p.b_alpha, w, b), lane(p.Bbt, w, b), lane(p.M, w, b)[2]
    e, x2, zf = laws.sosmo_step(e, x2, zf, mdy, dtf, ba, Bbt, a, p.dt)
    return e, x2, zf, g


def force(p, w, b, zf):
    """The binding of :func:`smo.laws.sosmo_force`: ``z2_bar / U_hat`` [N] (eq. 32; every
    SOSMO, fixed or adaptive gain, both schemes)."""
    return laws.sosmo_force(zf, lane(p.U, w, b))


def start(p: SOSMOParams, fx0: np.ndarray) -> np.ndarray:
    """Filter state ``(4, B)`` for an initial force estimate ``fx0`` (4,) [N]: ``U fx0``
    (every SOSMO)."""
    return p.U * np.asarray(fx0, dtype=float)[:, None]
