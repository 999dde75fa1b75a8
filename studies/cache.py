"""Where study results are cached and under which key.

Results live in ``$SMO_TUNE_CACHE/<area>/`` (default ``.cache/smo-tune``, beside the
trajectories ``models`` caches there); a result's folder name carries :func:`key` of
everything it depends on, including :func:`code_hash` of the packages that compute it,
so a changed study or changed code misses the cache instead of reusing a stale result.

The key values are those the studies have always used (cached results stay valid).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["code_hash", "folder", "key", "root"]

ENV = "SMO_TUNE_CACHE"
DEFAULT = ".cache/smo-tune"


def root() -> Path:
    """The cache root: ``$SMO_TUNE_CACHE``, default ``.cache/smo-tune``."""
    return Path(os.environ.get(ENV, DEFAULT))


def folder(area: str, name: str) -> Path:
    """``root() / area / name``: one cached result (not created here)."""
    return root() / area / name


def code_hash(*packages: str) -> str:
    """16 hex digits of SHA-256 over the sources of ``packages``.

    Every ``.py``, ``.toml`` and ``.xml`` file under each package folder, in sorted
    order, contributes its relative path and its bytes: a cache key part that changes
    whenever the code (or shipped data) a result depends on changes.
    """
    h = hashlib.sha256()
    for name in packages:
        mod = importlib.import_module(name)
        assert mod.__file__ is not None
        pkg = Path(mod.__file__).parent
        for p in sorted(pkg.rglob("*")):
            if p.suffix in (".py", ".toml", ".xml") and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(pkg)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:16]


def key(parts: dict[str, Any]) -> str:
    """16 hex digits of SHA-256 over ``parts`` as sorted JSON (``str`` for non-JSON)."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
