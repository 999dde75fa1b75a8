"""A throwaway PostgreSQL server for the RDB tests, on loopback, as an unprivileged user.

``.ci/run`` installs Debian's ``postgresql`` when it is missing; this module finds its
binaries, runs ``initdb`` and ``pg_ctl start`` in a fresh folder (as ``nobody`` when the
tests run as root: PostgreSQL refuses to run as root), listening only on 127.0.0.1 at a
free port with a private socket folder, and stops it with ``pg_ctl stop -m immediate``.
``SMO_TUNE_PG_URL`` (a ``postgresql://`` URL of a server you run) skips all that.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _bindir() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return Path(found[-1]).parent
    exe = shutil.which("initdb")
    return Path(exe).parent if exe else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run_as(user: str | None, argv: list[str]) -> None:
    if user is None:
        cmd = argv
    else:  # su -s /bin/sh nobody -c '...'
        cmd = ["su", "-s", "/bin/sh", user, "-c", " ".join(map(_quote, argv))]
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120)


def _quote(s: str) -> str:
    return "'" + s.replace("'", "'\\''") + "'"


def available() -> str | None:
    """``None`` if a server can be had, else why not (for ``pytest.skip``)."""
    if os.environ.get("SMO_TUNE_PG_URL"):
        return None
    if _bindir() is None:
        return "PostgreSQL is not installed (apt-get install -y postgresql; .ci/run does it)"
    try:
        import psycopg2  # noqa: F401
    except ImportError:
        return "psycopg2 is not installed (pip install -e '.[test]')"
    return None


@contextlib.contextmanager
def server() -> Iterator[str]:
    """Yield the URL of a running server's ``postgres`` database (superuser ``postgres``)."""
    url = os.environ.get("SMO_TUNE_PG_URL")
    if url:
        yield url
        return
    bindir = _bindir()
    assert bindir is not None, available()
    user = "nobody" if os.geteuid() == 0 else None
    root = Path(tempfile.mkdtemp(prefix="smo-tune-pg-", dir="/tmp"))
    data, sock = root / "data", root / "sock"
    sock.mkdir()
    if user is not None:
        shutil.chown(root, user)
        shutil.chown(sock, user)
    port = _free_port()
    opts = f"-p {port} -k {sock} -c listen_addresses=127.0.0.1 -c fsync=off"
    try:
        _run_as(user, [str(bindir / "initdb"), "-D", str(data), "-U", "postgres", "-A", "trust"])
        _run_as(
            user,
            [str(bindir / "pg_ctl"), "-D", str(data), "-l", str(root / "log"), "-o", opts]
            + ["-w", "start"],
        )
        yield f"postgresql+psycopg2://postgres@127.0.0.1:{port}/postgres"
    finally:
        with contextlib.suppress(Exception):
            _run_as(user, [str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"])
        shutil.rmtree(root, ignore_errors=True)


def create_database(url: str, name: str) -> str:
    """Create database ``name`` on the server of ``url``; return its URL."""
    import psycopg2

    base, _, _ = url.rpartition("/")
    dsn = url.replace("postgresql+psycopg2://", "postgresql://")
    conn = psycopg2.connect(dsn)
    try:
        conn.autocommit = True
        with conn.cursor() as cur:
            cur.execute(f'DROP DATABASE IF EXISTS "{name}"')
            cur.execute(f'CREATE DATABASE "{name}"')
    finally:
        conn.close()
    return f"{base}/{name}"
