"""smo.warmup: the background compile fills a cold numba cache so that real calls load every
core (and get its own code), even while another process compiles at the same time; a
failed, late or impossible warm-up is logged and never raises."""

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from smo import registry, warmup
from studies.context import Context

pytest.importorskip("numba")

ROOT = Path(__file__).resolve().parents[1]

# In a process of its own (numba reads NUMBA_CACHE_DIR at import): run every core in
# ORDER reversed (so that it races the warm-up on other cores), or check each core after
# the warm-up. A check runs gains unlike the warm-up's (3 settings, a real scenario's
# wheels): it must find the core ready, run it compiled without compiling (no cache
# miss), and get that core's numbers (the NumPy path's).
_SCRIPT = r"""
import importlib, json, sys
import numpy as np
import smo
from smo import kernel, presets, registry
from models.synthetic import synthetic

mode = sys.argv[1]
traj = synthetic("sine", duration=1.5, dt=1e-3, fx=400.0, radius=0.31, inertia=1.1)
out = {}
for est in reversed(registry.ESTIMATORS):
    kind, scheme = est.kind, est.scheme
    g = presets.load(est.warmup).gains_for(traj)
    g = type(g).concat([g, g, g])
    U = -traj.radius / traj.inertia
    p = est.prescale(g, U, 1e-3, 3)
    ready = kernel.ready(p)
    backend = "numba" if mode == "race" else "auto"
    a = smo.observe(traj, g, scheme=scheme, backend=backend, init="ls-slope")
    b = smo.observe(traj, g, scheme=scheme, backend="numpy", init="ls-slope")
    cols = ["rmse_force", "fast_rms"]  # finite here, and different for every core
    same = bool(np.allclose(a.metrics[cols], b.metrics[cols], rtol=1e-9, atol=0))
    out[f"{kind}/{scheme}"] = [ready, a.options["backend"], same]
stats = kernel._drive.stats
out["misses"] = sum(stats.cache_misses.values())
out["locked"] = kernel.CACHE_LOCKED  # numba's cache load and save under the lock file
print(json.dumps(out))
"""


def _env(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    env.pop("SMO_TUNE_BACKEND", None)
    return env


@pytest.mark.slow  # compiles every core cold in fresh processes (20-35 s)
def test_the_warm_up_makes_every_core_ready_in_a_cold_cache_even_racing_a_compile(tmp_path):
    env = _env(tmp_path / "numba")
    handle = warmup.WarmUp([sys.executable, "-m", "smo.warmup"], env=env)
    race = subprocess.run(
        [sys.executable, "-c", _SCRIPT, "race"], env=env, capture_output=True, text=True
    )
    assert handle.wait(timeout=600) is True
    assert race.returncode == 0, race.stderr
    raced = json.loads(race.stdout)
    assert raced.pop("locked") is True and raced.pop("misses") >= 0
    assert all(v[1] == "numba" and v[2] for v in raced.values()), raced
    check = subprocess.run(
        [sys.executable, "-c", _SCRIPT, "check"], env=env, capture_output=True, text=True
    )
    assert check.returncode == 0, check.stderr
    got = json.loads(check.stdout)
    assert got.pop("misses") == 0 and got.pop("locked") is True, got  # loaded, not compiled
    assert (next((tmp_path / "numba").iterdir()) / "smo-kernel.lock").is_file()
    assert got == {f"{e.kind}/{e.scheme}": [True, "numba", True] for e in registry.ESTIMATORS}
    # a second warm-up finds nothing to do
    assert warmup.WarmUp([sys.executable, "-m", "smo.warmup"], env=env).wait(600) is True


def test_a_failed_warm_up_is_logged_and_does_not_raise(caplog):
    code = "import sys; sys.stderr.write('numba exploded\\n'); sys.exit(3)"
    handle = warmup.WarmUp([sys.executable, "-c", code])
    ctx = Context(quiet=True, kernels=handle)
    with caplog.at_level(logging.INFO, logger="smo"):
        ctx.wait_for_kernels()
        ctx.wait_for_kernels()  # once only
    assert handle.ok is False
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and "exit 3" in msgs[0] and "numba exploded" in msgs[0]


def test_a_late_warm_up_is_logged_and_left_running(caplog):
    handle = warmup.WarmUp([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        with caplog.at_level(logging.INFO, logger="smo"):
            assert handle.wait(timeout=0.2) is False
        assert "still compiling" in caplog.text and handle.proc.poll() is None
    finally:
        handle.proc.kill()
        handle.proc.wait()


def test_no_warm_up_without_numba_under_numpy_or_when_the_process_cannot_start(monkeypatch, caplog):
    monkeypatch.setenv("SMO_TUNE_BACKEND", "numpy")
    assert warmup.needed() is False and warmup.start() is None
    monkeypatch.delenv("SMO_TUNE_BACKEND")
    monkeypatch.setattr(warmup, "_numba_available", lambda: (False, "no numba here"))
    assert warmup.start() is None
    monkeypatch.setattr(warmup, "needed", lambda: True)
    monkeypatch.setattr(sys, "executable", "/nonexistent/python")
    with caplog.at_level(logging.WARNING, logger="smo"):
        assert warmup.start() is None
    assert "could not start" in caplog.text
    Context(quiet=True).wait_for_kernels()  # no warm-up: nothing to wait for


def test_warmup_jobs_and_part_refuse_bad_values(capsys):
    from smo import warmup

    for argv, what in ((["--jobs", "0"], "--jobs must be >= 1"), (["--part", "2/2"], "K/N")):
        with pytest.raises(SystemExit) as exc:
            warmup.main(argv)
        assert exc.value.code == 2 and what in capsys.readouterr().err
