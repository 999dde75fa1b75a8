"""The stepped car (``models.vehicle``) against physics, and its instability checks.

Physics references (independent of the simulation code):
- the wheel spin law ``J dw/dt = Cm - T - r Fx`` (docs/physics.md) from the logged samples;
- Newton for the car: ``m a = sum Fx - F_drag - F_rr`` on a straight road (with
  ``rolling_resistance_on="wheel"`` the rolling resistance is in ``Fx``, no ``- F_rr``);
- a free-rolling wheel carries ``-f_rr Fz`` (the rolling moment on its spin joint);
- friction: ``|a_y| <= mu g`` and the friction ellipse;
- the driver's brief: chicanes hold their speed within +-2 km/h;
- static equilibrium at rest, and the road load at the start (steady rolling).

Full scenarios come from the session's disk-cached ``simulated`` fixture (conftest.py).
"""

import hashlib
import json

import mujoco
import numpy as np
import pytest

from models import SimulationError, simulate, vehicle
from models.car import CAR_XML, GRAVITY
from models.scenarios import Scenario, SpeedPhase
from models.tire import TireParams, rolling_resistance_moment
from models.tire_kernel import TireKernel


@pytest.fixture(scope="module")
def runs(simulated):
    """Full-length runs shared by the physics tests (disk-cached)."""
    return {n: simulated(n) for n in ("chicane-60", "chicane-80", "brake")}


def on_wheel(tr):
    """Whether the run put the rolling-resistance moment on the wheels (models.car)."""
    return tr.meta["car"]["rolling_resistance_on"] == "wheel"


def rolling_load(tr, k=slice(None)):
    """The rolling resistance the road load carries at samples ``k`` [N]: every wheel's
    with it on the body, the free-rolling rears' (through the road) with it on the wheels
    (the fronts' own moment is on their spin joints)."""
    f_rr = tr.meta["car"]["rolling_resistance"]
    return f_rr * (tr.fz[k, 2:].sum(axis=-1) if on_wheel(tr) else tr.fz[k].sum(axis=-1))


def spin_residual(tr, rolling=False):
    """``J (w[k+1]-w[k])/dt - (Cm - T - r Fx)[k]``, shape (N-1, 4) [N m]; ``rolling``:
    minus the rolling-resistance moment of the tire module as well."""
    lhs = tr.inertia * np.diff(tr.omega, axis=0) / tr.dt
    rhs = tr.drive_torque - tr.brake_torque - tr.radius * tr.fx
    if rolling:
        rhs = rhs - rolling_resistance_moment(tr.omega, tr.fz, TireParams(), tr.radius)
    return lhs - rhs[:-1]


@pytest.mark.parametrize("name", ["chicane-60", "chicane-80", "brake"])
def test_wheel_spin_law_holds_within_5_percent(runs, name):
    tr = runs[name]
    res = spin_residual(tr, rolling=on_wheel(tr))
    scale = np.max(tr.radius * np.abs(tr.fx))
    share = np.abs(res).max() / scale
    assert share < 0.05
    # the wheels that carry a force (driven front, braked all) meet it one by one too
    wheels = [0, 1, 2, 3] if name == "brake" else [0, 1]
    per_wheel = np.abs(res[:, wheels]).max(0) / (
        tr.radius[wheels] * np.abs(tr.fx[:, wheels]).max(0)
    )
    assert np.all(per_wheel < 0.05), per_wheel


def test_residual_detects_a_wrong_radius(runs):
    """The law is sharp: a 10 % radius error would show as a > 5 % residual."""
    tr = runs["brake"]
    bad = tr.replace(radius=tr.radius * 1.1)
    res = spin_residual(bad)
    assert np.abs(res).max() / np.max(bad.radius * np.abs(bad.fx)) > 0.05


@pytest.mark.parametrize("name, kmh", [("chicane-60", 60.0), ("chicane-80", 80.0)])
def test_chicanes_hold_their_speed(runs, name, kmh):
    tr = runs[name]
    after = tr.t >= 1.0
    assert np.abs(tr.vx[after] * 3.6 - kmh).max() <= 2.0
    # and they drive the chicane: out by ~3 m and back onto the line
    assert 2.5 < tr.xy[:, 1].max() < 3.6
    assert abs(tr.xy[-1, 1]) < 0.3
    assert tr.duration >= 10.0


