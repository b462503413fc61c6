"""The IMU world's heading, estimated in the window (beyond the paper).

The calibration fixes R_world_imuworld, a rotation about z, from the reference sensor on the
pelvis (or the camera, or walking): a pelvis strap turned by a few degrees leaves it that many
degrees off (docs/design.md §4; docs/estimator.md, "The IMU world's heading in the window").
Per frame that costs little: the camera places the root in every frame. The window, though,
chains the frames by the pelvis accelerometer and the planted feet, and both read the motion
in the IMU world's heading: with it 10.6 deg off, on the bench's circle walk (seed 1) the
window's path came out turned (3 deg) and stretched (6 %) against the truth, 17.1 cm against
per-frame's 8.9 cm.

So the window carries a variable Y(t) (1-D, rad): the correction h of that heading, a slow
random walk from frame to frame, seeded at 0 with the sigma of the calibration's heading.
With h the calibration is redone as it was done, only with R_world_imuworld turned by
Rz(h): the mountings still put each bone at its hold orientation R_hold = Rz(psi0)
R_pelvis_bone (what the camera saw), so

    R_meas(h) = Rz(h) R_meas R_hold^T Rz(-h) R_hold,      a(h) = Rz(h) a

for every bone orientation R_meas = R_world_imuworld R_imuworld_sensor R_bone_sensor^T and
world acceleration a (gravity is along z, so removing it commutes with Rz(h)). At h = 0 both
are the calibration's own. The true calibration is one of this family when the hold pose is
right, so the camera, which sees where the feet and the root go, fixes h over the walk.
"""

from __future__ import annotations

import numpy as np

from fgposer.geometry import rotation_z

E_Z = np.array([0.0, 0.0, 1.0])


def corrected_orientations(R_meas: np.ndarray, R_hold: np.ndarray, h: float):
    """Bone orientations (N, 3, 3) with the IMU world's heading turned by ``h`` rad, and
    u (N, 3): d/dh R_meas(h) = R_meas(h) [u]x (a right perturbation, bone frame).

    Args:
        R_meas: (N, 3, 3) the calibration's measured bone orientations (h = 0).
        R_hold: (N, 3, 3) the same bones' world orientations in the hold.
    """
    Rz = rotation_z(h)
    C = np.swapaxes(R_hold, -1, -2) @ Rz.T @ R_hold  # R_hold^T Rz(-h) R_hold
    A = Rz @ R_meas @ C
    # dA/dh = [e_z]x A - A R_hold^T [e_z]x R_hold = A ([A^T e_z]x - [R_hold^T e_z]x)
    u = np.swapaxes(A, -1, -2) @ E_Z - np.swapaxes(R_hold, -1, -2) @ E_Z
    return A, u


def corrected_acceleration(acc_world: np.ndarray, h: float):
    """World accelerations (..., 3) with the IMU world's heading turned by ``h`` rad, and
    their derivative d/dh (..., 3) = e_z x a(h)."""
    a = np.asarray(acc_world, dtype=float) @ rotation_z(h).T
    return a, np.stack([-a[..., 1], a[..., 0], np.zeros_like(a[..., 0])], axis=-1)


def uses_yaw(ctx) -> bool:
    """Whether frame ``ctx.f``'s IMU factors take the heading correction Y(f): the window,
    with the method's ``imu_world_yaw_sigma_deg`` above 0 and the hold's bone orientations
    known (``Measurements.R_world_bone_hold``; None or absent: no correction)."""
    return bool(ctx.temporal and ctx.method.imu_world_yaw_sigma_deg > 0
                and getattr(ctx.meas, "R_world_bone_hold", None) is not None)
