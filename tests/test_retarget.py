"""Retargeting real CMU motion onto our Skeleton: names, accuracy, floor."""

import numpy as np
import pytest

from fgposer.io.bvh import BvhMotion, read_bvh
from fgposer.sim.protocol import prepend_tpose
from fgposer.sim.retarget import joint_mapping, load_mapping, reference_pose, retarget
from fgposer.sim.walk import WalkParams, make_walk

CLIPS = ["walk_normal_cmu05_01", "walk_start_stop_cmu131_01", "forward_jumps_turn_around_cmu01_01",
         "run_jog_cmu16_36", "dance_modern_cmu05_15", "kick_soccer_ball_cmu10_02",
         "walk_normal_cmu16_15", "hop_start_stop_cmu131_03",
         "jumping_jacks_twists_bend_squats_cmu13_29"]
LONG = {"forward_jumps_turn_around_cmu01_01", "jumping_jacks_twists_bend_squats_cmu13_29"}


@pytest.mark.parametrize("clip", CLIPS)
def test_every_clip_retargets_within_a_few_cm_with_feet_on_the_floor(bvh_dir, clip):
    bvh = read_bvh(bvh_dir / f"{clip}.bvh", drop_lead_in=True)
    if clip in LONG:  # keep the suite fast: 8 s of the long clips
        bvh = bvh.frames(0, int(8 * bvh.rate_hz))
    motion, report = retarget(bvh)
    assert motion.rate_hz == pytest.approx(60.0)
    assert report.joint_error_cm_mean < 4.0 and report.joint_error_cm_p95 < 8.0
    assert report.orientation_error_deg_mean < 10.0
    assert report.contact_sole_height_cm_p95 < 3.0
    lowest = np.minimum(motion.sole_points_world("l")[..., 2].min(axis=1),
                        motion.sole_points_world("r")[..., 2].min(axis=1))
    # nothing sinks into the floor (the kick's support foot rolls under the kicking leg: its
    # sole's edge goes 3.1 cm below the floor fitted to both feet)
    assert np.percentile(lowest, 5) > (-0.035 if clip == "kick_soccer_ball_cmu10_02" else -0.03)


def test_names_cover_the_three_families(bvh_dir):
    expected = {
        "walk_normal_cmu05_01": {"l_hip": "lThigh", "l_shoulder": "lShldr",
                                 "l_clavicle": "lCollar", "spine1": "abdomen"},
        "forward_jumps_turn_around_cmu01_01": {"l_hip": "LeftUpLeg", "l_shoulder": "LeftArm",
                                               "l_clavicle": "LeftShoulder",
                                               "l_toe": "LeftToeBase"},
        "walk_start_stop_cmu131_01": {"l_hip": "LeftHip", "l_shoulder": "LeftShoulder",
                                      "l_clavicle": "LeftCollar", "neck": "lowerneck"},
    }
    for clip, pairs in expected.items():
        mapping = joint_mapping(read_bvh(bvh_dir / f"{clip}.bvh"))
        for ours, theirs in pairs.items():
            assert mapping[ours] == theirs, (clip, ours)


def test_mapping_override_file(bvh_dir, tmp_path):
    bvh = read_bvh(bvh_dir / "walk_normal_cmu05_01.bvh")
    path = tmp_path / "map.toml"
    path.write_text('[joints]\nspine2 = "chest"\nspine3 = "neck"\n')
    mapping = joint_mapping(bvh, load_mapping(path))
    assert mapping["spine2"] == "chest" and mapping["spine3"] == "neck"
    assert mapping.get("neck") != "neck"  # a BVH joint is used once
    path.write_text('[joints]\nl_hip = "NoSuchThigh"\n')
    with pytest.raises(ValueError, match="l_hip = 'NoSuchThigh': no such joint"):
        joint_mapping(bvh, load_mapping(path))


def test_tpose_prefix_holds_then_blends(bvh_dir):
    bvh = read_bvh(bvh_dir / "run_jog_cmu16_36.bvh", drop_lead_in=True)
    motion, _ = retarget(bvh)
    full = prepend_tpose(motion, hold_s=2.0, blend_s=1.0)
    hold = full.t_s < full.events["tpose_end"]
    assert hold.sum() == 120
    np.testing.assert_allclose(full.q[hold], 0.0)
    np.testing.assert_allclose(full.q[-motion.n_frames:], motion.q)
    soles = full.sole_points_world("l")[hold][..., 2]
    np.testing.assert_allclose(soles, 0.0, atol=1e-9)
    assert np.all(np.diff(full.t_s) > 0)


