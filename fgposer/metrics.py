"""Accuracy metrics of an estimated motion against the simulator's exact truth (docs/design.md §6).

Every array is in the world frame (z up, floor at z = 0, docs/design.md §2) and in metres; every
function is pure numpy on arrays, frames along axis 0, sampled uniformly at ``rate_hz``.
Names give the unit of the result: ``_m``, ``_cm``, ``_deg``, ``_m_s3``.

Functions that treat frames independently (MPJPE, orientation, root error) take only the
frames to score: select them first (``p[valid]``). Functions that differentiate over time
(jitter, foot skating) take the whole sequence and a ``valid`` (F,) bool mask, so that
excluded frames break the sequence instead of joining its neighbours. Non-finite numbers in a
scored frame raise ValueError naming the frame; no metric comes back NaN.

:func:`evaluate` runs forward kinematics on an estimate and the truth and fills :class:`Metrics`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.body.kinematics import lowest_point
from fgposer.errors import FgposerError
from fgposer.geometry import angle_between

# The paper's protocol scores 16 joints (TotalCapture): trunk, head, arms and legs, no toes,
# clavicles or lower spine.
EVAL_JOINTS: tuple[str, ...] = (
    "pelvis", "spine3", "neck", "head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
    "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
)

CM_PER_M = 100.0

# contacts_from_truth defaults. Height: 3 cm leaves room for a floor of retargeted mocap that
# is off by a cm or two (an allowance, not a measurement); the swing foot passing lower (its
# minimum toe clearance is ~1.5 cm) is rejected by the speed test. Speed: the lowest of a
# foot's few sole points (heel, ball, toe) is not the material point the foot rolls on, so
# in stance it moves at up to the roll's angular rate times the heel-ball distance (2-3
# rad/s x 0.15 m), and real mocap adds marker and skin motion: on the CMU walks of
# ../shared/data the stance foot's lowest point moves at 0.1-0.5 m/s (docs/benchmarks.md,
# "Contact"). A swing foot moves at 1-5 m/s. So 0.5 m/s, on the speed smoothed over 0.1 s
# (a quadratic Savitzky-Golay derivative; frame-to-frame differences of mocap noise alone
# reach 0.1 m/s at 120 Hz). At the previous 0.1 m/s on raw differences, 40-56 % of the
# frames of a retargeted CMU walk had neither foot down, which walking never has; now 0-5 %.
CONTACT_HEIGHT_M = 0.03
CONTACT_SPEED_M_S = 0.5
CONTACT_SPEED_WINDOW_S = 0.1


# ---------------------------------------------------------------------- validation


def _check_frames(array, tail: tuple[int | None, ...], name: str,
                  valid: np.ndarray | None = None) -> np.ndarray:
    """``array`` as float64 of shape (F, *tail), finite in every frame that ``valid`` keeps."""
    array = np.asarray(array, dtype=float)
    if array.ndim != 1 + len(tail) or any(
        want is not None and want != got for want, got in zip(tail, array.shape[1:], strict=True)
    ):
        expected = ", ".join(["F"] + ["N" if t is None else str(t) for t in tail])
        raise FgposerError(f"{name}: expected shape ({expected}), got {array.shape}")
    bad = ~np.isfinite(array.reshape(len(array), -1)).all(axis=1)
    if valid is not None:
        if len(valid) != len(array):
            raise FgposerError(f"{name}: expected {len(valid)} frames (as valid), got "
                             f"{len(array)}")
        bad &= valid
    if bad.any():
        frame = int(np.flatnonzero(bad)[0])
        raise FgposerError(f"{name}: non-finite value at frame {frame} "
                         f"({int(bad.sum())} such frames in all)")
    return array


def _check_pair(est, true, tail: tuple[int | None, ...], name: str,
                valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    est = _check_frames(est, tail, f"{name}_est", valid)
    true = _check_frames(true, tail, f"{name}_true", valid)
    if est.shape != true.shape:
        raise FgposerError(f"{name}_est and {name}_true: shapes differ, {est.shape} vs "
                         f"{true.shape}")
    if len(est) == 0:
        raise FgposerError(f"{name}_est: no frames to score")
    return est, true


def _check_valid(valid, n_frames: int, name: str = "valid") -> np.ndarray:
    if valid is None:
        return np.ones(n_frames, dtype=bool)
    valid = np.asarray(valid)
    if valid.dtype != bool or valid.shape != (n_frames,):
        raise FgposerError(f"{name}: expected a bool array of shape ({n_frames},), got "
                         f"{valid.dtype} {valid.shape}")
    return valid


def _check_rate(rate_hz: float) -> float:
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise FgposerError(f"rate_hz: expected a positive frame rate, got {rate_hz}")
    return float(rate_hz)


# ---------------------------------------------------------------------- joint positions


def joint_errors_m(p_est: np.ndarray, p_true: np.ndarray) -> np.ndarray:
    """Euclidean distance (F, J) m between estimated and true positions (F, J, 3) m, world."""
    p_est, p_true = _check_pair(p_est, p_true, (None, 3), "p")
    return np.linalg.norm(p_est - p_true, axis=-1)


def per_frame_mpjpe_cm(p_est: np.ndarray, p_true: np.ndarray) -> np.ndarray:
    """Mean joint error (F,) cm of each frame, over the J joints given (F, J, 3) m, world."""
    return CM_PER_M * joint_errors_m(p_est, p_true).mean(axis=1)


def per_joint_mpjpe_cm(p_est: np.ndarray, p_true: np.ndarray,
                       names: Sequence[str]) -> dict[str, float]:
    """Mean error over frames, cm, of each joint: ``names`` (J,) label the joints of
    ``p_est``/``p_true`` (F, J, 3) m, world."""
    errors = joint_errors_m(p_est, p_true)
    if len(names) != errors.shape[1]:
        raise FgposerError(f"names: expected {errors.shape[1]} joint names, got {len(names)}")
    return {name: float(CM_PER_M * e) for name, e in zip(names, errors.mean(axis=0), strict=True)}


def global_mpjpe_cm(p_est: np.ndarray, p_true: np.ndarray) -> float:
    """Mean per-joint position error, cm, over all frames and joints, with no alignment (the
    paper's metric). ``p_est``/``p_true`` (F, J, 3) m, world: pass the joints to score, e.g.
    ``p[:, eval_joint_indices(skel)]``."""
    return float(CM_PER_M * joint_errors_m(p_est, p_true).mean())


def root_aligned_mpjpe_cm(p_est: np.ndarray, p_true: np.ndarray, root: int = 0) -> float:
    """Mean per-joint position error, cm, after subtracting each frame's root position (joint
    ``root`` of the J given, the pelvis first in :data:`EVAL_JOINTS`) from both poses.

    Translation only: the orientations are not aligned, so a wrong heading still counts.
    """
    p_est, p_true = _check_pair(p_est, p_true, (None, 3), "p")
    if not 0 <= root < p_est.shape[1]:
        raise FgposerError(f"root: expected a joint index in [0, {p_est.shape[1]}), got {root}")
    rel_est = p_est - p_est[:, root:root + 1]
    rel_true = p_true - p_true[:, root:root + 1]
    return float(CM_PER_M * np.linalg.norm(rel_est - rel_true, axis=-1).mean())


def eval_joint_indices(skel: Skeleton, names: Sequence[str] = EVAL_JOINTS) -> np.ndarray:
    """Joint indices (J,) of ``names`` in ``skel`` (the 16 evaluation joints by default)."""
    return np.array([skel.joint_index(n) for n in names], dtype=int)


# ---------------------------------------------------------------------- orientations


def orientation_errors_deg(R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """Geodesic angle (F, N) deg between estimated and true bone orientations (F, N, 3, 3)
    (R_world_bone): the angle of the rotation R_est^T R_true, in [0, 180]."""
    R_est, R_true = _check_pair(R_est, R_true, (None, 3, 3), "R")
    return np.degrees(angle_between(R_est, R_true))  # accurate near 0 and 180 deg too


def orientation_error_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    """Mean geodesic angle, deg, over frames and bones (F, N, 3, 3); the caller picks the N
    bones (the paper: those carrying IMUs)."""
    return float(orientation_errors_deg(R_est, R_true).mean())


# ---------------------------------------------------------------------- smoothness


def jitter_m_s3(p: np.ndarray, rate_hz: float, valid: np.ndarray | None = None) -> float:
    """Mean jerk magnitude, m/s^3, of positions ``p`` (F, J, 3) m sampled at ``rate_hz``.

    The jerk is the third finite difference p[f+3] - 3 p[f+2] + 3 p[f+1] - p[f] times
    rate_hz^3 (exact for a cubic trajectory); its norm is averaged over joints and over every
    window of 4 consecutive frames that ``valid`` (F,) keeps (the jitter of TransPose and PIP,
    which print it in multiples of m/s^3).
    """
    rate_hz = _check_rate(rate_hz)
    valid = _check_valid(valid, len(np.asarray(p)))
    p = _check_frames(p, (None, 3), "p", valid)
    windows = valid[3:] & valid[2:-1] & valid[1:-2] & valid[:-3]
    if not windows.any():
        raise FgposerError("jitter_m_s3: expected at least 4 consecutive valid frames")
    d3 = p[3:] - 3.0 * p[2:-1] + 3.0 * p[1:-2] - p[:-3]
    return float(np.linalg.norm(d3[windows], axis=-1).mean() * rate_hz**3)


# ---------------------------------------------------------------------- feet


def lowest_sole_point(sole_points_world: np.ndarray) -> np.ndarray:
    """Index (F,) of the lowest of a foot's sole points (F, S, 3) m, world (S = 3: heel,
    ball, toe, as ``Skeleton.sole_points``): the point a foot in contact stands on."""
    sole = _check_frames(sole_points_world, (None, 3), "sole_points_world")
    return lowest_point(sole)[0]


def contacts_from_truth(
    sole_points_world: np.ndarray,
    rate_hz: float,
    height_m: float = CONTACT_HEIGHT_M,
    speed_m_s: float = CONTACT_SPEED_M_S,
    floor_z_m: float = 0.0,
) -> np.ndarray:
    """Frames (F,) bool in which a foot is in contact with the floor.

    A foot is in contact when its lowest sole point (of ``sole_points_world`` (F, S, 3) m,
    world, true motion) is at most ``height_m`` above the floor ``floor_z_m`` and that point
    moves at most ``speed_m_s`` (3D speed, the first derivative of a quadratic Savitzky-Golay
    fit over ``CONTACT_SPEED_WINDOW_S``; central differences below 5 frames). The defaults
    (3 cm, 0.5 m/s) are explained at :data:`CONTACT_HEIGHT_M`.
    """
    from scipy.signal import savgol_filter  # here: importing scipy.signal costs ~3.6 s
    rate_hz = _check_rate(rate_hz)
    sole = _check_frames(sole_points_world, (None, 3), "sole_points_world")
    if len(sole) < 2:
        raise FgposerError("contacts_from_truth: expected at least 2 frames to measure speed")
    lowest, low = lowest_point(sole)
    # an odd number of frames, at most the take's
    window = min(2 * int(round(CONTACT_SPEED_WINDOW_S * rate_hz / 2)) + 1,
                 len(sole) if len(sole) % 2 else len(sole) - 1)
    if window >= 5:
        velocity = savgol_filter(sole, window, 2, deriv=1, axis=0)
    else:
        velocity = np.gradient(sole, axis=0)
    speed = np.linalg.norm(velocity[np.arange(len(sole)), lowest], axis=-1) * rate_hz
    return (low[:, 2] - floor_z_m <= height_m) & (speed <= speed_m_s)


def contact_scores(contact_est: np.ndarray, contact_true: np.ndarray,
                   valid: np.ndarray | None = None) -> dict[str, float | None]:
    """How well an estimator's contact state (F, ...) bool matches the truth's (same shape):
    ``precision`` (of the frames and feet it calls in contact, the share truly in contact),
    ``recall`` (of the true contacts, the share it found), ``true_rate`` and ``est_rate``
    (the share of foot-frames in contact), over the frames ``valid`` (F,) keeps. A ratio
    with nothing to count is None (no contact called, or none true), never NaN."""
    est = np.asarray(contact_est, dtype=bool)
    true = np.asarray(contact_true, dtype=bool)
    if est.shape != true.shape or est.ndim < 1:
        raise FgposerError(f"contact_est: expected the shape of contact_true {true.shape}, "
                           f"got {est.shape}")
    valid = _check_valid(valid, len(true))
    est, true = est[valid], true[valid]
    hits = int((est & true).sum())
    called, real = int(est.sum()), int(true.sum())
    return {"precision": hits / called if called else None,
            "recall": hits / real if real else None,
            "true_rate": real / true.size if true.size else None,
            "est_rate": called / est.size if est.size else None}


def _slide_steps(sole_est, contact, point, valid) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal displacement (F-1,) m of the tracked sole point from frame f-1 to f, and
    whether each step counts (both frames in contact and valid)."""
    n_frames = len(np.asarray(sole_est))
    valid = _check_valid(valid, n_frames)
    contact = _check_valid(contact, n_frames, "contact")
    sole = _check_frames(sole_est, (None, 3), "sole_points_world", valid)
    if point is None:
        track_now = track_prev = sole.mean(axis=1)
        track_now, track_prev = track_now[1:], track_prev[:-1]
    else:
        point = np.asarray(point)
        if point.shape != (n_frames,) or not np.issubdtype(point.dtype, np.integer):
            raise FgposerError(f"point: expected an int array of shape ({n_frames},), got "
                             f"{point.dtype} {point.shape}")
        # the same bone-fixed point in both frames: the one in contact at frame f
        f = np.arange(1, n_frames)
        track_now, track_prev = sole[f, point[1:]], sole[f - 1, point[1:]]
    counted = contact[1:] & contact[:-1] & valid[1:] & valid[:-1]
    step = np.linalg.norm((track_now - track_prev)[:, :2], axis=-1)
    return np.where(counted, step, 0.0), counted


