"""``fgposer simulate``: IMUs and keypoints simulated from a walk or a BVH clip."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fgposer.cli.common import recording_cameras
from fgposer.errors import FgposerError

MAX_SIM_CAMERAS = 16


def add_parser(subparsers, parents) -> None:
    from fgposer.imu import available_sensor_layouts
    from fgposer.sim.noise import available_noise_profiles

    sim = subparsers.add_parser("simulate", help="simulate IMUs and keypoints of a motion")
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
    sim.set_defaults(func=run)


def _load_motion(args: argparse.Namespace):
    from fgposer.pipeline import load_motion, parse_unit
    from fgposer.sim.walk import WalkParams

    walk = WalkParams(height_m=args.height, speed_m_s=args.speed, path=args.path,
                      duration_s=args.duration) if args.motion == "walk" else None
    template = Path(f"{Path(args.output).resolve()}.mapping.toml")
    return load_motion(args.motion, args.mapping, walk, unit_m=parse_unit(args.unit),
                       template=template, beyond_rom=args.beyond_rom)


def run(args: argparse.Namespace) -> int:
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
        cameras = recording_cameras(list(read_cameras(args.cameras).values()))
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
