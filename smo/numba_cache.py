"""numba's on-disk cache of :mod:`smo.kernel`: a lock across processes, keys that follow
the law module, and whether a signature is cached. Every use of numba internals in
:mod:`smo` is here.

numba's ``cache=True`` keys an entry by the signature, the CPU and the bytecode of the
jitted function, and discards a cache index when *that function's file* changes. The
compiled driver inlines :mod:`smo.laws` from another file, so an edit of the laws alone
would load stale machine code: :func:`key_by_sources` folds a SHA-256 of the law
module's source into every index key of the driver (an edit is a new key: numba
compiles and saves a new entry).

Processes: numba writes each cache file atomically (a temporary file, then
``os.replace``), but adding an entry re-reads and rewrites the function's index
(``IndexDataCacheFile.save``), a new entry takes the first free data-file number, and
the index is written before the data: two processes saving *different* cores at once
could lose an entry or write both into one data file, and a reader could see an entry
whose data is not written yet. So every cache load and save of a locked dispatcher
(:func:`lock`) holds an exclusive ``flock`` on :data:`LOCK_NAME` in its cache folder
(:func:`cache_lock`; milliseconds: the compile itself runs outside it).

The internals used (``Dispatcher._cache``, ``Cache._index_key``, ``Cache.load_overload``
/ ``save_overload``, ``Cache._cache_path``, ``Cache._cache_file._load_index``) were read
in numba :data:`NUMBA_VERSION`; ``tests/test_numba_cache.py`` pins them to it. If they
move, each function here says False and changes nothing (no lock, numba's own keys).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["NUMBA_VERSION", "LOCK_NAME", "source_hash", "key_by_sources", "lock", "ready"]

#: the numba release whose internals this module was written against (major, minor)
NUMBA_VERSION: tuple[int, int] = (0, 68)
#: the lock file in the cache folder
LOCK_NAME = "smo-kernel.lock"

_LOCK_DEPTH = threading.local()  # this thread's nesting of cache_lock


def source_hash(paths: Iterable[str | os.PathLike[str]]) -> str:
    """SHA-256 (hex) of the files' bytes, in order."""
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    return h.hexdigest()


def key_by_sources(dispatcher: Any, paths: Iterable[str | os.PathLike[str]]) -> bool:
    """Append :func:`source_hash` of ``paths`` (read now) to every index key of
    ``dispatcher``'s disk cache. Returns whether it could."""
    cache = getattr(dispatcher, "_cache", None)
    index_key = getattr(cache, "_index_key", None)
    if index_key is None:
        return False
    digest = source_hash(paths)

    def keyed(sig: Any, codegen: Any, _key: Any = index_key) -> Any:
        return (*_key(sig, codegen), ("smo-sources", digest))

    cache._index_key = keyed  # type: ignore[union-attr]
    return True


@contextlib.contextmanager
def cache_lock(dispatcher: Any) -> Iterator[None]:
    """Hold an exclusive ``flock`` on :data:`LOCK_NAME` in ``dispatcher``'s cache folder;
    re-entrant within a thread. Without such a folder or ``fcntl`` (Windows): no lock."""
    depth = getattr(_LOCK_DEPTH, "n", 0)
    fd = None
    if depth == 0:
        try:
            import fcntl  # lazy: posix

            folder = dispatcher._cache._cache_path
            os.makedirs(folder, exist_ok=True)
            fd = os.open(os.path.join(folder, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o666)
            fcntl.flock(fd, fcntl.LOCK_EX)
        except Exception:  # noqa: BLE001 - no lock possible: numba's own caching
            if fd is not None:
                os.close(fd)
            fd = None
    _LOCK_DEPTH.n = depth + 1
    try:
        yield
    finally:
        _LOCK_DEPTH.n = depth
        if fd is not None:
            os.close(fd)  # releases the lock


def lock(dispatcher: Any, folder_of: Any = None) -> bool:
    """Make ``dispatcher``'s cache load and save under :func:`cache_lock` of
    ``folder_of`` (default: ``dispatcher`` itself; pass the driver so that all its
    dispatchers share one lock file). Returns whether it could."""
    cache = getattr(dispatcher, "_cache", None)
    if not all(hasattr(cache, m) for m in ("load_overload", "save_overload")):
        return False
    owner = dispatcher if folder_of is None else folder_of
    for name in ("load_overload", "save_overload"):
        method = getattr(cache, name)

        def locked(*args: Any, _method: Any = method, **kw: Any) -> Any:
            with cache_lock(owner):
                return _method(*args, **kw)

        setattr(cache, name, locked)
    return True


def ready(dispatcher: Any, sig: tuple[Any, ...]) -> bool:
    """Whether ``dispatcher`` runs signature ``sig`` without compiling: compiled in this
    process, or in its disk cache for this source and CPU (False when unsure)."""
    if sig in dispatcher.overloads:
        return True
    try:
        cache = dispatcher._cache
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - numba internals moved: not known to be cached
        return False
