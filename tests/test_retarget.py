"""Retargeting real CMU motion onto our Skeleton: names, accuracy, floor."""

import numpy as np
import pytest

from fgposer.errors import FgposerError
from fgposer.io.bvh import BvhMotion, read_bvh
from fgposer.sim.protocol import prepend_tpose
from fgposer.sim.retarget import (
    MAX_ROM_EXCESS_DEG,
    check_retarget,
    joint_mapping,
    load_mapping,
    reference_pose,
    retarget,
)
from fgposer.sim.walk import WalkParams, make_walk

CLIPS = ["walk_normal_cmu05_01", "walk_start_stop_cmu131_01", "forward_jumps_turn_around_cmu01_01",
         "run_jog_cmu16_36", "dance_modern_cmu05_15", "kick_soccer_ball_cmu10_02",
         "walk_normal_cmu16_15", "hop_start_stop_cmu131_03",
         "jumping_jacks_twists_bend_squats_cmu13_29"]
# the source goes beyond configs/rom.toml by more than retarget.MAX_ROM_EXCESS_DEG: the modern
# dance's right foot points up its shin at 3.3 s (the BVH's own ankle-to-toe direction 10 deg
# from its ankle-to-knee: a capture artefact; our fit follows it to 22 deg)
BEYOND_TABLE = {"dance_modern_cmu05_15"}


@pytest.mark.parametrize("clip", CLIPS)
def test_every_clip_retargets_within_a_few_cm_with_feet_on_the_floor(bvh_dir, clip):
    bvh = read_bvh(bvh_dir / f"{clip}.bvh", drop_lead_in=True)
    bvh = bvh.frames(0, min(bvh.n_frames, int(8 * bvh.rate_hz)))  # keep the suite fast
    motion, report = retarget(bvh, check=False)
    if clip in BEYOND_TABLE:  # refused as it is, let through with the flag and a warning
        with pytest.raises(FgposerError, match="leaves the range-of-motion table"):
            check_retarget(report, bvh, joint_mapping(bvh))
        report = check_retarget(report, bvh, joint_mapping(bvh), beyond_rom=True)
        assert any("beyond the range-of-motion table" in w for w in report.warnings)
    else:
        check_retarget(report, bvh, joint_mapping(bvh))
    assert motion.rate_hz == pytest.approx(60.0)
    assert report.joint_error_cm_mean < 4.0 and report.joint_error_cm_p95 < 9.0
    # matched bones, their twist included, which families split differently (iClone's twist
    # bones, a humerus twisted at rest) and the fit holds only weakly (retarget.W_AXIAL)
    assert report.orientation_error_deg_mean < 15.0
    # 131_01's feet: 2.4 cm off the floor (p95) and 3.0 below it (p5) before issue 24's fit,
    # 4.1 and 3.8 since (still weak: docs/simulation.md)
    weak_feet = clip == "walk_start_stop_cmu131_01"
    assert report.contact_sole_height_cm_p95 < (4.5 if weak_feet else 3.0)
    lowest = np.minimum(motion.sole_points_world("l")[..., 2].min(axis=1),
                        motion.sole_points_world("r")[..., 2].min(axis=1))
    # nothing sinks into the floor (the kick's support foot rolls under the kicking leg: its
    # sole's edge goes 3.1 cm below the floor fitted to both feet)
    assert np.percentile(lowest, 5) > (-0.035 if clip == "kick_soccer_ball_cmu10_02" else
                                       -0.042 if weak_feet else -0.03)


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


TRAIN = ["walk_cmu07_01", "slow_walk_cmu07_04",
         "playground_climb_sit_dangle_legs_rock_ba_cmu01_08"]


@pytest.mark.parametrize("clip", TRAIN)
def test_bvh_train_iclone_clips_retarget_within_a_few_cm(bvh_dir, clip):
    """bvh-train/ is the iClone family: its zero pose has the legs pointing up, so it is
    referenced to a standing frame; the fit is then as close as the reported clips'."""
    path = bvh_dir.parent / "bvh-train" / f"{clip}.bvh"
    if not path.is_file():
        pytest.skip(f"{path} is not there (../shared/data beside the repository)")
    bvh = read_bvh(path, drop_lead_in=True)
    bvh = bvh.frames(0, int(5 * bvh.rate_hz))
    motion, report = retarget(bvh)
    assert 1.6 < report.height_m < 1.95
    assert report.joint_error_cm_mean < 5.0 and report.joint_error_cm_p95 < 9.0
    assert report.orientation_error_deg_mean < 15.0  # twist included: see above
    assert report.floor_tilt_deg < 3.0


