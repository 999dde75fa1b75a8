"""Simulate ground truth into the disk cache in a child process, ahead of the tests.

pytest runs one test at a time, on one of the machine's cores; a cold run (an empty
``$SMO_TUNE_CACHE``) spends seconds per shipped scenario in MuJoCo. The ``simulated``
fixture (``conftest.py``) starts this module as a child with its list of runs
(``conftest.PREFETCH``): the child simulates them in order on the other core, through
``models.simulate`` and its cache, and prints ``done I`` (or ``failed I: why``) for each;
``simulated`` asked for the run the child is working on waits for its line, then loads
the cached result. A run that is not listed, that the child failed or has not reached
yet is simulated by the test itself as before, so what a test receives is
``models.simulate``'s result either way.

After the runs it simulates the listed entries of shipped scenario suites
(``conftest.PREFETCH_SUITES``, ``Suite.trajectories()``, cached the same way); the tests
that read them find them in the cache, or simulate them themselves if the child is late.

Run as ``python prefetch.py`` with JSON on stdin: ``{"runs": [["brake", {}],
["mu-step", {"duration": 4.5}], ...], "suites": [["train", ["brake"]], ...]}``. SIGTERM
ends it cleanly (a cache file being written is not left behind half done).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def key(scenario: str, overrides: Mapping[str, Any]) -> tuple:
    """The memo key of ``simulated(scenario, **overrides)``."""
    return (scenario, tuple(sorted(overrides.items())))


class Prefetcher:
    """The parent's side: the child process and which runs it has finished."""

    def __init__(
        self,
        runs: Sequence[tuple[str, Mapping[str, Any]]],
        env: Mapping[str, str],
        suites: Sequence[tuple[str, Sequence[str]]] = (),
    ):
        self.index = {key(s, o): i for i, (s, o) in enumerate(runs)}
        self.done: dict[int, bool] = {}
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=dict(env),
            text=True,
        )
        assert self.proc.stdin is not None
        job = {"runs": [[s, dict(o)] for s, o in runs], "suites": [[n, list(e)] for n, e in suites]}
        self.proc.stdin.write(json.dumps(job))
        self.proc.stdin.close()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            word, _, rest = line.partition(" ")
            if word in ("done", "failed"):
                with self._cond:
                    self.done[int(rest.split(":")[0])] = word == "done"
                    self._cond.notify_all()
        with self._cond:
            self.done.setdefault(-1, False)  # the child is gone: nothing more will come
            self._cond.notify_all()

    def wait(self, scenario: str, overrides: Mapping[str, Any], timeout: float = 300) -> None:
        """If the child is simulating this run now, wait until it has finished (or ended,
        or ``timeout`` s have passed). A run it has not reached yet is not waited for:
        the caller simulates it (the child then finds it in the cache)."""
        i = self.index.get(key(scenario, overrides))
        if i is None:
            return
        with self._cond:
            if i == len(self.done):  # the child's current run (they are done in order)
                self._cond.wait_for(lambda: i in self.done or -1 in self.done, timeout)

    def stop(self) -> None:
        """End the child (SIGTERM, then SIGKILL after 10 s) and reap it."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(10)


def _terminated(signum: int, frame: object) -> None:
    raise SystemExit(143)  # unwinds: a cache file being written is removed (fileio)


def main() -> int:
    signal.signal(signal.SIGTERM, _terminated)
    job = json.load(sys.stdin)
    import dataclasses  # lazy, as the next two: after the signal handler (a clean stop)

    import models
    from tuning.suite_file import load

    for i, (scenario, overrides) in enumerate(job["runs"]):
        try:
            models.simulate(scenario, **overrides)
        except Exception as exc:  # noqa: BLE001 - the test then simulates it itself
            print(f"failed {i}: {type(exc).__name__}: {exc}", flush=True)
        else:
            print(f"done {i}", flush=True)
    for name, entries in job["suites"]:
        suite = load(name)
        try:
            dataclasses.replace(
                suite, cases=tuple(c for c in suite if c.entry in entries)
            ).trajectories()
        except Exception as exc:  # noqa: BLE001 - the test then simulates them itself
            print(f"failed suite {name}: {type(exc).__name__}: {exc}", flush=True)
        else:
            print(f"suite {name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
