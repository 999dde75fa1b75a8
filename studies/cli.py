"""``smo-tune``: the command-line entry point, and its ``study`` subcommand.

The entry point (``[project.scripts] smo-tune = "studies.cli:main"``) lives here, in the
top layer, because it assembles every layer's subcommands: ``models.cli`` (simulate),
``smo.cli`` (observe, presets), ``tuning.cli`` (tune, sweep) and this module's
``study``. Plain argparse in Optuna's ``cli.py`` pattern: each part registers its own
subcommands with ``register(sub, common)``; :func:`build_parser` adds the shared
``-v/-q`` flags; a bad flag is one line and exit code 2 (:class:`Parser`, for every
subcommand) and :func:`main` turns bad input into exit code 2 with one line (numeric
warnings the bad input caused are dropped; on any other exit they are shown at the end).

``smo-tune study [NAME|PATH] --out DIR [--quick]`` builds a study report. Heavy imports
happen inside the handler, so ``smo-tune --help`` stays fast. The layers' CLIs are
imported by :func:`build_parser`, inside :func:`main`: a Ctrl-C while they load ends the
program like one later (exit 130, one line), not with a traceback.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
import warnings
from collections.abc import Sequence
from typing import NoReturn

from models.arguments import out_path
from models.errors import InputError, RunFailed


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr, exit code 2:
    ``smo-tune tune: error: unrecognized arguments: --bogus (see smo-tune tune --help)``.

    Every subcommand's parser is one too (``add_subparsers`` makes its parsers of the
    parent's class), and an unrecognised argument is reported by the subcommand it was
    given to, not by ``smo-tune``.
    """

    def error(self, message: str) -> NoReturn:
        """Print one line naming the command and where its usage is, and exit 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[no-untyped-def]
        ns, extras = super().parse_known_args(args, namespace)
        if extras and not hasattr(ns, "_parser"):
            ns._parser = self  # the innermost subcommand that left arguments over
        return ns, extras

    def parse_args(self, args=None, namespace=None):  # type: ignore[no-untyped-def]
        ns, extras = self.parse_known_args(args, namespace)
        owner = vars(ns).pop("_parser", self)
        if extras:
            owner.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns


def build_parser() -> argparse.ArgumentParser:
    """The full ``smo-tune`` parser with every subcommand registered (:class:`Parser`)."""
    # the layers' CLIs import numpy, numba, ...: imported here, a Ctrl-C meanwhile is
    # answered by main() (exit 130, one line), not with a traceback of the import
    from models import cli as models_cli  # lazy: startup
    from smo import cli as smo_cli  # lazy: startup
    from tuning import cli as tuning_cli  # lazy: startup

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars or info")

    parser = Parser(
        prog="smo-tune",
        description=(
            "Sliding-mode observers (FOSMO, SOSMO) for longitudinal tire force: simulate "
            "ground truth in MuJoCo, run observers for many gain settings at once, tune "
            "gains with Optuna, build study reports."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in (models_cli.register, smo_cli.register, tuning_cli.register, register):
        add(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``smo-tune``; returns the process exit code (0 ok, 2 bad input, 1 failure,
    130 interrupted)."""
    try:
        parser = build_parser()
    except KeyboardInterrupt:  # while the program is still being imported
        print("smo-tune: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    logging.basicConfig(level=level, format="%(message)s")
    previous = signal.signal(signal.SIGTERM, _terminate)
    # numeric warnings (numpy's RuntimeWarning on an overflow, ...) are held back and shown
    # when the command ends, after its output; bad input that caused them gets its one
    # error line and nothing else
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            return int(args.func(args) or 0)
    except InputError as exc:
        caught.clear()
        print(f"smo-tune {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except RunFailed as exc:  # e.g. a storage that stopped answering: what was told is kept
        print(f"smo-tune {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # an output path that is read-only, under a file, on a full disk
        caught.clear()
        what = f"cannot write {exc.filename}: " if exc.filename else ""
        print(f"smo-tune {args.command}: error: {what}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except Terminated:
        print(
            f"smo-tune {args.command}: terminated (SIGTERM); finished work is kept", file=sys.stderr
        )
        return 143
    except KeyboardInterrupt:
        print(f"smo-tune {args.command}: interrupted; finished work is kept", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno, w.file, w.line)
        if argv is None:  # the program itself: what is left is the interpreter's exit
            signal.signal(signal.SIGINT, _interrupted_at_exit)


def _interrupted_at_exit(signum: int, frame: object) -> None:
    """Ctrl-C once :func:`main` has returned, while the interpreter shuts down (it joins
    the kernel's worker threads): every file is written; one line and exit code 130, not
    a traceback of ``threading._shutdown``."""
    sys.stdout.flush()
    print("smo-tune: interrupted while exiting; finished work is kept", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so every ``finally`` and every
    ``except BaseException`` clean-up runs as for Ctrl-C (a tune fails its unfinished
    batch in the storage instead of leaving it RUNNING). Like Ctrl-C's
    ``KeyboardInterrupt`` it is held until a journal operation or a trial's ask is whole
    (:func:`tuning.storage.signals_held`)."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated()


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``study`` subcommand to the ``smo-tune`` parser."""
    p = sub.add_parser(
        "study",
        parents=[common],
        help="run a study (paper, pareto, robustness, main) into a report folder",
        description=(
            "Build a study report: report.md with the figures inline, the PNGs under "
            "figures/, every number as CSV under data/, recommended presets under presets/. "
            "Without a name it runs the main job: the paper's Section 5 plus a short Pareto "
            "study. Ground truth and tuning results are cached under $SMO_TUNE_CACHE "
            "(default .cache/smo-tune), so a rerun is fast and a changed study is recomputed. "
            "An output folder holding another study's report is refused; the same study's "
            "report is replaced when the new one is complete (files you added to the "
            "folder are kept). An empty folder (also .) is filled; a symlink to a folder is "
            "written through."
        ),
    )
    p.add_argument(
        "study",
        nargs="?",
        default=None,
        metavar="NAME|PATH",
        help="a shipped study (main, paper, pareto, robustness) or a study .toml file "
        "(default: main); --list names them",
    )
    p.add_argument(
        "--out", type=out_path, metavar="DIR", help="report folder (default: reports/NAME)"
    )
    p.add_argument("--quick", action="store_true", help="the study's [quick] budget (a smoke run)")
    p.add_argument("--list", action="store_true", help="list the shipped studies and exit")
    p.set_defaults(func=_study)


def _study(args: argparse.Namespace) -> int:
    from . import spec as spec_mod  # lazy: startup (it imports smo)

    if args.list:
        for name in spec_mod.names():
            s = spec_mod.load(name)
            print(f"{name:12s} {s.kind:11s} {s.title}")
        return 0
    spec = spec_mod.load(args.study, quick=args.quick)
    from .runner import run  # lazy: startup (optuna)

    out = args.out or f"reports/{spec.name}"
    t0 = time.perf_counter()
    path = run(spec, out, quiet=args.quiet)
    print(f"report: {path} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
