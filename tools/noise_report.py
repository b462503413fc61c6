"""How fast real sensor errors change, against the simulator's noise profiles.

    .venv/bin/python tools/noise_report.py [--data ../shared/data] [--profile realistic]

Prints, for the real Xsens MTw recording (opensense/) and the real OpenPose detections of
the Pose2Sim balancing trial (pose2sim/), and for a simulated 20 s walk under the profile:

- the white part of the IMU orientation (deg per sample, third-difference bound);
- the white part of the 2D detections (px, third-difference bound);
- the autocorrelation of the detector's error at lags 1-30 frames and its AR(1) fit
  (the real error is the detections minus the reprojected 4-view triangulation).

The method is in fgposer/sim/noise_spectrum.py; the figures are quoted in docs/simulation.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fgposer.sim.noise_spectrum import (
    ar1_fit,
    detector_error_autocorrelation,
    detector_white_px,
    orientation_white_deg,
)

LAGS = (1, 2, 3, 5, 10, 20, 30)
TRIAL = "pose2sim/S00_Demo_Session/S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial"
CALIBRATION = "pose2sim/S00_Demo_Session/S00_Calibration/Calib_qualisys.toml"
STILL_S = 1.0  # the OpenSense trial starts standing still


def real_imu(data: Path) -> list[tuple[str, float, float]]:
    """(sensor id, white bound still, white bound over the take) per Xsens file."""
    from fgposer.io.xsens import read_xsens_folder

    rows = []
    for sensor_id, samples in read_xsens_folder(data / "opensense" / "IMUData").items():
        still = int(STILL_S * samples.rate_hz)
        rows.append((sensor_id, orientation_white_deg(samples.quat_wxyz[:still]),
                     orientation_white_deg(samples.quat_wxyz)))
    return rows


def real_detector(data: Path) -> list[tuple[str, float, np.ndarray]]:
    """(camera, median white bound px, autocorrelation at LAGS) per Pose2Sim camera."""
    from fgposer.body.keypoints import BODY25B
    from fgposer.io.calibration_toml import read_cameras
    from fgposer.io.openpose import read_openpose, video_fps
    from fgposer.io.trc import read_trc

    cameras = read_cameras(data / CALIBRATION)
    trial = data / TRIAL
    trc = read_trc(next((trial / "pose-3d").glob("*_0-100.trc")))
    pairs = [(BODY25B.names.index(m), j) for j, m in enumerate(trc.marker_names)
             if m in BODY25B.names]
    k_det, k_trc = (list(x) for x in zip(*pairs, strict=True))
    rows = []
    for (name, camera), folder in zip(cameras.items(), sorted((trial / "pose").glob("*_json")),
                                      strict=True):
        video = trial / "videos" / f"{folder.name.removesuffix('_json')}.mp4"
        fps = video_fps(video) if video.is_file() else 60.0
        track = read_openpose(folder, fps=fps)
        p = trc.p_world_m[:, k_trc]
        uv, _ = camera.project(p.reshape(-1, 3))
        n = min(len(p), len(track.uv_px))
        error = track.uv_px[:n, k_det] - uv.reshape(p.shape[0], -1, 2)[:n]
        rows.append((name, float(np.nanmedian(detector_white_px(track.uv_px))),
                     detector_error_autocorrelation(error, LAGS)))
    return rows


def simulated(profile: str, seed: int = 1) -> tuple[float, float, np.ndarray]:
    """(IMU white bound deg, detector white bound px, error autocorrelation) of a 20 s walk."""
    from fgposer.imu import load_sensor_layout
    from fgposer.pipeline import load_motion
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams

    motion = load_motion("walk", walk=WalkParams(path="circle", duration_s=20.0))[0]
    sim = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile(profile), seed)
    rec = sim.recording
    imu = float(np.median([orientation_white_deg(s.quat_wxyz) for s in rec.imus.values()]))
    track = next(iter(rec.keypoints.values()))
    truth = next(iter(sim.keypoint_truth.values()))
    clean = truth.detected & ~truth.outlier & ~truth.swapped[:, None]
    # in units of each frame's sigma (it changes with the person's size and occlusion)
    error = np.where(clean[..., None], track.uv_px - truth.uv_true_px, np.nan)
    error /= truth.sigma_px[..., None]
    return (imu, float(np.nanmedian(detector_white_px(track.uv_px))),
            detector_error_autocorrelation(error, LAGS))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="../shared/data", type=Path)
    parser.add_argument("--profile", default="realistic")
    args = parser.parse_args(argv)
    if not (args.data / "opensense").is_dir() or not (args.data / TRIAL).is_dir():
        print(f"noise_report: {args.data} has no opensense/ or {TRIAL}/ "
              "(the real recordings this compares with)", file=sys.stderr)
        return 2
    print("Real Xsens MTw (100 Hz), white part of the orientation, deg per sample:")
    for sensor_id, still, take in real_imu(args.data):
        print(f"  {sensor_id}: still {still:.4f}, whole take {take:.4f}")
    print("Real OpenPose BODY_25B, Pose2Sim balancing trial (60 fps):")
    acs = []
    for name, white, ac in real_detector(args.data):
        acs.append(ac)
        print(f"  {name}: white <= {white:.2f} px; error autocorrelation at lags {LAGS}: "
              + " ".join(f"{a:.2f}" for a in ac))
    rho, c = ar1_fit(LAGS, np.mean(acs, axis=0))
    print(f"  mean AR(1) fit: rho {rho:.3f} per frame (tau {-1 / (60 * np.log(rho)):.3f} s), "
          f"white share {1 - c:.2f}")
    imu, white, ac = simulated(args.profile)
    rho, c = ar1_fit(LAGS, ac)
    print(f"Simulated ({args.profile}, 20 s walk, 60 Hz): IMU white <= {imu:.4f} deg; "
          f"detections white <= {white:.2f} px; error autocorrelation "
          + " ".join(f"{a:.2f}" for a in ac) + f"; AR(1) rho {rho:.3f}, white share {1 - c:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
