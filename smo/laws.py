r"""Every law of :mod:`smo`, once: the observer steps and forces, the per-sample metrics.

Each function here is a plain function of numbers, built only from operations that mean
the same on NumPy arrays and on numba scalars: ``+ - * /``, comparisons, ``&``,
:func:`abs`, :func:`numpy.sqrt`, :func:`numpy.copysign` and the helpers :func:`select`
(``np.where`` here), :func:`clip`, :func:`signed` and :func:`scaled`, whose compiled
twins (``a if c else b``; one compare and blend per bound; a tuple of scalars for a stack
of gains) :mod:`smo.compiled` registers with ``numba.extending.overload``. A stack of gains
(``A``, ``Bbt``, ``L``) is one ``(k, 4, B)`` array on NumPy, so one call serves its rows.
So one source serves both backends of :func:`smo.observe`:

* the NumPy backend (:mod:`smo.fosmo`, :mod:`smo.sosmo`, ... and :mod:`smo.streaming`)
  calls them on wheel-major ``(4, B)`` arrays (per-sample inputs ``(4, 1)``), or on whole
  ``(m, 4, B)`` chunks for the laws without a time recursion;
* the compiled backend (:mod:`smo.kernel`) inlines them, one lane at a time, into its
  lane loop (numba compiles this very source; the driver's disk-cache keys include a
  hash of this file, :mod:`smo.numba_cache`, so an edit here recompiles).

The operation order of every formula is part of the contract: the observer histories of
both backends and of the scalar loops of ``tests/reference.py`` agree bit for bit (no
``fastmath``, IEEE semantics; ``copysign(a, e)`` with ``a >= 0`` is the IEEE sign bit of
``e`` on ``a``: ``sign(+0) = +1``, ``sign(-0) = -1``). The derivations, references and
parameter definitions live in the observer modules (:mod:`smo.fosmo` eq. 10,
:mod:`smo.sosmo` eqs. 21-22 and 32, :mod:`smo.fosmo_implicit`,
:mod:`smo.sosmo_implicit`, :mod:`smo.sosmo_adaptive`, :mod:`smo.sosmo_adaptive_implicit`,
:mod:`smo.fosmo_adaptive`,
:mod:`smo.kalman`) and in :mod:`smo.metrics` (definitions).
The independent oracles do not call this module: ``tests/reference.py`` (scalar loops)
and :func:`smo.metrics.evaluate` (whole arrays).

Observer steps
--------------
``*_step(e, x2, s3, mdy, dtf, *params) -> (e, x2, s3)`` moves the state of a lane from
``t_k`` to ``t_{k+1}``: ``e = x1_hat - y`` [rad], ``x2 = omega_hat`` [rad/s], ``s3`` the
force state of the observer; inputs ``mdy = -(y_{k+1} - y_k)`` [rad] and
``dtf = dt f_hat_k`` [rad/s]; ``params`` the pre-scaled gains of the observer's
parameter dataclass (names as there). ``*_force(s3, param) -> F_hat`` [N];
:func:`angle` gives ``x1_hat``. An observer with an adapted gain carries it as a fourth
state: :func:`sosmo_adaptive_step`, :func:`sosmo_adaptive_implicit_step` and
:func:`fosmo_adaptive_step` take and return ``(e, x2, s3, g)``.

Per-sample metrics
------------------
Per lane and sample ``k`` (:mod:`smo.metrics` defines them; the streaming state is in
:mod:`smo.kernel` and :mod:`smo.streaming`): :func:`force_error`, :func:`lowpass`
(the error split's biquad, direct form I, a :func:`dot` of its rows),
:func:`fast_part`, :func:`rate_error`, :func:`add_square`, :func:`within_bounds` (the
divergence test) and :func:`diverged_at`, :func:`out_of_band`, :func:`last_bad`,
:func:`startup` (the ``t_conv`` streak and its sums: :func:`converged`,
:func:`streak_reset`, :func:`restart`, from the pieces :func:`pending`,
:func:`streak_start`, :func:`held_at`), :func:`quiet_part` (the fast part on the
truth's quiet samples, metrics v3) and :func:`quiet_rms`, :func:`window_sum`,
:func:`recovery` (an event's streak, from :func:`recovery_start`); and from the
accumulated sums the scores, :func:`scores`. The kernel runs them sample by sample;
:mod:`smo.streaming` runs the ones that recur in time at the one sample of a chunk
segment where each can change a lane's state (its docstring says why that is exact).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "lane",
    "select",
    "signed",
    "scaled",
    "clip",
    "angle",
    "fosmo_step",
    "fosmo_force",
    "sosmo_step",
    "sosmo_force",
    "fosmo_implicit_step",
    "sosmo_implicit_step",
    "kalman_step",
    "kalman_force",
    "sosmo_adaptive_step",
    "fosmo_adaptive_step",
    "sosmo_adaptive_implicit_step",
    "fed_forward",
    "force_error",
    "rate_error",
    "add_square",
    "dot",
    "lowpass",
    "fast_part",
    "within_bounds",
    "diverged_at",
    "out_of_band",
    "last_bad",
    "pending",
    "streak_start",
    "held_at",
    "converged",
    "streak_reset",
    "restart",
    "startup",
    "quiet_part",
    "quiet_rms",
    "window_sum",
    "recovery_start",
    "recovery",
    "scores",
]

NAN = float("nan")


def lane(x: Any, w: Any, b: Any) -> Any:
    """Lane ``(w, b)`` of a parameter: how an estimator's binding (:mod:`smo.registry`)
    hands its parameters to a law, the same source on both backends.

    On NumPy the binding runs on every lane at once, so this is ``x`` itself: a ``(4, B)``
    array, a ``(k, 4, B)`` stack (one call serves its rows) or a number (``w``, ``b`` are
    ignored). Compiled (:mod:`smo.compiled`), a ``(4, B)`` array gives ``x[w, b]``, a stack
    the tuple of its rows' ``[i, w, b]`` (a binding takes one row as ``lane(p.K, w, b)[1]``:
    ``p.K[1]`` on NumPy) and a number itself.
    """
    return x


def select(c: Any, a: Any, b: Any) -> Any:
    """``a`` where ``c``, else ``b``: :func:`numpy.where` (compiled: ``a if c else b``)."""
    return np.where(c, a, b)


def signed(A: Any, e: Any) -> Any:
    """``copysign(a, e)`` for each magnitude ``a >= +0`` (sign bit clear) of ``A``.

    On NumPy ``A`` is an array (a stack ``(k, 4, B)`` against ``e`` of ``(4, B)``: one call
    for its rows, which unpack) and the sign bit of ``e`` is OR-ed into it: the same bits
    as :func:`numpy.copysign`, which NumPy does not vectorise (measured: ~1.4x the time of
    the two bit operations). Compiled, ``A`` is a number or a tuple of numbers and the
    twin is ``copysign`` of each.
    """
    A = np.asarray(A)
    ityp, bit = _SIGN_BIT[A.dtype.itemsize]
    sign = np.bitwise_and(np.asarray(e).view(ityp), bit)
    return np.bitwise_or(A.view(ityp), sign).view(A.dtype)


#: integer view and sign-bit mask of a float's width (what :func:`signed` works in)
_SIGN_BIT: dict[int, tuple[Any, Any]] = {
    8: (np.int64, np.int64(-(2**63))),
    4: (np.int32, np.int32(-(2**31))),
}


def scaled(A: Any, x: Any) -> Any:
    """``a x`` for each factor ``a`` of the stack ``A`` (as :func:`signed`)."""
    return np.multiply(A, x)


def clip(v: Any, lo: Any, hi: Any) -> Any:
    """``min(max(v, lo), hi)``, a NaN ``v`` kept: :func:`numpy.maximum` then
    :func:`numpy.minimum` (compiled: ``lo if v < lo else v``, then ``hi if p > hi else p``,
    one compare and blend each; the bounds are finite parameters)."""
    return np.minimum(np.maximum(v, lo), hi)


# -- observer steps ----------------------------------------------------------------------


def fosmo_step(e, x2, q, mdy, dtf, A, k1, k2):
    r"""FOSMO, forward Euler (:mod:`smo.fosmo`): with ``s = sign e``

    .. math::

        e' = ((e - a_1 s) + k_1 x_2) - \Delta y, \quad
        x_2' = ((x_2 - a_2 s) + k_2 q) + \Delta t \hat f, \quad q' = q - a_3 s

    ``A = [a1, a2, a3] = [dt lambda1, dt lambda2, |dt lambda3|]`` (>= 0),
    ``k = [dt, dt U sigma]``.
    """
    c1, c2, c3 = signed(A, e)
    return ((e - c1) + k1 * x2) + mdy, ((x2 - c2) + k2 * q) + dtf, q - c3


def angle(e, y):
    """The angle estimate ``x1_hat = e + y`` [rad] from the output error (every observer)."""
    return e + y


def fosmo_force(q, sigma):
    """FOSMO force ``x3_hat = sigma q`` [N] (both schemes)."""
    return q * sigma


def sosmo_step(e, x2, zf, mdy, dtf, b_alpha, Bbt, a, dt):
    r"""SOSMO, forward Euler with the exact low-pass (:mod:`smo.sosmo`): with ``s = sign e``

    .. math::

        e' = ((e - \operatorname{copysign}(b_\alpha \sqrt{|e|}, e)) + x_2 \Delta t)
            - \Delta y, \quad
        x_2' = (x_2 - b_\beta s) + \Delta t \hat f, \quad \bar z_2' = a \bar z_2 - b_\tau s

    with ``Bbt = [b_beta, b_tau]``.
    """
    c1 = signed(b_alpha * np.sqrt(abs(e)), e)
    cb, ct = signed(Bbt, e)
    return ((e - c1) + x2 * dt) + mdy, (x2 - cb) + dtf, a * zf - ct


def sosmo_force(zf, U):
    """SOSMO force ``z2_bar / U`` [N] (eq. 32; both schemes)."""
    return zf / U


def fosmo_implicit_step(e, x2, q, mdy, dtf, a1, neg_a1, A23, k1, k2):
    r"""FOSMO with the implicit sign, a projection (:mod:`smo.fosmo_implicit`):

    .. math::

        v = (e + k_1 x_2) - \Delta y, \quad p = \min(\max(v, -a_1), a_1), \quad
        s = p / a_1, \\
        e' = v - p, \quad x_2' = ((x_2 - a_2 s) + k_2 q) + \Delta t \hat f, \quad
        q' = q - a_3 s

    with ``A23 = [a2, a3]`` (:func:`clip` keeps a NaN ``v``).
    """
    v = (e + k1 * x2) + mdy
    p = clip(v, neg_a1, a1)
    s = p / a1
    c2, c3 = scaled(A23, s)
    return v - p, ((x2 - c2) + k2 * q) + dtf, q - c3


def sosmo_implicit_step(e, x2, zf, mdy, dtf, b_alpha, b_alpha2, c, neg_c, Bbt, a, dt):
    r"""Implicit super-twisting (:mod:`smo.sosmo_implicit`): with ``w = x2 + dt f_hat``,
    ``v = (e + w dt) - dy``, ``p = min(max(v, -c), c)``, ``u = v - p``:

    .. math::

        s = p / c, \quad \rho = (|u| + |u|) / (b_\alpha + \sqrt{b_\alpha b_\alpha + 4|u|}),
        \quad e' = \operatorname{copysign}(\rho\rho, u), \quad
        x_2' = w - b_\beta s, \quad \bar z_2' = a \bar z_2 - b_\tau s

    (on the sliding set ``p = v`` exactly, so ``u = 0`` and ``e' = 0``; off it
    ``s = +-1`` exactly). Both quotients are computed on every lane: the compiled loop
    is vectorised (packed ``vdivpd``), where a lane-wise choice of the one quotient it
    needs saved nothing (measured with ``benchmarks/bench_observe.py``).
    """
    w = x2 + dtf
    v = (e + w * dt) + mdy
    p = clip(v, neg_c, c)
    u = v - p
    s = p / c
    m = abs(u)
    rho = (m + m) / (b_alpha + np.sqrt(b_alpha2 + m * 4.0))
    cb, ct = scaled(Bbt, s)  # Bbt = [b_beta, b_tau]
    return np.copysign(rho * rho, u), w - cb, a * zf - ct


def kalman_step(e, x2, fx, mdy, dtf, L, k1, k2):
    r"""Steady-state Kalman predictor (:mod:`smo.kalman`), ``L = [l1, l2, l3]``,
    ``k = [dt, dt U]``:

    .. math::

        e' = ((e - l_1 e) + k_1 \hat\omega) - \Delta y, \quad
        \hat\omega' = ((\hat\omega - l_2 e) + k_2 \hat F) + \Delta t \hat f, \quad
        \hat F' = \hat F - l_3 e
    """
    c1, c2, c3 = scaled(L, e)
    return ((e - c1) + k1 * x2) + mdy, ((x2 - c2) + k2 * fx) + dtf, fx - c3


def kalman_force(fx, unused):
    """The Kalman force state itself [N] (``unused``: the common ``force(s3, param)``
    form)."""
    return fx


def sosmo_adaptive_step(e, x2, zf, g, mdy, dtf, K, C, r, g_lo, g_hi, mu, a, dt):
    r"""Adaptive-gain SOSMO, forward Euler (:mod:`smo.sosmo_adaptive`): with
    ``s = sign e`` and the gain ``g = alpha_k`` a state of the lane,

    .. math::

        b_\beta = k_\beta g + c_\beta, \quad b_\tau = k_\tau g + c_\tau, \quad
        c_1 = \operatorname{copysign}((\Delta t\, g) \sqrt{|e|}, e), \\
        e' = ((e - c_1) + x_2 \Delta t) - \Delta y, \quad
        x_2' = (x_2 - b_\beta s) + \Delta t \hat f, \quad
        \bar z_2' = a \bar z_2 - b_\tau s, \\
        g' = \min(\max(g + \operatorname{copysign}(r, |e| - \mu), g_{lo}), g_{hi})

    with ``K = [k_beta, k_tau]``, ``C = [c_beta, c_tau]`` (the affine map
    ``beta = 2 eps alpha + lam + 4 eps^2`` scaled by ``dt`` and ``1 - a``), ``r = dt rate``:
    :func:`sosmo_step` with the gains of ``g``, then the gain's update. The force is
    :func:`sosmo_force` of ``zf``.
    """
    kb, kt = K
    cb, ct = C
    e1, x21, zf1 = sosmo_step(e, x2, zf, mdy, dtf, dt * g, (kb * g + cb, kt * g + ct), a, dt)
    return e1, x21, zf1, clip(g + signed(r, abs(e) - mu), g_lo, g_hi)


def sosmo_adaptive_implicit_step(e, x2, zf, g, mdy, dtf, K, C, Z, r, g_lo, g_hi, mu, a, dt):
    r"""Adaptive-gain SOSMO, implicit super-twisting (:mod:`smo.sosmo_adaptive_implicit`):
    the gains of the step from ``g = alpha_k``, the multiplier ``s`` and ``e'`` of
    :func:`sosmo_implicit_step`, and the gain decided by the new error ``e'``:

    .. math::

        b_\alpha = \Delta t\, g + z_\alpha, \quad b_\beta = k_\beta g + c_\beta, \quad
        b_\tau = k_\tau g + c_\tau, \quad c = \Delta t\, b_\beta + z_c, \\
        w = x_2 + \Delta t \hat f, \quad v = (e + w \Delta t) - \Delta y, \quad
        p = \min(\max(v, -c), c), \quad u = v - p, \quad s = p / c, \\
        \rho = (|u| + |u|) / (b_\alpha + \sqrt{b_\alpha b_\alpha + 4|u|}), \quad
        e' = \operatorname{copysign}(\rho\rho, u), \\
        x_2' = w - b_\beta s, \quad \bar z_2' = a \bar z_2 - b_\tau s, \quad
        g' = \min(\max(g + \operatorname{copysign}(r, |e'| - \mu), g_{lo}), g_{hi})

    with ``K = [k_beta, k_tau]``, ``C = [c_beta, c_tau]`` (as :func:`sosmo_adaptive_step`)
    and ``Z = [z_alpha, z_c]``, zero offsets (``x + 0.0`` keeps the bits of ``x >= 0``)
    that a frozen lane sets to 1 so its quotients stay finite: :func:`sosmo_implicit_step`
    with the gains of ``g``, then the gain's update.
    """
    kb, kt = K
    cb, ct = C
    za, zc = Z
    ba = dt * g + za
    bb = kb * g + cb
    c = dt * bb + zc
    Bbt = (bb, kt * g + ct)
    e1, x21, zf1 = sosmo_implicit_step(e, x2, zf, mdy, dtf, ba, ba * ba, c, -c, Bbt, a, dt)
    return e1, x21, zf1, clip(g + signed(r, abs(e1) - mu), g_lo, g_hi)


def fosmo_adaptive_step(e, x2, q, g, mdy, dtf, Kc, dt, kU, r, g_lo, g_hi, mu):
    r"""Adaptive-gain FOSMO, forward Euler (:mod:`smo.fosmo_adaptive`): with ``s = sign e``
    and the gain ``g = lambda1_k`` a state of the lane, ``lambda2 = c_2 g``,
    ``|lambda3| = c_3 g``,

    .. math::

        e' = ((e - (\Delta t\, g) s) + \Delta t\, x_2) - \Delta y, \quad
        x_2' = ((x_2 - (k_2 g) s) + k_U q) + \Delta t \hat f, \quad
        q' = q - (k_3 g) s, \\
        g' = \min(\max(g + \operatorname{copysign}(r |e|, |e| - \mu), g_{lo}),
        g_{hi})

    with ``Kc = [k2, k3] = [dt c2, |dt c3|]``, ``kU = dt U sigma``, ``r = dt rate``:
    :func:`fosmo_step` with the gains of ``g``, then the gain's update. The force is
    :func:`fosmo_force` of ``q``.
    """
    k2, k3 = Kc
    e1, x21, q1 = fosmo_step(e, x2, q, mdy, dtf, (dt * g, k2 * g, k3 * g), dt, kU)
    m = abs(e)
    return e1, x21, q1, clip(g + signed(r * m, m - mu), g_lo, g_hi)


# -- per-sample metrics (smo.metrics has the definitions) --------------------------------


def fed_forward(f_qs, d):
    """``F_hat = F_qs + d``: the force fed forward (the torque-only estimate in the
    feedforward form, 0 in the plain) plus what the force state says [N]."""
    return f_qs + d


def force_error(fx_hat, fx):
    """``e = F_hat - F`` [N]."""
    return fx_hat - fx


def rate_error(omega_hat, omega):
    """``d = omega_hat - omega`` [rad/s]."""
    return omega_hat - omega


def add_square(s, x):
    """``s + x^2``: one sample of a sum of squares."""
    return s + x * x


def dot(W, X):
    """``sum_i W[i] X[i]``: the products added one at a time in row order, from +0 (no
    fused multiply-add). On NumPy ``W`` is a stack of ``k`` factors (``(k,)`` or ``(k,
    ...)``) and ``X`` one of ``k`` rows, and :func:`numpy.einsum` sums them, row after
    row on every lane (not documented by NumPy, hence tested bit for bit against the
    compiled twin; one call where the formula written out is ``2k - 1``). Compiled, ``W``
    and ``X`` are tuples of ``k`` numbers (:mod:`smo.compiled`)."""
    return np.einsum("i...,i...->...", W, X)


def lowpass(X, W):
    r"""One biquad sample, direct form I, ``a0`` divided out: the rows
    ``X = (x2, y2, x1, y1, x0)`` (the last two inputs and outputs, zero at the start, then
    the input) weighted by ``W = (b2, -a2, b1, -a1, b0)`` and summed in that order
    (:func:`dot`):

    .. math:: y_0 = ((((0 + b_2 x_2) - a_2 y_2) + b_1 x_1) - a_1 y_1) + b_0 x_0
    """
    return dot(W, X)


def fast_part(e, ebar):
    """``e_tilde = e - ebar``: the error's fast part [N]."""
    return e - ebar


