"""Slow scalar reference loops, written straight from the equations (one lane at a time).

Used by the tests to check the batched path of ``smo``:

* ``form="error"`` propagates the output error ``e = x1_hat - y`` with the gains
  pre-scaled by ``dt`` and the floating-point operations in the order the ``smo.fosmo`` /
  ``smo.sosmo`` docstrings state, so the batched path must match it **bit for bit**.
* ``form="absolute"`` is the textbook forward-Euler loop on ``x1_hat`` itself,
  ``x_{k+1} = x_k + dt * (right-hand side)``, with its own rounding; results agree
  with the batched path only to a stated tolerance (a sign decision that flips on a
  rounding difference changes the chattering sequence).

Everything here is plain Python floats and ``math``; the metric reference uses scipy
only for the error split's filter (which the definition names) and loops for the rest.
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


def observer_model(traj, mismatch_radius=1.0, mismatch_inertia=1.0):
    """``(U, f_hat)`` per DESIGN.md: ``U = -r_hat/J_hat`` (4,), ``f_hat = (Cm - T)/J_hat``."""
    r_hat = traj.radius * mismatch_radius
    J_hat = traj.inertia * mismatch_inertia
    return -r_hat / J_hat, (traj.drive_torque - traj.brake_torque) / J_hat


def metrics_lane(t, fx_hat, fx, fz, *, scale, events=(), omega_hat=None, omega=None, **opts):
    """The v2 metrics of one lane, by plain loops over the samples (smo.metrics docstring).

    Only the error split uses ``scipy.signal.sosfilt`` (the definition names it); every
    run length, window and sum is a Python loop. ``scale`` is the trajectory's force
    scale S, ``events`` the event times [s]; ``opts`` the ``MetricOptions`` fields used
    here (``fc``, ``band_abs``, ``band_rel``, ``hold``, ``window_start``). No divergence.
    """
    fc = opts.get("fc", 10.0)
    band = max(opts.get("band_abs", 20.0), opts.get("band_rel", 0.05) * scale)
    n = len(t)
    dt = (t[-1] - t[0]) / (n - 1)
    H = int(round(opts.get("hold", 0.5) / dt))
    e = [float(a) - float(b) for a, b in zip(fx_hat, fx)]
    sos = signal.butter(2, fc, fs=1 / dt, output="sos")
    ebar = [float(v) for v in signal.sosfilt(sos, np.array(e))]
    inband = [abs(v) <= band for v in ebar]

    def holds(j, last):  # band on j .. j + H, all <= last
        return j + H <= last and all(inband[j : j + H + 1])

    j_c = next((j for j in range(n) if holds(j, n - 1)), None)
    T = t[-1] - t[0]
    # events -> samples, dropped and merged as documented
    ks = []
    for tau in sorted(events):
        k = next((i for i in range(n) if t[i] >= tau - 1e-9 * dt), n)
        if k == 0 or k + H > n - 1 or (ks and k - ks[-1] <= H):
            continue
        ks.append(k)
    t_rec, rec = [], []
    for i, k in enumerate(ks):
        last = ks[i + 1] - 1 if i + 1 < len(ks) else n - 1
        j = next((j for j in range(k, last + 1) if holds(j, last)), None)
        rec.append(j is not None)
        stop = j if j is not None else (last + 1 if i + 1 < len(ks) else n - 1)
        t_rec.append(t[stop] - t[k])
    ws = opts.get("window_start", 0.5)
    j0 = j_c if j_c is not None else next(i for i in range(n) if t[i] - t[0] >= ws - 1e-9 * dt)
    rmse = math.sqrt(sum(v * v for v in e[j0:]) / (n - j0))
    chat = math.sqrt(sum((a - b) ** 2 for a, b in zip(e[j0:], ebar[j0:])) / (n - j0))
    t_conv = t[j_c] - t[0] if j_c is not None else T
    out = {
        "t_conv": t_conv,
        "converged": j_c is not None,
        "t_recover": t_rec,
        "recovered": rec,
        "t_recover_max": max(t_rec) if t_rec else 0.0,
        "t_settle": max(t_conv, max(t_rec) if t_rec else 0.0),
        "settled": j_c is not None and all(rec),
        "events_recovered": sum(rec),
        "n_events": len(ks),
        "rmse_force": rmse,
        "chattering": chat,
        "nrmse_force": 100 * rmse / scale,
        "nrmse_load": 100 * rmse / float(np.mean(fz)),
        "band": band,
    }
    if omega_hat is not None:
        out["rmse_omega"] = math.sqrt(
            sum((float(a) - float(b)) ** 2 for a, b in zip(omega_hat, omega)) / n
        )
    return out


def tire_step(kappa, alpha, omega, radius, vx, vy, fz, mu, dt, params):
    """One step of the transient Magic Formula tire for one wheel, in ``math`` floats.

    Written from ``models.tire``'s module docstring, independently of its array code:
    semi-implicit slip relaxation, the low-speed damping below ``v_low``, then the
    combined-slip forces (``"ellipse"`` or ``"mf-weighting"``). Returns the new
    ``(kappa, alpha)`` and the forces ``(fx, fy)``; agrees with the array law to
    rounding only (other operation order).
    """
    p = params
    mfx, mfy = p.longitudinal, p.lateral

    def mf(s, muf, c):
        x = c.B * s
        return c.D * muf * math.sin(c.C * math.atan(x - c.E * (x - math.atan(x))))

    av = abs(vx)
    u = omega * radius - vx
    cx, cy = dt / p.relaxation_length_x, dt / p.relaxation_length_y
    kappa = (kappa + cx * u) / (1.0 + cx * av)
    alpha = (alpha - cy * vy) / (1.0 + cy * av)
    k, a = kappa, alpha
    if av < p.v_low:
        w = 0.5 * (1.0 + math.cos(math.pi * av / p.v_low))
        k += w * p.low_speed_damping_x * u
        a -= w * p.low_speed_damping_y * vy
    if fz <= 0.0:
        return kappa, alpha, 0.0, 0.0
    muf = mu * fz
    if p.combined == "ellipse":
        kp, ap = mfx.peak_slip(), mfy.peak_slip()
        sx, sy = k / kp, a / ap
        rho = math.hypot(sx, sy)
        if rho == 0.0:
            return kappa, alpha, 0.0, 0.0
        fx = mf(kp * rho, muf, mfx) * sx / rho
        fy = mf(ap * rho, muf, mfy) * sy / rho
        return kappa, alpha, fx, fy
    wt = p.weights
    g_xa = math.cos(wt.rcx1 * math.atan(wt.rbx1 * math.cos(math.atan(wt.rbx2 * k)) * a))
    g_yk = math.cos(wt.rcy1 * math.atan(wt.rby1 * math.cos(math.atan(wt.rby2 * a)) * k))
    return kappa, alpha, g_xa * mf(k, muf, mfx), g_yk * mf(a, muf, mfy)
