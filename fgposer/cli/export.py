"""``fgposer export``: a run's poses as BVH, TRC, MOT or STO (docs/exports.md)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers, parents) -> None:
    export = subparsers.add_parser("export",
                                   help="write a run's poses as BVH, TRC, MOT or STO")
    export.add_argument("run_dir", metavar="RUN_DIR", help="a folder `fgposer run` wrote")
    export.add_argument("--format", required=True, choices=("bvh", "trc", "mot", "sto"),
                        help="bvh (Blender, MotionBuilder, Unity), trc (OpenSim markers: the "
                             "joint centres), mot (OpenSim joint angles), sto (OpenSense bone "
                             "orientations); docs/exports.md")
    export.add_argument("--smoothed", action="store_true",
                        help="the window's smoothed estimate instead of the online one")
    export.add_argument("--unit", choices=("m", "cm", "mm"), default="cm",
                        help="BVH length unit (default cm; Blender: import with Scale 0.01)")
    export.add_argument("-o", "--output", metavar="FILE",
                        help="the file to write (default RUN_DIR/poses_online.<format>)")
    export.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    export.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer.errors import OutputExistsError
    from fgposer.export import default_output, export, load_run
    from fgposer.io.atomic import check_writable

    poses = load_run(args.run_dir, smoothed=args.smoothed)
    out = Path(args.output) if args.output else default_output(args.run_dir, args.format,
                                                                args.smoothed)
    if out.exists() and not args.overwrite:
        raise OutputExistsError(f"{out}: exists; pass --overwrite to replace it")
    check_writable(out)
    export(poses, args.format, out, unit=args.unit)
    print(f"wrote {out}: {len(poses.t_s)} frames of the {poses.which} estimate as "
          f"{args.format.upper()}")
    return 0