def test_reallusion_names_with_their_prefix(bvh_dir):
    """The iClone / Character Creator family of bvh-train/ (CC_Base_L_Thigh, CC_Base_L_Calf,
    twist and share bones beside them): matched with the exporter's prefix taken off."""
    path = bvh_dir.parent / "bvh-train" / "brisk_walk_cmu07_12.bvh"
    if not path.is_file():
        pytest.skip(f"{path} is not there (../shared/data beside the repository)")
    bvh = read_bvh(path, drop_lead_in=True)
    mapping = joint_mapping(bvh)
    assert {k: mapping[k] for k in ("pelvis", "l_hip", "l_knee", "l_ankle", "r_shoulder",
                                    "r_elbow", "r_wrist", "spine1", "head")} == {
        "pelvis": "CC_Base_Hip", "l_hip": "CC_Base_L_Thigh", "l_knee": "CC_Base_L_Calf",
        "l_ankle": "CC_Base_L_Foot", "r_shoulder": "CC_Base_R_Upperarm",
        "r_elbow": "CC_Base_R_Forearm", "r_wrist": "CC_Base_R_Hand", "spine1": "CC_Base_Waist",
        "head": "CC_Base_Head"}


def _bvh_with_bone_frames(motion, C: np.ndarray) -> BvhMotion:
    """``motion`` as a BVH figure of our own joints whose bone frames are ours turned by the
    constant rotations ``C`` (J, 3, 3): at zero rotations it is not a standing figure (as an
    iClone / Character Creator skeleton, each bone along its own axis) unless C is identity."""
    skel, pose = motion.skeleton, motion.pose
    R = pose.R_world_joint @ C  # (F, J, 3, 3) the BVH bones' world orientations
    parents = skel.parents
    R_local = R.copy()
    R_local[:, 1:] = np.swapaxes(R[:, parents[1:]], -1, -2) @ R[:, 1:]
    offsets = np.zeros((skel.n_joints, 3))
    offsets[1:] = np.einsum("jba,jb->ja", C[parents[1:]], skel.offsets[1:])
    return BvhMotion(name="bone-frames", joint_names=tuple(skel.joint_names), parents=parents,
                     is_end_site=np.zeros(skel.n_joints, dtype=bool), offsets_m=offsets,
                     rate_hz=motion.rate_hz, root_position_m=pose.p_world_joint[:, 0],
                     R_parent_joint=R_local, unit_m=1.0, source="bone-frames.bvh")


def test_a_figure_whose_zero_pose_is_not_standing_retargets_from_its_standing_frame():
    """The iClone case without its data: every bone frame turned by a random rotation, so that
    the zero pose is a jumble. The reference pose is then the motion's most standing frame,
    and the fit recovers the walk it was made from."""
    from scipy.spatial.transform import Rotation

    walk = make_walk(WalkParams(duration_s=7.0, path="straight"))
    walk = walk.frames(int(1.0 * walk.rate_hz), walk.n_frames)  # no T-pose frame to lean on
    C = Rotation.random(walk.skeleton.n_joints, random_state=4).as_matrix()
    bvh = _bvh_with_bone_frames(walk, C)
    identity = {j: j for j in walk.skeleton.joint_names}
    assert reference_pose(bvh, identity)[2] is not None  # not the zero pose
    motion, report = retarget(bvh, identity)
    assert abs(report.height_m - walk.skeleton.height_m) < 0.05
    assert report.joint_error_cm_mean < 1.5, report
    assert report.orientation_error_deg_mean < 3.0, report
    err = np.linalg.norm(motion.pose.p_world_joint - walk.pose.p_world_joint, axis=-1)
    assert np.median(err) < 0.03
    # the same figure with untouched bone frames rests standing: the zero pose is the reference
    assert reference_pose(_bvh_with_bone_frames(walk, np.tile(np.eye(3), (len(C), 1, 1))),
                          identity)[2] is None


TRAIN = ["walk_cmu07_01", "dance_sideways_steps_pirouette_cmu05_11",
         "playground_climb_sit_dangle_legs_rock_ba_cmu01_08"]


@pytest.mark.parametrize("clip", TRAIN)
def test_bvh_train_iclone_clips_retarget_within_a_few_cm(bvh_dir, clip):
    """bvh-train/ is the iClone family: its zero pose has the legs pointing up, so it is
    referenced to a standing frame; the fit is then as close as the reported clips'."""
    path = bvh_dir.parent / "bvh-train" / f"{clip}.bvh"
    if not path.is_file():
        pytest.skip(f"{path} is not there (../shared/data beside the repository)")
    bvh = read_bvh(path, drop_lead_in=True)
    bvh = bvh.frames(0, int(8 * bvh.rate_hz))
    motion, report = retarget(bvh)
    assert 1.6 < report.height_m < 1.95
    assert report.joint_error_cm_mean < 5.0 and report.joint_error_cm_p95 < 9.0
    assert report.orientation_error_deg_mean < 10.0
    assert report.floor_tilt_deg < 3.0