def foot_slide_steps_cm(sole_points_world: np.ndarray, contact: np.ndarray,
                        point: np.ndarray | None = None,
                        valid: np.ndarray | None = None) -> np.ndarray:
    """Horizontal (world xy) displacement, cm, of a foot's contact point over each frame step
    f-1 -> f in which the TRUE foot is in contact at both frames and both frames are valid.

    Args:
        sole_points_world: (F, S, 3) m, world, the ESTIMATED foot's sole points.
        contact: (F,) bool, from the truth (:func:`contacts_from_truth`).
        point: (F,) int, which sole point is in contact at each frame (the true foot's
            :func:`lowest_sole_point`); that point is tracked over the step ending there.
            None tracks the centroid of the sole points.
        valid: (F,) bool, frames to score (default all).
    Returns:
        (K,) cm, one entry per counted step, in time order.
    """
    step, counted = _slide_steps(sole_points_world, contact, point, valid)
    return CM_PER_M * step[counted]


def foot_skate_cm(sole_points_world: np.ndarray, contact: np.ndarray,
                  point: np.ndarray | None = None, valid: np.ndarray | None = None) -> float:
    """Mean horizontal slide, cm per frame step, of the estimated foot while the true foot is
    in contact: the mean of :func:`foot_slide_steps_cm` (same arguments). 0.0 if the foot is
    never in contact over two consecutive valid frames. The value scales with 1 / rate."""
    steps = foot_slide_steps_cm(sole_points_world, contact, point, valid)
    return float(steps.mean()) if len(steps) else 0.0


