"""smo.laws: one source for both backends.

* Each law gives the same bits on NumPy arrays (the NumPy backend's ``(4, B)`` lanes) as
  compiled by numba on one lane at a time (the kernel's inlined form), signed zeros and
  NaNs included; the helpers ``select`` and ``clip`` equal their compiled twins.
* Structure: the observer modules' ``run``/``force``, the kernel's lane bindings and its
  lane loop do no arithmetic of their own (they only call laws), and no smo module but
  the laws applies a sign, a square root or a clamp to a state.
"""

import ast
import functools
import inspect
import textwrap
from pathlib import Path

import numpy as np
import pytest

from smo import laws

ROOT = Path(__file__).resolve().parents[1]
SMO = ROOT / "smo"


def _args(f, rng, n=257):
    """Random float arguments for law ``f`` (n lanes): mixed magnitudes, exact zeros of
    both signs and a NaN in the first (state) argument; bools for flags."""
    names = list(inspect.signature(f).parameters)
    out = []
    for i, name in enumerate(names):
        if name in FLAGS or (f is laws.select and name == "c"):
            out.append(rng.random(n) < 0.5)
            continue
        if name in STACKS:  # a stack of non-negative gains, (k, n); a tuple per lane
            out.append(np.abs(rng.normal(0, 1, (STACKS[name], n))) * 10.0 ** rng.integers(-4, 3))
            continue
        x = rng.normal(0, 1, n) * 10.0 ** rng.integers(-6, 3, n)
        if name in ("k", "lb", "conv", "div", "rc", "k_event", "H"):
            x = np.floor(rng.uniform(-1, 40, n))
        elif i == 0:
            x[:6] = [0.0, -0.0, np.nan, 1e-300, -1e-300, 0.0]
        elif name in ("a1", "a2", "a3", "b_alpha", "b_beta", "b_tau", "c", "b_alpha2", "a") or (
            name in ADAPTED
        ):
            x = np.abs(x)
            x[0] = 0.0 if name not in ("a1", "c") else x[0]
        elif name in ("neg_a1", "neg_c"):
            x = -np.abs(x)
        out.append(x)
    if "neg_a1" in names:  # the projection interval of the implicit FOSMO: [-a1, a1]
        out[names.index("neg_a1")] = -out[names.index("a1")]
    if "neg_c" in names:
        out[names.index("neg_c")] = -out[names.index("c")]
        out[names.index("b_alpha2")] = out[names.index("b_alpha")] ** 2
    return out


#: boolean arguments of the laws
FLAGS = ("ok", "bad", "inside", "defined", "reset")
#: stack arguments of the laws and their heights (a (k, 4, B) array on NumPy)
STACKS = {"A": 3, "Bbt": 2, "L": 3, "A23": 2, "K": 2, "C": 2, "Kc": 2, "Z": 2, "W": 5, "X": 5}
#: the adaptive law's gain state, its rate, bounds and threshold, and dt (>= 0)
ADAPTED = ("g", "r", "g_lo", "g_hi", "mu", "dt")


def _lane(a, i):
    """Lane ``i`` of argument ``a``: a number, or a tuple for a stack."""
    return tuple(float(v) for v in a[:, i]) if a.ndim == 2 else a[i].item()


def _bits(x):
    x = np.asarray(x)
    return x.view(np.int64) if x.dtype == np.float64 else x


@pytest.mark.parametrize(
    "name", [n for n in laws.__all__ if n not in ("scores", "signed", "scaled", "dot", "lane")]
)
def test_each_law_is_the_same_on_arrays_and_compiled_per_lane(name):
    numba = pytest.importorskip("numba")
    from smo import kernel  # noqa: F401 - registers the compiled twins of select and clip

    f = getattr(laws, name)
    rng = np.random.default_rng(sum(map(ord, name)))
    args = _args(f, rng)
    with np.errstate(all="ignore"):
        want = f(*args)
    one = numba.njit(error_model="numpy")(f)
    got = [one(*(_lane(a, i) for a in args)) for i in range(args[0].shape[-1])]
    want = want if isinstance(want, tuple) else (want,)
    got_cols = list(zip(*got)) if isinstance(got[0], tuple) else [got]
    assert len(got_cols) == len(want)
    for g, w in zip(got_cols, want):
        np.testing.assert_array_equal(_bits(np.array(g, dtype=np.asarray(w).dtype)), _bits(w))


