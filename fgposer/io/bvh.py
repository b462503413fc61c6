"""BVH (Biovision hierarchy) motion reader.

Reads the hierarchy and motion of a ``.bvh`` file into a :class:`BvhMotion` in fgposer's
conventions (docs/design.md §2):

* **Axes.** BVH is Y up; our world is Z up. The proper rotation ``M_OURS_BVH`` maps a BVH
  vector (x, y, z) to ours (x', y', z') = (z, x, y): BVH up (+Y) becomes our up (+z), BVH +Z
  becomes our +x and BVH +X our +y. Offsets and root positions become ``M @ v``, rotations
  ``M @ R @ M.T``. Nothing else changes: the heading and the floor height stay the file's
  (retargeting deals with facing).
* **Rotations.** A joint's CHANNELS line lists its rotations in the order they apply, about
  the moving frame: "Zrotation Xrotation Yrotation" gives ``R = Rz(a) @ Rx(b) @ Ry(c)``
  (degrees in the file). ``R_parent_joint @ v_joint = v_parent``. Each joint's own order is
  used, so files mixing ZYX and ZXY read right.
* **Translations.** Position channels give the joint's translation in its parent frame and
  *replace* its OFFSET (the rest value), component by component; a component without a
  channel keeps its OFFSET. On the root this is the usual root trajectory; on other joints
  the per-frame values are kept in ``t_parent_joint_m`` and used by :meth:`BvhMotion.forward`.
* **End Sites** become joints named ``f"{parent}_end"`` (made unique), flagged in
  ``is_end_site``, with identity rotation.
* **Units** (metres per file unit) are detected from the figure height, see :func:`detect_unit`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fgposer.errors import FgposerError
from fgposer.geometry import (
    angle_between,
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    slerp_wxyz,
)

# BVH (x, y, z) -> ours (z, x, y): a cyclic permutation, det +1.
M_OURS_BVH = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# Candidate units, metres per file unit. The CMU unit is 1/0.45 inch (CMU's ASF length unit).
UNIT_CANDIDATES_M: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
}
FIGURE_HEIGHT_RANGE_M = (1.2, 2.2)  # plausible adult figure height, metres
TYPICAL_HEIGHT_M = 1.7
# Longest offset or translation read, m: far beyond any capture volume (a longer one is a
# corrupt file or a wrong unit_m), and short enough that forward kinematics' sums stay finite.
MAX_LENGTH_M = 1e6

_CHANNELS = {f"{a}{kind}": (kind, "XYZ".index(a)) for a in "XYZ"
             for kind in ("position", "rotation")}


# --------------------------------------------------------------------------- the motion


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """A skeleton and its motion, in our Z-up world and metres.

    J joints (End Sites included), F frames. Arrays:
    ``parents`` (J,) int, -1 for the root, parents before children; ``is_end_site`` (J,) bool;
    ``offsets_m`` (J, 3) rest translation of each joint in its parent frame, metres (the
    root's is its OFFSET); ``root_position_m`` (F, 3) root position in world, metres;
    ``R_parent_joint`` (F, J, 3, 3) local rotations (identity for end sites);
    ``t_parent_joint_m`` (F, J, 3) per-frame local translations, metres, only when a non-root
    joint has position channels (else None, and ``offsets_m`` is used).
    """

    name: str
    joint_names: tuple[str, ...]
    parents: np.ndarray
    is_end_site: np.ndarray
    offsets_m: np.ndarray
    rate_hz: float
    root_position_m: np.ndarray
    R_parent_joint: np.ndarray
    unit_m: float
    source: str
    t_parent_joint_m: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.R_parent_joint.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame, s."""
        return max(self.n_frames - 1, 0) / self.rate_hz

    def index(self, joint_name: str) -> int:
        """Index of ``joint_name``; ValueError listing the names if absent."""
        try:
            return self.joint_names.index(joint_name)
        except ValueError:
            raise FgposerError(f"{self.source}: no joint {joint_name!r}; joints are "
                             f"{', '.join(self.joint_names)}") from None

    def forward(self) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: ``R_world_joint`` (F, J, 3, 3) and ``p_world_joint`` (F, J, 3) m."""
        F, J = self.n_frames, self.n_joints
        R_world = np.empty((F, J, 3, 3))
        p_world = np.empty((F, J, 3))
        for j in range(J):
            p = self.parents[j]
            if p < 0:
                R_world[:, j] = self.R_parent_joint[:, j]
                p_world[:, j] = self.root_position_m
                continue
            t = self.offsets_m[j] if self.t_parent_joint_m is None else self.t_parent_joint_m[:, j]
            R_world[:, j] = R_world[:, p] @ self.R_parent_joint[:, j]
            p_world[:, j] = p_world[:, p] + np.einsum("fab,fb->fa", R_world[:, p],
                                                      np.broadcast_to(t, (F, 3)))
        return R_world, p_world

    def rest_positions(self) -> np.ndarray:
        """Joint positions (J, 3) m at zero rotations and rest offsets, root at the origin."""
        p = np.zeros((self.n_joints, 3))
        for j in range(1, self.n_joints):
            p[j] = p[self.parents[j]] + self.offsets_m[j]
        return p

    def frames(self, start: int, stop: int | None = None) -> BvhMotion:
        """Frames ``start:stop`` (Python slice semantics) as a new motion."""
        sl = slice(start, stop)
        t = None if self.t_parent_joint_m is None else self.t_parent_joint_m[sl]
        return replace(self, root_position_m=self.root_position_m[sl],
                       R_parent_joint=self.R_parent_joint[sl], t_parent_joint_m=t)

    def resample(self, rate_hz: float) -> BvhMotion:
        """Resample at ``rate_hz`` over times 0, 1/rate_hz, ... <= duration_s.

        Local rotations are interpolated by quaternion SLERP along the shortest arc,
        translations linearly. A sample time that falls on an original frame reproduces it.
        """
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise FgposerError(f"resample: expected a positive rate in Hz, got {rate_hz}")
        F = self.n_frames
        if F < 2:
            return replace(self, rate_hz=float(rate_hz))
        n = int(math.floor(self.duration_s * rate_hz + 1e-9)) + 1
        x = np.arange(n) * (self.rate_hz / rate_hz)  # sample times in original frames
        i0 = np.minimum(np.floor(x + 1e-9).astype(int), F - 2)
        u = np.clip(x - i0, 0.0, 1.0)

        def lerp(a: np.ndarray) -> np.ndarray:
            w = u.reshape((n,) + (1,) * (a.ndim - 1))
            return (1.0 - w) * a[i0] + w * a[i0 + 1]

        q = matrix_to_quat_wxyz(self.R_parent_joint)  # (F, J, 4)
        q_interp = slerp_wxyz(q[i0], q[i0 + 1], u[:, None])
        t = None if self.t_parent_joint_m is None else lerp(self.t_parent_joint_m)
        return replace(self, rate_hz=float(rate_hz), root_position_m=lerp(self.root_position_m),
                       R_parent_joint=quat_wxyz_to_matrix(q_interp), t_parent_joint_m=t)


# --------------------------------------------------------------------------- units, lead-in


def _height_along_up(positions: np.ndarray) -> float:
    z = positions[..., 2]
    return float(z.max() - z.min())


def detect_unit(rest_positions: np.ndarray, p_world: np.ndarray | None = None,
                source: str = "<bvh>") -> float:
    """Metres per file unit, chosen from ``UNIT_CANDIDATES_M``.

    ``rest_positions`` (J, 3) and ``p_world`` (F, J, 3) are in file units with z up. The
    figure height is the vertical extent of the rest pose (End Sites included); when no
    candidate makes it 1.2-2.2 m (e.g. a rest pose lying down or collapsed), the median over
    frames of the motion's vertical extent is tried. Among fitting units the one closest to
    1.7 m (in ratio) wins. ValueError when none fits: pass ``unit_m`` explicitly then.
    """
    heights = [("rest pose", _height_along_up(rest_positions))]
    if p_world is not None and len(p_world):
        z = p_world[..., 2]
        heights.append(("motion", float(np.median(z.max(axis=1) - z.min(axis=1)))))
    lo, hi = FIGURE_HEIGHT_RANGE_M
    for _, h in heights:
        fits = [u for u in UNIT_CANDIDATES_M.values() if lo <= h * u <= hi]
        if fits:
            return min(fits, key=lambda u: abs(math.log(h * u / TYPICAL_HEIGHT_M)))
    tried = ", ".join(f"{what} {h:.4g}" for what, h in heights)
    raise FgposerError(f"{source}: cannot detect the length unit: figure height in file units "
                     f"({tried}) fits none of {sorted(UNIT_CANDIDATES_M)} for a {lo}-{hi} m "
                     f"figure; pass unit_m")


# Lead-in detection, on the "step score": per frame, the median over moving joints of the
# joint's rotation change to the next frame divided by that joint's median change over the clip
# (1 = an ordinary frame; the median over joints ignores a few joints that flip).
LEAD_IN_JUMP = 5.0  # a lead-in must start with a step this many times the ordinary one
LEAD_IN_SETTLED = 2.0  # the lead-in ends at the first step below this (back to ordinary)
LEAD_IN_MAX_S = 0.5  # longest lead-in looked for, s
_HELD = 1e-6  # a step score below this is an exactly repeated frame (a held T-pose)
_STILL_JOINT_RAD = 1e-3  # joints whose median step is below this are left out of the score


def step_score(motion: BvhMotion) -> np.ndarray:
    """Per-frame step score (F-1,): how much larger than usual the change to the next frame is.

    For each joint that moves, the angle (rad) of ``R_k^T R_{k+1}`` over the joint's median
    angle in the clip; the score is the median of that ratio over those joints.
    """
    R = motion.R_parent_joint[:, ~motion.is_end_site]
    if len(R) < 2:
        return np.zeros(0)
    angle = angle_between(R[:-1], R[1:])
    usual = np.median(angle, axis=0)
    moving = usual > _STILL_JOINT_RAD
    if not moving.any():
        return np.zeros(len(angle))
    return np.median(angle[:, moving] / usual[moving], axis=1)


def lead_in_frames(motion: BvhMotion) -> int:
    """Number of frames to drop at the start: a T-pose, or a blend-in from the zero pose.

    Both are joined to the real motion by steps far larger than the clip's ordinary
    frame-to-frame change (:func:`step_score`): a single jump after a T-pose frame, a
    decaying run of large steps for a blend-in. The lead-in is the run of steps at the start
    (after any exactly repeated frames, a held T-pose) that stay above ``LEAD_IN_SETTLED``
    while still decaying, provided it opens with a step above ``LEAD_IN_JUMP``; it is at most
    ``LEAD_IN_MAX_S`` long. A clip that starts in its motion gives 0.
    """
    score = step_score(motion)
    limit = min(int(round(LEAD_IN_MAX_S * motion.rate_hz)), len(score) - 1)
    n = 0
    while n < limit and score[n] < _HELD:
        n += 1
    if n >= limit or score[n] <= LEAD_IN_JUMP:
        return 0
    n += 1
    while n < limit and LEAD_IN_SETTLED < score[n] <= score[n - 1]:
        n += 1
    return n


# --------------------------------------------------------------------------- parsing


class _Tokens:
    """Whitespace-separated tokens of the hierarchy, each with its 1-based line number."""

    def __init__(self, lines: list[str], source: str):
        self.items = [(tok, n) for n, line in enumerate(lines, 1) for tok in line.split()]
        self.pos = 0
        self.source = source
        self.last_line = len(lines)

    def error(self, expected: str, line: int | None = None) -> FgposerError:
        if line is None:
            line = self.items[self.pos][1] if self.pos < len(self.items) else self.last_line
        got = (repr(self.items[self.pos][0]) if self.pos < len(self.items)
               else "the end of the hierarchy")
        return FgposerError(f"{self.source}:{line}: expected {expected}, got {got}")

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def take(self, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(expected)
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        if self.peek() != word:
            raise self.error(repr(word))
        return self.take(word)[1]

    def number(self, what: str) -> float:
        tok, line = self.take(what)
        try:
            value = float(tok)
        except ValueError:
            self.pos -= 1
            raise self.error(what) from None
        if not math.isfinite(value):
            self.pos -= 1
            raise self.error(what)
        return value

    def rest_of_line(self, what: str) -> str:
        """The remaining tokens on the current token's line, joined (a joint's name)."""
        if self.pos >= len(self.items):
            raise self.error(what)
        line = self.items[self.pos][1]
        words = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line \
                and self.items[self.pos][0] != "{":
            words.append(self.items[self.pos][0])
            self.pos += 1
        if not words:
            raise self.error(what)
        return " ".join(words)


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[tuple[str, int]]  # (kind, axis) per channel, in file order
    end_site: bool


def _parse_joint(tok: _Tokens, joints: list[_Joint], parent: int, end_site: bool,
                 name: str) -> None:
    tok.expect("{")
    index = len(joints)
    joint = _Joint(name, parent, np.zeros(3), [], end_site)
    joints.append(joint)
    while True:
        word = tok.peek()
        if word == "OFFSET":
            tok.take("OFFSET")
            joint.offset = np.array([tok.number("an OFFSET number") for _ in range(3)])
        elif word == "CHANNELS" and not end_site:
            tok.take("CHANNELS")
            count_tok, count_line = tok.take("a channel count")
            count = _whole_number(count_tok)
            if count is None:
                tok.pos -= 1
                raise tok.error("a channel count (integer)")
            for _ in range(count):
                name_tok, line = tok.take(f"{count_tok} channel names")
                key = name_tok[0].upper() + name_tok[1:].lower()
                if key not in _CHANNELS:
                    tok.pos -= 1
                    raise tok.error(f"{count_tok} channel names from "
                                    f"{', '.join(_CHANNELS)}")
                joint.channels.append(_CHANNELS[key])
        elif word == "JOINT" and not end_site:
            tok.take("JOINT")
            _parse_joint(tok, joints, index, False, tok.rest_of_line("a joint name"))
        elif word == "End" and not end_site:
            tok.take("End")
            if (tok.peek() or "").lower() != "site":
                raise tok.error("'Site' after 'End'")
            tok.take("Site")
            _parse_joint(tok, joints, index, True, f"{name}_end")
        elif word == "}":
            tok.take("}")
            return
        else:
            raise tok.error("OFFSET, '}'" if end_site
                            else "OFFSET, CHANNELS, JOINT, End Site or '}'")


def _unique(names: list[str]) -> tuple[str, ...]:
    seen: set[str] = set()
    out = []
    for name in names:
        candidate, k = name, 1
        while candidate in seen:
            k += 1
            candidate = f"{name}{k}"
        seen.add(candidate)
        out.append(candidate)
    return tuple(out)


def _whole_number(text: str) -> int | None:
    """``text`` as an int if it is ASCII digits that an int64 holds, else None (str.isdigit
    also takes '²', which int() refuses, and int() refuses more than 4300 digits)."""
    return int(text) if re.fullmatch(r"[0-9]{1,18}", text) else None


def _header_value(lines: list[str], index: int, label: str, source: str) -> str:
    if index >= len(lines) or not lines[index].strip().startswith(label):
        got = repr(lines[index].strip()) if index < len(lines) else "the end of the file"
        raise FgposerError(f"{source}:{index + 1}: expected '{label} <value>', got {got}")
    return lines[index].strip()[len(label):].strip()


def _parse_motion(lines: list[str], start: int, n_channels: int, source: str
                  ) -> tuple[np.ndarray, float]:
    """Parse "Frames:", "Frame Time:" and the frame lines; return values (F, C), frame time s."""
    frames_text = _header_value(lines, start, "Frames:", source)
    n_frames = _whole_number(frames_text)
    if n_frames is None:
        raise FgposerError(f"{source}:{start + 1}: expected 'Frames: <integer>', got "
                         f"{lines[start].strip()!r}")
    dt_text = _header_value(lines, start + 1, "Frame Time:", source)
    try:
        frame_time = float(dt_text)
    except ValueError:
        frame_time = math.nan
    if not (0 < frame_time < math.inf and math.isfinite(1.0 / frame_time)):
        raise FgposerError(f"{source}:{start + 2}: expected 'Frame Time: <seconds> > 0', got "
                         f"{lines[start + 1].strip()!r}")
    first = start + 2
    numbers = [(n, line.split()) for n, line in enumerate(lines[first:], first + 1)
               if line.strip()]
    for n, words in numbers:
        if len(words) != n_channels:
            raise FgposerError(f"{source}:{n}: expected {n_channels} values on a frame line "
                             f"(one per channel), got {len(words)}")
    if len(numbers) != n_frames:
        raise FgposerError(f"{source}:{start + 1}: expected {n_frames} frame lines after "
                         f"'Frames: {n_frames}', found {len(numbers)}")
    try:
        values = np.array([w for _, words in numbers for w in words], dtype=float)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for n, words in numbers:
            for k, w in enumerate(words):
                try:
                    ok = math.isfinite(float(w))
                except ValueError:
                    ok = False
                if not ok:
                    raise FgposerError(f"{source}:{n}: expected a finite number as value "
                                     f"{k + 1}, got {w!r}") from None
    return values.reshape(n_frames, n_channels), frame_time


def _rate_from_frame_time(frame_time: float) -> float:
    """1 / frame_time, snapped to a whole number of Hz when the file rounded it (.0083333)."""
    rate = 1.0 / frame_time
    whole = round(rate)
    return float(whole) if whole > 0 and abs(rate - whole) < 1e-4 * rate else rate


def read_bvh(path: str | Path, unit_m: float | None = None,
             drop_lead_in: bool = False) -> BvhMotion:
    """Read a BVH file into a :class:`BvhMotion` (our Z-up axes, metres).

    ``unit_m`` (metres per file unit) overrides :func:`detect_unit`. ``drop_lead_in`` drops
    the frames :func:`lead_in_frames` finds (T-pose or blend-in). ValueError naming the file
    and line for a malformed file.
    """
    path = Path(path)
    source = str(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    motion_at = next((i for i, line in enumerate(lines) if line.split()[:1] == ["MOTION"]), None)
    if motion_at is None:
        raise FgposerError(f"{source}:{len(lines)}: expected a MOTION section after the "
                         f"HIERARCHY, reached the end of the file")
    tok = _Tokens(lines[:motion_at], source)
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    joints: list[_Joint] = []
    _parse_joint(tok, joints, -1, False, tok.rest_of_line("the root joint's name"))
    if tok.peek() is not None:
        raise tok.error("MOTION after the root joint's closing '}' (one ROOT per file)")

    n_channels = sum(len(j.channels) for j in joints)
    values, frame_time = _parse_motion(lines, motion_at + 1, n_channels, source)
    F, J = len(values), len(joints)

    offsets = np.array([j.offset for j in joints])  # file units, BVH axes
    translation = np.broadcast_to(offsets, (F, J, 3)).copy()
    R_bvh = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    moving = np.zeros(J, dtype=bool)  # a non-root joint with position channels
    column = 0
    for j, joint in enumerate(joints):
        cols = np.arange(column, column + len(joint.channels))
        column += len(joint.channels)
        rot = [(c, axis) for c, (kind, axis) in zip(cols, joint.channels, strict=True)
               if kind == "rotation"]
        for c, (kind, axis) in zip(cols, joint.channels, strict=True):
            if kind == "position":
                translation[:, j, axis] = values[:, c]
                moving[j] |= j > 0
        # Compose the rotations in file order, three at a time (euler_to_matrix wants three).
        for k in range(0, len(rot), 3):
            chunk = rot[k:k + 3]
            angles = np.zeros((F, 3))
            angles[:, :len(chunk)] = np.radians(values[:, [c for c, _ in chunk]])
            order = "".join("XYZ"[a] for _, a in chunk).ljust(3, "X")
            R_bvh[:, j] = R_bvh[:, j] @ euler_to_matrix(angles, order)

    M = M_OURS_BVH
    offsets_ours = offsets @ M.T
    translation_ours = translation @ M.T
    R_ours = M @ R_bvh @ M.T
    names = _unique([j.name for j in joints])
    parents = np.array([j.parent for j in joints], dtype=int)
    is_end = np.array([j.end_site for j in joints], dtype=bool)

    if unit_m is None:
        every = slice(None, None, max(F // 200, 1))  # ~200 frames are plenty for a height
        in_file_units = BvhMotion(path.stem, names, parents, is_end, offsets_ours, 1.0,
                                  translation_ours[every, 0], R_ours[every], 1.0, source,
                                  translation_ours[every] if moving.any() else None)
        unit_m = detect_unit(in_file_units.rest_positions(), in_file_units.forward()[1], source)
    elif not (unit_m > 0 and math.isfinite(unit_m)):
        raise FgposerError(f"{source}: unit_m: expected metres per file unit > 0, got {unit_m}")

    with np.errstate(over="ignore"):  # an overflow is inf, refused just below
        longest_m = max(np.abs(offsets_ours).max(initial=0.0),
                        np.abs(translation_ours).max(initial=0.0)) * unit_m
    if not longest_m <= MAX_LENGTH_M:
        raise FgposerError(f"{source}: a length of {longest_m:.3g} m (at {unit_m:g} m per file "
                           f"unit); expected lengths within {MAX_LENGTH_M:g} m (a wrong number "
                           f"in the file, or a wrong unit_m)")
    motion = BvhMotion(
        name=path.stem,
        joint_names=names,
        parents=parents,
        is_end_site=is_end,
        offsets_m=offsets_ours * unit_m,
        rate_hz=_rate_from_frame_time(frame_time),
        root_position_m=translation_ours[:, 0] * unit_m,
        R_parent_joint=R_ours,
        unit_m=float(unit_m),
        source=source,
        t_parent_joint_m=translation_ours * unit_m if moving.any() else None,
    )
    if drop_lead_in:
        motion = motion.frames(lead_in_frames(motion))
    return motion


# --------------------------------------------------------------------------- writer

# Metres per unit of the lengths a writer may use. BVH files are most often in cm (Mixamo,
# MotionBuilder, Unity's importer); Blender's importer reads one file unit as one metre, so
# a cm file is imported with its Scale set to 0.01 (docs/exports.md).
WRITE_UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
WRITE_ROTATION_ORDER = "ZXY"  # the CMU and Mixamo files' channel order
# a leaf joint's End Site: the landmark its bone carries at its tip
_END_SITES = {"head": "head_top", "l_wrist": "l_index", "r_wrist": "r_index",
              "l_toe": "l_sole_toe", "r_toe": "r_sole_toe"}
_END_SITE_M = 0.05  # along the bone, for a leaf without such a landmark


def _end_site_offset(skeleton, j: int) -> np.ndarray:
    landmark = skeleton.landmarks.get(_END_SITES.get(skeleton.joint_names[j], ""))
    if landmark is not None and landmark[0] == j:
        return np.asarray(landmark[1], dtype=float)
    direction = skeleton.offsets[j]
    norm = np.linalg.norm(direction)
    return _END_SITE_M * (direction / norm if norm > 0 else np.array([0.0, 0.0, 1.0]))


def write_bvh(path: str | Path, skeleton, T_world_pelvis: np.ndarray, q: np.ndarray,
              rate_hz: float, unit: str = "cm", order: str = WRITE_ROTATION_ORDER) -> None:
    """Write a pose sequence of our body model as a BVH file.

    The hierarchy is our skeleton (joint names as ours, rest OFFSETs its offsets, an End
    Site at each leaf's tip), the root with 6 channels (position then rotation) and every
    other joint with 3 rotation channels in ``order``, in degrees. Axes are BVH's Y up:
    a vector of ours v becomes ``M_OURS_BVH.T @ v`` and a rotation R ``M.T @ R @ M`` (the
    reader's map backwards). Lengths in ``unit`` (:data:`WRITE_UNITS_M`).

    Args:
        T_world_pelvis: (F, 4, 4) root poses; q: (F, D) joint angles, rad, in the skeleton's
            DoF order (both finite; FgposerError otherwise).
        rate_hz: frames per second (Frame Time = 1 / rate_hz).
    The file is written whole through a temporary file beside it (never half-written).
    """
    from fgposer.body import forward_kinematics
    from fgposer.io.atomic import write_text_atomic

    if unit not in WRITE_UNITS_M:
        raise FgposerError(f"unit: expected one of {', '.join(WRITE_UNITS_M)}, got {unit!r}")
    if sorted(order.upper()) != ["X", "Y", "Z"]:
        raise FgposerError(f"order: expected a permutation of XYZ, got {order!r}")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise FgposerError(f"rate_hz: expected a positive frame rate, got {rate_hz}")
    T = np.asarray(T_world_pelvis, dtype=float)
    q = np.asarray(q, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or q.shape != (len(T), skeleton.n_dof):
        raise FgposerError(f"write_bvh: expected T_world_pelvis (F, 4, 4) and q (F, "
                           f"{skeleton.n_dof}), got {T.shape} and {q.shape}")
    if len(T) == 0 or not (np.isfinite(T).all() and np.isfinite(q).all()):
        raise FgposerError("write_bvh: expected at least one frame, all of it finite")
    order = order.upper()
    scale = 1.0 / WRITE_UNITS_M[unit]
    M = M_OURS_BVH
    pose = forward_kinematics(skeleton, T, q)
    R_world = pose.R_world_joint
    parents = skeleton.parents
    R_local = R_world.copy()
    R_local[:, 1:] = np.swapaxes(R_world[:, parents[1:]], -1, -2) @ R_world[:, 1:]
    angles = np.degrees(matrix_to_euler(M.T @ R_local @ M, order))  # (F, J, 3)
    root = (T[:, :3, 3] @ M) * scale  # (M.T @ p) for each row
    rotation_channels = " ".join(f"{axis}rotation" for axis in order)
    children = {j: [c for c in range(skeleton.n_joints) if parents[c] == j]
                for j in range(skeleton.n_joints)}

    lines = ["HIERARCHY"]
    order_dfs: list[int] = []  # the joints in the order their channels appear

    def vec(v: np.ndarray) -> str:
        return " ".join(f"{x:.6f}" for x in (M.T @ v) * scale)

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        name = skeleton.joint_names[j]
        order_dfs.append(j)
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {vec(skeleton.offsets[j] if j else np.zeros(3))}")
        if j == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rotation_channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rotation_channels}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {vec(_end_site_offset(skeleton, j))}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    values = np.concatenate([root, angles[:, order_dfs].reshape(len(T), -1)], axis=1)
    lines += ["MOTION", f"Frames: {len(T)}", f"Frame Time: {1.0 / rate_hz:.8f}"]
    lines += [" ".join(f"{x:.6f}" for x in row) for row in values]
    write_text_atomic(path, "\n".join(lines) + "\n")
