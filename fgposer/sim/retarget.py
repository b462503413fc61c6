"""Retargeting: a BVH motion becomes a Motion of our Skeleton.

1. **Names.** Each of our joints is matched to a BVH joint by a list of names used by the
   common skeleton families (Daz ``hip/lThigh/lShin``, CMU/cgspeed MotionBuilder
   ``Hips/LeftUpLeg/LeftLeg``, 3dsMax ``Hips/LeftHip/LeftKnee``, ASF ``lfemur/ltibia``,
   Mixamo ``mixamorig:LeftUpLeg``, ...), case-insensitively; a TOML file can override it
   (``[joints] l_hip = "MyThigh"``). Our joints without a match (e.g. the toes of a Daz figure)
   keep their regularised angles.
2. **Body.** Our Skeleton is built for the BVH figure: height from its head-to-ankle span,
   limb segments scaled to the BVH's own lengths (``Skeleton.from_height(segment_scale=...)``).
3. **Rest alignment.** In the BVH's reference pose each matched bone points along some
   direction; the constant rotation ``D_j`` taking our T-pose bone onto it (smallest rotation
   of the bone direction, after the figure's facing) relates the frames for all time:
   ``R_world_ourbone(t) = R_world_bvhbone(t) @ D_j``. The reference pose is the zero pose
   when the figure stands in it (every family that rests in a T- or A-pose); a skeleton whose
   zero pose is not a standing figure (iClone / Character Creator: each bone along its own
   +Y, the legs pointing up) is referenced to its most upright, straight-legged frame
   (:func:`reference_pose`).
4. **Fit.** Per frame, damped Gauss-Newton on the root pose and the 47 joint angles matches
   those bone orientations and the matched joint positions, warm-started from the previous
   frame, with our analytic FK Jacobians.
5. **Floor.** The floor plane is fitted to the lowest sole points while the feet are down and
   the motion is levelled and shifted so that it is z = 0.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from fgposer.body import JOINT_NAMES, Skeleton, forward_kinematics
from fgposer.body.anthropometry import ASSUMED, RATIOS
from fgposer.body.kinematics import lowest_point
from fgposer.config import load_config
from fgposer.errors import FgposerError
from fgposer.factors.joint_limits import rom_residual
from fgposer.geometry import angle_between, exp_so3, log_so3
from fgposer.io.bvh import BvhMotion
from fgposer.sim.motion import Motion

# our joint -> BVH names, most specific first. Resolved in this order; a BVH joint is used
# once, so "LeftShoulder" is the upper arm only where no "LeftArm" claimed the role.
_SIDE_NAMES: dict[str, tuple[str, ...]] = {
    "hip": ("{s}Thigh", "{S}UpLeg", "{S}Hip", "{s}femur", "{S}Thigh", "{S}_Thigh",
            "{S}UpperLeg", "{s}_hip", "thigh_{s}"),
    "knee": ("{s}Shin", "{S}Leg", "{S}Knee", "{s}tibia", "{S}Shin", "{S}LowerLeg",
             "{s}_knee", "calf_{s}", "{S}_Calf"),
    # an Ankle before a Foot: SMPL's L_Foot is the toe joint, below its L_Ankle
    "ankle": ("{S}Ankle", "{s}_ankle", "{s}Foot", "{S}Foot", "{s}foot", "foot_{s}",
              "{S}_Foot"),
    "toe": ("{S}ToeBase", "{S}Toe", "{s}toes", "{S}Toes", "{s}Toe", "{s}_toe", "toe_{s}",
            "{S}_ToeBase", "ball_{s}", "{S}Toe0", "{S}_Foot", "{S}Toe_End"),
    "shoulder": ("{s}Shldr", "{S}Arm", "{S}UpperArm", "{s}humerus", "{S}UpArm",
                 "{S}Shoulder", "{s}_shoulder", "upperarm_{s}", "{S}_Upperarm"),
    "elbow": ("{s}ForeArm", "{S}ForeArm", "{S}Elbow", "{s}radius", "{S}LowerArm",
              "{s}_elbow", "lowerarm_{s}", "{S}_Forearm"),
    "wrist": ("{s}Hand", "{S}Hand", "{S}Wrist", "{s}hand", "{s}wrist", "{s}_wrist", "hand_{s}",
              "{S}_Hand"),
    "clavicle": ("{s}Collar", "{S}Collar", "{S}_Collar", "{S}Shoulder", "{s}clavicle",
                 "{S}Clavicle", "clavicle_{s}", "{S}_Clavicle"),
}
_MIDLINE_NAMES: dict[str, tuple[str, ...]] = {
    "pelvis": ("hip", "Hips", "pelvis", "Pelvis", "root", "Root", "Hip"),
    # "Spine1" is the lowest spine bone in SMPL (Spine1-3) but the second in Mixamo (Spine,
    # Spine1, Spine2) and Noitom (Spine-Spine3): the top one is matched first, the lowest last
    "spine1": ("abdomen", "LowerBack", "lowerback", "Spine", "spine", "Waist", "spine_01",
               "Abdomen", "Spine1", "Chest"),
    "spine2": ("Chest", "Chest3", "Spine1", "spine_02", "upperback", "Spine2", "Spine01"),
    "spine3": ("Chest4", "chest", "Chest2", "Spine3", "Spine2", "Spine1", "thorax",
               "upperback", "spine_03", "Spine02"),
    "neck": ("lowerneck", "neck", "Neck", "neck_01", "NeckTwist01"),
    "head": ("head", "Head"),
}
_ORDER = ("pelvis", "spine1", "spine3", "spine2", "neck", "head",
          *(f"{s}_{j}" for j in ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "wrist",
                                 "clavicle") for s in ("l", "r")))
_SIDES = {"l": ("l", "Left", "L"), "r": ("r", "Right", "R")}
# joints that every family places at the joint centre (spine joints differ between families)
POSITION_JOINTS = ("hip", "knee", "ankle", "shoulder", "elbow", "wrist", "head")


def _candidates(joint: str) -> list[str]:
    if joint in _MIDLINE_NAMES:
        return list(_MIDLINE_NAMES[joint])
    side, base = joint.split("_", 1)
    out = []
    for pattern in _SIDE_NAMES[base]:
        for s, S in ((_SIDES[side][0], _SIDES[side][1]), (_SIDES[side][0], _SIDES[side][2])):
            out.append(pattern.format(s=s, S=S))
    out += [f"mixamorig:{_SIDES[side][1]}{n}" for n in
            {"hip": ["UpLeg"], "knee": ["Leg"], "ankle": ["Foot"], "toe": ["ToeBase"],
             "shoulder": ["Arm"], "elbow": ["ForeArm"], "wrist": ["Hand"],
             "clavicle": ["Shoulder"]}[base]]
    return out


# namespace prefixes of exporters, taken off a BVH joint's name before matching (an
# "ns:" namespace such as Mixamo's "mixamorig:", Reallusion's CC_Base_, 3ds Max's "Bip01 ",
# Unreal's and Rokoko's none)
_PREFIX = re.compile(r"^(?:.*:)?(?:CC_Base_|Bip0*1[ _]?|Biped_|Character1_|DEF[-_])?",
                     re.IGNORECASE)
_SEPARATORS = re.compile(r"[\s_.\-]+")


def normalised_name(name: str) -> str:
    """A joint name as matched: exporter prefix off, case and separators ignored
    (``"mixamorig:Left_Up Leg"`` -> ``"leftupleg"``)."""
    return _SEPARATORS.sub("", _PREFIX.sub("", name)).lower()


def _by_hierarchy(bvh: BvhMotion) -> dict[str, str]:
    """The legs from the hierarchy alone: the two chains that hang furthest below the root
    at rest, hip, knee, ankle (and toe) by depth, the left one on the figure's +y (BVH +X).
    Empty when there are not two chains of at least three joints going down."""
    rest = bvh.rest_positions()
    height = float(np.ptp(rest[:, 2])) or 1.0
    children = {j: [c for c in range(bvh.n_joints) if bvh.parents[c] == j]
                for j in range(bvh.n_joints)}

    def chain(j: int) -> list[int]:
        out = [j]
        while children[out[-1]]:
            # follow the child furthest down (the leg, not a twist or share bone beside it)
            out.append(min(children[out[-1]], key=lambda c: rest[c, 2]))
        return [k for k in out if not bvh.is_end_site[k]]

    chains = {j: chain(j) for j in range(1, bvh.n_joints) if not bvh.is_end_site[j]}
    # a leg starts at a joint below which the chain drops by more than a third of the height
    starts = [j for j, c in chains.items() if rest[c[-1], 2] < rest[j, 2] - height / 3
              and rest[bvh.parents[j], 2] > rest[j, 2] - 0.02 * height]
    legs = []
    for j in sorted(starts, key=lambda j: bvh.parents[j]):
        if any(j in chains[k] for k in legs) or any(k in chains[j] for k in legs):
            continue
        legs.append(j)
    if len(legs) != 2:
        return {}
    out = {}
    for side, j in zip(("r", "l"), sorted(legs, key=lambda j: rest[j, 1]), strict=True):
        joints = chains[j]
        if len(joints) < 3:
            return {}
        for name, k in zip(("hip", "knee", "ankle", "toe"), joints, strict=False):
            out[f"{side}_{name}"] = bvh.joint_names[k]
    root = next(j for j in range(bvh.n_joints) if bvh.parents[j] < 0)
    out["pelvis"] = bvh.joint_names[root]
    return out


REQUIRED_JOINTS = ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")


def _joint_names(bvh: BvhMotion) -> list[str]:
    """The BVH's joints, End Sites left out (what a mapping can name)."""
    return [n for n, end in zip(bvh.joint_names, bvh.is_end_site, strict=True) if not end]


