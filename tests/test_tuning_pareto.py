"""Pareto front, hypervolume, knee and preset export against brute force and analytics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.errors import InputError
from tuning.pareto import (
    compare_hypervolume,
    export_presets,
    front,
    hypervolume_2d,
    knee_index,
    pareto_mask,
    pick_presets,
)
from tuning.space import SearchSpace


def brute_mask(F: np.ndarray) -> np.ndarray:
    """Independent O(n^2) reference: p is kept unless some q <= p everywhere, < somewhere."""
    keep = []
    for p in F:
        keep.append(not any(np.all(q <= p) and np.any(q < p) for q in F))
    return np.array(keep, dtype=bool)


def brute_hv(F: np.ndarray, ref) -> float:
    """Independent reference: area of the union of boxes by inclusion on a fine grid of
    the distinct coordinates (exact for axis-aligned boxes)."""
    F = F[(F[:, 0] < ref[0]) & (F[:, 1] < ref[1])]
    if len(F) == 0:
        return 0.0
    xs = np.unique(np.r_[F[:, 0], ref[0]])
    ys = np.unique(np.r_[F[:, 1], ref[1]])
    area = 0.0
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            cx, cy = xs[i], ys[j]  # lower-left corner of the cell
            if np.any((F[:, 0] <= cx) & (F[:, 1] <= cy)):
                area += (xs[i + 1] - xs[i]) * (ys[j + 1] - ys[j])
    return area


points = st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=1, max_size=30).map(
    lambda v: np.array(v, dtype=float)
)


@settings(max_examples=150, deadline=None)
@given(points)
def test_pareto_mask_matches_brute_force_with_ties(F):
    np.testing.assert_array_equal(pareto_mask(F), brute_mask(F))


def test_pareto_mask_three_objectives_and_random():
    rng = np.random.default_rng(0)
    F = rng.random((80, 3))
    np.testing.assert_array_equal(pareto_mask(F), brute_mask(F))
    G = rng.random((500, 2))
    np.testing.assert_array_equal(pareto_mask(G), brute_mask(G))


@settings(max_examples=100, deadline=None)
@given(points)
def test_hypervolume_matches_brute_force(F):
    ref = (7.0, 6.5)
    assert hypervolume_2d(F, ref) == pytest.approx(brute_hv(F, ref), rel=1e-12, abs=1e-12)


def test_hypervolume_analytic_and_optuna():
    # one point: a rectangle; a staircase: sum of rectangles
    assert hypervolume_2d(np.array([[0.2, 0.5]]), (1.0, 1.0)) == pytest.approx(0.8 * 0.5)
    F = np.array([[0.0, 0.8], [0.5, 0.3], [0.9, 0.0]])
    want = 1.0 * 0.2 + 0.5 * 0.5 + 0.1 * 0.3
    assert hypervolume_2d(F, (1.0, 1.0)) == pytest.approx(want, rel=1e-12)
    # beyond the reference point: nothing
    assert hypervolume_2d(np.array([[1.2, 0.1]]), (1.0, 1.0)) == 0.0
    # Optuna's own implementation as an independent check
    from optuna._hypervolume import compute_hypervolume

    rng = np.random.default_rng(3)
    G = rng.random((200, 2))
    ref = np.array([1.1, 1.1])
    assert hypervolume_2d(G, ref) == pytest.approx(compute_hypervolume(G, ref), rel=1e-12)


def _frame(F, feasible=None):
    F = np.asarray(F, float)
    df = pd.DataFrame({"t_settle": F[:, 0], "chattering": F[:, 1]})
    df["feasible"] = True if feasible is None else feasible
    return df


def test_front_drops_infeasible_and_dominated():
    df = _frame([[1, 5], [2, 2], [3, 3], [0.5, 0.5]], feasible=[True, True, True, False])
    fr = front(df)
    assert fr[["t_settle", "chattering"]].to_numpy().tolist() == [[1, 5], [2, 2]]


def test_compare_hypervolume_normalisation():
    a = _frame([[1.0, 10.0], [2.0, 5.0], [4.0, 1.0]])
    b = _frame([[2.0, 10.0], [4.0, 5.0]])  # every b point dominated by an a point
    hv = compare_hypervolume(a, b)
    assert hv["ideal"] == [1.0, 1.0] and hv["nadir"] == [4.0, 10.0]
    assert hv["hv_search"] > hv["hv_baseline"] > 0
    # by hand in normalised coordinates, reference (1.1, 1.1)
    na = (np.array([[1, 10], [2, 5], [4, 1]], float) - [1, 1]) / [3, 9]
    assert hv["hv_search"] == pytest.approx(brute_hv(na, (1.1, 1.1)), rel=1e-12)
    same = compare_hypervolume(a, a)
    assert same["hv_search"] == pytest.approx(same["hv_baseline"])
    none = compare_hypervolume(_frame([[1, 1]], [False]), _frame([[1, 1]], [False]))
    assert none["hv_search"] == 0.0 and none["hv_baseline"] == 0.0


def test_knee_on_analytic_front():
    # front f2 = (1 - f1)^2 sampled densely on [0, 1]: the normalised front is itself, the
    # knee minimises f1^2 + (1 - f1)^4; solve that independently with scipy.
    from scipy.optimize import minimize_scalar

    x = np.linspace(0, 1, 2001)
    F = np.c_[x, (1 - x) ** 2]
    best = minimize_scalar(lambda s: s**2 + (1 - s) ** 4, bounds=(0, 1), method="bounded").x
    assert x[knee_index(F)] == pytest.approx(best, abs=1e-3)
    with pytest.raises(InputError, match="empty"):
        knee_index(np.zeros((0, 2)))


def test_pick_presets_prefers_settled_points():
    fr = _frame([[0.5, 9.0], [1.0, 4.0], [2.0, 2.0], [6.0, 0.001]])
    fr["n_unsettled"] = [0, 0, 0, 4]  # the last one never settled: no preset
    picks = pick_presets(fr)
    assert picks["fastest"] == 0 and picks["smoothest"] == 2
    # knee over the three settled points, normalised: (0, 1), (.333, .286), (1, 0)
    assert picks["knee"] == 1
    fr["n_unsettled"] = 4  # none settled: the whole front is used
    assert pick_presets(fr)["smoothest"] == 3


@pytest.mark.parametrize("observer,split", [("sosmo", "shared"), ("fosmo", "front-rear")])
def test_export_presets_load_back(tmp_path, observer, split):
    from smo import presets

    space = SearchSpace.default(observer, split)
    rng = np.random.default_rng(1)
    df = space.sample_random(3, seed=2)
    df["t_settle"] = [0.3, 0.6, 1.2]
    df["chattering"] = [9.0, 3.0, 1.0]
    df["feasible"] = True
    df["number"] = [7, 8, 9]
    df["nrmse_force"] = rng.random(3)
    paths = export_presets(front(df), space, "my-study", tmp_path)
    assert sorted(paths) == ["fastest", "knee", "smoothest"]
    assert paths["fastest"].name == "my-study-fastest.toml"
    fastest = presets.load(paths["fastest"])
    assert fastest.observer == observer and fastest.notes["trial"] == 7
    row = df.iloc[0]
    for p in space.params:
        got = np.broadcast_to(np.asarray(fastest.params[p.name], float), (4,))
        if split == "shared":
            np.testing.assert_allclose(got, row[p.name], rtol=0)
        else:
            np.testing.assert_allclose(
                got, [row[f"{p.name}_front"]] * 2 + [row[f"{p.name}_rear"]] * 2, rtol=0
            )
    assert presets.load(paths["smoothest"]).notes["trial"] == 9
    # the notes name the v2 objectives and their aggregate (max over wheels and scenarios)
    assert fastest.notes["t_settle_max_s"] == 0.3 and fastest.notes["chattering_max_N"] == 9.0
    assert fastest.notes["nrmse_force_max_pct"] == df["nrmse_force"].iloc[0]


def test_attained_is_the_fronts_step_curve():
    """At time t a front offers the least chattering among its points with t_settle <= t
    (a step: the points in between were never evaluated); NaN before its first point."""
    from tuning.pareto import attained

    fr = _frame([[1.0, 8.0], [2.0, 4.0], [4.0, 1.0]])
    got = attained(fr, [0.5, 1.0, 1.5, 2.0, 3.9, 4.0, 10.0])
    np.testing.assert_array_equal(got, [np.nan, 8.0, 8.0, 4.0, 4.0, 1.0, 1.0])
    # unsorted input and a dominated point change nothing
    shuffled = _frame([[4.0, 1.0], [3.0, 5.0], [1.0, 8.0], [2.0, 4.0]])
    np.testing.assert_array_equal(attained(shuffled, [3.0, 3.5]), [4.0, 4.0])
    assert np.isnan(attained(fr.iloc[0:0], [1.0])).all()


def test_an_adaptive_preset_leaves_the_ceiling_to_physics():
    """The adaptive spaces do not search the ceiling; an exported preset leaves
    ``alpha_max`` / ``lambda1_max`` out (notes say so) and gives the trial's own gains."""
    from models.synthetic import synthetic
    from smo import presets as presets_mod
    from tuning.pareto import preset_from_row

    traj = synthetic("constant", duration=0.5)
    for obs, hi in (("sosmo-adaptive", "alpha_max"), ("fosmo-adaptive", "lambda1_max")):
        space = SearchSpace.default(obs)
        row = space.sample_random(1, seed=3).iloc[0]
        p = preset_from_row(space, row, f"x-{obs}")
        assert hi not in p.params and "from physics" in p.notes[hi]
        back = presets_mod.loads(presets_mod.dumps(p))  # a valid preset file
        want = space.to_gains(row.to_frame().T, traj)
        got = back.gains_for(traj)
        assert got.given == want.given and hi not in got.given
        for f in want.given:
            a, b = np.broadcast_arrays(getattr(got, f), getattr(want, f))
            np.testing.assert_allclose(a, b, rtol=1e-12)
