"""Microseconds per forward-kinematics evaluation and per Jacobian set, median of many calls.

    .venv/bin/python tools/bench_fk.py [--calls 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fgposer.body import Skeleton, forward_kinematics


def _median_us(fn, calls: int) -> float:
    times = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    args = parser.parse_args()
    skel = Skeleton.from_height(1.75)
    rng = np.random.default_rng(0)
    q = rng.uniform(skel.rom_rad[:, 0], skel.rom_rad[:, 1])
    T = np.eye(4)
    T[2, 3] = 0.9
    segments, offsets = skel.keypoints("coco17")
    imu_segments = np.array([skel.joint_index(s) for s in (
        "head", "spine3", "pelvis", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
        "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")])
    pose = forward_kinematics(skel, T, q)
    rows = {
        "forward_kinematics (22 joints, 47 DoF)": lambda: forward_kinematics(skel, T, q),
        "point_jacobians (17 COCO keypoints)": lambda: pose.point_jacobians(segments, offsets),
        "rotation_jacobians (13 IMU bones)": lambda: pose.rotation_jacobians(imu_segments),
        "joint_jacobians (22 joints)": pose.joint_jacobians,
    }
    for name, fn in rows.items():
        fn()  # warm up
        print(f"{name:42s} {_median_us(fn, args.calls):8.1f} us (median of {args.calls})")


if __name__ == "__main__":
    main()
