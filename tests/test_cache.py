"""The on-disk cache: root folder, content-hash keys, code hash, trajectory files."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from models import cache
from models.errors import InputError
from models.synthetic import synthetic


def test_root_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "c"))
    assert cache.root() == tmp_path / "c"
    monkeypatch.delenv("SMO_TUNE_CACHE")
    assert cache.root() == Path(".cache/smo-tune")
    monkeypatch.setenv("SMO_TUNE_CACHE", "")  # empty: the default, not the working dir
    assert cache.root() == Path(".cache/smo-tune")


def test_key_is_the_sha256_of_sorted_json():
    blob = {"b": [1, 2.5], "a": {"y": None, "x": "s"}}
    text = '{"a": {"x": "s", "y": null}, "b": [1, 2.5]}'
    assert cache.key(blob) == hashlib.sha256(text.encode()).hexdigest()
    assert cache.key(dict(reversed(list(blob.items())))) == cache.key(blob)  # order-free
    assert cache.key({**blob, "b": [1, 2.5000001]}) != cache.key(blob)
    # what JSON cannot hold enters as str(value)
    assert cache.key({"p": Path("x/y")}) == cache.key({"p": "x/y"})
    assert len(cache.key({})) == 64


def _package(root: Path) -> Path:
    pkg = root / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("A = 1\n")
    (pkg / "sub" / "b.toml").write_text("x = 1\n")
    (pkg / "m.xml").write_text("<mujoco/>\n")
    return pkg


def test_code_sha256_tracks_source_files_only(tmp_path):
    pkg = _package(tmp_path)
    h0 = cache.code_sha256(pkg)
    assert h0 == cache.code_sha256(str(pkg)) and len(h0) == 64
    # not source: byte code, data, other suffixes
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0")
    (pkg / "__pycache__" / "c.py").write_text("ignored\n")
    (pkg / "notes.txt").write_text("ignored\n")
    assert cache.code_sha256(pkg) == h0
    # every source suffix, in subfolders too, by content and by name
    for edit in (
        lambda: (pkg / "a.py").write_text("A = 2\n"),
        lambda: (pkg / "sub" / "b.toml").write_text("x = 2\n"),
        lambda: (pkg / "m.xml").write_text("<mujoco></mujoco>\n"),
        lambda: (pkg / "a.py").rename(pkg / "a2.py"),
        lambda: (pkg / "new.py").write_text(""),
    ):
        before = cache.code_sha256(pkg)
        edit()
        assert cache.code_sha256(pkg) != before


def test_code_sha256_of_several_packages_depends_on_each_and_their_order(tmp_path):
    a = _package(tmp_path / "one")
    b = _package(tmp_path / "two")
    (b / "a.py").write_text("A = 3\n")
    assert cache.code_sha256(a, b) != cache.code_sha256(a)
    assert cache.code_sha256(a, b) != cache.code_sha256(b, a)
    with pytest.raises(InputError, match="is not a folder"):
        cache.code_sha256(tmp_path / "missing")


def test_package_dir_finds_installed_packages_without_importing(tmp_path):
    assert cache.package_dir("models") == Path(cache.__file__).parent
    assert (cache.package_dir("smo") / "__init__.py").is_file()
    for bad in ("no_such_package_xyz", "models.tire", ""):
        with pytest.raises(InputError, match="not an importable package"):
            cache.package_dir(bad)


def test_trajectory_round_trip_and_unreadable_entries(isolated_cache, caplog):
    tr = synthetic(duration=0.1)
    path = cache.trajectory_path("chicane-60", "ab" * 32)
    assert path == isolated_cache / "trajectories" / f"chicane-60-{'ab' * 12}.npz"
    assert cache.load_trajectory(path) is None  # nothing there
    assert cache.store_trajectory(path, tr) == path
    back = cache.load_trajectory(path)
    np.testing.assert_array_equal(back.fx, tr.fx)
    assert back.meta == json.loads(json.dumps(tr.meta))
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # atomic: no temp files
    path.write_bytes(b"not a zip")
    with caplog.at_level("WARNING", logger="models.cache"):
        assert cache.load_trajectory(path) is None
    assert "unreadable" in caplog.text and str(path) in caplog.text


def test_an_entry_of_another_run_under_a_key_is_recomputed(isolated_cache, caplog):
    import models
    from models.case import make_case

    a = models.simulate("brake", duration=0.02)
    want = make_case("chicane-60", overrides={"duration": 0.02})
    # a valid trajectory of another scenario placed under chicane-60's key
    cache.store_trajectory(want.cache_path, a)
    with caplog.at_level("WARNING", logger="models.cache"):
        b = models.simulate("chicane-60", duration=0.02)
    assert b.meta["scenario"] == "chicane-60" and b.meta["cache_key"] == want.key
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "holds another run" in lines[0] and "recomputing" in lines[0]
    assert str(want.cache_path) in lines[0]
    # the recomputed run replaced the stray file: the next call is a plain hit
    caplog.clear()
    assert models.simulate("chicane-60", duration=0.02).meta["cache_key"] == want.key
    assert not caplog.records
    # same key, but the meta's parameters are not this run's (a hand-edited file)
    bad = b.replace(meta={**b.meta, "seed": 7})
    cache.store_trajectory(want.cache_path, bad)
    assert cache.load_trajectory(want.cache_path, want.identity()) is None
    assert cache.load_trajectory(want.cache_path) is not None  # no key given: no check
