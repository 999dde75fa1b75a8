"""``requirements.lock``: exact versions of every dependency, transitive ones included.

Checked against the package metadata of what is installed (``importlib.metadata``), not
against a copy of the lock: every requirement of ``pyproject.toml`` (dependencies and the
``test`` extra) and every requirement of every locked package that applies here is
locked, each with one exact version.
"""

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"


def read_lock(text: str) -> dict[str, str]:
    """``{canonical name: version}`` of a lock's ``name==version`` lines."""
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([0-9][A-Za-z0-9.+!-]*)", line)
        if m is None:
            raise ValueError(f"line {n}: not 'name==exact-version': {line!r}")
        name = canonicalize_name(m.group(1))
        if name in out:
            raise ValueError(f"line {n}: {m.group(1)} is locked twice")
        out[name] = m.group(2)
    return out


def missing(lock: dict[str, str], reqs: list[Requirement], extra: str = "") -> list[str]:
    """Requirements (that apply on this machine) not met by the locked versions."""
    bad = []
    for r in reqs:
        env = {"extra": extra}
        if r.marker is not None and not r.marker.evaluate(env):
            continue
        v = lock.get(canonicalize_name(r.name))
        if v is None or (r.specifier and not r.specifier.contains(v, prereleases=True)):
            bad.append(f"{r} (locked: {v})")
    return bad


def test_every_project_requirement_is_locked_exactly():
    lock = read_lock(LOCK.read_text())
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in proj["dependencies"] + proj["optional-dependencies"]["test"]]
    assert missing(lock, reqs) == []
    build = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    assert missing(lock, [Requirement(r) for r in build]) == []  # --no-build-isolation


def test_the_lock_is_closed_under_the_locked_packages_own_requirements():
    """Every requirement of every locked package is locked too (transitive closure)."""
    lock = read_lock(LOCK.read_text())
    bad = []
    for name in lock:
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue  # not installed in this venv (make test-latest): nothing to read
        reqs = [Requirement(r) for r in dist.requires or []]
        bad += [f"{name}: {m}" for m in missing(lock, reqs)]
    assert bad == []


def test_the_parser_refuses_what_is_not_an_exact_pin():
    assert read_lock("# c\nnumpy==2.4.6\n") == {"numpy": "2.4.6"}
    for text in ("numpy>=2", "numpy", "numpy==2.4.6\nNumPy==2.4.5"):
        with pytest.raises(ValueError, match="line"):
            read_lock(text)
    assert missing({"numpy": "1.0"}, [Requirement("numpy>=1.26")]) == ["numpy>=1.26 (locked: 1.0)"]