def mapping_template(bvh: BvhMotion, mapping: dict[str, str]) -> str:
    """A ``[joints]`` mapping TOML for ``bvh``: every joint of ours, matched ones filled in,
    the others commented out, and the BVH's joint names listed to choose from."""
    lines = [f"# joint mapping for {bvh.source}: our joint = \"the BVH joint\"",
             "# the BVH's joints: " + ", ".join(_joint_names(bvh)), "[joints]"]
    for joint in JOINT_NAMES:
        if joint in mapping:
            lines.append(f'{joint} = "{mapping[joint]}"')
        else:
            lines.append(f'# {joint} = ""' + ("  # required" if joint in REQUIRED_JOINTS
                                              else ""))
    return "\n".join(lines) + "\n"


def joint_mapping(bvh: BvhMotion, overrides: dict[str, str] | None = None,
                  template: str | Path | None = None) -> dict[str, str]:
    """Our joint name -> BVH joint name, for every joint that has a match.

    Matched by the names of the common families (:data:`_SIDE_NAMES`,
    :data:`_MIDLINE_NAMES`) after :func:`normalised_name` (prefix, case and separators off);
    legs the names do not find are taken from the hierarchy (:func:`_by_hierarchy`).
    ``overrides`` come first. When the pelvis, hips, knees or ankles stay unmatched:
    FgposerError listing the BVH's joints, after writing :func:`mapping_template` to
    ``template`` when given."""
    overrides = overrides or {}
    present: dict[str, str] = {}
    for name in bvh.joint_names:
        present.setdefault(normalised_name(name), name)
    used, mapping = set(), {}
    for joint, name in overrides.items():
        if joint not in JOINT_NAMES:
            raise FgposerError(f"joint mapping: {joint!r} is not one of our joints")
        if name not in bvh.joint_names:
            raise FgposerError(f"joint mapping: {joint} = {name!r}: no such joint in "
                             f"{bvh.source}")
        mapping[joint] = name
        used.add(name)
    for joint in _ORDER:
        if joint in mapping:
            continue
        for candidate in _candidates(joint):
            name = present.get(normalised_name(candidate))
            if name is not None and name not in used:
                mapping[joint] = name
                used.add(name)
                break
    if any(j not in mapping for j in REQUIRED_JOINTS[1:]):
        for joint, name in _by_hierarchy(bvh).items():
            if joint not in mapping and name not in used:
                mapping[joint] = name
                used.add(name)
    missing = [j for j in REQUIRED_JOINTS if j not in mapping]
    if missing:
        where = ""
        if template is not None:
            from fgposer.io.atomic import write_text_atomic

            write_text_atomic(template, mapping_template(bvh, mapping))
            where = f"; wrote a mapping template to fill in: {template} (pass it with --mapping)"
        raise FgposerError(f"{bvh.source}: found no BVH joint for {', '.join(missing)} among "
                           f"its joints {', '.join(_joint_names(bvh))}{where}")
    return mapping


