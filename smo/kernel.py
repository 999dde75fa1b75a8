r"""Compiled (numba) backend of :func:`smo.observe`: observer and metrics in one pass.

The NumPy path (:mod:`smo.fosmo`, :mod:`smo.sosmo`, :mod:`smo.metrics`) is the readable
reference; this module computes the same numbers (equal up to rounding, tested in
``tests/test_kernel.py``) without leaving the registers between the observer step and
the streaming metrics.

Layout
------
One generic lane driver, :func:`_drive`, walks blocks of lanes through time once. A
*block* is up to :data:`BLOCK` settings of one wheel, so the per-sample inputs and the truth
are scalars for the whole block and the inner loop over its lanes is a contiguous,
branch-free loop that LLVM vectorises. Per lane the driver carries the observer state
(three floats) and every streaming v2 metric of :mod:`smo.metrics`: the low-pass biquad
of the force error (the error split), the last out-of-band sample (which starts the
streaks of ``t_conv`` and of the current event's recovery), the convergence and
recovery samples, the sums of squares of the error and of its fast part (from the
streak start / ``t_conv``, and from ``window_start``), of the spin-rate error, and the
divergence sample. :meth:`smo.streaming.StreamingMetrics.finalize` turns them into the
metrics, as on the NumPy path.

Each observer contributes only what differs, as compiled functions inlined into the
driver: ``step`` (one step of its scheme, the operation order of its NumPy module's
docstring, so the histories agree bit for bit) and ``force`` (force estimate from the
state). Cores: FOSMO and SOSMO (forward Euler), their implicit schemes
(:mod:`smo.fosmo_implicit`, :mod:`smo.sosmo_implicit`) and the steady-state Kalman
predictor (:mod:`smo.kalman`). They are picked at compile time by the type of the packed
parameters (a namedtuple per parameter dataclass, :data:`CORES`), so the driver is
compiled, and cached on disk, once per core, the first time that core runs. To add a
core: write its ``step``/``force`` here (numba's cache tracks this file only) and add one
:func:`register` line.

Processes: numba writes each cache file atomically (a temporary file, then ``os.replace``),
but adding an entry re-reads and rewrites the function's index
(``numba.core.caching.IndexDataCacheFile.save``), a new entry takes the first free
data-file number, and the index is written before the data: two processes saving
*different* cores at once could lose an entry or write both into one data file (one
index key would then load the other core's code), and a reader could see an entry whose
data is not written yet. So every cache save and load of :func:`_drive` and
:func:`_block` holds an exclusive lock on ``smo-kernel.lock`` in the cache folder
(:func:`_cache_lock`, milliseconds: the compile itself runs outside it). The background
compile of :mod:`smo.warmup` and a caller's own compile or load can then overlap safely;
two processes compiling the same core both save the same entry.

Threads: the driver is compiled ``nogil`` and :func:`run` hands blocks to Python threads
(one per core by default, a shared counter: a thread slowed by other load takes fewer
blocks). Not ``prange``: a ``parallel=True`` driver costs ~1.5 s more to compile per
core (measured, CPU time: 3.3 against 4.9 s) and numba's threading layer to start, for
the same speed (2 threads vs 1 on the shared 2-core machine: 1.36-1.61x against
1.19-1.33x with prange, same run).

Types: :func:`run` hands every array over C-contiguous and writeable (a read-only ``U``
at B = 1 or a strided angle array would each be another numba type, i.e. another
compilation of the whole driver), so there is one signature per core
(:func:`signature`), and :func:`ready` can tell from numba's cache index whether a call
would compile.

No ``fastmath``: IEEE semantics and the NumPy path's operation order, so results match
it to rounding (the observer states bit for bit; the metric sums in another order).
The sign is :func:`math.copysign`, i.e. the IEEE sign bit as in the NumPy path.

Diverged lanes: from the first sample that fails the divergence test, the lane's state
is held at zero (the NumPy path zeroes its gains and state at the end of the chunk);
its metrics are discarded by :meth:`smo.streaming.StreamingMetrics.finalize` as on the
NumPy path, and its neighbours are untouched (lanes never interact).

Compile time: measured on the shared 2-core machine (``benchmarks/bench_observe.py``
prints it), about 2.5-4 s per core cold (the first also starts numba, ~1 s) and 0.4 s
for the first call of a process with a warm cache (numba's start-up), then nothing.
``observe(backend="auto")`` therefore runs NumPy for a cold core until the work would
pay for compiling it (:data:`smo.observe.AUTO_COMPILE_AFTER`).
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import itertools
import math
import os
import threading
from collections.abc import Iterator
from typing import Any

import numba
import numpy as np
from numba import njit
from numba.extending import overload

from .fosmo import FOSMOParams
from .fosmo_implicit import FOSMOImplicitParams
from .kalman import KalmanParams
from .sosmo import SOSMOParams
from .sosmo_implicit import SOSMOImplicitParams

__all__ = ["CORES", "Core", "register", "run", "ready", "signature", "pack", "max_threads", "BLOCK"]

#: settings per block (one wheel): the block's lane state stays in the L1 cache
BLOCK = 128


def _prefer_wide_vectors() -> bool:
    """Let LLVM use 512-bit vectors on CPUs with AVX-512 (it prefers 256 by default there).

    A code-generation tuning only (IEEE semantics are unchanged); applied through
    ``numba.config.CPU_FEATURES`` before the first compilation, and only when the user
    has not chosen ``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` himself. numba's on-disk
    cache is keyed by the feature string, so it stays consistent. Returns whether set.
    """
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

# -- observer cores ------------------------------------------------------------------


@njit(inline="always")
def _fosmo_step(p, w, b, e, x2, q, mdy, dtf):  # pragma: no cover - compiled
    """FOSMO forward-Euler step, the op order of :mod:`smo.fosmo`."""
    c1 = math.copysign(p.A[0, w, b], e)
    c2 = math.copysign(p.A[1, w, b], e)
    c3 = math.copysign(p.A[2, w, b], e)
    return ((e - c1) + p.K[0, w, b] * x2) + mdy, ((x2 - c2) + p.K[1, w, b] * q) + dtf, q - c3


@njit(inline="always")
def _fosmo_force(p, w, b, q):  # pragma: no cover - compiled
    """``x3_hat = q sigma``."""
    return q * p.sigma[w, b]


@njit(inline="always")
def _sosmo_step(p, w, b, e, x2, zf, mdy, dtf):  # pragma: no cover - compiled
    """SOSMO forward-Euler step with the exact low-pass, the op order of :mod:`smo.sosmo`."""
    c1 = math.copysign(p.b_alpha[w, b] * math.sqrt(abs(e)), e)
    cb = math.copysign(p.Bbt[0, w, b], e)
    ct = math.copysign(p.Bbt[1, w, b], e)
    return ((e - c1) + x2 * p.dt) + mdy, (x2 - cb) + dtf, p.M[2, w, b] * zf - ct


@njit(inline="always")
def _sosmo_force(p, w, b, zf):  # pragma: no cover - compiled
    """``F_hat = z2_bar / U`` (eq. 32)."""
    return zf / p.U[w, b]


@njit(inline="always")
def _fosmo_implicit_step(p, w, b, e, x2, q, mdy, dtf):  # pragma: no cover - compiled
    """FOSMO step with the implicit sign (a projection), the op order of
    :mod:`smo.fosmo_implicit`. The clamp is written so that a NaN ``v`` stays NaN, as
    ``np.maximum`` / ``np.minimum`` do."""
    a1 = p.A[0, w, b]
    nb = p.neg_a1[w, b]
    v = (e + p.K[0, w, b] * x2) + mdy
    pr = nb if v < nb else v
    pr = a1 if pr > a1 else pr
    sg = pr / a1
    return v - pr, ((x2 - p.A[1, w, b] * sg) + p.K[1, w, b] * q) + dtf, q - p.A[2, w, b] * sg


@njit(inline="always")
def _sosmo_implicit_step(p, w, b, e, x2, zf, mdy, dtf):  # pragma: no cover - compiled
    """Implicit super-twisting step (projection and the root without cancellation), the
    op order of :mod:`smo.sosmo_implicit`, with one division instead of two.

    Of ``s = p / c`` and ``rho = 2|u| / (b_alpha + sqrt(...))`` a lane needs one: on the
    sliding set (``u = v - p = +0``) ``rho = +0 / (b_alpha + b_alpha) = +0`` (NaN only
    if ``b_alpha = 0``), off it ``p = +-c`` exactly and ``s = +-1``
    (``copysign(1, p) + (p - p)``, NaN for a NaN ``p``). So the lane divides once, the
    quotient it needs; every value equals the NumPy path's bit for bit. (The divider is
    the bottleneck: ~1.2 ns per float64 division on the reference machine.)"""
    c = p.c[w, b]
    nc = p.neg_c[w, b]
    ba = p.b_alpha[w, b]
    wv = x2 + dtf
    v = (e + wv * p.dt) + mdy
    pr = nc if v < nc else v
    pr = c if pr > c else pr
    u = v - pr
    m = abs(u)
    root = math.sqrt(p.b_alpha2[w, b] + m * 4.0)
    sliding = u == 0.0
    q = (pr if sliding else m + m) / (c if sliding else ba + root)
    sg = q if sliding else math.copysign(1.0, pr) + (pr - pr)
    rho = (0.0 if ba > 0.0 else math.nan) if sliding else q
    return (
        math.copysign(rho * rho, u),
        wv - p.Bbt[0, w, b] * sg,
        p.a[w, b] * zf - p.Bbt[1, w, b] * sg,
    )


@njit(inline="always")
def _sosmo_implicit_force(p, w, b, zf):  # pragma: no cover - compiled
    """``F_hat = z2_bar / U`` (eq. 32)."""
    return zf / p.U[w, b]


@njit(inline="always")
def _kalman_step(p, w, b, e, x2, fx, mdy, dtf):  # pragma: no cover - compiled
    """Steady-state Kalman predictor step, the op order of :mod:`smo.kalman`."""
    return (
        ((e - p.L[0, w, b] * e) + p.Kc[0, w, b] * x2) + mdy,
        ((x2 - p.L[1, w, b] * e) + p.Kc[1, w, b] * fx) + dtf,
        fx - p.L[2, w, b] * e,
    )


@njit(inline="always")
def _kalman_force(p, w, b, fx):  # pragma: no cover - compiled
    """The force state itself."""
    return fx


@dataclasses.dataclass(frozen=True)
class Core:
    """One observer's compiled pieces.

    Attributes
    ----------
    params : type
        The NumPy path's parameter dataclass (e.g. :class:`smo.fosmo.FOSMOParams`).
    packed : type
        Namedtuple with the dataclass's fields: the numba argument type that selects
        this core's ``step`` and ``force`` at compile time.
    step : numba dispatcher
        ``step(p, w, b, s0, s1, s2, mdy, dtf) -> (s0, s1, s2)``: state at ``t_k`` to
        ``t_{k+1}`` of lane ``(w, b)``; ``s0 = e``, ``s1 = omega_hat``.
    force : numba dispatcher
        ``force(p, w, b, s2) -> F_hat`` [N].
    """

    params: type
    packed: Any
    step: Any
    force: Any

    def pack(self, p: Any) -> Any:
        """The parameter dataclass as this core's namedtuple: arrays shared when C-contiguous
        and writeable, else copied so (a read-only broadcast view, e.g. ``U`` at B = 1,
        would be another numba type: a second compilation of the whole driver)."""
        return self.packed(*(_plain(getattr(p, f)) for f in self.packed._fields))


def _plain(v: Any, dtype: Any = None) -> Any:
    """A C-contiguous writeable array (no copy when it is one), or a float: one numba type
    per argument, so one compilation per core (a read-only or strided view would be
    another type, hence another compilation of the whole driver)."""
    if isinstance(v, np.ndarray):
        return np.require(v, dtype=dtype, requirements=("C", "W"))
    return float(v)


def pack(p: Any) -> Any:
    """``p`` (a registered parameter dataclass) as its core's namedtuple."""
    return CORES[type(p)].pack(p)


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
    process, or in numba's on-disk cache for this source and CPU (then the first call
    only loads it, ~0.5 s with numba's start-up).

    The cache is probed through numba's index file (``Cache._index_key`` and
    ``_cache_file._load_index``, internals of numba 0.61-0.6x); if they change, this
    says False and ``backend="auto"`` only compiles later than it could.
    """
    sig = signature(p)
    drive: Any = _drive
    if sig in drive.overloads:
        return True
    try:
        cache = drive._cache
        key = cache._index_key(sig, drive.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - numba internals moved: treat as not cached
        return False


#: compiled cores by parameter dataclass
CORES: dict[type, Core] = {}
_BY_PACKED: dict[type, Core] = {}


def register(params: type, step: Any, force: Any) -> Core:
    """Add an observer core: its parameter dataclass and its compiled step and force."""
    fields = [f.name for f in dataclasses.fields(params)]
    packed = collections.namedtuple(params.__name__ + "Packed", fields)  # type: ignore[misc]
    packed.__module__ = __name__
    globals()[packed.__name__] = packed  # importable by name: numba's cache pickles it
    core = Core(params, packed, step, force)
    CORES[params] = core
    _BY_PACKED[packed] = core
    return core


register(FOSMOParams, _fosmo_step, _fosmo_force)
register(SOSMOParams, _sosmo_step, _sosmo_force)
register(FOSMOImplicitParams, _fosmo_implicit_step, _fosmo_force)
register(SOSMOImplicitParams, _sosmo_implicit_step, _sosmo_implicit_force)
register(KalmanParams, _kalman_step, _kalman_force)


def _step(p, w, b, s0, s1, s2, mdy, dtf):  # pragma: no cover - replaced when compiled
    raise NotImplementedError


def _force(p, w, b, s2):  # pragma: no cover - replaced when compiled
    raise NotImplementedError


@overload(_step, inline="always")
def _ov_step(p, w, b, s0, s1, s2, mdy, dtf):
    step = _BY_PACKED[p.instance_class].step
    return lambda p, w, b, s0, s1, s2, mdy, dtf: step(p, w, b, s0, s1, s2, mdy, dtf)


@overload(_force, inline="always")
def _ov_force(p, w, b, s2):
    force = _BY_PACKED[p.instance_class].force
    return lambda p, w, b, s2: force(p, w, b, s2)


# -- the lane driver -----------------------------------------------------------------


# rows of a block's lane state (one flat array, row-major, BLOCK lanes per row: constant
# offsets let LLVM prove the rows independent and vectorise the lane loop)
(_E, _X2, _X3, _EX1, _EX2, _EY1, _EY2, _OSQ, _SE, _ST, _WE, _WT, _LB, _CONV, _DIV, _RC) = range(16)
_ROWS = 16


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
    x0 : (3, 4, B) start state ``[e, omega_hat, force state]``
    sig : (4, 4, N) per wheel ``[-dy_k, dt f_hat_k, Fx_k, omega_k]`` (inputs 0 at N-1)
    y : (N, 4) measured angle (for ``phi_hat`` of recorded lanes)
    wc : (4, 3) per wheel ``[band, force_bound^2, omega_bound]``
    ints : (2,) ``[H, k_window]``: hold [samples], first sample of the scoring window
    lp : (5,) low-pass ``[b0, b1, b2, a1, a2] / a0`` (direct form I)
    ev : (n_ev,) kept event samples, increasing
    rec : (M, 3) recorded lanes ``(wheel, setting, slot)``; hist : (3, N, R, 4) out
        ``[fx_hat, omega_hat, phi_hat]`` at ``[:, k, slot, wheel]``
    accf : (5, 4, B) out: sums ``[e^2, et^2]`` from the streak start (from ``t_conv``
        once converged), ``[e^2, et^2]`` from ``k_window``, and ``(omega_hat - omega)^2``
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
    """One block: settings ``b0 .. b0 + n - 1`` of wheel ``w`` (see :func:`_drive`).

    Per sample, for every lane (the definitions of :mod:`smo.metrics`):

    * ``e = F_hat - F``, ``ebar = LP(e)``, ``et = e - ebar``; out of band: ``|ebar| > band``;
      ``lb`` = last out-of-band sample;
    * start-up: while not converged, a streak starts at ``lb + 1``; it holds at
      ``k = lb + 1 + H`` in band, then ``conv = lb + 1``. The sums of ``e^2``, ``et^2``
      restart at each out-of-band sample until then and run on to the end after;
    * event ``i`` (``ev[i] <= k < ev[i+1]``): its streak starts at ``max(lb + 1, ev[i])``
      and recovers the first time it holds; not recovered by ``ev[i+1]``: ``-1``;
    * divergence: the NumPy path's test; the lane is then held at zero.

    Sample indices are carried as float64 (exact below 2**53) so that the lane loop is
    one type.
    """
    N = sig.shape[2]
    M = rec.shape[0]
    NB = BLOCK
    b0 = max(b0, 0)  # lets LLVM drop the negative-index wrap-around: contiguous loads
    w = max(w, 0)
    n_ev = ev.shape[0]
    c0, c1, c2, na1, na2 = lp[0], lp[1], lp[2], -lp[3], -lp[4]
    band, fb2, ob = wc[w, 0], wc[w, 1], wc[w, 2]
    Hf = float(ints[0])
    k_win = ints[1]
    Z = np.zeros(_ROWS * NB)
    for j in range(n):
        Z[_E * NB + j] = x0[0, w, b0 + j]
        Z[_X2 * NB + j] = x0[1, w, b0 + j]
        Z[_X3 * NB + j] = x0[2, w, b0 + j]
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
    kif = 0.0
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
        has_ev = ie >= 0
        mdy = sig[w, 0, k]
        dtf = sig[w, 1, k]
        fx = sig[w, 2, k]
        om = sig[w, 3, k]
        kf = float(k)
        win = k >= k_win
        for i in range(nr):
            j = rj[i]
            hist[0, k, rr[i], w] = _force(p, w, b0 + j, Z[_X3 * NB + j])
            hist[1, k, rr[i], w] = Z[_X2 * NB + j]
            hist[2, k, rr[i], w] = Z[_E * NB + j] + y[k, w]
        for j in range(n):
            b = b0 + j
            e = Z[_E * NB + j]
            x2 = Z[_X2 * NB + j]
            x3 = Z[_X3 * NB + j]
            ex1 = Z[_EX1 * NB + j]
            ex2 = Z[_EX2 * NB + j]
            ey1 = Z[_EY1 * NB + j]
            ey2 = Z[_EY2 * NB + j]
            osq = Z[_OSQ * NB + j]
            se = Z[_SE * NB + j]
            st = Z[_ST * NB + j]
            we = Z[_WE * NB + j]
            wt = Z[_WT * NB + j]
            lb = Z[_LB * NB + j]
            conv = Z[_CONV * NB + j]
            div = Z[_DIV * NB + j]
            rc = Z[_RC * NB + j]
            fxh = _force(p, w, b, x3)
            d = x2 - om
            ef = fxh - fx
            ef2 = ef * ef
            # divergence: non-finite or beyond the bounds (the NumPy path's test)
            ok = (ef2 <= fb2) & (abs(d) <= ob)
            alive = div < 0.0
            div = kf if alive & (not ok) else div
            alive = alive & ok
            osq += d * d
            # error split: ebar = LP(e) (direct form I, rows x_-2, y_-2, x_-1, y_-1, x_0)
            eb = (((c2 * ex2 + na2 * ey2) + c1 * ex1) + na1 * ey1) + c0 * ef
            et = ef - eb
            et2 = et * et
            bad = abs(eb) > band
            lb = kf if bad else lb
            # start-up: streak from lb + 1, held at lb + 1 + H; sums restart until then
            pend = conv < 0.0
            reset = pend & bad
            se = 0.0 if reset else se + ef2
            st = 0.0 if reset else st + et2
            conv = lb + 1.0 if pend & (not bad) & (kf - lb - 1.0 == Hf) else conv
            # scoring window of a lane that never converges
            we = we + ef2 if win else we
            wt = wt + et2 if win else wt
            # current event: streak from max(lb + 1, k_i)
            je = max(lb + 1.0, kif)
            rc = je if has_ev & (rc < 0.0) & (not bad) & (kf - je == Hf) else rc
            # observer step; a diverged lane is held at zero
            e, x2, x3 = _step(p, w, b, e, x2, x3, mdy, dtf)
            Z[_E * NB + j] = e if alive else 0.0
            Z[_X2 * NB + j] = x2 if alive else 0.0
            Z[_X3 * NB + j] = x3 if alive else 0.0
            Z[_EX1 * NB + j] = ef
            Z[_EX2 * NB + j] = ex1
            Z[_EY1 * NB + j] = eb
            Z[_EY2 * NB + j] = ey1
            Z[_OSQ * NB + j] = osq
            Z[_SE * NB + j] = se
            Z[_ST * NB + j] = st
            Z[_WE * NB + j] = we
            Z[_WT * NB + j] = wt
            Z[_LB * NB + j] = lb
            Z[_CONV * NB + j] = conv
            Z[_DIV * NB + j] = div
            Z[_RC * NB + j] = rc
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
        acci[0, w, b] = np.int64(Z[_CONV * NB + j])
        acci[1, w, b] = np.int64(Z[_DIV * NB + j])
        acci[2, w, b] = np.int64(Z[_LB * NB + j])


# -- the on-disk cache across processes ----------------------------------------------

_LOCK_DEPTH = threading.local()  # this thread's nesting of _cache_lock


@contextlib.contextmanager
def _cache_lock() -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``smo-kernel.lock`` in numba's cache folder of
    :func:`_drive` (see "Processes" in the module docstring); re-entrant within a thread.
    Where there is no such folder or no ``fcntl`` (numba internals moved, Windows): no
    lock, numba's own caching as before."""
    depth = getattr(_LOCK_DEPTH, "n", 0)
    fd = None
    if depth == 0:
        try:
            import fcntl  # lazy: posix

            folder = _drive._cache._cache_path  # type: ignore[attr-defined]
            os.makedirs(folder, exist_ok=True)
            fd = os.open(os.path.join(folder, "smo-kernel.lock"), os.O_RDWR | os.O_CREAT, 0o666)
            fcntl.flock(fd, fcntl.LOCK_EX)
        except Exception:  # noqa: BLE001
            if fd is not None:
                os.close(fd)
            fd = None
    _LOCK_DEPTH.n = depth + 1
    try:
        yield
    finally:
        _LOCK_DEPTH.n = depth
        if fd is not None:
            os.close(fd)  # releases the lock


def _lock_cache(dispatcher: Any) -> bool:
    """Make ``dispatcher``'s on-disk cache load and save under :func:`_cache_lock`
    (``Cache.load_overload`` / ``save_overload``, numba internals: if they moved, nothing
    is changed and False is returned)."""
    cache = getattr(dispatcher, "_cache", None)
    if not all(hasattr(cache, m) for m in ("load_overload", "save_overload")):
        return False
    for name in ("load_overload", "save_overload"):
        method = getattr(cache, name)

        def locked(*args: Any, _method: Any = method, **kw: Any) -> Any:
            with _cache_lock():
                return _method(*args, **kw)

        setattr(cache, name, locked)
    return True


CACHE_LOCKED = _lock_cache(_drive) and _lock_cache(_block)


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
    accf : ndarray, shape (5, 4, B)
        Sums ``[e^2, et^2]`` from ``t_conv`` (from the streak start if not converged),
        ``[e^2, et^2]`` from the window start, ``(omega_hat - omega)^2``.
    acci : ndarray, shape (3, 4, B)
        ``[conv, div_idx, last out-of-band sample]`` (-1: none).
    recov : ndarray, shape (n_events, 4, B)
        Recovery sample per event (-1: not recovered).
    """
    B = x0.shape[2]
    if hist.dtype != np.float64 or not (hist.flags.c_contiguous and hist.flags.writeable):
        raise ValueError("hist must be a writeable C-contiguous float64 array")
    accf = np.empty((5, 4, B))
    acci = np.empty((3, 4, B), dtype=np.int64)
    recov = np.full((ev.shape[0], 4, B), -1, dtype=np.int64)
    inputs = [_plain(a, np.float64) for a in (x0, sig, y, wc)]
    inputs += [_plain(ints, np.int64), _plain(lp, np.float64)]
    inputs += [_plain(ev, np.int64), _plain(rec, np.int64)]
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