def _clips(split: str) -> list[str]:
    """The clips of ../shared/data/<split>; one placeholder (skipped by ``bvh_dir``) without."""
    from conftest import SHARED_DATA

    return sorted(p.stem for p in (SHARED_DATA / split).glob("*.bvh")) or ["no-data"]


# bvh-train clips whose motion goes beyond configs/rom.toml by more than MAX_ROM_EXCESS_DEG:
# ballet (subject 05: pointe, turn-out, arabesque and grand jete go past a normal range;
# the feet of this Daz family flip over where the fit cannot follow their twist: still weak,
# docs/simulation.md) and a climb whose right elbow reads 31 deg hyperextended
TRAIN_BEYOND_TABLE = {
    "dance_arms_held_high_pointe_tendue_a_ter_cmu05_12",
    "dance_attitude_arabesque_jete_en_tourant_cmu05_19",
    "dance_attitude_arabesque_jete_en_tourant_cmu05_20",
    "dance_cartwheel_like_start_pirouettes_je_cmu05_06",
    "dance_coupe_dessous_grand_jete_en_touran_cmu05_17",
    "dance_coupe_dessous_jete_en_tourant_cmu05_16",
    "dance_expressive_arms_pirouette_cmu05_02",
    "dance_glissade_devant_glissade_derriere_cmu05_09",
    "dance_glissade_devant_glissade_derriere_cmu05_10",
    "dance_quasi_cou_de_pied_raised_leg_above_cmu05_05",
    "dance_retire_derriere_attitude_arabesque_cmu05_14",
    "dance_rond_de_jambe_in_the_air_jete_turn_cmu05_08",
    "dance_sideways_arabesque_folding_arms_be_cmu05_04",
    "dance_sideways_arabesque_turn_step_foldi_cmu05_03",
    "dance_sideways_steps_pirouette_cmu05_11",
    "dance_small_jetes_attitude_arabesque_shi_cmu05_07",
    "dance_small_jetes_pirouette_cmu05_13",
    "playground_climb_jump_down_dangle_legs_p_cmu01_14",
}


@pytest.mark.parametrize("clip", _clips("bvh-train"))
def test_the_truth_stays_within_the_range_of_motion_on_every_training_clip(bvh_dir, clip):
    """Every clip of bvh-train/ (the reported bvh/ clips: the test above), its first 4 s at
    10 Hz to stay fast: inside the range-of-motion table (within MAX_ROM_EXCESS_DEG), or, for
    the clips whose motion goes beyond it, refused by the self-check unless allowed."""
    path = bvh_dir.parent / "bvh-train" / f"{clip}.bvh"
    bvh = read_bvh(path, drop_lead_in=True)
    bvh = bvh.frames(0, min(bvh.n_frames, int(4 * bvh.rate_hz)))
    motion, report = retarget(bvh, rate_hz=10.0, check=False)
    assert report.joint_error_cm_mean < 5.0, report
    centre = motion.skeleton.rom_rad.mean(axis=1)
    assert np.all(np.abs(motion.q - centre) <= np.pi + 1e-9)  # wrapped, never wound up
    worst = max(report.rom_excess_deg.values(), default=0.0)
    if clip not in TRAIN_BEYOND_TABLE:
        assert worst <= MAX_ROM_EXCESS_DEG, report.rom_excess_deg
    elif worst > MAX_ROM_EXCESS_DEG:  # the excerpt may stop before the motion goes beyond
        with pytest.raises(FgposerError, match="leaves the range-of-motion table"):
            check_retarget(report, bvh, joint_mapping(bvh))
        allowed = check_retarget(report, bvh, joint_mapping(bvh), beyond_rom=True)
        assert allowed.warnings