def load_mapping(path: str | Path) -> dict[str, str]:
    """Read a mapping override: TOML ``[joints]`` table of our joint name = BVH joint name,
    in the file's order. ConfigError naming the file and the key for anything else: another
    table or key, a key that is not one of our joints, a value that is not a string."""
    top = load_config(path)
    joints = top.table("joints")
    top.finish()
    names = {joint: joints.get(joint, str, None, expected='a BVH joint name ("TheirName")')
             for joint in JOINT_NAMES}
    joints.finish()
    return {joint: names[joint] for joint in joints.keys()}


# --------------------------------------------------------------------------- the body


def _child_of(skel: Skeleton, joint: int) -> int | None:
    """The child joint that gives a bone its direction (spine for the pelvis: none)."""
    name = skel.joint_names[joint]
    table = {"spine1": "spine2", "spine2": "spine3", "spine3": "neck", "neck": "head",
             "l_clavicle": "l_shoulder", "r_clavicle": "r_shoulder"}
    for side in ("l", "r"):
        table.update({f"{side}_hip": f"{side}_knee", f"{side}_knee": f"{side}_ankle",
                      f"{side}_ankle": f"{side}_toe", f"{side}_shoulder": f"{side}_elbow",
                      f"{side}_elbow": f"{side}_wrist"})
    return skel.joint_names.index(table[name]) if name in table else None


def _standing_score(p: np.ndarray, idx: dict[str, int]) -> np.ndarray:
    """How far (F,) poses ``p`` (F, J, 3) are from standing: 0 when both legs are straight and
    vertical and the trunk is upright; each term is 1 - cos of a bone against the vertical."""
    def cos_down(a: str, b: str) -> np.ndarray:
        v = p[:, idx[b]] - p[:, idx[a]]
        return -v[:, 2] / np.maximum(np.linalg.norm(v, axis=-1), 1e-9)
    score = sum(1.0 - cos_down(f"{s}_{a}", f"{s}_{b}") for s in ("l", "r")
                for a, b in (("hip", "knee"), ("knee", "ankle")))
    if "head" in idx:
        score = score + (1.0 + cos_down("pelvis", "head"))
    return score


def reference_pose(bvh: BvhMotion, mapping: dict[str, str],
                   forward: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray, int | None]:
    """The BVH pose our T-pose is aligned to: ``(R_world (J, 3, 3), p_world (J, 3) root at the
    origin, frame)``. The zero pose (frame None) when the figure stands in it (both legs within
    25 degrees of straight down, the head above the pelvis), else the motion's most standing
    frame by :func:`_standing_score`. ``forward``: ``bvh.forward()`` when the caller has it."""
    idx = {ours: bvh.index(theirs) for ours, theirs in mapping.items()}
    rest = bvh.rest_positions()
    if _standing_score(rest[None], idx)[0] < 4 * (1 - np.cos(np.radians(25))):
        return np.broadcast_to(np.eye(3), (bvh.n_joints, 3, 3)), rest, None
    R, p = bvh.forward() if forward is None else forward
    frame = int(np.argmin(_standing_score(p, idx)))
    return R[frame], p[frame] - p[frame, 0], frame


def fit_skeleton(bvh: BvhMotion, mapping: dict[str, str],
                 reference: tuple | None = None) -> Skeleton:
    """Our Skeleton sized to the BVH figure (height and limb lengths) in its reference pose
    (``reference``: what :func:`reference_pose` gives, computed here when None)."""
    rest = (reference or reference_pose(bvh, mapping))[1]
    pos = {ours: rest[bvh.index(theirs)] for ours, theirs in mapping.items()}
    ankle_z = 0.5 * (pos["l_ankle"][2] + pos["r_ankle"][2])
    if "head" in pos:
        span = pos["head"][2] - ankle_z
        ours = (RATIOS["hip_height"] + RATIOS["lower_trunk"] + RATIOS["middle_trunk"]
                + RATIOS["upper_trunk"] + ASSUMED["neck_length"] - RATIOS["ankle_height"])
    else:  # legs only: hip height
        span = 0.5 * (pos["l_hip"][2] + pos["r_hip"][2]) - ankle_z
        ours = RATIOS["hip_height"] - RATIOS["ankle_height"]
    height = float(np.clip(span / ours, 0.5, 2.5))
    base = Skeleton.from_height(height)
    offsets = base.offsets.copy()
    # hip and shoulder widths: the lateral offsets of the hips and of the clavicles' ends
    if "l_hip" in pos and "r_hip" in pos:
        half = 0.5 * np.linalg.norm(pos["l_hip"] - pos["r_hip"])
        for side, sign in (("l", 1.0), ("r", -1.0)):
            offsets[base.joint_index(f"{side}_hip"), 1] = sign * half
    if "l_shoulder" in pos and "r_shoulder" in pos:
        half = 0.5 * np.linalg.norm(pos["l_shoulder"] - pos["r_shoulder"])
        for side, sign in (("l", 1.0), ("r", -1.0)):
            sc = offsets[base.joint_index(f"{side}_clavicle"), 1]
            offsets[base.joint_index(f"{side}_shoulder"), 1] = sign * max(half - abs(sc), 0.02)
    scale = {}
    for side in ("l", "r"):
        for parent, child in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"),
                              ("elbow", "wrist")):
            a, b = f"{side}_{parent}", f"{side}_{child}"
            if a in pos and b in pos:
                theirs = np.linalg.norm(pos[b] - pos[a])
                mine = np.linalg.norm(base.offsets[base.joint_index(b)])
                scale[a] = float(np.clip(theirs / mine, 0.7, 1.4))
    # the trunk: the shoulders' height above the pelvis, then the head's above the neck
    # (families differ here most: a short ASF thorax, a long Daz chest); otherwise the fit
    # reaches the BVH's shoulders by bending our spine into a zigzag
    z = {j: base.offsets[base.joint_index(j), 2] for j in
         ("spine1", "spine2", "spine3", "neck", "head", "l_clavicle", "l_shoulder")}
    # heights from where our pelvis joint will sit: at the BVH's hips less our hips' offset
    # (families put their root anywhere from the hip joints' height to 10 cm above them)
    root_z = pos["pelvis"][2]
    if "l_hip" in pos and "r_hip" in pos:
        root_z = (0.5 * (pos["l_hip"][2] + pos["r_hip"][2])
                  - base.offsets[base.joint_index("l_hip"), 2])
    if all(k in pos for k in ("l_shoulder", "r_shoulder")):
        theirs = 0.5 * (pos["l_shoulder"][2] + pos["r_shoulder"][2]) - root_z
        fixed = z["spine1"] + z["l_shoulder"]
        trunk = float(np.clip((theirs - fixed) / (z["spine2"] + z["spine3"] + z["l_clavicle"]),
                              0.7, 1.4))
        scale.update(spine1=trunk, spine2=trunk, spine3=trunk)
        if "head" in pos:
            neck_z = z["spine1"] + trunk * (z["spine2"] + z["spine3"] + z["neck"])
            head = (pos["head"][2] - root_z - neck_z) / z["head"]
            scale["neck"] = float(np.clip(head, 0.6, 1.6))
    scaled = Skeleton.from_height(height, segment_scale=scale)
    widths = [base.joint_index(f"{s}_{j}") for s in ("l", "r") for j in ("hip", "shoulder")]
    new_offsets = scaled.offsets.copy()
    new_offsets[widths] = offsets[widths]
    return replace(scaled, offsets=new_offsets)


