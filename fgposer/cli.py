"""The ``fgposer`` command line. Argument parsing and printing only; the library computes."""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import sys
import warnings
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

import fgposer
from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
from fgposer.errors import FgposerError, MissingFileError
from fgposer.imu import available_sensor_layouts, load_sensor_layout

_DEPENDENCIES = ("numpy", "gtsam", "opencv-python-headless", "onnxruntime", "rerun-sdk",
                 "tomli-w")


def _versions() -> dict[str, str]:
    out = {"fgposer": fgposer.__version__, "python": platform.python_version()}
    for name in _DEPENDENCIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _body_summary(height_m: float) -> dict:
    skel = Skeleton.from_height(height_m)
    T = np.eye(4)
    T[2, 3] = skel.standing_root_height()
    pose = forward_kinematics(skel, T, skel.zero_pose())
    joints = []
    for j, name in enumerate(skel.joint_names):
        dofs = skel.dof_slices[j]
        joints.append({
            "name": name,
            "parent": skel.joint_names[skel.parents[j]] if skel.parents[j] >= 0 else None,
            "kind": skel.joint_kind[j],
            "from_parent_m": round(float(np.linalg.norm(skel.offsets[j])), 4),
            "tpose_world_m": [round(float(v), 4) for v in pose.p_world_joint[j]],
            "dof": {
                skel.dof_names[d][len(name) + 1:]: [round(float(v), 1)
                                                     for v in np.rad2deg(skel.rom_rad[d])]
                for d in range(dofs.start, dofs.stop)
            },
        })
    return {
        "height_m": height_m,
        "joints": skel.n_joints,
        "dof": skel.n_dof,
        "root_dof": 6,
        "skeleton": joints,
        "keypoint_layouts": {name: layout.n for name, layout in LAYOUTS.items()},
        "sensor_layouts": {name: len(load_sensor_layout(name))
                           for name in available_sensor_layouts()},
    }


def _methods_summary() -> dict[str, str]:
    """Each method preset (configs/methods, discovered) -> its backend and solver."""
    from fgposer.estimator.methods import available_methods, load_method

    out = {}
    for name in available_methods():
        m = load_method(name)
        out[name] = f"{m.backend}, {m.solver}" + (f", lag {m.lag}" if m.temporal else "")
    return out


def _cmd_info(args: argparse.Namespace) -> int:
    from fgposer.sim.noise import available_noise_profiles

    versions = _versions()
    body = _body_summary(args.height)
    methods = _methods_summary()
    noise = available_noise_profiles()
    if args.json:
        print(json.dumps({"versions": versions, "body": body, "methods": methods,
                          "noise_profiles": noise}, indent=2))
        return 0
    print("fgposer " + versions.pop("fgposer"))
    for name, ver in versions.items():
        print(f"  {name:24s} {ver}")
    print(f"\nbody model for a {body['height_m']:.2f} m subject: {body['joints']} joints, "
          f"{body['dof']} joint DoF + {body['root_dof']} root DoF (zero angles = T-pose)")
    print(f"  {'joint':12s} {'parent':12s} {'kind':7s} {'from parent m':>13s}  DoF [ROM deg]")
    for joint in body["skeleton"]:
        dofs = ", ".join(f"{d} [{lo:g}, {hi:g}]" for d, (lo, hi) in joint["dof"].items())
        print(f"  {joint['name']:12s} {joint['parent'] or '-':12s} {joint['kind']:7s} "
              f"{joint['from_parent_m']:13.3f}  {dofs or '(6-DoF root pose)'}")
    print("\nkeypoint layouts: " + ", ".join(f"{k} ({n})"
                                             for k, n in body["keypoint_layouts"].items()))
    print("sensor layouts:   " + ", ".join(f"{k} ({n} IMUs)"
                                             for k, n in body["sensor_layouts"].items()))
    print("methods:          " + ", ".join(f"{k} ({v})" for k, v in methods.items()))
    print("noise profiles:   " + ", ".join(noise))
    return 0


def _hz(rate: float | None) -> str:
    """A rate for the user; a stream of one sample has none."""
    return "? Hz (one sample: no rate)" if rate is None else f"{rate:.1f} Hz"


def _load_motion(args: argparse.Namespace):
    from fgposer.pipeline import load_motion, parse_unit
    from fgposer.sim.walk import WalkParams

    walk = WalkParams(height_m=args.height, speed_m_s=args.speed, path=args.path,
                      duration_s=args.duration) if args.motion == "walk" else None
    template = Path(f"{Path(args.output).resolve()}.mapping.toml")
    return load_motion(args.motion, args.mapping, walk, unit_m=parse_unit(args.unit),
                       template=template, beyond_rom=args.beyond_rom)


MAX_SIM_CAMERAS = 16


def _cmd_simulate(args: argparse.Namespace) -> int:
    from fgposer.imu import load_sensor_layout
    from fgposer.io.calibration_toml import read_cameras
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import save_simulation, simulate

    sensors = load_sensor_layout(args.sensors)
    noise = load_noise_profile(args.noise)
    if args.cameras.lstrip("+-").isdigit():
        n = int(args.cameras)
        if not 0 <= n <= MAX_SIM_CAMERAS:
            raise FgposerError(f"--cameras {args.cameras}: expected a number of cameras, "
                               f"0-{MAX_SIM_CAMERAS}, or a camera file")
    motion, report = _load_motion(args)
    if args.cameras.lstrip("+-").isdigit():
        cameras = cameras_for_motion(motion, int(args.cameras))
    else:
        # fgposer's or Pose2Sim's
        cameras = _recording_cameras(list(read_cameras(args.cameras).values()))
    sim = simulate(motion, sensors, cameras, noise, args.seed, keypoint_layout=args.layout)
    out = save_simulation(sim, args.output, overwrite=args.overwrite)
    print(f"wrote {out}: {motion.name}, {motion.duration_s:.1f} s, {len(sensors)} IMUs "
          f"({sensors.name}), {len(cameras)} camera(s), noise {noise.name}, seed {args.seed}")
    if report is not None:
        print(f"  retargeted {report.mapped_joints} joints: joint error "
              f"{report.joint_error_cm_mean:.1f} cm mean, {report.joint_error_cm_p95:.1f} cm "
              f"p95; feet on the floor within {report.contact_sole_height_cm_p95:.1f} cm (p95)")
        for warning in report.warnings:
            print(f"fgposer simulate: warning: {warning}", file=sys.stderr)
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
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
              f"at {_hz(imu['rate_hz'])}")
    print(f"cameras ({len(summary['cameras'])}):")
    for name, cam in summary["cameras"].items():
        line = (f"  {name:8s} {cam['size_px'][0]}x{cam['size_px'][1]} px, fx {cam['fx_px']:.0f}"
                f" px, at {cam['position_m']} m")
        if "layout" in cam:
            line += (f"\n           {cam['layout']}: {cam['frames']} frames at "
                     f"{_hz(cam['rate_hz'])}, detection rate {100 * cam['detection_rate']:.1f}%"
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


def _progress(label: str, unit: str = "frame"):
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=label, unit=unit, file=sys.stderr,
                       dynamic_ncols=True, leave=True)
        bar.update(done - bar.n)
        if done == total:
            bar.close()

    return update


def _metrics_table(rows: list[dict]) -> str:
    lines = [f"{'method':12s} {'global MPJPE cm':>16s} {'smoothed':>9s} {'orient. deg':>12s} "
             f"{'ms/frame':>9s} {'p95':>6s}"]
    for r in rows:
        online = r.get("online", {})
        smoothed = r.get("smoothed", {})
        sm = f"{smoothed['global_mpjpe_cm']:9.1f}" if smoothed else f"{'-':>9s}"
        lines.append(
            f"{r['method']:12s} {online.get('global_mpjpe_cm', float('nan')):16.1f} "
            f"{sm} "
            f"{online.get('orientation_error_deg', float('nan')):12.2f} "
            f"{r['speed']['ms_per_frame_median']:9.2f} {r['speed']['ms_per_frame_p95']:6.2f}")
    return "\n".join(lines)


