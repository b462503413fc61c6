"""E_O, the paper's Eq. 3: each IMU's bone orientation against the model's.

Residual per IMU i: the chordal vector r_i = 2 sqrt(2) v_i with (w_i, v_i) the unit
quaternion (w >= 0) of R_meas_i^T R_i(X, Q), so that |r_i|^2 = |R_meas_i - R_i|_F^2 =
4 (1 - cos theta) exactly: the paper's Frobenius cost, pointing along the error's axis.
Weighted lambda |r|^2, i.e. sigma = 1 / sqrt(2 lambda).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.body import Pose
from fgposer.factors import Q, X, Y
from fgposer.factors.frame import FrameCache, custom_factor, root_and_q
from fgposer.factors.imu_world_yaw import corrected_orientations, uses_yaw
from fgposer.factors.term import FrameContext, Term, one
from fgposer.flags import Flag
from fgposer.geometry import hat, matrix_to_quat_wxyz


@dataclass(frozen=True)
class OrientationWeights:
    """E_O (Eq. 3): lambda * sum_i |R_meas_i - R_i|_F^2 (no robust loss, as in the paper)."""

    enabled: bool = True
    lam: float = 1.0


def _half_angle_vector(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit quaternions (w >= 0) of rotations M (N, 3, 3): scalar w (N,) and vector v (N, 3).

    Closed form from the trace where the angle is below about 175 deg; Shepperd's method
    (fgposer.geometry) for the rest.
    """
    tr = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    w = 0.5 * np.sqrt(np.maximum(1.0 + tr, 0.0))
    safe = w > 0.05
    inv = 0.25 / np.where(safe, w, 1.0)
    v = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0],
                  M[:, 1, 0] - M[:, 0, 1]], axis=-1) * inv[:, None]
    if not safe.all():
        q = matrix_to_quat_wxyz(M[~safe])
        w = w.copy()
        w[~safe], v[~safe] = q[:, 0], q[:, 1:]
    return w, v


def orientation_residual(pose: Pose, segments: np.ndarray, R_world_bone_meas: np.ndarray,
                         jacobians: bool = True):
    """Chordal orientation residuals of the bones ``segments`` (N,) against measured world
    orientations (N, 3, 3).

    With (w, v) the unit quaternion (w >= 0) of M = R_meas^T R, the residual is
    r = 2 sqrt(2) v: |r| = 2 sqrt(2) sin(theta / 2) = |R_meas - R|_F, along M's axis. A right
    perturbation R Exp(d) turns (w, v) by (1, d / 2), so dr/dd = sqrt(2) (w I + [v]x).

    Returns r (N, 3) (dimensionless), r_D_root (N, 3, 6) and r_D_q (N, 3, D) (None without
    ``jacobians``).
    """
    if not jacobians:
        R = pose.R_world_joint[segments]
        _, v = _half_angle_vector(np.swapaxes(R_world_bone_meas, -1, -2) @ R)
        return 2.0 * np.sqrt(2.0) * v, None, None
    R, theta_D_root, theta_D_q = pose.rotation_jacobians(segments)
    w, v = _half_angle_vector(np.swapaxes(R_world_bone_meas, -1, -2) @ R)
    r_D_theta = np.sqrt(2.0) * (w[:, None, None] * np.eye(3) + hat(v))
    return 2.0 * np.sqrt(2.0) * v, r_D_theta @ theta_D_root, r_D_theta @ theta_D_q


