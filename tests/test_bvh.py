"""BVH reader: a hand-computed fixture, malformed files, resampling, and the real CMU clips."""

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

from fgposer.geometry import euler_to_matrix, exp_so3, log_so3
from fgposer.io.bvh import (
    M_OURS_BVH,
    BvhMotion,
    detect_unit,
    lead_in_frames,
    read_bvh,
)

FIXTURE = Path(__file__).parent / "data" / "bvh" / "tiny_three_joint.bvh"

REAL_BVH = SHARED_DATA / "bvh"
CM, CMU_UNIT = 0.01, 0.0254 / 0.45

# ------------------------------------------------------------------ hand-written fixture

# World positions (ours: x' = z_bvh, y' = x_bvh, z' = y_bvh; metres) worked out by hand from
# the fixture: frame 0 rest pose standing at hip height 1 m; frame 1 root moved to BVH
# (10, 100, 20) cm and yawed Ry(90), Spine = Rx(90) Rz(90) (its file order X Z Y), Leg = Rx(90);
# frame 2 root = Ry(90) Rx(90) (file order Y X Z), which lays the figure along BVH +x.
NAMES = ("Hips", "Spine", "Spine_end", "Leg", "Leg_end")
EXPECTED_P_WORLD = np.array([
    [[0, 0, 1.0], [0, 0, 1.6], [0, 0, 1.85], [0, 0, 0.5], [0, 0, 0.1]],
    [[0.2, 0.1, 1.0], [0.2, 0.1, 1.6], [0.45, 0.1, 1.6], [0.2, 0.1, 0.5], [0.2, -0.3, 0.5]],
    [[0, 0, 1.0], [0, 0.6, 1.0], [0, 0.85, 1.0], [0, -0.5, 1.0], [0, -0.9, 1.0]],
])


def test_fixture_structure_and_units():
    m = read_bvh(FIXTURE)
    assert m.joint_names == NAMES
    assert m.parents.tolist() == [-1, 0, 1, 0, 3]
    assert m.is_end_site.tolist() == [False, False, True, False, True]
    assert m.unit_m == CM  # figure 175 file units tall: only centimetres make it a person
    assert m.rate_hz == 2.0 and m.n_frames == 3 and m.duration_s == 1.0
    assert m.name == "tiny_three_joint" and m.source == str(FIXTURE)
    np.testing.assert_allclose(m.offsets_m[1], [0, 0, 0.6])  # BVH +y (up) is our +z
    np.testing.assert_allclose(m.rest_positions(), EXPECTED_P_WORLD[0] - [0, 0, 1.0],
                               atol=1e-12)


def test_fixture_forward_matches_hand_computation():
    m = read_bvh(FIXTURE)
    R_world, p_world = m.forward()
    np.testing.assert_allclose(p_world, EXPECTED_P_WORLD, atol=1e-12)
    # rotations: M (BVH rotation, each joint's own channel order) M^T
    d = np.radians(90.0)
    R_bvh_spine = euler_to_matrix([d, 0, 0], "YXZ") @ euler_to_matrix([d, d, 0], "XZY")
    np.testing.assert_allclose(R_world[1, 1], M_OURS_BVH @ R_bvh_spine @ M_OURS_BVH.T,
                               atol=1e-12)
    np.testing.assert_allclose(m.R_parent_joint[:, [2, 4]], np.broadcast_to(np.eye(3),
                               (3, 2, 3, 3)))  # end sites never rotate


def test_axis_map_is_a_proper_rotation_taking_bvh_up_to_our_up():
    np.testing.assert_allclose(M_OURS_BVH @ M_OURS_BVH.T, np.eye(3))
    assert np.linalg.det(M_OURS_BVH) == pytest.approx(1.0)
    np.testing.assert_allclose(M_OURS_BVH @ [0, 1, 0], [0, 0, 1])  # up
    np.testing.assert_allclose(M_OURS_BVH @ [0, 0, 1], [1, 0, 0])  # BVH +z -> our +x