def _smallest_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) taking unit vector a onto unit vector b by the shortest arc."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        other = np.eye(3)[np.argmin(np.abs(a))]
        axis = np.cross(a, other)
        return exp_so3(np.pi * axis / np.linalg.norm(axis))
    return exp_so3(axis / s * np.arctan2(s, c))


_TRUNK = ("spine1", "spine2", "spine3")
_SPLIT = (*_TRUNK, "neck", "head")  # chains whose bones families split differently
W_SPLIT = 0.05  # pull of a trunk or neck DoF to neutral, per its half range of motion


def _chest(bvh: BvhMotion, names: dict[str, str]) -> str | None:
    """The BVH's top trunk bone: the parent of its neck (else of its head, else of its
    clavicles), when that is not the pelvis."""
    for joint in ("neck", "head", "l_clavicle", "r_clavicle"):
        if joint in names:
            parent = bvh.parents[bvh.index(names[joint])]
            if parent >= 0 and bvh.joint_names[parent] != names["pelvis"]:
                return bvh.joint_names[parent]
    return None


def orientation_targets(bvh: BvhMotion, names: dict[str, str]) -> dict[str, str]:
    """Our joint -> the BVH joint whose bone orientation it follows.

    The limbs follow their matched bones. The trunk and the neck do not bone by bone:
    families split the spine at different heights and in different numbers (one ASF thorax
    for our three joints, a Daz abdomen and chest, cgspeed's lowerback, Chest and Chest2), and
    a capture's solver often counter-rotates neighbouring spine bones. Only the top of each
    chain is followed: our spine3 the BVH's top trunk bone (:func:`_chest`), our head the BVH's
    head; between them and the pelvis the bend is split by the range of motion (``retarget``).
    """
    out = {o: t for o, t in names.items() if o not in _SPLIT}
    chest = _chest(bvh, names)
    if chest is not None:
        out["spine3"] = chest
    if "neck" in names and bvh.joint_names[bvh.parents[bvh.index(names["neck"])]] == chest:
        out["neck"] = names["neck"]  # a neck of its own above the chest
    if "head" in names:
        out["head"] = names["head"]
    return out


