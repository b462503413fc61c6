"""SO(3) helpers: round trips, Jacobians against numerical derivatives, validators, and all of
it against scipy.spatial.transform."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from fgposer.geometry import (
    angle_between,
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
    rotation_z,
    slerp_so3,
    slerp_wxyz,
    vee,
    yaw_of,
)
from fgposer.io.imu_files import euler_deg_to_quaternions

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


# ------------------------------------------------------------------ against scipy.spatial.transform


# scipy's quaternions are (x, y, z, w) (``scalar_first`` needs scipy >= 1.14; this works with
# any scipy the project allows)
def from_wxyz(q):
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def as_wxyz(rotations):
    return rotations.as_quat()[..., [3, 0, 1, 2]]


def random_scipy_rotations(rng, n):
    return from_wxyz(rng.normal(size=(n, 4)))


def test_quaternions_match_scipy():
    rng = np.random.default_rng(10)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R_scipy = from_wxyz(q).as_matrix()
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), R_scipy, atol=1e-14)
    q_back = matrix_to_quat_wxyz(R_scipy)
    q_scipy = as_wxyz(Rotation.from_matrix(R_scipy))
    np.testing.assert_allclose(q_back, q_scipy * np.sign(q_scipy[:, :1]), atol=1e-14)  # w >= 0
    # batched shapes and the product agree as well
    np.testing.assert_allclose(quat_wxyz_to_matrix(q.reshape(5, 100, 4)),
                               R_scipy.reshape(5, 100, 3, 3), atol=1e-14)
    a, b = q[:250], q[250:]
    ab = from_wxyz(a) * from_wxyz(b)
    np.testing.assert_allclose(quat_wxyz_to_matrix(quat_wxyz_multiply(a, b)), ab.as_matrix(),
                               atol=1e-14)


def test_exp_and_log_match_scipy():
    rng = np.random.default_rng(11)
    w = np.concatenate([random_rotvecs(rng, 300, np.pi - 1e-6),
                        random_rotvecs(rng, 50, 1e-6),  # near the identity
                        random_rotvecs(rng, 50, 1e-12)])
    np.testing.assert_allclose(exp_so3(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    R = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(log_so3(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-9,
                               rtol=1e-9)
    np.testing.assert_array_equal(exp_so3(np.zeros(3)), np.eye(3))  # exactly I
    assert exp_so3(np.zeros((0, 3))).shape == (0, 3, 3)
    assert exp_so3(rng.normal(size=(2, 3, 3))).shape == (2, 3, 3, 3)


def test_log_near_pi_matches_scipy_up_to_the_sign():
    rng = np.random.default_rng(12)
    axis = rng.normal(size=(200, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.pi - np.concatenate([np.zeros(50), 10.0 ** rng.uniform(-12, -3, 150)])
    R = Rotation.from_rotvec(axis * angle[:, None]).as_matrix()
    ours, theirs = log_so3(R), Rotation.from_matrix(R).as_rotvec()
    # at exactly pi, w and -w are the same rotation; elsewhere the two agree
    same = np.minimum(np.linalg.norm(ours - theirs, axis=1), np.linalg.norm(ours + theirs, axis=1))
    assert same.max() < 1e-7
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), angle, atol=1e-7)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZXZ", "YXY"])
def test_euler_matches_scipy_intrinsic(order):
    """BVH CHANNELS: intrinsic rotations about the moving axes, scipy's upper-case orders."""
    rng = np.random.default_rng(13)
    angles = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], (300, 3))
    if order[0] == order[2]:
        angles[:, 1] += 1.6  # a proper Euler order: the middle angle in (0, pi)
    R_scipy = Rotation.from_euler(order, angles).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(angles, order), R_scipy, atol=1e-14)
    if order[0] != order[2]:
        np.testing.assert_allclose(matrix_to_euler(R_scipy, order),
                                   Rotation.from_matrix(R_scipy).as_euler(order), atol=1e-10)


def test_roll_pitch_yaw_matches_scipy_extrinsic_xyz():
    """Xsens / DOT Euler angles: R = Rz(yaw) Ry(pitch) Rx(roll), scipy's extrinsic 'xyz'."""
    rng = np.random.default_rng(14)
    roll_pitch_yaw = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], (100, 3))
    np.testing.assert_allclose(euler_to_matrix(roll_pitch_yaw[:, ::-1], "ZYX"),
                               Rotation.from_euler("xyz", roll_pitch_yaw).as_matrix(),
                               atol=1e-14)
    q = euler_deg_to_quaternions(np.rad2deg(roll_pitch_yaw))
    np.testing.assert_allclose(quat_wxyz_to_matrix(q),
                               Rotation.from_euler("xyz", roll_pitch_yaw).as_matrix(), atol=1e-12)


