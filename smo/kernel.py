r"""Compiled (numba) backend of :func:`smo.observe`: the lane driver, observer and metrics
in one pass.

The laws themselves are not here: every observer step and force and every per-sample
metric is a function of :mod:`smo.laws`, the one source the NumPy backend runs too. This
module binds them to lanes (which parameter row goes where), inlines them into one
compiled driver and hands blocks of lanes to threads. The NumPy path computes the same
numbers (histories bit for bit, tested in ``tests/test_kernel.py``).

Layout
------
One generic lane driver, :func:`_drive`, walks blocks of lanes through time once. A
*block* is up to :data:`BLOCK` settings of one wheel, so the per-sample inputs and the
truth are scalars for the whole block and the inner loop over its lanes is a contiguous,
branch-free loop that LLVM vectorises (packed ``vsqrtpd`` / ``vdivpd``). Per lane the
driver carries the observer state (three floats; four for a core with an adapted gain,
:attr:`smo.compiled.Core.states`, a compile-time constant, so the row costs the other
cores nothing) and the streaming metrics (the
low-pass biquad of the force error, the last out-of-band sample, the convergence,
recovery and divergence samples, the sums of squares), all updated by the laws of
:mod:`smo.laws`; :meth:`smo.streaming.StreamingMetrics.finalize` turns them into the
metrics, as on the NumPy path.

Each registered estimator (:mod:`smo.registry`) contributes the binding of its laws,
``step(p, w, b, s0, s1, s2, s3, mdy, dtf)`` and ``force(p, w, b, s2)``, the same
functions the NumPy path runs, compiled by :mod:`smo.compiled` (a
:class:`~smo.compiled.Core` in :data:`CORES`) and picked at compile time by the type of
the packed parameters (a namedtuple per parameter dataclass), so the driver is compiled,
and cached on disk, once per core, the first time that core runs. An estimator with an
adapted gain (four states) has it carried in its own row and recorded as ``hist[3]``.
To add one: docs/architecture.md, "How to add an estimator".

Disk cache: numba tracks this file only, so :mod:`smo.numba_cache` keys the driver's
cache entries by a hash of :mod:`smo.laws`, :mod:`smo.compiled`, :mod:`smo.registry`
and the modules of the bindings too (:data:`LAW_SOURCES`), and locks their loads and
saves across processes (the background compile of :mod:`smo.warmup` and a caller's own can overlap).

Threads: the driver is compiled ``nogil`` and :func:`run` hands blocks to Python threads
(one per core by default, a shared counter: a thread slowed by other load takes fewer
blocks). Not ``prange``: a ``parallel=True`` driver costs ~1.5 s more to compile per
core and numba's threading layer to start, for the same speed on the shared machine.

Types: :func:`run` hands every array over C-contiguous and writeable (a read-only ``U``
at B = 1 or a strided angle array would each be another numba type, i.e. another
compilation of the whole driver), so there is one signature per core (:func:`signature`).

No ``fastmath``: IEEE semantics and the laws' operation order, so the observer states
equal the NumPy path's bit for bit (the metric sums are added in another order).

Wide vectors: on CPUs with AVX-512, LLVM prefers 256-bit vectors; ``SMO_TUNE_WIDE_VECTORS=1``
(:data:`WIDE_VECTORS_ENV`) lets it use 512 bits, by setting ``numba.config.CPU_FEATURES``
when this module is imported (a process-wide numba setting, hence opt-in; ignored when
``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` are set; numba's cache is keyed by the
feature string, so it stays consistent).

Diverged lanes: from the first sample that fails the divergence test the lane's state is
held at zero (the NumPy path zeroes its gains and state at the end of the chunk); its
metrics are discarded by :meth:`smo.streaming.StreamingMetrics.finalize` as on the NumPy
path, and its neighbours are untouched (lanes never interact).

Compile time: about 2.5-4 s per core cold (the first also starts numba, ~1 s) and 0.4 s
for the first call of a process with a warm cache (``benchmarks/bench_observe.py``).
"""

from __future__ import annotations

import concurrent.futures
import itertools
import os
import sys
from typing import Any

import numba
import numpy as np
from numba import njit

