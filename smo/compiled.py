"""The compiled forms of :mod:`smo.laws` for the driver of :mod:`smo.kernel`.

* Every law gets its compiled twin with ``numba.extending.overload``: the law itself,
  inlined where it is called (in the driver and inside other laws); the helpers have
  scalar twins: :func:`smo.laws.select` is ``a if c else b``, :func:`smo.laws.clip` one
  compare and blend per bound, :func:`smo.laws.signed` / :func:`smo.laws.scaled` act on a
  number or a tuple of numbers (a stack of gains of one lane).
* Each observer core binds its laws to lane ``(w, b)`` of its packed parameters (which
  parameter goes to which argument): ``step(p, w, b, s0, s1, s2, s3, mdy, dtf)`` and
  ``force(p, w, b, s2)``, a :class:`Core` in :data:`CORES`. The driver calls
  ``_step`` / ``_force``, resolved at compile time by the type of ``p`` (a namedtuple per
  parameter dataclass), so it is compiled, and cached on disk, once per core.

No formula is written here: a binding only picks parameters. numba's disk cache of the
driver tracks :mod:`smo.kernel`'s file only, so the driver's cache keys include a hash
of this file and of :mod:`smo.laws` (:data:`smo.kernel.LAW_SOURCES`).
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from typing import Any

import numba
import numpy as np
from numba import njit
from numba.extending import overload

from . import laws
from .fosmo import FOSMOParams
from .fosmo_adaptive import AdaptiveFOSMOParams
from .fosmo_implicit import FOSMOImplicitParams
from .kalman import KalmanParams
from .sosmo import SOSMOParams
from .sosmo_adaptive import AdaptiveSOSMOParams
from .sosmo_adaptive_implicit import AdaptiveSOSMOImplicitParams
from .sosmo_implicit import SOSMOImplicitParams

__all__ = ["CORES", "Core", "pack", "plain", "register"]


@overload(laws.select)
def _ov_select(c, a, b):
    """The compiled twin of :func:`smo.laws.select` on scalars: ``a if c else b``."""
    if isinstance(c, numba.types.Boolean):
        return lambda c, a, b: a if c else b
    return None


@overload(laws.clip)
def _ov_clip(v, lo, hi):
    """The compiled twin of :func:`smo.laws.clip` on scalars (a NaN ``v`` stays NaN)."""
    if isinstance(v, numba.types.Float):

        def clip(v, lo, hi):  # pragma: no cover - compiled
            p = lo if v < lo else v
            return hi if p > hi else p

        return clip
    return None


def _stacked(f: Any) -> Any:
    """The compiled twin of a stack helper (:func:`smo.laws.signed`, :func:`smo.laws.scaled`)
    on a number (``f(a, x)``) or a tuple of 2 or 3 numbers (a tuple of ``f(a, x)``)."""

    def twin(A, x):
        if isinstance(A, numba.types.Float):
            return lambda A, x: f(A, x)
        if isinstance(A, numba.types.UniTuple) and A.count == 2:
            return lambda A, x: (f(A[0], x), f(A[1], x))
        if isinstance(A, numba.types.UniTuple) and A.count == 3:
            return lambda A, x: (f(A[0], x), f(A[1], x), f(A[2], x))
        return None

    return twin


@njit(inline="always")
def _copysign(a, x):  # pragma: no cover - compiled
    return np.copysign(a, x)


@njit(inline="always")
def _times(a, x):  # pragma: no cover - compiled
    return a * x


overload(laws.signed)(_stacked(_copysign))
overload(laws.scaled)(_stacked(_times))


@overload(laws.dot)
def _ov_dot(W, X):
    """The compiled twin of :func:`smo.laws.dot` on two tuples of ``k`` numbers: the
    products added one at a time from +0, as NumPy's ``einsum`` does on its rows."""
    if isinstance(W, numba.types.UniTuple) and isinstance(X, numba.types.UniTuple):
        if W.count == X.count:

            def dot(W, X):  # pragma: no cover - compiled
                s = 0.0
                for i in range(len(W)):
                    s = s + W[i] * X[i]
                return s

            return dot
    return None


def _twin(law: Any) -> None:
    """Compile ``law`` of :mod:`smo.laws` as itself, inlined where it is called (in the
    driver and inside other laws)."""

    @functools.wraps(law)  # the same signature as the law (numba checks it)
    def typer(*args: Any, **kw: Any) -> Any:
        return law

    overload(law, inline="always")(typer)


