"""Every residual's analytic Jacobians against central differences on the manifold, at
seeded random states."""

import numpy as np
import pytest
from factor_helpers import numeric_jacobians, random_state

from fgposer.body import Skeleton, forward_kinematics
from fgposer.camera import Camera
from fgposer.factors.contact import contact_residual
from fgposer.factors.floor import floor_residual
from fgposer.factors.imu_acceleration import imu_acceleration_residual, pelvis_acceleration_residual
from fgposer.factors.imu_orientation import orientation_residual
from fgposer.factors.joint_limits import rom_residual
from fgposer.factors.keypoints import keypoint_residual
from fgposer.factors.smoothness import smoothness_residual
from fgposer.factors.stationary_contact import stationary_residual
from fgposer.geometry import exp_so3

TOL = 1e-6
SEEDS = range(4)


@pytest.fixture(scope="module")
def skel():
    return Skeleton.from_height(1.75)


def points_of(skel, segments, offsets):
    return lambda T, q: forward_kinematics(skel, T, q).point_jacobians(segments, offsets)


@pytest.mark.parametrize("seed", SEEDS)
def test_orientation(skel, seed):
    rng = np.random.default_rng(seed)
    T, q = random_state(skel, rng)
    segments = rng.choice(skel.n_joints, 8, replace=False)
    R_meas = exp_so3(rng.normal(size=(8, 3)))  # anything: far from the model too
    _, J_root, J_q = orientation_residual(forward_kinematics(skel, T, q), segments, R_meas)
    fn = lambda T, q: orientation_residual(forward_kinematics(skel, T, q), segments, R_meas)[0]  # noqa: E731
    N_root, N_q = numeric_jacobians(fn, T, q)
    np.testing.assert_allclose(J_root, N_root, atol=TOL)
    np.testing.assert_allclose(J_q, N_q, atol=TOL)


def test_orientation_residual_is_the_frobenius_distance(skel):
    rng = np.random.default_rng(9)
    T, q = random_state(skel, rng)
    segments = np.arange(skel.n_joints)
    R_meas = exp_so3(rng.normal(size=(skel.n_joints, 3)))
    pose = forward_kinematics(skel, T, q)
    r, _, _ = orientation_residual(pose, segments, R_meas)
    frob = np.linalg.norm(R_meas - pose.R_world_joint, axis=(1, 2))
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), frob, rtol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_rom(skel, seed):
    rng = np.random.default_rng(seed)
    _, q = random_state(skel, rng)
    v, dv = rom_residual(q, skel.rom_rad)
    num = np.array([(rom_residual(q + d, skel.rom_rad)[0] - rom_residual(q - d, skel.rom_rad)[0])
                    / (2e-6) for d in np.eye(skel.n_dof) * 1e-6]).T
    np.testing.assert_allclose(np.diag(dv), num, atol=TOL)
    assert (v != 0).any() and (v == 0).any()


@pytest.mark.parametrize("seed", SEEDS)
def test_keypoints(skel, seed):
    rng = np.random.default_rng(seed)
    T, q = random_state(skel, rng)
    T[:3, 3] = [0.0, 0.0, 1.0]
    camera = Camera.look_at("c", 1280, 720, 900.0, [4.0, 1.0, 1.5], [0.0, 0.0, 1.0],
                            dist=[-0.1, 0.02, 1e-3, -1e-3, 0.0])
    segments, offsets = skel.keypoints("coco17")
    uv_meas = rng.uniform([0, 0], [1280, 720], (17, 2))
    pts = points_of(skel, segments, offsets)

    def fn(T, q):
        return keypoint_residual(pts(T, q), camera, uv_meas)

    _, J_root, J_q, in_front = fn(T, q)
    assert in_front.all()
    N_root, N_q = numeric_jacobians(lambda T, q: fn(T, q)[0], T, q)
    np.testing.assert_allclose(J_root, N_root, rtol=1e-6, atol=1e-4)  # px: scale ~1e3
    np.testing.assert_allclose(J_q, N_q, rtol=1e-6, atol=1e-4)