def test_brake_deceleration_is_newtons_law(runs):
    tr = runs["brake"]
    car = tr.meta["car"]
    m = car["mass"]
    a = np.gradient(tr.vx, tr.dt)  # measured from the chassis speed
    road = 0.5 * car["air_density"] * car["drag_area"] * tr.vx**2
    if not on_wheel(tr):  # on the body: part of the road load, not of the tire forces
        road = road + car["rolling_resistance"] * tr.fz.sum(axis=1)
    phase = (tr.t > 1.5) & (tr.t < 4.3)  # steady braking
    a_mean = a[phase].mean()
    assert a_mean == pytest.approx(-0.6 * GRAVITY, rel=0.03)  # the scenario's 0.6 g
    newton = ((tr.fx.sum(axis=1) - road) / m)[phase].mean()
    assert a_mean == pytest.approx(newton, rel=0.01)
    # tire forces alone explain it within a few per cent (drag and rolling ~ 3-4 %)
    assert a_mean == pytest.approx((tr.fx.sum(axis=1) / m)[phase].mean(), rel=0.05)
    # the logged body-frame acceleration agrees
    assert tr.ax[phase].mean() == pytest.approx(a_mean, rel=0.01)
    assert np.all(tr.brake_torque >= 0)


def test_lateral_acceleration_within_the_friction_limit(runs):
    tr = runs["chicane-80"]
    assert np.abs(tr.ay).max() <= 1.0 * GRAVITY * 1.02


def test_on_snow_the_chicane_saturates_at_mu_g(simulated):
    """The chicane needs ~4.6 m/s^2 at 80 km/h; snow (mu 0.3) allows 2.9."""
    snowy = simulated("chicane-80", surface="snow", duration=7.0)
    mu = 0.3
    ay = np.abs(snowy.ay)
    assert ay.max() <= mu * GRAVITY * 1.05
    assert ay.max() > 0.8 * mu * GRAVITY  # it does use the grip it has
    fxy = np.hypot(snowy.fx, snowy.fy)
    assert np.all(fxy <= mu * snowy.fz * 1.0 + 1e-6)  # friction ellipse, D = 1


def test_trajectory_contents_and_meta(runs):
    tr = runs["chicane-60"]
    assert tr.n == 12001 and tr.dt == pytest.approx(1e-3)
    np.testing.assert_allclose(tr.radius, 0.29)
    np.testing.assert_allclose(tr.inertia, 0.9, rtol=1e-12)
    for f in ("fy", "slip_ratio", "slip_angle", "steer", "xy", "ax", "ay"):
        assert getattr(tr, f) is not None
    m = tr.meta
    assert m["scenario"] == "chicane-60" and m["dt"] == 1e-3 and m["seed"] == 0
    assert m["mujoco_version"] == mujoco.__version__
    assert m["model_sha256"] == hashlib.sha256(CAR_XML.read_bytes()).hexdigest()
    assert m["scenario_params"]["speed"] == pytest.approx(60 / 3.6)
    assert "tire_path" not in m  # one tire law
    json.dumps(m)
    # phi is the integral of omega (semi-implicit Euler: phi[k+1] = phi[k] + dt w[k+1])
    np.testing.assert_allclose(np.diff(tr.phi, axis=0), tr.dt * tr.omega[1:], atol=1e-12)


def test_at_rest_the_logged_loads_sum_to_m_g(simulated):
    tr = simulated("straight-60", speed=0.0, duration=1.0)
    np.testing.assert_allclose(tr.fz[-100:].sum(axis=1), 1200 * GRAVITY, rtol=1e-4)
    assert np.abs(tr.vx).max() < 1e-3  # no drive, no creep
    assert np.abs(tr.fx).max() < 1.0


def test_rolling_resistance_on_the_wheel_is_the_only_extra_term(simulated):
    """In ``"wheel"`` mode the spin-law residual is -M_rr = -f_rr fz r (tire module)."""
    tr = simulated("straight-60", duration=2.0, rolling_resistance_on="wheel")
    m_rr = rolling_resistance_moment(tr.omega, tr.fz, TireParams(), tr.radius)[:-1]
    res = spin_residual(tr)
    assert np.abs(m_rr).max() > 5.0  # ~10 N m per wheel: a real term
    np.testing.assert_allclose(res, -m_rr, atol=0.05 * np.abs(m_rr).max())
    # and the car now coasts down on its free-rolling rear wheels' tire force
    assert tr.fx[-1000:, 2:].mean() < -0.5 * 0.012 * tr.fz[-1000:, 2:].mean()


