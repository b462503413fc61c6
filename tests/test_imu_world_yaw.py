"""The window's correction of the IMU world's heading (fgposer.factors.imu_world_yaw): the
corrected measurements are the true calibration's at the true correction, and the factors'
Jacobians in Y(t) agree with central differences."""

import gtsam
import numpy as np
import pytest
from factor_helpers import random_state

from fgposer.body import Skeleton
from fgposer.estimator.poses import pelvis_bone_rotations
from fgposer.factors import Q, X, Y
from fgposer.factors.frame import FrameCache
from fgposer.factors.imu_acceleration import (
    ImuAccelerationWeights,
    imu_acceleration_factor,
    pelvis_acceleration_factor,
)
from fgposer.factors.imu_orientation import OrientationWeights, orientation_factor
from fgposer.factors.imu_world_yaw import corrected_acceleration, corrected_orientations
from fgposer.geometry import exp_so3, rotation_z

STEP = 1e-6
SEEDS = range(3)


@pytest.fixture(scope="module")
def skel():
    return Skeleton.from_height(1.75)


def hold_of(skel, segments, psi0):
    """The bones' hold orientations, Rz(psi0) R_pelvis_bone of the T-pose and N-pose."""
    return {pose: rotation_z(psi0) @ pelvis_bone_rotations(skel, pose)[segments]
            for pose in ("tpose", "npose")}


@pytest.mark.parametrize("pose", ["tpose", "npose"])
def test_the_true_calibration_is_the_corrected_one(skel, pose):
    """A calibration whose IMU world is turned by delta, its mountings refitted to the same
    hold (as calibrate_mountings does), reads every bone as Rz(-delta) R Rhold^T Rz(delta)
    Rhold and every acceleration as Rz(-delta) a: corrected by h = delta it is the truth; the
    hold itself is read right whatever h, and h = 0 changes nothing."""
    rng = np.random.default_rng(5)
    segments = rng.choice(skel.n_joints, 6, replace=False)
    R_hold = hold_of(skel, segments, 0.7)[pose]
    R_imuworld_sensor_hold = exp_so3(rng.normal(size=(6, 3)))
    delta = np.deg2rad(10.0)
    R_wi_true = rotation_z(0.3)
    R_wi = rotation_z(-delta) @ R_wi_true
    # mountings that put each bone at its hold orientation under either heading
    R_bs_true = np.swapaxes(R_hold, -1, -2) @ R_wi_true @ R_imuworld_sensor_hold
    R_bs = np.swapaxes(R_hold, -1, -2) @ R_wi @ R_imuworld_sensor_hold
    R_is = exp_so3(rng.normal(size=(6, 3)))  # the sensors later, in the IMU world
    truth = R_wi_true @ R_is @ np.swapaxes(R_bs_true, -1, -2)
    measured = R_wi @ R_is @ np.swapaxes(R_bs, -1, -2)
    assert np.abs(measured - truth).max() > 0.05  # the heading error shows
    np.testing.assert_allclose(corrected_orientations(measured, R_hold, delta)[0], truth,
                               atol=1e-12)
    np.testing.assert_allclose(corrected_orientations(measured, R_hold, 0.0)[0], measured,
                               atol=1e-15)
    np.testing.assert_allclose(corrected_orientations(R_hold, R_hold, 0.4)[0], R_hold,
                               atol=1e-12)
    f = rng.normal(size=(6, 3))  # specific force in the sensors' frames, gravity alike
    acc_true, acc = ((R @ R_is @ f[..., None])[..., 0] for R in (R_wi_true, R_wi))
    np.testing.assert_allclose(corrected_acceleration(acc, delta)[0], acc_true, atol=1e-12)


def yaw_jacobian_check(factor, values, t, rtol=1e-5, atol=1e-6):
    """The factor's linearised Jacobian block of Y(t) against central differences of its
    whitened error (the factors are built with a Cauchy k so large that they are least
    squares: the error's rows are then the linearised rows)."""
    A, _ = factor.linearize(values).jacobian()
    col = sum(_dim(values, k) for k in factor.keys()[:-1])
    assert factor.keys()[-1] == Y(t)
    h = values.atVector(Y(t))
    rows = []
    for s in (STEP, -STEP):
        v = gtsam.Values(values)
        v.update(Y(t), h + s)
        rows.append(factor.whitenedError(v))
    numeric = (rows[0] - rows[1]) / (2 * STEP)
    np.testing.assert_allclose(A[:, col], numeric, rtol=rtol, atol=atol)
    assert np.abs(numeric).max() > 1e-3  # the heading does move the residual


def _dim(values, key):
    try:
        values.atPose3(key)
        return 6
    except RuntimeError:
        return len(values.atVector(key))


def state_values(skel, rng, frames, h):
    values = gtsam.Values()
    for t in frames:
        T, q = random_state(skel, rng)
        values.insert(X(t), gtsam.Pose3(T))
        values.insert(Q(t), q)
    values.insert(Y(frames[len(frames) // 2]), np.array([h]))
    return values


@pytest.mark.parametrize("seed", SEEDS)
def test_orientation_yaw_jacobian(skel, seed):
    rng = np.random.default_rng(seed)
    segments = rng.choice(skel.n_joints, 8, replace=False)
    R_hold = hold_of(skel, segments, rng.uniform(-3, 3))["tpose"]
    R_meas = exp_so3(rng.normal(size=(8, 3)))
    values = state_values(skel, rng, [4], rng.uniform(-0.3, 0.3))
    factor = orientation_factor(FrameCache(skel), 4, segments, R_meas,
                                OrientationWeights(lam=10.0), R_hold)
    assert list(factor.keys()) == [X(4), Q(4), Y(4)]
    yaw_jacobian_check(factor, values, 4)


@pytest.mark.parametrize("seed", SEEDS)
def test_acceleration_yaw_jacobians(skel, seed):
    rng = np.random.default_rng(seed)
    values = state_values(skel, rng, [2, 3, 4], rng.uniform(-0.3, 0.3))
    W = ImuAccelerationWeights(sigma_m_s2=2.0, cauchy_k=1e9)
    acc = rng.normal(size=3) * 3.0
    pelvis = pelvis_acceleration_factor(3, rng.normal(size=3) * 0.08, acc, 1 / 60, W, yaw=True)
    yaw_jacobian_check(pelvis, values, 3)
    segments = np.array([0, 1, 2])
    trunk = imu_acceleration_factor(FrameCache(skel), 3, segments, rng.normal(size=(3, 3)) * 0.05,
                                    rng.normal(size=(3, 3)) * 3.0, 1 / 60, W, yaw=True)
    yaw_jacobian_check(trunk, values, 3)

