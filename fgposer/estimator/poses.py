"""The pose held for calibration, and what a calibrated mounting looks like.

Two standard poses (``POSES``):

- ``tpose``: our zero pose (``fgposer.body.skeleton``): arms horizontal, palms down.
- ``npose``: standing with the arms at the sides, palms facing the thighs, as OpenSense and
  Xsens calibrate: the T-pose with both shoulders adducted by 90 deg (abduction -90 deg).

Every other joint is at zero in both: upright trunk, straight legs, feet forward. The hold's
bone orientations relative to the pelvis, R_pelvis_bone(q_pose), enter the mountings
(``calibration.calibrate_mountings``).

With the pose not given it is told from the arms (:func:`pose_from_arm_swing`): while walking
the arms hang, so an arm IMU's orientation relative to the pelvis stays near its hold value
after an N-pose and turns ~90 deg away from it after a T-pose. The camera can tell too
(``calibration.calibrate`` compares the T-pose and N-pose fits of the hold's keypoints).
"""

from __future__ import annotations

import itertools

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.errors import FgposerError
from fgposer.geometry import angle_between, chordal_mean, quat_wxyz_to_matrix
from fgposer.recording import ImuStream

POSES = ("tpose", "npose")
# arm IMUs, nearest the shoulder first (the upper arm hangs straightest while walking)
ARM_SEGMENTS = ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")
# an arm IMU that turned more than this (deg) from its hold orientation, relative to the
# pelvis, while walking: the hold had the arms out (measured: 80-100 deg after a T-pose,
# 10-40 deg after an N-pose with the elbows swinging)
ARM_SWING_T_POSE_DEG = 55.0


def pose_angles(skeleton: Skeleton, pose: str) -> np.ndarray:
    """Joint angles (D,) rad of a calibration pose (module docstring)."""
    if pose not in POSES:
        raise FgposerError(f"calibration pose {pose!r}: expected one of {', '.join(POSES)}")
    q = skeleton.zero_pose()
    if pose == "npose":
        for side in ("l", "r"):
            q[skeleton.dof_index(f"{side}_shoulder_abduction")] = -0.5 * np.pi
    return q


def pelvis_bone_rotations(skeleton: Skeleton, pose: str) -> np.ndarray:
    """(J, 3, 3) R_pelvis_bone of every bone in a calibration pose."""
    return forward_kinematics(skeleton, np.eye(4), pose_angles(skeleton, pose)).R_world_joint


def pose_from_arm_swing(imus: dict[str, ImuStream], reference: str,
                        R_imuworld_hold: dict[str, np.ndarray],
                        walking_imu_s: tuple[float, float] | None) -> tuple[str | None, dict]:
    """"tpose" or "npose" from how far the arm IMUs turn away from their hold orientation
    (relative to the reference on the pelvis) while walking; None without arm IMUs or
    walking. Returns (pose, evidence: sensor -> angle deg)."""
    if walking_imu_s is None or reference not in imus:
        return None, {}
    arm = sorted((ARM_SEGMENTS.index(imu.segment), name) for name, imu in imus.items()
                 if imu.segment in ARM_SEGMENTS)
    if not arm:
        return None, {}
    ref = imus[reference]
    H_ref = R_imuworld_hold[reference]
    evidence = {}
    for _, name in arm:
        imu = imus[name]
        inside = (imu.t_s >= walking_imu_s[0]) & (imu.t_s <= walking_imu_s[1])
        if inside.sum() < 10:
            continue
        t = imu.t_s[inside]
        # the reference at the arm's sample times (nearest sample: both run at tens of Hz)
        k = np.clip(np.searchsorted(ref.t_s, t), 0, len(ref.t_s) - 1)
        R_ref = quat_wxyz_to_matrix(ref.quat_wxyz[k])
        W = chordal_mean(np.swapaxes(R_ref, 1, 2) @ quat_wxyz_to_matrix(imu.quat_wxyz[inside]))
        H = H_ref.T @ R_imuworld_hold[name]
        evidence[name] = float(np.rad2deg(angle_between(H, W)))
    if not evidence:
        return None, {}
    # the arm IMUs nearest the shoulders decide (forearms swing with the elbow)
    first = [evidence[name] for _, name in arm if name in evidence][:2]
    return ("tpose" if np.median(first) > ARM_SWING_T_POSE_DEG else "npose"), evidence


# --------------------------------------------------------------------------- mountings

_DIRECTIONS = {(0, 1): "forward", (0, -1): "back", (1, 1): "left", (1, -1): "right",
               (2, 1): "up", (2, -1): "down"}


def _axis_aligned() -> np.ndarray:
    """The 24 rotations whose columns are signed unit axes."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[list(perm), [0, 1, 2]] = signs
            if np.linalg.det(P) > 0:
                out.append(P)
    return np.array(out)


_AXIS_ALIGNED = _axis_aligned()


def describe_mounting(R_bone_sensor: np.ndarray) -> tuple[str, float]:
    """Where the sensor's axes point on its bone, e.g. ``"x up, y right, z forward"``, from
    the nearest axis-aligned mounting, and how far (deg) the mounting is from it."""
    angles = np.rad2deg(angle_between(_AXIS_ALIGNED, np.asarray(R_bone_sensor)[None]))
    P = _AXIS_ALIGNED[int(np.argmin(angles))]
    words = []
    for k, name in enumerate("xyz"):
        row = int(np.flatnonzero(P[:, k])[0])
        words.append(f"{name} {_DIRECTIONS[(row, int(P[row, k]))]}")
    return ", ".join(words), float(angles.min())