from . import compiled, laws, numba_cache, registry
from .compiled import CORES, Core, _force, _states, _step, pack, plain, register

__all__ = [
    "CORES",
    "Core",
    "register",
    "run",
    "ready",
    "signature",
    "pack",
    "max_threads",
    "BLOCK",
    "WIDE_VECTORS_ENV",
]

#: settings per block (one wheel): the block's lane state stays in the L1 cache
BLOCK = 128
#: environment variable: ``1`` lets LLVM use 512-bit vectors (module docstring)
WIDE_VECTORS_ENV = "SMO_TUNE_WIDE_VECTORS"


def _prefer_wide_vectors() -> bool:
    """Apply ``$SMO_TUNE_WIDE_VECTORS=1`` (module docstring); returns whether set."""
    if os.environ.get(WIDE_VECTORS_ENV, "").strip() != "1":
        return False
    config: Any = numba.config  # attributes set from the environment at import
    if config.CPU_FEATURES is not None or config.CPU_NAME is not None:
        return False
    import llvmlite.binding as llvm  # lazy: numba

    features = llvm.get_host_cpu_features()
    if not features.get("avx512f"):
        return False
    config.CPU_FEATURES = features.flatten() + ",-prefer-256-bit"
    return True


WIDE_VECTORS = _prefer_wide_vectors()


def _arg_types() -> tuple[Any, ...]:
    """numba types of :func:`_drive`'s arguments after ``p``, as :func:`run` passes them."""
    f8, i8 = numba.types.float64, numba.types.int64

    def arr(dtype: Any, ndim: int) -> Any:
        return numba.types.Array(dtype, ndim, "C")

    arrays: list[tuple[Any, int]] = [(f8, 3), (f8, 3), (f8, 2), (f8, 2), (i8, 1), (f8, 1)]
    arrays += [(i8, 1), (i8, 2), (f8, 4), (f8, 3), (i8, 3), (i8, 3)]
    return tuple(arr(d, n) for d, n in arrays) + (i8, i8)


def signature(p: Any) -> tuple[Any, ...]:
    """The numba signature :func:`run` calls the driver with for parameters ``p``."""
    return (numba.typeof(pack(p)),) + _arg_types()


def ready(p: Any) -> bool:
    """Whether the driver for ``p``'s core runs without compiling: compiled in this
    process, or in numba's disk cache for this source and CPU
    (:func:`smo.numba_cache.ready`). For :mod:`smo.warmup`; ``backend="auto"`` does not
    ask."""
    return numba_cache.ready(_drive, signature(p))


# -- the lane driver -----------------------------------------------------------------


# rows of a block's lane state (one flat array, row-major, BLOCK lanes per row: constant
# offsets let LLVM prove the rows independent and vectorise the lane loop)
(_E, _X2, _X3, _EX1, _EX2, _EY1, _EY2, _OSQ, _SE, _ST, _SQ, _WE, _WT, _LB, _CONV, _DIV, _RC) = (
    range(17)
)
_ROWS = 17
#: the adapted gain's row (4-state cores only), after all the others
_G = _ROWS


