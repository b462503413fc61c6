"""``fgposer view``: open a saved timeline in the rerun viewer."""

from __future__ import annotations

import argparse
from pathlib import Path

from fgposer.errors import MissingFileError


def add_parser(subparsers, parents) -> None:
    view = subparsers.add_parser("view", help="open a saved timeline in the rerun viewer")
    view.add_argument("path", metavar="OUT", help="an output folder or a .rrd file")
    view.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer import viz

    path = Path(args.path)
    if path.is_dir():
        path = path / "timeline.rrd"
    if not path.is_file():
        raise MissingFileError(f"{path}: no timeline here (fgposer run writes OUT/timeline.rrd)")
    viz.view(path)
    return 0
