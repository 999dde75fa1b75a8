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
    """``(U, f_hat)`` per docs/physics.md: ``U = -r_hat/J_hat`` (4,), ``f_hat = (Cm - T)/J_hat``."""
    r_hat = traj.radius * mismatch_radius
    J_hat = traj.inertia * mismatch_inertia
    return -r_hat / J_hat, (traj.drive_torque - traj.brake_torque) / J_hat


def metrics_lane(t, fx_hat, fx, fz, *, scale, events=(), omega_hat=None, omega=None, **opts):
    """The v3 metrics of one lane, by plain loops over the samples (smo.metrics docstring).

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
    fast = math.sqrt(sum((a - b) ** 2 for a, b in zip(e[j0:], ebar[j0:])) / (n - j0))
    # v3 chattering: over the quiet samples from j_c, the truth's quiet ones only
    truth_lp = [float(v) for v in signal.sosfilt(sos, np.array(fx, dtype=float))]
    floor = max(2.0, 0.005 * scale)
    loud = [abs(float(a) - b) > floor for a, b in zip(fx, truth_lp)]
    m = int(round(0.1 / dt))
    quiet = [not any(loud[max(0, k - m) : k + m + 1]) for k in range(n)]
    hold = opts.get("hold", 0.5)
    for tau in events:
        for k in range(n):
            if tau - 0.05 - 1e-9 * dt <= t[k] <= tau + hold + 0.1 + 1e-9 * dt:
                quiet[k] = False
    q_idx = [k for k in range(j_c, n) if quiet[k]] if j_c is not None else []
    quiet_s = len(q_idx) * dt
    chat = math.nan
    if quiet_s >= 1.0 - 1e-9 * dt:
        chat = math.sqrt(sum((e[k] - ebar[k]) ** 2 for k in q_idx) / len(q_idx))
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
        "quiet_s": quiet_s,
        "fast_rms": fast,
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


def kalman_gain(U, dt, q, r, q_omega=0.0):
    """Steady-state Kalman gain of the Kalman baseline (docs/physics.md), from the equations.

    Forward-Euler model ``x_{k+1} = F x_k + G dt f_hat_k + w_k`` with ``x = [phi, omega,
    Fx]``, ``F = [[1, dt, 0], [0, 1, dt U], [0, 0, 1]]``, ``Q = diag(0, q_omega dt, q dt)``,
    ``H = [1, 0, 0]``, ``R = r``; ``P`` the a-priori DARE solution in physical units
    (``scipy.linalg.solve_discrete_are`` on the unscaled matrices).

    Returns
    -------
    K : tuple of 3 floats
        A-priori (filter) gain ``P H^T / (H P H^T + r)``.
    L : tuple of 3 floats
        Predictor gain ``F K``.
    P : ndarray, shape (3, 3)
    """
    from scipy import linalg

    F = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt * U], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    Q = np.diag([0.0, q_omega * dt, q * dt])
    P = linalg.solve_discrete_are(F.T, H.T, Q, np.array([[r]]))
    K = P[:, 0] / (P[0, 0] + r)
    L = F @ K
    return tuple(float(v) for v in K), tuple(float(v) for v in L), P


def kalman_lane(y, f_hat, U, dt, gain, x2_0=0.0, fx_0=0.0, form="error"):
    """Steady-state Kalman filter (the Kalman baseline (docs/physics.md)) for one lane.

    ``form="error"``: one-step predictor form on the output error ``e = phi_hat - y``
    with the predictor gain ``gain = L = (l1, l2, l3)`` and the floating-point
    operations in the order the ``smo.kalman`` docstring states (bit for bit):
    ``e' = ((e - l1 e) + dt omega) + (-dy)``, ``omega' = ((omega - l2 e) + (dt U) F) +
    dt f_hat``, ``F' = F - l3 e``.

    ``form="absolute"``: the textbook filter on ``phi_hat`` itself with the a-priori gain
    ``gain = K``: update ``x+ = x + K (y_k - phi_hat)``, then forward-Euler predict
    ``phi' = phi+ + dt omega+``, ``omega' = omega+ + dt (f_hat + U F+)``, ``F' = F+``.

    Returns
    -------
    phi_hat, omega_hat, fx_hat : ndarray, shape (N,)
        The a-priori state at ``t_k``, before sample k is used.
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat = np.empty(n), np.empty(n), np.empty(n)
    x2, fx = float(x2_0), float(fx_0)
    g1, g2, g3 = (float(v) for v in gain)
    if form == "error":
        dtU = dt * U
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = e + y[k], x2, fx
            if k == n - 1:
                break
            dy = y[k + 1] - y[k]
            e, x2, fx = (
                ((e - g1 * e) + dt * x2) + (-dy),
                ((x2 - g2 * e) + dtU * fx) + dt * f_hat[k],
                fx - g3 * e,
            )
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k] = x1, x2, fx
            if k == n - 1:
                break
            nu = y[k] - x1
            x1, x2, fx = x1 + g1 * nu, x2 + g2 * nu, fx + g3 * nu
            x1, x2 = x1 + dt * x2, x2 + dt * (f_hat[k] + U * fx)
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat


