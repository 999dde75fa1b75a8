r"""Steady-state Kalman filter baseline, batched over lanes (docs/physics.md, "The Kalman
baseline").

The filter's model is the observers' wheel model with the force as a random walk:

.. math::

    \dot\varphi = \omega, \qquad \dot\omega = \hat f + U F_x + w_\omega, \qquad
    \dot F_x = w, \qquad y_k = \varphi(t_k) + v_k

with :math:`U = -\hat r/\hat J`, :math:`\hat f = (C_m - T)/\hat J` as for the SMOs,
white noises of intensities ``q`` [N²/s] (``w``) and ``q_omega`` [rad²/s³]
(``w_omega``), and a sample variance ``r`` [rad²] (:class:`smo.gains.KalmanGains`). It
is linear, so it cannot chatter.

Discretisation (docs/physics.md, "Discretisations"): forward Euler at the sample step
:math:`\Delta t`, with the noise integrated the same way (Euler-Maruyama), so the
filter's discrete model is exactly the one the forward-Euler observers integrate:

.. math::

    x_{k+1} = F x_k + G\,\Delta t \hat f_k + w_k, \quad
    F = \begin{bmatrix} 1 & \Delta t & 0 \\ 0 & 1 & \Delta t U \\ 0 & 0 & 1 \end{bmatrix},
    \quad G = \begin{bmatrix} 0 \\ 1 \\ 0 \end{bmatrix}, \quad
    Q = \operatorname{cov} w_k = \operatorname{diag}(0,\ q_\omega \Delta t,\ q \Delta t),

:math:`H = [1, 0, 0]`, :math:`R = r`. (The exact Van Loan ``Q`` would add
:math:`O(\Delta t^3)` cross terms belonging to the exact transition :math:`e^{A\Delta t}`,
not to the Euler ``F``.)

Gain: ``P`` is the steady-state *a-priori* covariance, the stabilising solution of the
discrete algebraic Riccati equation (``scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)``)

.. math::

    P = F P F^\top - F P H^\top (H P H^\top + R)^{-1} H P F^\top + Q,

:math:`K = P H^\top / (H P H^\top + R)` the a-priori (filter) gain and
:math:`L = F K` the predictor gain. The filter runs in **one-step predictor form**, which
is predict-after-update with the a-priori gain written as one simultaneous update:

.. math::

    \hat x_{k|k} = \hat x_{k|k-1} + K \nu_k, \quad
    \hat x_{k+1|k} = F \hat x_{k|k} + G \Delta t \hat f_k
    \;\Longleftrightarrow\;
    \hat x_{k+1|k} = F \hat x_{k|k-1} + G \Delta t \hat f_k + L \nu_k,

with the innovation :math:`\nu_k = y_k - \hat\varphi_{k|k-1} = -e_k`. Sample ``k`` moves
the state from ``t_k`` to ``t_{k+1}``, and the state held at ``t_k`` (histories, metrics)
is :math:`\hat x_{k|k-1}`, before sample ``k`` is used, as for the SMOs. The error
dynamics are :math:`\varepsilon_{k+1} = (F - L H)\varepsilon_k + \dots`; the stabilising
``P`` puts the poles :math:`\operatorname{eig}(F - LH)` (those of :math:`F - KHF` of the
filtered estimate) inside the unit circle.

Numerics: with :math:`D = \operatorname{diag}(1, 1/\Delta t, 1/(\Delta t^2 U))` the
scaled state :math:`z = D^{-1}x` has :math:`F_z = \begin{bmatrix}1&1&0\\0&1&1\\0&0&1
\end{bmatrix}`, :math:`H_z = H` and, divided by ``r``,
:math:`Q_z/r = \operatorname{diag}(0, \rho_\omega, \rho)` with
:math:`\rho = q \Delta t^5 U^2 / r`, :math:`\rho_\omega = q_\omega \Delta t^3 / r`. The
DARE is solved there, both sides divided by :math:`s = \max(1, \rho, \rho_\omega)` (so a
tiny ``r`` of an ideal encoder or a huge ``q`` is as well conditioned as a moderate
one), and mapped back: :math:`P = r\,s\,D \hat P D`, :math:`K = D K_z`. The gains depend
on :math:`(\rho_\omega, \rho)` only, so lanes sharing that pair (wheels of one axle,
settings that differ in scale only) share one solve, and solves are memoised across
calls (the same settings on many trajectories of one car). The distinct pairs of a call
are solved together by doubling (:func:`smo.riccati.solve_discrete_are`, one stacked
iteration for all of them: ~0.1 ms per equation where ``scipy.linalg.solve_discrete_are``
costs 1.5-7 ms); a solution is kept when it converged, its relative residual is at most
``1e-8`` and its poles :math:`\operatorname{eig}(F_z - L_z H_z)` are inside the unit
circle, else that pair is solved by scipy (the residual checked the same way).

The stacked state of one sample time is the wheel-major ``(3, 4, B)`` block
``[e, x2_hat, fx_hat]`` of :mod:`smo.fosmo` (:math:`e = \hat\varphi - y`, no
cancellation against a large angle). One step, in this exact order of floating-point
operations (:func:`smo.laws.kalman_step`; mirrored by ``tests/reference.py``):

.. math::

    e_{k+1} &= \big((e_k - l_1 e_k) + \Delta t\,\hat\omega_k\big) + (-\Delta y_k) \\
    \hat\omega_{k+1} &= \big((\hat\omega_k - l_2 e_k) + (\Delta t\,U)\,\hat F_k\big)
        + \Delta t\,\hat f_k \\
    \hat F_{k+1} &= \hat F_k - l_3 e_k

with :math:`\Delta y_k = y_{k+1} - y_k` and :math:`L = [l_1, l_2, l_3]^\top`.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from models.errors import InputError
from models.trajectory import WHEELS

from . import laws, riccati
from .gains import KalmanGains
from .laws import lane

__all__ = [
    "RHO_RANGE",
    "KalmanParams",
    "check_gains",
    "RiccatiError",
    "prescale",
    "step",
    "force",
    "start",
    "steady_state",
    "STATES",
]

#: stacked state rows: output error e [rad], omega_hat [rad/s], force estimate [N]
STATES: tuple[str, ...] = ("e", "x2", "fx")

#: scaled transition matrix F_z = D^-1 F D (a chain of three integrators)
_FZ = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
_HZ = np.array([[1.0], [0.0], [0.0]])  # H_z^T
#: largest relative DARE residual accepted from the solver (scaled coordinates)
_RESIDUAL_TOL = 1e-8


#: Range of ``rho = q dt^5 U^2 / r`` the gain is solved in (module docstring): the default
#: search box spans ~1e-14 (a force pole at 0.997) to ~1e6 (deadbeat); below 1e-31 the
#: doubling does not settle in 80 steps (scipy's fallback fails from 1e-50 on), and a
#: ``q/r`` that overflows to inf makes the solve singular.
RHO_RANGE = (1e-30, 1e30)


class RiccatiError(ArithmeticError):
    """No accurate stabilising DARE solution for flat lane ``lane`` (``reason`` says why,
    ``hint`` what to change)."""

    def __init__(
        self, lane: int, reason: str, hint: str = "q is negligible next to q_omega, raise q"
    ) -> None:
        super().__init__(f"lane {lane}: {reason}")
        self.lane, self.reason, self.hint = lane, reason, hint


@dataclasses.dataclass(eq=False)
class KalmanParams:
    """Steady-state Kalman gains and couplings, wheel-major.

    Attributes
    ----------
    L : ndarray, shape (3, 4, B)
        Predictor gain ``L = F K`` ``[l1 [-], l2 [1/s], l3 [N/rad]]``.
    Kc : ndarray, shape (2, 4, B)
        Coupling ``[dt, dt U_hat]``: ``e += dt omega_hat``, ``omega_hat += dt U fx_hat``.
    K : ndarray, shape (3, 4, B)
        A-priori (filter) gain ``K = P H^T / (H P H^T + r)``.
    P : ndarray, shape (3, 3, 4, B)
        Steady-state a-priori error covariance of ``[phi, omega, Fx]`` (rad, rad/s, N).
    U : ndarray, shape (4, B)
        ``U_hat = -r_hat / J_hat`` [rad/(N s^2)].
    dt : float
        Sample step [s].
    """

    L: np.ndarray
    Kc: np.ndarray
    K: np.ndarray
    P: np.ndarray
    U: np.ndarray
    dt: float

    def freeze(self, lanes: tuple[np.ndarray, np.ndarray]) -> None:
        """Disconnect lanes ``(wheel_idx, setting_idx)``: zero gain and force coupling."""
        w, b = lanes
        self.L[:, w, b] = 0.0
        self.Kc[1, w, b] = 0.0


@functools.lru_cache(maxsize=4096)
def _scaled_dare(rho_omega: float, rho: float) -> tuple[np.ndarray, np.ndarray, float]:
    """``(P_hat, K_z, s)`` of the scaled DARE (module docstring); ``P/r = s D P_hat D``.

    The scipy path (``scipy.linalg.solve_discrete_are``, ~1.5 ms of Python overhead per
    equation, more when BLAS threads contend): the fallback of :func:`_scaled_dares` for
    a pair the doubling solver does not settle, memoised.
    """
    import scipy.linalg  # lazy: scipy

    Q, R, s = _scaled_system(np.array([rho_omega]), np.array([rho]))
    P = scipy.linalg.solve_discrete_are(_FZ.T, _HZ, Q[0], R[0])
    P = 0.5 * (P + P.T)
    rel = float(_residual(P[None], Q, R)[0])
    if not (np.all(np.isfinite(P)) and rel <= _RESIDUAL_TOL):
        raise ArithmeticError(f"relative DARE residual {rel:.1e}")
    K = P[:, 0] / (P[0, 0] + R[0, 0, 0])
    P.setflags(write=False)
    K.setflags(write=False)
    return P, K, float(s[0])


def _scaled_system(
    rho_omega: np.ndarray, rho: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Q_z/(r s)``, ``R/(r s)`` (shapes (M, 3, 3), (M, 1, 1)) and ``s`` (M,) of M pairs."""
    s = np.maximum(1.0, np.maximum(rho_omega, rho))
    Q = np.zeros((s.size, 3, 3))
    Q[:, 1, 1] = rho_omega / s
    Q[:, 2, 2] = rho / s
    return Q, (1.0 / s)[:, None, None], s


