"""The search-space flags as text (``tuning.space_spec``): ``--grid`` specs, their errors,
and the sweep-size limit enforced before any array is made."""

import numpy as np
import pytest

from models.errors import InputError
from tuning.space import SearchSpace
from tuning.space_spec import MAX_SWEEP, parse_grid


def test_grid_spec():
    space = SearchSpace.default("sosmo")
    g = parse_grid(space, "alpha=0.5:50:log:4,beta=50:2000:log:3,tau=0.03")
    assert len(g) == 12 and list(g.columns) == ["alpha", "beta", "tau"]
    np.testing.assert_allclose(
        np.unique(g["alpha"]), [0.5, 0.5 * 10 ** (2 / 3), 0.5 * 10 ** (4 / 3), 50.0], rtol=1e-12
    )
    assert set(g["tau"]) == {0.03}
    lin = parse_grid(space, "alpha=1:3:lin:3,beta=100,tau=0.01:0.02:lin:2")
    np.testing.assert_allclose(np.unique(lin["alpha"]), [1, 2, 3])
    # a gain name sets both axles of a split space
    split = SearchSpace.default("sosmo", "front-rear")
    gs = parse_grid(split, "alpha=1:2:lin:2,beta_front=100,beta_rear=200,tau=0.03")
    assert len(gs) == 4 and set(gs["beta_rear"]) == {200.0}


@pytest.mark.parametrize(
    "spec,match",
    [
        ("alpha=1:2:log:4,beta=100", "missing tau"),
        ("gamma=1,alpha=1,beta=1,tau=0.1", "unknown gain 'gamma'.*valid: alpha, beta, tau"),
        ("alpha=1:2:4,beta=1,tau=1", "NAME=VALUE or NAME=LOW:HIGH:log\\|lin:COUNT"),
        ("alpha=1:2:log:0,beta=1,tau=1", r"COUNT .* integer in \[1, 100000\]"),
        ("alpha=1:2:log:" + "9" * 5000 + ",beta=1,tau=1", r"COUNT .* integer in \[1, 100000\]"),
        ("alpha=x,beta=1,tau=1", "'x' .* is not a number"),
        ("alpha=-1:2:log:3,beta=1,tau=1", "LOW, HIGH > 0"),
        ("alpha=1,alpha=2,beta=1,tau=1", "alpha given twice"),
        ("alpha=1:2:log:100,beta=1:2:log:100,tau=1:2:log:11", f"limit of {MAX_SWEEP}"),
        ("", "empty"),
    ],
)
def test_grid_spec_errors(spec, match):
    with pytest.raises(InputError, match=match):
        parse_grid(SearchSpace.default("sosmo"), spec)


@pytest.mark.parametrize(
    "spec",
    [
        "alpha=1:10:log:1000000000,beta=1:10:log:2,tau=0.03",
        "alpha=1:10:log:100000000000,beta=1,tau=0.03",
        "alpha=1:10:lin:400,beta=1:10:log:400,tau=0.03",
        "alpha=1:10:log:1000,beta_front=1,beta_rear=1,tau=1:2:log:1000",
    ],
)
def test_grid_counts_beyond_the_limit_are_refused_before_any_array_is_made(spec, monkeypatch):
    import tuning.space_spec as space_mod

    def spy(real):
        def f(lo, hi, num, *a, **k):
            assert num <= MAX_SWEEP, f"an axis of {num} values was made"
            return real(lo, hi, num, *a, **k)

        return f

    monkeypatch.setattr(space_mod.np, "geomspace", spy(np.geomspace))
    monkeypatch.setattr(space_mod.np, "linspace", spy(np.linspace))
    monkeypatch.setattr(space_mod.np, "meshgrid", lambda *a, **k: pytest.fail("meshgrid"))
    split = "front-rear" if "_front" in spec else "shared"
    with pytest.raises(InputError, match=f"^--grid: .*{MAX_SWEEP}"):
        parse_grid(SearchSpace.default("sosmo", split), spec)