def test_a_free_rolling_wheel_carries_minus_f_rr_fz_at_constant_speed(simulated):
    """Constant 60 km/h on a straight: the rear wheels have no torque, so their spin law
    J dw/dt = -r Fx - f_rr Fz r at dw/dt = 0 gives Fx = -f_rr Fz (-29 N at the rears'
    2.4 kN; -40 N would be a 3.3 kN front wheel's);
    the driven fronts push drag plus their own and the rears' rolling resistance, and the
    four contact forces together balance the drag alone. With ``"body"`` the rears carry
    nothing."""
    tr = simulated("straight-60", duration=2.0, rolling_resistance_on="wheel")
    car = tr.meta["car"]
    f_rr = car["rolling_resistance"]
    late = tr.t > 1.0
    rear_fx, rear_fz = tr.fx[late, 2:].mean(axis=0), tr.fz[late, 2:].mean(axis=0)
    np.testing.assert_allclose(rear_fx, -f_rr * rear_fz, rtol=0.02)
    assert -32.0 < rear_fx.mean() < -26.0  # 0.012 x 2.43 kN
    drag = 0.5 * car["air_density"] * car["drag_area"] * tr.vx[late] ** 2
    assert tr.fx[late].sum(axis=1).mean() == pytest.approx(drag.mean(), rel=0.03)
    body = simulated("straight-60", duration=2.0, rolling_resistance_on="body")
    assert np.abs(body.fx[body.t > 1.0, 2:]).max() < 1.0


def test_braking_to_standstill_does_not_chatter(simulated):
    """The smooth brake law stops the car without torque reversals or a rolling-back wheel."""
    sc = Scenario("stop", "brake to standstill", 4.0, 8.0, phases=(SpeedPhase(0.2, -4.0, 0.0),))
    tr = simulated(sc)
    stopped = tr.t > 2.5
    assert np.abs(tr.vx[stopped]).max() < 0.05  # [m/s]
    assert tr.omega.min() >= 0.0 and np.all(tr.brake_torque >= 0.0)
    # omega decays monotonically once stopped: no stick-slip oscillation
    assert np.all(np.diff(tr.omega[stopped], axis=0) <= 1e-9)
    res = spin_residual(tr)
    assert np.abs(res).max() < 0.05 * np.max(tr.radius * np.abs(tr.fx))


def test_mu_step_acts_per_wheel_where_the_patch_starts(simulated):
    """The driven front wheels meet the wet patch when their hub reaches x = 60 m; at
    nearly the same force the slip grows by more than 1/mu_wet (Pacejka's similarity)."""
    tr = simulated("mu-step", duration=4.5)
    x_front = tr.xy[:, 0] + 1.0  # front axle 1.0 m ahead of the CoM (car.xml), straight
    k = np.abs(tr.slip_ratio[:, 0])
    steady = tr.t > 2.0  # after the start of the acceleration ramp
    ratio = k[1:] / np.maximum(k[:-1], 1e-12)
    jump = int(np.argmax(steady[1:] & (ratio > 1.02)))
    assert x_front[jump] == pytest.approx(60.0, abs=0.1)  # one step: ~0.02 m
    assert k[jump + 300] / k[jump - 50] > 1 / 0.7
    # nothing happens before the hub reaches the patch (x of the step after: 1 ms later)
    assert np.all(ratio[steady[1:] & (x_front[1:] < 60.0)] < 1.001)


def test_mu_noise_is_seeded(simulated):
    a = simulated("straight-60", duration=1.0, mu_noise=0.1, seed=1)
    b = simulate("straight-60", cache=False, duration=1.0, mu_noise=0.1, seed=1)
    c = simulated("straight-60", duration=1.0, mu_noise=0.1, seed=2)
    np.testing.assert_array_equal(a.slip_ratio, b.slip_ratio)
    assert not np.array_equal(a.slip_ratio, c.slip_ratio)


def test_start_is_steady_rolling(runs):
    """Before the chicane (first second, straight, constant speed) the car is in
    equilibrium from t = 0: no start-up slip transient in the forces or the spin."""
    tr = runs["chicane-60"]
    first = tr.t < 1.0
    fx = tr.fx[first, :2]
    assert np.ptp(fx, axis=0).max() < 0.02 * np.abs(fx).mean()
    assert np.ptp(tr.omega[first], axis=0).max() < 1e-3 * tr.omega[0].mean()
    # and the driven wheels' force balances the road load (drag, rolling) at 60 km/h:
    # their own rolling moment is on the wheel, the rears' comes through the road
    car = tr.meta["car"]
    v = tr.vx[0]
    road = 0.5 * car["air_density"] * car["drag_area"] * v**2
    road += rolling_load(tr, 0)
    assert fx[0].sum() == pytest.approx(road, rel=0.02)