def _residual(P: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Relative residual (M,) of the scaled DARE for stacked ``P`` (M, 3, 3)."""
    S = P[:, 0, 0] + R[:, 0, 0]
    FP = np.einsum("ij,mjk->mik", _FZ, P)
    res = np.einsum("mij,kj->mik", FP, _FZ) - FP[:, :, :1] * FP[:, None, :, 0] / S[:, None, None]
    res = res + Q - P
    scale = np.maximum(np.abs(P).max(axis=(1, 2)), np.abs(Q).max(axis=(1, 2)))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(res).max(axis=(1, 2)) / scale


#: solved pairs ``(rho_omega, rho) -> (P_hat, K_z, s)`` (:func:`_scaled_dares`)
_SOLVED: dict[tuple[float, float], tuple[np.ndarray, np.ndarray, float]] = {}
_MAX_SOLVED = 1 << 16


def _scaled_dares(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P_hat, K_z, s)`` of M pairs ``(rho_omega, rho)`` (shape (M, 2)), memoised.

    New pairs are solved together by doubling (:mod:`smo.riccati`); a pair the doubling
    leaves unconverged, inaccurate or unstable goes to :func:`_scaled_dare` (scipy).

    Raises
    ------
    RiccatiError
        With the row ``j`` of ``pairs`` that has no accurate stabilising solution.
    """
    keys = [(float(a), float(b)) for a, b in pairs.tolist()]
    first = {k: j for j, k in reversed(list(enumerate(keys)))}  # one solve per pair
    todo = [j for k, j in first.items() if k not in _SOLVED]
    if todo and len(_SOLVED) + len(todo) > _MAX_SOLVED:
        # full: start over with this call's pairs (cached ones included, or the
        # lookup below would miss the ones the clear drops)
        _SOLVED.clear()
        todo = list(first.values())
    if todo:
        ro, rh = pairs[todo, 0], pairs[todo, 1]
        Q, R, s = _scaled_system(ro, rh)
        try:
            P, conv = riccati.solve_discrete_are(_FZ.T, _HZ, Q, R)
        except np.linalg.LinAlgError:  # a singular R: every pair goes to scipy below
            P, conv = np.full((len(todo), 3, 3), np.nan), np.zeros(len(todo), dtype=bool)
        with np.errstate(invalid="ignore", divide="ignore"):
            K = P[:, :, 0] / (P[:, 0, 0] + R[:, 0, 0])[:, None]
            good = conv & (_residual(P, Q, R) <= _RESIDUAL_TOL)
        for i, j in enumerate(todo):
            if good[i]:
                Pi, Ki = P[i].copy(), K[i].copy()
                Pi.setflags(write=False)
                Ki.setflags(write=False)
                _SOLVED[keys[j]] = (Pi, Ki, float(s[i]))
                continue
            try:
                _SOLVED[keys[j]] = _scaled_dare(*keys[j])
            except (ArithmeticError, np.linalg.LinAlgError, ValueError) as exc:
                raise RiccatiError(
                    j, f"rho={keys[j][1]:.3g}, rho_omega={keys[j][0]:.3g}: {exc}"
                ) from None
    got = [_SOLVED[k] for k in keys]
    return (
        np.stack([g[0] for g in got]),
        np.stack([g[1] for g in got]),
        np.array([g[2] for g in got]),
    )


def _check_rho(
    q: np.ndarray, r: np.ndarray, q_omega: np.ndarray, U: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Flat ``rho``, ``rho_omega`` of same-shape lanes; :class:`RiccatiError` for the first
    lane outside :data:`RHO_RANGE` (``rho_omega`` only above it)."""
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        rho = (q / r).ravel() * (dt**5 * U * U).ravel()
        rho_omega = (q_omega / r).ravel() * dt**3
    lo, hi = RHO_RANGE
    out = ~((rho >= lo) & (rho <= hi) & (rho_omega <= hi))
    if out.any():
        j = int(np.argmax(out))
        scale = dt**5 * float(U.ravel()[j]) ** 2
        if lo <= rho[j] <= hi:
            raise RiccatiError(
                j,
                f"rho_omega = q_omega dt^3 / r = {rho_omega[j]:.3g} is above {hi:g}; at this "
                f"dt q_omega/r must be at most {hi / dt**3:.3g}",
                "lower q_omega or raise r",
            )
        raise RiccatiError(
            j,
            f"rho = q dt^5 U^2 / r = {rho[j]:.3g} is outside [{lo:g}, {hi:g}], where the "
            f"gain is solved; at this dt and wheel q/r must be in [{lo / scale:.3g}, "
            f"{hi / scale:.3g}]",
            "raise q or lower r" if rho[j] < lo else "lower q or raise r",
        )
    return rho, rho_omega


def steady_state(
    q: np.ndarray, r: np.ndarray, q_omega: np.ndarray, U: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state a-priori gain ``K`` and covariance ``P`` for arrays of lanes.

    Parameters
    ----------
    q, r, q_omega, U : ndarray, same shape (...)
        Noise intensities (:class:`smo.gains.KalmanGains`) and the observer's ``U``.
    dt : float
        Sample step [s].

    Returns
    -------
    K : ndarray, shape (..., 3)
        ``P H^T / (H P H^T + r)``; the predictor gain is ``F K``.
    P : ndarray, shape (..., 3, 3)
        Stabilising solution of the DARE (module docstring).

    Raises
    ------
    RiccatiError
        With the flat index of the first lane whose ``rho`` is outside :data:`RHO_RANGE`
        (or ``rho_omega`` above it), or whose DARE has no accurate stabilising solution.
    """
    q, r, q_omega, U = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (q, r, q_omega, U))
    )
    shape = q.shape
    rho, rho_omega = _check_rho(q, r, q_omega, U, dt)
    pairs, inverse = np.unique(np.stack([rho_omega, rho], axis=1), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    try:
        Ph, Kz, sc = _scaled_dares(pairs)
    except RiccatiError as exc:
        raise RiccatiError(int(np.argmax(inverse == exc.lane)), exc.reason) from None
    D = np.stack([np.ones(rho.size), np.full(rho.size, 1.0 / dt), 1.0 / (dt * dt * U.ravel())], 1)
    K = D * Kz[inverse]
    P = (r.ravel() * sc[inverse])[:, None, None] * D[:, :, None] * Ph[inverse] * D[:, None, :]
    P = 0.5 * (P + np.swapaxes(P, 1, 2))  # exactly symmetric after the rounding of D P D
    return K.reshape(shape + (3,)), P.reshape(shape + (3, 3))


def prescale(
    gains: KalmanGains, U: np.ndarray, dt: float, B: int, dtype: type = np.float64
) -> KalmanParams:
    """Steady-state gains for ``B`` settings x 4 wheels as wheel-major arrays.

    Parameters
    ----------
    gains : KalmanGains
        Broadcast to ``B`` settings.
    U : ndarray, shape (4,)
        Observer input gain ``-r_hat / J_hat`` per wheel.
    dt : float
        Sample step [s].
    B : int
        Number of settings.
    dtype : float dtype
        float64 (default) or float32 (gains are solved in float64, then cast).

    Raises
    ------
    InputError
        A setting whose ``q/r`` is outside the range the gain is solved in
        (:data:`RHO_RANGE`) or whose Riccati equation has no accurate stabilising solution
        (a force random walk ``q`` negligible next to ``q_omega``), naming setting, wheel,
        ``q``, ``r`` and the valid range.
    """
    q, r, qo, Ub = _lanes(gains, U, B)
    try:
        K, P = steady_state(q, r, qo, Ub, dt)
    except RiccatiError as exc:
        raise _refused(exc, q, r, qo, dt) from None
    K = np.moveaxis(K, -1, 0)  # (3, 4, B)
    L = np.stack([K[0] + dt * K[1], K[1] + (dt * Ub) * K[2], K[2]])  # F K
    Kc = np.stack([np.full((4, B), dt), dt * Ub])
    return KalmanParams(
        L=np.ascontiguousarray(L, dtype=dtype),
        Kc=np.ascontiguousarray(Kc, dtype=dtype),
        K=np.ascontiguousarray(K, dtype=dtype),
        P=np.ascontiguousarray(np.moveaxis(P, (-2, -1), (0, 1)), dtype=dtype),
        U=np.ascontiguousarray(Ub, dtype=dtype),
        dt=float(dt),
    )


def check_gains(gains: KalmanGains, U: np.ndarray, dt: float, B: int) -> None:
    """Refuse, before any run, settings whose ``q/r`` is outside the range the gain is
    solved in (:data:`RHO_RANGE`): the :func:`prescale` line, nothing solved.

    Raises
    ------
    InputError
        ``KalmanGains setting 0, wheel FL (q=1e+308, r=1e-12, ...): ... q/r must be in
        [9.63e-25, 9.63e+55]); lower q or raise r``.
    """
    q, r, qo, Ub = _lanes(gains, U, B)
    try:
        _check_rho(q, r, qo, Ub, dt)
    except RiccatiError as exc:
        raise _refused(exc, q, r, qo, dt) from None


def _lanes(
    gains: KalmanGains, U: np.ndarray, B: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``q, r, q_omega, U`` as wheel-major ``(4, B)`` arrays."""
    g = gains.broadcast(B)
    Ub = np.broadcast_to(np.asarray(U, dtype=float)[:, None], (4, B))
    return g["q"].T, g["r"].T, g["q_omega"].T, Ub


def _refused(
    exc: RiccatiError, q: np.ndarray, r: np.ndarray, qo: np.ndarray, dt: float
) -> InputError:
    """The one line of a refused lane: setting, wheel, q, r, q_omega, dt, why, what to do."""
    w, b = divmod(exc.lane, q.shape[1])
    return InputError(
        f"KalmanGains setting {b}, wheel {WHEELS[w]} (q={q[w, b]:g}, r={r[w, b]:g}, "
        f"q_omega={qo[w, b]:g}, dt={dt:g}): no accurate steady-state Kalman gain "
        f"({exc.reason}); {exc.hint}"
    )


def step(p, w, b, e, x2, fx, g, mdy, dtf):
    """The binding of :func:`smo.laws.kalman_step` (both backends, :mod:`smo.registry`);
    ``g`` unused, passed through."""
    e, x2, fx = laws.kalman_step(e, x2, fx, mdy, dtf, lane(p.L, w, b), p.dt, lane(p.Kc, w, b)[1])
    return e, x2, fx, g


def force(p, w, b, fx):
    """The binding of :func:`smo.laws.kalman_force`: the force state itself [N]."""
    return laws.kalman_force(fx, lane(p.U, w, b))


def start(p: KalmanParams, fx0: np.ndarray) -> np.ndarray:
    """Force state ``(4, B)`` for an initial force estimate ``fx0`` (4,) [N]."""
    return np.broadcast_to(np.asarray(fx0, dtype=float)[:, None], p.U.shape).copy()
