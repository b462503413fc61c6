"""OpenSim motion files (``.mot``): joint angles in degrees, named as OpenSim's coordinates.

The header is what OpenSim's Storage writes (``Coordinates``, ``version=1``, ``nRows``,
``nColumns`` counting the time column, ``inDegrees=yes``, ``endheader``), then a tab-separated
``time`` row of column names and one row per frame.

Coordinates follow the Rajagopal 2015 full-body model (opensim-models
``Models/RajagopalModel/Rajagopal2015.osim``, the OpenSense model): ground and body frames X
forward, Y up, Z to the right; a CustomJoint's rotations are rotation1 about Z, then X, then Y
(the hip, back and shoulder joints and the pelvis's free joint); the left hip's and
shoulder's adduction and rotation have coefficient -1, so a positive value is the same
anatomical motion on both sides. The ground is the one :func:`fgposer.io.trc.write_trc`
writes markers in (Pose2Sim's: Y up, (X, Y, Z) = our (y, z, x)), so a MOT and a TRC of one run
agree.

What maps (:data:`MAPPED`), each computed from our bone orientations, not copied from our
angles, so that it is exact for OpenSim's single joint:

- ``pelvis_tilt``, ``pelvis_list``, ``pelvis_rotation`` (the pelvis in ground, Z-X-Y) and
  ``pelvis_tx/ty/tz`` (m);
- ``hip_flexion``, ``hip_adduction``, ``hip_rotation`` (femur in pelvis);
- ``lumbar_extension``, ``lumbar_bending``, ``lumbar_rotation``: our three spine joints
  together (spine3 in pelvis), OpenSim having one back joint;
- ``arm_flex``, ``arm_add``, ``arm_rot``: the humerus in the thorax (our spine3), our clavicle
  included, OpenSim's arm at zero hanging down where ours is horizontal (T-pose);
- ``knee_angle`` (flexion positive in Rajagopal, negative in gait2392), ``ankle_angle``
  (dorsiflexion) and ``elbow_flex``: one-DoF hinges, our angle in degrees (OpenSim's ankle and
  elbow axes are oblique, ours are not: equal for motion in the joint's plane).

What does not map and is written under our own DoF name (``l_wrist_flexion``, ...): the ankle's
inversion (OpenSim's subtalar axis is oblique), the toes (the Rajagopal mtp axis is the
opposite of gait2392's), the forearm's supination (OpenSim's pro_sup has another zero), the
wrist, clavicle, neck and head.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.errors import FgposerError
from fgposer.geometry import matrix_to_euler

# our bone frame (x forward, y left, z up) -> OpenSim's (X forward, Y up, Z right): rows are
# OpenSim's axes in ours
A_OPENSIM_OURS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# a CustomJoint's rotation1, 2, 3 (Rajagopal's hip, back, acromial and ground_pelvis)
OPENSIM_ORDER = "ZXY"
# OpenSim's humerus at zero hangs down; ours is horizontal: OpenSim humerus = ours @ C
_ARM_DOWN = {"l": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # Rx(+90)
             "r": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])}  # Rx(-90)
# one-DoF hinges: OpenSim coordinate -> our DoF ({s}: side)
_HINGES = {"knee_angle": "{s}_knee_flexion", "ankle_angle": "{s}_ankle_dorsiflexion",
           "elbow_flex": "{s}_elbow_flexion"}
# three-DoF joints from a relative rotation: (columns, parent joint, child joint)
_BALLS = (
    (("hip_flexion", "hip_adduction", "hip_rotation"), "pelvis", "{s}_hip"),
    (("arm_flex", "arm_add", "arm_rot"), "spine3", "{s}_shoulder"),
)
_LUMBAR = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")
_PELVIS = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty",
           "pelvis_tz")
MAPPED: tuple[str, ...] = (
    *_PELVIS, *_LUMBAR,
    *(f"{c}_{s}" for s in ("r", "l") for names, _, _ in _BALLS for c in names),
    *(f"{c}_{s}" for s in ("r", "l") for c in _HINGES),
)
# our DoFs the mapped columns cover (the rest are written under their own names)
_COVERED = ("spine1", "spine2", "spine3", "l_hip", "r_hip", "l_shoulder", "r_shoulder",
            "pelvis")


def _euler_opensim(R_ours: np.ndarray) -> np.ndarray:
    """(..., 3) rad, OpenSim's Z-X-Y angles of a relative rotation given in our axes."""
    return matrix_to_euler(A_OPENSIM_OURS @ R_ours @ A_OPENSIM_OURS.T, OPENSIM_ORDER)


