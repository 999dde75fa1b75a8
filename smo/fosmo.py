r"""First-order sliding-mode observer (FOSMO, paper eq. 10), batched over lanes.

A *lane* is one wheel of one gain setting. Arrays are wheel-major ``(4, B)`` (C order),
so every ufunc runs over a long contiguous row; signals per sample are ``(4,)`` and are
broadcast down the rows as ``(4, 1)``.

With the output error :math:`e = \hat x_1 - y` the observer is

.. math::

    \dot{\hat x}_1 = \hat x_2 - \lambda_1 \operatorname{sign} e, \qquad
    \dot{\hat x}_2 = \hat f + U \hat x_3 - \lambda_2 \operatorname{sign} e, \qquad
    \dot{\hat x}_3 = -\lambda_3 \operatorname{sign} e

with :math:`U = -\hat r/\hat J` and :math:`\hat f = (C_m - T)/\hat J`; the force estimate
is :math:`\hat x_3` [N].

Discretisation (DESIGN.md): forward Euler at the sample step ``dt``, simultaneous update;
sample ``k`` (``dy_k = y_{k+1} - y_k`` and ``f_hat_k``) moves the state from ``t_k`` to
``t_{k+1}``. The state is kept as the error ``e`` rather than :math:`\hat x_1` (no
cancellation against a large angle), gains are pre-scaled by ``dt``, and
:math:`\operatorname{sign}` is ``copysign``, i.e. **sign(+0) = +1, sign(-0) = -1** (the
set-valued sign at 0 is [-1, 1]; any member is valid). One step, in this exact order
of floating-point operations (the reference loop in ``tests/reference.py`` mirrors it):

.. math::

    e_{k+1} &= \big((e_k + \Delta t\,\hat x_{2,k}) - a_1 s_k\big) - \Delta y_k \\
    \hat x_{2,k+1} &= \big((\hat x_{2,k} + (\Delta t\,U)\,\hat x_{3,k}) + \Delta t\,\hat f_k\big)
        - a_2 s_k \\
    \hat x_{3,k+1} &= \hat x_{3,k} - a_3 s_k

with :math:`s_k = \operatorname{sign} e_k`, :math:`a_i = \Delta t\,\lambda_i`. Because
``copysign`` keeps only a magnitude, the force state is stored as
``q = sign(lambda3) * x3_hat`` (exact: a sign flip), see :class:`FOSMOParams`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .gains import FOSMOGains

__all__ = ["FOSMOParams", "prescale", "run", "force", "STATES"]

#: state buffers, in order: output error e [rad], omega_hat [rad/s], q = sign(lambda3) x3_hat [N]
STATES: tuple[str, ...] = ("e", "x2", "q")


@dataclasses.dataclass(eq=False)
class FOSMOParams:
    """Pre-scaled FOSMO parameters, each ``(4, B)`` wheel-major.

    Attributes
    ----------
    a1, a2 : ndarray, shape (4, B)
        ``dt * lambda1``, ``dt * lambda2``.
    a3 : ndarray, shape (4, B)
        ``|dt * lambda3|`` (``copysign`` takes only the magnitude of its first argument).
    sigma : ndarray, shape (4, B)
        ``sign(lambda3)``; the force state is stored as ``q = sigma * x3_hat``, so that
        ``q_{k+1} = q_k - copysign(a3, e_k)`` is exactly ``sigma * (x3 - dt lambda3 s)``.
    dtU : ndarray, shape (4, B)
        ``dt * U_hat * sigma`` with ``U_hat = -r_hat / J_hat`` (multiplies ``q``).
    U : ndarray, shape (4, B)
        ``U_hat`` itself.
    dt : float
        Sample step [s].
    """

    a1: np.ndarray
    a2: np.ndarray
    a3: np.ndarray
    sigma: np.ndarray
    dtU: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero gains and input gain."""
        for a in (self.a1, self.a2, self.a3, self.dtU):  # sigma kept: force stays q*sigma
            a[lanes] = 0.0


def prescale(
    gains: FOSMOGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> FOSMOParams:
    """Gains ``(B, 4)`` and ``U_hat`` ``(4,)`` as pre-scaled ``(4, B)`` arrays.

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
    """
    g = gains.broadcast(B)

    def wm(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(x, dtype=dtype).T)

    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))
    sigma = wm(np.sign(g["lambda3"]))
    return FOSMOParams(
        a1=wm(dt * g["lambda1"]),
        a2=wm(dt * g["lambda2"]),
        a3=wm(np.abs(dt * g["lambda3"])),
        sigma=sigma,
        dtU=np.ascontiguousarray((dt * Ub * sigma).astype(dtype)),
        U=np.ascontiguousarray(Ub.astype(dtype)),
        dt=float(dt),
    )


def run(
    p: FOSMOParams,
    e: np.ndarray,
    x2: np.ndarray,
    q: np.ndarray,
    dy: np.ndarray,
    dtf: np.ndarray,
) -> None:
    """Step ``n = len(dy)`` samples, in place, row ``i`` -> row ``i + 1``.

    Parameters
    ----------
    p : FOSMOParams
    e, x2, q : ndarray, shape (>= n + 1, 4, B)
        State buffers; row 0 holds the state at the first sample time, rows ``1..n``
        are overwritten with the states at the following sample times.
    dy : ndarray, shape (n, 4, 1)
        Measured angle increments ``y_{k+1} - y_k`` [rad].
    dtf : ndarray, shape (n, 4, 1)
        ``dt * f_hat_k`` [rad/s].
    """
    dt = p.dt
    a1, a2, a3, dtU = p.a1, p.a2, p.a3, p.dtU
    c1 = np.empty_like(a1)
    c2 = np.empty_like(a1)
    c3 = np.empty_like(a1)
    tmp = np.empty_like(a1)
    cs, mul, add, sub = np.copysign, np.multiply, np.add, np.subtract
    for i in range(dy.shape[0]):
        ei, x2i, x3i = e[i], x2[i], q[i]
        en, x2n, x3n = e[i + 1], x2[i + 1], q[i + 1]
        cs(a1, ei, out=c1)
        cs(a2, ei, out=c2)
        cs(a3, ei, out=c3)
        mul(x2i, dt, out=tmp)
        add(ei, tmp, out=en)
        sub(en, c1, out=en)
        sub(en, dy[i], out=en)
        mul(dtU, x3i, out=tmp)
        add(x2i, tmp, out=x2n)
        add(x2n, dtf[i], out=x2n)
        sub(x2n, c2, out=x2n)
        sub(x3i, c3, out=x3n)


def force(p: FOSMOParams, states: dict[str, np.ndarray], m: int) -> np.ndarray:
    """Force estimate [N], shape (m, 4, B), from state buffers: ``x3_hat = sigma * q``."""
    return np.multiply(states["q"][:m], p.sigma)


def force_state(p: FOSMOParams, fx0: np.ndarray) -> np.ndarray:
    """Force state ``(4, B)`` for an initial force estimate ``fx0`` (4,) [N]: ``q = sigma fx0``."""
    return p.sigma * np.asarray(fx0, dtype=float)[:, None]
