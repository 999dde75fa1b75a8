"""Compile the numba kernel in the background, into numba's on-disk cache.

The compiled driver of :mod:`smo.kernel` costs 2.5-4 s per observer core to compile cold,
once per machine (then ``cache=True`` loads it in ~0.1 s). :func:`start` hands that to one
child process (``python -m smo.warmup``), which runs a tiny ``observe(...,
backend="numba")`` per registered estimator (:data:`smo.registry.BINDINGS`, with its
``warmup`` preset) on a synthetic trajectory,
through the same :func:`smo.kernel.run` as real calls (so the cached signature is theirs,
:func:`smo.kernel.signature`). The caller goes on (a study draws its figures on the other
core) and calls :meth:`WarmUp.wait` before its first tuning; ``backend="auto"`` (the
kernel whenever numba imports) then loads every core and never compiles inline.

Nothing here may break the caller: numba missing, ``$SMO_TUNE_BACKEND=numpy`` or every core
cached already means no child (:func:`start` returns None); a child that fails or overruns
the timeout is logged and the caller goes on (``backend="auto"`` then compiles what is
missing itself). Concurrent compiles of the child and the caller are safe: numba's cache
loads and saves of the driver run under a lock file ("Processes" in :mod:`smo.kernel`).
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from models.synthetic import synthetic

from . import presets, registry
from .backend import _env_backend, _numba_available
from .ceilings import with_ceiling
from .observe import observe

__all__ = ["WarmUp", "needed", "start"]

log = logging.getLogger("smo")


def _cases(traj: Any) -> Iterator[tuple[registry.Estimator, Any]]:
    """``(estimator, gains)`` of every registered estimator, the Euler ones first (the
    order a study tunes them), each with the gains of its warm-up preset."""
    for est in sorted(registry.BINDINGS, key=lambda e: e.scheme != "euler"):
        yield est, with_ceiling(presets.load(est.warmup).gains_for(traj), traj)


def _trajectory() -> Any:
    """1 s of a synthetic run at 1 kHz (the metrics need a scoring window after 0.5 s)."""
    return synthetic(duration=1.0, dt=1e-3)


def _missing(traj: Any) -> list[tuple[registry.Estimator, Any]]:
    """The estimators whose driver is neither compiled in this process nor cached on disk."""
    from . import kernel  # lazy: numba

    out = []
    U = -traj.radius / traj.inertia  # as observe() builds its parameters
    for est, gains in _cases(traj):
        p = est.prescale(gains, U, 1e-3, gains.n_settings)
        if not kernel.ready(p):
            out.append((est, gains))
    return out


def needed() -> bool:
    """Whether a warm-up would help: numba imports, ``$SMO_TUNE_BACKEND`` is not
    ``numpy`` and some core is not ready. False (logged) on any error."""
    try:
        if _env_backend() == "numpy":
            return False
        ok, why = _numba_available()
        if not ok:
            log.debug("kernel warm-up: skipped, %s", why)
            return False
        return bool(_missing(_trajectory()))
    except Exception as exc:  # noqa: BLE001 - a warm-up must never break the caller
        log.warning("kernel warm-up: skipped (%s: %s)", type(exc).__name__, exc)
        return False


class WarmUp:
    """A running warm-up process; :meth:`wait` for it. Made by :func:`start`."""

    def __init__(self, argv: Sequence[str], env: dict[str, str] | None = None) -> None:
        """Start ``argv`` (stdout discarded, stderr kept in a temporary file for the log)."""
        self._err: IO[bytes] = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            list(argv),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._err,
            env=env,
        )
        self.ok: bool | None = None  # None: not waited for yet

    def wait(self, timeout: float | None = 120.0) -> bool:
        """Wait up to ``timeout`` s; True if every core compiled. Never raises: a failed
        child is logged with the end of its stderr, an overrun one is left running."""
        if self.ok is not None:
            return self.ok
        t0 = time.perf_counter()
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            log.warning(
                "kernel warm-up: still compiling after %.0f s, going on without it", timeout
            )
            return False
        waited = time.perf_counter() - t0
        self._err.seek(0)
        lines = self._err.read().decode(errors="replace").strip().splitlines()
        self._err.close()
        if rc == 0:
            log.info("kernel warm-up: %s (waited %.1f s)", lines[-1] if lines else "done", waited)
        else:
            tail = " | ".join(lines[-3:]) or "no output"
            log.warning("kernel warm-up failed (exit %s): %s", rc, tail)
        self.ok = rc == 0
        return self.ok


def start() -> WarmUp | None:
    """Start the background compile if :func:`needed`; None when there is nothing to do
    or the process could not start (logged)."""
    if not needed():
        return None
    # the child must import this very package: the same source, the same cache folder
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    try:
        w = WarmUp([sys.executable, "-m", "smo.warmup"], env=env)
    except OSError as exc:
        log.warning("kernel warm-up: could not start (%s)", exc)
        return None
    log.info("kernel warm-up: compiling in the background (pid %d)", w.proc.pid)
    return w


def main(argv: Sequence[str] | None = None) -> int:
    """Compile (or load) every core's driver; the body of ``python -m smo.warmup``.

    ``--jobs N`` (the install's ``make``: one per core) splits the cores still missing
    over ``N`` child processes, each compiling every ``N``-th (``--part k/N``); numba's
    disk cache takes them side by side (:mod:`smo.numba_cache` locks its writes)."""

    ap = argparse.ArgumentParser(prog="python -m smo.warmup", description=main.__doc__)
    ap.add_argument("--jobs", type=int, default=1, help="processes compiling side by side")
    ap.add_argument("--part", default=None, metavar="K/N", help="compile every N-th from K")
    a = ap.parse_args(argv)
    if a.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {a.jobs}")
    t_start = time.perf_counter()
    traj = _trajectory()
    missing = _missing(traj)
    if a.part is not None:
        k, _, n = a.part.partition("/")
        if not (k.isdigit() and n.isdigit() and 0 <= int(k) < int(n)):
            ap.error(f"--part must be K/N with 0 <= K < N, got {a.part!r}")
        missing = missing[int(k) :: int(n)]
    elif a.jobs > 1 and len(missing) > 1:
        jobs = min(a.jobs, len(missing))
        children = [
            subprocess.Popen([sys.executable, "-m", "smo.warmup", "--part", f"{k}/{jobs}"])
            for k in range(jobs)
        ]
        rc = max(c.wait() for c in children)
        print(f"{jobs} processes in {time.perf_counter() - t_start:.1f} s", file=sys.stderr)
        return rc
    for est, gains in missing:
        t0 = time.perf_counter()
        observe(traj, gains, scheme=est.scheme, backend="numba", threads=1)
        print(f"{est.kind}/{est.scheme}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    names = ", ".join(f"{e.kind}/{e.scheme}" for e, _ in missing)
    did = f"compiled {names}" if names else "every core cached already"
    print(f"{did} in {time.perf_counter() - t_start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