def _print_calibration(calib) -> None:
    """What the calibration found, for the user to check (stderr: stdout is for results)."""
    r = calib.report

    def say(text: str) -> None:
        print(text, file=sys.stderr)

    say(f"calibrated: hold {calib.hold_window_s[0]:.2f}-{calib.hold_window_s[1]:.2f} s "
        f"({r.get('hold_source', '?')}); pose {calib.pose}: {r.get('pose_source', '?')}; "
        f"clock offset {1e3 * calib.clock_offset_s:.1f} ms: {r.get('sync_method', 'n/a')}")
    if "calibrated_on_s" in r:
        lo, hi = r["calibrated_on_s"]
        say(f"  calibrated on the take's start, {lo:.2f}-{hi:.2f} s, as live would be")
    heading = r.get("heading_source")
    if heading is not None:
        # the source that decided, why, and each other source's gap and why it was not used
        say(f"  heading: from {r.get('heading_reason', heading)}; {r.get('reference', '?')} "
            f"sensor tilted {r.get('reference_tilt_deg', float('nan')):.0f} deg from z up")
    if r.get("reprojection_rms_px") is not None:
        say(f"  root pose: fitted to camera {r.get('camera')}, reprojection RMS "
            f"{r['reprojection_rms_px']:.1f} px")
    if r.get("body_scales"):
        scales = ", ".join(f"{n} {v:.2f}" for n, v in r["body_scales"].items())
        say(f"  body: fitted to the hold, {r['body_stature_m']:.2f} m tall (given "
            f"{r['given_stature_m']:.2f} m); proportions of the height's: {scales}")
    sensors = r.get("sensors", {})
    if sensors:
        say(f"  {'sensor':10s} {'segment':10s} {'tilt':>5s} {'moved':>6s}  mounting (sensor axes "
            f"on the bone, T-pose frame)")
    for name, v in sensors.items():
        say(f"  {name:10s} {v['segment']:10s} {v['tilt_deg']:4.0f}° {v['hold_motion_deg']:5.1f}°"
            f"  {v['mounting']} ({v['off_axis_deg']:.0f}° off those axes)")
    quality = r.get("quality")
    if quality:
        fit = ("" if quality.get("reprojection_rms_px") is None else
               f", camera fit {quality['reprojection_rms_px']:.1f} px RMS "
               f"({100 * quality['reprojection_share']:.1f}% of the image height)")
        say(f"  quality: every IMU still in {100 * quality['hold_still_fraction']:.0f}% of the "
            f"hold, the most moving sensor {quality['hold_motion_deg_max']:.1f}° RMS{fit}: "
            f"{'good' if quality['verdict'] == 'good' else 'DOUBTFUL'}")
    for warning in r.get("warnings", []):
        say(f"warning: {warning}")


MAX_CLOCK_OFFSET_MS = 3.6e6  # an hour: anything more is a wrong clock, not an offset


def _clock_offset_s(args: argparse.Namespace) -> float | None:
    ms = args.clock_offset_ms
    if ms is None:
        return None
    if not (np.isfinite(ms) and abs(ms) <= MAX_CLOCK_OFFSET_MS):
        raise FgposerError(f"--clock-offset-ms {ms!r}: expected the IMU clock minus the camera "
                           f"clock in ms, a finite number within +-{MAX_CLOCK_OFFSET_MS:.0f}")
    return ms / 1e3


def _flag_summary(est, output: str) -> str | None:
    from fgposer.estimator.flags import FLAG_NAMES

    flagged = int((est.flags != 0).sum())
    if not flagged:
        return None
    counts = ", ".join(f"{int((est.flags & bit != 0).sum())} {name.replace('_', ' ')}"
                       for bit, name in FLAG_NAMES.items() if (est.flags & bit).any())
    return f"{flagged} of {len(est.flags)} frames flagged: {counts} (see {output}/frames.csv)"


def _uncertainty_summary(est, output: str) -> str:
    from fgposer.estimator.results import root_sigma_cm

    sigma = root_sigma_cm(est.root_cov)
    ok = np.isfinite(sigma)
    which = "smoothed" if est.T_smoothed is not None else "online"
    median = f"{np.median(sigma[ok]):.1f} cm median" if ok.any() else "none finite"
    return (f"root position sigma ({which}, worst direction): {median}, {int(ok.sum())} of "
            f"{len(sigma)} frames; {np.median(est.uncertainty_ms):.2f} ms/frame median to "
            f"compute (see {output}/frames.csv root_sigma_cm, poses.npz root_position_cov_m2)")


def _print_health(docs: list[dict]) -> None:
    """Each run's health at the end (metrics doc "health"; docs/estimator.md, "Run health")."""
    from fgposer.estimator.health import health_lines

    for doc in docs:
        for line in health_lines(doc.get("health"), doc["method"] if len(docs) > 1 else None):
            print(line, file=sys.stderr)


def _cmd_run(args: argparse.Namespace) -> int:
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
        rec, [method], clock_offset_s=_clock_offset_s(args), reference=args.reference,
        pose=args.pose, heading_axis=args.heading_axis, progress=_progress,
        on_calibrated=_print_calibration, uncertainty=args.uncertainty)
    doc = pipeline.write_run(args.output, rec, est, timeline=not args.no_rrd, connect=live,
                             exports=exports, unit=args.unit, overwrite=args.overwrite)
    print(f"wrote {args.output}: {len(est.t_s)} frames, method {method.name}"
          + (f"; exported {', '.join(exports)} (poses_online.*"
             + (", poses_smoothed.*" if est.T_smoothed is not None else "") + ")"
             if exports else ""))
    if not args.no_rrd:
        print(f"timeline: rerun {Path(args.output) / 'timeline.rrd'}")
    if "online" in doc:
        print(_metrics_table([doc]))
    summary = _flag_summary(est, args.output)
    if summary:
        print(summary)
    if est.root_cov is not None:
        print(_uncertainty_summary(est, args.output))
    _print_health([doc])
    stopped = _interrupted([est], args.output)
    if stopped:
        print(f"fgposer run: {stopped}", file=sys.stderr)
        return 130
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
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


def _cmd_compare(args: argparse.Namespace) -> int:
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
        rec, methods, clock_offset_s=_clock_offset_s(args), pose=args.pose,
        heading_axis=args.heading_axis, progress=_progress, on_calibrated=_print_calibration,
        uncertainty=args.uncertainty)
    rows = pipeline.write_comparison(args.output, rec, estimates, connect=live,
                                     overwrite=args.overwrite)
    path = Path(args.output) / "timeline.rrd"
    if rec.truth is not None:
        print(_metrics_table(rows))
    print(f"timeline with {', '.join(names)} side by side: rerun {path}")
    _print_health(rows)
    stopped = _interrupted(estimates, args.output)
    if stopped:
        done = ", ".join(e.method for e in estimates)
        print(f"fgposer compare: {stopped}; methods written: {done}", file=sys.stderr)
        return 130
    return 0


def _host_port(spec: str, option: str) -> tuple[str, int]:
    host, sep, port = spec.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise FgposerError(f"{option} {spec!r}: expected HOST:PORT, e.g. 127.0.0.1:9870")
    return host, int(port)


def _udp_sender(spec: str, online_skeleton: float, method, rec):
    """A UdpSender to HOST:PORT, its hello naming the joints and angles of the poses."""
    from fgposer.body import Skeleton
    from fgposer.live.udp import UdpSender, hello_message

    host, port = _host_port(spec, "--udp")
    skel = Skeleton.from_height(online_skeleton)
    rate = 1.0 / float(np.median(np.diff(next(iter(rec.keypoints.values())).t_s))) \
        if rec.keypoints else 60.0
    return UdpSender(host, port, hello=hello_message(skel.joint_names, skel.dof_names,
                                                          method.name, rate))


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
                                clock_offset_s=_clock_offset_s(args), pose=args.pose,
                                heading_axis=args.heading_axis, reference=args.reference,
                                on_state=on_state)


