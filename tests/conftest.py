"""Shared fixtures: session-scoped, cached ground truth and an isolated cache folder.

``simulated("chicane-60", surface="wet")`` returns the trajectory of that scenario,
computed once per test session and kept in the on-disk cache (``$SMO_TUNE_CACHE``,
default ``.cache/smo-tune``), so a rerun of the suite does not simulate again. Tests
that must not see a cache (cache behaviour itself, uncached timing) use
``isolated_cache`` instead, and full uncached runs are marked ``slow``. The slowest of
those runs are simulated ahead, in a child on the other core (``PREFETCH``,
``prefetch.py``).
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

import pytest

# A suite started as a shell's background job inherits SIGINT ignored, and so would every
# child it starts: the Ctrl-C tests (exit 130, one line) would then test nothing and fail.
# Python's own handler here makes the children start with SIGINT at its default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


class FrozenMeta(dict):
    """A ``dict`` that refuses changes (json and ``==`` see a plain dict)."""

    def _refuse(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("a shared session trajectory is read-only: copy it to change it")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _refuse  # type: ignore[assignment]


def freeze(traj: Any) -> Any:
    """Make a trajectory shared by many tests read-only: every array and ``meta``."""
    import dataclasses

    import numpy as np

    for f in dataclasses.fields(traj):
        v = getattr(traj, f.name)
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    object.__setattr__(traj, "meta", FrozenMeta(traj.meta))
    return traj


#: runs the suite asks ``simulated`` for that take a second or more cold, in the order a
#: full run first asks for them: a child simulates them into the disk cache on the other
#: core while the tests run (``prefetch.py``); ``$SMO_TEST_PREFETCH=0`` turns that off
PREFETCH: list[tuple[str, dict[str, Any]]] = [
    ("brake", {}),
    ("chicane-60", {}),
    ("accelerate", {}),
    ("mu-step", {}),
    ("drive-cycle", {}),
    ("brake-in-turn", {}),
    ("chicane-80", {}),
    ("chicane-100", {}),
    ("straight-60", {}),
    ("chicane-80", {"surface": "snow", "duration": 7.0}),
    ("straight-60", {"duration": 2.0, "rolling_resistance_on": "wheel"}),
    ("straight-60", {"duration": 2.0, "rolling_resistance_on": "body"}),
    ("mu-step", {"duration": 4.5}),
    ("abs-dry", {}),
    ("abs-wet", {}),
    ("abs-mu-jump", {}),
    ("abs-split", {}),
    ("tcs-ice", {}),
]
#: then these entries of shipped suites (``test_tuning_suite`` reads them late in a run)
PREFETCH_SUITES: list[tuple[str, tuple[str, ...]]] = [
    ("train", ("brake", "accelerate")),
    ("main-test", ("brake-heavy",)),
]

_prefetcher: Any = None


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the prefetch child when a selected test uses ``simulated``."""
    global _prefetcher
    import os

    if os.environ.get("SMO_TEST_PREFETCH", "1") == "0" or session.config.option.collectonly:
        return
    if not any("simulated" in getattr(item, "fixturenames", ()) for item in session.items):
        return
    from prefetch import ROOT, Prefetcher

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    _prefetcher = Prefetcher(PREFETCH, env, PREFETCH_SUITES)


def pytest_sessionfinish(session: pytest.Session) -> None:
    if _prefetcher is not None:
        _prefetcher.stop()


@pytest.fixture(scope="session")
def simulated() -> Callable[..., Any]:
    """A memoised ``models.simulate``: same arguments, same Trajectory object, read-only
    (a test that writes into a shared trajectory fails instead of corrupting others).
    A run listed in :data:`PREFETCH` is first waited for (the child puts it in the disk
    cache, where ``models.simulate`` finds it)."""
    import models

    memo: dict[tuple, Any] = {}

    def get(scenario: str, **overrides: Any) -> Any:
        key = (scenario, tuple(sorted(overrides.items())))
        if key not in memo:
            if _prefetcher is not None:
                _prefetcher.wait(scenario, overrides)
            memo[key] = freeze(models.simulate(scenario, **overrides))
        return memo[key]

    return get


@pytest.fixture()
def isolated_cache(tmp_path, monkeypatch):
    """Point ``$SMO_TUNE_CACHE`` at a fresh folder for one test; yields the folder."""
    d = tmp_path / "cache"
    monkeypatch.setenv("SMO_TUNE_CACHE", str(d))
    return d


@pytest.fixture(scope="session")
def pg_server():
    """URL of a throwaway PostgreSQL server (``tests/pgserver.py``) for the session.

    Skips when PostgreSQL is not installed, except under CI (``CI=true``), where
    ``.ci/run`` installs it and a missing server is a failure, never a silent skip.
    """
    import os

    import pgserver

    why = pgserver.available()
    if why is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"RDB tests need PostgreSQL under CI: {why}")
        pytest.skip(why)
    with pgserver.server() as url:
        yield url