@njit(nogil=True, cache=True)
def _drive(
    p, x0, sig, y, wc, ints, lp, ev, rec, hist, accf, acci, recov, lo, hi
):  # pragma: no cover
    """Walk the lanes of blocks ``lo .. hi - 1`` through time once: observer, histories,
    streaming metrics. Blocks are numbered wheel-major: block ``i`` holds settings
    ``(i % nblk) * BLOCK ..`` of wheel ``i // nblk`` (``nblk`` blocks per wheel). Runs
    without the GIL: :func:`run` gives blocks to threads.

    Parameters
    ----------
    p : packed parameters (namedtuple of a :class:`Core`)
    x0 : (3 or 4, 4, B) start state ``[e, omega_hat, force state(, adapted gain)]``
    sig : (4, 6, N) per wheel ``[-dy_k, dt f_hat_k, Fx_k, omega_k, quiet_k, Fqs_k]``
        (inputs 0 at N-1; ``quiet_k`` 1.0 on the truth's quiet samples, :mod:`smo.quiet`;
        ``Fqs_k`` the force fed forward: the torque-only estimate in the feedforward form,
        0 in the plain; the force estimate is ``Fqs_k + force(state)``)
    y : (N, 4) measured angle (for ``phi_hat`` of recorded lanes)
    wc : (4, 3) per wheel ``[band, force_bound, omega_bound]``
    ints : (2,) ``[H, k_window]``: hold [samples], first sample of the scoring window
    lp : (5,) low-pass ``[b0, b1, b2, a1, a2] / a0`` (direct form I)
    ev : (n_ev,) kept event samples, increasing
    rec : (M, 3) recorded lanes ``(wheel, setting, slot)``; hist : (3 or 4, N, R, 4) out
        ``[fx_hat, omega_hat, phi_hat(, gain)]`` at ``[:, k, slot, wheel]``
    accf : (6, 4, B) out: sums ``[e^2, et^2]`` from the streak start (from ``t_conv``
        once converged), ``[e^2, et^2]`` from ``k_window``, ``(omega_hat - omega)^2``,
        and ``et^2`` on quiet samples from the streak start (from ``t_conv``)
    acci : (3, 4, B) out ``[conv, div_idx, last out-of-band sample]`` (-1: none)
    recov : (n_ev, 4, B) out: recovery sample of each event (-1: not recovered)
    lo, hi : first and past-the-last block
    """
    B = x0.shape[2]
    nblk = (B + BLOCK - 1) // BLOCK
    for blk in range(lo, hi):
        w = blk // nblk
        b0 = (blk % nblk) * BLOCK
        n = min(BLOCK, B - b0)
        _block(p, x0, sig, y, wc, ints, lp, ev, rec, hist, accf, acci, recov, w, b0, n)


