"""Slow scalar reference loops, written straight from the equations (one lane at a time).

Used by the tests to check the batched path of ``smo``:

* ``form="error"`` propagates the output error ``e = x1_hat - y`` with the gains
  pre-scaled by ``dt`` and the floating-point operations in the order the ``smo.fosmo`` /
  ``smo.sosmo`` docstrings state, so the batched path must match it **bit for bit**.
* ``form="absolute"`` is the textbook forward-Euler loop on ``x1_hat`` itself,
  ``x_{k+1} = x_k + dt * (right-hand side)``, with its own rounding; results agree
  with the batched path only to a stated tolerance (a sign decision that flips on a
  rounding difference changes the chattering sequence).

Everything here is plain Python floats and ``math``; only the metric reference uses
numpy/scipy on whole arrays (no streaming).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal


def sgn(e: float) -> float:
    """The observers' sign: IEEE sign bit (sign(+0) = +1, sign(-0) = -1)."""
    return math.copysign(1.0, e)


def fosmo_lane(y, f_hat, U, dt, lambda1, lambda2, lambda3, x2_0=0.0, x3_0=0.0, form="error"):
    """FOSMO (paper eq. 10) for one lane.

    Parameters
    ----------
    y : sequence of float, length N
        Measured angle [rad].
    f_hat : sequence of float, length N
        ``(Cm - T) / J_hat`` [rad/s^2].
    U : float
        ``-r_hat / J_hat``.

    Returns
    -------
    phi_hat, omega_hat, fx_hat : ndarray, shape (N,)
        State at ``t_k`` before sample k is used.
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat = np.empty(n), np.empty(n), np.empty(n)
    x2, x3 = float(x2_0), float(x3_0)
    if form == "error":
        a1, a2 = dt * lambda1, dt * lambda2
        a3 = abs(dt * lambda3)
        sigma = math.copysign(1.0, lambda3)
        dtUs = (dt * U) * sigma
        q = sigma * x3
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = e + y[k], x2, q * sigma
            if k == n - 1:
                break
            s = sgn(e)
            dy = y[k + 1] - y[k]
            dtf = dt * f_hat[k]
            e, x2, q = (
                ((e - a1 * s) + dt * x2) + (-dy),
                ((x2 - a2 * s) + dtUs * q) + dtf,
                q - a3 * s,
            )
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = x1, x2, x3
            if k == n - 1:
                break
            s = sgn(x1 - y[k])
            x1, x2, x3 = (
                x1 + dt * (x2 - lambda1 * s),
                x2 + dt * (f_hat[k] + U * x3 - lambda2 * s),
                x3 + dt * (-lambda3 * s),
            )
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat


def sosmo_lane(y, f_hat, U, dt, alpha, beta, tau, x2_0=0.0, fx_0=0.0, form="error"):
    """SOSMO (eqs. 21-22) with the force from the low-passed ``z2`` (eq. 32), one lane.

    The low-pass ``tau d(zbar)/dt = z2 - zbar`` is discretised exactly for ``z2`` held
    over the step: ``zbar_{k+1} = a zbar_k + (1 - a) z2_k``, ``a = exp(-dt / tau)``.

    Returns
    -------
    phi_hat, omega_hat, fx_hat : ndarray, shape (N,)
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat = np.empty(n), np.empty(n), np.empty(n)
    a = math.exp(-dt / tau)
    one_minus_a = -math.expm1(-dt / tau)
    x2 = float(x2_0)
    zf = U * fx_0
    if form == "error":
        b_alpha, b_beta, b_tau = dt * alpha, dt * beta, one_minus_a * beta
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = e + y[k], x2, zf / U
            if k == n - 1:
                break
            s = sgn(e)
            c1 = math.copysign(b_alpha * math.sqrt(abs(e)), e)
            dy = y[k + 1] - y[k]
            dtf = dt * f_hat[k]
            e, x2, zf = ((e - c1) + dt * x2) + (-dy), (x2 - b_beta * s) + dtf, a * zf - b_tau * s
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = x1, x2, zf / U
            if k == n - 1:
                break
            err = x1 - y[k]
            z1 = -alpha * math.sqrt(abs(err)) * sgn(err)
            z2 = -beta * sgn(err)
            x1, x2, zf = x1 + dt * (x2 + z1), x2 + dt * (f_hat[k] + z2), a * zf + one_minus_a * z2
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat


def sgn_resolvent(v, c, b=0.0):
    """Solve ``e + b |e|^(1/2) sgn(e) + c Sgn(e) ∋ v`` for ``(e, s)``, ``s ∈ Sgn(e)``.

    The set-valued inclusion of the implicit schemes, solved without their closed form:
    ``e = 0`` when ``|v| <= c`` (then ``s = v / c``), else ``s = sign v`` and
    ``|e|`` by bisection of the increasing ``g(x) = x + b sqrt(x) + c - |v|`` on
    ``[0, |v| - c]`` down to adjacent floats.
    """
    if abs(v) <= c:
        return 0.0, v / c
    s = math.copysign(1.0, v)
    lo, hi = 0.0, abs(v) - c
    while True:
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            break
        if mid + b * math.sqrt(mid) + c - abs(v) < 0.0:
            lo = mid
        else:
            hi = mid
    return s * hi, s


def fosmo_implicit_lane(
    y, f_hat, U, dt, lambda1, lambda2, lambda3, x2_0=0.0, x3_0=0.0, form="error"
):
    """FOSMO (eq. 10), implicit set-valued sign (``scheme="implicit"``), one lane.

    ``e_{k+1} = e_k + dt x2_k - dy_k - dt lambda1 s``, ``s ∈ Sgn(e_{k+1})``; the same
    ``s`` drives ``x2`` and ``x3``, which enter at ``k``. ``form="error"``: the closed
    form (projection) in the ``smo.fosmo_implicit`` operation order; ``"absolute"``:
    on ``x1_hat`` itself with the inclusion solved by :func:`sgn_resolvent`.

    Returns
    -------
    phi_hat, omega_hat, fx_hat : ndarray, shape (N,)
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat = np.empty(n), np.empty(n), np.empty(n)
    x2, x3 = float(x2_0), float(x3_0)
    if form == "error":
        a1, a2 = dt * lambda1, dt * lambda2
        a3 = abs(dt * lambda3)
        sigma = math.copysign(1.0, lambda3)
        dtUs = (dt * U) * sigma
        q = sigma * x3
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = e + y[k], x2, q * sigma
            if k == n - 1:
                break
            v = (e + dt * x2) + (-(y[k + 1] - y[k]))
            if abs(v) <= a1:  # sliding: e_{k+1} = 0, s = v / (dt lambda1)
                e, s = 0.0, v / a1
            else:
                s = math.copysign(1.0, v)
                e = v - a1 * s
            x2, q = ((x2 - a2 * s) + dtUs * q) + dt * f_hat[k], q - a3 * s
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = x1, x2, x3
            if k == n - 1:
                break
            e, s = sgn_resolvent(x1 + dt * x2 - y[k + 1], dt * lambda1)
            x1, x2, x3 = (
                y[k + 1] + e,
                x2 + dt * (f_hat[k] + U * x3 - lambda2 * s),
                x3 - dt * lambda3 * s,
            )
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat


def sosmo_implicit_lane(y, f_hat, U, dt, alpha, beta, tau, x2_0=0.0, fx_0=0.0, form="error"):
    """SOSMO (eqs. 21-22, 32), implicit super-twisting (``scheme="implicit"``), one lane.

    ``x2_{k+1} = x2_k + dt f_hat_k - dt beta s``,
    ``e_{k+1} = e_k + dt (x2_{k+1} - alpha |e_{k+1}|^(1/2) s) - dy_k``,
    ``s ∈ Sgn(e_{k+1})``; the force is ``zbar / U`` with
    ``zbar_{k+1} = a zbar_k + (1 - a)(-beta s)``. ``form="error"``: the closed form
    (projection, then the root of ``rho^2 + dt alpha rho = |v| - dt^2 beta``) in the
    ``smo.sosmo_implicit`` operation order; ``"absolute"``: on ``x1_hat`` with the
    inclusion solved by bisection (:func:`sgn_resolvent`).

    Returns
    -------
    phi_hat, omega_hat, fx_hat : ndarray, shape (N,)
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat = np.empty(n), np.empty(n), np.empty(n)
    a = math.exp(-dt / tau)
    one_minus_a = -math.expm1(-dt / tau)
    x2 = float(x2_0)
    zf = U * fx_0
    if form == "error":
        b_alpha, b_beta, b_tau = dt * alpha, dt * beta, one_minus_a * beta
        c = dt * b_beta
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = e + y[k], x2, zf / U
            if k == n - 1:
                break
            w = x2 + dt * f_hat[k]
            v = (e + dt * w) + (-(y[k + 1] - y[k]))
            if abs(v) <= c:  # sliding: e_{k+1} = 0, s = v / (dt^2 beta)
                e, s = 0.0, v / c
            else:
                s = math.copysign(1.0, v)
                u = v - c * s
                rho = (abs(u) + abs(u)) / (b_alpha + math.sqrt(b_alpha * b_alpha + 4.0 * abs(u)))
                e = math.copysign(rho * rho, u)
            x2, zf = w - b_beta * s, a * zf - b_tau * s
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = x1, x2, zf / U
            if k == n - 1:
                break
            pred = x1 + dt * (x2 + dt * f_hat[k])
            e, s = sgn_resolvent(pred - y[k + 1], dt * dt * beta, dt * alpha)
            z2 = -beta * s
            x1, x2, zf = y[k + 1] + e, x2 + dt * (f_hat[k] + z2), a * zf + one_minus_a * z2
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat


def observer_model(traj, mismatch_radius=1.0, mismatch_inertia=1.0):
    """``(U, f_hat)`` per DESIGN.md: ``U = -r_hat/J_hat`` (4,), ``f_hat = (Cm - T)/J_hat``."""
    r_hat = traj.radius * mismatch_radius
    J_hat = traj.inertia * mismatch_inertia
    return -r_hat / J_hat, (traj.drive_torque - traj.brake_torque) / J_hat


def metrics_lane(
    t,
    fx_hat,
    fx,
    omega_hat,
    omega,
    fz,
    *,
    band_abs=50.0,
    band_rel=0.05,
    hold=0.5,
    chatter_cutoff=10.0,
    chatter_order=2,
    chatter_start=0.5,
):
    """The design's metrics for one lane from its full history (no streaming).

    ``t_conv`` by a sliding window over the in-band flags, chattering by
    ``scipy.signal.sosfilt`` over the whole estimate.
    """
    n = t.size
    dt = (t[-1] - t[0]) / (n - 1)
    eF = fx_hat - fx
    band = max(band_abs, band_rel * np.max(np.abs(fx)))
    H = int(round(hold / dt))
    inband = np.abs(eF) <= band
    ok = np.lib.stride_tricks.sliding_window_view(inband, H + 1).all(axis=-1)
    converged = bool(ok.any())
    j = int(np.argmax(ok)) if converged else 0
    t_conv = t[j] - t[0] if converged else t[-1] - t[0]
    rmse_force = math.sqrt(np.mean(eF[j:] ** 2))
    sos = signal.butter(chatter_order, chatter_cutoff, btype="highpass", fs=1 / dt, output="sos")
    hp = signal.sosfilt(sos, fx_hat)
    k0 = int(np.searchsorted(t - t[0], chatter_start - 1e-9 * dt))
    return {
        "t_conv": t_conv,
        "converged": converged,
        "rmse_force": rmse_force,
        "rmse_force_all": math.sqrt(np.mean(eF**2)),
        "nrmse_force": 100 * rmse_force / np.mean(fz),
        "rmse_omega": math.sqrt(np.mean((omega_hat - omega) ** 2)),
        "chattering": math.sqrt(np.mean(hp[k0:] ** 2)),
        "band": band,
    }
