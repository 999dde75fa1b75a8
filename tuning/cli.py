"""``smo-tune``: the command-line entry point (Optuna's ``cli.py`` pattern).

Plain argparse, one small function per subcommand. Each part of the project registers
its own subcommands (``models.cli``: simulate; ``smo.cli``: observe, presets;
``tuning.commands``: tune, sweep; ``studies.cli``: study); this module only assembles
them, adds the shared ``-v/-q`` flags and turns bad input into exit code 2 with one line.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from models.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    """The full ``smo-tune`` parser with every subcommand registered."""
    from models import cli as models_cli
    from smo import cli as smo_cli
    from studies import cli as studies_cli
    from tuning import commands as tuning_commands

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars or info")

    parser = argparse.ArgumentParser(
        prog="smo-tune",
        description=(
            "Sliding-mode observers (FOSMO, SOSMO) for longitudinal tire force: simulate "
            "ground truth in MuJoCo, run observers for many gain settings at once, tune "
            "gains with Optuna, build study reports."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in (models_cli, smo_cli, tuning_commands, studies_cli):
        module.register(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``smo-tune``; returns the process exit code (0 ok, 2 bad input, 1 failure)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    logging.basicConfig(level=level, format="%(message)s")
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"smo-tune {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"smo-tune {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
