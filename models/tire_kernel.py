r"""The tire the simulation steps: relaxed-slip state, :class:`TireModel` and its kernel.

:meth:`TireModel.step` is the readable reference (:func:`models.tire.relax_slip` then
:func:`models.tire.tire_forces`, whose laws and references are in :mod:`models.tire`);
:class:`TireKernel` is the same arithmetic on preallocated ``(2, *shape)`` buffers, bit
for bit (``tests/test_tire.py``), which the simulation steps serial and batched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tire import (
    ArrayLike,
    TireParams,
    combined_forces,
    low_speed_weight,
    relax_slip,
    tire_forces,
)
from .validate import check_positive


@dataclass
class TireState:
    """Relaxed slips, arrays of one shape (e.g. ``(nsim, 4)``), updated in place.

    Attributes
    ----------
    kappa : ndarray
        Relaxed longitudinal slip ratio [-] (log it as ``slip_ratio``).
    alpha : ndarray
        Relaxed slip angle [rad] (log it as ``slip_angle``).
    """

    kappa: np.ndarray
    alpha: np.ndarray


class TireModel:
    """Transient Magic Formula tire: the one tire law, and its fast kernel.

    :meth:`step` is the readable reference, :func:`relax_slip` then :func:`tire_forces`
    on arrays of any shape; :meth:`kernel` gives :class:`TireKernel`, the same
    arithmetic on preallocated buffers, which the simulation steps (serial and batch).

    Parameters
    ----------
    params : TireParams
        The tire; its constants are precomputed here.

    Examples
    --------
    >>> tm = TireModel(TireParams())
    >>> st = tm.initial_state((4,))
    >>> fx, fy = tm.step(st, omega, 0.29, vx, vy, fz, mu, 1e-3)  # doctest: +SKIP
    """

    def __init__(self, params: TireParams | None = None) -> None:
        self.params = params if params is not None else TireParams()
        p = self.params
        self._kp = p.longitudinal.peak_slip()
        self._ap = p.lateral.peak_slip()
        self._ellipse = p.combined == "ellipse"

    def kernel(self, shape: tuple[int, ...]) -> TireKernel:
        """The preallocated array path for states of ``shape`` (:class:`TireKernel`)."""
        return TireKernel(self, shape)

    def initial_state(self, shape: int | tuple[int, ...]) -> TireState:
        """Zero slips of ``shape`` (a car at rest or rolling freely)."""
        return TireState(kappa=np.zeros(shape), alpha=np.zeros(shape))

    def step(
        self,
        state: TireState,
        omega: ArrayLike,
        radius: ArrayLike,
        vx: ArrayLike,
        vy: ArrayLike,
        fz: ArrayLike,
        mu: ArrayLike,
        dt: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance the relaxed slips by ``dt`` and return the forces ``(fx, fy)`` [N].

        Parameters
        ----------
        state : TireState
            Updated in place; its arrays fix the shape, e.g. ``(4,)`` or ``(nsim, 4)``.
        omega : array_like
            Wheel spin rate [rad/s].
        radius : array_like
            Effective rolling radius [m].
        vx, vy : array_like
            Contact-point velocity in the wheel frame [m/s].
        fz : array_like
            Normal load [N] (>= 0; 0 gives zero force).
        mu : array_like
            Road friction per wheel [-] (mu-split, mu-step).
        dt : float
            Step [s], > 0.

        Returns
        -------
        fx, fy : ndarray
            Wheel-frame forces of ``state``'s shape (module docstring for signs).
        """
        check_positive("TireModel.step", "dt", dt, unit="s")
        kappa = state.kappa
        p = self.params
        k, a = relax_slip(kappa, state.alpha, omega, radius, vx, vy, dt, p)
        kappa[...] = k
        state.alpha[...] = a
        return tire_forces(kappa, state.alpha, omega, radius, vx, vy, fz, mu, p)