def test_the_scores():
    with np.errstate(all="ignore"):
        r = laws.scores(
            np.array([4.0, 0.0]), np.array([1.0, 0.0]), 4, np.array([9.0, 0.0]), 9, 2.0, 0.0
        )
    np.testing.assert_array_equal(r[0], [1.0, 0.0])
    np.testing.assert_array_equal(r[1], [0.5, 0.0])
    np.testing.assert_array_equal(r[2], [50.0, 0.0])
    assert np.isnan(r[3]).all()  # no mean load
    np.testing.assert_array_equal(r[4], [1.0, 0.0])
    with np.errstate(all="ignore"):
        assert np.isnan(laws.scores(1.0, 1.0, 1, 1.0, 1, 0.0, 1.0)[2])  # no force scale


def test_select_and_clip_twins_on_the_edges():
    numba = pytest.importorskip("numba")
    from smo import kernel  # noqa: F401

    sel = numba.njit(lambda c, a, b: laws.select(c, a, b))
    clip = numba.njit(lambda v, lo, hi: laws.clip(v, lo, hi))
    vals = [np.nan, -np.inf, -2.0, -1.0, -0.0, 0.0, 0.5, 1.0, 3.0, np.inf]
    for v in vals:
        want = laws.clip(np.array(v), -1.0, 1.0)
        assert _bits(np.float64(clip(v, -1.0, 1.0))) == _bits(want), v
        for c in (True, False):
            assert _bits(np.float64(sel(c, v, 7.0))) == _bits(laws.select(c, v, 7.0)), (c, v)


@pytest.mark.parametrize("k", [2, 3])
def test_stack_helpers_twins(k):
    """signed / scaled on a (k, n) stack on NumPy against their compiled twins on a tuple
    of k numbers per lane, bit for bit (signed zeros, a NaN sign)."""
    numba = pytest.importorskip("numba")
    from smo import kernel  # noqa: F401

    rng = np.random.default_rng(k)
    A = np.abs(rng.normal(0, 1, (k, 9)))
    A[:, 0] = 0.0
    x = rng.normal(0, 1, 9)
    x[:3] = [0.0, -0.0, np.nan]
    for law in (laws.signed, laws.scaled):
        one = numba.njit(lambda A, x, law=law: law(A, x))
        want = law(A, x)
        for i in range(9):
            got = one(tuple(float(v) for v in A[:, i]), float(x[i]))
            assert len(got) == k
            np.testing.assert_array_equal(_bits(np.array(got)), _bits(want[:, i]))


@functools.cache
def _dot_compiled(numba):
    """dot's compiled twin, compiled once for every case of test_dot_twin (not per case)."""
    return numba.njit(lambda W, X: laws.dot(W, X))


@pytest.mark.parametrize("lanes", [1, 4, 7, 256, 4096])
def test_dot_twin(lanes):
    """dot on NumPy (einsum over a stack of rows, its summation order not documented by
    NumPy) against its compiled twin on tuples and the sum written out, bit for bit:
    signed zeros, NaN, infinities, magnitudes that round; factors of one (k,) vector or
    one per lane, rows of a strided view (the filter's interleaved buffer)."""
    numba = pytest.importorskip("numba")
    from smo import kernel  # noqa: F401

    rng = np.random.default_rng(lanes)
    for k in (2, 5):
        W = rng.normal(0, 1, k) * 10.0 ** rng.integers(-8, 8, k)
        Z = rng.normal(0, 1, (2 * k, lanes)) * 10.0 ** rng.integers(-12, 12, (2 * k, lanes))
        Z[:, : min(lanes, 3)] = -0.0
        if lanes > 4:
            Z[0, 3], Z[1, 4] = np.nan, np.inf
        X = Z[::2]  # every other row: a strided stack
        Wl = np.repeat(W[:, None], lanes, axis=1)
        one = _dot_compiled(numba)
        for w in (W, Wl):
            got = laws.dot(w, X)
            want = np.zeros(lanes)
            for i in range(k):
                want = want + w[i] * X[i]
            np.testing.assert_array_equal(_bits(got), _bits(want))
        for j in range(lanes):
            c = one(tuple(W.tolist()), tuple(float(v) for v in X[:, j]))
            assert _bits(np.float64(c)) == _bits(got[j]), (k, j)


def _functions(path, names):
    tree = ast.parse(path.read_text())
    return {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name in names}


#: integer lane and sample counters of the kernel (``b = b0 + j``)
INDEX = {"b0", "j", "k", "i", "w"}


