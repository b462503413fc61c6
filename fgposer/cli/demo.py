"""``fgposer demo``: simulate a walk and compare the methods on it (fgposer/demo.py)."""

from __future__ import annotations

import argparse
import sys

from fgposer.cli.common import metrics_table, print_health, progress


def add_parser(subparsers, parents) -> None:
    demo = subparsers.add_parser("demo", help="simulate a walk and compare the methods on it")
    demo.add_argument("-o", "--output", default="fgposer-demo", metavar="DIR",
                      help="output folder (default ./fgposer-demo)")
    demo.add_argument("--duration", type=float, default=60.0, metavar="S")
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer.demo import run_demo

    print(f"fgposer demo: a {args.duration:.0f} s procedural walk, 13 IMUs and one camera, "
          f"realistic noise, seed {args.seed}; writing to {args.output}/", file=sys.stderr)
    rows = run_demo(args.output, duration_s=args.duration, seed=args.seed,
                    progress=progress)
    print(metrics_table(rows))
    print(f"outputs in {args.output}/ (recording/, per method poses, frames.csv, "
          f"metrics.json); the timeline: rerun {args.output}/timeline.rrd")
    print_health(rows)
    return 0
