"""Every common BVH skeleton family is matched by name and structure (fgposer.sim.retarget).

Fixtures are generated: a simulated walk written as a BVH of our skeleton, its joints renamed
as each family names them (and, for the families that have them, twist bones added beside
the limbs), then matched and retargeted back."""

import re
import tomllib

import numpy as np
import pytest

from fgposer.errors import FgposerError
from fgposer.io.bvh import read_bvh, write_bvh
from fgposer.sim.retarget import joint_mapping, normalised_name, retarget
from fgposer.sim.walk import WalkParams, make_walk

_LIMBS = ("hip", "knee", "ankle", "toe", "clavicle", "shoulder", "elbow", "wrist")


def _sided(table: dict[str, str], left: str, right: str) -> dict[str, str]:
    return {f"{s}_{joint}": name.format(S=S) for joint, name in table.items()
            for s, S in (("l", left), ("r", right))}


FAMILIES: dict[str, dict[str, str]] = {
    "mixamo": {"pelvis": "mixamorig:Hips", "spine1": "mixamorig:Spine",
               "spine2": "mixamorig:Spine1", "spine3": "mixamorig:Spine2",
               "neck": "mixamorig:Neck", "head": "mixamorig:Head",
               **_sided({"hip": "mixamorig:{S}UpLeg", "knee": "mixamorig:{S}Leg",
                         "ankle": "mixamorig:{S}Foot", "toe": "mixamorig:{S}ToeBase",
                         "clavicle": "mixamorig:{S}Shoulder", "shoulder": "mixamorig:{S}Arm",
                         "elbow": "mixamorig:{S}ForeArm", "wrist": "mixamorig:{S}Hand"},
                        "Left", "Right")},
    "iclone": {"pelvis": "CC_Base_Hip", "spine1": "CC_Base_Waist", "spine2": "CC_Base_Spine01",
               "spine3": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01",
               "head": "CC_Base_Head",
               **_sided({"hip": "CC_Base_{S}_Thigh", "knee": "CC_Base_{S}_Calf",
                         "ankle": "CC_Base_{S}_Foot", "toe": "CC_Base_{S}_ToeBase",
                         "clavicle": "CC_Base_{S}_Clavicle", "shoulder": "CC_Base_{S}_Upperarm",
                         "elbow": "CC_Base_{S}_Forearm", "wrist": "CC_Base_{S}_Hand"},
                        "L", "R")},
    "rokoko": {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2",
               "neck": "Neck", "head": "Head",
               **_sided({"hip": "{S}Thigh", "knee": "{S}Shin", "ankle": "{S}Foot",
                         "toe": "{S}Toe", "clavicle": "{S}Shoulder", "shoulder": "{S}Arm",
                         "elbow": "{S}ForeArm", "wrist": "{S}Hand"}, "Left", "Right")},
    "xsens_mvn": {"pelvis": "Hips", "spine1": "Chest", "spine2": "Chest3", "spine3": "Chest4",
                  "neck": "Neck", "head": "Head",
                  **_sided({"hip": "{S}Hip", "knee": "{S}Knee", "ankle": "{S}Ankle",
                            "toe": "{S}Toe", "clavicle": "{S}Collar",
                            "shoulder": "{S}Shoulder", "elbow": "{S}Elbow",
                            "wrist": "{S}Wrist"}, "Left", "Right")},
    "noitom": {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine3",
               "neck": "Neck", "head": "Head",
               **_sided({"hip": "{S}UpLeg", "knee": "{S}Leg", "ankle": "{S}Foot",
                         "toe": "{S}ToeBase", "clavicle": "{S}Shoulder", "shoulder": "{S}Arm",
                         "elbow": "{S}ForeArm", "wrist": "{S}Hand"}, "Left", "Right")},
    "unreal": {"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02",
               "spine3": "spine_03", "neck": "neck_01", "head": "head",
               **_sided({"hip": "thigh_{S}", "knee": "calf_{S}", "ankle": "foot_{S}",
                         "toe": "ball_{S}", "clavicle": "clavicle_{S}",
                         "shoulder": "upperarm_{S}", "elbow": "lowerarm_{S}",
                         "wrist": "hand_{S}"}, "l", "r")},
    "smpl": {"pelvis": "Pelvis", "spine1": "Spine1", "spine2": "Spine2", "spine3": "Spine3",
             "neck": "Neck", "head": "Head",
             **_sided({"hip": "{S}_Hip", "knee": "{S}_Knee", "ankle": "{S}_Ankle",
                       "toe": "{S}_Foot", "clavicle": "{S}_Collar", "shoulder": "{S}_Shoulder",
                       "elbow": "{S}_Elbow", "wrist": "{S}_Wrist"}, "L", "R")},
    "cmu_asf": {"pelvis": "root", "spine1": "lowerback", "spine2": "upperback",
                "spine3": "thorax",
                "neck": "lowerneck", "head": "head",
                **_sided({"hip": "{S}femur", "knee": "{S}tibia", "ankle": "{S}foot",
                          "toe": "{S}toes", "clavicle": "{S}clavicle", "shoulder": "{S}humerus",
                          "elbow": "{S}radius", "wrist": "{S}wrist"}, "l", "r")},
    "daz": {"pelvis": "hip", "spine1": "abdomen", "spine3": "chest", "neck": "neck",
            "head": "head",
            **_sided({"hip": "{S}Thigh", "knee": "{S}Shin", "ankle": "{S}Foot",
                      "toe": "{S}Toe", "clavicle": "{S}Collar", "shoulder": "{S}Shldr",
                      "elbow": "{S}ForeArm", "wrist": "{S}Hand"}, "l", "r")},
    "3dsmax_biped": {"pelvis": "Bip01 Pelvis", "spine1": "Bip01 Spine",
                     "spine2": "Bip01 Spine1", "spine3": "Bip01 Spine2", "neck": "Bip01 Neck",
                     "head": "Bip01 Head",
                     **_sided({"hip": "Bip01 {S} Thigh", "knee": "Bip01 {S} Calf",
                               "ankle": "Bip01 {S} Foot", "toe": "Bip01 {S} Toe0",
                               "clavicle": "Bip01 {S} Clavicle",
                               "shoulder": "Bip01 {S} UpperArm", "elbow": "Bip01 {S} Forearm",
                               "wrist": "Bip01 {S} Hand"}, "L", "R")},
}
# the twist and share bones some families put beside a limb bone: (family, beside, name)
TWISTS = {
    "iclone": [("l_hip", "CC_Base_L_ThighTwist01"), ("l_knee", "CC_Base_L_CalfTwist01"),
               ("r_hip", "CC_Base_R_ThighTwist01"), ("l_toe", "CC_Base_L_ToeBaseShareBone"),
               ("l_shoulder", "CC_Base_L_UpperarmTwist01")],
    "unreal": [("l_hip", "thigh_twist_01_l"), ("r_knee", "calf_twist_01_r"),
               ("l_shoulder", "upperarm_twist_01_l")],
}