def test_unit_override_and_detection():
    m = read_bvh(FIXTURE, unit_m=1.0)
    assert m.unit_m == 1.0
    np.testing.assert_allclose(m.forward()[1], EXPECTED_P_WORLD * 100, atol=1e-9)
    rest_1p7 = np.array([[0, 0, 0.0], [0, 0, 1.7]])
    for unit in (1.0, 0.01, 0.001, 0.0254, CMU_UNIT):
        assert detect_unit(rest_1p7 / unit) == unit
    # a collapsed rest pose falls back on the motion's standing height
    p_world = np.broadcast_to(rest_1p7 / CM, (4, 2, 3))
    assert detect_unit(np.zeros((2, 3)), p_world) == CM
    with pytest.raises(ValueError, match=r"cannot detect the length unit.*pass unit_m"):
        detect_unit(np.array([[0, 0, 0.0], [0, 0, 7.0]]))
    with pytest.raises(ValueError, match="unit_m"):
        read_bvh(FIXTURE, unit_m=-1.0)


def test_position_channels_on_a_non_root_joint_replace_its_offset(tmp_path):
    text = FIXTURE.read_text().replace(
        "CHANNELS 3 Xrotation Zrotation Yrotation",
        "CHANNELS 4 Yposition Xrotation Zrotation Yrotation")
    lines = text.splitlines()
    # insert a Yposition value (70 cm instead of the 60 cm OFFSET) after the root's six
    for k in (27, 28, 29):
        v = lines[k].split()
        lines[k] = " ".join(v[:6] + ["70"] + v[6:])
    path = tmp_path / "spine_translates.bvh"
    path.write_text("\n".join(lines) + "\n")
    m = read_bvh(path, unit_m=CM)
    assert m.t_parent_joint_m is not None
    np.testing.assert_allclose(m.offsets_m[1], [0, 0, 0.6])  # rest offset kept
    p = m.forward()[1]
    np.testing.assert_allclose(p[0, 1], [0, 0, 1.7], atol=1e-12)
    np.testing.assert_allclose(p[1, 2], EXPECTED_P_WORLD[1, 2] + [0, 0, 0.1], atol=1e-12)
    assert m.frames(1).t_parent_joint_m.shape == (2, 5, 3)
    assert m.resample(4.0).t_parent_joint_m.shape == (5, 5, 3)


def test_frames_slices_every_per_frame_array():
    m = read_bvh(FIXTURE).frames(1, 2)
    assert m.n_frames == 1
    np.testing.assert_allclose(m.forward()[1][0], EXPECTED_P_WORLD[1], atol=1e-12)


# ------------------------------------------------------------------ malformed files

FIXTURE_LINES = FIXTURE.read_text().splitlines()


def _variant(tmp_path: Path, name: str, edit) -> Path:
    lines = list(FIXTURE_LINES)
    edit(lines)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _set(lines, n, text):
    lines[n - 1] = text  # n is a 1-based line number, as in the messages


MALFORMED = [
    ("no_motion.bvh", lambda ls: ls.__delitem__(slice(24, None)), 24,
     "expected a MOTION section"),
    ("short_frame.bvh", lambda ls: _set(ls, 29, "10 100 20 90 0 0 90 90 0 0 90"), 29,
     "expected 12 values on a frame line.*got 11"),
    ("unknown_channel.bvh",
     lambda ls: _set(ls, 9, "CHANNELS 3 Xrotation Wrotation Yrotation"), 9,
     "expected 3 channel names.*got 'Wrotation'"),
    ("bad_number.bvh", lambda ls: _set(ls, 30, "0 100 0 90 9o 0 0 0 0 0 0 0"), 30,
     "expected a finite number as value 5, got '9o'"),
    ("nan_number.bvh", lambda ls: _set(ls, 28, "0 100 0 0 0 nan 0 0 0 0 0 0"), 28,
     "expected a finite number as value 6"),
    ("frames_too_many.bvh", lambda ls: _set(ls, 26, "Frames: 4"), 26,
     "expected 4 frame lines after 'Frames: 4', found 3"),
    ("frames_too_few.bvh", lambda ls: _set(ls, 26, "Frames: 2"), 26,
     "expected 2 frame lines after 'Frames: 2', found 3"),
    ("bad_offset.bvh", lambda ls: _set(ls, 8, "OFFSET 0 sixty 0"), 8,
     "expected an OFFSET number, got 'sixty'"),
    ("no_frame_time.bvh", lambda ls: _set(ls, 27, "Frame Time: 0"), 27,
     "expected 'Frame Time: <seconds> > 0'"),
    ("unbalanced.bvh", lambda ls: ls.__delitem__(23), 23,
     "expected OFFSET, CHANNELS, JOINT, End Site or '}', got the end of the hierarchy"),
    ("bad_keyword.bvh", lambda ls: _set(ls, 15, "JIONT Leg"), 15,
     "expected OFFSET, CHANNELS, JOINT, End Site or '}', got 'JIONT'"),
]


