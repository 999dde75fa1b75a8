"""Start several processes at one instant, for the race tests (two workers creating one
study or one schema): each child imports what it needs, says it is ready, and waits for
a start time that the parent sends once *every* child is ready; all sleep until it, then
spin its last 20 ms. No fixed head start to guess (a slow import no longer makes a child
late, a fast one no longer waits seconds for nothing).

A child's ``python -c`` code puts :data:`WAIT` where it is to wait; :func:`start_together`
starts the children (two inherited pipes, named by ``$SMO_TEST_START_FDS``: stdin, stdout
and stderr are the caller's to choose).
"""

from __future__ import annotations

import os
import select
import subprocess
import time
from collections.abc import Sequence
from typing import Any

#: the child's side: say ready on the inherited pipe, read the start time, wait for it
WAIT = (
    "import os as _os, time as _time\n"
    "_ready, _go = map(int, _os.environ.pop('SMO_TEST_START_FDS').split(','))\n"
    "_os.write(_ready, b'r'); _os.close(_ready)\n"
    "with _os.fdopen(_go) as _f: _t0 = float(_f.readline())\n"
    "_time.sleep(max(0.0, _t0 - _time.time() - 0.02))\n"  # sleep, then spin the last 20 ms
    "while _time.time() < _t0: pass\n"
)


def start_together(
    argvs: Sequence[Sequence[str]], *, lead: float = 0.1, timeout: float = 120.0, **popen: Any
) -> tuple[list[subprocess.Popen], float]:
    """Start one process per argv (``popen`` as for ``subprocess.Popen``, text mode), wait
    until each has run up to :data:`WAIT`, send them all one start time ``lead`` s ahead
    and return ``(processes, start time)`` (the ``time.time()`` clock)."""
    base_env = dict(popen.pop("env", None) or os.environ)
    procs, ready_r, go_w = [], [], []
    for argv in argvs:
        r, w = os.pipe()  # ready: child -> parent
        gr, gw = os.pipe()  # go: parent -> child
        try:
            p = subprocess.Popen(
                list(argv),
                pass_fds=(w, gr),
                env={**base_env, "SMO_TEST_START_FDS": f"{w},{gr}"},
                text=True,
                **popen,
            )
        finally:
            os.close(w)
            os.close(gr)
        procs.append(p)
        ready_r.append(r)
        go_w.append(gw)
    deadline = time.monotonic() + timeout
    try:
        for p, r in zip(procs, ready_r, strict=True):
            ready, _, _ = select.select([r], [], [], max(0.0, deadline - time.monotonic()))
            if (os.read(r, 1) if ready else b"") != b"r":  # died before it got ready, or hung
                for q in procs:
                    q.kill()
                err = p.communicate()[1] if p.stderr is not None else ""
                raise AssertionError(f"{p.args[:3]} never got ready (exit {p.returncode}): {err}")
        t0 = time.time() + lead
        for gw in go_w:
            os.write(gw, f"{t0!r}\n".encode())
    finally:
        for fd in (*ready_r, *go_w):
            os.close(fd)
    return procs, t0
