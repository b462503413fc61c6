"""Write a Motion of our skeleton as a BVH of another skeleton family, for retargeting tests.

A family is a hierarchy of its own: its joint names, which of our joints each one's position
sits on and which of our bones drives its orientation, and the pose it rests in at zero
rotations (a T-pose, an A-pose, an N-pose with the arms down, ...). The motion's world bone
orientations are carried over as ``R_bvh(t) = R_ours(t) @ A^T`` with ``A`` our bone's world
orientation in the family's rest pose, so that the file at zero rotations is the rest pose
and, along a chain the family shares with us, its forward kinematics puts every joint where
ours is. Where the family has fewer bones (one thorax for our three spine joints, no neck),
its joints follow its own bones, as a real exporter's would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import forward_kinematics
from fgposer.geometry import matrix_to_euler
from fgposer.io.bvh import M_OURS_BVH


@dataclass(frozen=True)
class FamilyJoint:
    name: str
    parent: str | None
    at: str  # our joint whose rest position this joint takes
    follows: str  # our joint whose bone orientation this joint's bone takes
    shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # added to the rest position (ours)


def _sided(rows, sides=(("l", "l"), ("r", "r"))):
    return [FamilyJoint(name.format(s=S), parent.format(s=S) if parent else None,
                        at.format(s=s), follows.format(s=s))
            for s, S in sides for name, parent, at, follows in rows]


# CMU ASF names as a 19-joint exporter writes them: no hip joints, one thorax from the
# lower back to the neck's base (under it the head and both clavicles, which start at one
# point), no neck; rests with the arms down (an N-pose)
ASF19 = [
    FamilyJoint("pelvis", None, "pelvis", "pelvis"),
    *_sided([("{s}femur", "pelvis", "{s}_hip", "{s}_hip"),
             ("{s}tibia", "{s}femur", "{s}_knee", "{s}_knee"),
             ("{s}foot", "{s}tibia", "{s}_ankle", "{s}_ankle"),
             ("{s}toes", "{s}foot", "{s}_toe", "{s}_toe")]),
    FamilyJoint("thorax", "pelvis", "spine1", "spine3", (-0.05, 0.0, 0.0)),
    FamilyJoint("head", "thorax", "head", "head"),
    *_sided([("{s}clavicle", "thorax", "neck", "{s}_clavicle"),
             ("{s}humerus", "{s}clavicle", "{s}_shoulder", "{s}_shoulder"),
             ("{s}radius", "{s}humerus", "{s}_elbow", "{s}_elbow"),
             ("{s}hand", "{s}radius", "{s}_wrist", "{s}_wrist")]),
]


def family_from_names(names: dict[str, str], parents: dict[str, str]) -> list[FamilyJoint]:
    """A family with our own hierarchy, renamed: ``names`` our joint -> theirs for the
    joints it has, ``parents`` our joint -> our parent joint (a missing joint's child hangs
    on the nearest ancestor the family has)."""
    out = []
    for ours, theirs in names.items():
        parent = parents.get(ours)
        while parent is not None and parent not in names:
            parent = parents.get(parent)
        out.append(FamilyJoint(theirs, names[parent] if parent else None, ours, ours))
    return out


def rest_angles(skel, pose: str) -> np.ndarray:
    """Our joint angles of a family's rest pose: "tpose" (zero), "apose" (arms 45 degrees
    down) or "npose" (arms down at the sides, palms in)."""
    q = skel.zero_pose()
    down = {"tpose": 0.0, "apose": 45.0, "npose": 88.0}[pose]
    for side in ("l", "r"):
        q[skel.dof_names.index(f"{side}_shoulder_abduction")] = -np.radians(down)
    return q


def write_family_bvh(path, motion, family: list[FamilyJoint], rest: str = "tpose",
                     rate_hz: float | None = None, order: str = "ZXY",
                     root_order: str = "ZXY", unit_m: float = 0.01) -> None:
    """Write ``motion`` (a Motion of our skeleton) as a BVH of ``family`` resting in
    ``rest``, resampled to ``rate_hz`` by taking every n-th frame (its own rate if None)."""
    skel = motion.skeleton
    step = 1 if rate_hz is None else max(1, round(motion.rate_hz / rate_hz))
    T, q = motion.T_world_pelvis[::step], motion.q[::step]
    rate = motion.rate_hz / step
    rest_pose = forward_kinematics(skel, np.eye(4), rest_angles(skel, rest))
    pose = forward_kinematics(skel, T, q)
    M = M_OURS_BVH
    index = {j.name: k for k, j in enumerate(family)}
    J = [skel.joint_index(j.at) for j in family]
    B = [skel.joint_index(j.follows) for j in family]
    p_rest = rest_pose.p_world_joint[J] + np.array([j.shift_m for j in family])
    A = rest_pose.R_world_joint[B]  # (N, 3, 3)
    R_world = pose.R_world_joint[:, B] @ np.swapaxes(A, -1, -2)[None]  # (F, N, 3, 3)
    lines = ["HIERARCHY"]
    columns = []

    def vec(v):
        return " ".join(f"{x:.6f}" for x in (M.T @ v) / unit_m)

    def emit(k, depth):
        joint, pad = family[k], "  " * depth
        parent = index.get(joint.parent) if joint.parent else None
        offset = np.zeros(3) if parent is None else p_rest[k] - p_rest[parent]
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {joint.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {vec(offset)}")
        rot = " ".join(f"{a}rotation" for a in (root_order if parent is None else order))
        lines.append(f"{pad}  CHANNELS {6 if parent is None else 3} "
                     f"{'Xposition Yposition Zposition ' if parent is None else ''}{rot}")
        if parent is None:
            columns.append(("root", k))
        local = R_world[:, k] if parent is None else \
            np.swapaxes(R_world[:, parent], -1, -2) @ R_world[:, k]
        columns.append((np.degrees(matrix_to_euler(M.T @ local @ M,
                                                   root_order if parent is None else order)),
                        k))
        children = [c for c, j in enumerate(family) if j.parent == joint.name]
        for c in children:
            emit(c, depth + 1)
        if not children:
            tip = vec(0.05 * _along(joint, skel, rest_pose))
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {tip}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    root_p = (T[:, :3, 3] + p_rest[0] - rest_pose.p_world_joint[J[0]]) @ M / unit_m
    values = [root_p if isinstance(c, str) else c for c, _ in columns]
    rows = np.concatenate(values, axis=1)
    lines += ["MOTION", f"Frames: {len(T)}", f"Frame Time: {1.0 / rate:.8f}"]
    lines += [" ".join(f"{x:.6f}" for x in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


def _along(joint, skel, rest_pose) -> np.ndarray:
    """A unit direction for a leaf's End Site: along its bone's parent offset."""
    j = skel.joint_index(joint.at)
    v = rest_pose.p_world_joint[j] - rest_pose.p_world_joint[max(skel.parents[j], 0)]
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])
