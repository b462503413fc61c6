"""``fgposer import``: a recording from a lab's own IMU files, keypoints and calibration,
or from a raw log of ``fgposer live`` (module named ``import_``: ``import`` is a keyword)."""

from __future__ import annotations

import argparse
import sys

from fgposer.errors import FgposerError

DESCRIPTION = (
    "Read a lab's own files into a recording for fgposer run. IMUs: "
    "xsens:DIR (MT Manager .txt exports), dot:DIR (Movella DOT CSV), "
    "sto:FILE (OpenSense orientations), csv:DIR (any CSV, with columns.toml), "
    "totalcapture:SEQ_DIR (a TotalCapture sequence). "
    "Keypoints: openpose:DIR@CAMERA or fgposer:DETECT_OUT[@CAMERA], one per "
    "camera. See docs/recording-format.md for how each field is read.")


def _sources(parents):
    """The parent parser of what is read: -o REC, the subject, the IMUs, keypoints, cameras."""
    sources = parents.parent()
    sources.add_argument("-o", "--output", required=True, metavar="REC",
                         help="the recording directory to write")
    sources.add_argument("--height", type=float, metavar="M",
                         help="the subject's height in metres")
    sources.add_argument("--live-log", metavar="FILE.jsonl",
                         help="a raw log of fgposer live (--log): its setup and samples, "
                              "instead of --height/--imu/--keypoints")
    sources.add_argument("--imu", metavar="FORMAT:PATH",
                         help="xsens:DIR | dot:DIR | sto:FILE | csv:DIR | totalcapture:SEQ_DIR "
                              "(a TotalCapture sequence folder, docs/real-data.md)")
    sources.add_argument("--imu-mapping", metavar="FILE",
                         help="which sensor is on which segment: an OpenSense "
                              "myIMUMappings.xml, or a TOML with [imu.<file stem or sensor "
                              "id>] segment = \"...\"")
    sources.add_argument("--keypoints", action="append", metavar="FORMAT:PATH@CAMERA",
                         help="openpose:DIR@CAMERA, or a fgposer detect output "
                              "(fgposer:OUT[@CAMERA]); repeat for each camera")
    sources.add_argument("--calibration", metavar="FILE",
                         help="cameras: a Pose2Sim/Qualisys/Sports2D TOML or fgposer's camera "
                              "TOML")
    sources.add_argument("--fps", type=float, metavar="F",
                         help="frame rate of a JSON folder that has no video beside it")
    sources.add_argument("--csv-columns", metavar="TOML",
                         help="for csv: the column mapping (default DIR/columns.toml)")
    sources.add_argument("--openpose-layout", metavar="NAME",
                         help="the JSON's keypoint model (default: told from the file; 25 "
                              "points are BODY_25 or BODY_25B as the points' places on the "
                              "body say)")
    sources.add_argument("--sto-world", default="z-up", choices=("z-up", "y-up"),
                         help="for sto: the world of its orientations (z-up as OpenSense's "
                              "readers write it, the default; y-up after sensor_to_opensim_"
                              "rotations)")
    return sources


