"""Shared fixtures: session-scoped, cached ground truth and an isolated cache folder.

``simulated("chicane-60", surface="wet")`` returns the trajectory of that scenario,
computed once per test session and kept in the on-disk cache (``$SMO_TUNE_CACHE``,
default ``.cache/smo-tune``), so a rerun of the suite does not simulate again. Tests
that must not see a cache (cache behaviour itself, uncached timing) use
``isolated_cache`` instead, and full uncached runs are marked ``slow``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest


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


@pytest.fixture(scope="session")
def simulated() -> Callable[..., Any]:
    """A memoised ``models.simulate``: same arguments, same Trajectory object, read-only
    (a test that writes into a shared trajectory fails instead of corrupting others)."""
    import models

    memo: dict[tuple, Any] = {}

    def get(scenario: str, **overrides: Any) -> Any:
        key = (scenario, tuple(sorted(overrides.items())))
        if key not in memo:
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
