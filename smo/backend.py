"""Which implementation of the observers runs, and running it: the NumPy loop over the
estimator's binding (:mod:`smo.registry`) and the compiled kernel (:mod:`smo.kernel`),
both on the laws of :mod:`smo.laws`.

``backend="auto"`` is the compiled kernel whenever numba imports (whatever ran before in
the process; :mod:`smo.warmup` compiles it in the background), else NumPy;
``$SMO_TUNE_BACKEND`` (:data:`BACKEND_ENV`) overrides ``auto`` for a whole run.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from models.errors import InputError

from . import laws
from .metrics import lowpass_sos
from .registry import Estimator
from .streaming import StreamingMetrics

__all__ = [
    "BACKENDS",
    "BACKEND_ENV",
    "pick",
    "run_numpy",
    "run_numba",
]

BACKENDS: tuple[str, ...] = ("auto", "numba", "numpy")
#: environment variable read by ``backend="auto"``: ``numpy``, ``numba`` or ``auto`` (the
#: same choices as the argument; lets a whole ``smo-tune`` run be A/B-timed per backend)
BACKEND_ENV = "SMO_TUNE_BACKEND"


def steps(est: Estimator, p: Any, S: np.ndarray, u: np.ndarray) -> None:
    """Step ``n = len(u)`` samples of every lane in place, ``S[i] -> S[i + 1]``: the
    estimator's binding (:attr:`smo.registry.Estimator.step`) on whole ``(4, B)`` arrays.

    Parameters
    ----------
    est : Estimator
    p : its parameter dataclass
    S : ndarray, shape (>= n + 1, 3 or 4, 4, B)
        Stacked states (:attr:`~smo.registry.Estimator.states`); ``S[0]`` is the start
        state, rows ``1..n`` are overwritten.
    u : ndarray, shape (n, 2, 4, 1)
        Per-sample inputs ``[-dy_k, dt f_hat_k]`` (``dy_k = y_{k+1} - y_k``) [rad, rad/s].
    """
    step, four = est.step, est.adaptive
    for i in range(u.shape[0]):
        s, n = S[i], S[i + 1]
        g = s[3] if four else None
        n[0], n[1], n[2], g = step(p, None, None, s[0], s[1], s[2], g, u[i, 0], u[i, 1])
        if four:
            n[3] = g


def run_numpy(
    est: Estimator,
    p: Any,
    acc: StreamingMetrics,
    x0: np.ndarray,
    inp: np.ndarray,
    y: np.ndarray,
    rec: list[int],
    hist: np.ndarray,
    C: int,
    fq: np.ndarray,
) -> None:
    """The reference loop: step a chunk of ``C`` samples for all lanes, reduce its metrics,
    freeze the lanes that diverged in it. ``x0`` ``(3 or 4, 4, B)``: the estimator's
    ``states``; ``hist`` ``(3 or 4, N, R, 4)``: ``[fx_hat, omega_hat, phi_hat(, gain)]``;
    ``fq`` ``(N, 4)``: the force fed forward (the torque-only estimate in the feedforward
    form, zeros in the plain), ``F_hat = fq + force(state)``."""
    N = y.shape[0]
    B = x0.shape[2]
    S = np.empty((C + 1, x0.shape[0], 4, B))  # 3 states, 4 with an adapted gain
    S[0] = x0
    u = inp[:, :, :, None]
    rec_idx = np.asarray(rec, dtype=np.int64)
    with np.errstate(all="ignore"):
        for c0 in range(0, N, C):
            m = min(C, N - c0)
            n_steps = m if c0 + m < N else m - 1
            steps(est, p, S, u[c0 : c0 + n_steps])
            fxh = laws.fed_forward(fq[c0 : c0 + m, :, None], est.force(p, None, None, S[:m, 2]))
            if rec_idx.size:
                hist[0, c0 : c0 + m] = fxh[:, :, rec_idx].transpose(0, 2, 1)
                hist[1, c0 : c0 + m] = S[:m, 1][:, :, rec_idx].transpose(0, 2, 1)
                hist[2, c0 : c0 + m] = laws.angle(
                    S[:m, 0][:, :, rec_idx].transpose(0, 2, 1), y[c0 : c0 + m, None, :]
                )
                if hist.shape[0] > 3:  # the adapted gain
                    hist[3, c0 : c0 + m] = S[:m, 3][:, :, rec_idx].transpose(0, 2, 1)
            newly = acc.update(c0, fxh, S[:m, 1])
            if newly[0].size:
                p.freeze(newly)
                S[n_steps][:, newly[0], newly[1]] = 0.0
            if c0 + m < N:
                S[0] = S[m]


def run_numba(
    p: Any,
    acc: StreamingMetrics,
    x0: np.ndarray,
    inp: np.ndarray,
    y: np.ndarray,
    rec: list[int],
    hist: np.ndarray,
    threads: int | None,
    fq: np.ndarray,
) -> None:
    """The compiled pass (:func:`smo.kernel.run`); fills ``acc``'s accumulators. ``fq``
    ``(N, 4)`` as :func:`run_numpy`."""
    from . import kernel  # lazy: numba

    N = y.shape[0]
    sig = np.zeros((4, 6, N))  # per wheel [-dy, dt f_hat, Fx, omega, quiet, F_qs]
    sig[:, :2, : N - 1] = inp.transpose(2, 1, 0)
    sig[:, 2] = acc.fx.T
    sig[:, 3] = acc.omega.T
    sig[:, 4] = acc.quiet.T
    sig[:, 5] = fq.T
    wc = np.stack([np.full(4, acc.band), acc.fbound[:, 0], acc.obound[:, 0]], axis=1)
    sos = lowpass_sos(acc.opts.fc, acc.dt)[0]
    lp = np.array([sos[0], sos[1], sos[2], sos[4], sos[5]]) / sos[3]
    ints = np.array([acc.H, acc.k_window], dtype=np.int64)
    # recorded lanes (wheel, setting, history slot)
    lanes = [(w, b, r) for r, b in enumerate(rec) for w in range(4)]
    rec_arr = np.array(lanes, dtype=np.int64).reshape(-1, 3)
    accf, acci, recov = kernel.run(
        p, x0, sig, y, wc, ints, lp, acc.events.astype(np.int64), rec_arr, hist, threads=threads
    )
    acc.post, acc.win, acc.omega_sq = accf[[0, 1, 5]], accf[2:4], accf[4]
    acc.conv, acc.div_idx, acc.lb = acci
    acc.rec = recov
    acc.diverged = acc.div_idx >= 0


def pick(backend: str, threads: int | None) -> str:
    """``"numba"`` or ``"numpy"`` for the requested backend (``"auto"``: ``$SMO_TUNE_BACKEND``
    if set, else numba if it imports; every registered estimator has a compiled form)."""
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if backend == "auto":
        backend = _env_backend()
    ok, why = _numba_available() if backend != "numpy" else (False, "not asked for")
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
            raise InputError(f"threads must be an integer >= 1, got {threads!r}")
        hi = _numba_threads() if ok else None
        if threads < 1 or (hi is not None and threads > hi):
            raise InputError(f"threads must be in 1..{hi or 'cores'}, got {threads}")
    if backend == "numpy":
        return "numpy"
    if backend == "numba" and not ok:
        raise InputError(f"backend 'numba' unavailable: {why}; use backend='numpy'")
    return "numba" if ok else "numpy"


def _env_backend() -> str:
    """``$SMO_TUNE_BACKEND`` (:data:`BACKEND_ENV`), ``"auto"`` when unset or empty."""
    value = os.environ.get(BACKEND_ENV, "").strip().lower() or "auto"
    if value not in BACKENDS:
        raise InputError(
            f"${BACKEND_ENV}={os.environ[BACKEND_ENV]!r} unknown; valid: {', '.join(BACKENDS)}"
        )
    return value


def _numba_available() -> tuple[bool, str]:
    try:
        from . import kernel  # noqa: F401  # lazy: numba
    except ImportError as exc:  # numba missing or broken
        return False, f"numba does not import ({exc})"
    return True, ""


def _numba_threads() -> int:
    from . import kernel  # lazy: numba

    return kernel.max_threads()
