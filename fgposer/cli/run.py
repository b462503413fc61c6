"""``fgposer run``: estimate the poses of a recording and write them (docs/design.md)."""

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

UNCERTAINTY_HELP = (
    "also compute each frame's marginal covariance of the root (pelvis) position (fixed-lag: "
    "the window's, as the frame leaves it; per frame: the frame's own): written as "
    "root_position_cov_m2 (F, 3, 3, world frame, m^2) in poses.npz, root_sigma_cm in "
    "frames.csv and an \"uncertainty\" section in metrics.json. It costs time per frame "
    "(fixed-lag about as much again as the solve; metrics.json speed.uncertainty_ms_median) "
    "and never changes the poses; docs/estimator.md")


def add_parser(subparsers, parents) -> None:
    from fgposer.estimator.methods import available_methods

    config = parents.config("PATH", "weights TOML (e.g. from fgposer tune)")
    hints = parents.hints(
        ("--clock-offset-ms", "IMU clock minus camera clock, instead of the foot-stamp estimate"),
        ("--reference", "the IMU strapped along its bone's axes (default: the one on the "
                        "pelvis); it fixes the subject's heading at calibration"),
        ("--pose", "the pose held at the start: T-pose (arms out) or N-pose (arms "
                   "down, as OpenSense calibrates); default the recording's, else told "
                   "from the camera or the arms' swing"),
        ("--heading-axis", "the reference sensor's axis that points forward, e.g. -z (like "
                           "OpenSense's base_heading_axis); default the recording's. With a "
                           "camera, the motion it sees after the hold decides the heading "
                           "and this axis is checked against it; without one, this axis, "
                           "else the first steps of walking, else the layout's convention "
                           "(the choice is printed and kept in calibration.json)"))
    method = parents.method(f"{', '.join(available_methods())} (default fixed-lag; configs/"
                            f"methods), or a method TOML", "window length in frames")
    output = parents.output("OUT", "replace an earlier run output at OUT (whole)")
    run_ = subparsers.add_parser("run", help="estimate the poses of a recording",
                                 parents=[method, config, hints, output])
    run_.add_argument("directory", metavar="DIR", help="a recording directory")
    run_.add_argument("--no-rrd", action="store_true", help="do not write OUT/timeline.rrd")
    run_.add_argument("--export", metavar="FORMATS",
                      help="also write the poses as bvh, trc, mot and/or sto (comma-separated) "
                           "in OUT: poses_online.bvh, ... (and poses_smoothed.* for a window "
                           "method); docs/exports.md")
    run_.add_argument("--unit", choices=("m", "cm", "mm"), default="cm",
                      help="BVH length unit (default cm; Blender: import with Scale 0.01)")
    run_.add_argument("--uncertainty", action="store_true", help=UNCERTAINTY_HELP)
    parents.viewer(run_, "open a rerun viewer and stream the timeline to it as it is written",
                   "stream the timeline to a running rerun viewer, e.g. "
                   "rerun+http://127.0.0.1:9876/proxy (or just its port)")
    run_.set_defaults(func=run)


def _flag_summary(est, output: str) -> str | None:
    from fgposer.flags import FLAG_NAMES

    flagged = int((est.flags != 0).sum())
    if not flagged:
        return None
    counts = ", ".join(f"{int((est.flags & bit != 0).sum())} {name.replace('_', ' ')}"
                       for bit, name in FLAG_NAMES.items() if (est.flags & bit).any())
    return f"{flagged} of {len(est.flags)} frames flagged: {counts} (see {output}/frames.csv)"


def _uncertainty_summary(est, output: str) -> str:
    import numpy as np

    from fgposer.estimator.results import root_sigma_cm

    sigma = root_sigma_cm(est.root_cov)
    ok = np.isfinite(sigma)
    which = "smoothed" if est.T_smoothed is not None else "online"
    median = f"{np.median(sigma[ok]):.1f} cm median" if ok.any() else "none finite"
    return (f"root position sigma ({which}, worst direction): {median}, {int(ok.sum())} of "
            f"{len(sigma)} frames; {np.median(est.uncertainty_ms):.2f} ms/frame median to "
            f"compute (see {output}/frames.csv root_sigma_cm, poses.npz root_position_cov_m2)")


def run(args: argparse.Namespace) -> int:
    from fgposer import pipeline, viz
    from fgposer.estimator.methods import load_method
    from fgposer.export import parse_formats
    from fgposer.recording import load_recording

    rec = load_recording(args.directory)
    method = load_method(args.method, config=args.config, lag=args.lag)
    exports = parse_formats(args.export) if args.export else ()
    pipeline.check_output(args.output, pipeline.RUN_MARKER, "an fgposer run output",
                          args.overwrite)
    live = viz.viewer_url(spawn=args.spawn, connect=args.connect)  # fail before the work
    (est,), _ = pipeline.estimate_methods(
        rec, [method], clock_offset_s=clock_offset_s(args), reference=args.reference,
        pose=args.pose, heading_axis=args.heading_axis, progress=progress,
        on_calibrated=print_calibration, uncertainty=args.uncertainty)
    doc = pipeline.write_run(args.output, rec, est, timeline=not args.no_rrd, connect=live,
                             exports=exports, unit=args.unit, overwrite=args.overwrite)
    print(f"wrote {args.output}: {len(est.t_s)} frames, method {method.name}"
          + (f"; exported {', '.join(exports)} (poses_online.*"
             + (", poses_smoothed.*" if est.T_smoothed is not None else "") + ")"
             if exports else ""))
    if not args.no_rrd:
        print(f"timeline: rerun {Path(args.output) / 'timeline.rrd'}")
    if "online" in doc:
        print(metrics_table([doc]))
    summary = _flag_summary(est, args.output)
    if summary:
        print(summary)
    if est.root_cov is not None:
        print(_uncertainty_summary(est, args.output))
    print_health([doc])
    stopped = interrupted([est], args.output)
    if stopped:
        print(f"fgposer run: {stopped}", file=sys.stderr)
        return 130
    return 0