def orientation_residual_yaw(pose: Pose, segments: np.ndarray, R_world_bone_meas: np.ndarray,
                             R_world_bone_hold: np.ndarray, h: float, jacobians: bool = True):
    """:func:`orientation_residual` against the measurements with the IMU world's heading
    turned by ``h`` rad (``imu_world_yaw.corrected_orientations``), and r_D_h (N, 3, 1).

    With R_meas(h + e) = R_meas(h) Exp(u e), M = R_meas^T R turns to Exp(-u e) M =
    M Exp(-M^T u e), so dr/dh = sqrt(2) (w I + [v]x) (-M^T u).
    """
    A, u = corrected_orientations(R_world_bone_meas, R_world_bone_hold, h)
    if not jacobians:
        r, _, _ = orientation_residual(pose, segments, A, False)
        return r, None, None, None
    r, r_D_root, r_D_q = orientation_residual(pose, segments, A, True)
    M = np.swapaxes(A, -1, -2) @ pose.R_world_joint[segments]
    w, v = _half_angle_vector(M)
    r_D_theta = np.sqrt(2.0) * (w[:, None, None] * np.eye(3) + hat(v))
    r_D_h = r_D_theta @ -(np.swapaxes(M, -1, -2) @ u[..., None])
    return r, r_D_root, r_D_q, r_D_h


def orientation_factor(cache: FrameCache, t: int, segments: np.ndarray,
                       R_world_bone_meas: np.ndarray, weights: OrientationWeights,
                       R_world_bone_hold: np.ndarray | None = None
                       ) -> gtsam.CustomFactor | None:
    """One factor for all IMUs of frame t; None if there is nothing to constrain.

    Args:
        segments: (N,) joint indices of the bones carrying IMUs.
        R_world_bone_meas: (N, 3, 3) their measured world orientations (the IMU orientation
            after calibration: R_world_imuworld R_imuworld_sensor R_bone_sensor^T).
        R_world_bone_hold: (N, 3, 3) the bones' orientations in the hold: given, the factor
            is also on Y(t), the correction of the IMU world's heading
            (``fgposer.factors.imu_world_yaw``).
    """
    segments = np.asarray(segments, dtype=int)
    R_meas = np.asarray(R_world_bone_meas, dtype=float)
    keep = np.isfinite(R_meas).all(axis=(1, 2))
    segments, R_meas = segments[keep], R_meas[keep]
    if not weights.enabled or weights.lam <= 0 or len(segments) == 0:
        return None
    whiten = np.sqrt(2.0 * weights.lam)  # lambda |r|^2 = 0.5 |whiten r|^2
    D = cache.skeleton.n_dof
    if R_world_bone_hold is not None:
        R_hold = np.asarray(R_world_bone_hold, dtype=float)[keep]

        def evaluate_yaw(values: gtsam.Values, linearize: bool):
            pose = cache.pose(values, t)
            h = float(values.atVector(Y(t))[0])
            r, r_D_root, r_D_q, r_D_h = orientation_residual_yaw(pose, segments, R_meas,
                                                                 R_hold, h, linearize)
            if not linearize:
                return whiten * r.ravel(), None
            J = root_and_q(whiten * r_D_root, whiten * r_D_q)
            return whiten * r.ravel(), J + [whiten * r_D_h.reshape(-1, 1)]

        return custom_factor([X(t), Q(t), Y(t)], [6, D, 1], 3 * len(segments), evaluate_yaw,
                             "imu orientation")

    def evaluate(values: gtsam.Values, linearize: bool):
        pose = cache.pose(values, t)
        r, r_D_root, r_D_q = orientation_residual(pose, segments, R_meas, linearize)
        J = root_and_q(whiten * r_D_root, whiten * r_D_q) if linearize else None
        return whiten * r.ravel(), J

    return custom_factor([X(t), Q(t)], [6, D], 3 * len(segments), evaluate, "imu orientation")


def _build(ctx: FrameContext) -> list:
    if not np.isfinite(ctx.meas.R_world_bone[ctx.f]).all():
        ctx.flags |= Flag.SENSOR_MISSING
    hold = ctx.meas.R_world_bone_hold if uses_yaw(ctx) else None
    return one(orientation_factor(ctx.cache, ctx.f, ctx.meas.imu_segments,
                                  ctx.meas.R_world_bone[ctx.f], ctx.weights.orientation, hold))


TERM = Term("orientation", OrientationWeights, _build,
            "E_O: each IMU's bone orientation (the paper's Eq. 3)")