@njit(nogil=True, cache=True, error_model="numpy")
def _block(
    p, x0, sig, y, wc, ints, lp, ev, rec, hist, accf, acci, recov, w, b0, n
):  # pragma: no cover
    """One block: settings ``b0 .. b0 + n - 1`` of wheel ``w`` (see :func:`_drive`); per
    sample and lane the laws of :mod:`smo.laws` (metrics, then the observer step; a
    diverged lane is held at zero). Sample indices are carried as float64 (exact below
    2**53) so that the lane loop is one type."""
    N = sig.shape[2]
    M = rec.shape[0]
    NB = BLOCK
    b0 = max(b0, 0)  # lets LLVM drop the negative-index wrap-around: contiguous loads
    w = max(w, 0)
    n_ev = ev.shape[0]
    lc = (lp[2], -lp[4], lp[1], -lp[3], lp[0])  # (b2, -a2, b1, -a1, b0) / a0
    band, fb, ob = wc[w, 0], wc[w, 1], wc[w, 2]
    Hf = float(ints[0])
    k_win = ints[1]
    Z = np.zeros((_ROWS + 1) * NB)
    has_g = _states(p) == 4  # a compile-time constant: the other cores skip row _G
    for j in range(n):
        Z[_E * NB + j] = x0[0, w, b0 + j]
        Z[_X2 * NB + j] = x0[1, w, b0 + j]
        Z[_X3 * NB + j] = x0[2, w, b0 + j]
        if has_g:
            Z[_G * NB + j] = x0[3, w, b0 + j]
        Z[_LB * NB + j] = -1.0
        Z[_CONV * NB + j] = -1.0
        Z[_DIV * NB + j] = -1.0
        Z[_RC * NB + j] = -1.0
    # recorded lanes of this block: (slot r, lane j)
    rr = np.empty(M, dtype=np.int64)
    rj = np.empty(M, dtype=np.int64)
    nr = 0
    for i in range(M):
        if rec[i, 0] == w and b0 <= rec[i, 1] < b0 + n:
            rr[nr] = rec[i, 2]
            rj[nr] = rec[i, 1] - b0
            nr += 1
    ie = -1  # current event
    k_next = ev[0] if n_ev else N
    kif = -1.0  # current event's sample (before the first: recoveries are discarded)
    for k in range(N):
        if k == k_next:  # a new event: close the previous one's recovery search
            if ie >= 0:
                for j in range(n):
                    recov[ie, w, b0 + j] = np.int64(Z[_RC * NB + j])
            for j in range(n):
                Z[_RC * NB + j] = -1.0
            ie += 1
            kif = float(ev[ie])
            k_next = ev[ie + 1] if ie + 1 < n_ev else N
        mdy = sig[w, 0, k]
        dtf = sig[w, 1, k]
        fx = sig[w, 2, k]
        om = sig[w, 3, k]
        qk = sig[w, 4, k]
        fq = sig[w, 5, k]
        kf = float(k)
        win = k >= k_win
        for i in range(nr):
            j = rj[i]
            hist[0, k, rr[i], w] = laws.fed_forward(fq, _force(p, w, b0 + j, Z[_X3 * NB + j]))
            hist[1, k, rr[i], w] = Z[_X2 * NB + j]
            hist[2, k, rr[i], w] = laws.angle(Z[_E * NB + j], y[k, w])
            if has_g:
                hist[3, k, rr[i], w] = Z[_G * NB + j]
        for j in range(n):
            b = b0 + j
            e = Z[_E * NB + j]
            x2 = Z[_X2 * NB + j]
            x3 = Z[_X3 * NB + j]
            lb = Z[_LB * NB + j]
            # metrics of sample k
            ef = laws.force_error(laws.fed_forward(fq, _force(p, w, b, x3)), fx)
            d = laws.rate_error(x2, om)
            div = laws.diverged_at(kf, laws.within_bounds(ef, d, fb, ob), Z[_DIV * NB + j])
            eb = laws.lowpass(
                (Z[_EX2 * NB + j], Z[_EY2 * NB + j], Z[_EX1 * NB + j], Z[_EY1 * NB + j], ef), lc
            )
            et = laws.fast_part(ef, eb)
            bad = laws.out_of_band(eb, band)
            lb = laws.last_bad(bad, kf, lb)
            eq = laws.quiet_part(qk, et)
            conv, se, st, sq = laws.startup(
                kf, lb, bad, Z[_CONV * NB + j], Z[_SE * NB + j], Z[_ST * NB + j],
                Z[_SQ * NB + j], ef, et, eq, Hf,
            )  # fmt: skip
            # observer step; a diverged lane is held at zero
            g = Z[_G * NB + j] if has_g else 0.0
            e, x2, x3, g = _step(p, w, b, e, x2, x3, g, mdy, dtf)
            alive = div < 0.0
            Z[_E * NB + j] = laws.select(alive, e, 0.0)
            Z[_X2 * NB + j] = laws.select(alive, x2, 0.0)
            Z[_X3 * NB + j] = laws.select(alive, x3, 0.0)
            if has_g:
                Z[_G * NB + j] = laws.select(alive, g, 0.0)
            Z[_EX2 * NB + j] = Z[_EX1 * NB + j]
            Z[_EX1 * NB + j] = ef
            Z[_EY2 * NB + j] = Z[_EY1 * NB + j]
            Z[_EY1 * NB + j] = eb
            Z[_OSQ * NB + j] = laws.add_square(Z[_OSQ * NB + j], d)
            Z[_SE * NB + j] = se
            Z[_ST * NB + j] = st
            Z[_SQ * NB + j] = sq
            Z[_WE * NB + j] = laws.window_sum(win, Z[_WE * NB + j], ef)
            Z[_WT * NB + j] = laws.window_sum(win, Z[_WT * NB + j], et)
            Z[_LB * NB + j] = lb
            Z[_CONV * NB + j] = conv
            Z[_DIV * NB + j] = div
            Z[_RC * NB + j] = laws.recovery(kf, lb, kif, Z[_RC * NB + j], Hf)
    if ie >= 0:
        for j in range(n):
            recov[ie, w, b0 + j] = np.int64(Z[_RC * NB + j])
    for j in range(n):
        b = b0 + j
        accf[0, w, b] = Z[_SE * NB + j]
        accf[1, w, b] = Z[_ST * NB + j]
        accf[2, w, b] = Z[_WE * NB + j]
        accf[3, w, b] = Z[_WT * NB + j]
        accf[4, w, b] = Z[_OSQ * NB + j]
        accf[5, w, b] = Z[_SQ * NB + j]
        acci[0, w, b] = np.int64(Z[_CONV * NB + j])
        acci[1, w, b] = np.int64(Z[_DIV * NB + j])
        acci[2, w, b] = np.int64(Z[_LB * NB + j])


