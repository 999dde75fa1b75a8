"""The on-disk cache: its root folder, content-hash keys, and trajectory files.

Everything smo-tune caches lives under one root, ``$SMO_TUNE_CACHE`` (default
``.cache/smo-tune``, relative to the working directory): simulated trajectories in
``trajectories/``, study results in folders of their own. An entry is named by a
content hash of everything it depends on, so a changed input is a new entry and a stale
one is never read:

- :func:`key`: sha256 of a JSON blob (keys sorted), e.g. the parameters of a run;
- :func:`code_sha256`: sha256 of the source (``*.py``, ``*.toml``, ``*.xml``) of given
  package folders, a key part that changes whenever the code a result depends on does.

Trajectories are written atomically (:meth:`Trajectory.save`); an unreadable entry, or
one whose ``meta`` is not its key's run (a file copied under another name), is reported
and recomputed, never returned.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import InputError
from .trajectory import Trajectory

log = logging.getLogger(__name__)

#: Environment variable naming the cache root.
ENV = "SMO_TUNE_CACHE"
#: The root when ``$SMO_TUNE_CACHE`` is not set (relative to the working directory).
DEFAULT_ROOT = ".cache/smo-tune"
#: File suffixes :func:`code_sha256` reads.
CODE_SUFFIXES = (".py", ".toml", ".xml")


def root() -> Path:
    """The cache root: ``$SMO_TUNE_CACHE`` or ``.cache/smo-tune`` (read at every call)."""
    return Path(os.environ.get(ENV) or DEFAULT_ROOT)


def key(blob: Mapping[str, Any]) -> str:
    """sha256 (64 hex digits) of ``blob`` as JSON with sorted keys.

    Values JSON cannot hold (paths, numpy scalars) enter as ``str(value)``; callers may
    shorten the digest for file names (``key(blob)[:24]``).
    """
    text = json.dumps(blob, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def package_dir(name: str) -> Path:
    """The folder of the importable package ``name``, found without importing it.

    Raises
    ------
    InputError
        ``name`` is not an installed package.
    """
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):  # a missing parent package, an empty name
        spec = None
    if spec is None or not spec.submodule_search_locations:
        raise InputError(f"package_dir: {name!r} is not an importable package")
    return Path(next(iter(spec.submodule_search_locations)))


def code_sha256(*package_dirs: str | os.PathLike[str]) -> str:
    """sha256 over the source files of ``package_dirs`` (recursive, ``__pycache__`` left out).

    Each file contributes its path relative to its package folder and its bytes, in
    sorted order, for the suffixes :data:`CODE_SUFFIXES`; so renaming, editing, adding or
    removing a source file changes the digest, and so does the order of the folders.
    Read afresh at every call (callers that key many entries keep the result).

    Parameters
    ----------
    *package_dirs : path
        Package folders, e.g. ``package_dir("models")``.

    Returns
    -------
    str
        64 hex digits.

    Raises
    ------
    InputError
        A path is not a folder.
    """
    h = hashlib.sha256()
    for d in map(Path, package_dirs):
        if not d.is_dir():
            raise InputError(f"code_sha256: {str(d)!r} is not a folder")
        h.update(d.name.encode() + b"\0")
        for p in sorted(d.rglob("*")):
            if p.suffix in CODE_SUFFIXES and "__pycache__" not in p.parts and p.is_file():
                h.update(p.relative_to(d).as_posix().encode() + b"\0")
                h.update(p.read_bytes())
    return h.hexdigest()


# -- trajectories ------------------------------------------------------------------------


def trajectory_path(name: str, digest: str) -> Path:
    """``<root>/trajectories/<name>-<digest[:24]>.npz``: the entry of one simulation."""
    return root() / "trajectories" / f"{name}-{digest[:24]}.npz"


def load_trajectory(
    path: str | os.PathLike[str], expect: Mapping[str, Any] | None = None
) -> Trajectory | None:
    """The cached trajectory at ``path``, or ``None`` if there is none, it is unreadable
    or it is another run's (then a warning is logged and the caller recomputes it).

    Parameters
    ----------
    path : path
        The entry (:func:`trajectory_path`).
    expect : mapping, optional
        Entries the trajectory's ``meta`` must hold, e.g. its ``cache_key``, scenario and
        parameters (:meth:`models.case.Case.identity`): a file copied or written under
        another key is recomputed, never returned as the run asked for.
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        traj = Trajectory.load(path)
    except InputError:
        log.warning("cache: unreadable file %s, recomputing", path)
        return None
    bad = [k for k, v in (expect or {}).items() if traj.meta.get(k) != v]
    if bad:
        log.warning(
            "cache: %s holds another run (its meta %s is not this key's), recomputing",
            path,
            bad[0],
        )
        return None
    log.debug("cache: hit %s", path)
    return traj


def store_trajectory(path: str | os.PathLike[str], traj: Trajectory) -> Path:
    """Write ``traj`` to ``path`` atomically (folders created) and return the path."""
    return traj.save(path)
