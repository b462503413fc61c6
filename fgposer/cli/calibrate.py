"""``fgposer calibrate``: camera intrinsics, the floor, or an import of a camera file."""

from __future__ import annotations

import argparse

from fgposer.cli.common import recording_cameras
from fgposer.errors import FgposerError


def add_parser(subparsers, parents) -> None:
    calib = subparsers.add_parser("calibrate",
                                  help="camera intrinsics, the floor, or an import")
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
    calib.set_defaults(func=run)


def _save_cameras(cameras, path, dialect: str) -> None:
    """A camera file in fgposer's rig dialect or Pose2Sim's; both read everywhere."""
    cameras = recording_cameras(cameras)
    if dialect == "pose2sim":
        from fgposer.io.calibration_toml import write_calibration_toml

        write_calibration_toml(cameras, path)
    else:
        from fgposer.io.camera_rig import save_camera_rig

        save_camera_rig(cameras, path)


def run(args: argparse.Namespace) -> int:
    import numpy as np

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
