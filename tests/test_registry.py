"""smo.registry: the contract every registered estimator meets, in every layer.

The test walks :data:`smo.registry.ESTIMATORS` (scikit-learn's ``check_estimator``
pattern): an estimator added to the registry that a layer does not cover (no search
range, no plot style, no warm-up preset, no reference preset, no docs row, ...) fails
here instead of drifting silently. Also: no production module outside the registry
compares a string with an estimator's name.
"""

import ast
import sys
from pathlib import Path

import numpy as np
import pytest

import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo import presets, registry
from smo.backend import steps

ROOT = Path(__file__).resolve().parents[1]
EST = registry.ESTIMATORS
IDS = [e.name for e in EST]


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=0.7, dt=1e-3, fx=400.0, radius=0.31, inertia=1.1)


def test_names_and_kinds():
    assert len(set(IDS)) == len(IDS) == len(EST)
    assert registry.names() == tuple(IDS)
    for e in EST:
        base = e.kind if e.scheme == "euler" else f"{e.kind}-{e.scheme}"
        assert e.name == base + ("-ff" if e.form == "feedforward" else "")
        assert e.scheme in registry.SCHEMES and e.form in registry.FORMS
        assert e.gains.kind == e.kind and registry.KINDS[e.kind] is e.gains
        assert registry.by_name(e.name) is e is registry.estimator(e.kind, e.scheme, e.form)
        assert "euler" in registry.schemes_of(e.kind)  # every kind has the default
    with pytest.raises(InputError, match="valid: euler"):
        registry.estimator("kalman", "implicit")
    with pytest.raises(InputError, match="unknown estimator 'x'; valid: fosmo"):
        registry.by_name("x")


@pytest.mark.parametrize("name", IDS)
def test_each_estimator_is_complete(name, traj):
    """Its presets exist and fit it; prescale gives its params; the binding steps whole
    arrays on NumPy and ``observe`` runs it; states and start are consistent."""
    e = registry.by_name(name)
    warm = presets.load(e.warmup)
    assert warm.observer == e.kind
    from tuning.search import paper_presets  # the tuning layer's reference presets

    refs = paper_presets(e.kind, e.scheme)
    assert refs and all(r.startswith(e.reference) for r in refs), refs
    g = smo.ceilings.with_ceiling(warm.gains_for(traj), traj)  # an adaptive ceiling
    assert isinstance(g, e.gains)
    B = 2
    g = type(g).concat([g, g])
    U = -traj.radius / traj.inertia
    p = e.prescale(g, U, traj.dt, B)
    assert type(p) is e.params
    assert len(e.states) in (3, 4) and e.states[:2] == ("e", "x2")
    assert e.adaptive == (len(e.states) == 4)
    if e.adaptive:  # the adapted gain starts at its floor
        assert p.g_lo.shape == (4, B)
    fx0 = np.array([100.0, -50.0, 20.0, 0.0])
    S = np.zeros((3, len(e.states), 4, B))
    S[0, 2] = e.start(p, fx0)
    if e.adaptive:
        S[0, 3] = p.g_lo
    np.testing.assert_allclose(e.force(p, None, None, S[0, 2]), fx0[:, None] + 0 * S[0, 2])
    u = np.zeros((2, 2, 4, 1))
    steps(e, p, S, u)
    assert np.isfinite(S).all()
    res = smo.observe(traj, g, scheme=e.scheme, form=e.form, backend="numpy", record=[0])
    assert len(res.metrics) == 4 * B
    assert ("gain" in res.history) == e.adaptive


def _bench():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_observe
    finally:
        sys.path.pop(0)
    return bench_observe