def foot_slide_per_phase_cm(sole_points_world: np.ndarray, contact: np.ndarray,
                            point: np.ndarray | None = None,
                            valid: np.ndarray | None = None) -> np.ndarray:
    """Total horizontal slide (P,) cm of the estimated foot over each contact phase: the sum
    of :func:`foot_slide_steps_cm` (same arguments) over each maximal run of consecutive
    counted steps (a phase needs 2 or more frames in contact; an invalid frame ends it).
    Path length, not net displacement: sliding back and forth adds up."""
    step, counted = _slide_steps(sole_points_world, contact, point, valid)
    edges = np.diff(np.concatenate([[0], counted.astype(int), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    total = np.concatenate([[0.0], np.cumsum(step)])
    return CM_PER_M * (total[stops] - total[starts])


# ---------------------------------------------------------------------- root


def root_trajectory_error_m(T_est: np.ndarray, T_true: np.ndarray) -> float:
    """Root-mean-square distance, m, between estimated and true root positions, from root
    poses (F, 4, 4) T_world_pelvis, with no alignment (evo's APE, translation part, RMSE)."""
    T_est, T_true = _check_pair(T_est, T_true, (4, 4), "T")
    d = T_est[:, :3, 3] - T_true[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=-1))))


# ---------------------------------------------------------------------- all at once