@pytest.mark.parametrize("seed", SEEDS)
def test_contact(skel, seed):
    rng = np.random.default_rng(seed)
    T, q = random_state(skel, rng)
    T[:3, 3] = [0.0, 0.0, 0.9]
    ankles = np.array([skel.joint_index("l_ankle"), skel.joint_index("r_ankle")])
    origin = np.array([4.0, 1.0, 1.8])
    dirs = rng.normal(size=(2, 3)) * 0.1 + [-1.0, 0.0, -0.4]
    pts = points_of(skel, ankles, np.zeros((2, 3)))

    def fn(T, q):
        return contact_residual(pts(T, q), origin, dirs, 0.02)

    _, J_root, J_q, valid = fn(T, q)
    assert valid.all()
    N_root, N_q = numeric_jacobians(lambda T, q: fn(T, q)[0], T, q)
    np.testing.assert_allclose(J_root, N_root, atol=TOL)
    np.testing.assert_allclose(J_q, N_q, atol=TOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_imu_acceleration(skel, seed):
    rng = np.random.default_rng(seed)
    states = [random_state(skel, rng) for _ in range(3)]
    segments = rng.choice(skel.n_joints, 6, replace=False)
    offsets = rng.normal(size=(6, 3)) * 0.05
    acc = rng.normal(size=(6, 3))
    pts = points_of(skel, segments, offsets)
    dt = 1.0 / 60.0
    _, jac = imu_acceleration_residual(*(pts(T, q) for T, q in states), acc, dt)
    for f in range(3):  # each frame's Jacobians, the others held fixed
        def fn(T, q, f=f):
            args = [pts(*s) for s in states]
            args[f] = pts(T, q)
            return imu_acceleration_residual(*args, acc, dt)[0]
        N_root, N_q = numeric_jacobians(fn, *states[f])
        np.testing.assert_allclose(jac[2 * f], N_root, rtol=1e-6, atol=1e-2)  # 1/dt^2 scale
        np.testing.assert_allclose(jac[2 * f + 1], N_q, rtol=1e-6, atol=1e-2)


@pytest.mark.parametrize("seed", SEEDS)
def test_pelvis_acceleration(skel, seed):
    """The root-only form against the general one's finite differences, and its value against
    the general residual at the same poses (the pelvis sensor moves rigidly with the root)."""
    rng = np.random.default_rng(seed)
    states = [random_state(skel, rng) for _ in range(3)]
    offset = rng.normal(size=3) * 0.08
    acc = rng.normal(size=3)
    dt = 1.0 / 60.0
    poses = [T for T, _ in states]
    r, jac = pelvis_acceleration_residual(*poses, offset, acc, dt)
    pts = points_of(skel, np.array([0]), offset[None])
    general, _ = imu_acceleration_residual(*(pts(T, q) for T, q in states), acc[None], dt)
    np.testing.assert_allclose(r, general[0], atol=1e-9)
    for f in range(3):
        def fn(T, q, f=f):
            args = list(poses)
            args[f] = T
            return pelvis_acceleration_residual(*args, offset, acc, dt)[0]
        N_root, N_q = numeric_jacobians(fn, *states[f])
        np.testing.assert_allclose(jac[f], N_root, rtol=1e-6, atol=1e-2)  # 1/dt^2 scale
        assert np.abs(N_q).max() == 0.0


@pytest.mark.parametrize("seed", SEEDS)
def test_stationary_and_floor(skel, seed):
    rng = np.random.default_rng(seed)
    states = [random_state(skel, rng) for _ in range(2)]
    segments, offsets = skel.sole_points("l")
    pts = points_of(skel, segments, offsets)
    _, jac = stationary_residual(*(pts(T, q) for T, q in states))
    for f in range(2):
        def fn(T, q, f=f):
            args = [pts(*s) for s in states]
            args[f] = pts(T, q)
            return stationary_residual(*args)[0]
        N_root, N_q = numeric_jacobians(fn, *states[f])
        np.testing.assert_allclose(jac[2 * f], N_root, atol=TOL)
        np.testing.assert_allclose(jac[2 * f + 1], N_q, atol=TOL)
    _, (J_root, J_q) = floor_residual(pts(*states[0]))
    N_root, N_q = numeric_jacobians(lambda T, q: floor_residual(pts(T, q))[0], *states[0])
    np.testing.assert_allclose(J_root, N_root, atol=TOL)
    np.testing.assert_allclose(J_q, N_q, atol=TOL)


def test_smoothness():
    rng = np.random.default_rng(0)
    qs = rng.normal(size=(3, 5))
    r, scales = smoothness_residual(*qs, 0.02)
    for f in range(3):
        d = np.zeros((3, 5))
        d[f, 2] = 1e-6
        num = (smoothness_residual(*(qs + d), 0.02)[0] - smoothness_residual(*(qs - d), 0.02)[0])
        np.testing.assert_allclose(num / 2e-6, scales[f] * np.eye(5)[2], atol=1e-4)
    np.testing.assert_allclose(r, (qs[2] - 2 * qs[1] + qs[0]) / 0.02**2)