def add_parser(subparsers, parents) -> None:
    hints = parents.hints(
        ("--pose", "the calibration pose held at the start (default: told from the data)"),
        ("--heading-axis", "the reference (pelvis) sensor's axis that points forward, e.g. "
                           "-z (like OpenSense's base_heading_axis), kept in the recording; "
                           "without it run takes the heading from the camera, else from "
                           "walking, else from the layout's convention"),
        ("--reference", "the sensor that carries the heading (default the pelvis one)"),
        ("--clock-offset-ms", "IMU clock minus camera clock, if known (else fgposer run "
                              "estimates it from a foot stamp)"))
    imp = subparsers.add_parser(
        "import", help="a recording from your own IMU files, keypoints and calibration",
        description=DESCRIPTION, parents=[_sources(parents), hints])
    imp.add_argument("--weight", type=float, metavar="KG", help="the subject's mass")
    imp.add_argument("--name", help="the recording's name (default the IMU source's)")
    imp.add_argument("--overwrite", action="store_true", help="replace a recording at REC")
    imp.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer.io.importer import import_recording

    if args.live_log is not None:
        return _import_live_log(args)
    for option, value in (("--height", args.height), ("--imu", args.imu)):
        if value is None:
            raise FgposerError(f"import: {option} is required (or --live-log FILE.jsonl, a "
                               f"raw log of fgposer live)")

    rec, report = import_recording(
        args.output, args.height, args.imu, args.imu_mapping, args.keypoints or [],
        args.calibration, args.fps, columns=args.csv_columns,
        openpose_layout=args.openpose_layout, sto_world=args.sto_world, pose=args.pose,
        heading_axis=args.heading_axis, reference=args.reference,
        clock_offset_ms=args.clock_offset_ms, weight_kg=args.weight, name=args.name,
        overwrite=args.overwrite)
    print(f"wrote {report.output}: {rec.name}, {len(rec.imus)} IMUs, {len(rec.keypoints)} "
          f"camera(s), {rec.duration_s:.1f} s, subject {rec.subject.height_m:.2f} m")
    _print_report(report)
    print(f"next: fgposer run {report.output} -o OUT"
          + ("" if rec.keypoints else " --method imu-only"))
    return 0


def _print_report(report) -> None:
    """The import's report: each IMU, what was left out, each camera, the warnings."""
    print(f"IMUs ({len(report.sensors)}):")
    for s in report.sensors:
        acc = "" if s["accelerometer"] else ", no accelerometer"
        print(f"  {s['name']:10s} {s['id']:>12s}  {s['rate_hz']:6.1f} Hz  "
              f"{s['duration_s']:6.1f} s from {s['start_s']:5.2f} s  "
              f"{s['dropped']:4d} dropped{acc}  ({s['file']})")
        if s["notes"]:
            print(f"  {'':10s} {'; '.join(s['notes'])}")
    if report.left_out:
        print(f"  left out (not in the mapping): {', '.join(report.left_out)}")
    if report.cameras:
        print(f"cameras ({len(report.cameras)}):")
    for c in report.cameras:
        print(f"  {c['name']:10s} {c['layout']:10s} {c['frames']:6d} frames at "
              f"{c['fps']:.2f} Hz ({c['fps_source']}), subject found in "
              f"{100 * c['detection_rate']:.1f}% of frames, "
              f"{100 * c['keypoints_detected']:.1f}% of keypoints detected")
    for warning in report.warnings:
        print(f"warning: {warning}", file=sys.stderr)


def _import_live_log(args: argparse.Namespace) -> int:
    from fgposer.live.rawlog import read_raw_log
    from fgposer.recording import save_recording

    given = [o for o, v in (("--height", args.height), ("--imu", args.imu),
                            ("--keypoints", args.keypoints), ("--calibration", args.calibration))
             if v]
    if given:
        raise FgposerError(f"--live-log: the log's setup line gives the subject, sensors and "
                           f"cameras; drop {', '.join(given)}")
    rec, report = read_raw_log(args.live_log)
    save_recording(rec, args.output, overwrite=args.overwrite)
    print(f"wrote {args.output}: {len(rec.imus)} IMUs, {len(rec.keypoints)} camera(s), "
          f"{rec.duration_s:.1f} s, {report['samples']} samples from {args.live_log}")
    if report["dropped_late"]:
        print(f"warning: {report['dropped_late']} samples out of order were dropped, as live "
              f"drops them", file=sys.stderr)
    if report["cut_off"]:
        print("warning: the log's last line was cut off mid-write (the session was killed); "
              "it is left out", file=sys.stderr)
    print(f"next: fgposer run {args.output} -o OUT"
          + ("" if rec.keypoints else " --method imu-only"))
    return 0
