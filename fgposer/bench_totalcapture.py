"""``fgposer bench --totalcapture DIR``: the paper's Table 1 protocol on TotalCapture.

The dataset is under licence and not here (``fgposer.io.totalcapture`` says what its files
are and where we learned their layout). For each scene of the protocol found under DIR this
builds a recording from the scene's own files and runs the methods on it:

- **IMUs**: the 13 Xsens sensors of ``*_Xsens_AuxFields.sensors``, 60 Hz.
- **Camera**: one view (``cam1`` by default) of ``calibration.cal``; its 2D keypoints come
  from OpenPose JSON the user gives (``--keypoints DIR``, ``DIR/S1/walking2/cam1/*.json``),
  or from our detector run on ``TC_S1_walking2_cam1.mp4`` (cached beside the report).
- **Calibration** (``--calibration``): ``dataset`` (default) uses the dataset's own IMU
  calibration (``calib_imu_ref`` / ``calib_imu_bone``), which puts each sensor's bone in the
  Vicon world; ``hold`` runs our calibration from a still hold at the start of the take,
  as the paper did ("the subject took T-pose as a calibration pose").
- **Truth**: the Vicon skeleton (``gt_skel_gbl_pos/ori``), scored as the protocol scores:
  mean 3D distance over the 16 joints of ``EVAL_JOINTS``, in the Vicon world, no alignment.

Two things relate the Vicon skeleton to our body model, and both come from the Vicon truth,
not from the sensors (:func:`subject_model`):

1. The subject's **skeleton**: the Vicon joints, read as a BVH (:func:`vicon_as_bvh`), are
   retargeted to our model (``fgposer.sim.retarget``), which sizes our segments to the
   subject's. The paper, too, used a model of the subject (DHM, from height and weight).
2. Each sensor's **bone-frame convention**: the dataset calibrates a sensor to its Vicon bone
   (``R_vicon_bone``); our segment frame differs from the Vicon bone's by a constant rotation
   ``D`` (the mean of ``R_world_viconbone^T R_world_oursegment`` over the take, with the
   retargeted truth as our segment). This is a change of convention, as the public loaders
   make when they put the dataset's bones on SMPL; it is not a fit of the sensors.

The best any pose of our model can score against the Vicon joints (the retargeted truth
against the Vicon, our joint centres being placed differently from Vicon's) is reported per
scene as the **model floor**; the paper's own truth was a model fitted to the markers, so its
numbers and ours differ by up to that much.

Frames: IMU, Vicon and video are all 60 fps. ``--align start`` (default, the Toolbox's
choice) takes frame k of each as simultaneous; ``--align end`` takes their last frames as
simultaneous (PNP's choice).

Frames (docs/design.md): our world is Vicon's with z up (``M_OURS_BVH``); with the dataset
calibration each sensor's orientation is put in our world first (``M R_ref R_imu``), so the
heading alignment is the identity and the mounting is ``R_oursegment_sensor = D^T M R_bone``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.body.segments import canonical_segment
from fgposer.errors import FgposerError
from fgposer.estimator.calibration import Calibration, initial_root_pose
from fgposer.geometry import (
    angle_between,
    chordal_mean,
    exp_so3,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
)
from fgposer.io.bvh import M_OURS_BVH, BvhMotion
from fgposer.io.totalcapture import (
    EVAL_JOINTS,
    RATE_HZ,
    SENSOR_SEGMENTS,
    VICON_JOINTS,
    SequenceFiles,
    ViconTruth,
    find_sequence,
    read_calibration_cal,
    read_imu_calibration,
    read_sensors,
    read_vicon,
)
from fgposer.recording import GroundTruth, ImuStream, KeypointTrack, Recording, Subject

# the Vicon skeleton's tree (a BVH of the MotionBuilder family): joint -> parent
VICON_PARENTS: dict[str, str | None] = {
    "Hips": None, "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Spine3": "Spine2",
    "Neck": "Spine3", "Head": "Neck",
    "RightShoulder": "Spine3", "RightArm": "RightShoulder", "RightForeArm": "RightArm",
    "RightHand": "RightForeArm",
    "LeftShoulder": "Spine3", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm",
    "LeftHand": "LeftForeArm",
    "RightUpLeg": "Hips", "RightLeg": "RightUpLeg", "RightFoot": "RightLeg",
    "LeftUpLeg": "Hips", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
}
# the Vicon bone each Xsens sensor is calibrated to (calib_imu_bone)
SENSOR_BONES: dict[str, str] = {
    "Head": "Head", "Sternum": "Spine3", "Pelvis": "Hips",
    "L_UpArm": "LeftArm", "R_UpArm": "RightArm", "L_LowArm": "LeftForeArm",
    "R_LowArm": "RightForeArm", "L_UpLeg": "LeftUpLeg", "R_UpLeg": "RightUpLeg",
    "L_LowLeg": "LeftLeg", "R_LowLeg": "RightLeg", "L_Foot": "LeftFoot", "R_Foot": "RightFoot",
}

# the scenes: the protocol's (Trumble et al.: walking2, acting3, freestyle3 of S1-S5) and
# the paper's, which swapped three scenes with flight phases for others (its section 4.1)
STANDARD_SCENES: tuple[tuple[str, str], ...] = tuple(
    (s, q) for s in ("S1", "S2", "S3", "S4", "S5") for q in ("walking2", "acting3", "freestyle3"))
PAPER_SCENES: tuple[tuple[str, str], ...] = (
    ("S1", "walking2"), ("S1", "acting3"), ("S1", "freestyle3"),
    ("S2", "walking2"), ("S2", "acting3"), ("S2", "rom3"),
    ("S3", "walking2"), ("S3", "acting3"), ("S3", "freestyle1"),
    ("S4", "walking2"), ("S4", "acting3"), ("S4", "freestyle3"),
    ("S5", "walking2"), ("S5", "freestyle1"), ("S5", "freestyle3"))
SCENE_SETS = {"paper": PAPER_SCENES, "standard": STANDARD_SCENES}
# the paper's Table 1 on its scenes, cm (its means check: 15.8 and 13.5), and orientation, deg
PAPER_TABLE1: dict[str, tuple[float, ...]] = {
    "full-w1": (19.6, 14.8, 11.9, 11.5, 9.22, 7.37, 15.3, 10.1, 14.3, 15.7, 13.8, 14.6, 14.9,
                46.7, 17.5),
    "full": (20.2, 15.6, 12.2, 12.2, 10.2, 7.32, 15.2, 12.5, 11.1, 16.3, 12.3, 14.7, 16.0,
             10.0, 16.9),
}
PAPER_ORIENTATION_DEG = (9.38, 8.45, 9.45, 8.74, 8.51, 12.5, 6.65, 6.63, 10.9, 7.07, 8.20,
                         9.52, 6.72, 8.37, 11.3)
DEFAULT_METHODS = ("imu-only", "full-w1", "full", "fixed-lag")
# a rigid Vicon skeleton moves its joints by less than this (cm RMS) in its parents' frames
MAX_OFFSET_SCATTER_CM = 1.0
# a convention D whose per-frame values scatter more than this (deg RMS): the retarget did
# not follow that bone
MAX_CONVENTION_SCATTER_DEG = 5.0
HOLD_WINDOW_S = 0.5  # the start frames the initial root pose is fitted to (dataset calibration)


class TotalCaptureBenchError(FgposerError):
    """A scene that cannot be benchmarked; names the folder and what is missing."""


# --------------------------------------------------------------------------- the subject


def vicon_as_bvh(truth: ViconTruth, source: str | os.PathLike = "vicon") -> tuple[BvhMotion,
                                                                                  float]:
    """The Vicon skeleton as a BVH motion in our world (the BVH reader's conventions: bone
    frames rotated by ``M_OURS_BVH`` with the world, so the rest pose stands in ours), and
    the largest RMS scatter (cm) of a joint's offset in its parent's frame over the take,
    which a rigid skeleton keeps near 0.

    Offsets are the mean over the take of ``R_world_parent^T (p_joint - p_parent)``.
    """
    if truth.R_world_joint is None:
        raise TotalCaptureBenchError(f"{source}: the Vicon orientations (gt_skel_gbl_ori.txt) "
                                     f"are needed to read the skeleton")
    missing = [j for j in VICON_PARENTS if j not in truth.joint_names]
    if missing:
        raise TotalCaptureBenchError(f"{source}: the Vicon truth has no joint "
                                     f"{', '.join(missing)}; expected {', '.join(VICON_JOINTS)}")
    names = tuple(VICON_PARENTS)
    cols = [truth.joint_names.index(j) for j in names]
    p = truth.p_world_m[:, cols]
    R = truth.R_world_joint[:, cols] @ M_OURS_BVH.T  # conjugated: M R_vicon M^T
    parents = np.array([-1 if VICON_PARENTS[j] is None else names.index(VICON_PARENTS[j])
                        for j in names])
    F, J = p.shape[:2]
    offsets = np.zeros((J, 3))
    local = np.tile(np.eye(3), (F, J, 1, 1))
    scatter = 0.0
    for j in range(J):
        k = parents[j]
        if k < 0:
            local[:, j] = R[:, j]
            continue
        rel = np.einsum("fba,fb->fa", R[:, k], p[:, j] - p[:, k])
        offsets[j] = rel.mean(axis=0)
        scatter = max(scatter, float(np.sqrt(np.mean(np.sum((rel - offsets[j]) ** 2, -1)))))
        local[:, j] = np.swapaxes(R[:, k], -1, -2) @ R[:, j]
    bvh = BvhMotion(name=Path(source).name, joint_names=names, parents=parents,
                    is_end_site=np.zeros(J, bool), offsets_m=offsets, rate_hz=RATE_HZ,
                    root_position_m=p[:, 0], R_parent_joint=local, unit_m=1.0,
                    source=str(source))
    return bvh, 100.0 * scatter


@dataclass(frozen=True, eq=False)
class SubjectModel:
    """Our body model of a TotalCapture subject (module docstring).

    ``skeleton``: sized to the Vicon skeleton; ``T_world_pelvis`` (F, 4, 4) and ``q`` (F, D):
    the retargeted truth in the Vicon world (ours, z up), on the Vicon's frames;
    ``D``: TotalCapture sensor name -> (3, 3) R_viconbone_oursegment (in the conjugated bone
    frame of :func:`vicon_as_bvh`); ``report``: the retarget's fit, the floor, the offsets'
    and the conventions' scatter, the model floor (cm).
    """

    skeleton: Skeleton
    T_world_pelvis: np.ndarray
    q: np.ndarray
    D: dict[str, np.ndarray]
    report: dict


def _unlevel(T: np.ndarray, meta: dict) -> np.ndarray:
    """Undo ``retarget.level_on_floor`` (p_level = R p + dz z): back to the Vicon world."""
    R = exp_so3(np.array([meta["level_rx"], meta["level_ry"], 0.0]))
    out = T.copy()
    out[:, :3, :3] = R.T @ T[:, :3, :3]
    out[:, :3, 3] = (T[:, :3, 3] - [0.0, 0.0, meta["level_dz"]]) @ R
    return out


def _eval_columns(skeleton: Skeleton, joint_names: tuple[str, ...]) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """(ours, Vicon's) column indices of the 16 scored joints."""
    ours = np.array([skeleton.joint_index(o) for o in EVAL_JOINTS.values()])
    theirs = np.array([joint_names.index(v) for v in EVAL_JOINTS])
    return ours, theirs


def subject_model(truth: ViconTruth, source: str | os.PathLike = "vicon") -> SubjectModel:
    """Retarget the Vicon skeleton to ours and read each sensor bone's convention (module
    docstring). Warnings go to ``report["warnings"]``."""
    from fgposer.sim.retarget import retarget

    bvh, scatter_cm = vicon_as_bvh(truth, source)
    motion, fit = retarget(bvh, rate_hz=RATE_HZ)
    T = _unlevel(motion.T_world_pelvis, motion.meta)
    skel = motion.skeleton
    pose = forward_kinematics(skel, T, motion.q)
    R_cb = truth.R_world_joint @ M_OURS_BVH.T
    D, spread = {}, {}
    for sensor, bone in SENSOR_BONES.items():
        j = skel.joint_index(canonical_segment(SENSOR_SEGMENTS[sensor]))
        rel = np.swapaxes(R_cb[:, truth.joint_names.index(bone)], -1, -2) @ pose.R_world_joint[:, j]
        D[sensor] = chordal_mean(rel)
        spread[sensor] = float(np.rad2deg(np.sqrt(np.mean(angle_between(rel, D[sensor]) ** 2))))
    ours, theirs = _eval_columns(skel, truth.joint_names)
    floor = np.linalg.norm(pose.p_world_joint[:, ours] - truth.p_world_m[:, theirs], axis=-1)
    warnings = []
    if scatter_cm > MAX_OFFSET_SCATTER_CM:
        warnings.append(f"the Vicon skeleton is not rigid: a joint's offset in its parent's "
                        f"frame moves by {scatter_cm:.1f} cm RMS (orientations and positions "
                        f"disagree; the retargeted skeleton is doubtful)")
    loose = [s for s, v in spread.items() if v > MAX_CONVENTION_SCATTER_DEG]
    if loose:
        warnings.append(f"the retargeted model does not follow the Vicon bones of "
                        f"{', '.join(loose)} (convention scatter > "
                        f"{MAX_CONVENTION_SCATTER_DEG:g} deg): their calibration is doubtful")
    report = {
        "height_m": skel.height_m, "offset_scatter_cm": scatter_cm,
        "retarget_joint_error_cm": fit.joint_error_cm_mean,
        "retarget_orientation_error_deg": fit.orientation_error_deg_mean,
        "floor_offset_cm": 100.0 * float(motion.meta["level_dz"]),
        "floor_tilt_deg": fit.floor_tilt_deg,
        "convention_scatter_deg": spread,
        "model_floor_cm": float(100.0 * floor.mean()),
        "model_floor_per_joint_cm": {v: float(100.0 * floor[:, k].mean())
                                     for k, v in enumerate(EVAL_JOINTS)},
        "warnings": warnings,
    }
    return SubjectModel(skel, T, motion.q, D, report)


# --------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class Scene:
    """One scene of the protocol: subject, sequence and where its files are."""

    subject: str
    sequence: str
    files: SequenceFiles

    @property
    def label(self) -> str:
        return f"{self.subject}-{self.sequence}"


def find_scenes(root: str | os.PathLike, scenes: tuple[tuple[str, str], ...]
                ) -> tuple[list[Scene], list[str]]:
    """The scenes present under ``root`` (``root/S1/walking2/``, names matched without case)
    and the labels of those missing."""
    root = Path(root)
    if not root.is_dir():
        raise TotalCaptureBenchError(f"--totalcapture {root}: not a folder; expected the "
                                     f"dataset's root with S1/ ... S5/")
    found, missing = [], []
    folders = {p.name.lower(): p for p in root.iterdir() if p.is_dir()}
    for subject, sequence in scenes:
        sub = folders.get(subject.lower())
        seq = None
        if sub is not None:
            seq = next((p for p in sub.iterdir() if p.is_dir() and p.name.lower() == sequence),
                       None)
        if seq is None:
            missing.append(f"{subject}-{sequence}")
            continue
        found.append(Scene(subject, sequence, find_sequence(seq)))
    return found, missing


def _need(path: Path | None, what: str, scene: Scene) -> Path:
    if path is None:
        raise TotalCaptureBenchError(f"{scene.files.folder}: no {what}; the benchmark needs it")
    return path


def scene_keypoints(scene: Scene, camera: str, keypoints_dir: str | os.PathLike | None,
                    cache_dir: str | os.PathLike, progress=None) -> tuple[KeypointTrack, str]:
    """The camera's 2D keypoints for the scene, on its frames (t = frame / 60 s), and where
    they came from: OpenPose JSON under ``keypoints_dir`` (``S1/walking2/cam1/``), else our
    detections cached in ``cache_dir``, else our detector run on the scene's video (then
    cached)."""
    from fgposer.io.openpose import read_openpose

    if keypoints_dir is not None:
        folder = Path(keypoints_dir) / scene.subject / scene.sequence / camera
        if not folder.is_dir():
            raise TotalCaptureBenchError(f"--keypoints {keypoints_dir}: no folder {folder} of "
                                         f"OpenPose JSON for {scene.label}")
        return read_openpose(folder, fps=RATE_HZ), f"OpenPose JSON {folder}"
    cache = Path(cache_dir) / f"{scene.label}_{camera}_movenet-lightning.npz"
    if cache.is_file():
        with np.load(cache) as z:
            track = KeypointTrack(layout=str(z["layout"]), names=tuple(map(str, z["names"])),
                                  t_s=z["t_s"], uv_px=z["uv_px"], conf=z["conf"])
        return track, f"cached detections {cache}"
    video = scene.files.videos.get(camera)
    if video is None:
        raise TotalCaptureBenchError(
            f"{scene.files.folder}: no video TC_{scene.subject}_{scene.sequence}_{camera}.mp4 "
            f"and no --keypoints; the benchmark needs the camera's 2D keypoints")
    from fgposer.detect import detect_video, make_detector

    track = detect_video(video, make_detector("movenet-lightning"), progress=progress)
    track = replace(track, t_s=np.arange(len(track.t_s)) / RATE_HZ)  # frame numbers, 60 fps
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(cache.name + ".partial")
    with open(tmp, "wb") as f:
        np.savez(f, t_s=track.t_s, uv_px=track.uv_px, conf=track.conf,
                 layout=np.array(track.layout), names=np.array(track.names))
    os.replace(tmp, cache)
    return track, f"movenet-lightning on {video}"


@dataclass(frozen=True, eq=False)
class SceneSetup:
    """A scene made ready: the recording (truth = the retargeted model), the subject model,
    the Vicon truth, the calibration to use (None: our own, from the hold), how the streams'
    frames line up (``vicon_shift``: the Vicon frame of IMU frame 0), and notes."""

    scene: Scene
    recording: Recording
    model: SubjectModel
    vicon: ViconTruth
    calibration: Calibration | None
    vicon_shift: int
    camera_shift: int
    notes: list[str] = field(default_factory=list)


def setup_scene(scene: Scene, camera: str = "cam1", calibration: str = "dataset",
                align: str = "start", keypoints_dir: str | os.PathLike | None = None,
                cache_dir: str | os.PathLike = ".", progress=None) -> SceneSetup:
    """Read one scene's files and build what the estimator needs (module docstring)."""
    files = scene.files
    if calibration not in ("dataset", "hold"):
        raise TotalCaptureBenchError(f"--calibration {calibration!r}: expected dataset or hold")
    if align not in ("start", "end"):
        raise TotalCaptureBenchError(f"--align {align!r}: expected start or end")
    sensors = read_sensors(files.sensors)
    unknown = [s for s in sensors if s not in SENSOR_SEGMENTS]
    if unknown:
        raise TotalCaptureBenchError(f"{files.sensors}: unknown sensors {', '.join(unknown)}; "
                                     f"expected {', '.join(SENSOR_SEGMENTS)}")
    vicon = read_vicon(_need(files.gt_pos, "gt_skel_gbl_pos.txt", scene),
                       _need(files.gt_ori, "gt_skel_gbl_ori.txt", scene))
    cameras = read_calibration_cal(_need(files.cameras, "calibration.cal (in the scene folder "
                                                        "or the dataset's root)", scene))
    if camera not in cameras:
        raise TotalCaptureBenchError(f"--camera {camera!r}: {files.cameras} has "
                                     f"{', '.join(cameras)}")
    track, kp_source = scene_keypoints(scene, camera, keypoints_dir, cache_dir, progress)
    model = subject_model(vicon, files.gt_pos.parent)
    notes = [f"keypoints: {kp_source}"] + list(model.report["warnings"])

    n_imu = min(len(s.t_s) for s in sensors.values())
    n_vicon, n_cam = len(vicon.t_s), len(track.t_s)
    vicon_shift = 0 if align == "start" else n_vicon - n_imu
    camera_shift = 0 if align == "start" else n_cam - n_imu
    if n_imu != n_vicon or n_imu != n_cam:
        notes.append(f"frames: IMU {n_imu}, Vicon {n_vicon}, video {n_cam}; aligned at the "
                     f"{align}")
    # IMU frame k is camera frame k + camera_shift: IMU time = camera time + offset
    offset_s = -camera_shift / RATE_HZ
    if calibration == "dataset":
        cal = read_imu_calibration(_need(files.calib_ref, "*_calib_imu_ref.txt", scene),
                                   _need(files.calib_bone, "*_calib_imu_bone.txt", scene))
    imus = {}
    for name, s in sensors.items():
        quat = s.quat_wxyz[:n_imu]
        if calibration == "dataset":
            quat = matrix_to_quat_wxyz(M_OURS_BVH @ cal.R_vicon_imuworld[name]
                                       @ quat_wxyz_to_matrix(quat))
        imus[name] = ImuStream(segment=canonical_segment(SENSOR_SEGMENTS[name]),
                               t_s=s.t_s[:n_imu], quat_wxyz=quat, acc_m_s2=s.acc_m_s2[:n_imu])

    # the truth on the camera clock: Vicon frame i is IMU frame i - vicon_shift
    t_truth = (np.arange(n_vicon) - vicon_shift + camera_shift) / RATE_HZ
    pose = forward_kinematics(model.skeleton, model.T_world_pelvis, model.q)
    truth = GroundTruth(t_s=t_truth, T_world_pelvis=model.T_world_pelvis,
                        joint_angles=model.q, joint_positions_world=pose.p_world_joint,
                        joint_names=model.skeleton.joint_names)
    rec = Recording(
        name=scene.label, subject=Subject(height_m=model.skeleton.height_m),
        imus=imus, cameras={camera: cameras[camera]}, keypoints={camera: track}, truth=truth,
        meta={"source": "fgposer bench --totalcapture", "sensor_reference": "Pelvis",
              "given_clock_offset_ms": 1e3 * offset_s, "imu_source": str(files.sensors)})
    calib = None
    if calibration == "dataset":
        calib = _dataset_calibration(rec, model, cal, camera, offset_s)
        notes += calib.report["warnings"]
    return SceneSetup(scene, rec, model, vicon, calib, vicon_shift, camera_shift, notes)


def _dataset_calibration(rec: Recording, model: SubjectModel, cal, camera: str,
                         offset_s: float) -> Calibration:
    """The estimator's calibration from the dataset's: the streams already hold each sensor
    in our world, so the heading alignment is the identity and the mounting is
    ``D^T M R_bone_sensor``; the start's root pose is fitted to the camera's first
    ``HOLD_WINDOW_S`` of keypoints, in whichever of the T- and N-pose fits them better."""
    R_bone_sensor = {s: model.D[s].T @ M_OURS_BVH @ cal.R_bone_sensor[s] for s in rec.imus}
    track = rec.keypoints[camera]
    window = (float(track.t_s[0]), float(track.t_s[0]) + HOLD_WINDOW_S)
    fits = {}
    for pose in ("tpose", "npose"):
        try:
            fits[pose] = initial_root_pose(track, rec.cameras[camera], model.skeleton, window,
                                           pose)
        except FgposerError as exc:
            error = exc
    if not fits:
        raise TotalCaptureBenchError(f"{rec.name}: the start's root pose cannot be fitted to "
                                     f"camera {camera}: {error}")
    pose = min(fits, key=lambda k: fits[k][1]["reprojection_cost"])
    T0, report = fits[pose]
    report.update({"hold_source": "dataset calibration (calib_imu_ref / calib_imu_bone)",
                   "sync_method": "frame numbers", "clock_offset_ms": 1e3 * offset_s,
                   "camera": camera, "pose": pose, "warnings": []})
    return Calibration(R_world_imuworld=np.eye(3), R_bone_sensor=R_bone_sensor,
                       clock_offset_s=offset_s, T_world_pelvis0=T0, hold_window_s=window,
                       pose=pose, report=report)


# --------------------------------------------------------------------------- scoring


def vicon_mpjpe_cm(setup: SceneSetup, skeleton: Skeleton, t_s: np.ndarray, T: np.ndarray,
                   q: np.ndarray) -> tuple[float, np.ndarray]:
    """The protocol's error: mean distance (cm) over the 16 joints between the estimate and
    the Vicon joints of the same instants, no alignment; and the per-frame errors."""
    ours, theirs = _eval_columns(skeleton, setup.vicon.joint_names)
    # camera time t -> IMU frame t * 60 - camera_shift -> Vicon frame + vicon_shift
    i = np.rint(t_s * RATE_HZ).astype(int) - setup.camera_shift + setup.vicon_shift
    ok = (i >= 0) & (i < len(setup.vicon.t_s))
    if not ok.any():
        raise TotalCaptureBenchError(f"{setup.scene.label}: no estimated frame has a Vicon "
                                     f"frame")
    p = forward_kinematics(skeleton, T[ok], q[ok]).p_world_joint[:, ours]
    err = np.linalg.norm(p - setup.vicon.p_world_m[i[ok]][:, theirs], axis=-1).mean(axis=-1)
    return float(100.0 * err.mean()), 100.0 * err


def run_scene(setup: SceneSetup, methods: tuple[str, ...] = DEFAULT_METHODS,
              config: str | None = None) -> dict:
    """Run the methods on a scene: a JSON-able result (per method: the protocol's error,
    online and smoothed, our metrics against the retargeted model, the speed)."""
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.results import metrics
    from fgposer.pipeline import estimate_methods

    rec = setup.recording
    loaded = [load_method(m, config=config) for m in methods]
    estimates, calib = estimate_methods(rec, loaded, setup.model.skeleton, setup.calibration)
    out = {"scene": setup.scene.label, "frames": len(next(iter(rec.imus.values())).t_s),
           "model": setup.model.report, "notes": setup.notes,
           "calibration": {k: v for k, v in calib.report.items() if k != "sensors"},
           "methods": {}}
    for method, est in zip(methods, estimates, strict=True):
        doc = metrics(est, rec)
        doc["vicon_mpjpe_cm"] = vicon_mpjpe_cm(setup, est.skeleton, est.t_s, est.T_online,
                                               est.q_online)[0]
        if est.T_smoothed is not None:
            doc["vicon_mpjpe_cm_smoothed"] = vicon_mpjpe_cm(
                setup, est.skeleton, est.t_s, est.T_smoothed, est.q_smoothed)[0]
        out["methods"][method] = doc
    return out


def _cell(value: float | None, digits: int = 1) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def markdown(results: list[dict], scenes: tuple[tuple[str, str], ...], missing: list[str],
             methods: tuple[str, ...], header: str = "") -> str:
    """Table 1's layout: one row per scene, the protocol's error per method (cm), the model
    floor, and the paper's F(full) where the scene is one of its own."""
    paper = {f"{s}-{q}": k for k, (s, q) in enumerate(PAPER_SCENES)}
    cols = [*methods, "model floor", "paper F(full)", "paper F(full, w_p=1)"]
    lines = [header, "Mean 3D error over the 16 joints, cm, Vicon world, no alignment "
             "(online; fixed-lag smoothed in brackets).\n",
             "| scene | " + " | ".join(cols) + " |", "|" + " --- |" * (len(cols) + 1)]
    sums: dict[str, list[float]] = {c: [] for c in cols}
    for r in results:
        cells = []
        for m in methods:
            doc = r["methods"][m]
            v = doc["vicon_mpjpe_cm"]
            sums[m].append(v)
            text = _cell(v)
            if "vicon_mpjpe_cm_smoothed" in doc:
                text += f" ({_cell(doc['vicon_mpjpe_cm_smoothed'])})"
            cells.append(text)
        floor = r["model"]["model_floor_cm"]
        sums["model floor"].append(floor)
        cells.append(_cell(floor))
        k = paper.get(r["scene"])
        for label, key in (("paper F(full)", "full"), ("paper F(full, w_p=1)", "full-w1")):
            v = None if k is None else PAPER_TABLE1[key][k]
            if v is not None:
                sums[label].append(v)
            cells.append(_cell(v, 2 if v is not None and v < 10 else 1))
        lines.append(f"| {r['scene']} | " + " | ".join(cells) + " |")
    if results:
        lines.append("| **mean** | " + " | ".join(
            _cell(float(np.mean(sums[c]))) if sums[c] else "-" for c in cols) + " |")
    orient = [f"| {r['scene']} | " + " | ".join(
        _cell(r["methods"][m].get("online", {}).get("orientation_error_deg")) for m in methods)
        + " |" for r in results]
    lines += ["", "Mean orientation error of the 13 sensor bones, deg, against the retargeted "
              "model (the paper's F(full) mean: 8.83).\n",
              "| scene | " + " | ".join(methods) + " |", "|" + " --- |" * (len(methods) + 1),
              *orient]
    notes = [f"- {r['scene']}: {n}" for r in results for n in r["notes"]]
    if missing:
        notes.append(f"- not found under the dataset folder, so not run: {', '.join(missing)}")
    if notes:
        lines += ["", "Notes:\n", *notes]
    return "\n".join(lines) + "\n"


def bench_totalcapture(root: str | os.PathLike, out: str | os.PathLike,
                       scenes: str = "paper", camera: str = "cam1",
                       calibration: str = "dataset", align: str = "start",
                       keypoints_dir: str | os.PathLike | None = None,
                       methods: tuple[str, ...] = DEFAULT_METHODS, config: str | None = None,
                       progress=None, say=print) -> tuple[str, list[dict]]:
    """Run the protocol on the scenes found under ``root``; write ``out/tables.md`` and
    ``out/results.json`` (detections cached in ``out/cache/``). Returns the markdown and
    the per-scene results."""
    from fgposer.io.atomic import write_text_atomic

    if scenes not in SCENE_SETS:
        raise TotalCaptureBenchError(f"--scenes {scenes!r}: expected "
                                     f"{' or '.join(SCENE_SETS)}")
    found, missing = find_scenes(root, SCENE_SETS[scenes])
    if not found:
        raise TotalCaptureBenchError(f"--totalcapture {root}: none of the {scenes} scenes "
                                     f"({', '.join(f'{s}/{q}' for s, q in SCENE_SETS[scenes])}) "
                                     f"is there")
    if missing:
        say(f"warning: {len(missing)} of {len(SCENE_SETS[scenes])} scenes are not under {root} "
            f"and are skipped: {', '.join(missing)}")
    out = Path(out)
    results = []
    for k, scene in enumerate(found):
        say(f"[{k + 1}/{len(found)}] {scene.label}")
        setup = setup_scene(scene, camera, calibration, align, keypoints_dir, out / "cache",
                            progress)
        results.append(run_scene(setup, methods, config))
    header = (f"# fgposer bench --totalcapture\n\nScenes: {scenes} ({len(found)} of "
              f"{len(SCENE_SETS[scenes])} found), camera {camera}, calibration {calibration}, "
              f"streams aligned at the {align}.\n")
    text = markdown(results, SCENE_SETS[scenes], missing, methods, header)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "tables.md", text)
    write_text_atomic(out / "results.json", json.dumps(results, indent=1, default=float))
    return text, results


__all__ = ["DEFAULT_METHODS", "PAPER_SCENES", "PAPER_TABLE1", "SENSOR_BONES", "STANDARD_SCENES",
           "Scene", "SceneSetup", "SubjectModel", "TotalCaptureBenchError", "VICON_PARENTS",
           "bench_totalcapture", "find_scenes", "markdown", "run_scene", "setup_scene",
           "subject_model", "vicon_as_bvh", "vicon_mpjpe_cm"]
