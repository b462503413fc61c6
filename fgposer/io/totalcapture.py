"""TotalCapture (Trumble et al., BMVC 2017; University of Surrey): the paper's benchmark.

The dataset is under licence and not here; these readers follow its published layout and
the public loaders that read it (the TotalCapture-Toolbox, TransPose's and PNP's
preprocessing, DIP's reader; docs/real-data.md, "TotalCapture", says which field comes from
where). A sequence folder ``S1/acting1/`` holds (names vary a little between releases, so
:func:`find_sequence` looks by pattern):

- ``*_Xsens_AuxFields.sensors`` (or ``*_Xsens.sensors``), the 13 Xsens IMUs at 60 Hz. Line 1:
  ``n_sensors<TAB>n_frames``; then per frame a line with the frame number (from 1) and one
  line per sensor: ``name<TAB>values``, the quaternion w x y z (sensor -> Xsens world) then
  the specific force in the sensor frame, gravity included, m/s² (AuxFields adds gyro and
  magnetometer, 13 values; the plain file has 7). Sensor names: :data:`SENSOR_SEGMENTS`.
- ``*_calib_imu_ref.txt`` and ``*_calib_imu_bone.txt``: line 1 the count, then ``name<TAB>x y
  z w`` (note: x y z w here, w first in the .sensors). The loaders compose a bone's Vicon
  orientation as ``R_vicon_bone = R(q_ref) @ R(q_imu) @ R(q_bone).T``: q_ref takes the Xsens
  world to Vicon's, q_bone is the sensor in its bone's frame (:func:`read_imu_calibration`).
- ``calibration.cal`` (at the dataset's root): line 1 ``n_cameras distortion_order``, then per
  camera ``min_row max_row min_col max_col``, ``fx fy cx cy`` (px), ``k`` (one radial term on
  normalised coordinates), three rows of R and t (m), ``p_cam = R p_vicon + t``.
- ``gt_skel_gbl_pos.txt`` / ``gt_skel_gbl_ori.txt``: the Vicon truth, a header of 21 joint
  names (:data:`VICON_JOINTS`), then one row per frame, joints separated by tabs and their
  values by spaces; positions in inches, orientations as quaternions x y z w. The Vicon world
  is Y up; everything is returned in our Z-up world through ``fgposer.io.bvh.M_OURS_BVH``
  (ours = M @ vicon), lengths in metres.
- ``TC_S1_acting1_cam1.mp4`` ... ``cam8``: the videos (1920x1080, 60 fps).

Frames: IMU, Vicon and video are at 60 fps, frame k of each at t = k / 60; the loaders disagree
on whether the streams start or end together when their lengths differ (the Toolbox aligns
the starts, PNP the ends), so nothing here trims them; see docs/real-data.md.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.camera import Camera
from fgposer.geometry import quat_wxyz_to_matrix
from fgposer.io.bvh import M_OURS_BVH
from fgposer.io.imu_files import ImuFileError, SensorSamples, unit_quaternions

RATE_HZ = 60.0
INCH_M = 0.0254
# the 13 Xsens sensors, in file order -> the fgposer segment each is strapped to
SENSOR_SEGMENTS: dict[str, str] = {
    "Head": "head", "Sternum": "spine3", "Pelvis": "pelvis",
    "L_UpArm": "l_upper_arm", "R_UpArm": "r_upper_arm",
    "L_LowArm": "l_forearm", "R_LowArm": "r_forearm",
    "L_UpLeg": "l_thigh", "R_UpLeg": "r_thigh",
    "L_LowLeg": "l_shank", "R_LowLeg": "r_shank",
    "L_Foot": "l_foot", "R_Foot": "r_foot",
}
VICON_JOINTS = ("Hips", "Spine", "Spine1", "Spine2", "Spine3", "Neck", "Head",
                "RightShoulder", "RightArm", "RightForeArm", "RightHand",
                "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
                "RightUpLeg", "RightLeg", "RightFoot", "LeftUpLeg", "LeftLeg", "LeftFoot")
# the 16 joints the benchmark scores (the Toolbox's joints_filter) -> ours
EVAL_JOINTS: dict[str, str] = {
    "Hips": "pelvis", "RightUpLeg": "r_hip", "RightLeg": "r_knee", "RightFoot": "r_ankle",
    "LeftUpLeg": "l_hip", "LeftLeg": "l_knee", "LeftFoot": "l_ankle", "Spine": "spine1",
    "Neck": "neck", "Head": "head", "LeftArm": "l_shoulder", "LeftForeArm": "l_elbow",
    "LeftHand": "l_wrist", "RightArm": "r_shoulder", "RightForeArm": "r_elbow",
    "RightHand": "r_wrist",
}


class TotalCaptureError(ImuFileError):
    """A TotalCapture file that does not have the published layout; names file and line."""


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise TotalCaptureError(f"{path}: cannot read ({exc.strerror})") from None


def _numbers(path: Path, line_no: int, text: str, n: int | None, what: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise TotalCaptureError(f"{path}:{line_no}: expected {what}, got {text.strip()!r:.80}") \
            from None
    if (n is not None and len(values) != n) or not np.isfinite(values).all():
        raise TotalCaptureError(f"{path}:{line_no}: expected {what}"
                                f"{'' if n is None else f' ({n} numbers)'}, got "
                                f"{text.strip()!r:.80}")
    return values


def read_sensors(path: str | os.PathLike) -> dict[str, SensorSamples]:
    """Read a ``.sensors`` file: sensor name -> SensorSamples (t_s = (frame - 1) / 60 s,
    quat_wxyz sensor -> Xsens world, acc_m_s2 in the sensor frame with gravity)."""
    path = Path(path)
    lines = _lines(path)
    if not lines:
        raise TotalCaptureError(f"{path}: empty; expected 'n_sensors<TAB>n_frames' on line 1")
    head = _numbers(path, 1, lines[0], 2, "'n_sensors<TAB>n_frames'")
    n_sensors, n_frames = int(head[0]), int(head[1])
    if n_sensors <= 0 or n_frames <= 0 or head[0] != n_sensors or head[1] != n_frames:
        raise TotalCaptureError(f"{path}:1: expected two positive whole numbers, got "
                                f"{lines[0]!r}")
    names: list[str] = []
    values = []
    i = 1
    for frame in range(1, n_frames + 1):
        if i >= len(lines):
            raise TotalCaptureError(f"{path}: the header says {n_frames} frames, the file ends "
                                    f"in frame {frame} (line {i + 1})")
        number = lines[i].strip()
        if number != str(frame):
            raise TotalCaptureError(f"{path}:{i + 1}: expected frame number {frame}, got "
                                    f"{number!r:.40}")
        rows = lines[i + 1:i + 1 + n_sensors]
        if len(rows) < n_sensors:
            raise TotalCaptureError(f"{path}: frame {frame} has {len(rows)} of {n_sensors} "
                                    f"sensor lines")
        frame_values = []
        for k, row in enumerate(rows):
            name, _, rest = row.strip().partition("\t")
            if not rest:
                name, _, rest = row.strip().partition(" ")
            line_no = i + 2 + k
            if frame == 1:
                names.append(name)
            elif name != names[k]:
                raise TotalCaptureError(f"{path}:{line_no}: expected sensor {names[k]!r} "
                                        f"(the order of frame 1), got {name!r}")
            v = _numbers(path, line_no, rest, None, "a quaternion w x y z and accelerations")
            if len(v) not in (7, 13):
                raise TotalCaptureError(f"{path}:{line_no}: expected 7 values (quaternion w x y "
                                        f"z, acceleration) or 13 (plus gyro and magnetometer), "
                                        f"got {len(v)}")
            frame_values.append(v[:7])
        values.append(frame_values)
        i += 1 + n_sensors
    if len(set(names)) != len(names):
        raise TotalCaptureError(f"{path}: a sensor name appears twice in a frame: {names}")
    data = np.array(values)  # (F, S, 7)
    t_s = np.arange(n_frames) / RATE_HZ
    out = {}
    for k, name in enumerate(names):
        line_nos = 3 + k + np.arange(n_frames) * (1 + n_sensors)  # 1-based, for errors
        quat, fixed = unit_quaternions(data[:, k, :4], path, line_nos,
                                       f"sensor {name}'s quaternion")
        notes = (f"renormalised {fixed} quaternions",) if fixed else ()
        out[name] = SensorSamples(name, path, t_s, quat, data[:, k, 4:7], RATE_HZ, notes=notes)
    return out


def _quaternion_table(path: Path) -> dict[str, np.ndarray]:
    """``count`` then ``name x y z w`` lines -> name -> (3, 3) rotation."""
    lines = [line for line in _lines(path) if line.strip()]
    if not lines:
        raise TotalCaptureError(f"{path}: empty; expected the sensor count on line 1")
    count = _numbers(path, 1, lines[0], 1, "the sensor count")
    out = {}
    for k, line in enumerate(lines[1:], start=2):
        name, *rest = line.split()
        xyzw = _numbers(path, k, " ".join(rest), 4, "a name and a quaternion x y z w")
        wxyz = np.r_[xyzw[3], xyzw[:3]]
        norm = np.linalg.norm(wxyz)
        if not 0.9 < norm < 1.1:
            raise TotalCaptureError(f"{path}:{k}: quaternion of norm {norm:.3f}, expected 1")
        out[name] = quat_wxyz_to_matrix(wxyz / norm)
    if len(out) != int(count[0]):
        raise TotalCaptureError(f"{path}: line 1 says {int(count[0])} sensors, the file has "
                                f"{len(out)}")
    return out


@dataclass(frozen=True, eq=False)
class ImuCalibration:
    """The dataset's own IMU calibration, per sensor: ``R_vicon_imuworld`` (3, 3), the Xsens
    world in Vicon's (from calib_imu_ref), and ``R_bone_sensor`` (3, 3), the sensor in its
    bone's frame (from calib_imu_bone); R_vicon_bone = R_vicon_imuworld R_imuworld_sensor
    R_bone_sensor.T."""

    R_vicon_imuworld: dict[str, np.ndarray]
    R_bone_sensor: dict[str, np.ndarray]

    def bone_in_vicon(self, name: str, quat_wxyz: np.ndarray) -> np.ndarray:
        """(N, 3, 3) the bone's orientation in the Vicon world from sensor ``name``'s
        orientations (N, 4)."""
        return (self.R_vicon_imuworld[name] @ quat_wxyz_to_matrix(quat_wxyz)
                @ self.R_bone_sensor[name].T)


def read_imu_calibration(ref_path: str | os.PathLike, bone_path: str | os.PathLike
                         ) -> ImuCalibration:
    """Read ``*_calib_imu_ref.txt`` and ``*_calib_imu_bone.txt`` (same sensors in both)."""
    ref = _quaternion_table(Path(ref_path))
    bone = _quaternion_table(Path(bone_path))
    if set(ref) != set(bone):
        raise TotalCaptureError(f"{bone_path}: sensors {sorted(bone)} differ from {ref_path}'s "
                                f"{sorted(ref)}")
    return ImuCalibration(ref, bone)


def read_calibration_cal(path: str | os.PathLike) -> dict[str, Camera]:
    """Read ``calibration.cal``: cam1..camN -> Camera in our Z-up world (R_cam_ours =
    R_cam_vicon M.T, t as given, m), one radial distortion term as k1."""
    path = Path(path)
    lines = [(k, line) for k, line in enumerate(_lines(path), start=1) if line.strip()]
    if not lines:
        raise TotalCaptureError(f"{path}: empty; expected 'n_cameras distortion_order'")
    head = _numbers(path, lines[0][0], lines[0][1], 2, "'n_cameras distortion_order'")
    n = int(head[0])
    if n <= 0 or len(lines) < 1 + 7 * n:
        raise TotalCaptureError(f"{path}: expected {n} cameras of 7 lines each after line "
                                f"{lines[0][0]}, found {len(lines) - 1} lines")
    cameras = {}
    for c in range(n):
        block = lines[1 + 7 * c:8 + 7 * c]
        rows = [_numbers(path, k, text, m, what) for (k, text), m, what in zip(
            block, (4, 4, None, 3, 3, 3, 3),
            ("min_row max_row min_col max_col", "fx fy cx cy", "distortion", "a row of R",
             "a row of R", "a row of R", "t x y z"), strict=True)]
        min_row, max_row, min_col, max_col = rows[0]
        width_px, height_px = max_col - min_col + 1, max_row - min_row + 1
        if not all(math.isfinite(v) and v == round(v) for v in (width_px, height_px)):
            raise TotalCaptureError(f"{path}:{block[0][0]}: expected whole pixel bounds "
                                    f"'min_row max_row min_col max_col', got "
                                    f"{block[0][1].strip()!r:.80}")
        fx, fy, cx, cy = rows[1]
        dist = np.zeros(5)
        dist[0] = rows[2][0] if len(rows[2]) else 0.0
        R = np.array(rows[3:6])
        name = f"cam{c + 1}"
        try:
            cameras[name] = Camera(
                name=name, width_px=int(width_px), height_px=int(height_px),
                K=np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), dist=dist,
                R_cam_world=R @ M_OURS_BVH.T, t_cam_world=np.asarray(rows[6]))
        except ValueError as exc:
            raise TotalCaptureError(f"{path}: camera {c + 1} (line {block[0][0]}): {exc}") \
                from None
    return cameras


@dataclass(frozen=True, eq=False)
class ViconTruth:
    """The Vicon skeleton: ``joint_names`` (J,), ``p_world_m`` (F, J, 3) m and, when read,
    ``R_world_joint`` (F, J, 3, 3), in our Z-up world; ``t_s`` (F,) = frame / 60."""

    joint_names: tuple[str, ...]
    t_s: np.ndarray
    p_world_m: np.ndarray
    R_world_joint: np.ndarray | None = None


def _vicon_table(path: Path, width: int) -> tuple[tuple[str, ...], np.ndarray, list[int]]:
    """(joint names, values (F, J, width), the line number of each frame)."""
    lines = _lines(path)
    if not lines:
        raise TotalCaptureError(f"{path}: empty; expected a header of joint names")
    names = tuple(n for n in re.split(r"[\t ]+", lines[0].strip()) if n)
    rows, line_numbers = [], []
    for k, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        line_numbers.append(k)
        cells = [c for c in line.rstrip("\n").split("\t") if c.strip()]
        if len(cells) != len(names):
            raise TotalCaptureError(f"{path}:{k}: expected {len(names)} joints (tab-separated), "
                                    f"got {len(cells)}")
        rows.append([_numbers(path, k, c, width, f"{width} numbers per joint") for c in cells])
    if not rows:
        raise TotalCaptureError(f"{path}: no frames after the header")
    return names, np.array(rows), line_numbers


def read_vicon(pos_path: str | os.PathLike, ori_path: str | os.PathLike | None = None
               ) -> ViconTruth:
    """Read ``gt_skel_gbl_pos.txt`` (inches -> m) and, optionally, ``gt_skel_gbl_ori.txt``
    (quaternions x y z w), both into our Z-up world (p = M p_vicon, R = M R_vicon)."""
    names, pos, _ = _vicon_table(Path(pos_path), 3)
    p = INCH_M * pos @ M_OURS_BVH.T
    R = None
    if ori_path is not None:
        names_o, ori, line_numbers = _vicon_table(Path(ori_path), 4)
        if names_o != names or len(ori) != len(pos):
            raise TotalCaptureError(f"{ori_path}: expected the joints and frame count of "
                                    f"{pos_path} ({len(names)} joints, {len(pos)} frames), got "
                                    f"{len(names_o)} and {len(ori)}")
        wxyz = np.concatenate([ori[..., 3:], ori[..., :3]], axis=-1)
        norm = np.linalg.norm(wxyz, axis=-1, keepdims=True)
        bad = np.argwhere(~((0.9 < norm[..., 0]) & (norm[..., 0] < 1.1)))
        if bad.size:
            f, j = (int(i) for i in bad[0])
            raise TotalCaptureError(f"{ori_path}:{line_numbers[f]}: joint {names[j]}: "
                                    f"quaternion of norm {norm[f, j, 0]:.3f}, expected 1")
        wxyz /= norm
        R = M_OURS_BVH @ quat_wxyz_to_matrix(wxyz)
    return ViconTruth(names, np.arange(len(pos)) / RATE_HZ, p, R)


@dataclass(frozen=True)
class SequenceFiles:
    """Where one sequence's files are (None where absent)."""

    folder: Path
    sensors: Path
    calib_ref: Path | None
    calib_bone: Path | None
    gt_pos: Path | None
    gt_ori: Path | None
    cameras: Path | None
    videos: dict[str, Path]


