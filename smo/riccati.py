r"""A batched solver for many small discrete algebraic Riccati equations (doubling).

:func:`solve_discrete_are` solves, for every matrix of a stack, the equation
``scipy.linalg.solve_discrete_are(a, b, q, r)`` solves,

.. math::

    X = A^\top X A - A^\top X B (R + B^\top X B)^{-1} B^\top X A + Q,

for its stabilising solution, with the structure-preserving doubling algorithm (SDA) of
Chu, Fan & Lin (Linear Algebra Appl. 396, 2005): with :math:`G = B R^{-1} B^\top`,
:math:`A_0 = A`, :math:`G_0 = G`, :math:`H_0 = Q` and :math:`W_k = I + G_k H_k`,

.. math::

    A_{k+1} = A_k W_k^{-1} A_k, \quad
    G_{k+1} = G_k + A_k W_k^{-1} G_k A_k^\top, \quad
    H_{k+1} = H_k + A_k^\top H_k W_k^{-1} A_k,

and :math:`H_k \to X` quadratically: the error shrinks as
:math:`|\lambda_{\max}|^{2^{k+1}}` with :math:`\lambda_{\max}` the slowest closed-loop
pole, so a pole at :math:`1 - \varepsilon` needs about :math:`\log_2(1/\varepsilon)`
steps, where a fixed-point (Riccati recursion) iteration needs :math:`1/\varepsilon`.

Why: ``scipy.linalg.solve_discrete_are`` costs ~1.5 ms per 3 x 3 equation in Python
overhead (several ms on a loaded machine); a tuning batch of the Kalman baseline
(:mod:`smo.kalman`) needs one equation per setting, and 100 of them cost more than the
filter run itself. Here every step is one stacked ``numpy.linalg.solve`` and a few
stacked products for all equations at once.

Each equation is iterated until its own relative change is at most ``tol`` (then it is
left alone), so its result is the same bits whatever else is in the batch. An equation
that has not converged after ``max_iter`` steps, whose iterates stop being finite, or
whose limit is not the stabilising solution (a problem that is not stabilisable can
converge to another one; checked on the closed-loop eigenvalues) is reported in the
``converged`` mask; callers check the residual and fall back to scipy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["solve_discrete_are"]


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Stacked matrix product with a fixed summation order (no BLAS path choice)."""
    return np.einsum("...ij,...jk->...ik", a, b, optimize=False)


def _solve(W: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Stacked ``W^-1 Y``; a singular ``W`` gives NaN for its equation only."""
    try:
        return np.linalg.solve(W, Y)
    except np.linalg.LinAlgError:
        out = np.full(Y.shape, np.nan)
        for j in range(W.shape[0]):
            try:
                out[j] = np.linalg.solve(W[j], Y[j])
            except np.linalg.LinAlgError:
                pass
        return out


def solve_discrete_are(
    a: np.ndarray,
    b: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    *,
    tol: float = 1e-15,
    max_iter: int = 80,
) -> tuple[np.ndarray, np.ndarray]:
    """Stabilising solutions of a stack of DAREs (module docstring), by doubling.

    Parameters
    ----------
    a : ndarray, shape (M, n, n) or (n, n)
    b : ndarray, shape (M, n, m) or (n, m)
    q : ndarray, shape (M, n, n) or (n, n) -- symmetric, positive semi-definite.
    r : ndarray, shape (M, m, m) or (m, m) -- symmetric, positive definite.
        Arguments broadcast over the leading axis ``M`` (scipy's arguments, stacked).
    tol : float
        An equation stops when every entry has ``|H_{k+1} - H_k| <= tol |H_{k+1}|``
        (quadratic convergence: one step after the error reaches ``tol`` the update is
        below the rounding of ``H``, so the default asks for the rounding limit).
    max_iter : int
        Most doubling steps per equation.

    Returns
    -------
    X : ndarray, shape (M, n, n)
        The iterate ``H_k`` of each equation (symmetrised); meaningful where ``converged``.
    converged : ndarray of bool, shape (M,)
        The iteration converged to finite values and the closed loop
        :math:`A - BK`, :math:`K = (R + B^\top X B)^{-1} B^\top X A`, has every
        eigenvalue strictly inside the unit circle (stabilising solution).
    """
    a, b, q, r = (np.asarray(v, dtype=float) for v in (a, b, q, r))
    M = max(v.shape[0] if v.ndim == 3 else 1 for v in (a, b, q, r))
    n, m = b.shape[-2:]
    A0 = np.broadcast_to(a, (M, n, n))
    B = np.broadcast_to(b, (M, n, m))
    Bt = np.swapaxes(B, 1, 2)
    R = np.broadcast_to(r, (M, m, m))
    G = _mm(B, np.linalg.solve(R, Bt))
    A, G, H = A0.copy(), 0.5 * (G + np.swapaxes(G, 1, 2)), np.array(np.broadcast_to(q, A0.shape))
    eye = np.eye(n)
    ok = np.zeros(M, dtype=bool)
    live = np.arange(M)
    with np.errstate(all="ignore"):
        for _ in range(int(max_iter)):
            if live.size == 0:
                break
            Ak, Gk, Hk = A[live], G[live], H[live]
            WAG = _solve(eye + _mm(Gk, Hk), np.concatenate([Ak, Gk], axis=2))
            WA, WG = WAG[:, :, :n], WAG[:, :, n:]
            At = np.swapaxes(Ak, 1, 2)
            A1 = _mm(Ak, WA)
            G1 = Gk + _mm(_mm(Ak, WG), At)
            H1 = Hk + _mm(_mm(At, Hk), WA)
            G1 = 0.5 * (G1 + np.swapaxes(G1, 1, 2))
            H1 = 0.5 * (H1 + np.swapaxes(H1, 1, 2))
            A[live], G[live], H[live] = A1, G1, H1
            finite = np.isfinite(H1).all(axis=(1, 2)) & np.isfinite(A1).all(axis=(1, 2))
            conv = finite & np.all(np.abs(H1 - Hk) <= tol * np.abs(H1), axis=(1, 2))
            ok[live[conv]] = True
            live = live[~(conv | ~finite)]
        # stabilising: A - B K inside the unit circle, K = (R + B'XB)^-1 B'XA (a problem
        # that is not stabilisable can converge to another solution of the equation)
        idx = np.flatnonzero(ok)
        BtX = _mm(Bt[idx], H[idx])
        closed = A0[idx] - _mm(B[idx], _solve(R[idx] + _mm(BtX, B[idx]), _mm(BtX, A0[idx])))
        fin = np.isfinite(closed).all(axis=(1, 2))
        stable = np.zeros(idx.size, dtype=bool)
        if fin.any():
            stable[fin] = np.abs(np.linalg.eigvals(closed[fin])).max(axis=1) < 1.0
        ok[idx[~stable]] = False
    return H, ok
