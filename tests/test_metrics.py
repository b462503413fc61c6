"""Accuracy metrics: hand-computed cases, evo's APE as a reference, and evaluate() end to end."""

import numpy as np
import pytest

from fgposer.body import Skeleton, forward_kinematics
from fgposer.geometry import exp_so3
from fgposer.metrics import (
    EVAL_JOINTS,
    contacts_from_truth,
    eval_joint_indices,
    evaluate,
    foot_skate_cm,
    foot_slide_per_phase_cm,
    foot_slide_steps_cm,
    global_mpjpe_cm,
    jitter_m_s3,
    joint_errors_m,
    lowest_sole_point,
    orientation_error_deg,
    orientation_errors_deg,
    per_frame_mpjpe_cm,
    per_joint_mpjpe_cm,
    root_aligned_mpjpe_cm,
    root_trajectory_error_m,
)

IMUS = ["pelvis", "spine3", "head", "l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm",
        "l_thigh", "r_thigh", "l_shank", "r_shank", "l_foot", "r_foot"]


@pytest.fixture(scope="module")
def skel() -> Skeleton:
    return Skeleton.from_height(1.75)


def random_rotations(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return exp_so3(rng.uniform(-np.pi, np.pi, size=shape + (3,)) * 0.55)


def smooth_root(t: np.ndarray, phase: float = 0.0) -> np.ndarray:
    """Root poses (F, 4, 4) walking a wavy path with a turning, swaying pelvis."""
    T = np.tile(np.eye(4), (len(t), 1, 1))
    rotvec = np.stack([0.1 * np.sin(2 * t + phase), 0.05 * np.cos(3 * t), 0.4 * t], axis=-1)
    T[:, :3, :3] = exp_so3(rotvec)
    T[:, :3, 3] = np.stack([np.cos(0.4 * t), np.sin(0.4 * t) + 0.1 * t,
                            0.9 + 0.02 * np.sin(6 * t + phase)], axis=-1)
    return T


# ---------------------------------------------------------------------- joint positions


def test_constant_345_offset_gives_5_cm_and_vanishes_after_root_alignment():
    rng = np.random.default_rng(0)
    p_true = rng.normal(size=(7, 16, 3))
    p_est = p_true + [0.03, 0.04, 0.0]
    np.testing.assert_allclose(joint_errors_m(p_est, p_true), 0.05)
    assert global_mpjpe_cm(p_est, p_true) == pytest.approx(5.0)
    np.testing.assert_allclose(per_frame_mpjpe_cm(p_est, p_true), 5.0)
    per_joint = per_joint_mpjpe_cm(p_est, p_true, EVAL_JOINTS)
    assert list(per_joint) == list(EVAL_JOINTS)
    np.testing.assert_allclose(list(per_joint.values()), 5.0)
    assert root_aligned_mpjpe_cm(p_est, p_true) == pytest.approx(0.0, abs=1e-12)


def test_root_alignment_removes_a_per_frame_translation_only():
    rng = np.random.default_rng(1)
    p_true = rng.normal(size=(5, 4, 3))
    shift = rng.normal(size=(5, 1, 3))  # a different rigid shift per frame
    p_est = p_true + shift
    assert global_mpjpe_cm(p_est, p_true) == pytest.approx(100 * np.linalg.norm(shift,
                                                                              axis=-1).mean())
    assert root_aligned_mpjpe_cm(p_est, p_true) == pytest.approx(0.0, abs=1e-12)
    # joint 2 off by 12 cm on top: after alignment 12 cm on 1 of 4 joints -> 3 cm
    p_est[:, 2] += [0.0, 0.12, 0.0]
    assert root_aligned_mpjpe_cm(p_est, p_true) == pytest.approx(3.0)
    # the root itself off by 8 cm: the 3 other joints appear 8 cm off -> 6 cm
    p_est = p_true.copy()
    p_est[:, 0] += [0.08, 0.0, 0.0]
    assert root_aligned_mpjpe_cm(p_est, p_true) == pytest.approx(6.0)
    assert root_aligned_mpjpe_cm(p_est, p_true, root=1) == pytest.approx(2.0)


def test_position_inputs_are_checked():
    p = np.zeros((4, 16, 3))
    with pytest.raises(ValueError, match="shapes differ"):
        global_mpjpe_cm(p, p[:, :15])
    with pytest.raises(ValueError, match=r"p_est: expected shape \(F, N, 3\)"):
        global_mpjpe_cm(p[..., :2], p[..., :2])
    bad = p.copy()
    bad[2, 5, 1] = np.nan
    with pytest.raises(ValueError, match="p_est: non-finite value at frame 2"):
        global_mpjpe_cm(bad, p)
    with pytest.raises(ValueError, match="p_true: non-finite value at frame 2"):
        root_aligned_mpjpe_cm(p, bad)
    with pytest.raises(ValueError, match="expected 16 joint names"):
        per_joint_mpjpe_cm(p, p, EVAL_JOINTS[:3])


def test_eval_joints_are_16_distinct_joints_of_the_skeleton(skel):
    idx = eval_joint_indices(skel)
    assert len(EVAL_JOINTS) == 16 and len(set(idx)) == 16
    assert EVAL_JOINTS[0] == "pelvis" and idx[0] == 0


# ---------------------------------------------------------------------- orientations


@pytest.mark.parametrize("angle_deg", [0.0, 1e-4, 30.0, 90.0, 179.9, 180.0])
def test_rotation_of_known_angle_gives_that_orientation_error(angle_deg):
    rng = np.random.default_rng(2)
    R_true = random_rotations(rng, (6, 5))
    axis = rng.normal(size=(6, 5, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    R_delta = exp_so3(np.radians(angle_deg) * axis)
    for R_est in (R_true @ R_delta, R_delta @ R_true):  # bone-frame or world-frame error
        errors = orientation_errors_deg(R_est, R_true)
        assert errors.shape == (6, 5)
        np.testing.assert_allclose(errors, angle_deg, atol=1e-9)
        assert orientation_error_deg(R_est, R_true) == pytest.approx(angle_deg, abs=1e-9)


def test_orientation_error_is_the_mean_over_frames_and_bones():
    R_true = np.tile(np.eye(3), (2, 2, 1, 1))
    angles = np.radians([[10.0, 20.0], [30.0, 60.0]])
    R_est = exp_so3(angles[..., None] * np.array([0.0, 0.0, 1.0]))
    assert orientation_error_deg(R_est, R_true) == pytest.approx(30.0)


# ---------------------------------------------------------------------- jitter


def test_cubic_trajectory_has_known_jitter():
    rate = 50.0
    t = np.arange(40) / rate
    a = np.array([[1.0, 2.0, 2.0], [-2.0, 1.0, 2.0]])  # |a| = 3 -> jerk 6|a| = 18 m/s^3
    p = a * t[:, None, None] ** 3 + 0.7 * t[:, None, None] ** 2 - 0.2 * t[:, None, None] + 1.0
    assert jitter_m_s3(p, rate) == pytest.approx(18.0, rel=1e-6)
    assert jitter_m_s3(p - a * t[:, None, None] ** 3, rate) == pytest.approx(0.0, abs=1e-6)


def test_jitter_skips_windows_over_invalid_frames():
    rate = 60.0
    t = np.arange(30) / rate
    p = np.zeros((30, 1, 3))
    p[:, 0, 0] = 0.5 * t**3  # jerk 3 m/s^3
    valid = np.ones(30, dtype=bool)
    valid[[10, 11]] = False
    p[10] = np.nan  # not estimated: excluded, and must not leak into the windows around it
    p[11] = 1e3
    assert jitter_m_s3(p, rate, valid) == pytest.approx(3.0, rel=1e-6)
    with pytest.raises(ValueError, match="p: non-finite value at frame 10"):
        jitter_m_s3(p, rate)
    with pytest.raises(ValueError, match="4 consecutive valid frames"):
        jitter_m_s3(p[:3], rate)
    with pytest.raises(ValueError, match="rate_hz"):
        jitter_m_s3(p[:5], 0.0)


# ---------------------------------------------------------------------- feet


def standing_foot(n_frames: int) -> np.ndarray:
    """(F, 3, 3) heel, ball, toe of a foot standing still flat on the floor."""
    sole = np.array([[-0.07, 0.09, 0.0], [0.12, 0.09, 0.0], [0.20, 0.09, 0.0]])
    return np.tile(sole, (n_frames, 1, 1))


def test_contacts_from_truth_needs_low_and_still():
    rate = 60.0
    sole = standing_foot(90)
    sole[:, :, 2] += 0.01  # 1 cm above the floor: low enough
    sole[20:35, :, 2] += 0.04  # lifted to 5 cm, still: not in contact
    sole[50:70, :, 0] += 0.3 * (np.arange(20) / rate)[:, None]  # 0.3 m/s, low: a rolling foot
    sole[70:, :, 0] = sole[69, :, 0] + 1.5 * (np.arange(1, 21) / rate)[:, None]  # swing
    contact = contacts_from_truth(sole, rate)
    # away from the transitions (the 0.1 s speed window sees them)
    assert contact[:17].all() and contact[55:67].all()
    assert not contact[20:35].any()
    assert not contact[73:].any()
    assert contacts_from_truth(sole, rate, height_m=0.06)[27]
    assert not contacts_from_truth(sole, rate, floor_z_m=-0.03)[5]
    assert contacts_from_truth(sole, rate, speed_m_s=2.0)[80]
    assert not contacts_from_truth(sole, rate, speed_m_s=0.1)[60]
    # a take shorter than the window: central differences
    np.testing.assert_array_equal(contacts_from_truth(sole[:3], rate), [True, True, True])


def test_lowest_sole_point_follows_heel_to_toe():
    sole = standing_foot(3)
    sole[0, 1:, 2] += 0.02  # heel strike
    sole[2, :2, 2] += 0.03  # toe off
    np.testing.assert_array_equal(lowest_sole_point(sole), [0, 0, 2])


def test_foot_sliding_at_known_speed_during_contact_gives_known_skate():
    rate, n = 60.0, 60
    truth = standing_foot(n)
    contact = contacts_from_truth(truth, rate)
    assert contact.all()
    contact[20:30] = False  # two phases: frames 0-19 (19 steps) and 30-59 (29 steps)
    # the estimate slides at 0.3 m/s along (0.6, 0.8): 0.5 cm per frame; vertical bobbing
    # does not count as sliding
    t = np.arange(n) / rate
    est = truth + (0.3 * t[:, None] * [0.6, 0.8, 0.0])[:, None, :]
    est[:, :, 2] += 0.01 * np.sin(10 * t)[:, None]
    steps = foot_slide_steps_cm(est, contact)
    assert steps.shape == (48,)
    np.testing.assert_allclose(steps, 0.5)
    assert foot_skate_cm(est, contact) == pytest.approx(0.5)
    np.testing.assert_allclose(foot_slide_per_phase_cm(est, contact), [9.5, 14.5])
    # tracking one sole point gives the same for a translating foot
    point = np.full(n, 1)
    assert foot_skate_cm(est, contact, point) == pytest.approx(0.5)
    assert foot_skate_cm(truth, contact) == pytest.approx(0.0)
    # an invalid frame splits a phase and its two steps are dropped
    valid = np.ones(n, dtype=bool)
    valid[40] = False
    est[40] = np.nan
    np.testing.assert_allclose(foot_slide_per_phase_cm(est, contact, valid=valid),
                               [9.5, 4.5, 9.0])
    assert foot_skate_cm(est, np.zeros(n, dtype=bool), valid=valid) == 0.0
    with pytest.raises(ValueError, match="sole_points_world: non-finite value at frame 40"):
        foot_skate_cm(est, contact)


def test_foot_skate_tracks_the_contact_point_through_a_roll():
    # the foot rolls over its toe tip, which stays put: no slide at the toe, while the
    # centroid moves forward
    n = 20
    pitch = np.radians(np.linspace(0.0, 40.0, n))
    toe = np.array([0.20, 0.09, 0.0])
    rel = standing_foot(1)[0] - toe
    R = exp_so3(pitch[:, None] * [0.0, 1.0, 0.0])  # heel up
    sole = toe + np.einsum("fij,sj->fsi", R, rel)
    contact = np.ones(n, dtype=bool)
    point = lowest_sole_point(sole)
    assert (point[1:] == 2).all()
    assert foot_skate_cm(sole, contact, point) == pytest.approx(0.0, abs=1e-12)
    assert foot_skate_cm(sole, contact) > 0.1


# ---------------------------------------------------------------------- root


def test_root_error_of_a_345_offset_is_half_a_metre():
    rng = np.random.default_rng(3)
    T_true = smooth_root(np.arange(50) / 60.0)
    T_est = T_true.copy()
    T_est[:, :3, 3] += [0.3, 0.4, 0.0]
    T_est[:, :3, :3] = random_rotations(rng, (50,))  # orientation does not count
    assert root_trajectory_error_m(T_est, T_true) == pytest.approx(0.5)
    T_est[:25, :3, 3] = T_true[:25, :3, 3]  # half the frames at 0, half at 0.5: rms 0.5/sqrt2
    assert root_trajectory_error_m(T_est, T_true) == pytest.approx(0.5 / np.sqrt(2))


def test_root_error_matches_evo_ape_translation_rmse():
    trajectory = pytest.importorskip(
        "evo.core.trajectory", reason="evo is not installed (pip install -e '.[test]')")
    evo_metrics = pytest.importorskip("evo.core.metrics", reason="evo is not installed")
    rng = np.random.default_rng(4)
    t = np.arange(300) / 60.0
    T_true = smooth_root(t)
    T_est = smooth_root(t, phase=0.3)  # a smoothly wrong estimate
    T_est[:, :3, 3] += np.cumsum(rng.normal(scale=0.01, size=(len(t), 3)), axis=0)
    ref = trajectory.PoseTrajectory3D(poses_se3=list(T_true), timestamps=t)
    est = trajectory.PoseTrajectory3D(poses_se3=list(T_est), timestamps=t)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    expected = ape.get_statistic(evo_metrics.StatisticsType.rmse)
    assert expected > 0.01
    assert root_trajectory_error_m(T_est, T_true) == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------------------- evaluate


def random_motion(skel: Skeleton, rng: np.random.Generator, n_frames: int, rate: float):
    """A smooth random motion: root on a wavy path, every DoF oscillating inside its ROM."""
    t = np.arange(n_frames) / rate
    lo, hi = skel.rom_rad[:, 0], skel.rom_rad[:, 1]
    freq = rng.uniform(0.3, 1.5, size=skel.n_dof)
    phase = rng.uniform(0, 2 * np.pi, size=skel.n_dof)
    q = 0.5 * (lo + hi) + 0.3 * (hi - lo) * np.sin(2 * np.pi * freq * t[:, None] + phase)
    return smooth_root(t), q


def test_evaluate_identical_motions_score_zero(skel):
    rate = 60.0
    T, q = random_motion(skel, np.random.default_rng(5), 120, rate)
    m = evaluate(skel, T, q, T, q, IMUS, rate)
    for name in ("global_mpjpe_cm", "root_aligned_mpjpe_cm", "orientation_error_deg",
                 "root_rmse_m"):
        assert getattr(m, name) == pytest.approx(0.0, abs=1e-6), name
    # jitter and skating are properties of one motion: the estimate's equal the truth's
    assert m.jitter_m_s3 == pytest.approx(m.jitter_true_m_s3) and m.jitter_m_s3 > 0
    assert m.foot_skate_cm == pytest.approx(m.foot_skate_true_cm)
    np.testing.assert_allclose(m.per_frame_mpjpe_cm, 0.0, atol=1e-6)
    assert list(m.per_joint_mpjpe_cm) == list(EVAL_JOINTS)
    assert list(m.per_bone_orientation_deg) == IMUS
    summary = m.summary()
    assert summary["n_frames"] == 120.0
    assert all(isinstance(v, float) and np.isfinite(v) for v in summary.values())


def test_evaluate_matches_the_array_functions_on_a_perturbed_estimate(skel):
    rate = 60.0
    rng = np.random.default_rng(6)
    T_true, q_true = random_motion(skel, rng, 90, rate)
    T_est = T_true.copy()
    T_est[:, :3, 3] += rng.normal(scale=0.02, size=(90, 3))
    T_est[:, :3, :3] = T_est[:, :3, :3] @ exp_so3(rng.normal(scale=0.03, size=(90, 3)))
    q_est = q_true + rng.normal(scale=0.05, size=q_true.shape)
    valid = np.ones(90, dtype=bool)
    valid[[0, 44, 45, 89]] = False
    q_est[44] = np.nan  # not estimated
    m = evaluate(skel, T_est, q_est, T_true, q_true, IMUS, rate, valid)

    keep = np.flatnonzero(valid)
    pose_est = forward_kinematics(skel, T_est[keep], q_est[keep])
    pose_true = forward_kinematics(skel, T_true[keep], q_true[keep])
    j = eval_joint_indices(skel)
    b = [skel.joint_index(s) for s in IMUS]
    p_est, p_true = pose_est.p_world_joint[:, j], pose_true.p_world_joint[:, j]
    assert m.n_frames == 86
    np.testing.assert_array_equal(m.frame_index, keep)
    assert m.global_mpjpe_cm == pytest.approx(global_mpjpe_cm(p_est, p_true))
    assert m.root_aligned_mpjpe_cm == pytest.approx(root_aligned_mpjpe_cm(p_est, p_true))
    assert 0 < m.root_aligned_mpjpe_cm < m.global_mpjpe_cm
    np.testing.assert_allclose(m.per_frame_mpjpe_cm, per_frame_mpjpe_cm(p_est, p_true))
    assert m.orientation_error_deg == pytest.approx(orientation_error_deg(
        pose_est.R_world_joint[:, b], pose_true.R_world_joint[:, b]))
    assert m.root_rmse_m == pytest.approx(root_trajectory_error_m(T_est[keep], T_true[keep]))
    assert m.jitter_m_s3 > m.jitter_true_m_s3  # white noise on the estimate is jerky

    with pytest.raises(ValueError, match="q_est: non-finite value at frame 44"):
        evaluate(skel, T_est, q_est, T_true, q_true, IMUS, rate)
    T_bad = T_est.copy()
    T_bad[7, 0, 3] = np.inf
    with pytest.raises(ValueError, match="T_est: non-finite value at frame 7"):
        evaluate(skel, T_bad, q_est, T_true, q_true, IMUS, rate, valid)
    with pytest.raises(ValueError, match="valid: expected a bool array"):
        evaluate(skel, T_est, q_est, T_true, q_true, IMUS, rate, keep)
    with pytest.raises(ValueError, match="T_est: expected 90 frames"):
        evaluate(skel, T_est[:80], q_est, T_true, q_true, IMUS, rate, valid)


def test_evaluate_standing_body_sliding_at_known_speed(skel):
    # the truth stands still in the T-pose; the estimate is the same pose gliding along x
    rate, n, v = 60.0, 61, 0.3
    T_true = np.tile(np.eye(4), (n, 1, 1))
    T_true[:, 2, 3] = skel.standing_root_height()
    q = np.tile(skel.zero_pose(), (n, 1))
    T_est = T_true.copy()
    slide = v * np.arange(n) / rate
    T_est[:, 0, 3] += slide
    m = evaluate(skel, T_est, q, T_true, q, IMUS, rate)
    assert m.global_mpjpe_cm == pytest.approx(100 * slide.mean())
    assert m.root_aligned_mpjpe_cm == pytest.approx(0.0, abs=1e-9)
    assert m.orientation_error_deg == pytest.approx(0.0, abs=1e-9)
    assert m.root_rmse_m == pytest.approx(np.sqrt(np.mean(slide**2)))
    assert m.jitter_m_s3 == pytest.approx(0.0, abs=1e-6)
    assert m.foot_skate_cm == pytest.approx(100 * v / rate)  # 0.5 cm per frame
    assert m.foot_skate_true_cm == pytest.approx(0.0, abs=1e-12)
    assert m.foot_slide_per_phase_cm == pytest.approx(100 * v * (n - 1) / rate)  # 30 cm


def test_contact_scores_count_foot_frames():
    from fgposer.errors import FgposerError
    from fgposer.metrics import contact_scores

    true = np.array([[1, 0], [1, 1], [0, 1], [0, 0]], dtype=bool)
    est = np.array([[1, 0], [0, 1], [1, 1], [0, 0]], dtype=bool)
    s = contact_scores(est, true)
    assert s["precision"] == pytest.approx(3 / 4) and s["recall"] == pytest.approx(3 / 4)
    assert s["true_rate"] == pytest.approx(4 / 8) and s["est_rate"] == pytest.approx(4 / 8)
    keep = np.array([True, True, False, False])
    assert contact_scores(est, true, keep) == {"precision": 1.0, "recall": 2 / 3,
                                               "true_rate": 3 / 4, "est_rate": 2 / 4}
    none = contact_scores(np.zeros((3, 2), bool), np.zeros((3, 2), bool))
    assert none["precision"] is None and none["recall"] is None  # nothing to count: no NaN
    with pytest.raises(FgposerError, match="shape"):
        contact_scores(est[:, :1], true)


@pytest.mark.parametrize("clip", ["walk_normal_cmu16_15", "walk_normal_cmu05_01"])
def test_truth_contacts_of_real_walks_keep_a_foot_down(bvh_dir, clip):
    """On retargeted CMU walks the truth rule finds what walking is: a foot down in almost
    every frame, each foot down 55-85 % of the time (stance with double support; 16_15's
    left foot 82 % since issue 24's retarget keeps the toes on the floor)."""
    from fgposer.pipeline import load_motion

    motion = load_motion(str(bvh_dir / f"{clip}.bvh"))[0]
    contact = np.stack([contacts_from_truth(motion.pose.points_world(
        *motion.skeleton.sole_points(side)), 60.0) for side in ("l", "r")], -1)
    assert (~contact.any(axis=1)).mean() < 0.05
    assert np.all((contact.mean(axis=0) > 0.55) & (contact.mean(axis=0) < 0.85))


def test_scores_in_blocks_of_frames_equal_the_whole_take_at_once(skel, monkeypatch):
    """evaluate runs forward kinematics in blocks (a long take's memory stays small); the
    scores are exactly those of one block."""
    import fgposer.metrics as metrics_module
    from fgposer.sim.walk import WalkParams, make_walk

    walk = make_walk(WalkParams(duration_s=6.0))
    rng = np.random.default_rng(0)
    T_est = walk.T_world_pelvis.copy()
    T_est[:, :3, 3] += rng.normal(0.0, 0.02, (len(T_est), 3))
    q_est = walk.q + rng.normal(0.0, 0.03, walk.q.shape)
    args = (walk.skeleton, T_est, q_est, walk.T_world_pelvis, walk.q,
            ["pelvis", "l_knee", "r_ankle"], walk.rate_hz)
    monkeypatch.setattr(metrics_module, "FK_CHUNK_FRAMES", 10**9)
    whole = metrics_module.evaluate(*args)
    monkeypatch.setattr(metrics_module, "FK_CHUNK_FRAMES", 37)
    blocks = metrics_module.evaluate(*args)
    for key in ("global_mpjpe_cm", "root_aligned_mpjpe_cm", "orientation_error_deg",
                "jitter_m_s3", "foot_skate_cm", "foot_slide_per_phase_cm"):
        assert getattr(blocks, key) == getattr(whole, key), key
    np.testing.assert_array_equal(blocks.per_frame_mpjpe_cm, whole.per_frame_mpjpe_cm)
