"""Several ``smo-tune`` commands in one child interpreter, each run as the entry point runs
it, for the tests that check many bad inputs (exit code, the one error line, nothing
created): one Python start and one import of numpy, scipy, numba and the package instead
of one per command (0.3-2 s each on a 2-core machine).

Each command is ``sys.exit(studies.cli.main())`` of the installed ``smo-tune`` script, with

- its own stdout and stderr: file descriptors 1 and 2 point at files of its own while it
  runs (so ``print``, logging's handler and anything written at the C level are caught);
- its own working directory and environment (``cwd``, ``env``; the environment is
  restored afterwards);
- a fresh logging set-up (the root logger's handlers removed, so ``main``'s
  ``logging.basicConfig`` applies its ``-q``/``-v`` level as in a new process) and the
  warning filters the interpreter started with;
- ``SystemExit`` turned into its exit code as the interpreter does (``None`` 0, an int,
  any other value printed to stderr and 1), an uncaught exception into its traceback on
  stderr and exit code 1.

What differs from a process per command: a module is imported once, by the first command
that needs it, so output printed at import time (none is known) would show in that
command's stderr only. Commands that need a process of their own (signals, kills, import
side effects, a cold start's output, the entry point itself) keep using ``subprocess``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, logging, os, sys, tempfile, traceback, warnings
from studies.cli import main

if sys.path and sys.path[0] == "":  # -c puts the working folder first: not ours to import
    del sys.path[0]
jobs = json.load(sys.stdin)
filters = list(warnings.filters)
base_env = dict(os.environ)
results = []
for job in jobs:
    os.environ.clear()
    os.environ.update({**base_env, **job["env"]})
    os.chdir(job["cwd"])
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.setLevel(logging.WARNING)
    warnings.filters[:] = filters
    warnings._filters_mutated()
    sys.argv = ["smo-tune", *job["argv"]]
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    os.dup2(files[0].fileno(), 1)
    os.dup2(files[1].fileno(), 2)
    try:
        try:
            rc = main(job["argv"])
        except SystemExit as exc:
            rc = exc.code
        except BaseException:
            traceback.print_exc()
            rc = 1
        if rc is None:
            rc = 0
        elif not isinstance(rc, int):
            print(rc, file=sys.stderr)
            rc = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)
    text = []
    for f in files:
        f.seek(0)
        text.append(f.read().decode(errors="replace"))
        f.close()
    results.append({"rc": rc, "stdout": text[0], "stderr": text[1]})
os.environ.clear()
os.environ.update(base_env)
sys.stdout.write(json.dumps(results))
"""


def run_many(
    jobs: Sequence[Mapping[str, Any]], *, env: Mapping[str, str] | None = None, timeout=300
) -> list[subprocess.CompletedProcess]:
    """Run ``jobs`` -- each ``{"argv": [...], "cwd": path, "env": {...}}`` (``cwd`` and
    ``env`` optional: the current folder, no extra variables) -- in one child interpreter
    (module docstring); one ``CompletedProcess`` per job, in order. ``env`` is the child's
    base environment (default ``os.environ``); the repository is put first on its
    ``PYTHONPATH``."""
    base = dict(os.environ if env is None else env)
    base["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), base.get("PYTHONPATH")) if p)
    payload = [
        {
            "argv": [str(a) for a in job["argv"]],
            "cwd": str(job.get("cwd") or os.getcwd()),
            "env": {k: str(v) for k, v in (job.get("env") or {}).items()},
        }
        for job in jobs
    ]
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD],
        input=json.dumps(payload),
        capture_output=True,
        text=True,
        env=base,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    return [
        subprocess.CompletedProcess(["smo-tune", *job["argv"]], r["rc"], r["stdout"], r["stderr"])
        for job, r in zip(payload, out, strict=True)
    ]
