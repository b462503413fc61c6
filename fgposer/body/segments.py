"""Names of the body model's joints, and the segment names people use for them.

Every joint owns the rigid segment distal to it (its *bone*): the bone of ``l_knee`` is the
left shank, the bone of ``pelvis`` is the pelvis. Sensors, keypoints and sole points sit on a
bone, named either by its joint or by the anatomical segment name in ``SEGMENT_ALIASES``.
"""

from __future__ import annotations

from fgposer.errors import FgposerError

# Parent-before-child order; the index of a name is its joint index everywhere in fgposer.
JOINT_NAMES: tuple[str, ...] = (
    "pelvis",
    "spine1", "spine2", "spine3", "neck", "head",
    "l_clavicle", "l_shoulder", "l_elbow", "l_wrist",
    "r_clavicle", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle", "l_toe",
    "r_hip", "r_knee", "r_ankle", "r_toe",
)

# Anatomical segment name -> the joint whose bone it is.
SEGMENT_ALIASES: dict[str, str] = {
    "lumbar": "spine1", "abdomen": "spine2", "thorax": "spine3", "chest": "spine3",
    "sternum": "spine3", "torso": "spine3",
    **{f"{s}_{seg}": f"{s}_{joint}" for s in ("l", "r") for seg, joint in (
        ("upper_arm", "shoulder"), ("forearm", "elbow"), ("hand", "wrist"),
        ("thigh", "hip"), ("shank", "knee"), ("foot", "ankle"), ("toes", "toe"),
    )},
}


def canonical_segment(name: str) -> str:
    """Return the joint name for a joint or segment name; raise ValueError if unknown."""
    if name in JOINT_NAMES:
        return name
    if name in SEGMENT_ALIASES:
        return SEGMENT_ALIASES[name]
    known = ", ".join(JOINT_NAMES + tuple(SEGMENT_ALIASES))
    raise FgposerError(f"unknown body segment {name!r}; expected one of: {known}")
