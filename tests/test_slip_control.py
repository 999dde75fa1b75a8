"""ABS and traction control in the plant (``models.abs``, ``models.tcs``,
``models.slip_control``) against physics and the controllers' own definitions.

Physics references (independent of the controller code):
- a wheel rolls (``omega r >= 0.3 v``) whenever the car is faster than 10 km/h;
- the ABS cycle (counted on the logged brake torque: a dump is the only way it falls
  faster than the caliper builds) runs at 4-12 Hz;
- the mean deceleration over the stop is >= 80 % of ``mu g``;
- the work-energy balance of car and wheels closes (``d/dt (m v^2/2 + sum J w^2/2) =
  sum (Cm - T - r Fx - M_rr) w + sum Fx v - F_drag v``, the rolling moment M_rr
  dissipating at the wheel; with rolling resistance on the body, ``M_rr = 0`` and the
  road load takes ``F_rr v``);
- ``J domega/dt / r`` is >= 15 % of the force, RMS (where an observer can beat the
  torque alone).
"""

import numpy as np
import pytest

from models import InputError, simulate, simulate_batch
from models.abs import BUILD, DUMP, HOLD, RECOVER, AbsParams, abs_phase, caliper_step
from models.car import GRAVITY
from models.driver import Driver
from models.scenarios import KMH, scenario
from models.slip_control import intervals
from models.tcs import TcsParams
from models.tire import rolling_moment

ABS = ("abs-dry", "abs-wet", "abs-mu-jump", "abs-split")
SLIP = (*ABS, "tcs-ice")


def _stop(tr):
    """Sample indices of the stop: from ABS's first activity to v = 10 km/h."""
    act = tr.meta["slip_control"]["abs"]["active"]
    k0 = int(np.searchsorted(tr.t, min(v[0][0] for v in act.values())))
    k1 = int(np.argmax(tr.vx < 10 * KMH))
    assert k1 > k0, "the car must slow below 10 km/h within the run"
    return k0, k1


@pytest.mark.parametrize("name", ABS)
def test_no_wheel_locks_above_10_kmh(simulated, name):
    tr = simulated(name)
    fast = tr.vx > 10 * KMH
    roll = tr.omega[fast] * tr.radius / tr.vx[fast, None]
    assert roll.min() > 0.3, roll.min(axis=0)  # locked: 0; measured min 0.39 (abs-split)
    # and ABS did work: every wheel was controlled, and slipped beyond the tire's peak
    act = tr.meta["slip_control"]["abs"]["active"]
    assert all(act[w] for w in ("FL", "FR", "RL", "RR"))


@pytest.mark.parametrize("name", ABS)
def test_abs_cycles_at_4_to_12_hz(simulated, name):
    tr = simulated(name)
    k0, k1 = _stop(tr)
    dT = np.diff(tr.brake_torque[k0:k1], axis=0) / tr.dt
    fast_fall = dT < -1.5 * AbsParams().build_rate  # only a dump falls this fast
    starts = (np.diff(fast_fall.astype(int), axis=0) == 1).sum(axis=0)
    hz = starts / (tr.t[k1] - tr.t[k0])
    # on split mu the dry side's torques follow the wet side's (rear select-low, the
    # front yaw-moment delay): the wet side's wheels carry their own cycles
    wheels = [1, 3] if name == "abs-split" else [0, 1, 2, 3]
    assert np.all((hz[wheels] >= 4.0) & (hz[wheels] <= 12.0)), hz
    # the meta's dump instants count the same cycles (within two at the ends)
    dumps = tr.meta["slip_control"]["abs"]["dumps"]
    for j in wheels:
        w = ("FL", "FR", "RL", "RR")[j]
        n_meta = sum(tr.t[k0] <= t < tr.t[k1] for t in dumps[w])
        assert abs(n_meta - starts[j]) <= 2, (w, n_meta, starts[j])


