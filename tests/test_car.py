"""The MJCF car against statics: loads at rest, names, inertia, mass variants, bad files.

These tests drive MuJoCo directly (no tire forces, no driver): a car standing on a
frictionless road must carry its weight m g on the four contacts, split front/rear by
the moment balance about the CoM, with its suspension at the designed ride height.
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from models.car import CAR_XML, CORNERS, GRAVITY, CarLayout, CarParams, build_model
from models.errors import InputError


def _settle(model: mujoco.MjModel, seconds: float = 1.5) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return data


@pytest.fixture(scope="module", params=[1200.0, 1450.0], ids=["m1200", "m1450"])
def settled(request):
    model = build_model(CarParams(mass=request.param))
    return request.param, model, _settle(model)


def test_total_mass_is_the_requested_mass(settled):
    mass, model, _ = settled
    assert mujoco.mj_getTotalmass(model) == pytest.approx(mass, rel=1e-12)


def test_normal_loads_at_rest_sum_to_m_g(settled):
    mass, model, data = settled
    fz = np.array([data.sensor(f"{c}_fz").data[0] for c in CORNERS])
    assert np.all(fz > 0)
    # static: the contacts carry the whole weight (rtol 1e-4: the residual settling motion)
    assert fz.sum() == pytest.approx(mass * GRAVITY, rel=1e-4)
    # left/right symmetric car
    assert fz[0] == pytest.approx(fz[1], rel=1e-6)
    assert fz[2] == pytest.approx(fz[3], rel=1e-6)


def test_front_rear_split_is_the_moment_balance_about_the_com(settled):
    mass, model, data = settled
    fz = np.array([data.sensor(f"{c}_fz").data[0] for c in CORNERS])
    x_com = data.subtree_com[model.body("chassis").id][0]  # whole car's CoM
    x_contact = np.array([data.site(f"{c}_hub").xpos[0] for c in CORNERS])
    # sum of moments of the normal loads about the CoM vanishes (lever arms ~1-1.5 m)
    moment = np.sum(fz * (x_contact - x_com))
    assert abs(moment) < 1e-4 * mass * GRAVITY
    front = (x_com - x_contact[2]) / (x_contact[0] - x_contact[2])
    assert (fz[0] + fz[1]) / fz.sum() == pytest.approx(front, rel=1e-4)


def test_static_ride_height_is_the_design_point(settled):
    """Spring references follow the mass: q = 0 and the hub ~ r above the road at rest."""
    _, model, data = settled
    for c in CORNERS:
        assert abs(data.joint(f"{c}_susp").qpos[0]) < 2e-3  # [m]
        assert data.site(f"{c}_hub").xpos[2] == pytest.approx(0.29, abs=2e-3)


def test_layout_resolves_names_and_the_spin_inertia():
    model = build_model(CarParams())
    lay = CarLayout.of(model)
    # the wheel's inertia about its own hinge axis (issue: ~0.9 kg m^2)
    np.testing.assert_allclose(lay.inertia, 0.9, rtol=1e-12)
    assert lay.wheelbase == pytest.approx(2.5)
    for c in CORNERS:
        j = model.joint(f"{c}_spin")
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(j.axis, [0, 1, 0])
        geom = model.geom(f"{c}_tire")
        assert geom.condim[0] == 1  # frictionless: the contact carries only the normal load
    assert model.joint("fl_steer").type[0] == mujoco.mjtJoint.mjJNT_HINGE
    assert model.joint("root").type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_mass_at_or_below_the_unsprung_mass_is_refused(tmp_path):
    # a model whose hubs weigh 150 kg each: 4 x (12 + 150 + 15) = 708 kg unsprung
    heavy = tmp_path / "heavy.xml"
    heavy.write_text(CAR_XML.read_text().replace('mass="8"', 'mass="150"'))
    with pytest.raises(InputError, match=r"mass must be > the unsprung mass 708 kg of heavy"):
        build_model(CarParams(mass=700.0), heavy)
    with pytest.raises(
        InputError, match=r"^CarParams\.mass must be a finite number in \[500, 3000\] kg, got 0\.0$"
    ):
        CarParams(mass=0.0)
    with pytest.raises(
        InputError,
        match=r"^CarParams\.radius must be a finite number in \[0\.2, 0\.4\] m, got -0\.3$",
    ):
        CarParams(radius=-0.3)
    with pytest.raises(InputError, match=r"^CarParams\.air_density must be .* got nan$"):
        CarParams(air_density=float("nan"))


def test_missing_mjcf_names_the_file(tmp_path):
    missing = tmp_path / "nope.xml"
    with pytest.raises(InputError, match="nope.xml") as exc:
        build_model(CarParams(), missing)
    assert "\n" not in str(exc.value)


def test_malformed_mjcf_names_the_file_and_mujocos_message(tmp_path):
    bad = tmp_path / "broken_car.xml"
    bad.write_text(CAR_XML.read_text()[:-40])  # cut: unclosed tags
    with pytest.raises(InputError, match="broken_car.xml") as exc:
        build_model(CarParams(), bad)
    msg = str(exc.value)
    assert "not valid MJCF" in msg and "XML" in msg  # MuJoCo's parser message is quoted
    assert "\n" not in msg


def test_mjcf_without_the_car_names_is_refused(tmp_path):
    other = tmp_path / "box.xml"
    other.write_text(
        "<mujoco><worldbody><body name='chassis'><freejoint/>"
        "<geom size='1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(InputError, match="box.xml"):
        build_model(CarParams(), other)


def test_shipped_xml_is_package_data():
    assert CAR_XML == Path(__file__).parents[1] / "models" / "car.xml"
    assert CAR_XML.is_file()
