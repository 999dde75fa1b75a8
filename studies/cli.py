"""``smo-tune study [NAME|PATH] --out DIR [--quick]``: build a study report.

Registered into ``smo-tune`` by ``tuning.cli``. Heavy imports happen inside the handler,
so ``smo-tune --help`` stays fast.
"""

from __future__ import annotations

import argparse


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
            "report is replaced as a whole."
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
    p.add_argument("--out", metavar="DIR", help="report folder (default: reports/NAME)")
    p.add_argument("--quick", action="store_true", help="the study's [quick] budget (a smoke run)")
    p.add_argument("--list", action="store_true", help="list the shipped studies and exit")
    p.set_defaults(func=_study)


def _study(args: argparse.Namespace) -> int:
    import time

    from . import spec as spec_mod

    if args.list:
        for name in spec_mod.names():
            s = spec_mod.load(name)
            print(f"{name:12s} {s.kind:11s} {s.title}")
        return 0
    spec = spec_mod.load(args.study, quick=args.quick)
    from .runner import run

    out = args.out or f"reports/{spec.name}"
    t0 = time.perf_counter()
    path = run(spec, out, quiet=args.quiet)
    print(f"report: {path} ({time.perf_counter() - t0:.0f} s)")
    return 0