def within_bounds(e, d, force_bound, omega_bound):
    """The divergence test: a sample is sane while ``|e| <= force_bound`` and
    ``|omega_hat - omega| <= omega_bound`` (False for a NaN)."""
    return (abs(e) <= force_bound) & (abs(d) <= omega_bound)


def diverged_at(k, ok, div):
    """The divergence sample after sample ``k``: the first ``k`` that fails
    :func:`within_bounds` (``div = -1``: none yet)."""
    return select(ok | (div >= 0.0), div, k)


def out_of_band(ebar, band):
    """``|ebar| > band`` (a NaN is never out of band: divergence, not a band question)."""
    return abs(ebar) > band


def last_bad(bad, k, lb):
    """The last out-of-band sample after sample ``k`` (``lb = -1``: none yet)."""
    return select(bad, k, lb)


def pending(x):
    """A sample index still to be found: ``x < 0`` (-1: not yet; ``t_conv``'s ``conv``, a
    recovery's ``rc``)."""
    return x < 0.0


def streak_start(lb):
    """The first sample of the streak after the last out-of-band sample ``lb``: ``lb + 1``."""
    return lb + 1.0


def held_at(j, H):
    """The sample at which a streak that starts at ``j`` has held for ``H`` samples: ``j + H``
    (that sample in band too, since an out-of-band sample would restart the streak)."""
    return j + H