def edge_timed_lane(phi, t, q, theta, f, d=None):
    """An ABS unit's rebuilt angle, one sample at a time (``models.encoder.edge_timed``).

    Walks the samples keeping the tooth count and the last two time-stamped edges; each
    edge crossed between two samples is found by stepping through the teeth in order and
    interpolating linearly in time, as a capture unit sees them one by one. ``d``: the
    ring's edge offsets (edge ``m`` really at ``m q - theta + d[m % n]``); the unit
    times the real edges and assigns them their nominal angles ``m q - theta``.
    """
    n = 1 if d is None else len(d)

    def real(m):
        return m * q - theta + (0.0 if d is None else float(d[m % n]))

    def settle(x, m):  # the tooth m with real(m) <= x < real(m + 1), from a guess
        while x >= real(m + 1):
            m += 1
        while x < real(m):
            m -= 1
        return m

    tooth = settle(phi[0], math.floor((phi[0] + theta) / q))
    edges: list[tuple[float, float, int]] = []  # (captured time, nominal angle, direction)
    out = []
    for k in range(len(t)):
        if k > 0:
            now = settle(phi[k], tooth)
            while now != tooth:
                s = 1 if now > tooth else -1
                m = tooth + 1 if s > 0 else tooth  # the edge between the teeth
                a = real(m)
                te = t[k - 1] + (a - phi[k - 1]) / (phi[k] - phi[k - 1]) * (t[k] - t[k - 1])
                edges.append((math.floor(te * f) / f, m * q - theta, s))
                tooth += s
        lo = tooth * q - theta
        y = lo
        if len(edges) >= 2:
            (tb, _, sb), (ta, aa, sa) = edges[-2], edges[-1]
            if sa == sb and ta - tb > 0:
                y = min(max(aa + sa * q * (t[k] - ta) / (ta - tb), lo), lo + q)
        out.append(y)
    return np.array(out)


def _adaptive_sosmo_scales(dt, tau, eps, lam, rate):
    """The low-pass pole ``a``, ``1 - a`` and the per-step scales of the adaptive SOSMO
    (``smo.sosmo_adaptive.prescale``): ``k_beta, k_tau, c_beta, c_tau`` of ``beta = 2 eps
    alpha + lam + 4 eps^2`` and ``r = dt rate``."""
    a = math.exp(-dt / tau)
    one_minus_a = -math.expm1(-dt / tau)
    two_eps = 2.0 * eps
    ell = lam + 4.0 * (eps * eps)
    scales = (dt * two_eps, one_minus_a * two_eps, dt * ell, one_minus_a * ell, dt * rate)
    return a, one_minus_a, scales


