"""smo.numba_cache: the driver's disk-cache entries follow smo/laws.py (an edit of the laws
alone recompiles), loads and saves hold the lock file, and the numba internals it uses
are those of the numba release it was written against."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

numba = pytest.importorskip("numba")

from smo import compiled, kernel, laws, numba_cache  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VERSION = tuple(int(v) for v in numba.__version__.split(".")[:2])


@pytest.mark.skipif(
    VERSION != numba_cache.NUMBA_VERSION,
    reason=f"smo.numba_cache was written against numba internals of "
    f"{'.'.join(map(str, numba_cache.NUMBA_VERSION))}.x, this is numba {numba.__version__}",
)
def test_internals_of_the_numba_release_it_was_written_against(tmp_path):
    """Every internal the module touches is there and does what it assumed."""
    assert kernel.CACHE_KEYED and kernel.CACHE_LOCKED
    for d in (kernel._drive, kernel._block):
        cache = d._cache
        for name in ("_index_key", "load_overload", "save_overload", "_cache_path"):
            assert hasattr(cache, name), name
        assert callable(cache._cache_file._load_index)
    # the index key ends with the hash of the laws' source, read at import
    sig = (numba.types.float64,)
    key = kernel._drive._cache._index_key(sig, kernel._drive.targetctx.codegen())
    assert key[-1] == ("smo-sources", numba_cache.source_hash(kernel.LAW_SOURCES))
    assert laws.__file__ in kernel.LAW_SOURCES and compiled.__file__ in kernel.LAW_SOURCES
    assert key[0] == sig  # numba's own key comes first, unchanged
    # the lock file lives in the driver's cache folder; re-entrant in a thread
    with numba_cache.cache_lock(kernel._drive), numba_cache.cache_lock(kernel._drive):
        pass
    assert (Path(kernel._drive._cache._cache_path) / numba_cache.LOCK_NAME).is_file()


def test_source_hash_reads_every_file_in_order(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text("x")
    b.write_text("y")
    h = numba_cache.source_hash([a, b])
    assert h != numba_cache.source_hash([b, a]) and h == numba_cache.source_hash([a, b])
    b.write_text("z")
    assert h != numba_cache.source_hash([a, b])


def test_internals_gone_change_nothing():
    class Bare:
        _cache = object()

    assert numba_cache.key_by_sources(Bare(), [laws.__file__]) is False
    assert numba_cache.lock(Bare()) is False

    class NoCache:
        overloads: dict = {}

    assert numba_cache.ready(NoCache(), ()) is False


# a FOSMO run on the compiled backend: the force history's sum and numba's cache stats
_RUN = r"""
import json
import numpy as np
import smo
from smo import kernel
from models.synthetic import synthetic
traj = synthetic("sine", duration=0.6, dt=1e-3, fx=300.0)
g = smo.FOSMOGains(lambda1=3.0, lambda2=150.0, lambda3=-4000.0)
res = smo.observe(traj, g, backend="numba", record=[0], threads=1)
st = kernel._drive.stats
print(json.dumps({"fx": float(np.sum(res.history["fx_hat"])),
                  "hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values())}))
"""


@pytest.mark.slow  # compiles the driver twice in fresh processes (~11 s)
def test_an_edit_of_the_laws_alone_recompiles_the_driver(tmp_path):
    """A copy of the packages in a fresh folder: compile, load, edit smo/laws.py only
    (the force law doubles), and the next process compiles anew and runs the edit."""
    for pkg in ("smo", "models"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, PYTHONPATH=str(tmp_path), NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    env.pop("SMO_TUNE_WIDE_VECTORS", None)

    def run() -> dict:
        out = subprocess.run(
            [sys.executable, "-c", _RUN], env=env, cwd=tmp_path, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout.strip().splitlines()[-1])

    first, again = run(), run()
    assert first["misses"] == 1 and again == {**first, "hits": 1, "misses": 0}
    law = tmp_path / "smo" / "laws.py"
    src = law.read_text()
    old = "    return q * sigma\n"
    assert src.count(old) == 1
    law.write_text(src.replace(old, "    return (q * sigma) * 2.0\n"))
    edited = run()
    assert edited["misses"] == 1 and edited["hits"] == 0
    assert edited["fx"] == pytest.approx(2.0 * first["fx"], rel=1e-12)
