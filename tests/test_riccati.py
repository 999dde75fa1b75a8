"""``smo.riccati``: the batched doubling DARE solver against scipy, and its use by the
Kalman baseline (cache, fallback, bits independent of the batch)."""

from __future__ import annotations

from decimal import Decimal, getcontext

import numpy as np
import pytest
import scipy.linalg

from smo import kalman, riccati
from smo.gains import KalmanGains

U_CAR = -0.29 / 0.9
DT = 1e-3


def _random_system(rng, n, m):
    """A random (A, B, Q, R) with a stabilising solution: A with eigenvalues up to ~1.3,
    Q = C'C + eps I (observable), R positive definite."""
    A = rng.normal(size=(n, n)) / np.sqrt(n) * 1.3
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    Q = C.T @ C + 1e-3 * np.eye(n)
    Rm = rng.normal(size=(m, m))
    R = Rm @ Rm.T + 0.1 * np.eye(m)
    return A, B, Q, R


@pytest.mark.parametrize("n, m", [(2, 1), (3, 1), (4, 2)])
def test_random_systems_match_scipy(n, m):
    rng = np.random.default_rng(n * 10 + m)
    systems = [_random_system(rng, n, m) for _ in range(40)]
    A, B, Q, R = (np.stack([s[i] for s in systems]) for i in range(4))
    X, ok = riccati.solve_discrete_are(A, B, Q, R)
    assert ok.all()
    for j, (a, b, q, r) in enumerate(systems):
        ref = scipy.linalg.solve_discrete_are(a, b, q, r)
        np.testing.assert_allclose(X[j], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
        # and it is the stabilising solution: A - B K inside the unit circle
        K = np.linalg.solve(r + b.T @ X[j] @ b, b.T @ X[j] @ a)
        assert np.abs(np.linalg.eigvals(a - b @ K)).max() < 1.0


def _scaled(pairs):
    pairs = np.asarray(pairs, dtype=float)
    return kalman._scaled_system(pairs[:, 0], pairs[:, 1])


def _doubling_decimal(rho_omega: float, rho: float, digits: int = 60):
    """The scaled DARE of smo.kalman solved by the same doubling in 60-digit decimal
    arithmetic (plain Python lists): a reference accurate far beyond float64."""
    getcontext().prec = digits
    n = range(3)

    def mm(a, b):
        return [[sum(a[i][k] * b[k][j] for k in n) for j in n] for i in n]

    def tr(a):
        return [[a[j][i] for j in n] for i in n]

    def add(a, b):
        return [[a[i][j] + b[i][j] for j in n] for i in n]

    def inv(a):  # Gauss-Jordan with partial pivoting
        m = [row[:] + [Decimal(int(i == j)) for j in n] for i, row in enumerate(a)]
        for c in n:
            p = max(range(c, 3), key=lambda k: abs(m[k][c]))
            m[c], m[p] = m[p], m[c]
            m[c] = [x / m[c][c] for x in m[c]]
            for k in n:
                if k != c:
                    m[k] = [x - m[k][c] * y for x, y in zip(m[k], m[c])]
        return [row[3:] for row in m]

    s = Decimal(max(1.0, rho_omega, rho))
    eye = [[Decimal(int(i == j)) for j in n] for i in n]
    A = [[Decimal(int(j in (i - 1, i))) for j in n] for i in n]  # F_z^T
    G = [[Decimal(0)] * 3 for _ in n]
    G[0][0] = s  # B R^-1 B^T with R = 1/s
    H = [[Decimal(0)] * 3 for _ in n]
    H[1][1], H[2][2] = Decimal(rho_omega) / s, Decimal(rho) / s
    for _ in range(300):
        W = inv(add(eye, mm(G, H)))
        A, G, H1 = (
            mm(mm(A, W), A),
            add(G, mm(mm(mm(A, W), G), tr(A))),
            add(H, mm(mm(tr(A), H), mm(W, A))),
        )
        if max(abs(H1[i][j] - H[i][j]) for i in n for j in n) <= Decimal(10) ** (10 - digits):
            break
        H = H1
    P = np.array([[float(x) for x in row] for row in H1])
    return P, P[:, 0] / (P[0, 0] + 1.0 / float(s))


# (rho_omega, rho) across the default tuning space and beyond it
PAIRS = [(0.0, 10.0**e) for e in range(-20, 9, 2)] + [
    (10.0**eo, 10.0**e) for eo in (-12, -6, -2, 0, 3) for e in (-14, -8, -4, 0, 4)
]


def test_kalman_equations_match_an_exact_reference_and_scipy():
    """The scaled equations of smo.kalman (slowest poles from 0.002 to 1 - 3e-9): doubling
    agrees with a 60-digit solution to 5e-9 in every gain and covariance entry (scipy to
    2e-7: it is the less accurate of the two at rho_omega >> rho), and with scipy to 3e-7."""
    Q, R, _ = _scaled(PAIRS)
    X, ok = riccati.solve_discrete_are(kalman._FZ.T, kalman._HZ, Q, R)
    assert ok.all()
    for j, (ro, rh) in enumerate(PAIRS):
        Kd = X[j][:, 0] / (X[j][0, 0] + R[j, 0, 0])
        Pe, Ke = _doubling_decimal(ro, rh)
        np.testing.assert_allclose(Kd, Ke, rtol=5e-9, atol=0, err_msg=str((ro, rh)))
        np.testing.assert_allclose(X[j], Pe, rtol=5e-9, atol=0, err_msg=str((ro, rh)))
        P, K, _ = kalman._scaled_dare.__wrapped__(ro, rh)  # scipy, not memoised
        np.testing.assert_allclose(K, Ke, rtol=2e-7, atol=0, err_msg=str((ro, rh)))
        np.testing.assert_allclose(Kd, K, rtol=3e-7, atol=0, err_msg=str((ro, rh)))


def test_unconverged_equation_is_flagged():
    """A system without a stabilising solution (an unstable mode the input cannot
    reach and Q does not see) never converges; its neighbour in the batch does."""
    a = np.stack([np.diag([1.5, 0.5]), np.diag([0.9, 0.5])])
    b = np.array([[0.0], [1.0]])
    q = np.stack([np.diag([0.0, 1.0]), np.eye(2)])
    X, ok = riccati.solve_discrete_are(a, b, q, np.eye(1), max_iter=40)
    assert ok.tolist() == [False, True]
    np.testing.assert_allclose(
        X[1], scipy.linalg.solve_discrete_are(a[1], b, q[1], np.eye(1)), rtol=1e-12, atol=1e-14
    )


def test_kalman_gains_same_bits_alone_and_in_a_batch(monkeypatch):
    """With the memo emptied before each call, a setting's gain is the same bits solved
    alone and among other settings (each equation iterates on its own)."""
    rng = np.random.default_rng(3)
    q = np.exp(rng.uniform(np.log(1e1), np.log(1e10), 50))[:, None]
    r = np.exp(rng.uniform(np.log(1e-12), np.log(1e-2), 50))[:, None]
    qo = np.where(rng.random(50) < 0.5, 0.0, np.exp(rng.uniform(-9, 9, 50)))[:, None]
    g = KalmanGains(q=q, r=r, q_omega=qo)
    U = np.full(4, U_CAR)
    monkeypatch.setattr(kalman, "_SOLVED", {})
    big = kalman.prescale(g, U, DT, 50)
    for b in (0, 17, 49):
        monkeypatch.setattr(kalman, "_SOLVED", {})
        alone = kalman.prescale(g.take([b]), U, DT, 1)
        np.testing.assert_array_equal(alone.L[:, :, 0], big.L[:, :, b])
        np.testing.assert_array_equal(alone.P[..., 0], big.P[..., b])


def test_refused_doubling_solution_falls_back_to_scipy(monkeypatch):
    """A pair the doubling leaves unconverged is solved by scipy: the gain is scipy's."""
    g = KalmanGains(q=3e7, r=7.84e-7)
    U = np.full(4, U_CAR)
    real = riccati.solve_discrete_are

    def unconverged(*args, **kw):
        X, ok = real(*args, **kw)
        return X, np.zeros_like(ok)

    monkeypatch.setattr(kalman, "_SOLVED", {})
    monkeypatch.setattr(kalman.riccati, "solve_discrete_are", unconverged)
    got = kalman.prescale(g, U, DT, 1)
    rho = (3e7 / 7.84e-7) * (DT**5 * U_CAR * U_CAR)  # as smo.kalman.steady_state
    P, K, _ = kalman._scaled_dare.__wrapped__(0.0, rho)
    D = np.array([1.0, 1.0 / DT, 1.0 / (DT * DT * U_CAR)])
    np.testing.assert_array_equal(got.K[:, 0, 0], D * K)
