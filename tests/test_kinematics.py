"""Forward kinematics: T-pose geometry and every Jacobian against central differences."""

import gtsam
import numpy as np
import pytest

from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
from fgposer.body.kinematics import lowest_point
from fgposer.geometry import exp_so3, log_so3

STEP = 1e-6
TOL = 1e-6


@pytest.fixture(scope="module")
def skel() -> Skeleton:
    return Skeleton.from_height(1.75)


def random_state(skel: Skeleton, rng: np.random.Generator):
    """A random root pose and joint angles spread over (and a little past) the ROM."""
    lo, hi = skel.rom_rad[:, 0], skel.rom_rad[:, 1]
    q = rng.uniform(lo - 0.1, hi + 0.1)
    R = exp_so3(rng.normal(size=3))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = rng.normal(size=3) + [0, 0, 1]
    return T, q


def retract_root(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T · Exp(xi) with GTSAM's own Pose3 exponential map (xi = [omega, v])."""
    return gtsam.Pose3(T).compose(gtsam.Pose3.Expmap(xi)).matrix()


def all_points(skel: Skeleton):
    names = sorted(skel.landmarks)
    return skel.points(names)


@pytest.mark.parametrize("seed", range(5))
def test_point_jacobians_match_central_differences(skel, seed):
    rng = np.random.default_rng(seed)
    T, q = random_state(skel, rng)
    segments, offsets = all_points(skel)
    p, p_D_root, p_D_q = forward_kinematics(skel, T, q).point_jacobians(segments, offsets)

    num_root = np.empty_like(p_D_root)
    for k in range(6):
        d = np.zeros(6)
        d[k] = STEP
        plus = forward_kinematics(skel, retract_root(T, d), q).points_world(segments, offsets)
        minus = forward_kinematics(skel, retract_root(T, -d), q).points_world(segments, offsets)
        num_root[:, :, k] = (plus - minus) / (2 * STEP)
    num_q = np.empty_like(p_D_q)
    for d in range(skel.n_dof):
        dq = np.zeros(skel.n_dof)
        dq[d] = STEP
        plus = forward_kinematics(skel, T, q + dq).points_world(segments, offsets)
        minus = forward_kinematics(skel, T, q - dq).points_world(segments, offsets)
        num_q[:, :, d] = (plus - minus) / (2 * STEP)
    np.testing.assert_allclose(p_D_root, num_root, atol=TOL)
    np.testing.assert_allclose(p_D_q, num_q, atol=TOL)


@pytest.mark.parametrize("seed", range(5))
def test_rotation_jacobians_match_central_differences(skel, seed):
    rng = np.random.default_rng(100 + seed)
    T, q = random_state(skel, rng)
    segments = np.arange(skel.n_joints)
    R0, theta_D_root, theta_D_q = forward_kinematics(skel, T, q).rotation_jacobians(segments)
    R0t = np.swapaxes(R0, -1, -2)

    def local(R):  # right-perturbation coordinates of R around R0
        return log_so3(R0t @ R)

    num_root = np.empty_like(theta_D_root)
    for k in range(6):
        d = np.zeros(6)
        d[k] = STEP
        plus = forward_kinematics(skel, retract_root(T, d), q).R_world_joint
        minus = forward_kinematics(skel, retract_root(T, -d), q).R_world_joint
        num_root[:, :, k] = (local(plus) - local(minus)) / (2 * STEP)
    num_q = np.empty_like(theta_D_q)
    for d in range(skel.n_dof):
        dq = np.zeros(skel.n_dof)
        dq[d] = STEP
        plus = forward_kinematics(skel, T, q + dq).R_world_joint
        minus = forward_kinematics(skel, T, q - dq).R_world_joint
        num_q[:, :, d] = (local(plus) - local(minus)) / (2 * STEP)
    np.testing.assert_allclose(theta_D_root, num_root, atol=TOL)
    np.testing.assert_allclose(theta_D_q, num_q, atol=TOL)


def test_joint_jacobians_equal_point_jacobians_at_joint_centres(skel):
    T, q = random_state(skel, np.random.default_rng(7))
    pose = forward_kinematics(skel, T, q)
    p, a, b = pose.joint_jacobians()
    p2, a2, b2 = pose.point_jacobians(np.arange(skel.n_joints), np.zeros((skel.n_joints, 3)))
    np.testing.assert_allclose(p, p2)
    np.testing.assert_allclose(a, a2)
    np.testing.assert_allclose(b, b2)


def test_tpose_at_zero_angles(skel):
    T = np.eye(4)
    T[2, 3] = skel.standing_root_height()
    pose = forward_kinematics(skel, T, skel.zero_pose())
    p = {n: pose.p_world_joint[i] for i, n in enumerate(skel.joint_names)}
    # every bone frame is parallel to the pelvis frame
    np.testing.assert_allclose(pose.R_world_joint, np.broadcast_to(np.eye(3), (22, 3, 3)))
    # arms horizontal, left along +y, at one height
    for side, sign in (("l", 1), ("r", -1)):
        chain = [p[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist")]
        assert all(abs(c[2] - chain[0][2]) < 1e-12 for c in chain)
        assert sign * chain[0][1] < sign * chain[1][1] < sign * chain[2][1]
        # legs straight down, foot forward
        hip, knee, ankle, toe = (p[f"{side}_{j}"] for j in ("hip", "knee", "ankle", "toe"))
        np.testing.assert_allclose(hip[:2], knee[:2])
        np.testing.assert_allclose(knee[:2], ankle[:2])
        assert hip[2] > knee[2] > ankle[2] > 0 and toe[0] > ankle[0]
        # every sole point on the floor
        soles = pose.points_world(*skel.sole_points(side))
        np.testing.assert_allclose(soles[:, 2], 0.0, atol=1e-12)
    # symmetric about the sagittal plane, head on top
    np.testing.assert_allclose(p["l_wrist"] * [1, -1, 1], p["r_wrist"])
    head_top = pose.points_world(*skel.points(["head_top"]))[0]
    assert head_top[2] == pytest.approx(1.75)
    assert p["head"][2] > p["neck"][2] > p["spine3"][2] > p["spine2"][2] > p["spine1"][2]


def test_batched_fk_equals_per_frame(skel):
    rng = np.random.default_rng(3)
    states = [random_state(skel, rng) for _ in range(4)]
    T = np.stack([s[0] for s in states])
    q = np.stack([s[1] for s in states])
    batch = forward_kinematics(skel, T, q)
    for f in range(4):
        single = forward_kinematics(skel, T[f], q[f])
        np.testing.assert_allclose(batch.p_world_joint[f], single.p_world_joint, atol=1e-12)
        np.testing.assert_allclose(batch.R_world_joint[f], single.R_world_joint, atol=1e-12)
        np.testing.assert_allclose(batch.dof_axis_world[f], single.dof_axis_world, atol=1e-12)


def test_named_motions_move_the_right_way(skel):
    """A positive angle is the named anatomical motion, on both sides."""
    T = np.eye(4)

    def moved(dof: str, joint: str, angle=0.5):
        q = skel.zero_pose()
        q[skel.dof_index(dof)] = angle
        return forward_kinematics(skel, T, q).p_world_joint[skel.joint_index(joint)] - \
            forward_kinematics(skel, T, skel.zero_pose()).p_world_joint[skel.joint_index(joint)]

    for side, lateral in (("l", 1), ("r", -1)):
        assert moved(f"{side}_hip_flexion", f"{side}_knee")[0] > 0  # thigh forward
        assert lateral * moved(f"{side}_hip_abduction", f"{side}_knee")[1] > 0  # outward
        assert moved(f"{side}_knee_flexion", f"{side}_ankle")[0] < 0  # shank backward
        assert moved(f"{side}_ankle_dorsiflexion", f"{side}_toe")[2] > 0  # toes up
        assert moved(f"{side}_shoulder_abduction", f"{side}_elbow")[2] > 0  # arm up
        assert moved(f"{side}_shoulder_flexion", f"{side}_elbow")[0] > 0  # arm forward
        assert moved(f"{side}_elbow_flexion", f"{side}_wrist")[0] > 0  # forearm forward
        assert moved(f"{side}_clavicle_elevation", f"{side}_shoulder")[2] > 0
    assert moved("spine1_flexion", "head")[0] > 0  # bend forward
    assert moved("spine1_lateral_bend", "head")[1] > 0  # bend to the left
    assert moved("spine1_rotation", "l_shoulder")[0] < 0  # turn left: left shoulder back


def test_mirror_pose_mirrors_positions(skel):
    rng = np.random.default_rng(11)
    q = rng.uniform(skel.rom_rad[:, 0], skel.rom_rad[:, 1])
    T = np.eye(4)
    p = forward_kinematics(skel, T, q).p_world_joint
    pm = forward_kinematics(skel, T, skel.mirror_pose(q)).p_world_joint
    swap = [skel.joint_names.index({"l_": "r_", "r_": "l_"}.get(n[:2], "") + n[2:]
                                   if n[:2] in ("l_", "r_") else n) for n in skel.joint_names]
    np.testing.assert_allclose(pm[swap] * [1, -1, 1], p, atol=1e-12)


def test_every_layout_attaches_to_the_body(skel):
    pose = forward_kinematics(skel, np.eye(4), skel.zero_pose())
    for name, layout in LAYOUTS.items():
        segments, offsets = skel.keypoints(name)
        assert segments.shape == (layout.n,) and offsets.shape == (layout.n, 3)
        pts = pose.points_world(segments, offsets)
        assert np.isfinite(pts).all()
        # the layout's left keypoints are on the left (y > 0) for every pair
        for kp, lm in zip(layout.names, layout.landmarks, strict=True):
            i = layout.index(kp)
            if lm.startswith("l_"):
                assert pts[i, 1] > 0, (name, kp)
            elif lm.startswith("r_"):
                assert pts[i, 1] < 0, (name, kp)


def test_lowest_sole_point_over_frames_and_single_poses(skel):
    rng = np.random.default_rng(21)
    states = [random_state(skel, rng) for _ in range(6)]
    T = np.stack([s[0] for s in states])
    q = np.stack([s[1] for s in states])
    batch = forward_kinematics(skel, T, q)
    for side in ("l", "r"):
        soles = batch.points_world(*skel.sole_points(side))  # (6, 3, 3)
        k, low = batch.lowest_sole_point(side)
        np.testing.assert_array_equal(k, np.argmin(soles[..., 2], axis=-1))
        np.testing.assert_array_equal(low, soles[np.arange(6), k])
        assert (low[:, None, 2] <= soles[..., 2]).all()
        for f in range(6):
            pose = forward_kinematics(skel, T[f], q[f])
            assert pose.lowest_sole_z[side] == pytest.approx(low[f, 2], abs=1e-12)
    assert batch.lowest_sole_z["l"] == pytest.approx(
        batch.points_world(*skel.sole_points("l"))[..., 2].min(), abs=0.0)
    # ties: the first of equally low points
    k, low = lowest_point(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    assert int(k) == 1 and low.tolist() == [1.0, 0.0, 0.0]
