"""Measure the run health check (fgposer/estimator/health.py) on healthy and broken takes.

Each take is simulated (realistic noise), calibrated once as ``fgposer run`` does, and run by
each method; the broken cases are made on purpose:

- ``swap``: two sensors' segments swapped in the recording (the left and right shank);
- ``mount90``: one sensor's mounting turned 90 deg after the hold (the calibration's
  R_bone_sensor of the left shank, as if its strap slipped);
- ``heading90``: the IMU world's heading turned 90 deg (the calibration's R_world_imuworld);
- ``camera``: a wrong camera pose (the camera file pitched 5 deg down and 0.3 m off sideways).

Usage::

    python tools/health_report.py --motions walk:circle:12 --seeds 1 2 3 \
        --sensors totalcapture13 sparse6 --cases healthy swap mount90 heading90 camera

prints one line per (take, case, method): the warnings' causes, the largest sensor residual,
the keypoint residual, the ROM violation share and the restart share.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fgposer.estimator.health import assess  # noqa: E402
from fgposer.geometry import exp_so3, rotation_z  # noqa: E402

CASES = ("healthy", "swap", "mount90", "heading90", "camera")


def simulate_take(motion_spec: str, seed: int, sensors: str, duration_s: float | None = None):
    """(recording, skeleton) of a walk ``walk:<path>:<seconds>`` or a BVH path."""
    from fgposer.bench import Sequence, _motion
    from fgposer.imu import load_sensor_layout
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate

    motion = _motion(Sequence("health", motion_spec, seed, sensors=sensors))
    sim = simulate(motion, load_sensor_layout(sensors), cameras_for_motion(motion, 1),
                   load_noise_profile("realistic"), seed)
    return sim.recording, motion.skeleton


def swap_segments(rec, a: str, b: str):
    """The recording with sensors a and b on each other's segments."""
    imus = dict(rec.imus)
    imus[a], imus[b] = replace(rec.imus[a], segment=rec.imus[b].segment), \
        replace(rec.imus[b], segment=rec.imus[a].segment)
    return replace(rec, imus=imus)


def wrong_camera(rec, pitch_deg: float = 5.0, shift_m: float = 0.3):
    """The recording with its (first) camera's pose wrong: pitched and shifted sideways."""
    name = next(iter(rec.cameras))
    cam = rec.cameras[name]
    R = exp_so3(np.array([np.deg2rad(pitch_deg), 0.0, 0.0])) @ cam.R_cam_world
    t = cam.t_cam_world + np.array([shift_m, 0.0, 0.0])
    return replace(rec, cameras={**rec.cameras, name: replace(cam, R_cam_world=R,
                                                              t_cam_world=t)})


def broken(rec, skeleton, case: str, calib=None):
    """(recording, calibration or None) for a case (module docstring)."""
    from fgposer.estimator.startup import calibrate_causal

    if case == "swap":
        return swap_segments(rec, "l_shank", "r_shank"), None
    if case == "camera":
        return wrong_camera(rec), None
    calib = calib or calibrate_causal(rec, skeleton)
    if case == "mount90":
        R = dict(calib.R_bone_sensor)
        R["l_shank"] = R["l_shank"] @ exp_so3(np.array([0.0, 0.0, np.pi / 2]))
        return rec, replace(calib, R_bone_sensor=R)
    if case == "heading90":
        return rec, replace(calib, R_world_imuworld=rotation_z(np.pi / 2)
                            @ calib.R_world_imuworld)
    return rec, calib


def main(argv=None) -> int:
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.results import metrics
    from fgposer.pipeline import estimate_methods

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--motions", nargs="+", default=["walk:circle:12"])
    p.add_argument("--seeds", nargs="+", type=int, default=[1])
    p.add_argument("--sensors", nargs="+", default=["totalcapture13"])
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    p.add_argument("--methods", default="full,fixed-lag")
    p.add_argument("--json", help="also write every summary here")
    args = p.parse_args(argv)
    rows = []
    for motion in args.motions:
        for sensors in args.sensors:
            for seed in args.seeds:
                rec0, skel = simulate_take(motion, seed, sensors)
                for case in args.cases:
                    rec, calib = broken(rec0, skel, case)
                    methods = [load_method(m) for m in args.methods.split(",")]
                    ests, _ = estimate_methods(rec, methods, skel, calib)
                    for est in ests:
                        h = assess(est, rec.cameras)
                        doc = metrics(est, rec)
                        part = doc.get("smoothed", doc.get("online", {}))
                        worst = max(h.summary["imu_residual_deg"].items(),
                                    key=lambda x: x[1]["median_deg"])
                        kp = max([v for v in h.summary["keypoint_residual"].values()
                                  if v is not None], default=float("nan"))
                        causes = ",".join(w.cause for w in h.warnings) or "-"
                        name = Path(motion).stem if not motion.startswith("walk") else motion
                        print(f"{name:28s} {sensors:14s} s{seed} {case:9s} {est.method:9s} "
                              f"warn={causes:22s} worst={worst[0]}:"
                              f"{worst[1]['median_deg']:.1f} (yaw "
                              f"{worst[1]['yaw_median_deg']:.1f}) kp={kp:.4f} "
                              f"rom={h.summary['rom_violation_share']:.2f} "
                              f"restart={h.summary['restart_share']:.3f} "
                              f"global={part.get('global_mpjpe_cm', float('nan')):.1f} "
                              f"floor={h.summary['floor_height_m']['p5']:+.2f}.."
                              f"{h.summary['floor_height_m']['p95']:+.2f} "
                              f"joints={h.summary['rom_joints_out_of_table']}", flush=True)
                        for w in h.warnings:
                            print(f"    {w.cause}: {w.message}")
                        rows.append({"motion": motion, "sensors": sensors, "seed": seed,
                                     "case": case, "method": est.method,
                                     "health": h.to_dict(),
                                     "global_mpjpe_cm": part.get("global_mpjpe_cm")})
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
