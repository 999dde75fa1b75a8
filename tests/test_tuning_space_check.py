"""tuning.space_check: a search space whose corners cannot run is refused before any work
(main 8d1039e found it at the first batch, with failed trials already in --out)."""

from __future__ import annotations

import numpy as np
import pytest
from _tuning_synth import chicane_pair

from models.errors import InputError
from smo.observe import schemes_of
from tuning.space import OBSERVERS, SearchSpace
from tuning.space_check import check_space, corners
from tuning.space_spec import parse_ranges


@pytest.fixture(scope="module")
def trajs():
    return chicane_pair(duration=0.6)


def test_corners_are_every_combination_of_the_range_ends():
    space = SearchSpace.default("sosmo", "front-rear")
    c = corners(space)
    assert len(c["alpha_front"]) == 8 and np.array_equal(c["alpha_front"], c["alpha_rear"])
    got = {(a, b, t) for a, b, t in zip(c["alpha_front"], c["beta_front"], c["tau_rear"])}
    assert got == {(a, b, t) for a in (0.1, 100.0) for b in (10.0, 5000.0) for t in (0.002, 0.5)}


def test_every_default_space_runs(trajs):
    for observer in OBSERVERS:
        for scheme in schemes_of(observer):
            check_space(SearchSpace.default(observer, scheme=scheme), trajs, scheme)


@pytest.mark.parametrize(
    "observer, ranges, match",
    [
        ("sosmo-adaptive", "tau=1e-5:1e-3", r"tau must be >= dt=0.001 s"),
        ("fosmo-adaptive", "lambda1_min=1e160:1e161", "must be finite and at most"),
        ("kalman", "q=1e40:1e60,r=1e-14:1e-12", r"q/r must be in"),
        ("fosmo", "lambda1=1e160:1e161", "must be finite and at most"),
        ("sosmo", "tau=1e-5:1e-3", r"tau must be >= dt=0.001 s"),
    ],
)
def test_a_space_that_cannot_run_is_one_line_naming_its_corner(trajs, observer, ranges, match):
    space = parse_ranges(observer, ranges)
    with pytest.raises(InputError, match=match) as err:
        check_space(space, trajs)
    msg = str(err.value)
    assert msg.startswith("the search space (default ranges or --ranges) at its corner ")
    assert "cannot run on case 'syn-60' (dt 0.001 s)" in msg and "\n" not in msg


def test_a_sweep_setting_is_found_by_bisection(trajs):
    space = SearchSpace.default("sosmo")
    settings = {"alpha": np.full(1000, 1.5), "beta": np.full(1000, 150.0)}
    settings["tau"] = np.full(1000, 0.05)
    settings["tau"][737] = 1e-4  # the one setting Euler cannot run
    with pytest.raises(InputError, match=r"^the setting alpha=1.5, beta=150, tau=0.0001 "):
        check_space(space, trajs, settings=settings)
    settings["tau"][737] = 0.05
    check_space(space, trajs, settings=settings)