def test_the_layers_cover_every_estimator(traj):
    import studies.plots
    import studies.schema
    import tuning.space
    from smo import warmup

    kinds = list(registry.KINDS)
    # smo: presets take every kind, warm-up compiles every estimator
    assert list(presets.OBSERVERS) == [*kinds, *registry.DIRECT]  # and the closed forms
    assert all((k, None) in presets.checks._GAIN_KEYS for k in kinds)
    # (one compiled driver per binding: the feedforward twins run the plain ones')
    bindings = registry.BINDINGS
    assert [e for e, _ in warmup._cases(traj)] == sorted(
        bindings, key=lambda e: e.scheme != "euler"
    )
    assert {(e.kind, e.scheme) for e in EST} == {(e.kind, e.scheme) for e in bindings}
    # tuning: a search space per kind and scheme that builds the estimator's gains
    assert list(tuning.space.OBSERVERS) == kinds
    assert set(tuning.space.DEFAULT_PARAMS) == set(kinds)
    for e in EST:
        space = tuning.space.SearchSpace.default(e.kind, scheme=e.scheme, form=e.form)
        g = space.to_gains(space.sample_random(3, seed=1), traj)
        assert isinstance(g, e.gains) and g.n_settings == 3
    # studies: the schema tunes every kind; a distinct style per estimator name
    assert list(studies.schema.TUNED_OBSERVERS) == kinds
    assert [studies.schema.estimator_label(e.kind, e.scheme, e.form) for e in EST] == IDS
    style = studies.plots.ESTIMATOR_STYLE
    assert set(style) == set(IDS) and len(set(style.values())) == len(style)
    # benchmarks: every estimator timed, random gains of every kind
    bench = _bench()
    assert list(bench.CASES) == IDS and set(bench.GAIN_MAKERS) == set(kinds)
    for k in kinds:
        assert isinstance(bench.make_gains(k, 2, traj), registry.KINDS[k])
    # docs: the architecture's table lists every estimator
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for e in EST:
        assert f"| `{e.name}` |" in doc, e.name


def test_the_clis_offer_every_kind_and_scheme():
    import argparse

    import tuning.cli

    help_text = registry.kinds_help()
    for k in registry.KINDS:
        assert f"{k} (" in help_text
    ap = argparse.ArgumentParser()
    tuning.cli._add_common(ap)
    act = next(a for a in ap._actions if a.dest == "observer")
    assert act.metavar == "|".join(registry.KINDS) and help_text in act.help
    form = next(a for a in ap._actions if a.dest == "form")  # every form, on tune and sweep
    assert form.metavar == "|".join(registry.FORMS) and form.default == "plain"


def test_the_compiled_backend_has_every_estimator():
    pytest.importorskip("numba")
    from smo import compiled, kernel

    assert {e.params for e in EST} <= set(compiled.CORES)
    for e in EST:  # the bindings' sources key the driver's disk cache
        assert sys.modules[e.step.__module__].__file__ in kernel.LAW_SOURCES


#: production code that compares strings with observer names on purpose, by module (the
#: number of such comparisons; a new one fails the count): the paper's own two observers,
#: FOSMO and SOSMO, in its Section 5 (studies.paper: a case's fosmo and sosmo presets),
#: its claims and issue 21's adaptive claims (studies.claims), and the matched-chattering
#: claim between them (studies.pareto)
PAPER_SPECIFIC = {
    "studies/claims.py": 3,
    "studies/pareto.py": 1,
    "studies/paper.py": 2,
}


def _name_comparisons(path):
    names = set(registry.names()) | set(registry.KINDS)
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Compare):
            consts = [n for n in [node.left, *node.comparators] if isinstance(n, ast.Constant)]
            sets = [n for n in [node.left, *node.comparators] if isinstance(n, ast.Set | ast.Tuple)]
            consts += [c for s in sets for c in s.elts if isinstance(c, ast.Constant)]
            if any(c.value in names for c in consts):
                out.append(ast.unparse(node))
    return out


def test_no_string_comparison_on_estimator_names_outside_the_registry():
    found = {}
    for pkg in ("models", "smo", "tuning", "studies", "benchmarks"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            hits = _name_comparisons(path)
            if hits:
                found[str(path.relative_to(ROOT))] = hits
    counts = {k: len(v) for k, v in found.items()}
    assert counts == PAPER_SPECIFIC, found


def test_the_comparison_check_can_fail(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("if observer == 'kalman' or k in ('fosmo', 'x'):\n    pass\n")
    assert len(_name_comparisons(bad)) == 2