@pytest.mark.parametrize("road", ["dry", "wet", "snow", "ice"])
def test_start_is_steady_rolling_on_every_surface(simulated, road):
    """On every surface the first 0.5 s (straight, constant 60 km/h) is in equilibrium:
    each driven wheel pushes half the road load (drag + rolling resistance) from t = 0
    and the wheels do not spin up or down. The start slip must come from the Magic
    Formula itself: on ice (mu 0.1) the needed 1.7 % slip is already on the bend of the
    curve, where a linear guess gives 3.5 % too little force and a 0.1 s transient."""
    tr = simulated("chicane-60", surface=road, duration=0.5)
    car = tr.meta["car"]
    v = tr.vx[0]
    f_rr = car["rolling_resistance"]
    road_load = 0.5 * car["air_density"] * car["drag_area"] * v**2 + rolling_load(tr, 0)
    fx = tr.fx[:, :2]  # driven front wheels, (N, 2)
    np.testing.assert_allclose(fx, road_load / 2, rtol=0.01)  # atol 0
    if on_wheel(tr):  # free rolling: -f_rr Fz with the moment on the wheel, else nothing
        np.testing.assert_allclose(tr.fx[:, 2:], -f_rr * tr.fz[:, 2:], rtol=0.01)
    else:
        assert np.all(np.abs(tr.fx[:, 2:]) < 0.01 * road_load)
    # J domega/dt = Cm - T - r fx - f_rr fz r: an imbalance of 1 % of r fx ~0.2 rad/s^2
    domega = np.gradient(tr.omega, tr.t, axis=0)
    assert np.abs(domega).max() < 0.5


# -- instability ---------------------------------------------------------------------------
def test_wheel_off_the_ground_raises_with_time_and_cause(isolated_cache):
    with pytest.raises(SimulationError, match=r"wheel \w\w off the ground.*t = \d+\.\d+ s"):
        # a 10 m radius turn at 72 km/h with mu 1.5: 40 m/s^2 asked, the car tips over
        simulate(
            "straight-60",
            path={"kind": "Turn", "radius": 10.0, "start": 5.0},
            mu=1.5,
            speed=20.0,
            duration=1.0,
        )
    assert not isolated_cache.exists()


def test_non_finite_state_raises_with_time(monkeypatch, isolated_cache, tmp_path):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to ./MUJOCO_LOG.TXT
    orig = TireKernel.step
    calls = {"n": 0}

    def blow_up(self, *args, **kwargs):
        out = orig(self, *args, **kwargs)
        calls["n"] += 1
        if calls["n"] > 250:
            out[0] = np.nan  # fx, in the log slot the step writes into
        return out

    monkeypatch.setattr(TireKernel, "step", blow_up)
    # the NaN force is caught in the log itself (MuJoCo >= 4.2 keeps the state finite)
    with pytest.raises(SimulationError, match=r"non-finite fx of wheel FL .*t = 0\.25\d* s"):
        simulate("straight-60", duration=1.0)
    assert not isolated_cache.exists()


# every logged signal: the wheel log slots, then sensor columns (phi, omega, chassis)
_SIGNALS = [("w", s, j) for s in range(7) for j in (0, 3)] + [
    ("sd", c, None) for c in (0, 5, 8, 12, 20, 27)
]


@pytest.mark.parametrize("kind, idx, wheel", _SIGNALS)
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_non_finite_value_in_any_logged_signal_raises(
    monkeypatch, isolated_cache, kind, idx, wheel, value
):
    """NaN or inf written into one log entry at step 123 is named, with wheel and time,
    and nothing reaches the cache, whatever MuJoCo does with it."""

    orig = vehicle.VehicleRun.step

    def poison(self, k):
        orig(self, k)
        if k == 123:
            if kind == "w":
                self.log_w[k, idx, 0, wheel] = value
            else:
                self.log_sd[k, 0, idx] = value

    monkeypatch.setattr(vehicle.VehicleRun, "step", poison)
    if kind == "w":
        what = rf"{vehicle._WHEEL_LOG[idx]} of wheel {vehicle.WHEELS[wheel]}"
    else:
        what = r"(phi|omega) of wheel \w\w|steer\[\d\]|chassis|rear axle"
    with pytest.raises(SimulationError, match=rf"non-finite ({what}) .* t = 0\.123 s"):
        simulate("straight-60", duration=0.3)
    assert not isolated_cache.exists()


def test_a_non_finite_value_in_the_last_rows_raises(monkeypatch, isolated_cache):
    """Rows after the last periodic check are checked at the end of the run."""

    orig = vehicle.VehicleRun.step

    def poison(self, k):
        orig(self, k)
        if k == self.nstep - 1:
            self.log_w[k, 1, 0, 2] = np.nan  # fx of RL in the very last row

    monkeypatch.setattr(vehicle.VehicleRun, "step", poison)
    with pytest.raises(SimulationError, match=r"non-finite fx of wheel RL .*t = 0\.305 s"):
        simulate("straight-60", duration=0.305)
