"""Driver functions against closed forms: torque split, brake law, anti-windup, pursuit."""

import numpy as np
import pytest

from models.driver import (
    PathFollowerParams,
    SpeedControllerParams,
    brake_torque,
    pure_pursuit,
    speed_control,
    split_torque,
)
from models.errors import InputError

P = SpeedControllerParams()


def test_open_differential_and_brake_split():
    tau = np.array([800.0, -1000.0, 0.0])
    cm, t_cmd = split_torque(tau, P)
    np.testing.assert_allclose(cm[0], [400, 400, 0, 0])  # equal torque FL/FR, rear free
    np.testing.assert_allclose(t_cmd[0], 0)
    np.testing.assert_allclose(cm[1], 0)
    np.testing.assert_allclose(t_cmd[1], [350, 350, 150, 150])  # 70/30 front/rear
    np.testing.assert_allclose(cm[2], 0)
    np.testing.assert_allclose(t_cmd[2], 0)


def test_brake_law_is_smooth_and_saturates():
    t_cmd = np.full((1, 4), 500.0)
    omega = np.array([[0.0, 0.5, 20.0, 80.0]])
    T = brake_torque(t_cmd, omega, 1.0)
    assert T[0, 0] == 0.0  # no torque at standstill: nothing to chatter
    assert T[0, 1] == pytest.approx(500 * np.tanh(0.5))
    np.testing.assert_allclose(T[0, 2:], 500.0, rtol=1e-12)  # full torque when rolling


def _ctrl(v, v_ref, integ, params=P, mass=1200.0):
    return speed_control(
        np.atleast_1d(v),
        np.atleast_1d(v_ref),
        np.zeros(1),
        np.atleast_1d(integ),
        1e-3,
        mass=np.array([mass]),
        radius=0.29,
        road_load=np.zeros(1),
        wheel_inertia=3.6,
        params=params,
    )


def test_pi_law_unsaturated():
    tau, integ = _ctrl(10.0, 10.5, 0.2)
    a_cmd = P.kp * 0.5 + P.ki * 0.2
    assert tau[0] == pytest.approx(0.29 * 1200 * a_cmd + 3.6 / 0.29 * a_cmd)
    assert integ[0] == pytest.approx(0.2 + 1e-3 * 0.5)


def test_anti_windup_freezes_the_integrator_while_saturated():
    tau, integ = _ctrl(10.0, 30.0, 1.0)  # asks for far more than max_drive_torque
    assert tau[0] == P.max_drive_torque
    assert integ[0] == 1.0
    tau, integ = _ctrl(30.0, 10.0, -1.0)  # far more braking than available
    assert tau[0] == -P.max_brake_torque
    assert integ[0] == -1.0
    # saturated, but the error drives out of saturation: integrate
    tau, integ = _ctrl(10.0, 9.0, 10.0)
    assert tau[0] == P.max_drive_torque and integ[0] == pytest.approx(10.0 - 1e-3)


class _Circle:
    """y(x) of a circle of radius R tangent to the x axis at the origin (turning left)."""

    def __init__(self, R):
        self.R = R

    def lateral(self, x):
        return self.R - np.sqrt(self.R**2 - x**2)


@pytest.mark.parametrize("R", [30.0, 80.0, 300.0])
def test_pure_pursuit_on_a_circle_steers_the_kinematic_angle(R):
    """Target on the circle through the rear axle: curvature 2 sin(a)/l_d = 1/R exactly."""
    L = 2.5
    delta = pure_pursuit(
        np.zeros(1),
        np.zeros(1),
        np.zeros(1),
        np.array([15.0]),
        _Circle(R),
        L,
        PathFollowerParams(max_steer=1.0),
    )
    assert delta[0] == pytest.approx(np.arctan(L / R), rel=1e-9)


def test_pure_pursuit_limits_and_symmetry():
    pp = PathFollowerParams(max_steer=0.1)

    class Offset:
        def lateral(self, x):
            return np.full_like(x, -5.0)

    d = pure_pursuit(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), Offset(), 2.5, pp)
    assert d[0] == -0.1  # clipped, towards the path (right)


def test_parameter_validation():
    own = r"^SpeedControllerParams\."
    with pytest.raises(InputError, match=own + r"brake_front_share .* in \[0, 1\], got 1\.5$"):
        SpeedControllerParams(brake_front_share=1.5)
    with pytest.raises(InputError, match=own + r"brake_omega .* > 0 rad/s, got 0\.0$"):
        SpeedControllerParams(brake_omega=0.0)
    with pytest.raises(InputError, match=own + r"kp must be a finite number >= 0 1/s, got -1\.0$"):
        SpeedControllerParams(kp=-1.0)