def converged(k, lb, conv, H):
    """``t_conv`` after sample ``k`` (``lb`` already updated by ``k``): while not converged
    (:func:`pending`) the streak from :func:`streak_start` holds at :func:`held_at`, and then
    ``conv`` is its start."""
    j = streak_start(lb)
    return select(pending(conv) & (k == held_at(j, H)), j, conv)


def streak_reset(conv, bad):
    """Whether an out-of-band sample restarts the streak sums: only while not converged."""
    return pending(conv) & bad


def restart(reset, s):
    """A streak sum after a sample: 0 where it restarts (:func:`streak_reset`; the sample
    itself is not in the new streak, which starts after it), else ``s``."""
    return select(reset, 0.0, s)


def startup(k, lb, bad, conv, se, st, sq, e, et, eq, H):
    """The ``t_conv`` search of sample ``k`` (``lb`` already updated by ``k``):
    :func:`converged`, and the sums ``se``, ``st``, ``sq`` of ``e^2``, ``e_tilde^2`` and
    of the quiet part ``eq`` squared (:func:`quiet_part`), which :func:`restart` at every
    out-of-band sample until then and run on to the end after (the sums from ``t_conv``).
    Returns ``(conv, se, st, sq)``.
    """
    reset = streak_reset(conv, bad)
    se = restart(reset, add_square(se, e))
    st = restart(reset, add_square(st, et))
    sq = restart(reset, add_square(sq, eq))
    return converged(k, lb, conv, H), se, st, sq


