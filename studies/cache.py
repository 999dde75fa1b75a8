"""Where study results are cached and under which key: :mod:`models.cache`, shortened.

Results live in ``$SMO_TUNE_CACHE/<area>/`` (default ``.cache/smo-tune``, beside the
trajectories ``models`` caches there); a result's folder name carries :func:`key` of
everything it depends on, including :func:`code_hash` of the packages that compute it,
so a changed study or changed code misses the cache instead of reusing a stale result.
The root, the JSON key and the source hash are :mod:`models.cache`'s; this module only
names the folders and shortens the digests to 16 hex digits for file names.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models import cache as _cache

__all__ = ["code_hash", "folder", "key", "root"]

root = _cache.root


def folder(area: str, name: str) -> Path:
    """``root() / area / name``: one cached result (not created here)."""
    return root() / area / name


def code_hash(*packages: str) -> str:
    """16 hex digits of :func:`models.cache.code_sha256` over the folders of ``packages``."""
    return _cache.code_sha256(*map(_cache.package_dir, packages))[:16]


def key(parts: dict[str, Any]) -> str:
    """16 hex digits of :func:`models.cache.key` (sha256 of ``parts`` as sorted JSON)."""
    return _cache.key(parts)[:16]