def _arithmetic(node):
    """BinOps outside subscripts (index arithmetic is bookkeeping, not a law)."""
    found = []

    def visit(n, in_index):
        if isinstance(n, ast.Subscript):
            visit(n.value, in_index)
            visit(n.slice, True)
            return
        if isinstance(n, ast.BinOp) and not in_index:
            if not all(isinstance(x, ast.Name) and x.id in INDEX for x in (n.left, n.right)):
                found.append(ast.unparse(n))
        for child in ast.iter_child_nodes(n):
            visit(child, in_index)

    for stmt in getattr(node, "body", [node]):
        visit(stmt, False)
    return found


def test_lane_twin():
    """laws.lane is the identity on NumPy; compiled, lane (w, b) of a (4, B) array, of a
    (k, 4, B) stack packed as compiled.Stack2 / Stack3, and a number itself."""
    numba = pytest.importorskip("numba")
    from smo import compiled, kernel  # noqa: F401 - registers the twins

    A = np.arange(24.0).reshape(3, 4, 2)
    assert laws.lane(A, 1, 0) is A
    one = numba.njit(lambda x, w, b: laws.lane(x, w, b))
    assert one(A[0], 2, 1) == A[0, 2, 1]
    assert one(compiled._stack(A), 3, 0) == tuple(A[:, 3, 0])
    assert one(compiled._stack(A[:2].copy()), 1, 1) == tuple(A[:2, 1, 1])
    assert one(0.25, 0, 0) == 0.25
    row = numba.njit(lambda x, w, b: laws.lane(x, w, b)[1:])  # a binding's rows of a stack
    assert row(compiled._stack(A), 2, 0) == tuple(A[1:, 2, 0])


def test_the_backends_only_call_laws():
    """Every registered estimator's binding (both backends run it) and the kernel's lane
    loop do no arithmetic of their own; the NumPy loop of smo.backend neither."""
    from smo import registry

    fns = {}
    for est in registry.BINDINGS:  # every one: a new binding cannot be left out
        for f in (est.step, est.force):
            fns[f"{f.__module__}.{f.__name__}"] = ast.parse(textwrap.dedent(inspect.getsource(f)))
    assert len(fns) >= len(registry.BINDINGS) + 3
    fns |= _functions(SMO / "kernel.py", {"_block"}) | _functions(SMO / "backend.py", {"steps"})
    for name, fn in fns.items():
        body = fn
        if name == "_block":  # the lane loop: the innermost loop that steps the observer
            loops = [
                n for n in ast.walk(fn) if isinstance(n, ast.For) and "_step(" in ast.unparse(n)
            ]
            body = loops[-1]
        assert not _arithmetic(body), (name, _arithmetic(body))


#: functions of smo.kernel that are compiled twins of the laws' helpers
TWINS = {"_copysign", "_times", "_ov_select", "_ov_clip"}  # in smo.compiled


def test_no_other_module_applies_a_sign_root_or_clamp():
    # the oracle (metrics.evaluate), per-trajectory quantities shared by the oracle and
    # both backends (metric_options: the force scale), gain set-up, plotting
    allowed = {"laws.py", "metrics.py", "metric_options.py", "conditions.py", "design.py"}
    allowed |= {"riccati.py", "plots.py"}
    for path in sorted(SMO.glob("*.py")):
        if path.name in allowed:
            continue
        tree = ast.parse(path.read_text())
        twins = [  # the compiled twins of the laws' helpers (smo.kernel)
            n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name in TWINS
        ]
        inside = {id(c) for t in twins for c in ast.walk(t)}
        calls = [
            ast.unparse(n.func)
            for n in ast.walk(tree)
            if isinstance(n, ast.Call)
            and isinstance(n.func, (ast.Attribute, ast.Name))
            and id(n) not in inside
        ]
        bad = [c for c in calls if c.split(".")[-1] in ("copysign", "sqrt", "clip", "bitwise_or")]
        assert not bad, (path.name, bad)


def test_the_structural_checks_can_fail(tmp_path):
    src = textwrap.dedent(
        """
        def run(p, S, inp):
            for i in range(inp.shape[0]):
                S[i + 1, 0] = S[i, 0] - p.A[0] * inp[i, 0]
        """
    )
    fn = ast.parse(src).body[0]
    assert _arithmetic(fn)[0] == "S[i, 0] - p.A[0] * inp[i, 0]"
    assert not _arithmetic(ast.parse("S[i + 1] = step(S[i], p.A[0])").body[0])
