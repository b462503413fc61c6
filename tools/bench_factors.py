"""Microseconds to linearise one frame's factors, median over many calls.

    .venv/bin/python tools/bench_factors.py [--calls 1000] [--window 10]

One frame's factors: IMU orientation (13 IMUs), range of motion, keypoints (17, COCO), ground
contact (2 feet), joint smoothness, IMU acceleration (13), stationary contact and floor (both
feet's sole points). A window of frames is built from a simulated clean walk and linearised
with GTSAM (``graph.linearize``) at a fresh linearisation point every call, so every frame
pays its forward kinematics once, as in the smoother; the time per call is divided by the
window length. The camera has lens distortion (the general projection path). Also prints
the time per term (each term's factors alone, same protocol).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import gtsam
import numpy as np

from fgposer.body import LAYOUTS
from fgposer.constants import GRAVITY_WORLD_M_S2 as G_WORLD_M_S2
from fgposer.factors import Q, X
from fgposer.factors.contact import contact_factor
from fgposer.factors.floor import floor_factor
from fgposer.factors.frame import FrameCache
from fgposer.factors.imu_acceleration import imu_acceleration_factor
from fgposer.factors.imu_orientation import orientation_factor
from fgposer.factors.joint_limits import rom_factor
from fgposer.factors.keypoints import keypoint_factor
from fgposer.factors.smoothness import smoothness_factor
from fgposer.factors.stationary_contact import stationary_contact_factor
from fgposer.factors.weights import load_factor_weights
from fgposer.geometry import quat_wxyz_to_matrix
from fgposer.imu import load_sensor_layout
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk


def build(window: int):
    motion = make_walk(WalkParams(duration_s=8.0))
    sim = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile("clean"), seed=0)
    rec, truth = sim.recording, sim.imu_truth
    skel = motion.skeleton
    weights = load_factor_weights()
    cache = FrameCache(skel)
    cam, track = rec.cameras["cam0"], rec.keypoints["cam0"]
    # time the general projection: a lens with distortion, as real cameras have
    cam = dataclasses.replace(cam, dist=np.array([-0.12, 0.05, 1e-4, -1e-4, 0.0]))
    names = LAYOUTS["coco17"].names
    ankle_cols = [names.index("left_ankle"), names.index("right_ankle")]
    segs = np.array([skel.joint_index(imu.segment) for imu in rec.imus.values()])
    offs = np.stack([truth.p_bone_sensor[s] for s in rec.imus])
    soles = [skel.sole_points(side) for side in ("l", "r")]
    sole_seg = np.concatenate([s for s, _ in soles])
    sole_off = np.concatenate([o for _, o in soles])
    t0 = 300
    frames = range(t0, t0 + window)
    terms: dict[str, list] = {k: [] for k in ("orientation", "rom", "keypoints", "contact",
                                              "smoothness", "imu_acceleration",
                                              "stationary_contact", "floor")}
    for t in frames:
        R_ws = np.stack([truth.R_world_imuworld @ quat_wxyz_to_matrix(imu.quat_wxyz[t])
                         for imu in rec.imus.values()])
        R_meas = R_ws @ np.swapaxes(np.stack([truth.R_bone_sensor[s] for s in rec.imus]), 1, 2)
        acc = (R_ws @ np.stack([imu.acc_m_s2[t] for imu in rec.imus.values()])[..., None])[
            ..., 0] + G_WORLD_M_S2
        origin, dirs = cam.pixel_to_ray(track.uv_px[t, ankle_cols])
        terms["orientation"].append(orientation_factor(cache, t, segs, R_meas,
                                                       weights.orientation))
        terms["rom"].append(rom_factor(t, skel.rom_rad, weights.rom))
        terms["keypoints"].append(keypoint_factor(cache, t, cam, "coco17", track.uv_px[t],
                                                  np.ones(17), np.ones(17), weights.keypoints))
        terms["contact"].append(contact_factor(cache, t, origin,
                                               {"l": (dirs[0], 1.0), "r": (dirs[1], 1.0)},
                                               weights.contact))
        if t - 1 in frames and t + 1 in frames:
            terms["smoothness"].append(smoothness_factor(t, skel.n_dof, 1 / 60,
                                                         weights.smoothness))
            terms["imu_acceleration"].append(imu_acceleration_factor(
                cache, t, segs, offs, acc, 1 / 60, weights.imu_acceleration))
        if t - 1 in frames:
            terms["stationary_contact"].append(stationary_contact_factor(
                cache, t, sole_seg, sole_off, np.ones(6), weights.stationary_contact))
        terms["floor"].append(floor_factor(cache, t, sole_seg, sole_off, np.ones(6),
                                           weights.floor))
    values = gtsam.Values()
    for t in frames:
        values.insert(X(t), gtsam.Pose3(motion.T_world_pelvis[t]))
        values.insert(Q(t), motion.q[t])
    return cache, terms, values, list(frames), skel.n_dof


def median_us_per_frame(graph, values, frames, n_dof, cache, calls, rng) -> float:
    times = np.empty(calls)
    for i in range(calls):
        perturbed = gtsam.Values()
        for t in frames:  # a fresh linearisation point: every frame's FK is a cache miss
            perturbed.insert(X(t), values.atPose3(X(t)).retract(1e-4 * rng.normal(size=6)))
            perturbed.insert(Q(t), values.atVector(Q(t)) + 1e-4 * rng.normal(size=n_dof))
        t0 = time.perf_counter()
        graph.linearize(perturbed)
        times[i] = time.perf_counter() - t0
        cache.clear()
    return float(np.median(times) / len(frames) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--window", type=int, default=10)
    args = parser.parse_args()
    cache, terms, values, frames, n_dof = build(args.window)
    rng = np.random.default_rng(0)
    graph = gtsam.NonlinearFactorGraph()
    for factors in terms.values():
        for f in factors:
            if f is not None:
                graph.add(f)
    total = median_us_per_frame(graph, values, frames, n_dof, cache, args.calls, rng)
    print(f"one frame's factors ({graph.size() / len(frames):.1f} factors per frame, window "
          f"{len(frames)}): {total:.0f} us to linearise (median of {args.calls} calls)")
    for name, factors in terms.items():
        g = gtsam.NonlinearFactorGraph()
        for f in factors:
            if f is not None:
                g.add(f)
        us = median_us_per_frame(g, values, frames, n_dof, cache, max(args.calls // 5, 50), rng)
        print(f"  {name:20s} {us:7.0f} us per frame (alone, including its own FK)")


if __name__ == "__main__":
    main()
