"""The screenshots of docs/timeline.md and the README, made with the real viewer
(tools/screenshot.py: Xvfb and Mesa's lavapipe; ffmpeg for the H.264 video).

    .venv/bin/python tools/timeline_figures.py -o timeline-figures [--figures docs/figures]

1. **The demo** (``fgposer demo``: the 60 s procedural walk, seed 0, realistic noise;
   imu-only, full and fixed-lag): the whole window at 20.0 s, and the 3D view alone; and
   ``fgposer run`` of its recording with fixed-lag and ``--uncertainty``: the 3D view with the
   root's 2-sigma ellipsoid.
2. **A real video**: the Pose2Sim demo's balancing trial, camera 1
   (``../shared/data/pose2sim``), through ``fgposer detect`` (MoveNet Lightning, the
   session's Qualisys calibration of cam_01). No IMU was worn in that trial, so the IMUs are
   simulated from a procedural walk (seed 0, realistic noise), calibrated on the IMUs alone,
   as tests/test_end_to_end.py does: the picture shows the real video under the real
   detections and the reprojected model, not an accuracy. Estimated by ``full``.

Outputs under ``-o``: the demo, the detect output, the recording, the timelines; the PNGs go
to ``--figures`` (default docs/figures). Exit 2 with one line when a system package or the
shared data is missing.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
TRIAL = (SHARED / "pose2sim/S00_Demo_Session/S00_P00_SingleParticipant/"
         "S00_P00_T01_BalancingTrial")
CALIB = SHARED / "pose2sim/S00_Demo_Session/S00_Calibration/Calib_qualisys.toml"
FGPOSER = [sys.executable, "-m", "fgposer"]

sys.path.insert(0, str(ROOT / "tools"))
from screenshot import ScreenshotError, missing_packages, screenshot  # noqa: E402

FIGURE_WIDTH_PX = 1280  # the docs' pictures are reduced to this width (the viewer draws at 2x)


def _shrink(path: Path) -> Path:
    """Reduce a screenshot to FIGURE_WIDTH_PX wide (area averaging), PNG at full compression."""
    import cv2

    image = cv2.imread(str(path))
    h, w = image.shape[:2]
    if w > FIGURE_WIDTH_PX:
        image = cv2.resize(image, (FIGURE_WIDTH_PX, round(h * FIGURE_WIDTH_PX / w)),
                           interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return path


def _run(cmd: list[str]) -> None:
    print("$", " ".join(map(str, cmd)), flush=True)
    subprocess.run(cmd, check=True)


def demo_figures(out: Path, figures: Path) -> list[Path]:
    demo = out / "demo"
    if not (demo / "timeline.rrd").is_file():
        _run([*FGPOSER, "demo", "-o", str(demo)])
    rrd = demo / "timeline.rrd"
    shots = [screenshot(rrd, figures / "timeline_demo.png", time_s=20.0),
             screenshot(rrd, figures / "timeline_demo_3d.png", time_s=20.0, view="3D")]
    uncertain = out / "demo-uncertainty"
    if not (uncertain / "timeline.rrd").is_file():
        _run([*FGPOSER, "run", str(demo / "recording"), "--method", "fixed-lag",
              "--uncertainty", "-o", str(uncertain), "--overwrite"])
    shots.append(screenshot(uncertain / "timeline.rrd", figures / "timeline_uncertainty.png",
                            time_s=20.0, view="3D"))
    return shots


def real_video_figures(out: Path, figures: Path) -> list[Path]:
    from fgposer.body import Skeleton
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.run import Estimator
    from fgposer.estimator.startup import calibrate_causal
    from fgposer.imu import load_sensor_layout
    from fgposer.recording import load_recording, save_recording
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk
    from fgposer.viz import write_timeline

    detected = out / "balancing-detect"
    if not (detected / "recording" / "recording.toml").is_file():
        _run([*FGPOSER, "detect", str(TRIAL / "videos" / "cam01.mp4"), "--calibration",
              str(CALIB), "--camera", "cam_01", "-o", str(detected)])
    rec = load_recording(detected / "recording")
    walk = make_walk(WalkParams(duration_s=6.0))
    imus = simulate(walk, load_sensor_layout("totalcapture13"), [],
                    load_noise_profile("realistic"), seed=0).recording.imus
    rec = replace(rec, imus=imus)
    save_recording(rec, out / "balancing-recording", overwrite=True)
    skeleton = Skeleton.from_height(rec.subject.height_m)
    calib = calibrate_causal(replace(rec, cameras={}, keypoints={}), skeleton,
                             clock_offset_s=0.0)
    est = Estimator(rec, load_method("full"), skeleton, calib).run()
    rrd = write_timeline(out / "balancing.rrd", rec, [est])
    return [screenshot(rrd, figures / "timeline_real_video.png", time_s=1.0),
            screenshot(rrd, figures / "timeline_real_video_camera.png", time_s=1.0,
                       view="camera")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    args = parser.parse_args(argv)
    reason = missing_packages()
    if reason:
        print(f"timeline_figures: {reason}", file=sys.stderr)
        return 2
    if not TRIAL.is_dir():
        print(f"timeline_figures: the Pose2Sim demo is not at {TRIAL}", file=sys.stderr)
        return 2
    args.output.mkdir(parents=True, exist_ok=True)
    try:
        written = demo_figures(args.output, args.figures)
        written += real_video_figures(args.output, args.figures)
    except ScreenshotError as err:
        print(f"timeline_figures: {err}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {_shrink(path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