def _percentiles(values: list) -> tuple[float | None, float | None]:
    return (float(np.median(values)), float(np.percentile(values, 95))) if values else \
        (None, None)


def _cmd_live(args: argparse.Namespace) -> int:
    import resource
    import time

    from fgposer import pipeline, viz
    from fgposer.estimator.methods import load_method
    from fgposer.live.replay import replay, setup_of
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
    udp_in = _host_port(args.udp_in, "--udp-in") if args.udp_in is not None else None
    sender = _udp_sender(args.udp, online_skeleton=rec.subject.height_m, method=method,
                         rec=rec) if args.udp else None

    def on_state(state, message) -> None:
        print(f"live: {state.value}: {message}", file=sys.stderr)
        if sender is not None:
            from fgposer.live.udp import status_message

            sender.send(status_message(state.value, message))

    live_url = viz.viewer_url(spawn=args.spawn, connect=args.connect)
    timeline = None

    def on_pose(pose) -> None:
        if timeline is not None:
            timeline.log_pose(pose)
        if sender is not None:
            from fgposer.body import forward_kinematics
            from fgposer.live.udp import pose_message

            joints = forward_kinematics(online.skeleton, pose.T, pose.q).p_world_joint
            sender.send(pose_message(pose.kind, pose.frame, pose.t_s, pose.T, pose.q, joints,
                                     pose.flags, latency_ms=pose.latency_ms))

    online = _live_online(args, rec, method, on_state)
    sources, raw_log, counts = [], None, {}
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
        wall, cpu = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
        poses = []

        def collect(pose) -> None:
            poses.append(pose)
            on_pose(pose)

        if kind == "live":
            from fgposer.live.sources import run_sources

            counts = run_sources(online, sources, on_pose=collect, idle_s=args.idle_s,
                                 duration_s=args.duration,
                                 on_sample=None if raw_log is None else raw_log.sample)
            print("live: " + ", ".join(f"{k} {v}" for k, v in counts.items()), file=sys.stderr)
        else:
            replay(rec, online, speed=args.speed, on_pose=collect)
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
    wall = time.perf_counter() - wall
    used = resource.getrusage(resource.RUSAGE_SELF)
    cpu_s = (used.ru_utime - cpu.ru_utime) + (used.ru_stime - cpu.ru_stime)
    online_poses = [p for p in poses if p.kind == "online"]
    live_poses = [p for p in online_poses if not p.catch_up]
    latency = [p.latency_ms for p in live_poses if p.latency_ms is not None]
    camera_latency = [p.camera_latency_ms for p in live_poses
                      if p.camera_latency_ms is not None]
    lat_median, lat_p95 = _percentiles(latency)
    cam_median, cam_p95 = _percentiles(camera_latency)
    span = (live_poses[-1].t_s - live_poses[0].t_s) if len(live_poses) > 1 else 0.0
    report = {
        "frames": len(online_poses),
        "dropped_frames": 0,  # every frame is estimated, late ones flagged, none skipped
        # the burst after the calibration: every frame since the start, solved at once
        "catch_up_frames": len(online_poses) - len(live_poses),
        "catch_up_s": None if online.caught_up_at_s is None
        else online.caught_up_at_s - online.running_at_s,
        "late_samples": online.late_samples,
        "camera_out_frames": online.synthetic_frames,
        "clock_steps": [{"stream": name, "at_s": at, "step_s": step}
                        for name, at, step in online.clock_steps],
        "latency_ms_median": lat_median, "latency_ms_p95": lat_p95,
        "camera_latency_ms_median": cam_median, "camera_latency_ms_p95": cam_p95,
        "camera_fps": (len(camera_latency) - 1) / span if span > 0 and camera_latency
        else None,
        "cpu_percent": 100.0 * cpu_s / wall if wall > 0 else None,
        "wall_s": wall, "speed": args.speed, "counts": counts,
    }
    timed = latency and (args.speed or kind == "live")
    print(f"live: {report['frames']} frames in {wall:.1f} s"
          + (f", latency {lat_median:.1f} ms median, {lat_p95:.1f} ms p95" if timed else "")
          + (f"; camera frame to pose {cam_median:.1f} ms median, {cam_p95:.1f} ms p95, "
             f"{report['camera_fps']:.1f} fps" if camera_latency and kind == "live" else "")
          + f", CPU {report['cpu_percent']:.0f}%")
    for name, at, step in online.clock_steps:
        print(f"warning: the clock of {name} stepped {step:+.3f} s at {at:.2f} s; its samples "
              f"were re-timed from there (frames flagged clock_step)", file=sys.stderr)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2))
    if args.output:
        out_rec = rec if kind == "replay" else online.buffered_recording()
        doc = pipeline.write_run(args.output, out_rec, online.to_estimate(),
                                 timeline=not args.no_rrd)
        print(f"wrote {args.output}")
        _print_health([doc])
    return 130 if counts.get("interrupted") else 0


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


def _cmd_view(args: argparse.Namespace) -> int:
    from fgposer import viz

    path = Path(args.path)
    if path.is_dir():
        path = path / "timeline.rrd"
    if not path.is_file():
        raise MissingFileError(f"{path}: no timeline here (fgposer run writes OUT/timeline.rrd)")
    viz.view(path)
    return 0


def _cmd_detect(args: argparse.Namespace) -> int:
    from fgposer.detect import detect_video, make_detector
    from fgposer.io.openpose import write_openpose_json
    from fgposer.recording import Recording, Subject, save_recording
    from fgposer.timing import sample_rate_hz

    detector = make_detector(args.model, args.models_dir)
    track = detect_video(args.video, detector, progress=_progress(f"detect {args.model}"),
                         max_frames=args.max_frames)
    out = Path(args.output)
    camera = _detect_camera(args, track)
    rec = Recording(name=Path(args.video).stem, subject=Subject(height_m=args.height),
                    cameras={camera.name: camera}, keypoints={camera.name: track},
                    meta={"source": f"fgposer detect {args.model}",
                          "video": str(Path(args.video).resolve()),
                          "camera_calibrated": args.calibration is not None})
    save_recording(rec, out / "recording", overwrite=True)
    fps = sample_rate_hz(track.t_s, fallback=30.0)
    write_openpose_json(track, out / "openpose_json", Path(args.video).stem, fps=fps)
    detected = float((track.conf > 0).mean())
    print(f"wrote {out}/recording and {out}/openpose_json: {len(track.t_s)} frames, "
          f"{track.layout}, {100 * detected:.0f}% of keypoints detected")
    if args.calibration is None:
        print("warning: no --calibration: the camera is an uncalibrated guess (fx = image "
              "width, at the world origin); calibrate it for 3D use", file=sys.stderr)
    return 0


def _detect_camera(args: argparse.Namespace, track):
    """The camera of a detected video: from a calibration file, or an uncalibrated guess."""
    import cv2

    from fgposer.camera import Camera

    if args.calibration is not None:
        from fgposer.io.calibration_toml import find_camera, read_cameras

        cameras = read_cameras(args.calibration)
        if args.camera is None:
            if len(cameras) > 1:
                raise FgposerError(f"{args.calibration}: {len(cameras)} cameras "
                                 f"({', '.join(cameras)}); pass --camera NAME")
            return next(iter(cameras.values()))
        return find_camera(cameras, args.camera, str(args.calibration))
    capture = cv2.VideoCapture(str(args.video))
    width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
    height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
    capture.release()
    return Camera.from_intrinsics("cam0", width, height, float(width), float(width),
                                  width / 2.0, height / 2.0)


