"""IMU acceleration over the window (beyond the paper): the accelerometers see the motion.

For sensor s on a bone: (p_s[t+1] - 2 p_s[t] + p_s[t-1]) / dt^2 = a_s[t], with p_s the
sensor's forward-kinematics position and a_s = R_world_sensor f_s + g the measured specific
force rotated to the world, gravity g = (0, 0, -9.81) m/s^2 added back. Residual (N, 3)
m/s^2, Cauchy per sensor. The pelvis sensor alone constrains depth between foot contacts;
on the pelvis the sensor moves rigidly with the root, p = t + R o, so its factor (``sensors =
"pelvis"``) is on three root poses only, without forward kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.factors import Q, X, Y
from fgposer.factors.frame import FrameCache, custom_factor
from fgposer.factors.imu_world_yaw import corrected_acceleration, uses_yaw
from fgposer.factors.robust import robust_rows
from fgposer.factors.term import FrameContext, Term, Tuned, one
from fgposer.geometry import hat

ACCELERATION_SENSORS = ("pelvis", "trunk", "all")


@dataclass(frozen=True)
class ImuAccelerationWeights:
    """Sensor position second difference = R_world_sensor f + g, Cauchy per sensor."""

    enabled: bool = True
    sigma_m_s2: float = 2.0
    cauchy_k: float = 2.0
    # which sensors' accelerations enter: "pelvis" (the root alone: a factor on three root
    # poses, no forward kinematics), "trunk" (pelvis and spine) or "all"
    sensors: str = "trunk"

    def __post_init__(self) -> None:
        if self.sensors not in ACCELERATION_SENSORS:
            raise ValueError(f"sensors: expected one of {', '.join(ACCELERATION_SENSORS)}, "
                             f"got {self.sensors!r}")


def imu_acceleration_residual(points_prev, points, points_next, acc_world_m_s2: np.ndarray,
                              dt_s: float):
    """Residuals (N, 3) m/s^2 and their Jacobians for the three frames.

    Args:
        points_*: (p (N, 3), p_D_root (N, 3, 6), p_D_q (N, 3, D)) sensor positions and their
            Jacobians at t-1, t, t+1.
        acc_world_m_s2: (N, 3) measured accelerations in the world, gravity removed.
    Returns:
        r (N, 3) and the list [r_D_root(t-1), r_D_q(t-1), r_D_root(t), r_D_q(t),
        r_D_root(t+1), r_D_q(t+1)].
    """
    inv = 1.0 / (dt_s * dt_s)
    r = (points_next[0] - 2.0 * points[0] + points_prev[0]) * inv - acc_world_m_s2
    if points[1] is None:  # an error evaluation: no Jacobians
        return r, None
    jac = []
    for pts, s in ((points_prev, inv), (points, -2.0 * inv), (points_next, inv)):
        jac += [s * pts[1], s * pts[2]]
    return r, jac


def pelvis_acceleration_residual(T_prev: np.ndarray, T: np.ndarray, T_next: np.ndarray,
                                 offset_m: np.ndarray, acc_world_m_s2: np.ndarray, dt_s: float):
    """Residual (3,) m/s^2 of a sensor fixed on the root, and its Jacobians (3, 6) for the
    three root poses (4, 4) in GTSAM's Pose3 tangent order (rotation, translation).

    p_k = t_k + R_k o, so dp_k = -R_k [o]x dw + R_k dv.
    """
    inv = 1.0 / (dt_s * dt_s)
    points = [pose[:3, 3] + pose[:3, :3] @ offset_m for pose in (T_prev, T, T_next)]
    r = (points[2] - 2.0 * points[1] + points[0]) * inv - acc_world_m_s2
    o_hat = hat(offset_m)
    jac = [s * np.concatenate([-pose[:3, :3] @ o_hat, pose[:3, :3]], axis=1)
           for pose, s in ((T_prev, inv), (T, -2.0 * inv), (T_next, inv))]
    return r, jac


def pelvis_acceleration_factor(t: int, offset_m: np.ndarray, acc_world_m_s2: np.ndarray,
                               dt_s: float, weights: ImuAccelerationWeights,
                               yaw: bool = False) -> gtsam.CustomFactor | None:
    """A factor on the root poses X(t-1), X(t), X(t+1) for the pelvis sensor at ``offset_m``
    on the root, its world acceleration (3,) at frame t (None when it is not finite).
    ``yaw``: also on Y(t), the acceleration turned by the correction of the IMU world's
    heading (``fgposer.factors.imu_world_yaw``)."""
    if not weights.enabled or weights.sigma_m_s2 <= 0:
        return None
    acc = np.asarray(acc_world_m_s2, dtype=float)
    if not np.isfinite(acc).all():
        return None
    offset = np.asarray(offset_m, dtype=float)
    inv_sigma = 1.0 / weights.sigma_m_s2
    keys = [X(t - 1), X(t), X(t + 1)] + ([Y(t)] if yaw else [])

    def evaluate(values: gtsam.Values, linearize: bool):
        poses = [values.atPose3(k).matrix() for k in keys[:3]]
        a, a_D_h = acc, None
        if yaw:
            a, a_D_h = corrected_acceleration(acc, float(values.atVector(Y(t))[0]))
        r, jac = pelvis_acceleration_residual(*poses, offset, a, dt_s)
        if linearize and yaw:
            jac = jac + [-a_D_h[:, None]]
        return robust_rows(r[None], [j[None] for j in jac] if linearize else None, inv_sigma,
                           weights.cauchy_k)

    return custom_factor(keys, [6, 6, 6] + ([1] if yaw else []), 3, evaluate,
                         "pelvis acceleration")


def imu_acceleration_factor(cache: FrameCache, t: int, segments: np.ndarray,
                            offsets: np.ndarray, acc_world_m_s2: np.ndarray, dt_s: float,
                            weights: ImuAccelerationWeights,
                            yaw: bool = False) -> gtsam.CustomFactor | None:
    """A factor on the frames t-1, t, t+1 for all sensors with a finite measurement.

    Args:
        segments: (N,) bones of the sensors; offsets: (N, 3) m sensor positions on them.
        acc_world_m_s2: (N, 3) R_world_sensor f + g at frame t.
        yaw: also on Y(t), as :func:`pelvis_acceleration_factor`.
    """
    if not weights.enabled or weights.sigma_m_s2 <= 0:
        return None
    acc = np.asarray(acc_world_m_s2, dtype=float)
    keep = np.isfinite(acc).all(axis=1)
    if not keep.any():
        return None
    segments, offsets, acc = np.asarray(segments)[keep], np.asarray(offsets)[keep], acc[keep]
    n = len(segments)
    inv_sigma = 1.0 / weights.sigma_m_s2
    D = cache.skeleton.n_dof
    name = "imu:" + ",".join(map(str, segments))
    keys = [X(t - 1), Q(t - 1), X(t), Q(t), X(t + 1), Q(t + 1)] + ([Y(t)] if yaw else [])
    for f in (t - 1, t, t + 1):
        cache.register(f, name, segments, offsets)

    def evaluate(values: gtsam.Values, linearize: bool):
        pts = [cache.points(values, f, name, segments, offsets, linearize)[1:]
               for f in (t - 1, t, t + 1)]
        a, a_D_h = acc, None
        if yaw:
            a, a_D_h = corrected_acceleration(acc, float(values.atVector(Y(t))[0]))
        r, jac = imu_acceleration_residual(*pts, a, dt_s)
        if jac is not None and yaw:
            jac = jac + [-a_D_h[:, :, None]]
        return robust_rows(r, jac, inv_sigma, weights.cauchy_k)

    return custom_factor(keys, [6, D] * 3 + ([1] if yaw else []), 3 * n, evaluate,
                         "imu acceleration")


# sensors whose acceleration enters the window: on the trunk the assumed mid-bone position is
# close to the sensor's; on a limb a few cm off the axis adds omega^2 r + alpha x r, several
# m/s^2 in a swing
TRUNK_SEGMENTS = ("pelvis", "spine1", "spine2", "spine3")


def _build(ctx: FrameContext) -> list:
    if not (ctx.temporal and ctx.reaches(2) and ctx.method.lag >= 2):
        return []
    meas, W = ctx.meas, ctx.weights.imu_acceleration
    if W.sensors == "pelvis":
        on_root = np.flatnonzero(np.asarray(meas.imu_segments) == 0)
        if not len(on_root):
            return []
        s = on_root[0]
        return one(pelvis_acceleration_factor(ctx.f - 1, meas.imu_offsets[s],
                                              meas.acc_world[ctx.f - 1][s], ctx.dt_s, W,
                                              uses_yaw(ctx)))
    use = np.ones(len(meas.imu_segments), dtype=bool)
    if W.sensors == "trunk":
        use = np.array([name in TRUNK_SEGMENTS for name in meas.segment_names], dtype=bool)
    if not use.any():
        return []
    return one(imu_acceleration_factor(ctx.cache, ctx.f - 1, meas.imu_segments[use],
                                       meas.imu_offsets[use], meas.acc_world[ctx.f - 1][use],
                                       ctx.dt_s, W, uses_yaw(ctx)))


TERM = Term("imu_acceleration", ImuAccelerationWeights, _build,
            "the window's sensor accelerations against their positions' second differences",
            tuned=(Tuned("sigma_m_s2", 0.5, 8.0, window=True),))
