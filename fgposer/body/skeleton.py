"""The body model: a kinematic tree of 22 joints with 47 rotational DoF plus the 6-DoF root.

Frames (docs/design.md §2): the pelvis (root) frame has x forward, y left, z up. At zero joint
angles every bone frame is parallel to the pelvis frame and the body stands in a T-pose:
arms horizontal along +y (left) and -y (right), palms down, legs straight down, feet
pointing along +x.

A joint's local rotation (parent bone -> its own bone) is built from its DoF angles q (rad):

- ``euler`` joints (1-3 DoF): R = Exp(a_0 q_0) @ Exp(a_1 q_1) @ Exp(a_2 q_2), each a_k a
  signed unit axis of the joint's frame, applied about the moving axes (flexion first, then
  ab/adduction or lateral bending, then axial rotation, as the ISB recommends). With three
  DoF the sequence locks only when the middle angle reaches +-90 deg, which is outside the
  normal range of every Euler joint here (hip abduction, spinal lateral bending).
- ``expmap`` joints (3 DoF, the shoulders): R = Exp(A q), a rotation vector whose components
  lie along the joint's three axes. The arm moves over almost a full sphere from the T-pose
  (down, forward, overhead), so every Euler sequence would lock somewhere common; the
  rotation vector has no singularity inside |A q| < 2 pi, and each component equals the
  anatomical angle for single-plane motion from the T-pose.

Axes are chosen so that a positive angle is the named anatomical motion on both sides: the
right side's axes mirror the left's through the sagittal plane ((x, y, z) -> (-x, y, -z) for
an axial vector).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fgposer.body import anthropometry
from fgposer.body.keypoints import LAYOUTS, landmark_offsets
from fgposer.body.segments import JOINT_NAMES, canonical_segment
from fgposer.config import ConfigTable, config_path, load_toml
from fgposer.errors import FgposerError

X, Y, Z = np.eye(3)

# (joint, parent, kind, ((dof, axis of the LEFT side or of a midline joint), ...))
_TRUNK = (("flexion", Y), ("lateral_bend", -X), ("rotation", Z))
JOINT_SPECS: tuple[tuple[str, str | None, str, tuple[tuple[str, np.ndarray], ...]], ...] = (
    ("pelvis", None, "root", ()),
    ("spine1", "pelvis", "euler", _TRUNK),
    ("spine2", "spine1", "euler", _TRUNK),
    ("spine3", "spine2", "euler", _TRUNK),
    ("neck", "spine3", "euler", _TRUNK),
    ("head", "neck", "euler", _TRUNK),
    *(
        spec
        for side in ("l", "r")
        for spec in (
            (f"{side}_clavicle", "spine3", "euler", (("elevation", X), ("protraction", -Z))),
            (f"{side}_shoulder", f"{side}_clavicle", "expmap",
             (("abduction", X), ("flexion", -Z), ("external_rotation", -Y))),
            (f"{side}_elbow", f"{side}_shoulder", "euler", (("flexion", -Z), ("supination", -Y))),
            (f"{side}_wrist", f"{side}_elbow", "euler",
             (("flexion", -X), ("radial_deviation", -Z))),
        )
    ),
    *(
        spec
        for side in ("l", "r")
        for spec in (
            (f"{side}_hip", "pelvis", "euler",
             (("flexion", -Y), ("abduction", X), ("internal_rotation", -Z))),
            (f"{side}_knee", f"{side}_hip", "euler", (("flexion", Y),)),
            (f"{side}_ankle", f"{side}_knee", "euler", (("dorsiflexion", -Y), ("inversion", -X))),
            (f"{side}_toe", f"{side}_ankle", "euler", (("extension", -Y),)),
        )
    ),
)
assert tuple(s[0] for s in JOINT_SPECS) == JOINT_NAMES

_MIRROR_AXIS = np.array([-1.0, 1.0, -1.0])  # reflection y -> -y acting on an axial vector
_MIRROR_POINT = np.array([1.0, -1.0, 1.0])  # the same reflection acting on a point


def _side(name: str) -> str | None:
    return name[0] if name[:2] in ("l_", "r_") else None


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A kinematic tree with rest offsets, DoF axes, range of motion and surface points.

    Attributes (J joints, D DoF):
        joint_names: (J,) names, parents before children; index 0 is the root (pelvis).
        parents: (J,) int, parent joint index, -1 for the root.
        offsets: (J, 3) m, joint position relative to its parent joint, in the parent's bone
            frame (the same as the pelvis frame at rest).
        joint_kind: (J,) "root", "euler" or "expmap" (see the module docstring).
        dof_names: (D,) e.g. "l_hip_flexion".
        dof_joint: (D,) int, the joint each DoF belongs to; DoF of a joint are contiguous.
        dof_axes: (D, 3) unit axis of each DoF in its joint's local frame.
        rom_rad: (D, 2) normal range of motion [min, max] per DoF, rad.
        landmarks: name -> (segment joint index, offset (3,) m in that bone frame).
        height_m: standing height the dimensions were built for.
        body_scales: the proportions applied on top of the height-based ones
            (:meth:`with_body_scales`, ``BODY_SCALES``): name -> factor; empty for none.
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    joint_kind: tuple[str, ...]
    dof_names: tuple[str, ...]
    dof_joint: np.ndarray
    dof_axes: np.ndarray
    rom_rad: np.ndarray
    landmarks: dict[str, tuple[int, np.ndarray]]
    height_m: float
    body_scales: dict[str, float] = field(default_factory=dict)
    # derived, filled in __post_init__
    ancestor: np.ndarray = field(init=False, repr=False)  # (J, J) bool: [s, j] j moves s
    dof_slices: tuple[slice, ...] = field(init=False, repr=False)  # per joint, into q
    depth: np.ndarray = field(init=False, repr=False)  # (J,) tree depth, root 0

    def __post_init__(self) -> None:
        J = len(self.joint_names)
        parents = np.asarray(self.parents, dtype=int)
        if parents[0] != -1 or any(parents[j] >= j or parents[j] < 0 for j in range(1, J)):
            raise FgposerError("Skeleton.parents: expected -1 for joint 0 and a parent index "
                             "smaller than the child's for every other joint")
        ancestor = np.zeros((J, J), dtype=bool)
        depth = np.zeros(J, dtype=int)
        for j in range(J):
            ancestor[j, j] = True
            if parents[j] >= 0:
                ancestor[j] |= ancestor[parents[j]]
                depth[j] = depth[parents[j]] + 1
        dof_joint = np.asarray(self.dof_joint, dtype=int)
        slices = []
        for j in range(J):
            idx = np.flatnonzero(dof_joint == j)
            if len(idx) and not np.array_equal(idx, np.arange(idx[0], idx[-1] + 1)):
                raise FgposerError(f"Skeleton: DoF of joint {self.joint_names[j]} not contiguous")
            slices.append(slice(int(idx[0]), int(idx[-1]) + 1) if len(idx) else slice(0, 0))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "dof_joint", dof_joint)
        object.__setattr__(self, "ancestor", ancestor)
        object.__setattr__(self, "dof_slices", tuple(slices))
        object.__setattr__(self, "depth", depth)

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_height(
        cls,
        height_m: float = 1.75,
        rom: dict | str | Path | None = None,
        segment_scale: dict[str, float] | None = None,
    ) -> Skeleton:
        """Build the model for a subject of standing height ``height_m`` (m).

        Dimensions follow the anthropometric ratios in :mod:`fgposer.body.anthropometry`.
        ``rom`` is a ROM table (dict as in configs/rom.toml) or a path to one; the shipped
        table by default. ``segment_scale`` scales named bones (their child joints' offsets
        and the landmarks they carry): ``{"l_thigh": 1.05}`` makes the left thigh 5% longer,
        for subjects measured segment by segment.
        """
        if not np.isfinite(height_m) or not 0.5 <= height_m <= 2.5:
            raise FgposerError(f"height_m: expected a standing height in metres (0.5-2.5), "
                             f"got {height_m}")
        offsets = _rest_offsets(height_m)
        parents = np.array([-1] + [JOINT_NAMES.index(s[1]) for s in JOINT_SPECS[1:]])
        landmarks = {
            name: (JOINT_NAMES.index(segment), offset)
            for name, (segment, offset) in landmark_offsets(height_m).items()
        }
        for name, scale in (segment_scale or {}).items():
            j = JOINT_NAMES.index(canonical_segment(name))
            if not np.isfinite(scale) or scale <= 0:
                raise FgposerError(f"segment_scale[{name!r}]: expected a positive factor, "
                                 f"got {scale}")
            # a bone's size is the offsets of its child joints and of the points it carries
            offsets[parents == j] *= scale
            for lm, (segment, offset) in landmarks.items():
                if segment == j:
                    landmarks[lm] = (segment, offset * scale)

        names, dof_joint, axes = [], [], []
        for j, (joint, _parent, _kind, dofs) in enumerate(JOINT_SPECS):
            for dof, axis in dofs:
                names.append(f"{joint}_{dof}")
                dof_joint.append(j)
                axes.append(axis * _MIRROR_AXIS if _side(joint) == "r" else axis)
        table = rom if isinstance(rom, dict) else load_toml(rom or config_path("rom.toml"))
        where = "ROM table" if isinstance(rom, dict) else str(rom or config_path("rom.toml"))
        rom_rad = _rom_from_table(table, names, dof_joint, where)
        return cls(
            joint_names=JOINT_NAMES,
            parents=parents,
            offsets=offsets,
            joint_kind=tuple(s[2] for s in JOINT_SPECS),
            dof_names=tuple(names),
            dof_joint=np.array(dof_joint),
            dof_axes=np.array(axes, dtype=float),
            rom_rad=rom_rad,
            landmarks=landmarks,
            height_m=float(height_m),
        )

    def with_body_scales(self, scales: dict[str, float]) -> Skeleton:
        """This body with its proportions scaled (``BODY_SCALES``: name -> factor, each a
        positive number; a name left out keeps its factor 1). The factors multiply this
        body's dimensions and are recorded, composed with any already applied, in
        ``body_scales`` (so ``Skeleton.from_height(h).with_body_scales(s)`` is rebuilt from h
        and s alone). Segment lengths, widths and the points the scaled bones carry change;
        the feet do not, so the standing root height follows the legs."""
        unknown = sorted(set(scales) - set(BODY_SCALES))
        if unknown:
            raise FgposerError(f"body scales {unknown}: expected names among "
                               f"{', '.join(BODY_SCALES)}")
        for name, value in scales.items():
            if not np.isfinite(value) or value <= 0:
                raise FgposerError(f"body scale {name!r}: expected a positive factor, got "
                                   f"{value!r}")
        offsets = self.offsets.copy()
        landmarks = dict(self.landmarks)
        for name, value in scales.items():
            for joint, axes in _BODY_SCALE_OFFSETS[name]:
                offsets[self.joint_names.index(joint), list(axes)] *= value
            for bone in _BODY_SCALE_BONES.get(name, ()):
                j = self.joint_names.index(bone)
                for lm, (segment, offset) in landmarks.items():
                    if segment == j:
                        landmarks[lm] = (segment, offset * value)
        composed = dict(self.body_scales)
        for name, value in scales.items():
            composed[name] = float(composed.get(name, 1.0) * value)
        return replace(self, offsets=offsets, landmarks=landmarks, body_scales=composed)

    # ------------------------------------------------------------------ queries

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_dof(self) -> int:
        return len(self.dof_names)

    def joint_index(self, name: str) -> int:
        """Index of a joint, given its name or an anatomical segment alias."""
        return self.joint_names.index(canonical_segment(name))

    def dof_index(self, name: str) -> int:
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise FgposerError(f"unknown DoF {name!r}; expected one of {self.dof_names}") from None

    def zero_pose(self) -> np.ndarray:
        """Joint angles (D,) of the T-pose."""
        return np.zeros(self.n_dof)

    def standing_root_height(self) -> float:
        """Height (m) of the pelvis origin when standing in the T-pose with soles on z = 0."""
        # at zero angles every bone is parallel to the pelvis: heights add along the chain
        lowest = 0.0
        for side in ("l", "r"):
            segments, offsets = self.sole_points(side)
            for segment, offset in zip(segments, offsets, strict=True):
                chain = self.ancestor[segment]
                lowest = min(lowest, offset[2] + self.offsets[chain, 2].sum())
        return float(-lowest)

    def stature(self) -> float:
        """Standing height (m) of the top of the head, soles on z = 0, in the T-pose: the
        subject's height as measured (``height_m`` for the height's own proportions)."""
        segment, offset = self.landmarks["head_top"]
        chain = self.ancestor[segment]
        return float(self.standing_root_height() + offset[2] + self.offsets[chain, 2].sum())

    def points(self, names: list[str] | tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Segment indices (N,) and bone-frame offsets (N, 3) m of named landmarks."""
        missing = [n for n in names if n not in self.landmarks]
        if missing:
            raise FgposerError(f"unknown landmark(s) {missing}; known: {sorted(self.landmarks)}")
        segments = np.array([self.landmarks[n][0] for n in names], dtype=int)
        offsets = np.array([self.landmarks[n][1] for n in names], dtype=float).reshape(-1, 3)
        return segments, offsets

    def keypoints(self, layout: str) -> tuple[np.ndarray, np.ndarray]:
        """Attachment points of a keypoint layout ("coco17", "body25", "body25b",
        "blazepose33"): segment indices (K,) and offsets (K, 3) m, in the layout's order."""
        if layout not in LAYOUTS:
            raise FgposerError(f"unknown keypoint layout {layout!r}; expected one of "
                             f"{sorted(LAYOUTS)}")
        return self.points(LAYOUTS[layout].landmarks)

    def sole_points(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Heel, ball and toe-tip sole points of the ``"l"`` or ``"r"`` foot (on z = 0 when
        standing): segment indices (3,) and offsets (3, 3) m."""
        if side not in ("l", "r"):
            raise FgposerError(f"side: expected 'l' or 'r', got {side!r}")
        return self.points([f"{side}_sole_heel", f"{side}_sole_ball", f"{side}_sole_toe"])

    def mirror_dof(self) -> np.ndarray:
        """Index map (D,) that swaps left and right DoF (a mirrored pose of a symmetric body
        has q_mirror = q[mirror] for the paired DoF, and sign flips on midline lateral
        bending and rotation, see :meth:`mirror_pose`)."""
        swap = {"l": "r_", "r": "l_"}
        return np.array([
            self.dof_names.index(swap[_side(n)] + n[2:] if _side(n) else n)
            for n in self.dof_names
        ])

    def mirror_pose(self, q: np.ndarray) -> np.ndarray:
        """Joint angles of the pose mirrored through the sagittal plane (left <-> right)."""
        q = np.asarray(q, dtype=float)
        out = q[..., self.mirror_dof()]
        midline = [i for i, n in enumerate(self.dof_names)
                   if _side(n) is None and n.endswith(("lateral_bend", "rotation"))]
        out[..., midline] *= -1.0
        return out


# The body's proportions a calibration can fit (``Skeleton.with_body_scales``), left and right
# alike: each scales some components of some joints' offsets (joint, axes) and the points on
# some bones. "trunk" is the pelvis to the neck's base and the shoulders' height on it,
# "head" the neck and the face, "shoulder_width" and "hip_width" the lateral offsets.
_X, _Y, _Z, _XYZ = (0,), (1,), (2,), (0, 1, 2)
_BODY_SCALE_OFFSETS: dict[str, tuple[tuple[str, tuple[int, ...]], ...]] = {
    "thigh": (("l_knee", _XYZ), ("r_knee", _XYZ)),
    "shank": (("l_ankle", _XYZ), ("r_ankle", _XYZ)),
    "trunk": (("spine1", _XYZ), ("spine2", _XYZ), ("spine3", _XYZ), ("neck", _XYZ),
              ("l_clavicle", _Z), ("r_clavicle", _Z)),
    "head": (("head", _XYZ),),
    "upper_arm": (("l_elbow", _XYZ), ("r_elbow", _XYZ)),
    "forearm": (("l_wrist", _XYZ), ("r_wrist", _XYZ)),
    "shoulder_width": (("l_clavicle", _Y), ("r_clavicle", _Y), ("l_shoulder", _Y),
                       ("r_shoulder", _Y)),
    "hip_width": (("l_hip", _Y), ("r_hip", _Y)),
}
# ... and the points on these bones (the trunk's neck base is on spine3, the face on the head)
_BODY_SCALE_BONES: dict[str, tuple[str, ...]] = {
    "thigh": ("l_hip", "r_hip"), "shank": ("l_knee", "r_knee"), "trunk": ("spine3",),
    "head": ("head",),
    "upper_arm": ("l_shoulder", "r_shoulder"), "forearm": ("l_elbow", "r_elbow"),
}
BODY_SCALES: tuple[str, ...] = tuple(_BODY_SCALE_OFFSETS)


def body_scales_between(base: Skeleton, other: Skeleton) -> dict[str, float]:
    """The ``BODY_SCALES`` that take ``base`` nearest to ``other``: per name, the ratio of the
    summed lengths of the offset components it scales (both sides). For comparing a fitted
    body with a known one (e.g. a simulated figure's)."""
    out = {}
    for name, parts in _BODY_SCALE_OFFSETS.items():
        mine = theirs = 0.0
        for joint, axes in parts:
            j = base.joint_names.index(joint)
            mine += float(np.linalg.norm(base.offsets[j, list(axes)]))
            theirs += float(np.linalg.norm(other.offsets[j, list(axes)]))
        out[name] = theirs / mine if mine > 0 else 1.0
    return out


def _rest_offsets(height_m: float) -> np.ndarray:
    """Rest offsets (J, 3) m of every joint from its parent, in the parent's bone frame."""
    H = height_m
    r, a = anthropometry.RATIOS, anthropometry.ASSUMED
    spine3_height = r["hip_height"] + r["lower_trunk"] + r["middle_trunk"] + 0.5 * r["upper_trunk"]
    shoulder_z = r["shoulder_height"] - a["shoulder_centre_below_acromion"]
    shoulder_y = 0.5 * a["shoulder_centre_spacing_of_width"] * r["shoulder_width"]
    foot = r["foot_length"]
    ankle_to_ball = (a["ball_from_heel_of_foot"] - a["heel_behind_ankle_of_foot"]) * foot
    left = {
        "pelvis": (0.0, 0.0, 0.0),
        "spine1": (0.0, 0.0, r["lower_trunk"]),
        "spine2": (0.0, 0.0, r["middle_trunk"]),
        "spine3": (0.0, 0.0, 0.5 * r["upper_trunk"]),
        "neck": (0.0, 0.0, 0.5 * r["upper_trunk"]),
        "head": (0.0, 0.0, a["neck_length"]),
        "l_clavicle": (0.0, a["sternoclavicular_lateral"], shoulder_z - spine3_height),
        "l_shoulder": (0.0, shoulder_y - a["sternoclavicular_lateral"], 0.0),
        "l_elbow": (0.0, r["upper_arm"], 0.0),
        "l_wrist": (0.0, r["forearm"], 0.0),
        "l_hip": (0.0, 0.5 * a["hip_centre_spacing"], 0.0),
        "l_knee": (0.0, 0.0, -r["thigh"]),
        "l_ankle": (0.0, 0.0, -r["shank"]),
        "l_toe": (ankle_to_ball, 0.0, -(r["ankle_height"] - a["mtp_height"])),
    }
    rows = []
    for name in JOINT_NAMES:
        if _side(name) == "r":
            rows.append(np.array(left["l_" + name[2:]]) * _MIRROR_POINT)
        else:
            rows.append(np.array(left[name]))
    return np.array(rows) * H


def _rom_from_table(table: dict, names: list[str], dof_joint: list[int], where: str) -> np.ndarray:
    """ROM (D, 2) rad from a table {joint or side-less joint: {dof: [min_deg, max_deg]}}, read
    strictly (fgposer.config): an unknown table or DoF, an entry that is not two numbers or a
    min not below its max raise ConfigError naming ``where`` (the file), the table and DoF."""
    top = ConfigTable(table, where)
    dofs: dict[str, dict[str, None]] = {}  # table name (joint or side-less) -> its DoF names
    for name, j in zip(names, dof_joint, strict=True):
        joint = JOINT_NAMES[j]
        generic = joint[2:] if _side(joint) else joint
        for key in dict.fromkeys((joint, generic)):
            dofs.setdefault(key, {})[name[len(joint) + 1:]] = None
    tables = {key: top.table(key, {}) for key in dofs}
    top.finish()
    entries = {(key, dof): tables[key].numbers(dof, (2,), None, expected="[min_deg, max_deg]")
               for key, table_dofs in dofs.items() for dof in table_dofs}
    for sub in tables.values():
        sub.finish()
    rom = np.empty((len(names), 2))
    for d, (name, j) in enumerate(zip(names, dof_joint, strict=True)):
        joint = JOINT_NAMES[j]
        dof = name[len(joint) + 1:]
        generic = joint[2:] if _side(joint) else joint
        key = joint if entries[joint, dof] is not None else generic
        entry = entries[key, dof]
        if entry is None:
            top.fail(None, f"no range of motion for DoF {name!r} "
                           f"(expected [{generic}] {dof} = [min_deg, max_deg])")
        if not entry[0] < entry[1]:
            tables[key].fail(dof, f"expected min < max, got {tables[key].data[dof]!r}")
        rom[d] = np.deg2rad(entry)
    return rom
