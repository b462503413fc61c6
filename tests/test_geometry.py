"""SO(3) helpers: round trips, Jacobians against numerical derivatives, validators."""

import numpy as np
import pytest

from fgposer.geometry import (
    check_quat_wxyz,
    check_rotation_matrix,
    check_shape,
    euler_to_matrix,
    exp_so3,
    hat,
    left_jacobian_so3,
    log_so3,
    matrix_to_euler,
    matrix_to_quat_wxyz,
    quat_wxyz_multiply,
    quat_wxyz_to_matrix,
    right_jacobian_inverse_so3,
    right_jacobian_so3,
    vee,
)

STEP = 1e-6


def random_rotvecs(rng, n, max_angle=np.pi - 1e-3):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0, max_angle, (n, 1))


def test_hat_vee():
    rng = np.random.default_rng(0)
    w, v = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose(hat(w) @ v[..., None], np.cross(w, v)[..., None], atol=1e-15)
    np.testing.assert_allclose(vee(hat(w)), w)


def test_exp_is_a_rotation_and_log_inverts_it():
    rng = np.random.default_rng(1)
    w = np.concatenate([random_rotvecs(rng, 500), rng.normal(size=(50, 3)) * 1e-9,
                        random_rotvecs(rng, 50, np.pi - 1e-7)])
    R = exp_so3(w)
    check_rotation_matrix(R)
    np.testing.assert_allclose(log_so3(R), w, atol=1e-7)
    np.testing.assert_allclose(exp_so3(np.zeros(3)), np.eye(3))


def test_log_at_pi_is_a_half_turn():
    for axis in np.eye(3):
        R = exp_so3(np.pi * axis)
        w = log_so3(R)
        assert np.linalg.norm(w) == pytest.approx(np.pi)
        np.testing.assert_allclose(exp_so3(w), R, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_right_jacobian_matches_numerical(seed):
    rng = np.random.default_rng(seed)
    for w in random_rotvecs(rng, 20, 3.0):
        Jr = right_jacobian_so3(w)
        num = np.empty((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = STEP
            # Exp(w)^T Exp(w + d) = Exp(Jr d)
            plus = log_so3(exp_so3(w).T @ exp_so3(w + d))
            minus = log_so3(exp_so3(w).T @ exp_so3(w - d))
            num[:, k] = (plus - minus) / (2 * STEP)
        np.testing.assert_allclose(Jr, num, atol=1e-8)
        np.testing.assert_allclose(right_jacobian_inverse_so3(w) @ Jr, np.eye(3), atol=1e-10)
        np.testing.assert_allclose(left_jacobian_so3(w), exp_so3(w) @ Jr, atol=1e-12)


def test_jacobians_near_zero_use_their_series():
    w = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(right_jacobian_so3(w), np.eye(3) - 0.5 * hat(w), atol=1e-15)
    np.testing.assert_allclose(right_jacobian_inverse_so3(w), np.eye(3) + 0.5 * hat(w),
                               atol=1e-15)


def test_quaternion_round_trip_and_sign():
    rng = np.random.default_rng(2)
    R = exp_so3(random_rotvecs(rng, 1000, np.pi))
    q = matrix_to_quat_wxyz(R)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(quat_wxyz_to_matrix(-q), R, atol=1e-12)  # q and -q agree


def test_quaternion_convention_is_wxyz():
    half = np.sqrt(0.5)
    R = quat_wxyz_to_matrix([half, 0.0, 0.0, half])  # +90 deg about z
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_quaternion_product_matches_matrix_product():
    rng = np.random.default_rng(3)
    a, b = (matrix_to_quat_wxyz(exp_so3(random_rotvecs(rng, 50))) for _ in range(2))
    np.testing.assert_allclose(quat_wxyz_to_matrix(quat_wxyz_multiply(a, b)),
                               quat_wxyz_to_matrix(a) @ quat_wxyz_to_matrix(b), atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "ZYX", "ZXY", "YXZ", "XZY", "YZX"])
def test_euler_round_trip(order):
    rng = np.random.default_rng(4)
    angles = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], (200, 3))
    R = euler_to_matrix(angles, order)
    np.testing.assert_allclose(matrix_to_euler(R, order), angles, atol=1e-10)


def test_euler_is_intrinsic():
    a = np.array([0.3, -0.7, 1.1])
    Rx, Ry, Rz = (exp_so3(angle * axis) for angle, axis in zip(a, np.eye(3), strict=True))
    np.testing.assert_allclose(euler_to_matrix(a, "XYZ"), Rx @ Ry @ Rz, atol=1e-15)


def test_euler_gimbal_lock_still_reconstructs():
    R = euler_to_matrix([0.4, np.pi / 2, 0.3], "XYZ")
    np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(R, "XYZ"), "XYZ"), R, atol=1e-9)


@pytest.mark.parametrize(
    ("quat", "match"),
    [
        ([0.0, 0.0, 0.0, 0.0], "zero quaternion"),
        ([1.0, 0.1, 0.0, 0.0], "expected unit quaternions, norm is 1.004988"),
        ([np.nan, 0.0, 0.0, 1.0], "expected finite numbers"),
        ([1.0, 0.0, 0.0], r"expected shape \(\.\.\., 4\)"),
    ],
)
def test_quaternion_validator(quat, match):
    with pytest.raises(ValueError, match=match):
        check_quat_wxyz(np.array(quat), "imu.quat_wxyz")


def test_validators_name_the_field():
    with pytest.raises(ValueError, match=r"^acc: expected shape \(N, 3\), got \(4, 2\)"):
        check_shape(np.zeros((4, 2)), (None, 3), "acc")
    with pytest.raises(ValueError, match="R_cam_world: expected a rotation matrix"):
        check_rotation_matrix(np.diag([1.0, 1.0, -1.0]), "R_cam_world")
    with pytest.raises(ValueError, match=r"quat_wxyz: expected unit quaternions.*index \(1,\)"):
        check_quat_wxyz(np.array([[1.0, 0, 0, 0], [2.0, 0, 0, 0]]))
