r"""Second-order (super-twisting) sliding-mode observer (SOSMO, eqs. 21-22, 32), batched.

Arrays are wheel-major ``(4, B)`` like :mod:`smo.fosmo`. With :math:`e = \hat x_1 - y`:

.. math::

    z_1 = -\alpha |e|^{1/2} \operatorname{sign} e, \quad z_2 = -\beta \operatorname{sign} e,
    \quad \dot{\hat x}_1 = \hat x_2 + z_1 \;(21), \quad \dot{\hat x}_2 = \hat f + z_2 \;(22)

and the force is the low-passed equivalent injection (eq. 32)

.. math:: \hat F_x = U^{-1} \bar z_2, \qquad \tau \dot{\bar z}_2 = z_2 - \bar z_2 .

Discretisation: forward Euler, simultaneous update, gains pre-scaled by ``dt``,
``sign`` as ``copysign`` (sign(+0) = +1). The low-pass is discretised **exactly** for an
injection held over the step (zero-order hold): :math:`\bar z_{2,k+1} = a \bar z_{2,k} +
(1-a) z_{2,k}` with :math:`a = e^{-\Delta t/\tau}` (``1 - a`` computed as
``-expm1(-dt/tau)``). One step, in this exact order of floating-point operations (mirrored
by ``tests/reference.py``):

.. math::

    c_1 &= b_\alpha \operatorname{copysign}(\sqrt{|e_k|}, e_k), \quad b_\alpha = \Delta t\,\alpha \\
    e_{k+1} &= \big((e_k + \Delta t\,\hat x_{2,k}) - c_1\big) - \Delta y_k \\
    \hat x_{2,k+1} &= (\hat x_{2,k} + \Delta t \hat f_k) - b_\beta s_k,
        \quad b_\beta = \Delta t\,\beta \\
    \bar z_{2,k+1} &= a\,\bar z_{2,k} - b_\tau s_k, \quad b_\tau = (1-a)\beta

and :math:`\hat F_{x,k} = \bar z_{2,k} / U`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .gains import SOSMOGains

__all__ = ["SOSMOParams", "prescale", "run", "force", "STATES"]

#: state buffers: output error e [rad], omega_hat [rad/s], filtered injection z2_bar [rad/s^2]
STATES: tuple[str, ...] = ("e", "x2", "zf")


@dataclasses.dataclass(eq=False)
class SOSMOParams:
    """Pre-scaled SOSMO parameters, each ``(4, B)`` wheel-major.

    Attributes
    ----------
    b_alpha, b_beta : ndarray, shape (4, B)
        ``dt * alpha``, ``dt * beta``.
    a : ndarray, shape (4, B)
        Low-pass pole ``exp(-dt / tau)``.
    b_tau : ndarray, shape (4, B)
        ``(1 - a) * beta``.
    U : ndarray, shape (4, B)
        ``U_hat = -r_hat / J_hat``.
    dt : float
    """

    b_alpha: np.ndarray
    b_beta: np.ndarray
    a: np.ndarray
    b_tau: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero injections, hold the filter."""
        for arr in (self.b_alpha, self.b_beta, self.b_tau):
            arr[lanes] = 0.0
        self.a[lanes] = 1.0


def prescale(
    gains: SOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> SOSMOParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled ``(4, B)`` arrays."""
    g = gains.broadcast(B)

    def wm(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(x, dtype=dtype).T)

    one_minus_a = -np.expm1(-dt / g["tau"])
    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))
    return SOSMOParams(
        b_alpha=wm(dt * g["alpha"]),
        b_beta=wm(dt * g["beta"]),
        a=wm(np.exp(-dt / g["tau"])),
        b_tau=wm(one_minus_a * g["beta"]),
        U=np.ascontiguousarray(Ub.astype(dtype)),
        dt=float(dt),
    )


def run(
    p: SOSMOParams,
    e: np.ndarray,
    x2: np.ndarray,
    zf: np.ndarray,
    dy: np.ndarray,
    dtf: np.ndarray,
) -> None:
    """Step ``n = len(dy)`` samples in place, row ``i`` -> row ``i + 1``.

    Parameters
    ----------
    p : SOSMOParams
    e, x2, zf : ndarray, shape (>= n + 1, 4, B)
        State buffers (error, omega_hat, filtered injection); row 0 is the start state.
    dy : ndarray, shape (n, 4, 1)
        ``y_{k+1} - y_k`` [rad].
    dtf : ndarray, shape (n, 4, 1)
        ``dt * f_hat_k`` [rad/s].
    """
    dt = p.dt
    ba, bb, a, bt = p.b_alpha, p.b_beta, p.a, p.b_tau
    c1 = np.empty_like(ba)
    c2 = np.empty_like(ba)
    c3 = np.empty_like(ba)
    tmp = np.empty_like(ba)
    cs, mul, add, sub = np.copysign, np.multiply, np.add, np.subtract
    absolute, sqrt = np.absolute, np.sqrt
    for i in range(dy.shape[0]):
        ei, x2i, zi = e[i], x2[i], zf[i]
        en, x2n, zn = e[i + 1], x2[i + 1], zf[i + 1]
        absolute(ei, out=c1)
        sqrt(c1, out=c1)
        cs(c1, ei, out=c1)
        mul(ba, c1, out=c1)
        cs(bb, ei, out=c2)
        cs(bt, ei, out=c3)
        mul(x2i, dt, out=tmp)
        add(ei, tmp, out=en)
        sub(en, c1, out=en)
        sub(en, dy[i], out=en)
        add(x2i, dtf[i], out=x2n)
        sub(x2n, c2, out=x2n)
        mul(a, zi, out=zn)
        sub(zn, c3, out=zn)


def force(p: SOSMOParams, states: dict[str, np.ndarray], m: int) -> np.ndarray:
    """Force estimate [N], shape (m, 4, B): ``z2_bar / U_hat`` (eq. 32)."""
    return np.divide(states["zf"][:m], p.U)


def force_state(p: SOSMOParams, fx0: np.ndarray) -> np.ndarray:
    """Filter state ``(4, B)`` for an initial force estimate ``fx0`` (4,) [N]: ``U fx0``."""
    return p.U * np.asarray(fx0, dtype=float)[:, None]
