"""Shared helpers for the factor tests: random states, manifold central differences, and a
noiseless simulated frame with everything each factor needs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import gtsam
import numpy as np

from fgposer.body import LAYOUTS, Skeleton
from fgposer.camera import Camera
from fgposer.constants import GRAVITY_WORLD_M_S2
from fgposer.factors import Q, X
from fgposer.geometry import exp_so3, quat_wxyz_to_matrix
from fgposer.imu import load_sensor_layout
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.motion import Motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

STEP = 1e-6


def random_state(skel: Skeleton, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random root pose (4, 4) and joint angles within (and a bit past) the ROM."""
    q = rng.uniform(skel.rom_rad[:, 0] - 0.1, skel.rom_rad[:, 1] + 0.1)
    T = np.eye(4)
    T[:3, :3] = exp_so3(rng.normal(size=3))
    T[:3, 3] = rng.normal(size=3) + [0.0, 0.0, 1.0]
    return T, q


def retract(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T · Exp(xi) with GTSAM's Pose3 exponential (xi = [omega, v])."""
    return gtsam.Pose3(T).compose(gtsam.Pose3.Expmap(xi)).matrix()


def numeric_jacobians(fn, T: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of fn(T, q) -> array (..., d) w.r.t. the root tangent and q:
    returns (..., d, 6) and (..., d, D)."""
    base = fn(T, q)
    J_root = np.empty(base.shape + (6,))
    for k in range(6):
        d = np.zeros(6)
        d[k] = STEP
        J_root[..., k] = (fn(retract(T, d), q) - fn(retract(T, -d), q)) / (2 * STEP)
    J_q = np.empty(base.shape + (len(q),))
    for k in range(len(q)):
        d = np.zeros(len(q))
        d[k] = STEP
        J_q[..., k] = (fn(T, q + d) - fn(T, q - d)) / (2 * STEP)
    return J_root, J_q


def values_for(frames: dict[int, tuple[np.ndarray, np.ndarray]]) -> gtsam.Values:
    values = gtsam.Values()
    for t, (T, q) in frames.items():
        values.insert(X(t), gtsam.Pose3(T))
        values.insert(Q(t), np.asarray(q, dtype=float))
    return values


@dataclass
class Frame:
    """Everything the factors of frame t need, from a noiseless simulation."""

    motion: Motion
    t: int
    camera: Camera
    uv_px: np.ndarray  # (17, 2) COCO detections of frame t
    conf: np.ndarray  # (17,)
    imu_segments: np.ndarray  # (13,)
    imu_offsets: np.ndarray  # (13, 3)
    R_world_bone_meas: np.ndarray  # (13, 3, 3)
    acc_world: np.ndarray  # (13, 3) R_world_sensor f + g

    def state(self, t: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        t = self.t if t is None else t
        return self.motion.T_world_pelvis[t], self.motion.q[t]

    def ankle_rays(self) -> tuple[np.ndarray, np.ndarray]:
        names = LAYOUTS["coco17"].names
        cols = [names.index("left_ankle"), names.index("right_ankle")]
        return self.camera.pixel_to_ray(self.uv_px[cols])


@lru_cache(maxsize=4)
def clean_frame(t: int = 420) -> Frame:
    """Frame t of a noiseless simulated walk (13 IMUs, one camera, COCO keypoints)."""
    motion = make_walk(WalkParams(duration_s=9.0))
    sim = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile("clean"), seed=2)
    rec, truth = sim.recording, sim.imu_truth
    skel = motion.skeleton
    R_ws = np.stack([truth.R_world_imuworld @ quat_wxyz_to_matrix(imu.quat_wxyz[t])
                     for imu in rec.imus.values()])
    R_bs = np.stack([truth.R_bone_sensor[s] for s in rec.imus])
    f = np.stack([imu.acc_m_s2[t] for imu in rec.imus.values()])
    track = rec.keypoints["cam0"]
    return Frame(
        motion=motion, t=t, camera=rec.cameras["cam0"], uv_px=track.uv_px[t],
        conf=track.conf[t],
        imu_segments=np.array([skel.joint_index(imu.segment) for imu in rec.imus.values()]),
        imu_offsets=np.stack([truth.p_bone_sensor[s] for s in rec.imus]),
        R_world_bone_meas=R_ws @ np.swapaxes(R_bs, 1, 2),
        acc_world=(R_ws @ f[..., None])[..., 0] + GRAVITY_WORLD_M_S2,
    )