@dataclass(frozen=True, eq=False)
class Metrics:
    """Accuracy of one estimated sequence against the truth.

    Summary numbers: ``global_mpjpe_cm`` and ``root_aligned_mpjpe_cm`` over the 16
    :data:`EVAL_JOINTS`; ``orientation_error_deg`` over the IMU bones; ``jitter_m_s3`` of the
    estimated eval joints and ``jitter_true_m_s3`` of the true ones (the motion's own jerk, the
    floor the estimate is compared with); ``foot_skate_cm`` (cm per frame step, both feet
    pooled) and ``foot_skate_true_cm`` (the same measured on the truth, ~0);
    ``foot_slide_per_phase_cm`` the mean over contact phases of both feet of the total slide
    (0.0 without phases); ``root_rmse_m``; ``n_frames`` scored.

    Series for plots: ``frame_index`` (n,) the scored frames; ``per_frame_mpjpe_cm`` (n,);
    ``per_joint_mpjpe_cm`` eval joint -> cm; ``per_bone_orientation_deg`` IMU bone -> deg.
    """

    global_mpjpe_cm: float
    root_aligned_mpjpe_cm: float
    orientation_error_deg: float
    jitter_m_s3: float
    jitter_true_m_s3: float
    foot_skate_cm: float
    foot_skate_true_cm: float
    foot_slide_per_phase_cm: float
    root_rmse_m: float
    n_frames: int
    frame_index: np.ndarray
    per_frame_mpjpe_cm: np.ndarray
    per_joint_mpjpe_cm: dict[str, float]
    per_bone_orientation_deg: dict[str, float]

    def summary(self) -> dict[str, float]:
        """The summary numbers, for JSON."""
        keys = ("global_mpjpe_cm", "root_aligned_mpjpe_cm", "orientation_error_deg",
                "jitter_m_s3", "jitter_true_m_s3", "foot_skate_cm", "foot_skate_true_cm",
                "foot_slide_per_phase_cm", "root_rmse_m", "n_frames")
        return {k: float(getattr(self, k)) for k in keys}


