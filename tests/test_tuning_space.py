"""Search spaces: names, log-uniform sampling, gains per wheel, damping rule, grid specs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from tuning.space import OPTIONAL_PARAMS, Param, SearchSpace, lambda3_from_zeta
from tuning.space_spec import grid_gains, parse_grid, parse_ranges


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
        InputError,
        match="SearchSpace.observer must be one of fosmo, sosmo, sosmo-adaptive, "
        "fosmo-adaptive, kalman; got 'smo3'",
    ):
        SearchSpace.default("smo3")
    with pytest.raises(InputError, match="SearchSpace.split must be one of shared, front-rear"):
        SearchSpace.default("sosmo", "left-right")


def test_default_ranges_contain_paper_presets():
    from smo import presets

    for name in presets.names():
        p = presets.load(name)
        if not name.startswith(("paper-", "kalman-")):
            continue
        space = SearchSpace.default(p.observer, scheme=p.scheme)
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


def test_from_unit_maps_the_cube_log_uniformly_onto_each_range():
    space = SearchSpace(
        "sosmo",
        (
            Param("alpha", 0.1, 1000.0, "-"),
            Param("beta", 10.0, 30.0, "-", log=False),
            Param("tau", 0.002, 0.5, "s"),
        ),
    )
    f = space.from_unit(np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 1.0], [0.25, 1.0, 0.5]]))
    assert list(f.columns) == ["alpha", "beta", "tau"]
    np.testing.assert_allclose(f["alpha"], [0.1, 10.0, 1.0], rtol=1e-12)  # 4 decades
    np.testing.assert_allclose(f["beta"], [10.0, 20.0, 30.0], rtol=1e-12)  # linear
    np.testing.assert_allclose(f["tau"], [0.002, 0.5, math.sqrt(0.002 * 0.5)], rtol=1e-12)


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


# -- the Kalman baseline and the schemes ------------------------------------------------
def test_kalman_space_names_ranges_and_optional_q_omega():
    space = SearchSpace.default("kalman")
    assert space.names == ["q", "r"] and all(p.log for p in space.params)
    assert SearchSpace.default("kalman", "front-rear").names == [
        "q_front",
        "q_rear",
        "r_front",
        "r_rear",
    ]
    with_qo = parse_ranges("kalman", "q_omega")
    assert with_qo.names == ["q", "r", "q_omega"]
    assert with_qo.param("q_omega") == OPTIONAL_PARAMS["kalman"][0]
    narrowed = parse_ranges("kalman", "q=1e3:1e8,q_omega=1:10:lin")
    assert narrowed.param("q").low == 1e3 and narrowed.param("q_omega").log is False
    assert SearchSpace.default("kalman", optional=["q_omega"]) == with_qo
    with pytest.raises(InputError, match="unknown gain 'alpha' for kalman; valid: q, r, q_omega"):
        parse_ranges("kalman", "alpha=1:2")
    with pytest.raises(InputError, match="unknown gain 'q_omega' for sosmo"):
        parse_ranges("sosmo", "q_omega")
    with pytest.raises(InputError, match=r"must have gains q, r \(optional: q_omega\), got q"):
        SearchSpace("kalman", (Param("q", 1.0, 2.0, "N^2/s"),))
    with pytest.raises(InputError, match="sosmo has no optional gain 'q_omega'"):
        SearchSpace.default("sosmo", optional=["q_omega"])
    # a grid may set q_omega (the sweep adds it to the space); else it is 0
    grid = parse_grid(with_qo, "q=1e3:1e9:log:4,r=7.84e-7,q_omega=0.1:10:log:3")
    assert len(grid) == 12 and grid_gains("q_front=1,q_rear=2,r=1") == ["q", "r"]


def test_kalman_space_round_trip_params_gains_presets():
    """A trial's params -> KalmanGains (exact values on each axle), -> an exported
    preset (TOML) -> the same gains and, mapped back into the space, the same params."""
    import smo
    from smo import presets
    from tuning.pareto import preset_from_row
    from tuning.search import preset_params

    traj = synthetic("constant", duration=0.1, radius=0.3, inertia=1.0)
    for spec, split in ((None, "shared"), ("q_omega", "shared"), ("q_omega", "front-rear")):
        space = parse_ranges("kalman", spec, split)
        rows = space.sample_random(5, seed=1)
        gains = space.to_gains(rows, traj)
        assert isinstance(gains, smo.KalmanGains) and gains.n_settings == 5
        g = gains.broadcast()
        for name in space.names:  # FL, FR take the front value, RL, RR the rear one
            cols = {"front": [0, 1], "rear": [2, 3]}.get(name.rsplit("_", 1)[-1], [0, 1, 2, 3])
            want = np.repeat(rows[[name]].to_numpy(), len(cols), axis=1)
            np.testing.assert_array_equal(g[space.param(name).name][:, cols], want)
        if "q_omega" not in {p.name for p in space.params}:
            np.testing.assert_array_equal(g["q_omega"], 0.0)
        for i in range(5):
            row = rows.iloc[i]
            p = preset_from_row(space, row, f"k{i}", init="finite-difference")
            back = presets.loads(presets.dumps(p))
            assert back.observer == "kalman" and back.scheme == "euler"
            bg = back.gains_for(traj).broadcast()
            for f in ("q", "r", "q_omega"):
                np.testing.assert_array_equal(bg[f][0], g[f][i])
            assert preset_params(space, back, traj) == {n: float(row[n]) for n in space.names}


def test_kalman_gain_depends_on_q_over_r_only():
    """With q_omega = 0 the steady-state filter depends on rho = q dt^5 U^2 / r: doubling
    q and r (exact in binary) gives the same gains and the same estimate, bit for bit."""
    import smo

    traj = synthetic("constant", duration=1.0, omega0=40.0, fx=[150.0, 150.0, 5.0, 5.0])
    space = SearchSpace.default("kalman")
    a = {"q": [3e7, 1e3], "r": [7.84e-7, 1e-10]}
    b = {"q": [6e7, 4e3], "r": [1.568e-6, 4e-10]}
    ra = smo.observe(traj, space.to_gains(a, traj), init="finite-difference", record=[0, 1])
    rb = smo.observe(traj, space.to_gains(b, traj), init="finite-difference", record=[0, 1])
    np.testing.assert_array_equal(ra.history["fx_hat"], rb.history["fx_hat"])


def test_every_corner_of_the_kalman_space_has_a_stable_steady_state_gain():
    """The default box (q_omega included, and random points inside it) never hits a
    Riccati equation without a stabilising solution, for the shipped car's wheels."""
    import itertools

    from smo import kalman
    from smo.gains import KalmanGains

    space = parse_ranges("kalman", "q_omega")
    bounds = [(p.low, p.high) for p in space.params]
    corners = np.array(list(itertools.product(*bounds)))
    pts = np.vstack([corners, space.sample_random(500, seed=2).to_numpy()])
    g = KalmanGains(q=pts[:, :1], r=pts[:, 1:2], q_omega=pts[:, 2:3])
    for U in (-0.29 / 0.9, -0.3 / 1.2):
        p = kalman.prescale(g, np.full(4, U), 1e-3, len(pts))
        F = np.array([[1.0, 1e-3, 0.0], [0.0, 1.0, 1e-3 * U], [0.0, 0.0, 1.0]])
        closed = F - p.L[:, 0, :].T[:, :, None] * np.array([1.0, 0.0, 0.0])
        assert np.abs(np.linalg.eigvals(closed)).max() < 1.0