def test_rotation_z_and_yaw_match_scipy():
    psi = np.linspace(-np.pi + 1e-3, np.pi - 1e-3, 41)
    Rz = Rotation.from_euler("z", psi[:, None]).as_matrix()
    np.testing.assert_allclose(rotation_z(psi), Rz, atol=1e-15)
    np.testing.assert_allclose(yaw_of(Rz), psi, atol=1e-14)
    np.testing.assert_array_equal(rotation_z(0.0), np.eye(3))


def test_slerp_matches_scipy():
    rng = np.random.default_rng(15)
    n = 400
    w0 = random_rotvecs(rng, n, np.pi)
    # the step from q0 to q1: ordinary, tiny (linear weights below 1e-6 rad) and almost 180 deg
    step = np.concatenate([random_rotvecs(rng, 200, 3.0), random_rotvecs(rng, 100, 1e-7),
                           random_rotvecs(rng, 100, 1e-5)])
    step[-20:] *= (np.pi - 1e-6) / np.linalg.norm(step[-20:], axis=1, keepdims=True)
    R0 = Rotation.from_rotvec(w0)
    R1 = R0 * Rotation.from_rotvec(step)
    u = rng.uniform(0.0, 1.0, n)
    expected = (R0 * Rotation.from_rotvec(u[:, None] * step)).as_matrix()
    for k in range(0, n, 40):  # scipy's own Slerp, between two key times
        key = Rotation.concatenate([R0[k], R1[k]])
        np.testing.assert_allclose(Slerp([0.0, 1.0], key)(u[k]).as_matrix(), expected[k],
                                   atol=1e-12)
    q0, q1 = as_wxyz(R0), as_wxyz(R1)
    q1[::2] *= -1.0  # either sign of q1: the shortest arc all the same
    np.testing.assert_allclose(quat_wxyz_to_matrix(slerp_wxyz(q0, q1, u)), expected, atol=1e-12)
    R_ours = slerp_so3(R0.as_matrix(), R1.as_matrix(), u)
    np.testing.assert_allclose(R_ours, expected, atol=1e-9)  # Log near 180 deg: 1e-10
    # the ends are the key rotations
    np.testing.assert_allclose(quat_wxyz_to_matrix(slerp_wxyz(q0, q1, 1.0)), R1.as_matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(slerp_so3(R0.as_matrix(), R1.as_matrix(), np.zeros(n)),
                               R0.as_matrix(), atol=1e-15)


def test_slerp_takes_the_shortest_arc():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = -np.array([np.cos(0.2), np.sin(0.2), 0, 0])  # 0.4 rad about x, stored with w < 0
    np.testing.assert_allclose(slerp_wxyz(q0, q1, 0.5),
                               [np.cos(0.1), np.sin(0.1), 0, 0], atol=1e-12)


def test_angle_between_matches_scipy():
    rng = np.random.default_rng(16)
    A, B = random_scipy_rotations(rng, 500), random_scipy_rotations(rng, 500)
    np.testing.assert_allclose(angle_between(A.as_matrix(), B.as_matrix()),
                               (A.inv() * B).magnitude(), atol=1e-12)
    # batched, and symmetric in A and B
    Am, Bm = A.as_matrix().reshape(20, 25, 3, 3), B.as_matrix().reshape(20, 25, 3, 3)
    np.testing.assert_allclose(angle_between(Am, Bm), angle_between(Bm, Am), atol=1e-15)


@pytest.mark.parametrize("angle", [0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3, 1.0, 3.0,
                                   np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-9, np.pi - 1e-12, np.pi])
def test_angle_between_is_accurate_near_0_and_180_deg(angle):
    """atan2 of the sine (skew part) and cosine (trace): full precision at both ends, where
    arccos of the trace is off by up to 1e-8 rad."""
    rng = np.random.default_rng(17)
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    A = random_scipy_rotations(rng, 50)
    B = A * Rotation.from_rotvec(angle * axis)
    got = angle_between(A.as_matrix(), B.as_matrix())
    np.testing.assert_allclose(got, angle, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(got, (A.inv() * B).magnitude(), rtol=1e-9, atol=1e-15)
    assert (got >= 0.0).all() and (got <= np.pi).all()