@pytest.fixture(scope="module")
def walk():
    return make_walk(WalkParams(duration_s=6.0))


def _our_bvh(walk, path) -> str:
    write_bvh(path, walk.skeleton, walk.T_world_pelvis, walk.q, 60.0, unit="cm")
    return path.read_text()


def _rename(text: str, names: dict[str, str]) -> str:
    def sub(match):
        kind, name = match.group(1), match.group(2)
        return f"{kind} {names.get(name, name)}"

    return re.sub(r"^(\s*(?:ROOT|JOINT)) (\S+)$", sub, text, flags=re.MULTILINE)


def _add_twists(text: str, family: str) -> str:
    """A twist bone (no channels' worth of motion: zero rotations) as the first child of each
    named bone, with a small offset along it; its channels are appended as zeros."""
    lines = text.splitlines()
    extra = 0
    for beside, name in TWISTS.get(family, []):
        theirs = FAMILIES[family][beside]
        i = next(k for k, line in enumerate(lines) if line.strip() == f"JOINT {theirs}")
        pad = lines[i][: len(lines[i]) - len(lines[i].lstrip())] + "  "
        block = [f"{pad}JOINT {name}", f"{pad}{{", f"{pad}  OFFSET 0.000000 -1.000000 0.000000",
                 f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation", f"{pad}  End Site",
                 f"{pad}  {{", f"{pad}    OFFSET 0.000000 -1.000000 0.000000", f"{pad}  }}",
                 f"{pad}}}"]
        lines[i + 4:i + 4] = block  # after JOINT, {, OFFSET, CHANNELS
        extra += 3
    # a twist bone's channels sit inside its parent's subtree, so their columns come right
    # after the parent's; zero rotations anywhere in that subtree are the same motion only if
    # placed where the reader expects them: rebuild the rows with the reader's column order
    motion = lines.index("MOTION")
    if extra:
        head = "\n".join(lines[:motion])
        order = re.findall(r"^\s*(?:ROOT|JOINT) (.+)$", head, flags=re.MULTILINE)
        twist_names = {n for _, n in TWISTS[family]}
        rows = []
        for row in lines[motion + 3:]:
            values = row.split()
            out, k = [], 0
            for name in order:
                n = 6 if k == 0 and not out else 3
                if name in twist_names:
                    out += ["0.000000"] * 3
                else:
                    out += values[k:k + n]
                    k += n
            rows.append(" ".join(out))
        lines[motion + 3:] = rows
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("family", list(FAMILIES))
def test_each_family_is_matched_and_retargeted(walk, tmp_path, family):
    text = _our_bvh(walk, tmp_path / "ours.bvh")
    names = FAMILIES[family]
    path = tmp_path / f"{family}.bvh"
    path.write_text(_add_twists(_rename(text, names), family))
    bvh = read_bvh(path)
    mapping = joint_mapping(bvh)
    for joint, theirs in names.items():
        assert mapping.get(joint) == theirs, (family, joint, mapping.get(joint))
    motion, report = retarget(bvh)
    # the figure is ours renamed: the retargeted joints are where the walk's are
    assert report.joint_error_cm_mean < 2.0, report
    assert abs(motion.skeleton.height_m - walk.skeleton.height_m) < 0.05


