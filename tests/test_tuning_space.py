"""Search spaces: names, log-uniform sampling, gains per wheel, damping rule, grid specs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from tuning.space import (
    MAX_SWEEP,
    Param,
    SearchSpace,
    lambda3_from_zeta,
    parse_grid,
    parse_ranges,
)


def test_names_shared_and_split():
    assert SearchSpace.default("sosmo").names == ["alpha", "beta", "tau"]
    assert SearchSpace.default("fosmo", "front-rear").names == [
        "lambda1_front",
        "lambda1_rear",
        "lambda2_front",
        "lambda2_rear",
        "zeta_front",
        "zeta_rear",
    ]
    d = SearchSpace.default("fosmo").distributions()
    assert all(dist.log for dist in d.values())
    with pytest.raises(
        InputError, match="SearchSpace.observer must be one of fosmo, sosmo, kalman; got 'smo3'"
    ):
        SearchSpace.default("smo3")
    with pytest.raises(InputError, match="SearchSpace.split must be one of shared, front-rear"):
        SearchSpace.default("sosmo", "left-right")


def test_default_ranges_contain_paper_presets():
    from smo import presets

    for name in presets.names():
        p = presets.load(name)
        if not name.startswith("paper-"):
            continue
        space = SearchSpace.default(p.observer)
        for prm in space.params:
            v = np.asarray(p.params[prm.name], float)
            assert np.all((prm.low <= v) & (v <= prm.high)), (name, prm.name)


def test_sample_random_is_log_uniform_and_seeded():
    space = SearchSpace.default("sosmo")
    a = space.sample_random(20000, seed=5)
    np.testing.assert_array_equal(a.to_numpy(), space.sample_random(20000, seed=5).to_numpy())
    for p in space.params:
        x = np.log(a[p.name].to_numpy())
        lo, hi = math.log(p.low), math.log(p.high)
        assert x.min() >= lo and x.max() <= hi
        # uniform on [lo, hi]: mean (lo+hi)/2, sd (hi-lo)/sqrt(12); 5 standard errors
        se = (hi - lo) / math.sqrt(12) / math.sqrt(x.size)
        assert abs(x.mean() - (lo + hi) / 2) < 5 * se
        # each quarter of the log range holds ~25 %
        counts = np.histogram(x, bins=4, range=(lo, hi))[0] / x.size
        np.testing.assert_allclose(counts, 0.25, atol=0.015)


def test_to_gains_split_places_axles():
    traj = synthetic(
        "constant", duration=0.1, radius=[0.3, 0.3, 0.28, 0.28], inertia=[1.0, 1.0, 0.8, 0.8]
    )
    space = SearchSpace.default("sosmo", "front-rear")
    settings = {
        "alpha_front": [1.0, 2.0],
        "alpha_rear": [3.0, 4.0],
        "beta_front": [10.0, 20.0],
        "beta_rear": [30.0, 40.0],
        "tau_front": [0.01, 0.02],
        "tau_rear": [0.03, 0.04],
    }
    g = space.to_gains(settings, traj).broadcast()
    np.testing.assert_array_equal(g["alpha"], [[1, 1, 3, 3], [2, 2, 4, 4]])
    np.testing.assert_array_equal(g["tau"], [[0.01, 0.01, 0.03, 0.03], [0.02, 0.02, 0.04, 0.04]])
    with pytest.raises(InputError, match="missing gains alpha_rear"):
        space.to_gains({k: v for k, v in settings.items() if k != "alpha_rear"}, traj)


def test_fosmo_lambda3_gives_requested_damping():
    """The averaged force loop s^2 + (l2/l1) s + U l3/l1 = 0 must have damping ratio zeta:
    checked on the roots of the polynomial (underdamped) and on the discriminant."""
    traj = synthetic(
        "constant", duration=0.1, radius=[0.3, 0.3, 0.28, 0.28], inertia=[1.1, 1.1, 0.7, 0.7]
    )
    U = -traj.radius / traj.inertia
    space = SearchSpace.default("fosmo")
    settings = {
        "lambda1": [1.2, 30.0, 5.0],
        "lambda2": [75.0, 300.0, 40.0],
        "zeta": [0.3, 0.7, 2.0],
    }
    g = space.to_gains(settings, traj).broadcast()
    assert np.all(g["lambda3"] < 0)  # the sign of U
    for b in range(3):
        for w in range(4):
            l1, l2, l3 = g["lambda1"][b, w], g["lambda2"][b, w], g["lambda3"][b, w]
            a0, a1 = U[w] * l3 / l1, l2 / l1
            zeta = settings["zeta"][b]
            if zeta < 1:
                r = np.roots([1.0, a1, a0])[0]
                assert -r.real / abs(r) == pytest.approx(zeta, rel=1e-10)
            else:
                assert a1 / (2 * math.sqrt(a0)) == pytest.approx(zeta, rel=1e-12)
    # and the core's own from_damping agrees
    import smo

    ref = smo.FOSMOGains.from_damping(
        g["lambda1"], g["lambda2"], np.array(settings["zeta"])[:, None], U
    ).broadcast()
    np.testing.assert_allclose(g["lambda3"], ref["lambda3"], rtol=1e-13)
    np.testing.assert_allclose(
        lambda3_from_zeta(1.2, 75.0, 1.0, U[0]), 1.2 * (75 / 1.2) ** 2 / (4 * U[0]), rtol=1e-14
    )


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
        ("alpha=1:2:log:0,beta=1,tau=1", "COUNT .* integer >= 1"),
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


def test_identity_round_trip_and_ranges():
    space = parse_ranges("fosmo", "lambda1=0.5:20,zeta=0.1:3:lin", "front-rear")
    assert space.param("lambda1_front").low == 0.5
    assert space.param("zeta").log is False
    back = SearchSpace.from_dict(space.to_dict())
    assert back == space and back.fingerprint() == space.fingerprint()
    assert space.fingerprint() != SearchSpace.default("fosmo", "front-rear").fingerprint()
    with pytest.raises(InputError, match=r"Param.x.low must be a finite number > 0, got 0.0"):
        Param("x", 0.0, 1.0, "-")
    with pytest.raises(InputError, match="unknown gain 'alpha' for fosmo"):
        parse_ranges("fosmo", "alpha=1:2")