def _cmd_import(args: argparse.Namespace) -> int:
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
    print(f"next: fgposer run {report.output} -o OUT"
          + ("" if rec.keypoints else " --method imu-only"))
    return 0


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


def _recording_cameras(cameras: list) -> list:
    """The cameras with names a recording accepts (letters, digits, _ and -: they become
    TOML keys and file names), renamed where needed, each renaming said on stderr."""
    import re

    from fgposer.camera import Camera

    out = []
    for camera in cameras:
        name = re.sub(r"[^A-Za-z0-9_-]", "_", camera.name) or "camera"
        if name != camera.name:
            print(f"note: camera {camera.name!r} is named {name!r} (recordings name cameras "
                  f"with letters, digits, _ and - only)", file=sys.stderr)
            camera = Camera.from_dict({**camera.to_dict(), "name": name}, f"camera {name}")
        out.append(camera)
    names = [c.name for c in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise FgposerError(f"cameras: the names {', '.join(twice)} are given to two cameras; "
                           f"expected one name per camera")
    return out


def _save_cameras(cameras, path, dialect: str) -> None:
    """A camera file in fgposer's rig dialect or Pose2Sim's; both read everywhere."""
    cameras = _recording_cameras(cameras)
    if dialect == "pose2sim":
        from fgposer.io.calibration_toml import write_calibration_toml

        write_calibration_toml(cameras, path)
    else:
        from fgposer.io.camera_rig import save_camera_rig

        save_camera_rig(cameras, path)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from fgposer import camera_calibration as cc

    if args.what == "intrinsics":
        result = cc.calibrate_cli_intrinsics(args.inputs, args.board, args.square)
        cc.save_intrinsics(result, args.output)
        print(f"wrote {args.output}: fx {result['K'][0][0]:.1f} px, fy {result['K'][1][1]:.1f} "
              f"px, RMS reprojection {result['rms_px']:.3f} px over {len(args.inputs)} images")
    elif args.what == "floor":
        if args.intrinsics is None or len(args.inputs) != 1:
            raise FgposerError("calibrate floor: expected one IMAGE and --intrinsics TOML")
        camera = cc.calibrate_cli_floor(args.inputs[0], args.intrinsics, args.board,
                                        args.square, name=args.name, yaw_deg=args.yaw)
        _save_cameras([camera], args.output, args.dialect)
        print(f"wrote {args.output}: camera {camera.name} at "
              f"{np.round(camera.position_world, 3).tolist()} m (world z up, floor z = 0)")
    else:  # import
        from fgposer.io.calibration_toml import read_cameras

        cameras = list(read_cameras(args.inputs[0]).values())
        _save_cameras(cameras, args.output, args.dialect)
        print(f"wrote {args.output}: {len(cameras)} cameras from {args.inputs[0]}"
              f" ({args.dialect})")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from contextlib import nullcontext
    from dataclasses import replace

    from fgposer.bench import dask_client, plot_sweeps, run_suite, suite, sweeps
    from fgposer.imu import load_sensor_layout
    from fgposer.pipeline import parse_unit

    if args.scheduler_timeout <= 0:
        raise FgposerError(f"--scheduler-timeout {args.scheduler_timeout}: expected seconds > 0")
    if args.suite == "wide":
        return _bench_wide(args)
    if args.totalcapture:
        return _bench_totalcapture(args)
    if args.seeds or args.clips:
        raise FgposerError("--seeds and --clips: for --suite wide only (the Table-1 suite "
                           "takes --seed)")
    args.sensors = args.sensors or "totalcapture13"
    out = Path(args.output)
    layout = load_sensor_layout(args.sensors)  # a bad name or file fails here, before any run
    unit_m = parse_unit(args.unit)
    counts = [int(c) for c in str(args.cameras).split(",")]
    where = (f"on the Dask cluster at {args.scheduler}" if args.scheduler
             else f"{args.jobs} processes")
    parts = [f"# fgposer bench{' --quick' if args.quick else ''}\n",
             f"Command: `fgposer bench {' '.join(sys.argv[2:])}`\n",
             f"Seed {args.seed}, realistic noise, {len(layout)} IMUs ({args.sensors} layout); "
             f"{platform.machine()} machine, {os.cpu_count()} cores, {where}.\n"]
    everything = {}
    with (dask_client(args.scheduler, args.scheduler_timeout) if args.scheduler
          else nullcontext()) as client:
        for n in counts:
            seqs = suite(args.data, quick=args.quick, cameras=n, seed=args.seed)
            if all(s.motion.startswith("walk:") for s in seqs):
                print(f"warning: no CMU clips in {Path(args.data) / 'bvh'}: the bench runs the "
                      f"procedural walks only (pass --data DIR with a bvh/ folder)",
                      file=sys.stderr)
            if args.config:
                seqs = [replace(s, weights=args.config) for s in seqs]
            seqs = [replace(s, sensors=args.sensors, true_skeleton=args.true_skeleton)
                    for s in seqs]
            if unit_m is not None:
                seqs = [s if s.motion.startswith("walk:") else replace(s, unit_m=unit_m)
                        for s in seqs]
            result = run_suite(seqs, out / "cache", jobs=args.jobs, executor=client,
                               progress=_progress(f"bench, {n} camera(s)", "sequence"))
            everything[f"cameras_{n}"] = result.results
            parts.append(f"\n## {n} camera(s), {len(seqs)} sequences\n\n" + result.markdown())
        if args.figures:
            sweep_sets = sweeps(out / "sweeps", seed=args.seed,
                                seconds=15.0 if args.quick else 30.0)
            results = {key: run_suite(seqs, out / "cache", jobs=args.jobs, executor=client,
                                      progress=_progress(f"sweep {key}", "sequence"))
                       for key, seqs in sweep_sets.items()}
            paths = plot_sweeps(results, out / "figures")
            parts.append("\n## Figures\n\n" + "\n".join(
                f"![{p.stem}](figures/{p.name})" for p in paths) + "\n")
            everything["sweeps"] = {k: r.results for k, r in results.items()}
    text = "\n".join(parts)
    (out / "tables.md").write_text(text)
    (out / "results.json").write_text(json.dumps(everything, indent=1))
    print(text)
    print(f"wrote {out}/tables.md, {out}/results.json" + (f" and {out}/figures/"
                                                          if args.figures else ""))
    return 0


def _bench_wide(args: argparse.Namespace) -> int:
    """``fgposer bench --suite wide``: the wide validation suite (fgposer.bench.wide_suite)."""
    from contextlib import nullcontext
    from dataclasses import replace

    from fgposer.bench import (
        WIDE_SEEDS,
        WIDE_SENSORS,
        dask_client,
        plot_wide,
        run_suite,
        wide_markdown,
        wide_suite,
    )
    from fgposer.imu import load_sensor_layout
    from fgposer.io.atomic import write_text_atomic
    from fgposer.pipeline import parse_unit

    for flag, value in (("--quick", args.quick), ("--figures", args.figures),
                        ("--totalcapture", args.totalcapture)):
        if value:
            raise FgposerError(f"{flag}: not with --suite wide (a short run: --clips and "
                               f"--seeds; its figures are always made)")
    if not str(args.cameras).isdigit() or int(args.cameras) < 1:
        raise FgposerError(f"--cameras {args.cameras}: --suite wide takes one camera count, "
                           f"e.g. 1")
    seeds = _int_list(args.seeds, "--seeds") if args.seeds else WIDE_SEEDS
    layouts = tuple(x.strip() for x in args.sensors.split(",")) if args.sensors \
        else WIDE_SENSORS
    for layout in layouts:  # a bad name or file fails here, before any run
        load_sensor_layout(layout)
    clips = [c.strip() for c in args.clips.split(",") if c.strip()] if args.clips else None
    unit_m = parse_unit(args.unit)
    seqs = wide_suite(args.data, seeds=seeds, sensors=layouts, cameras=int(args.cameras),
                      clips=clips, true_skeleton=args.true_skeleton)
    if not seqs:
        raise FgposerError(f"--clips {args.clips!r}: matches no clip of {args.data}/bvh, "
                           f"{args.data}/bvh-train or the walks")
    if not any(s.split != "walks" for s in seqs) and not clips:
        print(f"fgposer bench: warning: no BVH clips in {Path(args.data) / 'bvh'} or "
              f"{Path(args.data) / 'bvh-train'}: the wide suite runs the procedural walks only "
              f"(pass --data DIR)", file=sys.stderr)
    seqs = [replace(s, weights=args.config,
                    unit_m=unit_m if s.split != "walks" else None) for s in seqs]
    out = Path(args.output)
    where = (f"on the Dask cluster at {args.scheduler}" if args.scheduler
             else f"{args.jobs} processes")
    with (dask_client(args.scheduler, args.scheduler_timeout) if args.scheduler
          else nullcontext()) as client:
        result = run_suite(seqs, out / "cache", jobs=args.jobs, executor=client,
                           keep_going=True, progress=_progress("bench wide", "sequence"))
    compute_s = sum(r.get("wall_s", 0.0) for r in result.results)
    body = ("the simulator's true body (--true-skeleton)" if args.true_skeleton
            else "the body a user's `fgposer run` estimates with")
    header = (f"# fgposer bench --suite wide\n\nCommand: `fgposer bench "
              f"{' '.join(sys.argv[2:])}`\n\n{len(seqs)} sequences: "
              f"{len({(s.split, s.clip) for s in seqs})} clips x {len(layouts)} sensor sets "
              f"({', '.join(layouts)}) x {len(seeds)} noise seeds ({', '.join(map(str, seeds))}); "
              f"realistic noise, {args.cameras} camera(s), {body}; methods fixed-lag (lag 10), "
              f"full (per-frame), imu-only. {platform.machine()} machine, {os.cpu_count()} "
              f"cores, {where}; the sequences run now took {compute_s / 60:.1f} min of "
              f"compute (cached ones count 0).\n")
    text = wide_markdown(result.results, header)
    paths = plot_wide(result.results, out / "figures")
    text += "\n## Figures\n\n" + "\n".join(f"![{p.stem}](figures/{p.name})"
                                            for p in paths) + "\n"
    write_text_atomic(out / "wide.md", text)
    write_text_atomic(out / "wide.json", json.dumps(result.results, indent=1))
    print(text)
    print(f"wrote {out}/wide.md, {out}/wide.json and {out}/figures/")
    return 0


def _int_list(text: str, flag: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(","))
    except ValueError:
        values = ()
    if not values or len(set(values)) != len(values):
        raise FgposerError(f"{flag} {text!r}: expected distinct integers separated by commas, "
                           f"e.g. 1,2,3")
    return values


def _bench_totalcapture(args: argparse.Namespace) -> int:
    from fgposer.bench_totalcapture import DEFAULT_METHODS, bench_totalcapture
    from fgposer.estimator.methods import load_method

    methods = tuple(m.strip() for m in (args.methods or ",".join(DEFAULT_METHODS)).split(","))
    if not all(methods):
        raise FgposerError(f"--methods {args.methods!r}: expected method names separated by "
                           f"commas, e.g. {','.join(DEFAULT_METHODS)}")
    for m in methods:  # a bad name or --config fails here, before any scene is read
        load_method(m, config=args.config)
    text, _ = bench_totalcapture(
        args.totalcapture, args.output, scenes=args.scenes, camera=args.camera,
        calibration=args.calibration, align=args.align, keypoints_dir=args.keypoints,
        methods=methods, config=args.config, progress=_progress("detect", "frame"),
        say=lambda line: print(line, file=sys.stderr))
    print(text)
    print(f"wrote {args.output}/tables.md, {args.output}/results.json")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    try:
        import optuna  # noqa: F401
    except ModuleNotFoundError:
        raise FgposerError("tune needs Optuna: pip install 'fgposer[tune]'") from None
    from fgposer.tune import TUNING_CLIPS, plot_convergence, tune, tuning_split, write_weights

    split = tuning_split(quick=args.quick, data_dir=args.data)
    real = [s for s in split if not s.motion.startswith("walk:")]
    if not real:
        print(f"warning: {Path(args.data) / 'bvh-train'} lacks the tuning clips "
              f"({', '.join(TUNING_CLIPS)}): tuning on procedural walks only",
              file=sys.stderr)
    best, value, trials = tune(args.method, split, args.trials, args.storage, args.study,
                               seed=args.seed, workdir=Path(args.output).parent / "tune-trials",
                               progress=_progress("tune", "trial"))
    what = f"{len(real)} bvh-train clips and {len(split) - len(real)} walks" if real \
        else f"{len(split)} procedural walks"
    note = (f"method {args.method}, {trials} trials in study {args.study!r}, mean global "
            f"MPJPE {value:.2f} cm on {what} (none of them reported)")
    write_weights(best, args.output, note)
    plot = plot_convergence(args.storage, args.study,
                            Path(args.output).with_suffix(".convergence.png"))
    print(f"wrote {args.output} and {plot}: {note}")
    print(f"use it: fgposer run DIR --method {args.method} --config {args.output}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from fgposer.demo import run_demo

    print(f"fgposer demo: a {args.duration:.0f} s procedural walk, 13 IMUs and one camera, "
          f"realistic noise, seed {args.seed}; writing to {args.output}/", file=sys.stderr)
    rows = run_demo(args.output, duration_s=args.duration, seed=args.seed,
                    progress=_progress)
    print(_metrics_table(rows))
    print(f"outputs in {args.output}/ (recording/, per method poses, frames.csv, "
          f"metrics.json); the timeline: rerun {args.output}/timeline.rrd")
    _print_health(rows)
    return 0


UNCERTAINTY_HELP = (
    "also compute each frame's marginal covariance of the root (pelvis) position (fixed-lag: "
    "the window's, as the frame leaves it; per frame: the frame's own): written as "
    "root_position_cov_m2 (F, 3, 3, world frame, m^2) in poses.npz, root_sigma_cm in "
    "frames.csv and an \"uncertainty\" section in metrics.json. It costs time per frame "
    "(fixed-lag about as much again as the solve; metrics.json speed.uncertainty_ms_median) "
    "and never changes the poses; docs/estimator.md")


def build_parser() -> argparse.ArgumentParser:
    from fgposer.estimator.methods import available_methods
    from fgposer.sim.noise import available_noise_profiles

    parser = argparse.ArgumentParser(
        prog="fgposer",
        description="Online 3D human motion capture from body-worn IMUs and one camera.",
    )
    parser.add_argument("--version", action="version", version=f"fgposer {fgposer.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    info = sub.add_parser("info", help="print versions and the body model")
    info.add_argument("--height", type=float, default=1.75, metavar="M",
                      help="subject height in metres for the body model (default 1.75)")
    info.add_argument("--json", action="store_true", help="print machine-readable JSON")
    info.set_defaults(func=_cmd_info)

    sim = sub.add_parser("simulate", help="simulate IMUs and keypoints of a motion")
    sim.add_argument("--motion", default="walk", metavar="walk|PATH.bvh",
                     help="the procedural walk (default) or a BVH file to retarget")
    sim.add_argument("--sensors", default="totalcapture13", metavar="NAME|PATH",
                     help=f"sensor layout: {', '.join(available_sensor_layouts())} (default "
                          f"totalcapture13), or a TOML file")
    sim.add_argument("--cameras", default="1", metavar="N|PATH",
                     help="number of cameras placed around the motion, or a camera file: "
                          "fgposer's rig TOML or a Pose2Sim calibration TOML")
    sim.add_argument("--noise", default="realistic", metavar="NAME|PATH",
                     help=f"noise profile: {', '.join(available_noise_profiles())} (default "
                          f"realistic), or a TOML file")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--layout", default="coco17",
                     help="keypoint layout: coco17 (default), body25, body25b, blazepose33")
    sim.add_argument("--path", default="circle",
                     choices=("straight", "circle", "figure8", "turn"),
                     help="walk path (default circle; turn: straight, a 90 deg left turn, "
                          "straight)")
    sim.add_argument("--duration", type=float, default=20.0, metavar="S",
                     help="walk duration in s (default 20)")
    sim.add_argument("--speed", type=float, default=1.2, metavar="M/S")
    sim.add_argument("--height", type=float, default=1.75, metavar="M",
                     help="subject height for the walk (a BVH sets its own)")
    sim.add_argument("--mapping", metavar="PATH",
                     help="BVH joint-name mapping TOML ([joints] l_hip = \"TheirThigh\"); "
                          "when the names are not matched, a template is written to "
                          "OUT.mapping.toml")
    sim.add_argument("--unit", metavar="UNIT",
                     help="BVH length unit: m, cm, mm, inch, cmu or metres per unit (default: "
                          "told from the figure's height)")
    sim.add_argument("--beyond-rom", action="store_true",
                     help="accept a BVH whose motion goes more than 20 deg beyond the "
                          "range-of-motion table (configs/rom.toml), with a warning; "
                          "without it such a retarget is refused as a likely mapping error")
    sim.add_argument("-o", "--output", required=True, metavar="DIR")
    sim.add_argument("--overwrite", action="store_true")
    sim.set_defaults(func=_cmd_simulate)

    run = sub.add_parser("run", help="estimate the poses of a recording")
    run.add_argument("directory", metavar="DIR", help="a recording directory")
    run.add_argument("--method", default="fixed-lag",
                     help=f"{', '.join(available_methods())} (default fixed-lag; configs/"
                          f"methods), or a method TOML")
    run.add_argument("--lag", type=int, metavar="L", help="window length in frames")
    run.add_argument("--config", metavar="PATH", help="weights TOML (e.g. from fgposer tune)")
    run.add_argument("--clock-offset-ms", type=float, metavar="MS",
                     help="IMU clock minus camera clock, instead of the foot-stamp estimate")
    run.add_argument("--reference", metavar="SENSOR",
                     help="the IMU strapped along its bone's axes (default: the one on the "
                          "pelvis); it fixes the subject's heading at calibration")
    run.add_argument("--pose", choices=("auto", "tpose", "npose"),
                     help="the pose held at the start: T-pose (arms out) or N-pose (arms "
                          "down, as OpenSense calibrates); default the recording's, else told "
                          "from the camera or the arms' swing")
    run.add_argument("--heading-axis", metavar="AXIS",
                     help="the reference sensor's axis that points forward, e.g. -z (like "
                          "OpenSense's base_heading_axis); default the recording's. With a "
                          "camera, the motion it sees after the hold decides the heading "
                          "and this axis is checked against it; without one, this axis, "
                          "else the first steps of walking, else the layout's convention "
                          "(the choice is printed and kept in calibration.json)")
    run.add_argument("-o", "--output", required=True, metavar="OUT")
    run.add_argument("--overwrite", action="store_true",
                     help="replace an earlier run output at OUT (whole)")
    run.add_argument("--no-rrd", action="store_true", help="do not write OUT/timeline.rrd")
    run.add_argument("--export", metavar="FORMATS",
                     help="also write the poses as bvh, trc, mot and/or sto (comma-separated) "
                          "in OUT: poses_online.bvh, ... (and poses_smoothed.* for a window "
                          "method); docs/exports.md")
    run.add_argument("--unit", choices=("m", "cm", "mm"), default="cm",
                     help="BVH length unit (default cm; Blender: import with Scale 0.01)")
    run.add_argument("--uncertainty", action="store_true", help=UNCERTAINTY_HELP)
    viewer = run.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true",
                        help="open a rerun viewer and stream the timeline to it as it is written")
    viewer.add_argument("--connect", metavar="URL",
                        help="stream the timeline to a running rerun viewer, e.g. "
                             "rerun+http://127.0.0.1:9876/proxy (or just its port)")
    run.set_defaults(func=_cmd_run)

    export = sub.add_parser("export", help="write a run's poses as BVH, TRC, MOT or STO")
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
    export.set_defaults(func=_cmd_export)

    compare = sub.add_parser("compare", help="run several methods, one timeline side by side")
    compare.add_argument("directory", metavar="DIR", help="a recording directory")
    compare.add_argument("--methods", default="full,fixed-lag", metavar="A,B[,C]",
                         help="comma-separated methods (default full,fixed-lag)")
    compare.add_argument("--lag", type=int, metavar="L")
    compare.add_argument("--clock-offset-ms", type=float, metavar="MS")
    compare.add_argument("--pose", choices=("auto", "tpose", "npose"), help="as for run")
    compare.add_argument("--heading-axis", metavar="AXIS", help="as for run")
    compare.add_argument("-o", "--output", required=True, metavar="OUT")
    compare.add_argument("--overwrite", action="store_true",
                         help="replace an earlier compare output at OUT (whole)")
    compare.add_argument("--uncertainty", action="store_true",
                         help="as for run, for every method")
    viewer = compare.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true",
                        help="open a rerun viewer and stream the timeline to it as it is written")
    viewer.add_argument("--connect", metavar="URL",
                        help="stream the timeline to a running rerun viewer (URL or port)")
    compare.set_defaults(func=_cmd_compare)

    live = sub.add_parser("live", help="estimate a stream as it comes (a replayed recording)",
                          description="The streaming estimator: samples are pushed as they "
                                      "arrive, the calibration runs on the buffered start "
                                      "(waiting for the hold, then the stamp), then each "
                                      "frame is estimated as soon as it is ready.")
    live.add_argument("--replay", metavar="REC", help="play a recording as the stream")
    live.add_argument("--udp-in", metavar="HOST:PORT",
                      help="receive imu and keypoints JSON lines on HOST:PORT (docs/live.md)")
    live.add_argument("--lsl", nargs="?", const="", metavar="PREFIX",
                      help="IMUs from Lab Streaming Layer streams named PREFIX+sensor, or "
                           "one stream with <sensor>_qw... channels (docs/live.md)")
    live.add_argument("--lsl-timeout", type=float, default=5.0, metavar="S",
                      help="with --lsl: how long to look for the streams (default 5 s)")
    live.add_argument("--camera", metavar="0|URL|FILE",
                      help="keypoints from a camera (device index, stream URL or video "
                           "file), detected in their own process")
    live.add_argument("--camera-name", metavar="NAME",
                      help="with --camera: the setup's camera it is (default: its first)")
    live.add_argument("--model", default="movenet-lightning",
                      help="with --camera: the keypoint detector (default movenet-lightning)")
    live.add_argument("--models-dir", metavar="DIR", help="with --camera: the ONNX models")
    live.add_argument("--setup", metavar="REC",
                      help="for live sources: a recording of the same setup (subject, "
                           "sensors on their segments, cameras), e.g. an earlier import")
    live.add_argument("--log", metavar="FILE.jsonl",
                      help="for live sources: append every sample to FILE as it arrives "
                           "(fgposer import --live-log turns it into a recording)")
    live.add_argument("--idle-s", type=float, default=2.0, metavar="S",
                      help="for live sources: stop when nothing came for S seconds "
                           "(default 2)")
    live.add_argument("--duration", type=float, metavar="S",
                      help="for live sources: stop after S seconds (default: until idle or "
                           "Ctrl-C)")
    live.add_argument("--speed", type=float, metavar="X",
                      help="replay at X times real time (default: as fast as possible)")
    live.add_argument("--method", default="fixed-lag")
    live.add_argument("--lag", type=int, metavar="L")
    live.add_argument("--clock-offset-ms", type=float, metavar="MS",
                      help="IMU clock minus camera clock, if known (else from the stamp)")
    live.add_argument("--pose", choices=("tpose", "npose", "auto"),
                      help="the calibration pose held (default: the setup's, else auto)")
    live.add_argument("--heading-axis", metavar="AXIS",
                      help="the reference sensor's axis that points forward, e.g. -z")
    live.add_argument("--reference", metavar="SENSOR",
                      help="the sensor on the pelvis that carries the heading")
    live.add_argument("-o", "--output", metavar="OUT", help="write what run writes, at the end")
    live.add_argument("--no-rrd", action="store_true", help="with -o: no timeline.rrd")
    live.add_argument("--udp", metavar="HOST:PORT",
                      help="send every pose (and the calibration's state) as JSON lines over "
                           "UDP (docs/live.md)")
    viewer = live.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true",
                        help="open a rerun viewer and stream the poses to it as they come")
    viewer.add_argument("--connect", metavar="URL",
                        help="stream the poses to a running rerun viewer (URL or port)")
    live.add_argument("--report", metavar="FILE.json",
                      help="frames, dropped frames, latency (median, p95), CPU use")
    live.set_defaults(func=_cmd_live)

    view = sub.add_parser("view", help="open a saved timeline in the rerun viewer")
    view.add_argument("path", metavar="OUT", help="an output folder or a .rrd file")
    view.set_defaults(func=_cmd_view)

    detect = sub.add_parser("detect", help="2D keypoints from a video (ONNX models)")
    detect.add_argument("video", metavar="VIDEO")
    detect.add_argument("--model", default="movenet-lightning",
                        help="movenet-lightning (default), movenet-thunder, blazepose-full "
                             "or blazepose-lite (fgposer.detect.DETECTORS)")
    detect.add_argument("--models-dir", metavar="DIR",
                        help="where the .onnx files are (default $FGPOSER_MODELS, then "
                             "../shared/models; tools/build_models.md says how to build them)")
    detect.add_argument("--calibration", metavar="TOML",
                        help="camera calibration (Pose2Sim/Qualisys TOML)")
    detect.add_argument("--camera", metavar="NAME", help="which camera of the calibration")
    detect.add_argument("--height", type=float, default=1.75, metavar="M",
                        help="the subject's height (default 1.75)")
    detect.add_argument("--max-frames", type=int, metavar="N")
    detect.add_argument("-o", "--output", required=True, metavar="OUT")
    detect.set_defaults(func=_cmd_detect)

    imp = sub.add_parser(
        "import", help="a recording from your own IMU files, keypoints and calibration",
        description="Read a lab's own files into a recording for fgposer run. IMUs: "
                    "xsens:DIR (MT Manager .txt exports), dot:DIR (Movella DOT CSV), "
                    "sto:FILE (OpenSense orientations), csv:DIR (any CSV, with columns.toml), "
                    "totalcapture:SEQ_DIR (a TotalCapture sequence). "
                    "Keypoints: openpose:DIR@CAMERA or fgposer:DETECT_OUT[@CAMERA], one per "
                    "camera. See docs/recording-format.md for how each field is read.")
    imp.add_argument("-o", "--output", required=True, metavar="REC",
                     help="the recording directory to write")
    imp.add_argument("--height", type=float, metavar="M",
                     help="the subject's height in metres")
    imp.add_argument("--live-log", metavar="FILE.jsonl",
                     help="a raw log of fgposer live (--log): its setup and samples, instead "
                          "of --height/--imu/--keypoints")
    imp.add_argument("--imu", metavar="FORMAT:PATH",
                     help="xsens:DIR | dot:DIR | sto:FILE | csv:DIR | totalcapture:SEQ_DIR "
                          "(a TotalCapture sequence folder, docs/real-data.md)")
    imp.add_argument("--imu-mapping", metavar="FILE",
                     help="which sensor is on which segment: an OpenSense myIMUMappings.xml, "
                          "or a TOML with [imu.<file stem or sensor id>] segment = \"...\"")
    imp.add_argument("--keypoints", action="append", metavar="FORMAT:PATH@CAMERA",
                     help="openpose:DIR@CAMERA, or a fgposer detect output "
                          "(fgposer:OUT[@CAMERA]); repeat for each camera")
    imp.add_argument("--calibration", metavar="FILE",
                     help="cameras: a Pose2Sim/Qualisys/Sports2D TOML or fgposer's camera TOML")
    imp.add_argument("--fps", type=float, metavar="F",
                     help="frame rate of a JSON folder that has no video beside it")
    imp.add_argument("--csv-columns", metavar="TOML",
                     help="for csv: the column mapping (default DIR/columns.toml)")
    imp.add_argument("--openpose-layout", metavar="NAME",
                     help="the JSON's keypoint model (default: told from the file; 25 points "
                          "are BODY_25 or BODY_25B as the points' places on the body say)")
    imp.add_argument("--sto-world", default="z-up", choices=("z-up", "y-up"),
                     help="for sto: the world of its orientations (z-up as OpenSense's "
                          "readers write it, the default; y-up after sensor_to_opensim_"
                          "rotations)")
    imp.add_argument("--pose", choices=("auto", "tpose", "npose"),
                     help="the calibration pose held at the start (default: told from the "
                          "data)")
    imp.add_argument("--heading-axis", metavar="AXIS",
                     help="the reference (pelvis) sensor's axis that points forward, e.g. "
                          "-z (like OpenSense's base_heading_axis), kept in the recording; "
                          "without it run takes the heading from the camera, else from "
                          "walking, else from the layout's convention")
    imp.add_argument("--reference", metavar="SENSOR",
                     help="the sensor that carries the heading (default the pelvis one)")
    imp.add_argument("--clock-offset-ms", type=float, metavar="MS",
                     help="IMU clock minus camera clock, if known (else fgposer run "
                          "estimates it from a foot stamp)")
    imp.add_argument("--weight", type=float, metavar="KG", help="the subject's mass")
    imp.add_argument("--name", help="the recording's name (default the IMU source's)")
    imp.add_argument("--overwrite", action="store_true", help="replace a recording at REC")
    imp.set_defaults(func=_cmd_import)

    calib = sub.add_parser("calibrate", help="camera intrinsics, the floor, or an import")
    calib.add_argument("what", choices=("intrinsics", "floor", "import"),
                       help="intrinsics: chessboard images; floor: one image of the board lying "
                            "on the floor (gives T_cam_world, z up, floor z = 0); import: a "
                            "Pose2Sim/Qualisys TOML")
    calib.add_argument("inputs", nargs="+", metavar="IMAGE|TOML")
    calib.add_argument("--board", default="9x6",
                       help="inner corners, e.g. 9x6; the world starts at the inner corner "
                            "beside the board's black corner square")
    calib.add_argument("--square", type=float, default=0.025, metavar="M",
                       help="square size in metres")
    calib.add_argument("--intrinsics", metavar="TOML", help="for floor: the intrinsics file")
    calib.add_argument("--name", default="cam0", help="for floor: the camera's name")
    calib.add_argument("--yaw", type=float, default=0.0, metavar="DEG",
                       help="for floor: turn the world about z (180 if the board lies the "
                            "other way round)")
    calib.add_argument("--dialect", choices=("fgposer", "pose2sim"), default="fgposer",
                       help="for floor and import: write fgposer's rig TOML ([camera.<name>]) "
                            "or Pose2Sim's calibration TOML ([cam_01] matrix, distortions, "
                            "rotation, translation); every command reads both")
    calib.add_argument("-o", "--output", required=True, metavar="TOML")
    calib.set_defaults(func=_cmd_calibrate)

    bench = sub.add_parser("bench", help="the benchmark suite: Table 1 on real motion")
    bench.add_argument("--suite", choices=("table1", "wide"), default="table1",
                       help="table1: the paper's Table 1 on the walks and data/bvh (default); "
                            "wide: the wide validation suite, run before any change to "
                            "calibration or the estimator (every clip of bvh/ and bvh-train/ "
                            "and 5 walks, 13 IMUs and sparse6, 3 noise seeds, fixed-lag, "
                            "full and imu-only; per-clip tables, the issue-24 targets and "
                            "figures in OUT/wide.md)")
    bench.add_argument("--seeds", metavar="A,B,C",
                       help="for --suite wide: the noise seeds (default 1,2,3)")
    bench.add_argument("--clips", metavar="PATTERN[,PATTERN]",
                       help="for --suite wide: only the clips and walks whose names match "
                            "(shell patterns, e.g. 'walk_*,walk1-*'; a short run)")
    bench.add_argument("--true-skeleton", action="store_true",
                       help="estimate with the simulator's own body instead of the one a "
                            "user's `fgposer run` builds (hides body-proportion errors; to "
                            "tell them apart)")
    bench.add_argument("--quick", action="store_true", help="a short walk, two clips, three "
                       "methods (a few minutes)")
    bench.add_argument("--data", default="../shared/data", metavar="DIR",
                       help="folder with bvh/ (default ../shared/data)")
    bench.add_argument("--cameras", default="1", metavar="N[,M]",
                       help="camera counts, e.g. 1,2,4 (the paper's Table 2 extension)")
    bench.add_argument("--figures", action="store_true",
                       help="also the sweeps and plots (IMUs, outliers, lag, per frame/joint)")
    bench.add_argument("--seed", type=int, default=1)
    bench.add_argument("--jobs", type=int, default=2,
                       help="parallel local processes (default 2; not with --scheduler)")
    bench.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the sequences on the Dask cluster whose scheduler is at "
                            "ADDRESS (tcp://HOST:8786) instead of local processes; every "
                            "worker needs fgposer and the files (--data, --config, -o) at the "
                            "same paths; pip install 'fgposer[dask]'")
    bench.add_argument("--scheduler-timeout", type=float, default=10.0, metavar="S",
                       help="seconds to wait for the scheduler, then for its first worker "
                            "(default 10)")
    bench.add_argument("--config", metavar="TOML", help="weights for every method")
    bench.add_argument("--sensors", metavar="LAYOUT",
                       help="the IMU layout of every sequence: a shipped name "
                            "(totalcapture13, sparse6) or a layout TOML (default "
                            "totalcapture13; --suite wide: layouts separated by commas, "
                            "default totalcapture13,sparse6)")
    bench.add_argument("--unit", metavar="UNIT",
                       help="the BVH clips' length unit: m, cm, mm, inch, cmu or metres per "
                            "unit (default: told from each figure's height)")
    tc = bench.add_argument_group(
        "TotalCapture", "the paper's Table 1 on the real dataset (under licence; see "
        "docs/real-data.md): --totalcapture DIR runs it instead of the simulated suite")
    tc.add_argument("--totalcapture", metavar="DIR",
                    help="the dataset's root, with S1/ ... S5/ and calibration.cal")
    tc.add_argument("--scenes", default="paper", choices=("paper", "standard"),
                    help="the paper's 15 scenes (its section 4.1; default) or the protocol's "
                         "walking2/acting3/freestyle3 of S1-S5")
    tc.add_argument("--camera", default="cam1", metavar="CAM",
                    help="the one camera used (default cam1)")
    tc.add_argument("--calibration", default="dataset", choices=("dataset", "hold"),
                    help="the dataset's IMU calibration (default), or ours from a still hold "
                         "at the start of each take")
    tc.add_argument("--align", default="start", choices=("start", "end"),
                    help="streams of different lengths start together (default; the "
                         "Toolbox) or end together (PNP)")
    tc.add_argument("--keypoints", metavar="DIR",
                    help="OpenPose JSON per scene, DIR/S1/walking2/cam1/*.json (default: "
                         "our detector on the scene's video, cached in OUT/cache)")
    tc.add_argument("--methods", metavar="A,B",
                    help="methods to run (default imu-only,full-w1,full,fixed-lag)")
    bench.add_argument("-o", "--output", default="bench-out", metavar="OUT")
    bench.set_defaults(func=_cmd_bench)

    tune = sub.add_parser("tune", help="tune the weights with Optuna's TPE (as the paper did)")
    tune.add_argument("--method", default="full")
    tune.add_argument("--trials", type=int, default=30)
    tune.add_argument("--storage", default="sqlite:///fgposer-tune.db",
                      help="any Optuna storage URL (default a local SQLite file)")
    tune.add_argument("--study", default="fgposer", help="study name (continued if it exists)")
    tune.add_argument("--seed", type=int, default=0)
    tune.add_argument("--quick", action="store_true", help="two tuning sequences, not all")
    tune.add_argument("--data", default="../shared/data", metavar="DIR",
                      help="folder with bvh-train/, the tuning clips (default ../shared/data)")
    tune.add_argument("-o", "--output", default="tuned.toml", metavar="TOML")
    tune.set_defaults(func=_cmd_tune)

    demo = sub.add_parser("demo", help="simulate a walk and compare the methods on it")
    demo.add_argument("-o", "--output", default="fgposer-demo", metavar="DIR",
                      help="output folder (default ./fgposer-demo)")
    demo.add_argument("--duration", type=float, default=60.0, metavar="S")
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_cmd_demo)

    inspect = sub.add_parser("inspect", help="summarise a recording directory")
    inspect.add_argument("directory", metavar="DIR")
    inspect.add_argument("--json", action="store_true")
    inspect.set_defaults(func=_cmd_inspect)
    return parser


