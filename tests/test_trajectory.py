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


# -- a file is validated whole on load: one line per failure, naming the key ----------------
def _arrays(n=50):
    d = {k: v for k, v in _traj(n).to_dict().items() if k != "meta"}
    d["meta"] = np.array('{"scenario": "test"}')
    return d


def _with(d, key, value):
    d = dict(d)
    if value is None:
        d.pop(key)
    else:
        d[key] = value
    return d


def _nan_at(d, key, index, value=np.nan):
    v = np.array(d[key], dtype=float)
    v[index] = value
    return _with(d, key, v)


def _t_dup(d):
    t = d["t"].copy()
    t[20] = t[19]
    return _with(d, "t", t)


def _t_uneven(d, rel):
    t = d["t"].copy()
    t[21:] += rel * 1e-3  # step 20->21 is (1 + rel) dt
    return _with(d, "t", t)


D = _arrays()
BAD_FILES = {
    "missing key": (_with(D, "fx", None), "is missing trajectory arrays: fx"),
    "unknown key": (_with(D, "Fx", D["fx"]), "unknown array 'Fx'; a trajectory file holds t, phi"),
    "(N, 4) shape": (_with(D, "fx", D["fx"][:, :3]), "fx must have shape (50, 4)"),
    "(N,) shape": (_with(D, "vx", D["vx"][:-1]), "vx must have shape (50,)"),
    "(4,) shape": (_with(D, "radius", np.full((2, 2), 0.29)), "radius must have shape (4,)"),
    "scalar radius": (_with(D, "radius", np.array(0.29)), "radius must have shape (4,)"),
    "N < 2": (
        {k: (v[:1] if v.ndim and v.shape[0] == 50 else v) for k, v in D.items()},
        "t must have shape (N,) with N >= 2, got (1,)",
    ),
    "strings": (_with(D, "t", np.array(["a"] * 50)), "t must hold real numbers, got dtype <U1"),
    "complex": (_with(D, "omega", D["omega"] + 1j), "omega must hold real numbers"),
    "nan": (_nan_at(D, "phi", (7, 2)), "phi must be finite, got nan at sample 7 (t = 0.007 s)"),
    "inf optional": (
        _with(D, "fy", np.where(np.arange(50)[:, None] == 3, np.inf, np.zeros((50, 4)))),
        "fy must be finite, got inf at sample 3",
    ),
    "nan t": (_nan_at(D, "t", 0), "t must be finite, got nan at sample 0"),
    "inf radius": (_nan_at(D, "radius", 1, np.inf), "radius must be finite, got inf at wheel 1"),
    "zero inertia": (_nan_at(D, "inertia", 2, 0.0), "inertia must be > 0 on every wheel"),
    "repeated t": (_t_dup(D), "t must be strictly increasing; step 19->20 at t = 0.019 s is 0 s"),
    "reversed t": (_with(D, "t", D["t"][::-1].copy()), "t must be strictly increasing"),
    "uneven t": (
        _t_uneven(D, 1e-5),
        "t must be evenly spaced (every step within 1e-06 of the median step 0.001 s); step 20->21",
    ),
    "meta not JSON": (
        _with(D, "meta", np.array("{oops")),
        "meta must be a JSON object, got invalid",
    ),
    "meta a list": (_with(D, "meta", np.array("[1, 2]")), "meta must be a JSON object, got a list"),
    "meta numbers": (
        _with(D, "meta", np.arange(3)),
        "meta must be a JSON object stored as one string, got an array of dtype int64",
    ),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_bad_file_is_one_line_naming_the_key_and_what_is_expected(case, tmp_path):
    arrays, words = BAD_FILES[case]
    f = tmp_path / "x.npz"
    np.savez(f, **arrays)
    with pytest.raises(InputError) as e:
        Trajectory.load(f)
    msg = str(e.value)
    assert msg.startswith(f"{str(f)!r}") and words in msg and "\n" not in msg, msg


def test_time_jitter_within_the_tolerance_loads(tmp_path):
    f = tmp_path / "x.npz"
    np.savez(f, **_t_uneven(D, 5e-7))  # half the 1e-6 tolerance
    tr = Trajectory.load(f)
    assert tr.n == 50 and tr.meta == {"scenario": "test"}
    del_meta = _with(D, "meta", None)  # meta is optional
    np.savez(f, **del_meta)
    assert Trajectory.load(f).meta == {}


def test_the_shared_session_trajectories_are_read_only(simulated):
    tr = simulated("chicane-60")
    with pytest.raises(ValueError, match="read-only"):
        tr.fx[0, 0] = 1.0
    with pytest.raises(TypeError, match="read-only"):
        tr.meta["scenario"] = "other"
    assert simulated("chicane-60") is tr and tr.meta["scenario"] == "chicane-60"


def _bomb(path, shape, name="t", dtype="<f8", data_bytes=1 << 20):
    """A zip member ``name.npy`` whose header claims ``shape``, followed by ``data_bytes``
    zeros (deflated to almost nothing): a small file that would inflate to ``shape``."""
    import io
    import zipfile

    hdr = io.BytesIO()
    header = {"descr": dtype, "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(hdr, header)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
            fh.write(hdr.getvalue() + bytes(data_bytes))


@pytest.mark.parametrize(
    "shape, name, dtype, words",
    [
        ((200_000_000,), "t", "<f8", "'t' of shape (200000000,) and dtype float64 takes 1.6 GB"),
        ((10_000_001,), "t", "<f4", "takes 80 MB loaded; a trajectory file holds at most 1e+07"),
        ((20_000_000, 4), "fx", "<i2", "'fx' of shape (20000000, 4) and dtype int16 takes 640 MB"),
        ((), "meta", "<U100000000", "array 'meta' of shape () and dtype <U100000000 takes 400 MB"),
    ],
)
def test_a_file_that_would_inflate_beyond_the_limit_is_refused_from_its_headers(
    shape, name, dtype, words, tmp_path
):
    import tracemalloc

    f = tmp_path / "bomb.npz"
    _bomb(f, shape, name, dtype)
    assert f.stat().st_size < 100_000
    tracemalloc.start()
    try:
        with pytest.raises(InputError) as e:
            Trajectory.load(f)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(e.value)
    assert msg.startswith(f"{str(f)!r}: ") and words in msg and "\n" not in msg, msg
    assert peak < 5e6, peak  # nothing inflated


def test_a_cache_entry_that_would_inflate_is_recomputed_not_loaded(isolated_cache, caplog):
    from models import cache

    path = cache.trajectory_path("chicane-60", "cd" * 32)
    path.parent.mkdir(parents=True)
    _bomb(path, (200_000_000,))
    with caplog.at_level("WARNING", logger="models.cache"):
        assert cache.load_trajectory(path) is None
    assert "unreadable" in caplog.text


def test_an_uneven_step_is_printed_with_the_digits_that_show_it():
    """main 8d1039e printed "median step 0.001 s ... is 0.001 s" for these."""
    import re

    from models.validate import distinct
    from smo.metric_options import sample_step

    t = np.concatenate([[0.0], np.cumsum(np.full(40, 0.0010000015))])
    t[21:] -= 0.0000000015  # step 20->21 is 0.001 s: 1.5e-6 off the median
    with pytest.raises(InputError) as err:
        sample_step(t)
    median, step = re.search(r"median step (\S+) s.* is (\S+) s$", str(err.value)).groups()
    assert median != step and float(median) == pytest.approx(0.0010000015, rel=1e-6)
    assert distinct(1.5, 1.5) == ("1.5", "1.5") and distinct(1.0, 1.0 + 1e-12)[0] == "1"
