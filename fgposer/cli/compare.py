"""``fgposer compare``: several methods on one recording, one timeline side by side."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fgposer.cli.common import (
    clock_offset_s,
    interrupted,
    metrics_table,
    print_calibration,
    print_health,
    progress,
)
from fgposer.errors import FgposerError


def add_parser(subparsers, parents) -> None:
    methods = parents.parent()
    methods.add_argument("--methods", default="full,fixed-lag", metavar="A,B[,C]",
                         help="comma-separated methods (default full,fixed-lag)")
    hints = parents.hints(("--clock-offset-ms", None), ("--pose", "as for run"),
                          ("--heading-axis", "as for run"))
    output = parents.output("OUT", "replace an earlier compare output at OUT (whole)")
    compare = subparsers.add_parser(
        "compare", help="run several methods, one timeline side by side",
        parents=[methods, parents.method(method=False), hints, output])
    compare.add_argument("directory", metavar="DIR", help="a recording directory")
    compare.add_argument("--uncertainty", action="store_true",
                         help="as for run, for every method")
    parents.viewer(compare,
                   "open a rerun viewer and stream the timeline to it as it is written",
                   "stream the timeline to a running rerun viewer (URL or port)")
    compare.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer import pipeline, viz
    from fgposer.estimator.methods import load_method
    from fgposer.recording import load_recording

    rec = load_recording(args.directory)
    pipeline.check_output(args.output, pipeline.COMPARE_MARKER, "an fgposer compare output",
                          args.overwrite)
    names = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not names:
        raise FgposerError(f"--methods {args.methods!r}: expected method names separated by "
                           f"commas, e.g. full,fixed-lag")
    methods = [load_method(name, lag=args.lag) for name in names]  # fail before any work
    live = viz.viewer_url(spawn=args.spawn, connect=args.connect)
    estimates, _ = pipeline.estimate_methods(
        rec, methods, clock_offset_s=clock_offset_s(args), pose=args.pose,
        heading_axis=args.heading_axis, progress=progress, on_calibrated=print_calibration,
        uncertainty=args.uncertainty)
    rows = pipeline.write_comparison(args.output, rec, estimates, connect=live,
                                     overwrite=args.overwrite)
    path = Path(args.output) / "timeline.rrd"
    if rec.truth is not None:
        print(metrics_table(rows))
    print(f"timeline with {', '.join(names)} side by side: rerun {path}")
    print_health(rows)
    stopped = interrupted(estimates, args.output)
    if stopped:
        done = ", ".join(e.method for e in estimates)
        print(f"fgposer compare: {stopped}; methods written: {done}", file=sys.stderr)
        return 130
    return 0