def sosmo_adaptive_lane(
    y, f_hat, U, dt, alpha_min, alpha_max, rate, eps, lam, mu, tau, x2_0=0.0, fx_0=0.0,
    form="error",
):  # fmt: skip
    """Adaptive-gain SOSMO (Shtessel, Taleb & Plestan 2012 on ``e``), one lane.

    ``alpha(0) = alpha_min``; ``d(alpha)/dt = rate sign(|e| - mu)`` clipped to
    ``[alpha_min, alpha_max]``; ``beta = 2 eps alpha + lam + 4 eps^2``; ``z1, z2`` and
    the force's low-pass as in :func:`sosmo_lane`. ``form="error"``: the
    ``smo.sosmo_adaptive`` operation order (bit for bit); ``"absolute"``: the textbook
    Euler loop on ``x1_hat`` (at a fine ``dt`` the continuous law's solution).

    Returns
    -------
    phi_hat, omega_hat, fx_hat, alpha : ndarray, shape (N,)
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat, gain = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    a, one_minus_a, (kb, kt, cb, ct, r) = _adaptive_sosmo_scales(dt, tau, eps, lam, rate)
    x2 = float(x2_0)
    zf = U * fx_0
    g = float(alpha_min)
    if form == "error":
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k], gain[k] = e + y[k], x2, zf / U, g
            if k == n - 1:
                break
            s = sgn(e)
            c1 = math.copysign((dt * g) * math.sqrt(abs(e)), e)
            bb, bt = kb * g + cb, kt * g + ct
            g1 = min(max(g + math.copysign(r, abs(e) - mu), alpha_min), alpha_max)
            dy = y[k + 1] - y[k]
            dtf = dt * f_hat[k]
            e, x2, zf = ((e - c1) + dt * x2) + (-dy), (x2 - bb * s) + dtf, a * zf - bt * s
            g = g1
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k], gain[k] = x1, x2, zf / U, g
            if k == n - 1:
                break
            err = x1 - y[k]
            beta = 2.0 * eps * g + lam + 4.0 * eps**2
            z1 = -g * math.sqrt(abs(err)) * sgn(err)
            z2 = -beta * sgn(err)
            dg = rate * (1.0 if abs(err) >= mu else -1.0)
            x1, x2 = x1 + dt * (x2 + z1), x2 + dt * (f_hat[k] + z2)
            zf, g = a * zf + one_minus_a * z2, min(max(g + dt * dg, alpha_min), alpha_max)
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat, gain


def sosmo_adaptive_implicit_lane(
    y, f_hat, U, dt, alpha_min, alpha_max, rate, eps, lam, mu, tau, x2_0=0.0, fx_0=0.0,
    form="error",
):  # fmt: skip
    """Adaptive-gain SOSMO under the implicit scheme, one lane: the step of
    :func:`sosmo_implicit_lane` with ``alpha = alpha_k``, ``beta = 2 eps alpha_k + lam +
    4 eps^2``, then ``alpha_{k+1} = clip(alpha_k + dt rate sign(|e_{k+1}| - mu))``.
    ``form="error"``: closed form with branches, in the ``smo.sosmo_adaptive_implicit``
    operation order (bit for bit); ``"absolute"``: on ``x1_hat`` with the inclusion solved
    by bisection (:func:`sgn_resolvent`).

    Returns
    -------
    phi_hat, omega_hat, fx_hat, alpha : ndarray, shape (N,)
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat, gain = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    a, one_minus_a, (kb, kt, cb, ct, r) = _adaptive_sosmo_scales(dt, tau, eps, lam, rate)
    x2 = float(x2_0)
    zf = U * fx_0
    g = float(alpha_min)
    if form == "error":
        e = 0.0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k], gain[k] = e + y[k], x2, zf / U, g
            if k == n - 1:
                break
            b_alpha, b_beta, b_tau = dt * g, kb * g + cb, kt * g + ct
            c = dt * b_beta
            w = x2 + dt * f_hat[k]
            v = (e + dt * w) + (-(y[k + 1] - y[k]))
            if abs(v) <= c:  # sliding: e_{k+1} = 0
                e, s = 0.0, v / c
            else:
                s = math.copysign(1.0, v)
                u = v - c * s
                rho = (abs(u) + abs(u)) / (b_alpha + math.sqrt(b_alpha * b_alpha + 4.0 * abs(u)))
                e = math.copysign(rho * rho, u)
            x2, zf = w - b_beta * s, a * zf - b_tau * s
            g = min(max(g + math.copysign(r, abs(e) - mu), alpha_min), alpha_max)
    elif form == "absolute":
        x1 = float(y[0])
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k], gain[k] = x1, x2, zf / U, g
            if k == n - 1:
                break
            beta = 2.0 * eps * g + lam + 4.0 * eps**2
            pred = x1 + dt * (x2 + dt * f_hat[k])
            e, s = sgn_resolvent(pred - y[k + 1], dt * dt * beta, dt * g)
            z2 = -beta * s
            x1, x2, zf = y[k + 1] + e, x2 + dt * (f_hat[k] + z2), a * zf + one_minus_a * z2
            dg = rate * (1.0 if abs(e) >= mu else -1.0)
            g = min(max(g + dt * dg, alpha_min), alpha_max)
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat, gain