@pytest.mark.parametrize(("name", "edit", "line", "what"), MALFORMED,
                         ids=[m[0] for m in MALFORMED])
def test_malformed_file_names_file_line_and_expectation(tmp_path, name, edit, line, what):
    path = _variant(tmp_path, name, edit)
    with pytest.raises(ValueError, match=re.escape(f"{name}:{line}: ") + what):
        read_bvh(path)


# ------------------------------------------------------------------ resampling


def _synthetic_motion(rng: np.random.Generator, n_frames: int, rate_hz: float,
                      step_rad: float = 0.3) -> BvhMotion:
    """A 2-joint chain with a random smooth-ish walk of rotations and root positions."""
    omega = np.cumsum(rng.normal(scale=step_rad, size=(n_frames, 2, 3)), axis=0)
    return BvhMotion(
        name="synthetic", joint_names=("root", "child"), parents=np.array([-1, 0]),
        is_end_site=np.array([False, False]), offsets_m=np.array([[0, 0, 0], [0, 0, 0.5]]),
        rate_hz=rate_hz, root_position_m=rng.normal(size=(n_frames, 3)),
        R_parent_joint=exp_so3(omega), unit_m=1.0, source="<synthetic>")


def test_slerp_midpoint_is_the_geodesic_midpoint():
    rng = np.random.default_rng(7)
    m = _synthetic_motion(rng, 2, 10.0, step_rad=0.8)
    mid = m.resample(20.0)
    assert mid.n_frames == 3
    R0, R1 = m.R_parent_joint[0], m.R_parent_joint[1]
    geodesic_mid = R0 @ exp_so3(0.5 * log_so3(np.swapaxes(R0, -1, -2) @ R1))
    np.testing.assert_allclose(mid.R_parent_joint[1], geodesic_mid, atol=1e-10)
    np.testing.assert_allclose(mid.root_position_m[1], m.root_position_m.mean(axis=0))


def test_resample_to_the_same_rate_reproduces_the_motion():
    m = _synthetic_motion(np.random.default_rng(3), 25, 120.0)
    same = m.resample(120.0)
    assert same.n_frames == m.n_frames
    np.testing.assert_allclose(same.R_parent_joint, m.R_parent_joint, atol=1e-12)
    np.testing.assert_allclose(same.root_position_m, m.root_position_m, atol=1e-12)


def test_resample_120_to_60_keeps_every_other_frame():
    m = _synthetic_motion(np.random.default_rng(11), 41, 120.0)
    half = m.resample(60.0)
    assert half.n_frames == 21 and half.rate_hz == 60.0
    assert half.duration_s == pytest.approx(m.duration_s)
    np.testing.assert_allclose(half.R_parent_joint, m.R_parent_joint[::2], atol=1e-12)
    np.testing.assert_allclose(half.forward()[1], m.forward()[1][::2], atol=1e-12)
    with pytest.raises(ValueError, match="positive rate"):
        m.resample(0.0)


# ------------------------------------------------------------------ real CMU clips