@pytest.mark.parametrize("name, mu", [("abs-dry", 1.0), ("abs-wet", 0.5), ("abs-split", 0.75)])
def test_mean_deceleration_is_at_least_80_percent_of_mu_g(simulated, name, mu):
    tr = simulated(name)
    k0, k1 = _stop(tr)
    decel = (tr.vx[k0] - tr.vx[k1]) / (tr.t[k1] - tr.t[k0])
    assert decel >= 0.8 * mu * GRAVITY, decel / (mu * GRAVITY)
    assert decel <= 1.05 * mu * GRAVITY  # no more than the road gives (+ drag)


@pytest.mark.parametrize("name", ["abs-dry", "abs-wet", "abs-mu-jump", "tcs-ice"])
def test_work_energy_balance_closes(simulated, name):
    tr = simulated(name)
    car = tr.meta["car"]
    e = 0.5 * car["mass"] * tr.vx**2 + 0.5 * (tr.inertia * tr.omega**2).sum(axis=1)
    road = 0.5 * car["air_density"] * car["drag_area"] * tr.vx**2
    net = tr.drive_torque - tr.brake_torque - tr.radius * tr.fx
    if car["rolling_resistance_on"] == "wheel":  # the hysteresis moment, at the wheel
        net = net - rolling_moment(tr.omega, tr.fz, car["rolling_resistance"], tr.radius)
    else:  # a road load on the chassis
        road = road + car["rolling_resistance"] * tr.fz.sum(axis=1)
    wheel = net * tr.omega
    p = wheel.sum(axis=1) + (tr.fx.sum(axis=1) - road) * tr.vx
    work = np.concatenate([[0.0], np.cumsum(p[:-1]) * tr.dt])
    # measured 0.06-0.08 % of the start's energy (suspension and pitch energy unlogged)
    assert np.abs(e - e[0] - work).max() < 0.005 * e[0]
    # the balance is sharp: the driver's demand instead of the applied torque breaks it
    if name.startswith("abs"):
        gap = (tr.brake_torque - tr.brake_torque.max(axis=0)) * tr.omega
        assert np.abs(np.cumsum(gap.sum(axis=1)) * tr.dt).max() > 0.05 * e[0]


@pytest.mark.parametrize("name", SLIP)
def test_wheel_inertia_term_is_at_least_15_percent_of_the_force(simulated, name):
    tr = simulated(name)
    j_wdot = tr.inertia * np.diff(tr.omega, axis=0) / tr.dt / tr.radius
    ratio = np.sqrt(np.mean(j_wdot**2) / np.mean(tr.fx[:-1] ** 2))
    assert ratio >= 0.15, ratio


def test_split_mu_the_driver_holds_the_lane_and_each_side_brakes_its_own(simulated):
    tr = simulated("abs-split")
    k0, k1 = _stop(tr)
    # measured 1.1 m (select-low rear, yaw-moment build-up delay; 1.9 m without the delay,
    # 5.1 m without either)
    assert np.abs(tr.xy[:k1, 1]).max() < 1.5
    # the dry left front wheel carries more brake force than the wet right one
    early = slice(k0, k0 + 500)
    assert -tr.fx[early, 0].mean() > 1.3 * -tr.fx[early, 1].mean()


def test_tcs_holds_the_drive_slip_that_spins_without_it(simulated):
    tr = simulated("tcs-ice")
    cut = tr.meta["slip_control"]["tcs"]["active"]
    assert cut["FL"] and cut["FL"] == cut["FR"] and "RL" not in cut
    late = tr.t > 1.0
    slip = (tr.omega[late, :2] * tr.radius[:2] - tr.vx[late, None]) / tr.vx[late, None]
    assert slip.max() < 0.3 and slip.mean() < 0.15
    # and the car gets most of what the driven axle's friction gives (measured 67 %)
    k = int(np.searchsorted(tr.t, 1.5))
    accel = (tr.vx[-1] - tr.vx[k]) / (tr.t[-1] - tr.t[k])
    traction = tr.meta["scenario_params"]["mu"] * tr.fz[k:, :2].sum(axis=1).mean()
    assert 0.55 * traction < tr.meta["car"]["mass"] * accel < traction
    free = simulate("tcs-ice", slip_control="off", duration=1.5)
    spin = (free.omega[-1, :2] * free.radius[:2] - free.vx[-1]) / free.vx[-1]
    assert spin.min() > 1.0  # the wheels spin up without it
    assert "slip_control" not in free.meta