for _name in laws.__all__:
    if _name not in ("select", "clip", "signed", "scaled", "dot"):
        _twin(getattr(laws, _name))

# -- observer cores: which parameter of lane (w, b) goes to which argument of the law ----


@njit(inline="always")
def _fosmo_step(p, w, b, e, x2, q, g, mdy, dtf):  # pragma: no cover - compiled
    A = (p.A[0, w, b], p.A[1, w, b], p.A[2, w, b])
    s0, s1, s2 = laws.fosmo_step(e, x2, q, mdy, dtf, A, p.dt, p.K[1, w, b])
    return s0, s1, s2, g


@njit(inline="always")
def _fosmo_force(p, w, b, q):  # pragma: no cover - compiled
    return laws.fosmo_force(q, p.sigma[w, b])


@njit(inline="always")
def _sosmo_step(p, w, b, e, x2, zf, g, mdy, dtf):  # pragma: no cover - compiled
    Bbt = (p.Bbt[0, w, b], p.Bbt[1, w, b])
    s0, s1, s2 = laws.sosmo_step(e, x2, zf, mdy, dtf, p.b_alpha[w, b], Bbt, p.M[2, w, b], p.dt)
    return s0, s1, s2, g


@njit(inline="always")
def _sosmo_force(p, w, b, zf):  # pragma: no cover - compiled
    return laws.sosmo_force(zf, p.U[w, b])


@njit(inline="always")
def _fosmo_implicit_step(p, w, b, e, x2, q, g, mdy, dtf):  # pragma: no cover - compiled
    A23 = (p.A[1, w, b], p.A[2, w, b])
    a1, na1, k2 = p.A[0, w, b], p.neg_a1[w, b], p.K[1, w, b]
    s0, s1, s2 = laws.fosmo_implicit_step(e, x2, q, mdy, dtf, a1, na1, A23, p.dt, k2)
    return s0, s1, s2, g


@njit(inline="always")
def _sosmo_implicit_step(p, w, b, e, x2, zf, g, mdy, dtf):  # pragma: no cover - compiled
    Bbt = (p.Bbt[0, w, b], p.Bbt[1, w, b])
    ba, ba2, c, nc = p.b_alpha[w, b], p.b_alpha2[w, b], p.c[w, b], p.neg_c[w, b]
    s0, s1, s2 = laws.sosmo_implicit_step(e, x2, zf, mdy, dtf, ba, ba2, c, nc, Bbt, p.a[w, b], p.dt)
    return s0, s1, s2, g


@njit(inline="always")
def _kalman_step(p, w, b, e, x2, fx, g, mdy, dtf):  # pragma: no cover - compiled
    L = (p.L[0, w, b], p.L[1, w, b], p.L[2, w, b])
    s0, s1, s2 = laws.kalman_step(e, x2, fx, mdy, dtf, L, p.dt, p.Kc[1, w, b])
    return s0, s1, s2, g


@njit(inline="always")
def _kalman_force(p, w, b, fx):  # pragma: no cover - compiled
    return laws.kalman_force(fx, p.U[w, b])


@njit(inline="always")
def _sosmo_adaptive_step(p, w, b, e, x2, zf, g, mdy, dtf):  # pragma: no cover - compiled
    K = (p.K[0, w, b], p.K[1, w, b])
    C = (p.C[0, w, b], p.C[1, w, b])
    lo, hi, mu, a = p.g_lo[w, b], p.g_hi[w, b], p.mu[w, b], p.a[w, b]
    return laws.sosmo_adaptive_step(e, x2, zf, g, mdy, dtf, K, C, p.r[w, b], lo, hi, mu, a, p.dt)


@njit(inline="always")
def _sosmo_adaptive_implicit_step(p, w, b, e, x2, zf, g, mdy, dtf):  # pragma: no cover - compiled
    K = (p.K[0, w, b], p.K[1, w, b])
    C = (p.C[0, w, b], p.C[1, w, b])
    Z = (p.Z[0, w, b], p.Z[1, w, b])
    lo, hi, mu, a, r = p.g_lo[w, b], p.g_hi[w, b], p.mu[w, b], p.a[w, b], p.r[w, b]
    return laws.sosmo_adaptive_implicit_step(
        e, x2, zf, g, mdy, dtf, K, C, Z, r, lo, hi, mu, a, p.dt
    )


