"""Accuracy of imu-only, full and fixed-lag per clip: the demo walk and every CMU BVH clip,
13 IMUs and one camera, realistic noise, a named seed.

    .venv/bin/python tools/bench_accuracy.py [--seed 1] [--walk-s 60] [--bvh ../shared/data/bvh]
        [--methods imu-only,full,fixed-lag] [--out bench-out]

Each clip is simulated (BVH clips get the calibration protocol in front: a 2 s T-pose hold
and a foot stamp, as the walk has), calibrated once (mountings, heading, root pose and the
clock offset, all estimated) and run by every method. Prints a markdown table of global MPJPE
(cm, online; smoothed for fixed-lag), orientation error (deg) and ms per frame, and the
ratios the estimator issue asks for: full / imu-only and fixed-lag smoothed / full.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fgposer.estimator.methods import load_method
from fgposer.estimator.results import metrics
from fgposer.imu import load_sensor_layout
from fgposer.pipeline import estimate_methods, load_motion
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams


def clips(args):
    walk = WalkParams(duration_s=args.walk_s)
    yield "walk (procedural, circle)", load_motion("walk", walk=walk)[0]
    folder = Path(args.bvh)
    for path in sorted(folder.glob("*.bvh")) if folder.is_dir() else []:
        yield path.stem, load_motion(str(path))[0]


def _mpjpe(result: dict, method: str, key: str = "online") -> float:
    doc = result.get(method, {}).get(key)
    return doc["global_mpjpe_cm"] if doc else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--walk-s", type=float, default=60.0)
    parser.add_argument("--bvh", default="../shared/data/bvh")
    parser.add_argument("--methods", default="imu-only,full,fixed-lag")
    parser.add_argument("--out", default="bench-out")
    args = parser.parse_args()
    methods = args.methods.split(",")
    sensors, noise = load_sensor_layout("totalcapture13"), load_noise_profile("realistic")
    rows = []
    print(f"seed {args.seed}, noise {noise.name}, 13 IMUs, 1 camera\n")
    print("| clip | s | " + " | ".join(f"{m} cm" for m in methods)
          + " | full / imu-only | fixed-lag smoothed / full | ms/frame " + "/".join(methods)
          + " |")
    print("| --- " * (4 + len(methods)) + "| --- |")
    for name, motion in clips(args):
        sim = simulate(motion, sensors, cameras_for_motion(motion, 1), noise, args.seed)
        cells, speed, result = [], [], {}
        estimates, calibration = estimate_methods(
            sim.recording, [load_method(m) for m in methods], motion.skeleton)
        for m, est in zip(methods, estimates, strict=True):
            doc = metrics(est, sim.recording)
            result[m] = doc
            cell = f"{doc['online']['global_mpjpe_cm']:.1f}"
            if "smoothed" in doc:
                cell += f" (sm {doc['smoothed']['global_mpjpe_cm']:.1f})"
            cells.append(cell)
            speed.append(f"{doc['speed']['ms_per_frame_median']:.1f}")
        r1 = _mpjpe(result, "full") / _mpjpe(result, "imu-only")
        r2 = _mpjpe(result, "fixed-lag", "smoothed") / _mpjpe(result, "full")
        print(f"| {name} | {motion.duration_s:.1f} | " + " | ".join(cells)
              + f" | {r1:.2f} | {r2:.2f} | " + "/".join(speed) + " |", flush=True)
        rows.append({"clip": name, "duration_s": motion.duration_s, "results": result,
                     "clock_offset_ms": 1e3 * calibration.clock_offset_s,
                     "sync": calibration.report.get("sync_method")})
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "accuracy.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
