"""Command-line values every subcommand shares: an output path, a count, an output folder.

Each subcommand's parser (``simulate``, ``observe``, ``sweep``, ``tune``, ``study``) reads
``--out`` with :func:`out_path`, so an empty or blank value (an unset shell variable,
``--out "$DIR"``) is refused at parsing, before any work, instead of being taken as the
working folder (``Path("")`` is ``.``). Counts go through :func:`check_count` (one
wording: ``--trials must be an integer in [1, 20000], got 0``), and an output folder
that is a file gets one line from :func:`check_folder` whichever command refuses it.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .errors import InputError
from .validate import show


def out_path(text: str) -> Path:
    """``argparse`` type of ``--out``: the path, unless it is empty or only white space.

    Raises
    ------
    argparse.ArgumentTypeError
        ``''`` or ``'  '`` (the parser turns it into one line and exit code 2).
    """
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a path, got {text!r} (empty or blank)")
    return Path(text)


def check_count(name: str, value: object, hi: int, *, lo: int = 1) -> int:
    """Return ``value`` if it is an integer in ``[lo, hi]``, else one line.

    Raises
    ------
    InputError
        ``--seeds must be an integer in [1, 10], got 1000000000000``.
    """
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise InputError(f"{name} must be an integer in [{lo}, {hi}], got {show(value)}")
    return int(value)


def check_folder(out: str | os.PathLike[str], what: str = "an output folder") -> Path:
    """``out`` as a ``Path`` if it is a folder or does not exist yet, else one line (the
    same for every subcommand).

    Raises
    ------
    InputError
        ``--out 'runs/x' is a file; give an output folder``.
    """
    path = Path(out)
    if os.path.lexists(path) and not path.is_dir():
        kind = "a file" if path.is_file() else "not a folder"
        raise InputError(f"--out {str(out)!r} is {kind}; give {what}")
    return path