@njit(inline="always")
def _fosmo_adaptive_step(p, w, b, e, x2, q, g, mdy, dtf):  # pragma: no cover - compiled
    Kc = (p.Kc[0, w, b], p.Kc[1, w, b])
    kU, r, lo, hi, mu = p.kU[w, b], p.r[w, b], p.g_lo[w, b], p.g_hi[w, b], p.mu[w, b]
    return laws.fosmo_adaptive_step(e, x2, q, g, mdy, dtf, Kc, p.dt, kU, r, lo, hi, mu)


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
        ``step(p, w, b, s0, s1, s2, s3, mdy, dtf) -> (s0, s1, s2, s3)``: state at
        ``t_k`` to ``t_{k+1}`` of lane ``(w, b)``; ``s0 = e``, ``s1 = omega_hat``,
        ``s3`` the adapted gain (passed through by a core without one).
    force : numba dispatcher
        ``force(p, w, b, s2) -> F_hat`` [N].
    states : int
        3, or 4 with an adapted gain: the driver carries ``s3`` only then (a constant
        at compile time, so the other cores do not pay for it).
    """

    params: type
    packed: Any
    step: Any
    force: Any
    states: int = 3

    def pack(self, p: Any) -> Any:
        """The parameter dataclass as this core's namedtuple: arrays shared when C-contiguous
        and writeable, else copied so (a read-only broadcast view, e.g. ``U`` at B = 1,
        would be another numba type: a second compilation of the whole driver)."""
        return self.packed(*(plain(getattr(p, f)) for f in self.packed._fields))


def plain(v: Any, dtype: Any = None) -> Any:
    """A C-contiguous writeable array (no copy when it is one), or a float: one numba type
    per argument, so one compilation per core."""
    if isinstance(v, np.ndarray):
        return np.require(v, dtype=dtype, requirements=("C", "W"))
    return float(v)


def pack(p: Any) -> Any:
    """``p`` (a registered parameter dataclass) as its core's namedtuple."""
    return CORES[type(p)].pack(p)


#: compiled cores by parameter dataclass
CORES: dict[type, Core] = {}
_BY_PACKED: dict[type, Core] = {}


def register(params: type, step: Any, force: Any, states: int = 3) -> Core:
    """Add an observer core: its parameter dataclass, its compiled step and force and its
    number of states (3, or 4 with an adapted gain)."""
    fields = [f.name for f in dataclasses.fields(params)]
    packed = collections.namedtuple(params.__name__ + "Packed", fields)  # type: ignore[misc]
    packed.__module__ = __name__
    globals()[packed.__name__] = packed  # importable by name: numba's cache pickles it
    core = Core(params, packed, step, force, states)
    CORES[params] = core
    _BY_PACKED[packed] = core
    return core


register(FOSMOParams, _fosmo_step, _fosmo_force)
register(SOSMOParams, _sosmo_step, _sosmo_force)
register(FOSMOImplicitParams, _fosmo_implicit_step, _fosmo_force)
register(SOSMOImplicitParams, _sosmo_implicit_step, _sosmo_force)
register(KalmanParams, _kalman_step, _kalman_force)
register(AdaptiveSOSMOParams, _sosmo_adaptive_step, _sosmo_force, states=4)
register(AdaptiveFOSMOParams, _fosmo_adaptive_step, _fosmo_force, states=4)
register(AdaptiveSOSMOImplicitParams, _sosmo_adaptive_implicit_step, _sosmo_force, states=4)


def _step(p, w, b, s0, s1, s2, s3, mdy, dtf):  # pragma: no cover - replaced when compiled
    raise NotImplementedError


def _states(p):  # pragma: no cover - replaced when compiled
    raise NotImplementedError


def _force(p, w, b, s2):  # pragma: no cover - replaced when compiled
    raise NotImplementedError


@overload(_step, inline="always")
def _ov_step(p, w, b, s0, s1, s2, s3, mdy, dtf):
    step = _BY_PACKED[p.instance_class].step
    return lambda p, w, b, s0, s1, s2, s3, mdy, dtf: step(p, w, b, s0, s1, s2, s3, mdy, dtf)


@overload(_states, inline="always")
def _ov_states(p):
    n = _BY_PACKED[p.instance_class].states
    return lambda p: n  # a compile-time constant: the driver's branches on it fold


@overload(_force, inline="always")
def _ov_force(p, w, b, s2):
    force = _BY_PACKED[p.instance_class].force
    return lambda p, w, b, s2: force(p, w, b, s2)
