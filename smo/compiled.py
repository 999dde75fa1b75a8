"""The compiled forms of :mod:`smo.laws` for the driver of :mod:`smo.kernel`.

* Every law gets its compiled twin with ``numba.extending.overload``: the law itself,
  inlined where it is called (in the driver and inside other laws); the helpers have
  scalar twins: :func:`smo.laws.select` is ``a if c else b``, :func:`smo.laws.clip` one
  compare and blend per bound, :func:`smo.laws.signed` / :func:`smo.laws.scaled` act on a
  number or a tuple of numbers (a stack of gains of one lane).
* :func:`smo.laws.lane` gets the twin that picks lane ``(w, b)`` of a parameter, so each
  estimator's binding (:attr:`smo.registry.Estimator.step` / ``force``, written once for
  both backends) compiles as it is: one :class:`Core` per registered estimator in
  :data:`CORES`. The driver calls ``_step`` / ``_force``, resolved at compile time by
  the type of ``p`` (a namedtuple per parameter dataclass), so it is compiled, and
  cached on disk, once per core.

No formula is written here. numba's disk cache of the driver tracks :mod:`smo.kernel`'s
file only, so the driver's cache keys include a hash of this file, of :mod:`smo.laws`
and of the modules that hold the bindings (:data:`smo.kernel.LAW_SOURCES`).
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

from . import laws, registry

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
    if _name not in ("lane", "select", "clip", "signed", "scaled", "dot"):
        _twin(getattr(laws, _name))


#: a ``(k, 4, B)`` stack as the compiled driver gets it: the array itself, in a namedtuple
#: whose class says ``k`` (a numba array type does not hold its shape), so that
#: :func:`smo.laws.lane` can give its ``k`` rows at compile time; one array, one base
#: pointer (as the loads of the lane loop were before the bindings were shared)
Stack2 = collections.namedtuple("Stack2", ["rows"])
Stack3 = collections.namedtuple("Stack3", ["rows"])
_STACKS = {2: Stack2, 3: Stack3}


@overload(laws.lane)
def _ov_lane(x, w, b):
    """The compiled twin of :func:`smo.laws.lane`: ``x[w, b]`` of a ``(4, B)`` array, the
    tuple of its rows' ``[i, w, b]`` for a stack (packed as :data:`Stack2` / :data:`Stack3`,
    :meth:`Core.pack`), a number itself."""
    if isinstance(x, numba.types.Array) and x.ndim == 2:
        return lambda x, w, b: x[w, b]
    if isinstance(x, numba.types.NamedUniTuple) and x.instance_class is Stack2:
        return lambda x, w, b: (x.rows[0, w, b], x.rows[1, w, b])
    if isinstance(x, numba.types.NamedUniTuple) and x.instance_class is Stack3:
        return lambda x, w, b: (x.rows[0, w, b], x.rows[1, w, b], x.rows[2, w, b])
    if isinstance(x, numba.types.Float):
        return lambda x, w, b: x
    return None


@dataclasses.dataclass(frozen=True)
class Core:
    """One observer's compiled pieces.

    Attributes
    ----------
    params : type
        The estimator's parameter dataclass (e.g. :class:`smo.fosmo.FOSMOParams`).
    packed : type
        Namedtuple with the dataclass's fields: the numba argument type that selects
        this core's ``step`` and ``force`` at compile time.
    step : numba dispatcher
        The estimator's binding (:attr:`smo.registry.Estimator.step`) compiled:
        ``step(p, w, b, s0, s1, s2, s3, mdy, dtf) -> (s0, s1, s2, s3)``, the state at
        ``t_k`` to ``t_{k+1}`` of lane ``(w, b)``; ``s0 = e``, ``s1 = omega_hat``,
        ``s3`` the adapted gain (passed through by a core without one).
    force : numba dispatcher
        ``force(p, w, b, s2) -> F_hat`` [N], the binding compiled.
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
        would be another numba type: a second compilation of the whole driver); a
        ``(k, 4, B)`` stack wrapped in :data:`Stack2` / :data:`Stack3` (what
        :func:`smo.laws.lane` reads per lane)."""
        return self.packed(*(_stack(plain(getattr(p, f))) for f in self.packed._fields))


def plain(v: Any, dtype: Any = None) -> Any:
    """A C-contiguous writeable array (no copy when it is one), or a float: one numba type
    per argument, so one compilation per core."""
    if isinstance(v, np.ndarray):
        return np.require(v, dtype=dtype, requirements=("C", "W"))
    return float(v)


def _stack(v: Any) -> Any:
    """A ``(k, 4, B)`` stack (k = 2, 3) in its :data:`Stack2` / :data:`Stack3`; else ``v``."""
    if isinstance(v, np.ndarray) and v.ndim == 3 and v.shape[0] in _STACKS:
        return _STACKS[v.shape[0]](v)
    return v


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


for _est in registry.BINDINGS:  # each binding compiled as itself, inlined in the driver
    register(
        _est.params,
        njit(inline="always")(_est.step),
        njit(inline="always")(_est.force),
        len(_est.states),
    )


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