def mot_columns(skeleton, T_world_pelvis: np.ndarray, q: np.ndarray
                ) -> tuple[list[str], np.ndarray]:
    """Column names and values (F, C): angles in degrees, pelvis translations in m."""
    from fgposer.body import forward_kinematics
    from fgposer.io.bvh import M_OURS_BVH

    pose = forward_kinematics(skeleton, T_world_pelvis, q)
    R = pose.R_world_joint
    j = skeleton.joint_index
    names: list[str] = []
    cols: list[np.ndarray] = []
    # the pelvis in OpenSim's ground (the TRC's: v_ground = M.T v_ours)
    R_ground_pelvis = M_OURS_BVH.T @ R[:, 0] @ A_OPENSIM_OURS.T
    names += list(_PELVIS)
    cols += [np.degrees(matrix_to_euler(R_ground_pelvis, OPENSIM_ORDER)),
             T_world_pelvis[:, :3, 3] @ M_OURS_BVH]
    names += list(_LUMBAR)
    cols.append(np.degrees(_euler_opensim(np.swapaxes(R[:, 0], -1, -2) @ R[:, j("spine3")])))
    for s in ("r", "l"):
        sign = np.array([1.0, 1.0, 1.0]) if s == "r" else np.array([1.0, -1.0, -1.0])
        for columns, parent, child in _BALLS:
            rel = np.swapaxes(R[:, j(parent)], -1, -2) @ R[:, j(child.format(s=s))]
            if parent == "spine3":
                rel = rel @ _ARM_DOWN[s]
            names += [f"{c}_{s}" for c in columns]
            cols.append(np.degrees(_euler_opensim(rel)) * sign)
        for column, dof in _HINGES.items():
            names.append(f"{column}_{s}")
            cols.append(np.degrees(q[:, skeleton.dof_index(dof.format(s=s))])[:, None])
    hinge_dofs = {dof.format(s=s) for dof in _HINGES.values() for s in ("l", "r")}
    for d, dof in enumerate(skeleton.dof_names):
        joint = skeleton.joint_names[skeleton.dof_joint[d]]
        if joint in _COVERED or dof in hinge_dofs:
            continue
        names.append(dof)
        cols.append(np.degrees(q[:, d])[:, None])
    return names, np.concatenate(cols, axis=1)


def write_mot(path: str | os.PathLike, skeleton, t_s: np.ndarray, T_world_pelvis: np.ndarray,
              q: np.ndarray) -> None:
    """Write a pose sequence as an OpenSim ``.mot`` (module docstring); whole or not at
    all. FgposerError for shapes that do not match or non-finite values."""
    from fgposer.io.atomic import write_text_atomic

    t_s = np.asarray(t_s, dtype=float)
    T = np.asarray(T_world_pelvis, dtype=float)
    q = np.asarray(q, dtype=float)
    if T.shape != (len(t_s), 4, 4) or q.shape != (len(t_s), skeleton.n_dof) or not len(t_s):
        raise FgposerError(f"write_mot: expected t_s (F,), T_world_pelvis (F, 4, 4) and q (F, "
                           f"{skeleton.n_dof}), got {t_s.shape}, {T.shape} and {q.shape}")
    if not (np.isfinite(t_s).all() and np.isfinite(T).all() and np.isfinite(q).all()):
        raise FgposerError("write_mot: expected finite times and poses")
    names, values = mot_columns(skeleton, T, q)
    lines = ["Coordinates", "version=1", f"nRows={len(t_s)}", f"nColumns={len(names) + 1}",
             "inDegrees=yes", "",
             "Units are S.I. units (second, meters, Newtons, ...)",
             "Angles are in degrees.", "", "endheader", "\t".join(["time", *names])]
    for f in range(len(t_s)):
        lines.append("\t".join([f"{t_s[f]:.6f}", *(f"{x:.6f}" for x in values[f])]))
    write_text_atomic(path, "\n".join(lines) + "\n")


@dataclass(frozen=True, eq=False)
class MotTable:
    """A .mot file: ``names`` (C,) columns after time, ``t_s`` (F,), ``values`` (F, C) as in
    the file (degrees where ``in_degrees``)."""

    names: tuple[str, ...]
    t_s: np.ndarray
    values: np.ndarray
    in_degrees: bool

    def column(self, name: str) -> np.ndarray:
        if name not in self.names:
            raise FgposerError(f"no column {name!r}; columns are {', '.join(self.names)}")
        return self.values[:, self.names.index(name)]


def read_mot(path: str | os.PathLike) -> MotTable:
    """Read an OpenSim ``.mot`` / ``.sto`` table of numbers (header up to ``endheader``, a
    ``time`` row of names, rows of numbers). FgposerError naming the file and line."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise FgposerError(f"{path}: cannot read as text ({exc})") from None
    end = next((i for i, line in enumerate(lines) if line.strip().lower() == "endheader"), None)
    if end is None or end + 1 >= len(lines):
        raise FgposerError(f"{path}: expected a header ended by 'endheader' and a row of "
                           f"column names")
    keys = dict(line.split("=", 1) for line in lines[:end] if "=" in line)
    in_degrees = keys.get("inDegrees", "yes").strip().lower() == "yes"
    header = lines[end + 1].split("\t")
    if header[0].strip() != "time":
        raise FgposerError(f"{path}:{end + 2}: expected the first column 'time', got "
                           f"{header[0]!r}")
    rows = []
    for i, line in enumerate(lines[end + 2:], start=end + 3):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) != len(header):
            raise FgposerError(f"{path}:{i}: expected {len(header)} cells, got {len(cells)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise FgposerError(f"{path}:{i}: expected numbers") from None
    if not rows:
        raise FgposerError(f"{path}: no rows after the column names")
    data = np.array(rows)
    if not np.isfinite(data).all():
        raise FgposerError(f"{path}: a value is not finite")
    n = keys.get("nRows")
    if n is not None and re.fullmatch(r"[0-9]{1,18}", n.strip()) and int(n) != len(rows):
        raise FgposerError(f"{path}: nRows={n.strip()} but {len(rows)} rows")
    return MotTable(tuple(h.strip() for h in header[1:]), data[:, 0], data[:, 1:], in_degrees)


__all__ = ["MAPPED", "MotTable", "mot_columns", "read_mot", "write_mot"]