# what a path the user gave can do wrong: their mistake, not a bug
_PATH_ERRORS = (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
                PermissionError)


def _one_line_warning(command: str, default):
    """``warnings.showwarning`` for the CLI: fgposer's own warnings as one line each
    ("fgposer run: warning: ..."), other libraries' as Python shows them."""
    package = str(Path(__file__).resolve().parent)

    def show(message, category, filename, lineno, file=None, line=None):
        if str(Path(filename).resolve()).startswith(package):
            print(f"fgposer {command}: warning: {message}", file=file or sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    return show


def main(argv: list[str] | None = None) -> int:
    """Run a command. A user's mistake (``FgposerError``, a path that is missing, taken or
    not writable) is one line on stderr and exit code 2; Ctrl-C is one line and 130 (outputs
    are written whole at the end, so nothing half-written is left); anything else is a bug:
    its traceback, and a line asking for a report, exit code 1."""
    from fgposer.errors import FgposerError

    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning(args.command, shown)
    try:
        return args.func(args)
    except (FgposerError, *_PATH_ERRORS) as err:
        print(f"fgposer {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fgposer {args.command}: interrupted; no output was written (an earlier "
              f"output there is as it was)", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (piped to head): not an error
        # what Python's docs advise: point stdout at devnull so the exit flush is quiet
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception:
        import traceback

        traceback.print_exc()
        print(f"fgposer {args.command}: this is a bug in fgposer, not a mistake in what you "
              f"gave it; please report it with the command and the traceback above",
              file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        warnings.showwarning = shown


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that both stop a run the same clean way."""


def _terminate(signum, frame) -> None:
    raise Terminated()


def _interrupted(estimates, output) -> str | None:
    """The line that says a run was interrupted and what was kept, or None."""
    cut = next((e for e in estimates if e.partial), None)
    if cut is None:
        return None
    return (f"interrupted at frame {len(cut.t_s)} of {cut.frames_total} ({cut.t_s[-1]:.1f} s, "
            f"method {cut.method}): wrote the frames done to {output}, marked partial "
            f"(metrics.json \"partial\": true; frames.csv column partial)")


if __name__ == "__main__":
    sys.exit(main())
