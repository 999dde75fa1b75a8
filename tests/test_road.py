"""Road friction along the road: surfaces over distance, the seeded μ texture.

Reference for the texture lookup: ``np.interp`` over the cell edges (an independent
linear interpolation), times the surface's mu.
"""

import numpy as np
import pytest

from models.road import TEXTURE_CELLS, TEXTURE_MIN, TEXTURE_X0, RoadFriction, friction_profile
from models.road import texture as make_texture
from models.scenarios import scenario
from models.tire import surface

STEP = scenario("straight-60").replace(surfaces=((0.0, "dry"), (60.0, "wet"), (90.0, "ice")))


def test_profile_from_mu_or_surfaces():
    assert friction_profile(scenario("brake").replace(mu=0.55)) == ((0.0, 0.55),)
    assert friction_profile(STEP) == ((0.0, 1.0), (60.0, 0.7), (90.0, surface("ice").mu))


def test_constant_friction_does_not_depend_on_x():
    road = RoadFriction([scenario("brake"), scenario("brake").replace(mu=0.3)], [0, 0])
    assert road.constant is not None
    x = np.array([[-10.0, 0.0, 50.0, 1e4], [5.0, 6.0, 7.0, 8.0]])
    np.testing.assert_array_equal(road(x), [[1.0] * 4, [0.3] * 4])


def test_each_wheel_reads_the_surface_under_its_own_hub():
    road = RoadFriction([STEP], [0])
    x = np.array([[-5.0, 59.999, 60.0, 89.9]])  # before the start too: the first surface
    np.testing.assert_array_equal(road(x), [[1.0, 1.0, 0.7, 0.7]])
    np.testing.assert_array_equal(road(np.array([[90.0, 1e4, 0.0, 75.0]])), [[0.1, 0.1, 1.0, 0.7]])


def test_runs_with_different_roads_in_one_lookup():
    road = RoadFriction([STEP, scenario("brake").replace(mu=0.4)], [0, 0])
    x = np.array([[0.0, 70.0, 95.0, 10.0], [0.0, 70.0, 95.0, 10.0]])
    np.testing.assert_array_equal(road(x), [[1.0, 0.7, 0.1, 1.0], [0.4] * 4])


def test_texture_is_seeded_clipped_and_of_the_asked_spread():
    a, b, c = make_texture(0.1, 1), make_texture(0.1, 1), make_texture(0.1, 2)
    assert a.shape == (TEXTURE_CELLS + 1,)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # N(1, 0.1^2) over 2001 edges: mean and spread within a few standard errors
    assert abs(a.mean() - 1.0) < 4 * 0.1 / np.sqrt(a.size)
    assert a.std() == pytest.approx(0.1, rel=0.1)
    rough = make_texture(0.45, 0)
    assert rough.min() == TEXTURE_MIN and (rough == TEXTURE_MIN).sum() > 0
    np.testing.assert_array_equal(make_texture(0.0, 5), np.ones(TEXTURE_CELLS + 1))


def test_textured_friction_interpolates_between_cell_edges():
    noisy = STEP.replace(mu_noise=0.2)
    plain = scenario("brake").replace(mu=0.8)
    road = RoadFriction([noisy, plain], [3, 9])  # the plain run keeps mu 0.8 exactly
    tex = make_texture(0.2, 3)
    rng = np.random.default_rng(0)
    x = rng.uniform(-80.0, 2000.0, (2, 4))
    x[0, :2] = [10.0, 10.5]  # an edge and a midpoint
    got = road(x)
    edges = np.arange(TEXTURE_CELLS + 1, dtype=float) + TEXTURE_X0
    mu_seg = np.where(x[0] >= 90.0, 0.1, np.where(x[0] >= 60.0, 0.7, 1.0))
    np.testing.assert_allclose(got[0], mu_seg * np.interp(x[0], edges, tex), rtol=1e-12)
    np.testing.assert_array_equal(got[1], 0.8)
    j = int(10.0 - TEXTURE_X0)
    assert got[0, 0] == tex[j] and got[0, 1] == pytest.approx(0.5 * (tex[j] + tex[j + 1]))
    # outside the textured stretch: its end values
    end = road(np.array([[-500.0, 5000.0, 0.0, 0.0], [0.0] * 4]))
    assert end[0, 0] == tex[0] and end[0, 1] == pytest.approx(0.1 * tex[-1], rel=1e-5)