def rest_alignment(skel: Skeleton, bvh: BvhMotion, mapping: dict[str, str],
                   reference: tuple | None = None,
                   forward: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> dict[int, np.ndarray]:
    """Our joint index -> D_j (3, 3), with ``R_world_ourbone = R_world_bvhbone @ D_j``: our
    bone's orientation in the BVH bone's frame, taken in the BVH's :func:`reference_pose`.

    In the reference pose our figure is taken to be in its T-pose except where the BVH's bones
    point elsewhere: each limb bone is turned onto its BVH bone's direction by the smallest
    rotation (after the figure's facing); the spine bones all take the turn of the whole trunk
    (pelvis to neck), so that the reference's spinal curve reads as a neutral spine (families
    split the spine at different heights); a bone without a direction of its own (the pelvis,
    the hands, the toes, the head) keeps its parent's turn, i.e. a neutral joint there.
    """
    R_ref, rest, _ = reference or reference_pose(bvh, mapping)
    ours_rest = forward_kinematics(skel, np.eye(4), skel.zero_pose()).p_world_joint
    pos = {o: rest[bvh.index(t)] for o, t in mapping.items()}
    # facing: the rotation about z taking our left (+y) onto the BVH's right-to-left hips
    left = pos["l_hip"] - pos["r_hip"]
    yaw = np.arctan2(left[1], left[0]) - np.pi / 2
    Y = exp_so3(np.array([0.0, 0.0, yaw]))

    def turn(a: str, b: str) -> np.ndarray | None:
        """The smallest rotation taking our a->b (after facing) onto the BVH's a->b."""
        if a not in pos or b not in pos:
            return None
        mine = Y @ (ours_rest[skel.joint_index(b)] - ours_rest[skel.joint_index(a)])
        theirs = pos[b] - pos[a]
        if np.linalg.norm(theirs) < 1e-3:  # the BVH puts both joints at one place
            return None
        return _smallest_rotation(mine, theirs) @ Y

    trunk = turn("pelvis", "neck")
    A: dict[int, np.ndarray] = {}  # our bone's world orientation in the reference pose
    for j in range(skel.n_joints):  # parents first
        name, parent = skel.joint_names[j], skel.parents[j]
        own = None
        if name in _TRUNK:
            own = trunk
        elif (child := _child_of(skel, j)) is not None:
            own = turn(name, skel.joint_names[child])
        if own is None:
            own = A[parent] if parent >= 0 else Y
        A[j] = own
    D = {skel.joint_index(o): R_ref[bvh.index(t)].T @ A[skel.joint_index(o)]
         for o, t in mapping.items()}
    if forward is not None:
        D.update(_flat_foot_alignment(skel, bvh, mapping, forward))
    return D


STANCE_QUANTILE = 0.3  # a foot is flat in the frames where ankle and toe are this low ...
STANCE_SPEED_M_S = 0.2  # ... and the ankle this slow
MIN_STANCE_FRAMES = 10


def _flat_foot_alignment(skel: Skeleton, bvh: BvhMotion, mapping: dict[str, str],
                         forward: tuple[np.ndarray, np.ndarray]) -> dict[int, np.ndarray]:
    """D_j of each foot (and its toes) from the frames where it stands flat, not from the
    reference pose: there our foot is level, turned to where the BVH's foot points
    (``R_world_ourfoot = Rz(psi)``). Families rest their feet at any pitch (cgspeed's 3ds Max
    figures 10 deg below level where their feet stand 38 deg below it), and read from the
    reference pose that pitch becomes a constant dorsiflexion of 28 deg through the motion.
    Empty for a foot without a toe joint or that never stands flat."""
    R, p = forward
    rate = bvh.rate_hz
    out = {}
    for side in ("l", "r"):
        ankle, toe = mapping.get(f"{side}_ankle"), mapping.get(f"{side}_toe")
        if ankle is None:
            continue
        a = bvh.index(ankle)
        if toe is not None:
            t = bvh.index(toe)
        else:  # a foot without toes (Daz): its End Site gives the direction it points
            tips = [c for c in range(bvh.n_joints) if bvh.parents[c] == a and bvh.is_end_site[c]]
            if not tips:
                continue
            t = tips[0]
        d = p[:, t] - p[:, a]
        speed = np.linalg.norm(np.gradient(p[:, a], axis=0), axis=1) * rate
        flat = (p[:, a, 2] <= np.quantile(p[:, a, 2], STANCE_QUANTILE)) \
            & (p[:, t, 2] <= np.quantile(p[:, t, 2], STANCE_QUANTILE)) \
            & (speed < STANCE_SPEED_M_S) & (np.hypot(d[:, 0], d[:, 1]) > 1e-3)
        if flat.sum() < MIN_STANCE_FRAMES:
            continue
        level = np.stack([exp_so3(np.array([0.0, 0.0, psi]))
                          for psi in np.arctan2(d[flat, 1], d[flat, 0])])
        for joint, k in ((f"{side}_ankle", a), (f"{side}_toe", t))[:2 if toe else 1]:
            mean = np.mean(np.swapaxes(R[flat, k], -1, -2) @ level, axis=0)
            u, _, vt = np.linalg.svd(mean)  # the nearest rotation to the mean
            out[skel.joint_index(joint)] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return out


# --------------------------------------------------------------------------- the fit


@dataclass(frozen=True)
class RetargetReport:
    """How well the retargeted motion follows the BVH (per clip)."""

    name: str
    frames: int
    height_m: float
    joint_error_cm_mean: float  # limb joints and head, ours vs the BVH's, after the fit
    joint_error_cm_p95: float
    orientation_error_deg_mean: float  # matched bone orientations
    floor_tilt_deg: float  # the BVH floor's tilt that was levelled out
    contact_sole_height_cm_p95: float  # |lowest sole point| while a foot is down
    mapped_joints: int
    # the largest excursion of each DoF beyond configs/rom.toml, deg (only those beyond it)
    rom_excess_deg: dict[str, float] = field(default_factory=dict)
    worst_joints_cm: dict[str, float] = field(default_factory=dict)  # mean error, worst 3
    warnings: tuple[str, ...] = ()


# the retarget's self-check (issue 24): a fit this far from the BVH, or motion this far beyond
# the range-of-motion table, is a mapping or retargeting error until shown otherwise
MAX_JOINT_ERROR_CM = 5.0
MAX_ROM_EXCESS_DEG = 20.0


def rom_excess_deg(skel: Skeleton, q: np.ndarray) -> dict[str, float]:
    """DoF name -> its largest excursion beyond the range of motion over ``q`` (F, D), deg;
    only the DoFs that leave it, largest first."""
    excess = np.degrees(_rom_excess(skel, q).max(axis=0))
    order = np.argsort(-excess)
    return {skel.dof_names[d]: float(excess[d]) for d in order if excess[d] > 0}


def check_retarget(report: RetargetReport, bvh: BvhMotion, mapping: dict[str, str],
                   template: str | Path | None = None, beyond_rom: bool = False
                   ) -> RetargetReport:
    """Refuse a retarget that does not hold: a mean joint error above
    ``MAX_JOINT_ERROR_CM`` or a DoF more than ``MAX_ROM_EXCESS_DEG`` beyond the range of
    motion (with ``beyond_rom``, for motion that really is beyond the table, the latter is a
    warning in the returned report). The refusal names the joints and writes the mapping
    template to ``template`` (to check or correct the mapping, and pass it back)."""
    far = {d: e for d, e in report.rom_excess_deg.items() if e > MAX_ROM_EXCESS_DEG}
    problems = []
    if report.joint_error_cm_mean > MAX_JOINT_ERROR_CM:
        worst = ", ".join(f"{j} {e:.1f} cm" for j, e in report.worst_joints_cm.items())
        problems.append(f"the fit is {report.joint_error_cm_mean:.1f} cm from the BVH's joints "
                        f"on average (at most {MAX_JOINT_ERROR_CM:g}; worst: {worst})")
    rom = ", ".join(f"{d} {e:.0f} deg" for d, e in list(far.items())[:6])
    if far and beyond_rom:
        report = replace(report, warnings=(*report.warnings,
                         f"the motion goes beyond the range-of-motion table (configs/rom.toml)"
                         f" by more than {MAX_ROM_EXCESS_DEG:g} deg: {rom}"))
    elif far:
        problems.append(f"the retargeted motion leaves the range-of-motion table "
                        f"(configs/rom.toml) by more than {MAX_ROM_EXCESS_DEG:g} deg: {rom} "
                        f"(pass --beyond-rom if the motion really goes that far)")
    if not problems:
        return report
    where = ""
    if template is not None:
        from fgposer.io.atomic import write_text_atomic

        write_text_atomic(template, mapping_template(bvh, mapping))
        where = f"; the joint mapping used is in {template} (correct it, pass it with --mapping)"
    raise FgposerError(f"{bvh.source}: retargeting refused: {'; '.join(problems)}{where}")


def _wrapped(skel: Skeleton, q: np.ndarray) -> np.ndarray:
    """``q`` (D,) with every angle on the branch of the same rotation nearest its range of
    motion: an Euler angle within pi of its range's centre, a ball joint's rotation vector no
    longer than pi. A fit warm-started frame after frame never winds up past a turn."""
    q = q.copy()
    centre = skel.rom_rad.mean(axis=1)
    euler = np.array([skel.joint_kind[j] == "euler" for j in skel.dof_joint])
    q[euler] = centre[euler] + np.angle(np.exp(1j * (q[euler] - centre[euler])))
    for j, kind in enumerate(skel.joint_kind):
        if kind != "expmap":
            continue
        sl = skel.dof_slices[j]
        A = skel.dof_axes[sl].T  # (3, 3) orthonormal: the rotation vector is A q
        v = A @ q[sl]
        angle = float(np.linalg.norm(v))
        if angle > np.pi:
            turns = np.floor((angle + np.pi) / (2 * np.pi))
            q[sl] = A.T @ (v * (1.0 - 2 * np.pi * turns / angle))
    return q


def _rom_excess(skel: Skeleton, q: np.ndarray) -> np.ndarray:
    """(..., D) how far each angle of ``q`` is beyond its range of motion, rad (0 inside)."""
    return np.abs(rom_residual(q, skel.rom_rad)[0])


MIN_BRANCH_EXCESS_RAD = np.radians(5.0)  # another branch is tried beyond the table this far
MAX_BRANCH_JOINTS = 3  # ... for the joints furthest beyond it, at most this many a frame


def _other_branches(skel: Skeleton, q: np.ndarray) -> list[np.ndarray]:
    """Other starts for the joints beyond their range of motion by more than
    ``MIN_BRANCH_EXCESS_RAD``: the joint at neutral, and the same pose in the other branches
    of its angles: a 3-DoF Euler joint's
    (a + pi, pi - b, c + pi) (Exp(a0 a) Exp(a1 b) Exp(a2 c) for orthonormal axes is the same
    rotation), and an arm's upper arm turned half a turn about its long axis with the elbow
    bent the other way and the forearm turned back (flexion -f, supination s + pi). A fit
    warm-started frame after frame that passes a gimbal lock (a hip raised sideways to 90
    deg) or a straight elbow comes out on the wrong branch, beyond the table, with the same
    bones; each is wrapped (:func:`_wrapped`)."""
    excess = _rom_excess(skel, q)
    out = []
    worst = sorted((j for j, kind in enumerate(skel.joint_kind) if kind != "root"
                    and excess[skel.dof_slices[j]].max() >= MIN_BRANCH_EXCESS_RAD),
                   key=lambda j: -excess[skel.dof_slices[j]].max())
    for j in worst[:MAX_BRANCH_JOINTS]:  # a wrong mapping puts every joint beyond: not all
        sl, kind = skel.dof_slices[j], skel.joint_kind[j]
        if kind == "euler" and sl.stop - sl.start == 3:
            alt = q.copy()
            a, b, c = q[sl]
            alt[sl] = a + np.pi, np.pi - b, c + np.pi
            out.append(_wrapped(skel, alt))
        # and the joint started afresh from neutral: a fit can also be caught in a local
        # minimum (a foot flipped over a shank whose twist was wrong a frame before)
        alt = q.copy()
        alt[sl] = 0.0
        out.append(alt)
    for side in ("l", "r"):
        s, e = skel.joint_index(f"{side}_shoulder"), skel.joint_index(f"{side}_elbow")
        ss, es = skel.dof_slices[s], skel.dof_slices[e]
        if s not in worst[:MAX_BRANCH_JOINTS] and e not in worst[:MAX_BRANCH_JOINTS]:
            continue
        # the upper arm's long axis in its own frame is the elbow's offset; the elbow's
        # supination axis is the forearm's (skeleton.py)
        axis = skel.offsets[e] / np.linalg.norm(skel.offsets[e])
        A = skel.dof_axes[ss].T  # the shoulder's rotation vector is A q
        R = exp_so3(A @ q[ss]) @ exp_so3(np.pi * axis)
        alt = q.copy()
        alt[ss] = A.T @ log_so3(R)
        alt[es] = -q[es][0], q[es][1] + np.pi
        out.append(_wrapped(skel, alt))
    return out


# weights of the per-frame fit: bone orientation (per rad), joint position (per m), the pull
# towards the previous frame (per rad) and the range-of-motion hinge (per rad beyond the
# table: weak against a measured bone, so real motion beyond the table is followed, but it
# decides the directions the BVH leaves free, e.g. how a spine of fewer bones is split)
W_ROT, W_POS, W_PRIOR, W_ROM = 1.0 / 0.05, 1.0 / 0.02, 0.3, 10.0
# the ends of the chains (hands, head) are followed at this share of W_ROT: their
# capture is the least sure (a CMU hand is two markers) and our joints there have fewer DoF
W_DISTAL = 0.3
_DISTAL = ("wrist", "head")
MAX_STEP_RAD = 0.5  # the largest change of any angle in one iteration


W_AXIAL = 0.2  # weight of a long bone's turn about its own axis, against its direction
_AXIAL = ("hip", "knee", "shoulder", "elbow")


def _axial_weights(skel: Skeleton, bones: np.ndarray) -> np.ndarray:
    """(B, 3, 3) weights of each bone's orientation error, in its own frame: a thigh, shank,
    upper arm or forearm counts its turn about its long axis at ``W_AXIAL``. Families split
    that twist differently (twist bones, a humerus twisted at rest), and with a straight
    elbow or knee nothing else fixes it; weakly held, it is taken where the range of motion
    allows (the forearm's pronation by the elbow, not the wrist)."""
    W = np.broadcast_to(np.eye(3), (len(bones), 3, 3)).copy()
    for k, j in enumerate(bones):
        name = skel.joint_names[j]
        if name.split("_", 1)[-1] in _DISTAL:
            W[k] *= W_DISTAL
        child = _child_of(skel, j)
        if name.split("_", 1)[-1] in _AXIAL and child is not None:
            a = skel.offsets[child] / np.linalg.norm(skel.offsets[child])
            W[k] -= (1.0 - W_AXIAL) * np.outer(a, a)
    return W


def _fit_frame(skel, T, q, R_target, bones, p_target, joints, prior_q, iterations,
               w_rot=W_ROT, w_pos=W_POS, w_prior: float | np.ndarray = W_PRIOR, w_rom=W_ROM,
               W_axis: np.ndarray | None = None):
    """Levenberg-Marquardt on the root pose and the joint angles: bone orientations and joint
    positions, near ``prior_q`` and inside the range of motion. A step is taken only when it
    lowers the cost, and no angle moves more than ``MAX_STEP_RAD`` in one: from a poor start
    (a figure resting with its arms down against our T-pose) the fit walks to the pose
    instead of leaping into another turn of the same rotation."""
    D = skel.n_dof
    if W_axis is None:
        W_axis = _axial_weights(skel, bones)

    def residual(T, q, jacobian):
        pose = forward_kinematics(skel, T, q)
        outside, beyond = rom_residual(q, skel.rom_rad)  # the hinge and its derivative
        if jacobian:
            R, th_root, th_q = pose.rotation_jacobians(bones)
            p, p_root, p_q = pose.joint_jacobians()
        else:
            R, p = pose.R_world_joint[bones], pose.p_world_joint
        e_rot = np.einsum("bij,bj->bi", W_axis, log_so3(np.swapaxes(R_target, -1, -2) @ R))
        r = np.concatenate([w_rot * e_rot.ravel(), w_pos * (p[joints] - p_target).ravel(),
                            w_prior * (q - prior_q), w_rom * outside])
        if not jacobian:
            return r
        # Log's Jacobian ~ identity near the solution (J_r^-1 ~ I): fine for the fit
        J = np.concatenate([
            w_rot * (W_axis @ np.concatenate([th_root, th_q], axis=2)).reshape(-1, 6 + D),
            w_pos * np.concatenate([p_root[joints], p_q[joints]], axis=2).reshape(-1, 6 + D),
            np.concatenate([np.zeros((D, 6)), np.diag(np.broadcast_to(w_prior, D))], axis=1),
            np.concatenate([np.zeros((D, 6)), np.diag(w_rom * beyond)], axis=1),
        ])
        return r, J

    def moved(T, step):
        T = T.copy()
        T[:3, 3] += T[:3, :3] @ step[3:6]
        T[:3, :3] = T[:3, :3] @ exp_so3(step[:3])
        return T

    r, J = residual(T, q, True)
    cost, damping = float(r @ r), 1e-3
    for _ in range(iterations):
        H, g = J.T @ J, J.T @ r
        for _attempt in range(8):
            A = H + damping * (np.diag(np.diag(H)) + np.eye(len(g)))
            step = -np.linalg.solve(A, g)
            biggest = np.abs(step).max()
            if biggest > MAX_STEP_RAD:
                step *= MAX_STEP_RAD / biggest
            T_new, q_new = moved(T, step), q + step[6:]
            r_new = residual(T_new, q_new, False)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                damping = max(damping / 3.0, 1e-7)
                break
            damping *= 4.0
        else:
            break  # no step lowers the cost: at a minimum
        T, q, cost = T_new, q_new, cost_new
        if np.abs(step).max() < 1e-6:
            break
        r, J = residual(T, q, True)
    return T, q, cost


def _fit_frames(skel, T, q, R_target, bones, p_target, joints, w_prior, neutral,
                iterations):
    """The per-frame fits of :func:`retarget`, warm-started frame after frame; (F, 4, 4)
    root poses and (F, D) angles."""
    F = len(R_target)
    T_all = np.tile(np.eye(4), (F, 1, 1))
    q_all = np.zeros((F, skel.n_dof))
    W_axis = _axial_weights(skel, bones)
    for f in range(F):
        first = f == 0
        prior_q = np.where(neutral, 0.0, q) if not first else skel.zero_pose()
        fit = dict(R_target=R_target[f], bones=bones, p_target=p_target[f], joints=joints,
                   prior_q=prior_q, w_prior=w_prior, W_axis=W_axis)
        T, q, cost = _fit_frame(skel, T, q, iterations=8 * iterations if first else iterations,
                                **fit)
        q = _wrapped(skel, q)
        for alt in _other_branches(skel, q):  # beyond the table: the other branches too
            T_alt, q_alt, cost_alt = _fit_frame(skel, T, alt, iterations=iterations, **fit)
            if cost_alt < cost:
                T, q, cost = T_alt, _wrapped(skel, q_alt), cost_alt
        T_all[f], q_all[f] = T, q
    return T_all, q_all


def retarget(bvh: BvhMotion, mapping: dict[str, str] | None = None, rate_hz: float = 60.0,
             iterations: int = 6, template: str | Path | None = None,
             beyond_rom: bool = False, check: bool = True
             ) -> tuple[Motion, RetargetReport]:
    """A Motion of our Skeleton that follows the BVH motion, resampled to ``rate_hz``.

    ``mapping`` overrides the automatic name matching (our joint -> BVH joint); when the
    matching fails, a mapping template is written to ``template`` (see
    :func:`joint_mapping`). The result checks itself (:func:`check_retarget`, unless
    ``check`` is False): a fit far from the BVH or motion far beyond the range-of-motion table
    is refused (``beyond_rom``: the latter only warned about). Returns the motion and a report
    of how closely it follows the BVH.
    """
    names = joint_mapping(bvh, mapping, template)
    if abs(bvh.rate_hz - rate_hz) > 1e-6:
        bvh = bvh.resample(rate_hz)
    R_bvh, p_bvh = bvh.forward()
    reference = reference_pose(bvh, names, (R_bvh, p_bvh))  # once, for both
    skel = fit_skeleton(bvh, names, reference)
    D = rest_alignment(skel, bvh, names, reference, (R_bvh, p_bvh))
    targets = orientation_targets(bvh, names)
    ours = list(targets)
    bones = np.array([skel.joint_index(o) for o in ours])
    cols = np.array([bvh.index(targets[o]) for o in ours])
    R_target = R_bvh[:, cols] @ np.stack([D[j] for j in bones])  # (F, B, 3, 3)
    # positions only where both skeletons put the joint at the same anatomical place
    placed = [o for o in names if o.split("_", 1)[-1] in POSITION_JOINTS]
    joints = np.array([skel.joint_index(o) for o in placed])
    p_target = p_bvh[:, [bvh.index(names[o]) for o in placed]]  # (F, P, 3)
    F = bvh.n_frames
    T = np.eye(4)
    T[:3, :3] = R_target[0, 0]
    T[:3, 3] = p_bvh[0, bvh.index(names["pelvis"])]
    q = skel.zero_pose()
    # the trunk and the neck are split between our joints by their range of motion (each
    # pulled to neutral in proportion to its range), the way a spine of fewer bones bends;
    # a joint the BVH has no bone for elsewhere (the toes of a figure without them) is held
    # near neutral; every other joint near its last value
    spine = np.isin(skel.dof_joint, [skel.joint_index(j) for j in _SPLIT])
    unmatched = ~np.isin(skel.dof_joint, bones) & ~spine
    neutral = spine | unmatched
    half_range = 0.5 * np.diff(skel.rom_rad, axis=1)[:, 0]
    w_prior = np.where(spine, W_SPLIT / np.maximum(half_range, 1e-3), W_PRIOR)
    with threadpool_limits(1, user_api="blas"):  # small matrices: threads only cost
        T_all, q_all = _fit_frames(skel, T, q, R_target, bones, p_target, joints, w_prior,
                                   neutral, iterations)
    motion = Motion(skel, np.arange(F) / rate_hz, T_all, q_all, name=bvh.name,
                    meta={"source": str(bvh.source), "retargeted_joints": len(ours)})
    motion, tilt_deg, sole_p95 = level_on_floor(motion)
    # report against the BVH, in the levelled frame
    pose = motion.pose
    err = np.linalg.norm(pose.p_world_joint[:, joints] - _apply(motion.meta, p_target), axis=-1)
    R_lev = _apply_rot(motion.meta, R_target)
    rot = angle_between(R_lev, pose.R_world_joint[:, bones])
    per_joint = 100 * err.mean(axis=0)
    worst = {placed[k]: float(per_joint[k]) for k in np.argsort(-per_joint)[:3]}
    report = RetargetReport(
        name=bvh.name, frames=F, height_m=skel.height_m,
        joint_error_cm_mean=float(100 * err.mean()),
        joint_error_cm_p95=float(100 * np.percentile(err, 95)),
        orientation_error_deg_mean=float(np.rad2deg(rot.mean())),
        floor_tilt_deg=tilt_deg, contact_sole_height_cm_p95=sole_p95,
        mapped_joints=len(names), rom_excess_deg=rom_excess_deg(skel, q_all),
        worst_joints_cm=worst)
    if check:
        report = check_retarget(report, bvh, names, template, beyond_rom)
    return motion, report


# --------------------------------------------------------------------------- the floor


def _apply(meta: dict, p: np.ndarray) -> np.ndarray:
    R = exp_so3(np.array([meta["level_rx"], meta["level_ry"], 0.0]))
    return p @ R.T + np.array([0.0, 0.0, meta["level_dz"]])


def _apply_rot(meta: dict, R_world: np.ndarray) -> np.ndarray:
    R = exp_so3(np.array([meta["level_rx"], meta["level_ry"], 0.0]))
    return R @ R_world


MIN_FLOOR_SPAN_M = 0.12  # s.d. of the contact points along a direction to fit its slope:
# a straight walk or run puts its feet within 0.1 m of its line


def level_on_floor(motion: Motion, contact_quantile: float = 0.3
                   ) -> tuple[Motion, float, float]:
    """Fit the floor to the lowest sole points of the feet while they are down, rotate it
    level and move it to z = 0.

    A foot counts as down in the frames where its lowest sole point is in the lowest
    ``contact_quantile`` of its heights and it moves slowly. Returns the levelled motion, the
    tilt removed (deg) and the 95th percentile of |lowest sole height| (cm) while down.
    """
    lows, speeds = [], []
    for side in ("l", "r"):
        _, low = lowest_point(motion.sole_points_world(side))
        lows.append(low)
        v = np.gradient(low, axis=0) * motion.rate_hz
        speeds.append(np.linalg.norm(v[:, :2], axis=1))
    points = []
    for low, speed in zip(lows, speeds, strict=True):
        down = (low[:, 2] <= np.quantile(low[:, 2], contact_quantile)) & (speed < 0.2)
        points.append(low[down])
    pts = np.concatenate(points)
    if len(pts) < 10:  # no usable contacts (a flight-only clip): only shift
        pts = np.concatenate(lows)
        pts = pts[pts[:, 2] <= np.quantile(pts[:, 2], 0.05)]
    # plane z = a x + b y + c by least squares on the contact points, its slope fitted only
    # along the directions the points span: a straight walk's points lie on two lines 0.2 m
    # apart, where a 1 cm difference between the retargeted feet would read as a 3 degree tilt
    centre = pts[:, :2].mean(axis=0)
    spread, axes = np.linalg.eigh(np.cov((pts[:, :2] - centre).T))
    spans = axes[:, np.sqrt(np.maximum(spread, 0.0)) >= MIN_FLOOR_SPAN_M]  # (2, k)
    A = np.c_[(pts[:, :2] - centre) @ spans, np.ones(len(pts))]
    coef = np.linalg.lstsq(A, pts[:, 2], rcond=None)[0]
    a, b = spans @ coef[:-1]  # (0, 0) when the points span no direction
    normal = np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1.0)
    R = _smallest_rotation(normal, np.array([0.0, 0.0, 1.0]))
    rx, ry, _ = log_so3(R)
    R = exp_so3(np.array([rx, ry, 0.0]))
    level = np.concatenate(lows) @ R.T
    shifted_pts = pts @ R.T
    dz = -float(np.median(shifted_pts[:, 2]))
    T = motion.T_world_pelvis.copy()
    T[:, :3, :3] = R @ T[:, :3, :3]
    T[:, :3, 3] = T[:, :3, 3] @ R.T + [0.0, 0.0, dz]
    meta = dict(motion.meta, level_rx=float(rx), level_ry=float(ry), level_dz=dz)
    out = Motion(motion.skeleton, motion.t_s, T, motion.q, motion.name, motion.events, meta)
    down_heights = shifted_pts[:, 2] + dz
    del level
    tilt = float(np.rad2deg(np.arccos(np.clip(normal[2], -1, 1))))
    return out, tilt, float(100 * np.percentile(np.abs(down_heights), 95))
