"""``fgposer inspect``: a recording directory's summary (module named ``inspect_`` so as
not to shadow the standard library's ``inspect``)."""

from __future__ import annotations

import argparse
import json

from fgposer.cli.common import hz


def add_parser(subparsers, parents) -> None:
    inspect = subparsers.add_parser("inspect", help="summarise a recording directory")
    inspect.add_argument("directory", metavar="DIR")
    inspect.add_argument("--json", action="store_true")
    inspect.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer.sim.simulate import summarize

    summary = summarize(args.directory)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{summary['name']}: {summary['duration_s']:.2f} s, subject "
          f"{summary['subject_height_m']:.2f} m, ground truth: "
          f"{'yes' if summary['ground_truth'] else 'no'}"
          f"{', simulated' if summary['simulated'] else ''}")
    print(f"IMUs ({len(summary['imus'])}):")
    for name, imu in summary["imus"].items():
        print(f"  {name:14s} on {imu['segment']:12s} {imu['samples']:6d} samples "
              f"at {hz(imu['rate_hz'])}")
    print(f"cameras ({len(summary['cameras'])}):")
    for name, cam in summary["cameras"].items():
        line = (f"  {name:8s} {cam['size_px'][0]}x{cam['size_px'][1]} px, fx {cam['fx_px']:.0f}"
                f" px, at {cam['position_m']} m")
        if "layout" in cam:
            line += (f"\n           {cam['layout']}: {cam['frames']} frames at "
                     f"{hz(cam['rate_hz'])}, detection rate {100 * cam['detection_rate']:.1f}%"
                     f", no person in {100 * cam['frames_without_person']:.1f}% of frames, "
                     f"mean conf {cam['mean_conf_detected']:.2f}")
        if "outlier_rate" in cam:
            line += (f"\n           outliers {100 * cam['outlier_rate']:.1f}% of detections, "
                     f"left/right swaps {100 * cam['swap_rate']:.1f}% of frames, "
                     f"self-occluded {100 * cam['occluded_rate']:.1f}%")
        print(line)
    meta = {k: v for k, v in summary["meta"].items() if not k.startswith("motion_")}
    if meta:
        print("meta: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    return 0