# -- the disk cache: keyed by the laws' source, locked across processes ---------------


def _sources() -> tuple[str, ...]:
    """The laws, their twins, the registry and every module that holds a binding."""
    mods = [laws, compiled, registry]
    mods += [sys.modules[f.__module__] for e in registry.BINDINGS for f in (e.step, e.force)]
    return tuple(dict.fromkeys(str(m.__file__) for m in mods))


#: the driver's cache keys include a hash of these sources (numba tracks this file only)
LAW_SOURCES: tuple[str, ...] = _sources()
CACHE_KEYED = all(numba_cache.key_by_sources(d, LAW_SOURCES) for d in (_drive, _block))
CACHE_LOCKED = all(numba_cache.lock(d, folder_of=_drive) for d in (_drive, _block))


# -- Python side ---------------------------------------------------------------------


def n_blocks(B: int) -> int:
    """Blocks per wheel for ``B`` settings (as :func:`_drive` counts them)."""
    return (B + BLOCK - 1) // BLOCK


def max_threads() -> int:
    """Threads numba may use (``NUMBA_NUM_THREADS``, default: the CPU count)."""
    return int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


def run(
    p: Any,
    x0: np.ndarray,
    sig: np.ndarray,
    y: np.ndarray,
    wc: np.ndarray,
    ints: np.ndarray,
    lp: np.ndarray,
    ev: np.ndarray,
    rec: np.ndarray,
    hist: np.ndarray,
    *,
    threads: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the compiled driver for parameters ``p`` (a registered dataclass); the
    arguments as :func:`_drive` documents them.

    Returns
    -------
    accf : ndarray, shape (6, 4, B)
        Sums ``[e^2, et^2]`` from ``t_conv`` (from the streak start if not converged),
        ``[e^2, et^2]`` from the window start, ``(omega_hat - omega)^2``, and ``et^2`` on
        the truth's quiet samples from ``t_conv``.
    acci : ndarray, shape (3, 4, B)
        ``[conv, div_idx, last out-of-band sample]`` (-1: none).
    recov : ndarray, shape (n_events, 4, B)
        Recovery sample per event (-1: not recovered).
    """
    B = x0.shape[2]
    if hist.dtype != np.float64 or not (hist.flags.c_contiguous and hist.flags.writeable):
        raise ValueError("hist must be a writeable C-contiguous float64 array")
    accf = np.empty((6, 4, B))
    acci = np.empty((3, 4, B), dtype=np.int64)
    recov = np.full((ev.shape[0], 4, B), -1, dtype=np.int64)
    inputs = [plain(a, np.float64) for a in (x0, sig, y, wc)]
    inputs += [plain(ints, np.int64), plain(lp, np.float64)]
    inputs += [plain(ev, np.int64), plain(rec, np.int64)]
    args = (pack(p), *inputs, hist, accf, acci, recov)
    total = 4 * n_blocks(B)
    nt = min(int(threads) if threads is not None else max_threads(), total)
    drive: Any = _drive
    if nt <= 1:
        drive(*args, 0, total)
        return accf, acci, recov
    drive(*args, 0, 0)  # no block: compiles or loads the driver here, not in a worker
    # dynamic schedule: each thread takes the next block (a dispatch costs ~2 us, a block
    # of 128 lanes x 1e4 samples ~2 ms), so a thread slowed by other load takes fewer
    nxt = itertools.count()

    def work() -> None:
        while (i := next(nxt)) < total:
            drive(*args, i, i + 1)

    futures = [_pool().submit(work) for _ in range(nt - 1)]
    work()
    for f in futures:
        f.result()
    return accf, acci, recov


_POOL: concurrent.futures.ThreadPoolExecutor | None = None


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    """The worker threads of :func:`run` (created on first use, :func:`max_threads` - 1)."""
    global _POOL
    if _POOL is None:
        _POOL = concurrent.futures.ThreadPoolExecutor(
            max(1, max_threads() - 1), thread_name_prefix="smo-kernel"
        )
    return _POOL
