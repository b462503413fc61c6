"""``fgposer live``: the streaming estimator on a replayed recording or live sources (LSL,
UDP, a camera). This module parses and prints; the session's computing (forward kinematics
for UDP, latency statistics, the report) is fgposer/live/session.py (docs/live.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fgposer.cli.common import clock_offset_s, host_port, print_health
from fgposer.errors import FgposerError

DESCRIPTION = ("The streaming estimator: samples are pushed as they arrive, the calibration "
               "runs on the buffered start (waiting for the hold, then the stamp), then each "
               "frame is estimated as soon as it is ready.")


def _sources(parents):
    """The parent parser of where the stream comes from and how long it runs."""
    src = parents.parent()
    src.add_argument("--replay", metavar="REC", help="play a recording as the stream")
    src.add_argument("--udp-in", metavar="HOST:PORT",
                     help="receive imu and keypoints JSON lines on HOST:PORT (docs/live.md)")
    src.add_argument("--lsl", nargs="?", const="", metavar="PREFIX",
                     help="IMUs from Lab Streaming Layer streams named PREFIX+sensor, or "
                          "one stream with <sensor>_qw... channels (docs/live.md)")
    src.add_argument("--lsl-timeout", type=float, default=5.0, metavar="S",
                     help="with --lsl: how long to look for the streams (default 5 s)")
    src.add_argument("--camera", metavar="0|URL|FILE",
                     help="keypoints from a camera (device index, stream URL or video "
                          "file), detected in their own process")
    src.add_argument("--camera-name", metavar="NAME",
                     help="with --camera: the setup's camera it is (default: its first)")
    src.add_argument("--model", default="movenet-lightning",
                     help="with --camera: the keypoint detector (default movenet-lightning)")
    src.add_argument("--models-dir", metavar="DIR", help="with --camera: the ONNX models")
    src.add_argument("--setup", metavar="REC",
                     help="for live sources: a recording of the same setup (subject, "
                          "sensors on their segments, cameras), e.g. an earlier import")
    src.add_argument("--log", metavar="FILE.jsonl",
                     help="for live sources: append every sample to FILE as it arrives "
                          "(fgposer import --live-log turns it into a recording)")
    src.add_argument("--idle-s", type=float, default=2.0, metavar="S",
                     help="for live sources: stop when nothing came for S seconds "
                          "(default 2)")
    src.add_argument("--duration", type=float, metavar="S",
                     help="for live sources: stop after S seconds (default: until idle or "
                          "Ctrl-C)")
    src.add_argument("--speed", type=float, metavar="X",
                     help="replay at X times real time (default: as fast as possible)")
    return src


def add_parser(subparsers, parents) -> None:
    hints = parents.hints(
        ("--clock-offset-ms", "IMU clock minus camera clock, if known (else from the stamp)"),
        ("--pose", "the calibration pose held (default: the setup's, else auto)"),
        ("--heading-axis", "the reference sensor's axis that points forward, e.g. -z"),
        ("--reference", "the sensor on the pelvis that carries the heading"),
        pose_choices=("tpose", "npose", "auto"))
    live = subparsers.add_parser(
        "live", help="estimate a stream as it comes (a replayed recording)",
        description=DESCRIPTION, parents=[_sources(parents), parents.method(), hints])
    live.add_argument("-o", "--output", metavar="OUT", help="write what run writes, at the end")
    live.add_argument("--no-rrd", action="store_true", help="with -o: no timeline.rrd")
    live.add_argument("--udp", metavar="HOST:PORT",
                      help="send every pose (and the calibration's state) as JSON lines over "
                           "UDP (docs/live.md)")
    parents.viewer(live, "open a rerun viewer and stream the poses to it as they come",
                   "stream the poses to a running rerun viewer (URL or port)")
    live.add_argument("--report", metavar="FILE.json",
                      help="frames, dropped frames, latency (median, p95), CPU use")
    live.set_defaults(func=run)


def _live_sources(args: argparse.Namespace) -> str:
    """Which source the options name: "replay" or "live" (LSL, UDP, camera); a user's
    mistake in combining them is one line."""
    live = [name for name, value in (("--udp-in", args.udp_in), ("--lsl", args.lsl),
                                     ("--camera", args.camera)) if value is not None]
    if args.replay is not None:
        if live:
            raise FgposerError(f"live: --replay plays a recording; it takes no other source "
                               f"(got {', '.join(live)})")
        if args.log is not None:
            raise FgposerError("--log: a replay is already a recording; --log is for live "
                               "sources")
        return "replay"
    if args.udp_in is None and args.lsl is None:
        raise FgposerError("live: expected a source: --replay REC, or IMUs from --lsl or "
                           "--udp-in HOST:PORT (with --setup REC, and --camera for video)")
    if args.setup is None:
        raise FgposerError(f"{live[0]}: needs --setup REC, a recording of the same setup (its "
                           f"subject, sensors on their segments, cameras), e.g. an import")
    if args.speed is not None:
        raise FgposerError("--speed: only for --replay (a live source runs at its own rate)")
    return "live"


def _live_online(args, rec, method, on_state):
    """The OnlineEstimator for the options: a replay's or a setup's sensors and cameras;
    with --camera, the setup's camera (``--camera-name``) with the detector's layout."""
    from fgposer.detect import DETECTOR_LAYOUTS
    from fgposer.live.replay import online_estimator_for

    if args.camera is not None:
        if args.model not in DETECTOR_LAYOUTS:
            raise FgposerError(f"--model {args.model!r}: expected one of "
                               f"{', '.join(DETECTOR_LAYOUTS)}")
        name = args.camera_name or next(iter(rec.keypoints), next(iter(rec.cameras), None))
        if name is None or name not in rec.cameras:
            raise FgposerError(
                f"--camera: the setup {args.setup} has no camera "
                f"{'named ' + repr(name) if name else ''}(cameras: "
                f"{', '.join(rec.cameras) or 'none'}); its calibration is needed")
        cameras, layouts = {name: rec.cameras[name]}, {name: DETECTOR_LAYOUTS[args.model]}
    elif args.replay is not None or args.udp_in is not None:
        cameras = layouts = None  # the recording's cameras with keypoints
    else:  # IMUs alone
        cameras, layouts = {}, {}
    if args.heading_axis is not None:
        from fgposer.estimator.heading import parse_axis

        parse_axis(args.heading_axis)
    if args.reference is not None and args.reference not in rec.imus:
        raise FgposerError(f"--reference {args.reference!r}: not a sensor of the setup "
                           f"({', '.join(rec.imus)})")
    return online_estimator_for(rec, method, cameras, layouts,
                                clock_offset_s=clock_offset_s(args), pose=args.pose,
                                heading_axis=args.heading_axis, reference=args.reference,
                                on_state=on_state)


def _open_live_sources(args, online, udp_in) -> list:
    """The IMU source (--lsl or --udp-in) and the camera (--camera), opened; any that
    cannot open is one line, and those already open are closed."""
    sources: list = []
    try:
        if udp_in is not None:
            from fgposer.live.sources import UdpSource

            source = UdpSource(*udp_in)
            sources.append(source)
            print(f"live: listening on {source.address[0]}:{source.address[1]}",
                  file=sys.stderr)
        if args.lsl is not None:
            from fgposer.live.lsl import LslImuSource

            sources.append(LslImuSource(list(online.sensors), stream_prefix=args.lsl,
                                        resolve_timeout_s=args.lsl_timeout))
            print(f"live: LSL streams for {len(online.sensors)} sensors found",
                  file=sys.stderr)
        if args.camera is not None:
            from fgposer.live.camera import CameraSource, parse_camera_spec

            name = next(iter(online.cameras))
            source = CameraSource(parse_camera_spec(args.camera), online.cameras[name],
                                  model=args.model, models_dir=args.models_dir)
            sources.append(source)
            print(f"live: camera {args.camera} as {name}: {source.fps:.0f} fps, "
                  f"{args.model} in its own process", file=sys.stderr)
    except BaseException:
        for source in sources:
            source.close()
        raise
    return sources


def _stream(args, kind: str, rec, online, method, udp_in, sender, live_url):
    """Run the session: the sources (or the replay) into ``online``, each pose to the
    timeline and the UDP sender as it comes; everything opened is closed at the end.
    Returns (poses, counts, wall_s, cpu_s)."""
    from fgposer import viz
    from fgposer.live.replay import replay
    from fgposer.live.session import SessionClock, pose_message_for

    sources, raw_log, counts, timeline, poses = [], None, {}, None, []

    def on_pose(pose) -> None:
        poses.append(pose)
        if timeline is not None:
            timeline.log_pose(pose)
        if sender is not None:
            sender.send(pose_message_for(online.skeleton, pose))

    try:
        if kind == "live":
            sources = _open_live_sources(args, online, udp_in)
            if args.log is not None:
                from fgposer.live.rawlog import RawLog

                raw_log = RawLog(args.log, online, name=Path(args.setup).name)
        if live_url is not None:
            timeline = viz.TimelineStream(None, online.cameras, online.skeleton, method.name,
                                          connect=live_url)
        print(f"live: {online.state.value}: {online.message}", file=sys.stderr)
        clock = SessionClock.start()
        if kind == "live":
            from fgposer.live.sources import run_sources

            counts = run_sources(online, sources, on_pose=on_pose, idle_s=args.idle_s,
                                 duration_s=args.duration,
                                 on_sample=None if raw_log is None else raw_log.sample)
            print("live: " + ", ".join(f"{k} {v}" for k, v in counts.items()), file=sys.stderr)
        else:
            replay(rec, online, speed=args.speed, on_pose=on_pose)
    finally:
        for source in sources:
            source.close()
        if raw_log is not None:
            raw_log.close()
            print(f"live: raw log of {raw_log.lines - 1} samples in {args.log} (fgposer "
                  f"import --live-log {args.log} -o REC turns it into a recording)",
                  file=sys.stderr)
        if sender is not None:
            sender.close()
        if timeline is not None:
            timeline.close()
    return (poses, counts, *clock.stop())


def _print_summary(report: dict, kind: str, online, args) -> None:
    """The session's last line (frames, latency, CPU) and a warning per clock step."""
    lat_median, lat_p95 = report["latency_ms_median"], report["latency_ms_p95"]
    cam_median, cam_p95 = report["camera_latency_ms_median"], report["camera_latency_ms_p95"]
    timed = lat_median is not None and (args.speed or kind == "live")
    print(f"live: {report['frames']} frames in {report['wall_s']:.1f} s"
          + (f", latency {lat_median:.1f} ms median, {lat_p95:.1f} ms p95" if timed else "")
          + (f"; camera frame to pose {cam_median:.1f} ms median, {cam_p95:.1f} ms p95, "
             f"{report['camera_fps']:.1f} fps" if cam_median is not None and kind == "live"
             else "")
          + f", CPU {report['cpu_percent']:.0f}%")
    for name, at, step in online.clock_steps:
        print(f"warning: the clock of {name} stepped {step:+.3f} s at {at:.2f} s; its samples "
              f"were re-timed from there (frames flagged clock_step)", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from fgposer import pipeline, viz
    from fgposer.estimator.methods import load_method
    from fgposer.live.replay import setup_of
    from fgposer.live.session import session_report, udp_sender
    from fgposer.recording import load_recording

    kind = _live_sources(args)
    if args.speed is not None and not args.speed > 0:
        raise FgposerError(f"--speed {args.speed}: expected a positive factor (1 = real time)")
    if args.duration is not None and not args.duration > 0:
        raise FgposerError(f"--duration {args.duration}: expected seconds > 0")
    rec = load_recording(args.replay) if kind == "replay" else setup_of(
        load_recording(args.setup))
    method = load_method(args.method, lag=args.lag)
    if args.output:
        pipeline.check_output(args.output, pipeline.RUN_MARKER, "an fgposer run output")
    udp_in = host_port(args.udp_in, "--udp-in") if args.udp_in is not None else None
    sender = udp_sender(*host_port(args.udp, "--udp"), rec, method.name) if args.udp \
        else None

    def on_state(state, message) -> None:
        print(f"live: {state.value}: {message}", file=sys.stderr)
        if sender is not None:
            from fgposer.live.udp import status_message

            sender.send(status_message(state.value, message))

    live_url = viz.viewer_url(spawn=args.spawn, connect=args.connect)
    online = _live_online(args, rec, method, on_state)
    poses, counts, wall_s, cpu_s = _stream(args, kind, rec, online, method, udp_in, sender,
                                           live_url)
    report = session_report(poses, online, wall_s, cpu_s, args.speed, counts)
    _print_summary(report, kind, online, args)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2))
    if args.output:
        out_rec = rec if kind == "replay" else online.buffered_recording()
        doc = pipeline.write_run(args.output, out_rec, online.to_estimate(),
                                 timeline=not args.no_rrd)
        print(f"wrote {args.output}")
        print_health([doc])
    return 130 if counts.get("interrupted") else 0
