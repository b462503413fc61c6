"""Real-data numbers for the detectors.

    .venv/bin/python tools/detect_report.py [--data ../shared/data] [--models DIR]

1. Pose2Sim balancing trial, four cameras (100 frames each): every detector against the
   subject's OpenPose BODY_25B JSON: detection rate (conf > 0.3), median pixel distance per
   body keypoint type, frames per second.
2. Sports2D demo video with its (approximate) calibration: MoveNet Thunder follows a person;
   its ankles' rays cut with the plane z = ankle height give foot positions on the floor; a
   foot is planted where it stays within 8 cm for 4 frames; the step lengths between
   successive plantings of alternating feet are printed (a plausible adult walk: 0.4-0.9 m).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fgposer.body import LAYOUTS
from fgposer.camera import ray_plane_z
from fgposer.detect import BlazePose, MoveNet, detect_video
from fgposer.io.calibration_toml import read_calibration_toml
from fgposer.io.openpose import read_openpose

BODY = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
# a foot is planted when its floor position stays within this for 4 frames: the camera is
# 1.7 m high and ~10 m away, so a 3 px error moves the cut by several cm along the view
PLANT_M = 0.08


def pose2sim(data: Path, models: str | None) -> None:
    trial = data / "pose2sim/S00_Demo_Session/S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial"
    detectors = {
        "movenet-lightning": lambda: MoveNet("lightning", models_dir=models),
        "movenet-thunder": lambda: MoveNet("thunder", models_dir=models),
        "blazepose-full": lambda: BlazePose("full", models_dir=models),
    }
    coco = LAYOUTS["coco17"]
    print("| detector | camera | detected | fps | " + " | ".join(BODY) + " |")
    print("| --- " * (4 + len(BODY)) + "|")
    for name, make in detectors.items():
        for cam in range(1, 5):
            ref = read_openpose(trial / f"pose/cam0{cam}_json", layout="body25b")
            ref_names = LAYOUTS["body25b"].landmarks
            t0 = time.perf_counter()
            track = detect_video(trial / f"videos/cam0{cam}.mp4", make())
            fps = len(track.t_s) / (time.perf_counter() - t0)
            landmarks = LAYOUTS[track.layout].landmarks
            F = min(len(track.t_s), len(ref.t_s))
            cells = []
            for part in BODY:
                errs = []
                for side in ("l", "r"):
                    lm = f"{side}_{part}"
                    k, j = landmarks.index(lm), ref_names.index(lm)
                    ok = (track.conf[:F, k] > 0.3) & (ref.conf[:F, j] > 0.3)
                    errs.append(np.linalg.norm(track.uv_px[:F, k][ok] - ref.uv_px[:F, j][ok],
                                               axis=1))
                e = np.concatenate(errs)
                cells.append(f"{np.median(e):.1f}" if len(e) else "-")
            body = [landmarks.index(f"{s}_{p}") for p in BODY for s in ("l", "r")]
            rate = float((track.conf[:, body] > 0.3).mean())
            print(f"| {name} | cam0{cam} | {100 * rate:.0f}% | {fps:.0f} | "
                  + " | ".join(cells) + " |", flush=True)
    del coco


def sports2d(data: Path, models: str | None) -> None:
    folder = data / "sports2d"
    camera = next(iter(read_calibration_toml(folder / "Calib_demo.toml").values()))
    track = detect_video(folder / "demo.mp4", MoveNet("thunder", models_dir=models))
    layout = LAYOUTS[track.layout]
    feet = {}
    for side in ("l", "r"):
        k = layout.landmarks.index(f"{side}_ankle")
        ok = track.conf[:, k] > 0.3
        origin, dirs = camera.pixel_to_ray(track.uv_px[ok, k])
        cut, _, valid = ray_plane_z(origin, dirs, 0.07)  # ankle height of an adult
        p = np.full((len(track.t_s), 2), np.nan)
        p[np.flatnonzero(ok)[valid]] = cut[valid, :2]
        feet[side] = p
    plants = []
    for side, p in feet.items():
        for f in range(len(p) - 5):
            window = p[f:f + 4]
            if np.isfinite(window).all() and np.ptp(window, axis=0).max() < PLANT_M:
                if not plants or plants[-1][0] != side or f - plants[-1][1] > 10:
                    plants.append((side, f, window.mean(axis=0)))
    plants.sort(key=lambda x: x[1])
    merged = []
    for side, f, where in plants:
        if merged and merged[-1][0] == side:
            continue
        merged.append((side, f, where))
    steps = [np.linalg.norm(b[2] - a[2]) for a, b in zip(merged, merged[1:], strict=False)]
    print(f"\nsports2d demo.mp4: {len(track.t_s)} frames, ankles detected in "
          f"{100 * float((track.conf[:, [15, 16]] > 0.3).mean()):.0f}% of frames; "
          f"{len(merged)} alternating footfalls, step lengths (m): "
          + ", ".join(f"{s:.2f}" for s in steps)
          + (f"; median {np.median(steps):.2f} m" if steps else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="../shared/data")
    parser.add_argument("--models", default=None)
    args = parser.parse_args()
    pose2sim(Path(args.data), args.models)
    sports2d(Path(args.data), args.models)


if __name__ == "__main__":
    main()