FK_CHUNK_FRAMES = 4096  # forward kinematics in blocks: a long take's scoring stays small


def _scored_points(skeleton: Skeleton, T: np.ndarray, q: np.ndarray, joints: np.ndarray,
                   bones: np.ndarray):
    """What the scores read of a motion (F frames), by forward kinematics in blocks of
    ``FK_CHUNK_FRAMES`` (the whole pose of every frame at once is ~3 kB a frame): the scored
    joints' positions (F, len(joints), 3) m, the scored bones' orientations
    (F, len(bones), 3, 3), and each foot's sole points {"l", "r": (F, 3, 3)} m."""
    F = len(T)
    p = np.empty((F, len(joints), 3))
    R = np.empty((F, len(bones), 3, 3))
    soles = {side: np.empty((F, 3, 3)) for side in ("l", "r")}
    for a in range(0, F, FK_CHUNK_FRAMES):
        b = min(a + FK_CHUNK_FRAMES, F)
        pose = forward_kinematics(skeleton, T[a:b], q[a:b])
        p[a:b], R[a:b] = pose.p_world_joint[:, joints], pose.R_world_joint[:, bones]
        for side, out in soles.items():
            out[a:b] = pose.points_world(*skeleton.sole_points(side))
    return p, R, soles


def evaluate(
    skeleton: Skeleton,
    T_est: np.ndarray,
    q_est: np.ndarray,
    T_true: np.ndarray,
    q_true: np.ndarray,
    imu_segments: Sequence[str],
    rate_hz: float,
    valid: np.ndarray | None = None,
) -> Metrics:
    """Score an estimated motion against the truth.

    Args:
        skeleton: the body model of both motions.
        T_est, T_true: (F, 4, 4) root poses T_world_pelvis.
        q_est, q_true: (F, D) joint angles, rad, in ``skeleton.dof_names`` order.
        imu_segments: bones whose orientation error is scored (joint or segment names).
        rate_hz: frame rate of both motions.
        valid: (F,) bool, frames the estimator produced (default all). Excluded frames may
            hold anything, NaN included; a non-finite number in a valid frame raises.
    """
    T_true = _check_frames(T_true, (4, 4), "T_true")
    q_true = _check_frames(q_true, (skeleton.n_dof,), "q_true")
    n_frames = len(T_true)
    if len(q_true) != n_frames:
        raise FgposerError(f"q_true: expected {n_frames} frames (as T_true), got {len(q_true)}")
    valid = _check_valid(valid, n_frames)
    if not valid.any():
        raise FgposerError("valid: no frame to score")
    T_est = _check_frames(T_est, (4, 4), "T_est", valid)
    q_est = _check_frames(q_est, (skeleton.n_dof,), "q_est", valid)
    # excluded frames take the truth's values so that forward kinematics stays finite; no
    # metric reads them
    T_est = np.where(valid[:, None, None], T_est, T_true)
    q_est = np.where(valid[:, None], q_est, q_true)
    joints = eval_joint_indices(skeleton)
    bones = np.array([skeleton.joint_index(s) for s in imu_segments], dtype=int)
    if len(bones) == 0:
        raise FgposerError("imu_segments: expected at least one bone")
    p_est, R_est, soles_est = _scored_points(skeleton, T_est, q_est, joints, bones)
    p_true, R_true, soles_true = _scored_points(skeleton, T_true, q_true, joints, bones)
    bone_errors = orientation_errors_deg(R_est[valid], R_true[valid]).mean(axis=0)

    steps_est, steps_true, phases = [], [], []
    for side in ("l", "r"):
        sole_est, sole_true = soles_est[side], soles_true[side]
        contact = contacts_from_truth(sole_true, rate_hz)
        point = lowest_sole_point(sole_true)
        steps_est.append(foot_slide_steps_cm(sole_est, contact, point, valid))
        steps_true.append(foot_slide_steps_cm(sole_true, contact, point, valid))
        phases.append(foot_slide_per_phase_cm(sole_est, contact, point, valid))
    steps_est, steps_true = np.concatenate(steps_est), np.concatenate(steps_true)
    phases = np.concatenate(phases)

    return Metrics(
        global_mpjpe_cm=global_mpjpe_cm(p_est[valid], p_true[valid]),
        root_aligned_mpjpe_cm=root_aligned_mpjpe_cm(p_est[valid], p_true[valid],
                                                    root=EVAL_JOINTS.index("pelvis")),
        orientation_error_deg=float(bone_errors.mean()),
        jitter_m_s3=jitter_m_s3(p_est, rate_hz, valid),
        jitter_true_m_s3=jitter_m_s3(p_true, rate_hz, valid),
        foot_skate_cm=float(steps_est.mean()) if len(steps_est) else 0.0,
        foot_skate_true_cm=float(steps_true.mean()) if len(steps_true) else 0.0,
        foot_slide_per_phase_cm=float(phases.mean()) if len(phases) else 0.0,
        root_rmse_m=root_trajectory_error_m(T_est[valid], T_true[valid]),
        n_frames=int(valid.sum()),
        frame_index=np.flatnonzero(valid),
        per_frame_mpjpe_cm=per_frame_mpjpe_cm(p_est[valid], p_true[valid]),
        per_joint_mpjpe_cm=per_joint_mpjpe_cm(p_est[valid], p_true[valid], EVAL_JOINTS),
        per_bone_orientation_deg={
            s: float(e) for s, e in zip(imu_segments, bone_errors, strict=True)
        },
    )