def test_legs_are_found_by_the_hierarchy_when_names_are_odd(walk, tmp_path):
    text = _our_bvh(walk, tmp_path / "ours.bvh")
    odd = {name: f"Bone.{k:03d}" for k, name in enumerate(walk.skeleton.joint_names)}
    path = tmp_path / "odd.bvh"
    path.write_text(_rename(text, odd))
    mapping = joint_mapping(read_bvh(path))
    for joint in ("pelvis", "l_hip", "l_knee", "l_ankle", "l_toe", "r_hip", "r_knee",
                  "r_ankle", "r_toe"):
        assert mapping[joint] == odd[joint], joint


def test_an_unmatched_figure_lists_its_joints_and_writes_a_template(tmp_path):
    path = tmp_path / "snake.bvh"
    path.write_text("HIERARCHY\nROOT Base\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition "
                    "Yposition Zposition Zrotation Xrotation Yrotation\n  JOINT Seg1\n  {\n"
                    "    OFFSET 0 40 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
                    "    End Site\n    {\n      OFFSET 0 130 0\n    }\n  }\n}\nMOTION\n"
                    "Frames: 2\nFrame Time: 0.0166667\n" + "0 0 0 0 0 0 0 0 0\n" * 2)
    template = tmp_path / "snake.mapping.toml"
    with pytest.raises(FgposerError) as err:
        joint_mapping(read_bvh(path, unit_m=0.01), template=template)
    message = str(err.value)
    assert "found no BVH joint for" in message and "Base, Seg1" in message
    assert str(template) in message
    text = template.read_text()
    assert "# the BVH's joints: Base, Seg1" in text and '# l_hip = ""  # required' in text
    assert tomllib.loads(text) == {"joints": {}}


def test_normalised_names():
    assert normalised_name("mixamorig:LeftUpLeg") == "leftupleg"
    assert normalised_name("CC_Base_L_Thigh") == normalised_name("L Thigh") == "lthigh"
    assert normalised_name("Bip01 L Calf") == "lcalf"
    assert np.array_equal([normalised_name("thigh_l")], ["thighl"])
