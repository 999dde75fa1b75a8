"""Trajectory container: shapes are validated, files round-trip, bad files are named."""

import numpy as np
import pytest

from models import InputError, Trajectory


def _traj(n=50):
    t = np.arange(n) * 1e-3
    z = np.zeros((n, 4))
    omega = np.full((n, 4), 50.0)
    return Trajectory(
        t=t,
        phi=omega * t[:, None],
        omega=omega,
        fx=z + 10,
        fz=z + 3000,
        drive_torque=z,
        brake_torque=z,
        radius=0.29,
        inertia=0.9,
        vx=np.full(n, 14.5),
        meta={"scenario": "test", "n": n},
    )


def test_roundtrip(tmp_path):
    tr = _traj()
    p = tr.save(tmp_path / "a.npz")
    back = Trajectory.load(p)
    for k, v in tr.to_dict().items():
        if k == "meta":
            assert back.meta == v
        else:
            np.testing.assert_array_equal(getattr(back, k), v)
    assert back.radius.shape == (4,)
    df = tr.to_pandas()
    assert {"t", "vx", "fx_FL", "omega_RR"} <= set(df.columns) and len(df) == 50


def test_bad_shape_names_field():
    tr = _traj()
    with pytest.raises(InputError, match=r"Trajectory.fx must have shape \(50, 4\)"):
        tr.replace(fx=np.zeros((50, 3)))
    with pytest.raises(InputError, match="radius"):
        tr.replace(radius=-1.0)


def test_bad_file_is_named(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        Trajectory.load(bad)
    with pytest.raises(InputError, match="does not exist"):
        Trajectory.load(tmp_path / "missing.npz")
    with pytest.raises(InputError, match=".npz"):
        _traj().save(tmp_path / "x.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz"]  # nothing half-written