def _first(folder: Path, patterns: tuple[str, ...]) -> Path | None:
    for pattern in patterns:
        hits = sorted(folder.glob(pattern))
        if hits:
            return hits[0]
    return None


def find_sequence(folder: str | os.PathLike) -> SequenceFiles:
    """The files of the sequence in ``folder`` (its IMU file is required; ``calibration.cal``
    is looked for in the folder and its two parents). FgposerError naming what is missing."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TotalCaptureError(f"{folder}: expected a TotalCapture sequence folder "
                                f"(S1/acting1/ with *_Xsens_AuxFields.sensors, ...)")
    sensors = _first(folder, ("*_Xsens_AuxFields.sensors", "*_Xsens.sensors", "*.sensors"))
    if sensors is None:
        raise TotalCaptureError(f"{folder}: no *_Xsens_AuxFields.sensors or *_Xsens.sensors "
                                f"file; expected a TotalCapture sequence folder")
    cameras = next((d / "calibration.cal" for d in (folder, folder.parent, folder.parent.parent)
                    if (d / "calibration.cal").is_file()), None)
    videos = {f"cam{m.group(1)}": p for p in sorted(folder.glob("TC_*_cam*.mp4"))
              if (m := re.search(r"_cam(\d+)\.mp4$", p.name))}
    return SequenceFiles(folder, sensors, _first(folder, ("*calib_imu_ref.txt",)),
                         _first(folder, ("*calib_imu_bone.txt",)),
                         _first(folder, ("gt_skel_gbl_pos.txt",)),
                         _first(folder, ("gt_skel_gbl_ori.txt",)), cameras, videos)


def read_imu_folder(path: str | os.PathLike) -> dict[str, SensorSamples]:
    """``fgposer import --imu totalcapture:PATH``: a sequence folder or one .sensors file."""
    path = Path(path)
    return read_sensors(find_sequence(path).sensors if path.is_dir() else path)


__all__ = ["EVAL_JOINTS", "ImuCalibration", "SENSOR_SEGMENTS", "SequenceFiles",
           "TotalCaptureError", "VICON_JOINTS", "ViconTruth", "find_sequence",
           "read_calibration_cal", "read_imu_calibration", "read_imu_folder", "read_sensors",
           "read_vicon"]