class TireKernel:
    r"""The array path of :meth:`TireModel.step` for one shape, on preallocated buffers.

    Bit for bit the arithmetic of :func:`relax_slip` + :func:`tire_forces` (the
    reference, ``tests/test_tire.py``), with the longitudinal and lateral directions
    stacked into ``(2, *shape)`` arrays so that each NumPy call does both: the slip
    relaxation

    .. math:: \begin{pmatrix}\kappa\\ \alpha\end{pmatrix} \leftarrow
              \frac{\begin{pmatrix}\kappa\\ \alpha\end{pmatrix}
              + \frac{dt}{\sigma}\begin{pmatrix}\omega r - v_x\\ -v_y\end{pmatrix}}
              {1 + \frac{dt}{\sigma} |v_x|}

    and the friction-ellipse Magic Formula ``F = D mu fz sin(C atan(B s - E (B s -
    atan B s)))`` at ``s = rho (kappa_pk, alpha_pk)``, scaled by ``(s_x, s_y) / rho``.
    Per step this is about 20 NumPy calls on ``(2, n, 4)`` instead of about 50 on
    ``(n, 4)`` with their temporaries (the tire's share of every simulation step).

    Parameters
    ----------
    model : TireModel
    shape : tuple of int
        State shape, e.g. ``(nsim, 4)``.

    Attributes
    ----------
    state : TireState
        The relaxed slips, views ``ka[0]`` (kappa) and ``ka[1]`` (alpha) of one
        ``(2, *shape)`` block ``ka``; step only this state.
    """

    def __init__(self, model: TireModel, shape: tuple[int, ...]) -> None:
        p = model.params
        self.model, self.params, self.shape = model, p, tuple(shape)
        s2 = (2, *self.shape)
        self.ka = np.zeros(s2)
        self.state = TireState(kappa=self.ka[0], alpha=self.ka[1])
        mfx, mfy = p.longitudinal, p.lateral

        def per_direction(x: float, y: float) -> np.ndarray:
            # full (2, *shape) constants: NumPy is slower broadcasting a (2, 1, 1)
            out = np.empty(s2)
            out[0], out[1] = x, y
            return out

        self._peak = per_direction(model._kp, model._ap)
        self._B = per_direction(mfx.B, mfy.B)
        self._C = per_direction(mfx.C, mfy.C)
        self._D = per_direction(mfx.D, mfy.D)
        self._E = per_direction(mfx.E, mfy.E)
        self._sigma = (p.relaxation_length_x, p.relaxation_length_y)
        self._c = np.empty(s2)
        self._dt: float | None = None
        self._u, self._den, self._s, self._x = (np.empty(s2) for _ in range(4))
        self._t1, self._t2, self._dm = (np.empty(s2) for _ in range(3))
        self._avx, self._rho, self._fzp = (np.empty(self.shape) for _ in range(3))
        self._eff = np.empty(s2)
        self._u01 = (self._u[0], self._u[1])
        self._s01 = (self._s[0], self._s[1])
        self._ellipse = model._ellipse

    def step(
        self,
        omega: np.ndarray,
        radius: float,
        vx: np.ndarray,
        vy: np.ndarray,
        fz: np.ndarray,
        mu: ArrayLike,
        dt: float,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance :attr:`state` by ``dt``; return ``out`` = ``(fx, fy)`` stacked [N].

        Parameters
        ----------
        omega, vx, vy, fz : ndarray, shape ``shape``
            As :meth:`TireModel.step`.
        radius : float
            Effective rolling radius [m].
        mu : array_like
            Road friction, broadcastable to ``shape``.
        dt : float
            Step [s], > 0.
        out : ndarray, shape ``(2, *shape)``, optional
            Where to write the forces (a new array if omitted), C-contiguous.

        Returns
        -------
        ndarray, shape ``(2, *shape)``
            ``out[0] = fx``, ``out[1] = fy``.
        """
        if dt != self._dt:
            check_positive("TireKernel.step", "dt", dt, unit="s")
            self._c[0], self._c[1] = dt / self._sigma[0], dt / self._sigma[1]
            self._dt = dt
        if out is None:
            out = np.empty((2, *self.shape))
        # (out as the positional third argument of each ufunc but maximum: cheaper here)
        p, ka, u, den, avx = self.params, self.ka, self._u, self._den, self._avx
        u0, u1 = self._u01
        # relax_slip, both directions at once
        np.abs(vx, avx)
        np.multiply(omega, radius, u0)
        np.subtract(u0, vx, u0)
        np.negative(vy, u1)
        np.multiply(u, self._c, u)
        np.add(ka, u, ka)
        np.multiply(avx, self._c, den)
        np.add(den, 1.0, den)
        np.divide(ka, den, ka)
        # tire_forces: the low-speed damping only where some |vx| < v_low
        slip = ka
        if not avx.min() >= p.v_low:
            w = low_speed_weight(avx, p.v_low)
            uk = np.asarray(omega) * radius - vx
            slip = self._eff
            np.add(ka[0], w * p.low_speed_damping_x * uk, slip[0])
            np.subtract(ka[1], w * p.low_speed_damping_y * np.asarray(vy), slip[1])
        if not self._ellipse:
            fx, fy = combined_forces(slip[0], slip[1], fz, mu, p)
            out[0], out[1] = fx, fy
            return out
        # combined_forces, "ellipse"; transcendental calls never in place
        s, rho, x, t1, t2, dm = self._s, self._rho, self._x, self._t1, self._t2, self._dm
        s0, s1 = self._s01
        np.divide(slip, self._peak, s)
        np.hypot(s0, s1, rho)
        np.maximum(rho, 1e-12, out=rho)
        np.multiply(rho, self._peak, x)
        np.multiply(self._B, x, x)  # magic_formula: x = B slip ...
        np.arctan(x, t1)
        np.subtract(x, t1, t1)
        np.multiply(self._E, t1, t1)
        np.subtract(x, t1, t1)
        np.arctan(t1, t2)
        np.multiply(self._C, t2, t2)
        np.sin(t2, t1)
        np.multiply(self._D, mu, dm)
        np.maximum(fz, 0.0, out=self._fzp)
        np.multiply(dm, self._fzp, dm)
        np.multiply(dm, t1, dm)  # ... = D mu fz sin(C atan(arg))
        np.divide(s, rho, s)
        np.multiply(dm, s, out)
        return out
