"""``fgposer detect``: 2D keypoints from a video with the ONNX detectors."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fgposer.cli.common import progress
from fgposer.errors import FgposerError


def add_parser(subparsers, parents) -> None:
    detect = subparsers.add_parser("detect", help="2D keypoints from a video (ONNX models)")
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
    detect.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fgposer.detect import detect_video, make_detector
    from fgposer.io.openpose import write_openpose_json
    from fgposer.recording import Recording, Subject, save_recording
    from fgposer.timing import sample_rate_hz

    detector = make_detector(args.model, args.models_dir)
    track = detect_video(args.video, detector, progress=progress(f"detect {args.model}"),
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
