"""Skeleton construction: size, scaling with height, ROM table, names and layouts."""

import numpy as np
import pytest

from fgposer.body import JOINT_NAMES, LAYOUTS, Skeleton, canonical_segment, forward_kinematics
from fgposer.body.anthropometry import RATIOS


def test_size_matches_the_design():
    skel = Skeleton.from_height(1.75)
    assert skel.n_joints == 22 and skel.n_dof == 47
    assert skel.joint_names == JOINT_NAMES and skel.parents[0] == -1
    kinds = dict(zip(skel.joint_names, skel.joint_kind, strict=True))
    assert kinds["pelvis"] == "root" and kinds["l_shoulder"] == kinds["r_shoulder"] == "expmap"
    dof_per_joint = np.bincount(skel.dof_joint, minlength=skel.n_joints)
    assert dof_per_joint[skel.joint_index("l_knee")] == 1
    assert dof_per_joint[skel.joint_index("l_ankle")] == 2
    assert dof_per_joint[skel.joint_index("l_hip")] == 3
    np.testing.assert_allclose(np.linalg.norm(skel.dof_axes, axis=1), 1.0)


@pytest.mark.parametrize("height_m", [1.50, 1.75, 1.95])
def test_dimensions_scale_with_height(height_m):
    skel = Skeleton.from_height(height_m)
    T = np.eye(4)
    T[2, 3] = skel.standing_root_height()
    pose = forward_kinematics(skel, T, skel.zero_pose())
    p = {n: pose.p_world_joint[i] for i, n in enumerate(skel.joint_names)}
    H = height_m
    assert np.linalg.norm(p["l_elbow"] - p["l_shoulder"]) == pytest.approx(RATIOS["upper_arm"] * H)
    assert np.linalg.norm(p["l_wrist"] - p["l_elbow"]) == pytest.approx(RATIOS["forearm"] * H)
    assert np.linalg.norm(p["l_knee"] - p["l_hip"]) == pytest.approx(RATIOS["thigh"] * H)
    assert np.linalg.norm(p["l_ankle"] - p["l_knee"]) == pytest.approx(RATIOS["shank"] * H)
    assert p["l_ankle"][2] == pytest.approx(RATIOS["ankle_height"] * H)
    heel, _, toe = pose.points_world(*skel.sole_points("l"))
    assert toe[0] - heel[0] == pytest.approx(RATIOS["foot_length"] * H)
    head_top = pose.points_world(*skel.points(["head_top"]))[0]
    assert head_top[2] == pytest.approx(H)


def test_segment_scale_overrides_one_segment():
    base = Skeleton.from_height(1.75)
    longer = Skeleton.from_height(1.75, segment_scale={"l_shank": 1.1})
    k = base.joint_index("l_ankle")  # the shank is the bone between knee and ankle
    np.testing.assert_allclose(longer.offsets[k], 1.1 * base.offsets[k])
    np.testing.assert_allclose(np.delete(longer.offsets, k, 0), np.delete(base.offsets, k, 0))
    foot = Skeleton.from_height(1.75, segment_scale={"l_foot": 1.1})
    np.testing.assert_allclose(foot.sole_points("l")[1][0], 1.1 * base.sole_points("l")[1][0])
    np.testing.assert_allclose(foot.sole_points("r")[1], base.sole_points("r")[1])


@pytest.mark.parametrize("height_m", [0.2, 3.0, float("nan")])
def test_implausible_height_is_rejected(height_m):
    with pytest.raises(ValueError, match="height_m: expected a standing height"):
        Skeleton.from_height(height_m)


def test_rom_comes_from_the_config_table():
    skel = Skeleton.from_height(1.75)
    lo, hi = np.rad2deg(skel.rom_rad[skel.dof_index("l_knee_flexion")])
    assert (lo, hi) == pytest.approx((-5, 140))
    lo, hi = np.rad2deg(skel.rom_rad[skel.dof_index("r_hip_flexion")])
    assert (lo, hi) == pytest.approx((-30, 120))
    assert (skel.rom_rad[:, 0] < skel.rom_rad[:, 1]).all()
    # the T-pose is inside the normal range of every DoF
    assert ((skel.rom_rad[:, 0] <= 0) & (skel.rom_rad[:, 1] >= 0)).all()


def test_rom_table_errors_name_the_entry(tmp_path):
    with pytest.raises(ValueError, match=r"no range of motion for DoF 'spine1_flexion'"):
        Skeleton.from_height(1.75, rom={})
    bad = tmp_path / "rom.toml"
    bad.write_text("[knee]\nflexion = [140, -5]\n")
    with pytest.raises(ValueError, match=r"rom.toml: .*no range of motion|rom.toml: \[knee\]"):
        Skeleton.from_height(1.75, rom=bad)
    table = {"knee": {"flexion": "wide"}}
    with pytest.raises(ValueError, match=r"\[knee\] flexion: expected \[min_deg, max_deg\]"):
        Skeleton.from_height(1.75, rom={**_full_table(), **table})


def _full_table():
    from fgposer.config import config_path, load_toml
    return load_toml(config_path("rom.toml"))


def test_segment_aliases():
    assert canonical_segment("l_thigh") == "l_hip"
    assert canonical_segment("sternum") == "spine3"
    assert canonical_segment("r_knee") == "r_knee"
    with pytest.raises(ValueError, match="unknown body segment 'l_fot'"):
        canonical_segment("l_fot")


def test_layout_sizes():
    assert {name: layout.n for name, layout in LAYOUTS.items()} == {
        "coco17": 17, "body25": 25, "body25b": 25, "blazepose33": 33, "halpe26": 26, "coco23": 23}
    assert LAYOUTS["body25"].names[21] == "LHeel" and LAYOUTS["body25"].names[8] == "MidHip"
    assert LAYOUTS["blazepose33"].names[31] == "left_foot_index"
    sigma = dict(zip(LAYOUTS["coco17"].names, LAYOUTS["coco17"].oks_sigma, strict=True))
    assert sigma["nose"] == 0.026 and sigma["left_hip"] == 0.107
    with pytest.raises(ValueError, match="unknown keypoint layout 'coco18'"):
        Skeleton.from_height(1.75).keypoints("coco18")