# file stem: (frames, joints without end sites, unit, family, lead-in frames)
# Lead-ins documented in the data README: 05_01 (frames 0-4 blend in), 01_01 and 13_29
# (frame-0 T-pose). The other Daz clips show the same 5-frame blend; 131_* start in motion.
CLIPS = {
    "walk_normal_cmu05_01": (599, 43, CM, "daz", 5),
    "walk_normal_cmu16_15": (472, 43, CM, "daz", 5),
    "walk_start_stop_cmu131_01": (994, 31, CMU_UNIT, "3dsmax", 0),
    "run_jog_cmu16_36": (190, 43, CM, "daz", 5),
    "dance_modern_cmu05_15": (541, 43, CM, "daz", 5),
    "kick_soccer_ball_cmu10_02": (591, 43, CM, "daz", 5),
    "forward_jumps_turn_around_cmu01_01": (2752, 31, CMU_UNIT, "motionbuilder", 1),
    "hop_start_stop_cmu131_03": (1102, 31, CMU_UNIT, "3dsmax", 0),
    "jumping_jacks_twists_bend_squats_cmu13_29": (4593, 31, CMU_UNIT, "motionbuilder", 1),
}
# (hips, head, left thigh > shin > foot) per skeleton family
FAMILY_JOINTS = {
    "daz": ("hip", "head", ("lThigh", "lShin", "lFoot")),
    "motionbuilder": ("Hips", "Head", ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase")),
    "3dsmax": ("Hips", "Head", ("LeftHip", "LeftKnee", "LeftAnkle", "LeftToe")),
}

_loaded: dict[str, BvhMotion] = {}


def _clip(stem: str) -> BvhMotion:
    if not REAL_BVH.is_dir():
        pytest.skip(f"real BVH data not found at {REAL_BVH} (../shared/data/bvh beside the "
                    "repository); see the data README")
    if stem not in _loaded:
        _loaded[stem] = read_bvh(REAL_BVH / f"{stem}.bvh")
    return _loaded[stem]


@pytest.mark.parametrize("stem", CLIPS)
def test_real_clip_loads_with_readme_facts(stem):
    frames, joints, unit, family, _ = CLIPS[stem]
    m = _clip(stem)
    assert m.n_frames == frames
    assert int((~m.is_end_site).sum()) == joints
    assert m.rate_hz == 120.0
    assert m.unit_m == pytest.approx(unit)
    hips, head, leg = FAMILY_JOINTS[family]
    assert m.joint_names[0] == hips
    chain = [m.index(name) for name in (head, *leg)]
    for parent, child in zip(chain[1:], chain[2:], strict=False):
        assert m.parents[child] == parent
    assert len(set(m.joint_names)) == m.n_joints


@pytest.mark.parametrize("stem", CLIPS)
def test_real_clip_is_upright_on_a_flat_floor(stem):
    *_, family, lead_in = CLIPS[stem]
    m = _clip(stem)
    rest = m.rest_positions()
    height = np.ptp(rest[:, 2])
    # joint-centre heights (head End Site to toe tip): 1.37 m for subject 131, 1.45-1.53 others
    assert 1.3 < height < 2.0
    hips, head, leg = FAMILY_JOINTS[family]
    _, p = m.frames(lead_in).forward()
    z = np.median(p[..., 2], axis=0)
    assert z[m.index(head)] > z[m.index(hips)] + 0.3 > z[m.index(leg[2])] + 0.3
    # floor: lowest point of the feet (joints within 15 cm of the rest pose's lowest) in each
    # 1 s window; constant to within 10 cm (floors tilt 0-2 degrees) and near z = 0
    feet = np.flatnonzero(rest[:, 2] < rest[:, 2].min() + 0.15)
    foot_z = p[:, feet, 2].min(axis=1)
    window = int(m.rate_hz)
    lows = np.array([foot_z[k:k + window].min()
                     for k in range(0, len(foot_z) - window + 1, window // 2)])
    floor = np.median(lows)
    assert -0.05 < floor < 0.12
    assert np.abs(lows - floor).max() < 0.1


@pytest.mark.parametrize("stem", CLIPS)
def test_real_clip_lead_in(stem):
    *_, lead_in = CLIPS[stem]
    m = _clip(stem)
    assert lead_in_frames(m) == lead_in
    trimmed = m.frames(lead_in)
    assert lead_in_frames(trimmed) == 0  # what is left starts in its motion


def test_lead_in_of_a_held_t_pose_and_of_a_clip_without_one():
    m = _clip("forward_jumps_turn_around_cmu01_01").frames(0, 600)
    held = replace(m, R_parent_joint=np.concatenate([m.R_parent_joint[[0, 0, 0]],
                                                     m.R_parent_joint]),
                   root_position_m=np.concatenate([m.root_position_m[[0, 0, 0]],
                                                   m.root_position_m]))
    assert lead_in_frames(held) == 4  # the T-pose held for 4 frames
    assert lead_in_frames(_synthetic_motion(np.random.default_rng(5), 200, 120.0, 0.02)) == 0


def test_drop_lead_in_and_resample_real_clip():
    m = _clip("walk_normal_cmu05_01")
    dropped = read_bvh(REAL_BVH / "walk_normal_cmu05_01.bvh", drop_lead_in=True)
    assert dropped.n_frames == m.n_frames - 5
    np.testing.assert_array_equal(dropped.R_parent_joint, m.R_parent_joint[5:])
    half = m.resample(60.0)
    assert half.n_frames == (m.n_frames - 1) // 2 + 1
    np.testing.assert_allclose(half.R_parent_joint, m.R_parent_joint[::2], atol=1e-9)