def fosmo_adaptive_lane(
    y, f_hat, U, dt, lambda1_min, lambda1_max, r21, zeta, rate, mu, x2_0=0.0, fx_0=0.0,
    form="error",
):  # fmt: skip
    """Adaptive-gain FOSMO (Plestan et al. 2010 on ``e``, all three gains scaled by
    ``lambda1``), one lane: ``lambda2 = r21 lambda1``, ``lambda3 = lambda1 r21^2 /
    (4 zeta^2 U)``, ``d(lambda1)/dt = rate |e| sign(|e| - mu)`` clipped to the bounds,
    ``lambda1(0) = lambda1_min``. ``form="error"``: the ``smo.fosmo_adaptive`` operation
    order (bit for bit); ``"absolute"``: the textbook Euler loop on ``x1_hat``.

    Returns
    -------
    phi_hat, omega_hat, fx_hat, lambda1 : ndarray, shape (N,)
    """
    n = len(y)
    phi_hat, omega_hat, fx_hat, gain = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    c3 = r21 * r21 / (4.0 * zeta * zeta * U)
    sigma = math.copysign(1.0, c3)
    x2 = float(x2_0)
    g = float(lambda1_min)
    if form == "error":
        k2, k3, kU, r = dt * r21, abs(dt * c3), dt * U * sigma, dt * rate
        e, q = 0.0, sigma * fx_0
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k], gain[k] = e + y[k], x2, q * sigma, g
            if k == n - 1:
                break
            s = sgn(e)
            m = abs(e)
            g1 = min(max(g + math.copysign(r * m, m - mu), lambda1_min), lambda1_max)
            dy = y[k + 1] - y[k]
            e, x2, q = (
                ((e - (dt * g) * s) + dt * x2) + (-dy),
                ((x2 - (k2 * g) * s) + kU * q) + dt * f_hat[k],
                q - (k3 * g) * s,
            )
            g = g1
    elif form == "absolute":
        x1, x3 = float(y[0]), float(fx_0)
        for k in range(n):
            phi_hat[k], omega_hat[k], fx_hat[k], gain[k] = x1, x2, x3, g
            if k == n - 1:
                break
            err = x1 - y[k]
            s = sgn(err)
            dg = rate * abs(err) * (1.0 if abs(err) >= mu else -1.0)
            x1, x2, x3 = (
                x1 + dt * (x2 - g * s),
                x2 + dt * (f_hat[k] + U * x3 - r21 * g * s),
                x3 - dt * c3 * g * s,
            )
            g = min(max(g + dt * dg, lambda1_min), lambda1_max)
    else:
        raise ValueError(form)
    return phi_hat, omega_hat, fx_hat, gain