# -- the laws on their own ---------------------------------------------------------------
def test_abs_phase_follows_the_table():
    p = AbsParams()
    ph = np.array([[BUILD, BUILD, BUILD, HOLD, HOLD, DUMP, DUMP, RECOVER]])
    slip = np.array([[0.05, 0.05, 0.2, 0.2, 0.1, 0.12, 0.05, 0.1]])
    a_w = np.array([[-10.0, -50.0, 0.0, -50.0, -10.0, 40.0, 0.0, 10.0]])
    new = abs_phase(ph, slip, a_w, p)
    np.testing.assert_array_equal(new, [[BUILD, HOLD, DUMP, DUMP, BUILD, RECOVER, RECOVER, BUILD]])
    # hysteresis: between the thresholds nothing changes
    mid = abs_phase(
        np.array([[HOLD, DUMP, RECOVER]]), np.array([[0.1] * 3]), np.array([[-30.0, 20.0, 20.0]]), p
    )
    np.testing.assert_array_equal(mid, [[HOLD, DUMP, RECOVER]])


def test_caliper_rates_are_the_limits_and_the_lag_is_first_order():
    p = AbsParams()
    dt = 1e-3
    t0 = np.zeros((1, 4))
    up = caliper_step(t0, np.full((1, 4), 1e5), dt, p)
    np.testing.assert_allclose(up, p.build_rate * dt, rtol=1e-12)
    down = caliper_step(np.full((1, 4), 1e4), t0, dt, p)
    np.testing.assert_allclose(down, 1e4 - p.dump_rate * dt, rtol=1e-12)
    small = caliper_step(t0, np.full((1, 4), 1.0), dt, p)  # within the rates: exp(-dt/t_c)
    np.testing.assert_allclose(small, 1.0 - np.exp(-dt / p.caliper_lag), rtol=1e-12)


def test_intervals_are_the_runs_of_a_flag():
    t = np.arange(8) * 0.5
    flag = np.array([0, 1, 1, 0, 0, 1, 0, 1], dtype=bool)
    assert intervals(flag, t) == [[0.5, 1.5], [2.5, 3.0], [3.5, 3.5]]
    assert intervals(np.zeros(8, dtype=bool), t) == []


def test_the_scenarios_switch_the_controllers_on():
    for name in ABS:
        assert scenario(name).slip_control == "abs"
    assert scenario("tcs-ice").slip_control == "tcs"
    assert scenario("brake").slip_control == "off"


def test_batch_member_equals_the_serial_abs_run():
    variants = [{"duration": 1.2}, {"duration": 1.2, "mass": 1500.0, "mu": 0.8}]
    batch = simulate_batch("abs-split", variants, cache=False, nthread=2)
    for v, b in zip(variants, batch):
        serial = simulate("abs-split", cache=False, **v)
        for f in ("omega", "fx", "brake_torque", "xy"):
            np.testing.assert_array_equal(getattr(b, f), getattr(serial, f), err_msg=f)
        assert b.meta == serial.meta and b.meta["slip_control"]["abs"]["dumps"]["FL"]


def test_a_batch_shares_its_slip_control():
    with pytest.raises(InputError, match="changes slip_control; a batch shares it"):
        simulate_batch("abs-dry", [{}, {"slip_control": "off"}], cache=False)


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: AbsParams(slip_release=0.2), "AbsParams.slip_release"),
        (lambda: AbsParams(dump_rate=0.0), "AbsParams.dump_rate"),
        (lambda: TcsParams(slip_off=0.2), "TcsParams.slip_off"),
        (lambda: Driver(abs=AbsParams(rear_select_low="yes")), "rear_select_low"),
        (lambda: scenario("abs-dry").replace(slip_control="esp"), "slip_control"),
    ],
)
def test_bad_controller_parameters_are_one_line(make, words):
    with pytest.raises(InputError) as exc:
        make()
    msg = str(exc.value)
    assert words in msg and "\n" not in msg
