"""Per-frame measurements on the estimator's timeline (the camera's frames), after
calibration and synchronisation.

For every frame time t (camera clock) each IMU is read at t + clock offset (its own clock):
orientation by SLERP between its samples, specific force linearly; a time outside the
stream or in a gap of more than 2.5 sample periods is missing (NaN). Orientations become
measured bone orientations R_world_bone = R_world_imuworld R_imuworld_sensor R_bone_sensor^T
and accelerations world accelerations R_world_sensor f + g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fgposer.body import Skeleton
from fgposer.constants import GRAVITY_WORLD_M_S2
from fgposer.errors import FgposerError
from fgposer.estimator.calibration import Calibration
from fgposer.estimator.poses import pelvis_bone_rotations
from fgposer.geometry import quat_wxyz_to_matrix, rotation_z, slerp_wxyz, yaw_of
from fgposer.imu import nominal_sensor_position
from fgposer.recording import Recording
from fgposer.timing import sample_period

MAX_GAP_SAMPLES = 2.5


@dataclass(frozen=True, eq=False)
class Measurements:
    """Everything the factors need, per frame (F frames, N IMUs, K keypoints per camera).

    Attributes:
        t_s: (F,) frame times, camera clock.
        sensors: (N,) sensor names; imu_segments (N,) their bones' joint indices;
        imu_offsets: (N, 3) m assumed sensor positions on the bones (where straps usually go,
            fgposer.imu.nominal_sensor_position: a T-pose cannot calibrate them).
        R_world_bone: (F, N, 3, 3) measured bone orientations, NaN where missing.
        acc_world: (F, N, 3) m/s^2 world acceleration of each sensor (gravity removed; NaN
            throughout for a sensor without accelerometer).
        has_acc: (N,) whether each sensor has an accelerometer.
        keypoints: camera -> (uv (F, K, 2) px, conf (F, K)), on the same frames (conf 0 and
            NaN where a camera has no frame within half a period).
        layout: camera -> keypoint layout name.
        R_world_bone_hold: (N, 3, 3) each IMU's bone in the hold, world frame (the pose the
            mountings were calibrated on, Rz(psi0) R_pelvis_bone): what the window's
            correction of the IMU world's heading turns about (fgposer.factors.imu_world_yaw);
            None where unknown (then there is no such correction).
    """

    t_s: np.ndarray
    sensors: tuple[str, ...]
    imu_segments: np.ndarray
    imu_offsets: np.ndarray
    R_world_bone: np.ndarray
    acc_world: np.ndarray
    keypoints: dict[str, tuple[np.ndarray, np.ndarray]]
    layout: dict[str, str]
    segment_names: tuple[str, ...] = ()  # (N,) joint names of imu_segments
    has_acc: np.ndarray | None = None
    R_world_bone_hold: np.ndarray | None = None

    def __post_init__(self):
        if self.has_acc is None:
            object.__setattr__(self, "has_acc", np.ones(len(self.sensors), dtype=bool))

    @property
    def n_frames(self) -> int:
        return len(self.t_s)

    def foot_sensor(self, side: str) -> int | None:
        """Index of the IMU on the foot of ``side`` (else on the shank), or None."""
        for segment in (f"{side}_ankle", f"{side}_knee"):
            hits = [i for i, s in enumerate(self.segment_names) if s == segment]
            if hits:
                return hits[0]
        return None


def bracket(t_query: np.ndarray, t_s: np.ndarray, period: float | None = None):
    """The samples around each time of ``t_query`` (M,): the index i (M,) of the one before
    (i + 1 after), the fraction u (M,) in [0, 1] between them, and whether the stream covers
    the time (M,) bool: inside it, and not across a gap of more than ``MAX_GAP_SAMPLES``
    periods (``period``: the stream's; default its median spacing)."""
    i = np.clip(np.searchsorted(t_s, t_query) - 1, 0, len(t_s) - 2)
    t0, t1 = t_s[i], t_s[i + 1]
    u = np.clip((t_query - t0) / (t1 - t0), 0.0, 1.0)
    if period is None:
        period = sample_period(t_s, fallback=math.nan)  # one sample: nothing is covered
    covered = (t_query >= t_s[0] - 1e-9) & (t_query <= t_s[-1] + 1e-9)
    covered &= (t1 - t0) <= MAX_GAP_SAMPLES * period
    return i, u, covered


def _sample(t_query: np.ndarray, t_s: np.ndarray, quat: np.ndarray, acc: np.ndarray | None,
            period: float | None = None):
    """Orientation (M, 4) and specific force (M, 3) at t_query, NaN where not covered (the
    force NaN throughout without an accelerometer). ``period``: the stream's sample period
    (default: its median spacing; the live estimator passes the one it keeps)."""
    i, u, covered = bracket(t_query, t_s, period)
    q = slerp_wxyz(quat[i], quat[i + 1], u)
    if acc is None:
        f = np.full((len(t_query), 3), np.nan)
    else:
        f = (1.0 - u)[:, None] * acc[i] + u[:, None] * acc[i + 1]
    q[~covered] = np.nan
    f[~covered] = np.nan
    return q, f


def frame_times(rec: Recording) -> np.ndarray:
    """The estimator's frames: the first camera's frame times, or the first IMU's samples."""
    if rec.keypoints:
        return np.asarray(next(iter(rec.keypoints.values())).t_s)
    if not rec.imus:
        raise FgposerError(f"recording {rec.name!r}: no IMU and no camera data to estimate from")
    return np.asarray(next(iter(rec.imus.values())).t_s)


def build_measurements(rec: Recording, skeleton: Skeleton, calibration: Calibration,
                       t_s: np.ndarray | None = None) -> Measurements:
    """Measurements on the frames ``t_s`` (default :func:`frame_times`)."""
    if t_s is None:
        t_s = frame_times(rec) - (0.0 if rec.keypoints else calibration.clock_offset_s)
    t_s = np.asarray(t_s, dtype=float)
    sensors = tuple(s for s in rec.imus if s in calibration.R_bone_sensor)
    segments = np.array([skeleton.joint_index(rec.imus[s].segment) for s in sensors],
                        dtype=int)
    offsets = [nominal_sensor_position(skeleton, rec.imus[s].segment) for s in sensors]
    F, N = len(t_s), len(sensors)
    R_wb = np.full((F, N, 3, 3), np.nan)
    acc = np.full((F, N, 3), np.nan)
    R_wi = calibration.R_world_imuworld
    for n, sensor in enumerate(sensors):
        imu = rec.imus[sensor]
        q, f = _sample(t_s + calibration.clock_offset_s, imu.t_s, imu.quat_wxyz, imu.acc_m_s2)
        ok = np.isfinite(q[:, 0])
        R_is = quat_wxyz_to_matrix(q[ok])
        R_ws = R_wi @ R_is
        R_wb[ok, n] = R_ws @ calibration.R_bone_sensor[sensor].T
        acc[ok, n] = (R_ws @ f[ok][..., None])[..., 0] + GRAVITY_WORLD_M_S2
    keypoints, layout = {}, {}
    for camera, track in rec.keypoints.items():
        j = np.clip(np.searchsorted(track.t_s, t_s), 0, len(track.t_s) - 1)
        j_prev = np.clip(j - 1, 0, len(track.t_s) - 1)
        j = np.where(np.abs(track.t_s[j_prev] - t_s) < np.abs(track.t_s[j] - t_s), j_prev, j)
        period = sample_period(track.t_s, fallback=math.inf)
        near = np.abs(track.t_s[j] - t_s) <= 0.5 * period + 1e-9
        uv = np.where(near[:, None, None], track.uv_px[j], np.nan)
        conf = np.where(near[:, None], track.conf[j], 0.0)
        keypoints[camera], layout[camera] = (uv, conf), track.layout
    return Measurements(
        t_s=t_s, sensors=sensors, imu_segments=segments,
        imu_offsets=np.array(offsets).reshape(-1, 3),
        R_world_bone=R_wb, acc_world=acc, keypoints=keypoints, layout=layout,
        segment_names=tuple(skeleton.joint_names[j] for j in segments),
        has_acc=np.array([rec.imus[s].acc_m_s2 is not None for s in sensors], dtype=bool),
        R_world_bone_hold=hold_orientations(skeleton, calibration, segments))


def hold_orientations(skeleton: Skeleton, calibration: Calibration,
                      segments: np.ndarray) -> np.ndarray:
    """(N, 3, 3) the bones ``segments`` in the calibration's hold, world frame: Rz(psi0)
    R_pelvis_bone, psi0 the hold's root heading (``calibration.calibrate_mountings`` puts each
    bone there)."""
    R_pb = pelvis_bone_rotations(skeleton, calibration.pose)[np.asarray(segments, dtype=int)]
    return rotation_z(yaw_of(calibration.T_world_pelvis0[:3, :3])) @ R_pb