def quiet_part(quiet, et):
    """``e_tilde`` where the truth is quiet (``quiet`` 1.0), else 0: the samples v3's
    chattering is taken over (:mod:`smo.quiet`)."""
    return quiet * et


def quiet_rms(sum_q, n_q, defined):
    """v3 chattering: ``sqrt(sum_q / n_q)`` over the quiet samples, NaN where not
    ``defined`` (under ``quiet_min`` of quiet time, or never converged)."""
    return select(defined, np.sqrt(sum_q / np.maximum(n_q, 1.0)), NAN)


def window_sum(inside, s, x):
    """A sum of squares of ``x`` over the scoring window of a lane that never converges."""
    return select(inside, add_square(s, x), s)


def recovery_start(lb, k_event):
    """The first sample of an event's recovery streak: ``max(lb + 1, k_event)``."""
    return np.maximum(streak_start(lb), k_event)


def recovery(k, lb, k_event, rc, H):
    """The current event's recovery after sample ``k`` (``k_event`` its sample, ``rc``
    its recovery sample, -1: not yet): the streak starts at :func:`recovery_start` and
    recovers the first time it holds, at :func:`held_at` (as in :func:`converged`). Times
    are float samples (exact below 2**53)."""
    j = recovery_start(lb, k_event)
    return select(pending(rc) & (k == held_at(j, H)), j, rc)


def scores(sums_e2, sums_et2, n, omega_sq, N, scale, mean_fz):
    """``(rmse_force, fast_rms, nrmse_force, nrmse_load, rmse_omega)`` from the sums of
    ``e^2`` and ``e_tilde^2`` over the ``n`` scored samples and of the spin-rate error
    over all ``N`` (:mod:`smo.metrics`): ``rmse = sqrt(sum / n)``,
    ``nrmse_force = 100 rmse / S`` (NaN for ``S = 0``), ``nrmse_load = 100 rmse /
    mean Fz`` (NaN unless ``mean Fz > 0``)."""
    rmse = np.sqrt(sums_e2 / n)
    fast = np.sqrt(sums_et2 / n)
    nrmse = select(scale > 0.0, 100.0 * rmse / scale, NAN)
    nrmse_load = select(mean_fz > 0.0, 100.0 * rmse / mean_fz, NAN)
    return rmse, fast, nrmse, nrmse_load, np.sqrt(omega_sq / N)
