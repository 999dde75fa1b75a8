"""Subcommands of this part (registered into ``smo-tune`` by ``tuning.cli``)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add this part's subcommands to the ``smo-tune`` parser (none yet)."""
