"""The ``fgposer`` command line: one module per command, each with ``add_parser(subparsers,
parents)`` and ``run(args)``; common.py holds the shared parent parsers, the error and
exit-code handling and the printing helpers. Argument parsing and printing only; the
library computes (docs/design.md, "Code layout")."""

from __future__ import annotations

import argparse

import fgposer
from fgposer.cli import (
    bench,
    calibrate,
    compare,
    demo,
    detect,
    export,
    import_,
    info,
    inspect_,
    live,
    run,
    simulate,
    tune,
    view,
)
from fgposer.cli.common import Parents, run_command

# the commands in the order `fgposer --help` lists them
COMMANDS = (info, simulate, run, export, compare, live, view, detect, import_, calibrate,
            bench, tune, demo, inspect_)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fgposer",
        description="Online 3D human motion capture from body-worn IMUs and one camera.",
    )
    parser.add_argument("--version", action="version", version=f"fgposer {fgposer.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub, Parents)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a command: its exit code (common.run_command says which)."""
    return run_command(build_parser().parse_args(argv))
