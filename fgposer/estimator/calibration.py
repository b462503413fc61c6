"""Calibration from a still hold: sensor mountings, heading alignment, initial root pose,
clock offset.

Frames and the sensor model (docs/design.md, frames)::

    R_imuworld_sensor(t) = R_imuworld_world · R_world_bone(t) · R_bone_sensor

The subject starts by standing still in a known pose (``fgposer.estimator.poses``): a T-pose,
or an N-pose (arms at the sides) as OpenSense and Xsens calibrate. In it every bone is at
R_world_bone = Rz(psi0) R_pelvis_bone(pose), with psi0 the subject's heading in the world (z
up). Write ``R_imuworld_pelvis0 = R_imuworld_world · Rz(psi0) = Rz(psi)``: the subject's hold
frame seen in the IMU world. Then, for every sensor i,

    R_imuworld_sensor_i(hold) = Rz(psi) · R_pelvis_bone_i(pose) · R_bone_sensor_i,

so every mounting follows by right-multiplication once psi is known. The hold cannot give psi
(any rotation about vertical can move from the heading into the mountings);
``fgposer.estimator.heading`` finds it from the pelvis sensor's forward axis when it is
given, else from the direction of the first steps of walking, else from the layout's
convention (the pelvis sensor strapped x forward, z up). The camera sees the same hold and
gives psi0 and the root position (:func:`initial_root_pose`), hence

    R_world_imuworld = Rz(psi0) · Rz(psi)^T.

Without a camera the world is the subject's own hold frame (psi0 = 0).

The clock offset (IMU clock minus camera clock: IMU time = camera time + offset) comes from
the foot stamp after the hold: the foot IMU's acceleration spike finds it, and the stamping
leg's keypoints, predicted from the leg's IMU orientations through the skeleton, are matched
to the detections over a range of lags (:func:`estimate_clock_offset`). Without a stamp the
offset is the one given (``clock_offset_s``) or 0, i.e. the two clocks as the recording put
them; nothing in a take without a stamp pins it down better than that.

Everything here is plain numpy / scipy, vectorised over samples and sensors.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter
from scipy.optimize import least_squares

from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
from fgposer.camera import Camera, ray_plane_z
from fgposer.estimator.heading import subject_heading
from fgposer.estimator.poses import (
    ARM_SEGMENTS,
    POSES,
    describe_mounting,
    pelvis_bone_rotations,
    pose_angles,
    pose_from_arm_swing,
)
from fgposer.geometry import (
    angle_between,
    chordal_mean,
    project_to_so3,
    quat_wxyz_to_matrix,
    rotation_z,
    yaw_of,
)
from fgposer.recording import ImuStream, KeypointTrack, Recording

GRAVITY_M_S2 = 9.81  # docs/design.md §4 writes g = (0, 0, -9.81) m/s²; the simulator uses the same

# --- the hold ------------------------------------------------------------------------------
# Trimmed off both ends of a hold (s): the subject settles into and leaves the pose slowly.
TPOSE_MARGIN_S = 0.2
# Stillness: orientation and |specific force| are box-averaged over STILL_WINDOW_S; a sensor
# is still where the mean orientations of the two windows before and after a sample differ by
# less than STILL_RATE_DEG_S (deg/s) and the mean |f| is within STILL_ACC_M_S2 of gravity.
# Why these values (measured on the simulator's noise profiles): a still sensor's AHRS output
# turns at up to ~4 deg/s with realistic noise and up to ~25 deg/s with harsh noise (white
# noise plus magnetic disturbances), while arms leaving a T-pose pass 30 deg/s within ~60 ms
# of starting to move (and the hold is trimmed by TPOSE_MARGIN_S on top); accelerometer noise
# and bias are ~0.05-0.3 m/s², a limb starting to move exceeds 1 m/s².
STILL_WINDOW_S = 0.25
STILL_RATE_DEG_S = 30.0
STILL_ACC_M_S2 = 1.0

# --- initial root pose ---------------------------------------------------------------------
MIN_KEYPOINT_CONF = 0.3  # a detection counts in the T-pose fit above this confidence ...
MIN_KEYPOINT_FRACTION = 0.5  # ... and a keypoint is used if it counts in this share of frames
MIN_KEYPOINTS = 4  # fewer usable keypoints: the pose is not determined robustly
N_INITIAL_HEADINGS = 8
REPROJECTION_SCALE_PX = 10.0  # Cauchy scale: residuals beyond ~10 px weigh less and less

# --- clock offset --------------------------------------------------------------------------
MAX_LAG_S = 0.3  # |offset| searched
STAMP_SEARCH_S = 3.0  # without meta["event_stamp_s"]: search this long after the hold
# correlation window around the stamp's IMU spike (s before, s after): the lift starts about
# 0.4 s before the impact, and the camera event lies within MAX_LAG_S of the IMU one
SYNC_WINDOW_S = (0.4 + MAX_LAG_S, 0.2 + MAX_LAG_S)
SYNC_SMOOTH_S = 0.033  # Gaussian smoothing (1 sigma, s) before differentiating
SYNC_MEDIAN_FRAMES = 5  # median filter on the keypoint track (isolated outliers, swaps)
# the stamp correlation (the fallback to the leg reprojection) is trusted from this peak
# correlation on (measured: 1.0 noiseless, 0.4-0.7 with realistic noise, where it is good
# to ~10-30 ms; with harsh noise a 0.5 peak can still be 250 ms off)
MIN_SYNC_CORRELATION = 0.5
MIN_STAMP_SPIKE_M_S2 = 5.0  # a foot stamp shows at least this much free acceleration
SYNC_LAG_STEP_S = 1e-3  # lag grid, refined by a parabola through the best three
# leg reprojection: camera frames within (s before, s after) the IMU spike (the lift starts
# ~0.4 s before it, and the camera's event lies within MAX_LAG_S of it); the cost's minimum
# must stand out: 1 - min / median over the lags >= MIN_LEG_CONTRAST (measured: 0.4-0.5 with
# realistic noise, 0.1-0.17 with harsh, ~0 without a stamp)
LEG_WINDOW_S = (0.7, 0.5)
MIN_LEG_CONTRAST = 0.05
MAX_SYNC_DISAGREEMENT_S = 0.05  # the two methods disagreeing more than this: a warning


@dataclass(frozen=True, eq=False)
class Calibration:
    """Everything the estimator needs to read the sensors in the world frame.

    Attributes:
        R_world_imuworld: (3, 3) heading alignment, IMU world -> world, a rotation about z.
        R_bone_sensor: sensor name -> (3, 3) mounting, sensor frame -> bone frame.
        clock_offset_s: IMU clock minus camera clock, s: IMU time = camera time + offset.
        T_world_pelvis0: (4, 4) root pose during the hold (upright, soles on z = 0),
            translation in m, world frame (the camera's world; without a camera, the world is
            the subject's hold frame on the floor).
        hold_window_s: (start, end) of the still hold used, s, camera clock.
        pose: the pose held, "tpose" or "npose" (``fgposer.estimator.poses``).
        report: numbers for the user: ``hold_source``, ``pose_source``, ``heading_source``,
            ``heading_imuworld_deg``, ``heading_deg``, ``root_position_m``,
            ``reprojection_rms_px``, ``sync_method``, ``clock_offset_ms``, ``stamp_camera_s``,
            ``sensors`` (per sensor: ``segment``, ``mounting``, ``off_axis_deg``,
            ``tilt_deg``, ``hold_motion_deg``), ... and ``warnings`` (a list of strings).
    """

    R_world_imuworld: np.ndarray
    R_bone_sensor: dict[str, np.ndarray]
    clock_offset_s: float
    T_world_pelvis0: np.ndarray
    hold_window_s: tuple[float, float]
    pose: str
    report: dict

    def R_world_bone(self, sensor: str, R_imuworld_sensor: np.ndarray) -> np.ndarray:
        """Bone orientations (..., 3, 3) measured by ``sensor`` from its orientations
        ``R_imuworld_sensor`` (..., 3, 3): R_world_imuworld · R_imuworld_sensor · R_bone_sensor^T.
        """
        return self.R_world_imuworld @ np.asarray(R_imuworld_sensor) @ self.R_bone_sensor[sensor].T


# --------------------------------------------------------------------------- the hold


def _box_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Means of x (N, ...) over the n samples [k, k + n), for k = 0 .. N - n."""
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    return (c[n:] - c[:-n]) / n


def _still(imu: ImuStream) -> np.ndarray:
    """(N,) bool: the sensor is still around each sample (module constants)."""
    t = imu.t_s
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    w = max(int(round(STILL_WINDOW_S / dt)), 1)
    still = np.zeros(n, dtype=bool)
    if n < 2 * w + 1:
        return still
    R = quat_wxyz_to_matrix(imu.quat_wxyz)
    R_mean = project_to_so3(_box_mean(R, w))  # window [k, k + w)
    rate = np.rad2deg(angle_between(R_mean[:-w], R_mean[w:])) / (w * dt)  # around k + w
    still[w:n - w + 1] = rate < STILL_RATE_DEG_S
    if imu.acc_m_s2 is not None:  # an orientation-only stream is judged by its turning alone
        f_mean = _box_mean(np.linalg.norm(imu.acc_m_s2, axis=-1), w)
        acc = np.maximum(np.abs(f_mean[:-w] - GRAVITY_M_S2), np.abs(f_mean[w:] - GRAVITY_M_S2))
        still[w:n - w + 1] &= acc < STILL_ACC_M_S2
    return still


def detect_tpose_hold(
    rec: Recording, min_duration_s: float = 1.0, clock_offset_s: float = 0.0
) -> tuple[float, float]:
    """Find the calibration hold (a T-pose or an N-pose): the first run in which every IMU
    is still.

    A sensor is still where its orientation turns slower than ``STILL_RATE_DEG_S`` and its
    |specific force| is within ``STILL_ACC_M_S2`` of gravity, both averaged over
    ``STILL_WINDOW_S`` windows (module constants, with the reasons for their values). The run
    is trimmed by ``TPOSE_MARGIN_S`` at both ends and must then last ``min_duration_s``.

    Args:
        rec: a recording with IMU streams.
        min_duration_s: shortest acceptable hold, s (after trimming).
        clock_offset_s: IMU clock minus camera clock, s, used to return camera times.

    Returns:
        (start, end) of the hold, s, camera clock.
    """
    if not rec.imus:
        raise ValueError("the recording has no IMU streams, so there is no calibration hold "
                         "to find")
    imus = list(rec.imus.values())
    t = imus[0].t_s  # the common grid: the first stream's samples
    still = np.ones(len(t), dtype=bool)
    for imu in imus:
        flag = _still(imu).astype(float)
        # a grid time is still only if both neighbouring samples of this stream are
        still &= np.interp(t, imu.t_s, flag, left=0.0, right=0.0) > 1.0 - 1e-9
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    for i0, i1 in zip(starts, ends, strict=True):
        lo, hi = t[i0] + TPOSE_MARGIN_S, t[i1] - TPOSE_MARGIN_S
        if hi - lo >= min_duration_s:
            return float(lo - clock_offset_s), float(hi - clock_offset_s)
    longest = max(((t[b] - t[a]) for a, b in zip(starts, ends, strict=True)), default=0.0)
    raise ValueError(
        f"no still hold to calibrate on: the subject must stand still (T-pose or N-pose) with "
        f"all {len(imus)} IMUs still for {min_duration_s + 2 * TPOSE_MARGIN_S:.1f} s "
        f"(turning under {STILL_RATE_DEG_S:g} deg/s, |f| within {STILL_ACC_M_S2:g} m/s² of "
        f"gravity), but the longest still run lasts {longest:.2f} s"
    )


def _stream_start_s(rec: Recording, clock_offset_s: float) -> float:
    """The first time (camera clock) at which every stream has started."""
    starts = [imu.t_s[0] - clock_offset_s for imu in rec.imus.values()]
    starts += [track.t_s[0] for track in rec.keypoints.values()]
    return float(max(starts))


def tpose_hold(rec: Recording, min_duration_s: float = 1.0,
               clock_offset_s: float = 0.0) -> tuple[tuple[float, float], str]:
    """The hold to calibrate on, camera clock, and how it was found ("meta" or "detected").

    With ``meta["event_tpose_end_s"]`` (camera clock) the hold is [start + margin, end -
    margin], start being the first time all streams run; otherwise :func:`detect_tpose_hold`.
    """
    end = rec.meta.get("event_tpose_end_s")
    if end is None:
        return detect_tpose_hold(rec, min_duration_s, clock_offset_s), "detected"
    lo = _stream_start_s(rec, clock_offset_s) + TPOSE_MARGIN_S
    hi = float(end) - TPOSE_MARGIN_S
    if hi - lo < min_duration_s:
        raise ValueError(
            f"meta['event_tpose_end_s'] = {end}: the calibration hold [{lo:.2f}, {hi:.2f}] s "
            f"(trimmed by {TPOSE_MARGIN_S} s) is shorter than {min_duration_s} s")
    return (lo, hi), "meta"


# --------------------------------------------------------------------------- mountings


def mean_orientations(rec: Recording, window_s: tuple[float, float],
                      clock_offset_s: float = 0.0) -> dict[str, np.ndarray]:
    """Chordal mean of every sensor's R_imuworld_sensor (3, 3) over a window given on the
    camera clock (the IMU samples at camera time + ``clock_offset_s``)."""
    lo, hi = window_s[0] + clock_offset_s, window_s[1] + clock_offset_s
    out = {}
    for sensor, imu in rec.imus.items():
        inside = (imu.t_s >= lo) & (imu.t_s <= hi)
        if not inside.any():
            raise ValueError(
                f"sensor {sensor!r}: no samples in the calibration hold [{lo:.3f}, {hi:.3f}] s "
                f"(IMU clock); its stream covers [{imu.t_s[0]:.3f}, {imu.t_s[-1]:.3f}] s")
        out[sensor] = chordal_mean(quat_wxyz_to_matrix(imu.quat_wxyz[inside]))
    return out


def hold_motion_deg(rec: Recording, window_s: tuple[float, float], clock_offset_s: float,
                    R_mean: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS angle (deg) of every sensor's samples from its mean orientation over the hold:
    how still the subject stood (a few tenths of a degree for a good hold)."""
    lo, hi = window_s[0] + clock_offset_s, window_s[1] + clock_offset_s
    out = {}
    for sensor, imu in rec.imus.items():
        inside = (imu.t_s >= lo) & (imu.t_s <= hi)
        angles = angle_between(R_mean[sensor], quat_wxyz_to_matrix(imu.quat_wxyz[inside]))
        out[sensor] = float(np.rad2deg(np.sqrt(np.mean(angles**2))))
    return out


def _check_reference(reference: str | None, sensors: Iterable[str]) -> None:
    """Raise ValueError unless ``reference`` names one of ``sensors``."""
    sensors = sorted(sensors)
    if reference is not None and reference in sensors:
        return
    what = ("no reference sensor was given" if reference is None
            else f"the reference sensor {reference!r} is not among the IMUs {sensors}")
    raise ValueError(
        f"calibration: {what}. The subject's heading in the IMU world is unobservable from "
        f"a still pose with every mounting free (a T-pose or an N-pose): any rotation about "
        f"vertical can move from the heading into the mountings. Put a sensor on the pelvis: "
        f"its orientation carries the heading, found from its forward axis (--heading-axis) "
        f"or from the first steps of walking")


def calibrate_mountings(
    R_imuworld_sensor_hold: dict[str, np.ndarray], reference: str | None,
    psi_rad: float | None = None, R_pelvis_bone: dict[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Mountings from the sensors' mean orientations over the hold.

    In the hold each bone is at R_world_bone = Rz(psi0) R_pelvis_bone (psi0 the subject's
    heading in the world, R_pelvis_bone from the pose held), so with R_imuworld_pelvis0 =
    Rz(psi) the subject's frame in the IMU world,
    R_bone_sensor = (R_imuworld_pelvis0 R_pelvis_bone)^T R_imuworld_sensor.

    Args:
        R_imuworld_sensor_hold: sensor -> (3, 3) mean orientation in the hold
            (:func:`mean_orientations`).
        reference: the sensor on the pelvis.
        psi_rad: the subject's heading in the IMU world (``heading.subject_heading``); None:
            the rotation about z closest to the reference's orientation (the reference
            strapped x forward, z up).
        R_pelvis_bone: sensor -> (3, 3) its bone relative to the pelvis in the pose held
            (``poses.pelvis_bone_rotations``); None or a missing sensor: identity (T-pose).

    Returns:
        R_imuworld_pelvis0: (3, 3) the subject's hold frame in the IMU world (about z);
        R_bone_sensor: sensor -> (3, 3) mounting.
    """
    _check_reference(reference, R_imuworld_sensor_hold)
    if psi_rad is None:
        psi_rad = float(yaw_of(R_imuworld_sensor_hold[reference]))
    R_imuworld_pelvis0 = rotation_z(float(psi_rad))
    R_pelvis_bone = R_pelvis_bone or {}
    R_bone_sensor = {sensor: (R_imuworld_pelvis0 @ R_pelvis_bone.get(sensor, np.eye(3))).T @ R
                     for sensor, R in R_imuworld_sensor_hold.items()}
    return R_imuworld_pelvis0, R_bone_sensor


# --------------------------------------------------------------------------- root pose


def _root_pose(x_m: float, y_m: float, psi_rad: float, h_m: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_z(psi_rad)
    T[:3, 3] = (x_m, y_m, h_m)
    return T


def tpose_detections(track: KeypointTrack, window_s: tuple[float, float],
                     min_conf: float = MIN_KEYPOINT_CONF,
                     min_fraction: float = MIN_KEYPOINT_FRACTION) -> tuple[np.ndarray, np.ndarray]:
    """Median detections of the calibration hold.

    Returns:
        uv_px: (K, 2) per-keypoint median over the frames of ``window_s`` (camera clock) where
            conf > ``min_conf``, px; NaN for keypoints not used;
        used: (K,) bool, keypoints confident in at least ``min_fraction`` of those frames.
    """
    frames = (track.t_s >= window_s[0]) & (track.t_s <= window_s[1])
    if not frames.any():
        raise ValueError(
            f"no camera frame in the calibration hold [{window_s[0]:.3f}, {window_s[1]:.3f}] s; "
            f"the keypoint track covers [{track.t_s[0]:.3f}, {track.t_s[-1]:.3f}] s")
    good = track.conf[frames] > min_conf  # (F, K)
    uv = np.where(good[..., None], track.uv_px[frames], np.nan)
    used = good.mean(axis=0) >= min_fraction
    median = np.full((len(track.names), 2), np.nan)
    if used.any():
        median[used] = np.nanmedian(uv[:, used], axis=0)
    return median, used


def initial_root_pose(
    track: KeypointTrack, camera: Camera, skeleton: Skeleton, window_s: tuple[float, float],
    pose: str = "tpose",
) -> tuple[np.ndarray, dict]:
    """The root pose T_world_pelvis0 (4, 4) of the calibration hold, seen by one camera.

    The subject stands upright with soles on the floor, so T = [Rz(psi0), (x, y, h)] with
    h = ``skeleton.standing_root_height()``. (x, y, psi0) minimise the Cauchy-robust reprojection
    error (scale ``REPROJECTION_SCALE_PX``) of the T-pose keypoints against their median
    detections over the hold (:func:`tpose_detections`), from ``N_INITIAL_HEADINGS`` headings
    with xy from the ankle rays cut with the plane z = ankle height; the best fit is kept.

    Args:
        track: the camera's detections (camera clock); camera: its calibration (world frame).
        window_s: the hold, s, camera clock.
        pose: the pose held, "tpose" or "npose" (``poses.POSES``).

    Returns:
        T_world_pelvis0 (4, 4), world frame, m; a report: ``heading_deg``,
        ``root_position_m``, ``reprojection_rms_px`` (RMS of the 2D error over the keypoints
        used), ``keypoints_used``, ``frames``.
    """
    uv_obs, used = tpose_detections(track, window_s)
    names = LAYOUTS[track.layout].landmarks
    if used.sum() < MIN_KEYPOINTS:
        raise ValueError(
            f"initial_root_pose: only {int(used.sum())} keypoints of camera {camera.name!r} are "
            f"detected with conf > {MIN_KEYPOINT_CONF} in {MIN_KEYPOINT_FRACTION:.0%} of the "
            f"hold's frames [{window_s[0]:.2f}, {window_s[1]:.2f}] s; need {MIN_KEYPOINTS}")
    h = skeleton.standing_root_height()
    segments, offsets = skeleton.keypoints(track.layout)
    # the pose's points with the root at (0, 0, h), heading 0: a root at (x, y, h) with
    # heading psi puts them at Rz(psi) p0 + (x, y, 0)
    p0 = forward_kinematics(skeleton, _root_pose(0.0, 0.0, 0.0, h),
                            pose_angles(skeleton, pose)).points_world(segments, offsets)[used]
    uv_obs = uv_obs[used]

    def points(params: np.ndarray) -> np.ndarray:
        x, y, psi = params
        return p0 @ rotation_z(psi).T + np.array([x, y, 0.0])

    def residual(params: np.ndarray) -> np.ndarray:
        return (camera.project(points(params))[0] - uv_obs).ravel()

    def jacobian(params: np.ndarray) -> np.ndarray:
        p = points(params)
        _, _, uv_D_p = camera.project_with_jacobian(p)
        p_D_params = np.zeros((len(p), 3, 3))
        p_D_params[:, 0, 0] = p_D_params[:, 1, 1] = 1.0
        rel = p - np.array([params[0], params[1], 0.0])
        p_D_params[:, 0, 2], p_D_params[:, 1, 2] = -rel[:, 1], rel[:, 0]  # z x rel
        return (uv_D_p @ p_D_params).reshape(-1, 3)

    xy0 = _xy_from_ankles(camera, uv_obs, p0, [names[i] for i in np.flatnonzero(used)])
    best = None
    for psi in np.arange(N_INITIAL_HEADINGS) * (2.0 * np.pi / N_INITIAL_HEADINGS):
        start = np.array([*xy0, psi])
        fit = least_squares(residual, start, jac=jacobian, loss="cauchy",
                            f_scale=REPROJECTION_SCALE_PX, x_scale=[1.0, 1.0, 1.0])
        if best is None or fit.cost < best.cost:
            best = fit
    x, y, psi = best.x
    psi = float(np.arctan2(np.sin(psi), np.cos(psi)))
    T = _root_pose(float(x), float(y), psi, h)
    error_px = np.linalg.norm(residual(best.x).reshape(-1, 2), axis=-1)
    report = {
        "heading_deg": float(np.rad2deg(psi)),
        "root_position_m": [float(v) for v in T[:3, 3]],
        "reprojection_rms_px": float(np.sqrt(np.mean(error_px**2))),
        "reprojection_cost": float(best.cost),
        "reprojection_max_px": float(error_px.max()),
        "keypoints_used": int(used.sum()),
        "frames": int(((track.t_s >= window_s[0]) & (track.t_s <= window_s[1])).sum()),
    }
    return T, report


def _xy_from_ankles(camera: Camera, uv_px: np.ndarray, p0: np.ndarray,
                    landmarks: list[str]) -> np.ndarray:
    """A first guess (2,) m of the root's xy: the ankle keypoints' rays cut with the plane at
    their T-pose height, less their mean horizontal offset from the root (the ankles sit on
    either side of it, so the guess hardly depends on the heading). Without ankles, every
    used keypoint's ray with its own height; the camera's ground point if nothing cuts."""
    ankles = [i for i, name in enumerate(landmarks) if name in ("l_ankle", "r_ankle")]
    for rows in (ankles, list(range(len(landmarks)))):
        if not rows:
            continue
        origin, direction = camera.pixel_to_ray(uv_px[rows])
        cut, _, valid = ray_plane_z(origin, direction, p0[rows, 2])
        if valid.any():
            return cut[valid, :2].mean(axis=0) - p0[rows][valid, :2].mean(axis=0)
    return np.asarray(camera.position_world[:2], dtype=float)


# --------------------------------------------------------------------------- clock offset


def _free_acc_world(imu: ImuStream, R_world_imuworld: np.ndarray) -> np.ndarray:
    """(N, 3) m/s², the sensor's acceleration in the world: R_world_sensor f + g."""
    R_world_sensor = R_world_imuworld @ quat_wxyz_to_matrix(imu.quat_wxyz)
    return np.einsum("nij,nj->ni", R_world_sensor, imu.acc_m_s2) - [0.0, 0.0, GRAVITY_M_S2]


def _parabolic_peak(y: np.ndarray, i: int) -> float:
    """Sub-sample offset in [-0.5, 0.5] of the vertex of the parabola through y[i-1 .. i+1]
    (0 at the ends or where y is not concave there)."""
    if i <= 0 or i >= len(y) - 1:
        return 0.0
    den = y[i - 1] - 2.0 * y[i] + y[i + 1]
    return float(np.clip(0.5 * (y[i - 1] - y[i + 1]) / den, -0.5, 0.5)) if den < 0 else 0.0


def _lag_grid(lo_s: float, hi_s: float) -> np.ndarray:
    return lo_s + SYNC_LAG_STEP_S * np.arange(int(round((hi_s - lo_s) / SYNC_LAG_STEP_S)) + 1)


def _interp_rows(t_query: np.ndarray, t_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of values (N, ...) sampled at t_s (N,) at t_query (...) ->
    t_query.shape + values.shape[1:] (held constant beyond the ends)."""
    flat = values.reshape(len(t_s), -1)
    out = np.stack([np.interp(t_query, t_s, flat[:, i]) for i in range(flat.shape[1])], -1)
    return out.reshape(t_query.shape + values.shape[1:])


def _filled_track(track: KeypointTrack, frames: np.ndarray, columns: list[int]) -> np.ndarray:
    """Pixels (F, K, 2) of keypoint ``columns`` on ``frames`` (bool over the track), with
    undetected frames (conf 0) linearly interpolated from the detected ones."""
    t = track.t_s[frames]
    uv = track.uv_px[frames][:, columns]
    seen = track.conf[frames][:, columns] > 0
    out = np.empty_like(uv)
    for i in range(len(columns)):
        ok = seen[:, i]
        for d in range(2):
            out[:, i, d] = np.interp(t, t[ok], uv[ok, i, d]) if ok.any() else np.nan
    return out


@dataclass(frozen=True)
class Stamp:
    """The foot stamp as the IMUs see it: the stamping side, its foot sensor, and the time
    (IMU clock, s) and size (m/s²) of the largest smoothed free acceleration."""

    side: str  # "l" or "r"
    sensor: str
    t_imu_s: float  # time of the largest free acceleration, IMU clock
    spike_m_s2: float


def find_stamp(rec: Recording, R_world_imuworld: np.ndarray,
               search_s: tuple[float, float]) -> Stamp | None:
    """The largest free-acceleration spike of the foot IMUs (segments l_ankle / r_ankle; the
    shanks' if there are none) within ``search_s`` (camera clock, widened by ``MAX_LAG_S``
    for the unknown offset), or None without such IMUs or a spike of
    ``MIN_STAMP_SPIKE_M_S2``. The foot with the larger spike is the stamping one."""
    for segments in (("l_ankle", "r_ankle"), ("l_knee", "r_knee")):
        best = None
        for sensor, imu in rec.imus.items():
            if imu.segment not in segments or len(imu.t_s) < 3 or imu.acc_m_s2 is None:
                continue
            inside = (imu.t_s >= search_s[0] - MAX_LAG_S) & (imu.t_s <= search_s[1] + MAX_LAG_S)
            if not inside.any():
                continue
            dt = float(np.median(np.diff(imu.t_s)))
            acc = gaussian_filter1d(_free_acc_world(imu, R_world_imuworld), SYNC_SMOOTH_S / dt,
                                    axis=0, mode="nearest")
            magnitude = np.linalg.norm(acc[inside], axis=-1)
            i = int(np.argmax(magnitude))
            if best is None or magnitude[i] > best.spike_m_s2:
                best = Stamp(imu.segment[0], sensor, float(imu.t_s[inside][i]),
                             float(magnitude[i]))
        if best is not None:
            return best if best.spike_m_s2 >= MIN_STAMP_SPIKE_M_S2 else None
    return None


def stamp_correlation(
    rec: Recording, R_world_imuworld: np.ndarray, stamp: Stamp, camera: str
) -> tuple[float, float]:
    """Coarse clock offset (s) and its peak correlation from the stamping foot's accelerations.

    Over ``SYNC_WINDOW_S`` around the IMU spike, the ankle keypoint's image acceleration
    (gaps interpolated, ``SYNC_MEDIAN_FRAMES`` median filter against outliers, second
    derivative of a Gaussian of ``SYNC_SMOOTH_S``, px/s²) is correlated with the foot IMU's
    world acceleration (same smoothing) projected into the image at the ankle: for normalised
    image coordinates (x, y) and camera-frame acceleration a_c, the image acceleration is
    about (fx (a_cx - x a_cz), fy (a_cy - y a_cz)) / depth, and the common 1 / depth drops out
    of the normalised correlation. Signed 2D components, not magnitudes: the magnitude of a 3D
    acceleration and that of its image are different functions of time (they peak ~60 ms
    apart on the simulated stamp). The IMU is read at camera time + lag, lags within
    +-``MAX_LAG_S`` on a ``SYNC_LAG_STEP_S`` grid, the peak refined by a parabola.

    Returns:
        offset_s (IMU clock minus camera clock) and the peak's normalised correlation in
        [-1, 1]; (nan, nan) if the ankle keypoint is missing or seen in under half the frames.
    """
    track, cam = rec.keypoints[camera], rec.cameras[camera]
    landmarks = LAYOUTS[track.layout].landmarks
    if f"{stamp.side}_ankle" not in landmarks:
        return float("nan"), float("nan")
    k = landmarks.index(f"{stamp.side}_ankle")
    t = track.t_s
    window = (t >= stamp.t_imu_s - SYNC_WINDOW_S[0]) & (t <= stamp.t_imu_s + SYNC_WINDOW_S[1])
    if window.sum() < 10 or (track.conf[window, k] > 0).mean() < 0.5:
        return float("nan"), float("nan")
    pad = ((t >= stamp.t_imu_s - SYNC_WINDOW_S[0] - 0.5)
           & (t <= stamp.t_imu_s + SYNC_WINDOW_S[1] + 0.5))
    dt = float(np.median(np.diff(t)))
    uv = median_filter(_filled_track(track, pad, [k])[:, 0], size=(SYNC_MEDIAN_FRAMES, 1),
                       mode="nearest")
    sigma = SYNC_SMOOTH_S / dt
    inner = window[pad]
    tw = t[pad][inner]
    uv_smooth = gaussian_filter1d(uv, sigma, axis=0, mode="nearest")[inner]
    acc_px = (gaussian_filter1d(uv, sigma, axis=0, order=2, mode="nearest") / dt**2)[inner]

    # world acceleration -> image acceleration at the ankle, px/s² per (m/s² / m of depth)
    P = np.zeros((len(tw), 2, 3))
    P[:, 0, 0] = P[:, 1, 1] = 1.0
    P[:, :, 2] = -cam.undistort_normalised(uv_smooth)
    P = np.array([cam.fx, cam.fy])[:, None] * (P @ cam.R_cam_world)  # (T, 2, 3)
    imu = rec.imus[stamp.sensor]
    acc = gaussian_filter1d(_free_acc_world(imu, R_world_imuworld),
                            SYNC_SMOOTH_S / float(np.median(np.diff(imu.t_s))), axis=0,
                            mode="nearest")
    lags = _lag_grid(-MAX_LAG_S, MAX_LAG_S)
    a = _interp_rows(tw[None, :] + lags[:, None], imu.t_s, acc)  # (L, T, 3)
    pred = np.einsum("tij,ltj->lti", P, a)  # (L, T, 2)
    c = acc_px - acc_px.mean(axis=0)
    p = pred - pred.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(c) * np.linalg.norm(p.reshape(len(lags), -1), axis=-1)
    corr = np.einsum("ti,lti->l", c, p) / np.maximum(norm, 1e-300)
    i = int(np.argmax(corr))
    if i in (0, len(lags) - 1):  # the true peak lies outside the range searched
        return float("nan"), float(corr[i])
    return float(lags[i] + SYNC_LAG_STEP_S * _parabolic_peak(corr, i)), float(corr[i])


def leg_reprojection_offset(
    rec: Recording,
    skeleton: Skeleton,
    R_world_imuworld: np.ndarray,
    R_bone_sensor: dict[str, np.ndarray],
    T_world_pelvis0: np.ndarray,
    stamp: Stamp,
    camera: str,
    lag_range_s: tuple[float, float] = (-MAX_LAG_S, MAX_LAG_S),
) -> tuple[float, dict]:
    """Clock offset (s) from the stamping leg's keypoints, predicted from its IMUs.

    During the stamp the subject stands on the other foot with the root where it was in the
    T-pose, so the leg's keypoints follow from the root (``T_world_pelvis0``'s position; the
    pelvis IMU's orientation, or the T-pose's without one) and the bone orientations the IMUs
    measure, R_world_imuworld R_imuworld_sensor(t + lag) R_bone_sensor^T, chained through the
    skeleton. Used: the keypoints below the stamping side's hip whose chain has an IMU on
    every bone (thigh and shank for the knee and ankle). The lag minimises the confidence-
    weighted Cauchy cost (scale ``REPROJECTION_SCALE_PX``) of the difference between these
    projections and the raw detections on the camera frames within ``LEG_WINDOW_S`` of the
    IMU spike, each keypoint's mean difference over the window removed first (it absorbs the
    root's and the keypoints' fixed offsets); lags on a ``SYNC_LAG_STEP_S`` grid, refined by
    a parabola.

    Why not accelerations alone: the second derivative of one ankle track is too noisy for
    millisecond timing (with OpenPose-like noise on one 60 Hz camera the Cramér-Rao bound of
    the stamp's ankle track is ~6-9 ms), while positions of the knee and ankle carry enough.

    Returns:
        offset_s (IMU clock minus camera clock), nan on failure; a report: ``keypoints``
        used, ``contrast`` = 1 - cost(best) / median cost over the lags (0: no minimum),
        ``rms_px`` (weighted RMS of the mean-removed residual at the best lag), or
        ``reason`` on failure.
    """
    track, cam = rec.keypoints[camera], rec.cameras[camera]
    sensor_of: dict[int, str] = {}
    for sensor, imu in rec.imus.items():
        if sensor in R_bone_sensor:
            sensor_of.setdefault(skeleton.joint_index(imu.segment), sensor)
    hip = skeleton.joint_index(f"{stamp.side}_hip")
    segments, offsets = skeleton.keypoints(track.layout)
    used, bones = [], {0}
    for k, (j, offset) in enumerate(zip(segments, offsets, strict=True)):
        if not skeleton.ancestor[j, hip]:
            continue  # not on the stamping leg
        chain = np.flatnonzero(skeleton.ancestor[j])[1:]  # joints from the root's child to j
        need = {int(skeleton.parents[c]) for c in chain} | ({int(j)} if offset.any() else set())
        if all(b == 0 or b in sensor_of for b in need):
            used.append(k)
            bones |= need
    names = [track.names[k] for k in used]
    if not used:
        return float("nan"), {"keypoints": names, "reason": "no leg keypoint has IMUs on "
                              "all the bones above it"}
    t = track.t_s
    frames = ((t >= stamp.t_imu_s - LEG_WINDOW_S[0]) & (t <= stamp.t_imu_s + LEG_WINDOW_S[1]))
    conf = track.conf[frames][:, used]
    if frames.sum() < 10 or (conf > 0).mean() < 0.5:
        return float("nan"), {"keypoints": names, "reason": "the leg keypoints are mostly "
                              "undetected around the stamp"}
    uv_obs = _filled_track(track, frames, used)  # (T, K, 2)
    weight = np.where(conf > 0, conf, 0.0)

    lags = _lag_grid(*lag_range_s)
    tq = t[frames][None, :] + lags[:, None]  # (L, T), IMU clock
    R_world_bone = {}
    for b in sorted(bones):
        if b in sensor_of:
            sensor = sensor_of[b]
            imu = rec.imus[sensor]
            R = R_world_imuworld @ quat_wxyz_to_matrix(imu.quat_wxyz) @ R_bone_sensor[sensor].T
            # element-wise interpolation between samples at 60+ Hz: off SO(3) by < 1e-3
            R_world_bone[b] = _interp_rows(tq, imu.t_s, R)  # (L, T, 3, 3)
        else:  # the root without an IMU: as in the T-pose
            R_world_bone[b] = np.broadcast_to(T_world_pelvis0[:3, :3], tq.shape + (3, 3))
    p_joint = {0: np.broadcast_to(T_world_pelvis0[:3, 3], tq.shape + (3,))}
    for j in range(1, skeleton.n_joints):  # parents come before their children
        parent = int(skeleton.parents[j])
        if parent in R_world_bone and parent in p_joint:
            p_joint[j] = p_joint[parent] + R_world_bone[parent] @ skeleton.offsets[j]
    p = np.stack([p_joint[int(segments[k])] + (R_world_bone[int(segments[k])] @ offsets[k]
                                               if offsets[k].any() else 0.0)
                  for k in used], axis=-2)  # (L, T, K, 3)
    uv = cam.project(p.reshape(-1, 3))[0].reshape(p.shape[:-1] + (2,))
    r = uv - uv_obs
    r -= (np.einsum("tk,ltkd->lkd", weight, r) / weight.sum(axis=0)[:, None])[:, None]
    e2 = np.sum(r * r, axis=-1)  # (L, T, K)
    cost = np.einsum("tk,ltk->l", weight, np.log1p(e2 / REPROJECTION_SCALE_PX**2))
    i = int(np.argmin(cost))
    report = {"keypoints": names, "contrast": float(1.0 - cost[i] / np.median(cost)),
              "rms_px": float(np.sqrt(np.sum(weight * e2[i]) / weight.sum()))}
    if i in (0, len(lags) - 1):
        report["reason"] = "the reprojection cost is lowest at the edge of the lags searched"
        return float("nan"), report
    return float(lags[i] + SYNC_LAG_STEP_S * _parabolic_peak(-cost, i)), report


def _fallback(reason: str, report: dict) -> tuple[float, dict]:
    report.update({"sync_method": "none", "clock_offset_ms": 0.0})
    report["warnings"].append(
        f"clock offset set to 0: {reason}. The camera and the IMUs are then only as well synced "
        f"as their recorded timestamps: any difference in when their clocks started stays as "
        f"a lag between what the camera sees and what the IMUs measure. Pass --clock-offset-ms "
        f"if it is known, or stamp a foot once after the hold")
    return 0.0, report


def estimate_clock_offset(
    rec: Recording,
    skeleton: Skeleton,
    R_world_imuworld: np.ndarray,
    R_bone_sensor: dict[str, np.ndarray],
    T_world_pelvis0: np.ndarray,
    hold_window_s: tuple[float, float],
    camera: str | None = None,
) -> tuple[float, dict]:
    """IMU clock minus camera clock (s) from the foot stamp after the hold.

    1. :func:`find_stamp`: the stamping foot's IMU spike, within ``meta["event_stamp_s"]``
       +- 1 s (camera clock) if given, else within ``STAMP_SEARCH_S`` after the hold.
    2. :func:`leg_reprojection_offset` over lags of +-``MAX_LAG_S``: the offset, when the leg
       has IMUs and keypoints and the cost has a clear minimum (contrast of at least
       ``MIN_LEG_CONTRAST``); sync_method "leg reprojection".
    3. :func:`stamp_correlation` (the foot's accelerations, camera vs IMU): a cross-check,
       and the offset when 2 fails and its correlation reaches ``MIN_SYNC_CORRELATION``
       (sync_method "stamp correlation"; ~10-30 ms accurate with realistic noise).

    Falls back to 0 (``sync_method = "none"`` and a warning) without a foot IMU or a keypoint
    track, when no stamp is seen, or when neither method gives a trustworthy result.

    Args:
        rec: the recording; skeleton: the subject's model.
        R_world_imuworld, R_bone_sensor, T_world_pelvis0: the hold's calibration (needed
            roughly: a few degrees or centimetres off change the offset little).
        hold_window_s: the hold, s, camera clock.
        camera: whose keypoints to use; the first camera with keypoints by default.

    Returns:
        offset_s, report (``sync_method``, ``clock_offset_ms``, ``sync_contrast``,
        ``sync_rms_px``, ``sync_keypoints``, ``sync_correlation``, ``sync_correlation_ms``,
        ``stamp_sensor``, ``stamp_imu_s``, ``stamp_camera_s``, ``warnings``).
    """
    report: dict = {"sync_correlation": None, "warnings": []}
    camera = camera if camera is not None else next(iter(rec.keypoints), None)
    if camera is None:
        return _fallback("no camera keypoints to see a foot stamp in", report)
    if camera not in rec.keypoints:
        return _fallback(f"no keypoint track of camera {camera!r} to see the foot stamp in",
                         report)
    stamp_s = rec.meta.get("event_stamp_s")
    if stamp_s is not None:
        search = (float(stamp_s) - 1.0, float(stamp_s) + 1.0)
    else:
        search = (hold_window_s[1], hold_window_s[1] + STAMP_SEARCH_S)
    stamp = find_stamp(rec, R_world_imuworld, search)
    feet = [s for s, imu in rec.imus.items() if imu.segment in ("l_ankle", "r_ankle")]
    if stamp is None and feet and all(rec.imus[s].acc_m_s2 is None for s in feet):
        return _fallback("the foot IMUs have no accelerations to see a foot stamp in", report)
    if stamp is None:
        return _fallback(f"no foot IMU (segment l_ankle / r_ankle) saw a stamp above "
                         f"{MIN_STAMP_SPIKE_M_S2} m/s² in [{search[0]:.2f}, {search[1]:.2f}] s",
                         report)
    report.update({"stamp_sensor": stamp.sensor, "stamp_imu_s": stamp.t_imu_s,
                   "stamp_spike_m_s2": stamp.spike_m_s2})

    corr_s, corr = stamp_correlation(rec, R_world_imuworld, stamp, camera)
    corr_ok = bool(np.isfinite(corr_s) and corr >= MIN_SYNC_CORRELATION)
    report.update({"sync_correlation": None if np.isnan(corr) else corr,
                   "sync_correlation_ms": None if np.isnan(corr_s) else 1e3 * corr_s})
    leg_s, leg = leg_reprojection_offset(rec, skeleton, R_world_imuworld, R_bone_sensor,
                                         T_world_pelvis0, stamp, camera)
    report.update({"sync_keypoints": leg["keypoints"], "sync_contrast": leg.get("contrast"),
                   "sync_rms_px": leg.get("rms_px")})
    if np.isfinite(leg_s) and leg["contrast"] >= MIN_LEG_CONTRAST:
        offset_s, method = leg_s, "leg reprojection"
        if corr_ok and abs(corr_s - leg_s) > MAX_SYNC_DISAGREEMENT_S:
            report["warnings"].append(
                f"the stamp's accelerations put the clock offset at {1e3 * corr_s:.0f} ms, "
                f"the leg reprojection at {1e3 * leg_s:.0f} ms; the latter is used")
    elif corr_ok:
        offset_s, method = corr_s, "stamp correlation"
        why = leg.get("reason", f"its contrast {leg.get('contrast', 0.0):.2f} is below "
                                f"{MIN_LEG_CONTRAST}")
        report["warnings"].append(f"clock offset from the stamp's accelerations alone, good to "
                                  f"~10-30 ms: the leg reprojection failed ({why})")
    else:
        return _fallback(
            f"neither the leg reprojection ({leg.get('reason', 'weak minimum')}) nor the "
            f"stamp's accelerations (correlation {corr:.2f}, need {MIN_SYNC_CORRELATION}) "
            f"gave a trustworthy offset", report)
    report.update({"sync_method": method, "clock_offset_ms": 1e3 * offset_s,
                   "stamp_camera_s": stamp.t_imu_s - offset_s})
    return offset_s, report


# --------------------------------------------------------------------------- calibrate

# T-pose vs N-pose from the camera: the pose whose fit of the hold's keypoints costs this much
# less than the other's is the one held
MIN_POSE_COST_RATIO = 1.5


def _root_from_camera(rec: Recording, skeleton: Skeleton, camera: str | None,
                      window_s: tuple[float, float], pose: str) -> tuple[np.ndarray, dict]:
    """T_world_pelvis0 and its report: fitted to the camera's hold keypoints, or (without a
    camera) the subject's own hold frame, root above the origin, heading 0."""
    if camera is not None:
        T0, report = initial_root_pose(rec.keypoints[camera], rec.cameras[camera], skeleton,
                                       window_s, pose)
        return T0, report
    T0 = _root_pose(0.0, 0.0, 0.0, skeleton.standing_root_height())
    return T0, {"heading_deg": 0.0, "root_position_m": [float(v) for v in T0[:3, 3]],
                "reprojection_rms_px": None}


def _resolve_pose(rec: Recording, skeleton: Skeleton, pose: str, camera: str | None,
                  window_s: tuple[float, float], reference: str,
                  R_hold: dict[str, np.ndarray], walking_imu_s) -> tuple[str, dict, list]:
    """The pose held: as given, else told by the camera's fit or the arms' swing
    (``poses``). Returns (pose, report, warnings)."""
    if pose != "auto":
        if pose not in POSES:
            raise ValueError(f"calibration pose {pose!r}: expected auto or one of "
                             f"{', '.join(POSES)}")
        return pose, {"pose_source": "given"}, []
    report: dict = {}
    if camera is not None:
        costs = {}
        for candidate in POSES:
            try:
                costs[candidate] = _root_from_camera(rec, skeleton, camera, window_s,
                                                     candidate)[1]["reprojection_cost"]
            except ValueError:
                break
        if len(costs) == len(POSES):
            best, other = sorted(POSES, key=costs.get)
            report["pose_camera_costs"] = costs
            if costs[other] >= MIN_POSE_COST_RATIO * costs[best]:
                return best, {**report, "pose_source": "camera"}, []
    found, evidence = pose_from_arm_swing(rec.imus, reference, R_hold, walking_imu_s)
    if evidence:
        report["pose_arm_swing_deg"] = evidence
    if found is not None:
        return found, {**report, "pose_source": "arm swing while walking"}, []
    arms = [name for name, imu in rec.imus.items() if imu.segment in ARM_SEGMENTS]
    if not arms and camera is None:
        return "tpose", {**report, "pose_source": "immaterial (no arm IMU, no camera)"}, []
    return "tpose", {**report, "pose_source": "assumed"}, [
        "could not tell a T-pose from an N-pose (the camera's fits are alike and there is no "
        "walking to see the arms swing): a T-pose is assumed; pass --pose npose if the arms "
        "were down"]


def _hold_calibration(rec: Recording, skeleton: Skeleton, window_s: tuple[float, float],
                      clock_offset_s: float, reference: str, camera: str | None,
                      psi_rad: float, pose: str):
    """Mountings, heading alignment and root pose for one hold, clock offset and pose."""
    R_hold = mean_orientations(rec, window_s, clock_offset_s)
    R_pb = pelvis_bone_rotations(skeleton, pose)
    R_pelvis_bone = {s: R_pb[skeleton.joint_index(rec.imus[s].segment)] for s in R_hold}
    R_imuworld_pelvis0, R_bone_sensor = calibrate_mountings(R_hold, reference, psi_rad,
                                                            R_pelvis_bone)
    T0, report = _root_from_camera(rec, skeleton, camera, window_s, pose)
    R_world_imuworld = rotation_z(yaw_of(T0[:3, :3])) @ R_imuworld_pelvis0.T
    motion = hold_motion_deg(rec, window_s, clock_offset_s, R_hold)
    sensors = {}
    for sensor, R in R_bone_sensor.items():
        text, off = describe_mounting(R)
        sensors[sensor] = {
            "segment": rec.imus[sensor].segment, "mounting": text, "off_axis_deg": off,
            "tilt_deg": float(np.rad2deg(np.arccos(np.clip(R_hold[sensor][2, 2], -1, 1)))),
            "hold_motion_deg": motion[sensor]}
    report["sensors"] = sensors
    return R_world_imuworld, R_bone_sensor, T0, report


MAX_HOLD_MOTION_DEG = 3.0  # a sensor moving more than this (RMS) during the hold: a warning


def calibrate(
    rec: Recording,
    skeleton: Skeleton,
    layout_reference: str | None = "pelvis",
    camera: str | None = None,
    clock_offset_s: float | None = None,
    min_hold_s: float = 1.0,
    pose: str | None = None,
    heading_axis: str | None = None,
) -> Calibration:
    """Calibrate a recording from its still hold and foot stamp (module docstring).

    Args:
        rec: the recording (IMUs required; keypoints for the root pose and the clock offset).
        skeleton: the subject's body model.
        layout_reference: the sensor on the pelvis, whose orientation carries the subject's
            heading (without one the heading is unobservable: ValueError).
        camera: the camera for the root pose and the stamp; the first with keypoints by
            default. Without any, the world is the subject's hold frame and the clock
            offset falls back to 0 (both reported in ``report["warnings"]``).
        clock_offset_s: IMU clock minus camera clock, s, if known (then used as is,
            ``sync_method = "explicit"``); estimated from the foot stamp otherwise.
        min_hold_s: the shortest acceptable hold, s, after trimming.
        pose: the pose held, "tpose", "npose" or "auto" (default: ``meta["calibration_pose"]``,
            else "auto": told by the camera or the arms' swing, ``_resolve_pose``).
        heading_axis: the reference sensor's axis that points forward, e.g. "-z" (default:
            ``meta["reference_heading_axis"]``, else the heading comes from walking; see
            ``fgposer.estimator.heading``).
    """
    if not rec.imus:
        raise ValueError(f"calibrate: recording {rec.name!r} has no IMU streams; the "
                         f"calibration needs them")
    _check_reference(layout_reference, rec.imus)
    if camera is not None and camera not in rec.keypoints:
        raise ValueError(f"calibrate: no keypoint track for camera {camera!r}; tracks: "
                         f"{sorted(rec.keypoints) or 'none'}")
    camera = camera if camera is not None else next(iter(rec.keypoints), None)
    pose = pose or str(rec.meta.get("calibration_pose", "auto"))
    heading_axis = heading_axis or rec.meta.get("reference_heading_axis")

    explicit = "given"
    if clock_offset_s is None and rec.meta.get("given_clock_offset_ms") is not None:
        clock_offset_s, explicit = float(rec.meta["given_clock_offset_ms"]) / 1e3, "given at import"
    if clock_offset_s is None and camera is None:  # nothing to sync: the IMUs are the clock
        clock_offset_s, explicit = 0.0, "not needed (no camera)"
    offset0 = 0.0 if clock_offset_s is None else float(clock_offset_s)
    window, source = tpose_hold(rec, min_hold_s, offset0)
    R_hold = mean_orientations(rec, window, offset0)
    psi, heading_report, warnings = subject_heading(
        rec.imus, layout_reference, R_hold, window[1] + offset0,
        None if heading_axis is None else str(heading_axis))
    walking = heading_report.get("walking_window_s")
    pose, pose_report, pose_warnings = _resolve_pose(rec, skeleton, pose, camera, window,
                                                     layout_reference, R_hold, walking)
    warnings += pose_warnings
    R_wi, R_bs, T0, report = _hold_calibration(rec, skeleton, window, offset0,
                                               layout_reference, camera, psi, pose)
    if clock_offset_s is not None:
        offset_s = offset0
        sync = {"sync_method": explicit, "clock_offset_ms": 1e3 * offset_s}
    else:
        offset_s, sync = estimate_clock_offset(rec, skeleton, R_wi, R_bs, T0, window, camera)
        if offset_s != offset0:
            # redo the hold with the offset found: a detected hold is fixed on the IMU clock,
            # one from meta on the camera clock
            if source == "detected":
                window = (window[0] + offset0 - offset_s, window[1] + offset0 - offset_s)
            else:
                window = tpose_hold(rec, min_hold_s, offset_s)[0]
            R_wi, R_bs, T0, report = _hold_calibration(rec, skeleton, window, offset_s,
                                                       layout_reference, camera, psi, pose)
    if camera is None:
        warnings.append("no camera keypoints: the world frame is the subject's hold frame (x "
                        "forward, root above the origin), not a camera's")
    still = [s for s, v in report["sensors"].items() if v["hold_motion_deg"] > MAX_HOLD_MOTION_DEG]
    if still:
        warnings.append(f"the subject was not quite still in the hold: {', '.join(still)} "
                        f"turned more than {MAX_HOLD_MOTION_DEG:g} deg (RMS)")
    warnings += sync.pop("warnings", [])
    report.update(sync)
    report.update(heading_report)
    report.update(pose_report)
    report.update({
        "hold_window_s": [float(window[0]), float(window[1])],
        "hold_source": source,
        "pose": pose,
        "reference": layout_reference,
        "camera": camera,
        "imuworld_heading_deg": float(np.rad2deg(yaw_of(R_wi))),
        "warnings": warnings,
    })
    return Calibration(
        R_world_imuworld=R_wi, R_bone_sensor=R_bs, clock_offset_s=float(offset_s),
        T_world_pelvis0=T0, hold_window_s=(float(window[0]), float(window[1])),
        pose=pose, report=report)