def test_kalman_bounds_cover_the_encoders_and_the_shipped_force_rates(simulated):
    """The documented reasons of the default bounds, on the data: r spans the noise-free
    preset to beyond an ABS ring's quantisation variance (2 pi / 48)^2 / 12; q spans from a
    decade below the chicanes' slowest force wander to beyond the mu step's one-sample
    jump, (dF)^2 / dT of the truth."""
    from models.encoder import ENCODERS
    from smo import presets

    q, r = (SearchSpace.default("kalman").param(n) for n in ("q", "r"))
    assert r.low <= presets.load("kalman-ideal").params["r"]
    for enc in ENCODERS.values():
        if enc.counts_per_rev:
            var = (2 * math.pi / enc.counts_per_rev) ** 2 / 12
            assert r.low < var < r.high / 5, enc

    def rate(traj, window):
        k = max(1, round(window / traj.dt))
        return ((traj.fx[k:] - traj.fx[:-k]) ** 2 / (k * traj.dt)).max()

    chicanes = [simulated(s) for s in ("chicane-60", "chicane-80")]
    slow = min(max(rate(t, w) for w in (0.3, 1.0)) for t in chicanes)
    assert 10 * q.low <= slow < 1e4  # the chicanes' wander: ~3e2 N^2/s
    fast = max(rate(simulated(s), 1e-3) for s in ("brake", "mu-step", "drive-cycle"))
    assert 1e8 < fast < q.high  # the mu step: ~6e8 N^2/s in one sample
    assert rate(simulated("brake"), 0.1) > 1e7  # a brake application, 3 kN in ~0.1 s


def test_implicit_scheme_lets_sosmo_tau_go_below_dt():
    euler, implicit = SearchSpace.default("sosmo"), SearchSpace.default("sosmo", scheme="implicit")
    assert euler.param("tau").low >= 2e-3 > implicit.param("tau").low == 1e-4
    assert euler.param("tau").high == implicit.param("tau").high
    assert [p for p in euler.params if p.name != "tau"] == [
        p for p in implicit.params if p.name != "tau"
    ]
    for obs in ("fosmo", "kalman"):
        assert SearchSpace.default(obs) == SearchSpace.default(obs, scheme="implicit")
    assert parse_ranges("sosmo", "alpha=1:2", scheme="implicit").param("tau").low == 1e-4
    # every implicit preset is a point of the implicit space of its observer
    from models.synthetic import synthetic
    from smo import presets
    from tuning.search import preset_params

    tr = synthetic("step", duration=0.1)
    for name in presets.names():
        p = presets.load(name)
        if p.scheme == "implicit":
            space = SearchSpace.default(p.observer, scheme="implicit")
            assert space.outside(preset_params(space, p, tr)) == [], name
