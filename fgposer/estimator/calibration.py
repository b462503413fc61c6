"""Calibration from a still hold: sensor mountings, heading alignment, initial root pose,
and (from ``fgposer.estimator.sync``) the clock offset.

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
to the detections over a range of lags (``sync.estimate_clock_offset``). Without a stamp the
offset is the one given (``clock_offset_s``) or 0, i.e. the two clocks as the recording put
them; nothing in a take without a stamp pins it down better than that.

Everything here is plain numpy / scipy, vectorised over samples and sensors.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
from fgposer.body.skeleton import BODY_SCALES
from fgposer.camera import Camera, ray_plane_z
from fgposer.constants import GRAVITY_M_S2
from fgposer.errors import FgposerError
from fgposer.estimator import gait
from fgposer.estimator.camera_heading import camera_heading
from fgposer.estimator.heading import HeadingChoice, axis_heading, choose_heading
from fgposer.estimator.poses import (
    ARM_SEGMENTS,
    POSES,
    describe_mounting,
    pelvis_bone_rotations,
    pose_angles,
    pose_from_arm_swing,
)
from fgposer.estimator.sync import REPROJECTION_SCALE_PX, estimate_clock_offset
from fgposer.geometry import (
    angle_between,
    chordal_mean,
    project_to_so3,
    quat_wxyz_to_matrix,
    rotation_z,
    yaw_of,
)
from fgposer.recording import ImuStream, KeypointTrack, Recording
from fgposer.timing import sample_period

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
# the body's proportions fitted to the hold (initial_root_pose, fit_body): each of
# body.skeleton.BODY_SCALES within these bounds (the simulated figures of our BVH families
# reach 0.75 on the upper arm and 1.2 on the shank against their heights' proportions;
# fgposer.sim.retarget clips at 0.7-1.4 too), and under a prior on log(scale) of this SD,
# weighted so that one SD costs as much as a keypoint coordinate whose hold median is off by
# BODY_SCALE_PRIOR_PX: the noise of those medians, as the fit's residual shows it (1.9-2.4 px
# RMS per keypoint, i.e. ~1.5 px per coordinate, on bvh-train's walks cmu07_01/04/06, seeds
# 1-2, realistic noise; there 1.5 px against 3 px halved the hold's yaw error, 1.1 against
# 2.1 deg mean, and took 0.5-1 cm off the root's, tools/hold_fit_report.py)
BODY_SCALE_BOUNDS = (0.7, 1.4)
BODY_SCALE_PRIOR_SD = 0.15
BODY_SCALE_PRIOR_PX = 1.5
# REPROJECTION_SCALE_PX (the fit's Cauchy scale): fgposer.estimator.sync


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
        skeleton: the body the calibration fitted to the camera's view of the hold (the
            given skeleton with ``body_scales``, ``initial_root_pose``), which the estimator
            uses when it is not given one; None when nothing was fitted (no camera, or
            ``fit_body=False``).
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
    skeleton: Skeleton | None = None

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
    dt = sample_period(t, fallback=1.0)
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


def _all_still(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """(t (N,) s IMU clock, still (N,) bool): the first stream's sample times, and whether
    every IMU is still there (a grid time is still only if both neighbouring samples of every
    stream are)."""
    imus = list(rec.imus.values())
    t = imus[0].t_s
    still = np.ones(len(t), dtype=bool)
    for imu in imus:
        flag = _still(imu).astype(float)
        still &= np.interp(t, imu.t_s, flag, left=0.0, right=0.0) > 1.0 - 1e-9
    return t, still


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
        raise FgposerError("the recording has no IMU streams, so there is no calibration hold "
                         "to find")
    imus = list(rec.imus.values())
    t, still = _all_still(rec)
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    for i0, i1 in zip(starts, ends, strict=True):
        lo, hi = t[i0] + TPOSE_MARGIN_S, t[i1] - TPOSE_MARGIN_S
        if hi - lo >= min_duration_s:
            return float(lo - clock_offset_s), float(hi - clock_offset_s)
    longest = max(((t[b] - t[a]) for a, b in zip(starts, ends, strict=True)), default=0.0)
    raise FgposerError(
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


def _imu_span_s(rec: Recording, clock_offset_s: float) -> tuple[float, float]:
    """When every IMU stream runs, camera clock: (latest start, earliest end)."""
    return (max(float(imu.t_s[0]) for imu in rec.imus.values()) - clock_offset_s,
            min(float(imu.t_s[-1]) for imu in rec.imus.values()) - clock_offset_s)


def _late_camera(rec: Recording, clock_offset_s: float, hold_end_s: float) -> str | None:
    """A sentence naming a camera that starts after the hold ends (camera clock), or None."""
    imu_start, _ = _imu_span_s(rec, clock_offset_s)
    for name, track in rec.keypoints.items():
        if len(track.t_s) and track.t_s[0] >= hold_end_s and track.t_s[0] > imu_start + 0.5:
            return (f"camera {name} starts {track.t_s[0] - imu_start:.1f} s after the IMUs "
                    f"(at {track.t_s[0]:.2f} s on its clock, with the clock offset "
                    f"{1e3 * clock_offset_s:.0f} ms), after the calibration hold ends at "
                    f"{hold_end_s:.2f} s: the camera must see the hold; check the camera's "
                    f"timestamps or --clock-offset-ms")
    return None


def tpose_hold(rec: Recording, min_duration_s: float = 1.0,
               clock_offset_s: float = 0.0) -> tuple[tuple[float, float], str]:
    """The hold to calibrate on, camera clock, and how it was found ("meta" or "detected").

    With ``meta["event_tpose_end_s"]`` (camera clock) the hold is [start + margin, end -
    margin], start being the first time all streams run; otherwise :func:`detect_tpose_hold`.
    Either way the hold is then checked, not trusted (:func:`check_hold`): it must lie inside
    the recording, every IMU must be still in it, and every camera must see it.
    """
    if not np.isfinite(clock_offset_s):
        raise FgposerError(f"clock offset {clock_offset_s!r} s: expected a finite number "
                           f"(IMU clock minus camera clock)")
    end = rec.meta.get("event_tpose_end_s")
    if end is None:
        window = detect_tpose_hold(rec, min_duration_s, clock_offset_s)
        check_hold(rec, window, clock_offset_s, "detected")
        return window, "detected"
    end = float(end)
    imu_start, imu_end = _imu_span_s(rec, clock_offset_s)
    if not np.isfinite(end) or end > imu_end + TPOSE_MARGIN_S:
        raise FgposerError(
            f"meta['event_tpose_end_s'] = {end}: the calibration hold would end after the IMU "
            f"recording does ({imu_end:.2f} s, camera clock; the take lasts "
            f"{imu_end - imu_start:.2f} s); the take is too short or the value is wrong")
    if end <= imu_start + TPOSE_MARGIN_S:
        raise FgposerError(
            f"meta['event_tpose_end_s'] = {end}: the calibration hold ends at {end:.2f} s, "
            f"before the IMU recording starts ({imu_start:.2f} s, camera clock); the value "
            f"or the clock offset ({1e3 * clock_offset_s:.0f} ms) is wrong")
    lo = _stream_start_s(rec, clock_offset_s) + TPOSE_MARGIN_S
    hi = end - TPOSE_MARGIN_S
    if hi - lo < min_duration_s:
        late = _late_camera(rec, clock_offset_s, end)
        if late is not None:
            raise FgposerError(late)
        raise FgposerError(
            f"meta['event_tpose_end_s'] = {end}: the calibration hold [{lo:.2f}, {hi:.2f}] s "
            f"(from when every stream runs, trimmed by {TPOSE_MARGIN_S} s) is shorter than "
            f"{min_duration_s} s")
    check_hold(rec, (lo, hi), clock_offset_s, "meta['event_tpose_end_s']")
    return (lo, hi), "meta"


# a hold is still where every IMU is (``_still``) in at least this share of its samples: the
# meta's word for where the hold is is not enough (walking mislabelled as a hold is still in
# under a quarter of its samples)
MIN_STILL_FRACTION = 0.8
# a camera sees the hold when it has frames with the subject over this share of it
MIN_CAMERA_COVER = 0.5


def check_hold(rec: Recording, window_s: tuple[float, float], clock_offset_s: float,
               source: str) -> dict:
    """Check a calibration hold (camera clock) against the recording itself: it lies inside
    every IMU stream, every IMU is still in it (``MIN_STILL_FRACTION``), and every camera has
    the subject in it (``MIN_CAMERA_COVER``). FgposerError with one sentence saying what is
    wrong; else {"hold_still_fraction": ..., "hold_camera_cover": {camera: share}}."""
    lo, hi = window_s
    where = f"the calibration hold {lo:.2f}-{hi:.2f} s ({source})"
    imu_start, imu_end = _imu_span_s(rec, clock_offset_s)
    if lo < imu_start - 1e-9 or hi > imu_end + 1e-9:
        raise FgposerError(f"{where} is not inside the IMU recording ({imu_start:.2f}-"
                           f"{imu_end:.2f} s, camera clock)")
    t, still = _all_still(rec)
    inside = (t >= lo + clock_offset_s) & (t <= hi + clock_offset_s)
    fraction = float(still[inside].mean()) if inside.any() else 0.0
    if fraction < MIN_STILL_FRACTION:
        moving = []
        for name, imu in rec.imus.items():
            k = (imu.t_s >= lo + clock_offset_s) & (imu.t_s <= hi + clock_offset_s)
            if k.any() and _still(imu)[k].mean() < MIN_STILL_FRACTION:
                moving.append(name)
        hint = (" (remove meta['event_tpose_end_s'] to let fgposer find the hold itself)"
                if source.startswith("meta") else "")
        raise FgposerError(
            f"{where} is not a still hold: every IMU is still in only {100 * fraction:.0f}% "
            f"of it (needed {100 * MIN_STILL_FRACTION:.0f}%); moving: "
            f"{', '.join(moving) or 'several sensors in turn'}. The subject must stand still "
            f"in the calibration pose{hint}")
    cover = {}
    for name, track in rec.keypoints.items():
        k = (track.t_s >= lo) & (track.t_s <= hi)
        seen = k & (track.conf > 0).any(axis=-1)
        frames = max(1, int(round((hi - lo) * _track_rate(track))))
        cover[name] = min(1.0, float(seen.sum()) / frames)
        if cover[name] < MIN_CAMERA_COVER:
            late = _late_camera(rec, clock_offset_s, hi)
            if late is not None:
                raise FgposerError(late)
            span = (f"its frames cover {track.t_s[0]:.2f}-{track.t_s[-1]:.2f} s"
                    if len(track.t_s) else "it has no frames")
            raise FgposerError(
                f"camera {name} sees the subject in only {100 * cover[name]:.0f}% of {where} "
                f"({span}): the camera must see the hold, for the root pose and the sync")
    return {"hold_still_fraction": fraction, "hold_camera_cover": cover}


def _track_rate(track: KeypointTrack) -> float:
    return 1.0 / sample_period(track.t_s, fallback=1.0 / 30.0)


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
            raise FgposerError(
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
    raise FgposerError(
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
        psi_rad: the subject's heading in the IMU world (``heading.choose_heading``); None:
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
        raise FgposerError(
            f"no camera frame in the calibration hold [{window_s[0]:.3f}, {window_s[1]:.3f}] s; "
            f"the keypoint track covers [{track.t_s[0]:.3f}, {track.t_s[-1]:.3f}] s")
    good = track.conf[frames] > min_conf  # (F, K)
    uv = np.where(good[..., None], track.uv_px[frames], np.nan)
    used = good.mean(axis=0) >= min_fraction
    median = np.full((len(track.names), 2), np.nan)
    if used.any():
        median[used] = np.nanmedian(uv[:, used], axis=0)
    return median, used


def _pose_points(skeleton: Skeleton, layout: str, pose: str, used: np.ndarray) -> np.ndarray:
    """The used keypoints (K, 3) m of ``skeleton`` in ``pose``, root at the origin, heading
    0."""
    segments, offsets = skeleton.keypoints(layout)
    return forward_kinematics(skeleton, np.eye(4), pose_angles(skeleton, pose)
                              ).points_world(segments, offsets)[used]


def _body_basis(skeleton: Skeleton, layout: str, pose: str,
                used: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """The pose's points and the standing root height as functions of the ``BODY_SCALES``:
    p(s) = p1 + sum_k (s_k - 1) P_k and h(s) = h1 + sum_k (s_k - 1) H_k, exactly (every
    offset component a scale touches is multiplied by it alone, the bones' rotations do not
    depend on the lengths, and the lowest sole point stays the same one). Returns p1 (K, 3),
    h1, P (S, K, 3), H (S,)."""
    p1 = _pose_points(skeleton, layout, pose, used)
    h1 = skeleton.standing_root_height()
    P, H = [], []
    for name in BODY_SCALES:
        doubled = skeleton.with_body_scales({name: 2.0})
        P.append(_pose_points(doubled, layout, pose, used) - p1)
        H.append(doubled.standing_root_height() - h1)
    return p1, h1, np.array(P), np.array(H)


def _mixed_loss(n_robust: int, scale: float):
    """A least_squares loss: Cauchy (soft margin ``scale``) on the first ``n_robust``
    residuals (the keypoints), plain squares on the rest (the body's prior)."""
    c2 = scale * scale

    def rho(z: np.ndarray) -> np.ndarray:
        out = np.empty((3, len(z)))
        out[0], out[1], out[2] = z, 1.0, 0.0
        a = z[:n_robust] / c2
        out[0, :n_robust] = c2 * np.log1p(a)
        out[1, :n_robust] = 1.0 / (1.0 + a)
        out[2, :n_robust] = -1.0 / (c2 * (1.0 + a) ** 2)
        return out

    return rho


def initial_root_pose(
    track: KeypointTrack, camera: Camera, skeleton: Skeleton, window_s: tuple[float, float],
    pose: str = "tpose", fit_body: bool = False,
) -> tuple[np.ndarray, dict]:
    """The root pose T_world_pelvis0 (4, 4) of the calibration hold, seen by one camera, and
    (``fit_body``) the body's proportions.

    The subject stands upright with soles on the floor, so T = [Rz(psi0), (x, y, h)] with
    h = ``skeleton.standing_root_height()``. (x, y, psi0) minimise the Cauchy-robust reprojection
    error (scale ``REPROJECTION_SCALE_PX``) of the pose's keypoints against their median
    detections over the hold (:func:`tpose_detections`), from ``N_INITIAL_HEADINGS`` headings
    with xy from the ankle rays cut with the plane z = ankle height; the best fit is kept.

    With ``fit_body`` the ``BODY_SCALES`` (leg, trunk, arm segments, shoulder and hip widths:
    ``Skeleton.with_body_scales``) are then fitted jointly with (x, y, psi0), from the two
    best headings, within ``BODY_SCALE_BOUNDS`` and under a prior that holds each near 1
    (``BODY_SCALE_PRIOR_SD``): the soles on the floor fix the depth, so the body's metric
    size is seen, and h follows the fitted legs. A body whose proportions are not the
    height's (issue 24: limbs 10-25 % off) otherwise fits to 2-3 % of the image height with
    the root 10-35 cm off; fitted, to the detector's noise.

    Args:
        track: the camera's detections (camera clock); camera: its calibration (world frame).
        window_s: the hold, s, camera clock.
        pose: the pose held, "tpose" or "npose" (``poses.POSES``).
        fit_body: fit the body's proportions too.

    Returns:
        T_world_pelvis0 (4, 4), world frame, m; a report: ``heading_deg``,
        ``root_position_m``, ``reprojection_rms_px`` (RMS of the 2D error over the keypoints
        used), ``reprojection_cost`` (the fit's robust cost, prior included),
        ``reprojection_max_px``, ``reprojection_px`` (keypoint name -> its error),
        ``keypoints_used``, ``frames`` and, with ``fit_body``, ``body_scales`` (name ->
        factor on ``skeleton``) and ``body_scales_at_bound`` (the names stopped by a bound).
    """
    uv_obs, used = tpose_detections(track, window_s)
    if used.sum() < MIN_KEYPOINTS:
        raise FgposerError(
            f"initial_root_pose: only {int(used.sum())} keypoints of camera {camera.name!r} are "
            f"detected with conf > {MIN_KEYPOINT_CONF} in {MIN_KEYPOINT_FRACTION:.0%} of the "
            f"hold's frames [{window_s[0]:.2f}, {window_s[1]:.2f}] s; need {MIN_KEYPOINTS}")
    names = LAYOUTS[track.layout].landmarks
    if fit_body:
        p1, h1, P, H = _body_basis(skeleton, track.layout, pose, used)
    else:
        p1, h1 = _pose_points(skeleton, track.layout, pose, used), skeleton.standing_root_height()
        P, H = np.zeros((0, len(p1), 3)), np.zeros(0)
    uv_obs = uv_obs[used]
    n_s = len(H)

    # params: x, y, psi, then the scales: a root at (x, y, h(s)) with heading psi puts the
    # pose's points at Rz(psi) p(s) + (x, y, h(s))
    def body(params: np.ndarray) -> tuple[np.ndarray, float]:
        if len(params) == 3:  # the scales at 1
            return p1, h1
        ds = params[3:] - 1.0
        return p1 + np.tensordot(ds, P, axes=1), h1 + float(ds @ H)

    def points(params: np.ndarray) -> np.ndarray:
        p, h = body(params)
        return p @ rotation_z(params[2]).T + np.array([params[0], params[1], h])

    def residual(params: np.ndarray) -> np.ndarray:
        r = (camera.project(points(params))[0] - uv_obs).ravel()
        if len(params) == 3:
            return r
        prior = BODY_SCALE_PRIOR_PX * np.log(params[3:]) / BODY_SCALE_PRIOR_SD
        return np.concatenate([r, prior])

    def jacobian(params: np.ndarray) -> np.ndarray:
        p = points(params)
        _, _, uv_D_p = camera.project_with_jacobian(p)
        k = len(params)
        p_D_params = np.zeros((len(p), 3, k))
        p_D_params[:, 0, 0] = p_D_params[:, 1, 1] = 1.0
        rel = p - np.array([params[0], params[1], 0.0])
        p_D_params[:, 0, 2], p_D_params[:, 1, 2] = -rel[:, 1], rel[:, 0]  # z x rel
        if k > 3:
            R = rotation_z(params[2])
            p_D_params[:, :, 3:] = np.einsum("ij,skj->kis", R, P)
            p_D_params[:, 2, 3:] += H
        J = (uv_D_p @ p_D_params).reshape(-1, k)
        if k == 3:
            return J
        prior = np.zeros((n_s, k))
        prior[:, 3:] = np.diag(BODY_SCALE_PRIOR_PX / (BODY_SCALE_PRIOR_SD * params[3:]))
        return np.vstack([J, prior])

    xy0 = _xy_from_ankles(camera, uv_obs, p1 + np.array([0.0, 0.0, h1]),
                          [names[i] for i in np.flatnonzero(used)])
    fits = []
    for psi in np.arange(N_INITIAL_HEADINGS) * (2.0 * np.pi / N_INITIAL_HEADINGS):
        start = np.array([*xy0, psi])
        fits.append(least_squares(residual, start, jac=jacobian, loss="cauchy",
                                  f_scale=REPROJECTION_SCALE_PX, x_scale=[1.0, 1.0, 1.0]))
    fits.sort(key=lambda f: f.cost)
    best = fits[0]
    if fit_body:
        # the joint fit from the best heading and the best one well away from it
        starts = [fits[0]] + [f for f in fits[1:] if abs(np.arctan2(
            np.sin(f.x[2] - fits[0].x[2]), np.cos(f.x[2] - fits[0].x[2]))) > np.deg2rad(20)][:1]
        lo, hi = BODY_SCALE_BOUNDS
        joint = []
        for f in starts:
            start = np.concatenate([f.x, np.ones(n_s)])
            joint.append(least_squares(
                residual, start, jac=jacobian, loss=_mixed_loss(2 * len(uv_obs),
                                                               REPROJECTION_SCALE_PX),
                bounds=(np.r_[-np.inf, -np.inf, -np.inf, np.full(n_s, lo)],
                        np.r_[np.inf, np.inf, np.inf, np.full(n_s, hi)]),
                x_scale=np.r_[1.0, 1.0, 1.0, np.full(n_s, 0.1)]))
        best = min(joint, key=lambda f: f.cost)
    x, y, psi = best.x[:3]
    psi = float(np.arctan2(np.sin(psi), np.cos(psi)))
    T = _root_pose(float(x), float(y), psi, body(best.x)[1])
    error_px = np.linalg.norm(residual(best.x)[:2 * len(uv_obs)].reshape(-1, 2), axis=-1)
    kp_names = [track.names[i] for i in np.flatnonzero(used)]
    report = {
        "heading_deg": float(np.rad2deg(psi)),
        "root_position_m": [float(v) for v in T[:3, 3]],
        "reprojection_rms_px": float(np.sqrt(np.mean(error_px**2))),
        "reprojection_cost": float(best.cost),
        "reprojection_max_px": float(error_px.max()),
        "reprojection_px": {n: float(e) for n, e in zip(kp_names, error_px, strict=True)},
        "keypoints_used": int(used.sum()),
        "frames": int(((track.t_s >= window_s[0]) & (track.t_s <= window_s[1])).sum()),
    }
    if fit_body:
        scales = best.x[3:]
        report["body_scales"] = {n: float(s) for n, s in zip(BODY_SCALES, scales, strict=True)}
        report["body_scales_at_bound"] = [
            n for n, s in zip(BODY_SCALES, scales, strict=True)
            if s <= BODY_SCALE_BOUNDS[0] + 1e-3 or s >= BODY_SCALE_BOUNDS[1] - 1e-3]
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


# --------------------------------------------------------------------------- calibrate

# T-pose vs N-pose from the camera: the pose whose fit of the hold's keypoints costs this much
# less than the other's is the one held
MIN_POSE_COST_RATIO = 1.5


def _root_from_camera(rec: Recording, skeleton: Skeleton, camera: str | None,
                      window_s: tuple[float, float], pose: str,
                      fit_body: bool = False) -> tuple[np.ndarray, dict]:
    """T_world_pelvis0 and its report: fitted to the camera's hold keypoints (with
    ``fit_body``, the body's proportions too), or (without a camera) the subject's own hold
    frame, root above the origin, heading 0."""
    if camera is not None:
        T0, report = initial_root_pose(rec.keypoints[camera], rec.cameras[camera], skeleton,
                                       window_s, pose, fit_body=fit_body)
        return T0, report
    T0 = _root_pose(0.0, 0.0, 0.0, skeleton.standing_root_height())
    return T0, {"heading_deg": 0.0, "root_position_m": [float(v) for v in T0[:3, 3]],
                "reprojection_rms_px": None}


def _resolve_pose(rec: Recording, skeleton: Skeleton, pose: str, camera: str | None,
                  window_s: tuple[float, float], reference: str,
                  R_hold: dict[str, np.ndarray], walking_imu_s,
                  fit_body: bool = False) -> tuple[str, dict, list]:
    """The pose held: as given, else told by the camera's fit (each pose's with the body's
    proportions fitted too, with ``fit_body``: a body off its height's proportions must not
    make the wrong pose fit better) or the arms' swing (``poses``). Returns (pose, report,
    warnings)."""
    if pose != "auto":
        if pose not in POSES:
            raise FgposerError(f"calibration pose {pose!r}: expected auto or one of "
                             f"{', '.join(POSES)}")
        return pose, {"pose_source": "given"}, []
    report: dict = {}
    if camera is not None:
        costs = {}
        for candidate in POSES:
            try:
                costs[candidate] = _root_from_camera(rec, skeleton, camera, window_s,
                                                     candidate, fit_body)[1]["reprojection_cost"]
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
                      psi_rad: float, pose: str, fit_body: bool = False):
    """Mountings, heading alignment, root pose and (``fit_body``, with a camera) the body
    fitted to the hold (``initial_root_pose``), for one hold, clock offset and pose.
    Returns (R_world_imuworld, R_bone_sensor, T_world_pelvis0, report, the fitted Skeleton
    or None)."""
    R_hold = mean_orientations(rec, window_s, clock_offset_s)
    R_pb = pelvis_bone_rotations(skeleton, pose)
    R_pelvis_bone = {s: R_pb[skeleton.joint_index(rec.imus[s].segment)] for s in R_hold}
    R_imuworld_pelvis0, R_bone_sensor = calibrate_mountings(R_hold, reference, psi_rad,
                                                            R_pelvis_bone)
    T0, report = _root_from_camera(rec, skeleton, camera, window_s, pose, fit_body)
    body = (skeleton.with_body_scales(report["body_scales"]) if "body_scales" in report
            else None)
    if body is not None:
        report["body_stature_m"] = body.stature()
        report["given_stature_m"] = skeleton.stature()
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
    return R_world_imuworld, R_bone_sensor, T0, report, body


MAX_HOLD_MOTION_DEG = 3.0  # a sensor moving more than this (RMS) during the hold: a warning
MAX_HOLD_MOTION_REFUSE_DEG = 10.0  # ... more than this: no calibration
# the camera's fit of the hold pose (RMS reprojection error over the keypoints used), as a
# share of the image height: a good hold fits to ~1% (10 px in 1080 rows, from the detector's
# noise and the body model's proportions); above DOUBTFUL the root pose or the pose held is
# in doubt, above REFUSE the camera calibration, the detections or the pose are wrong
DOUBTFUL_REPROJECTION_SHARE = 0.025
REFUSE_REPROJECTION_SHARE = 0.06
# the body fitted to the hold (initial_root_pose, fit_body) standing more than this share
# taller or shorter than the skeleton given (the subject's height): doubtful, the height or
# the camera's calibration is wrong (a focal length 20 % off fits a body ~10 % off; the
# simulated BVH figures stand 5-7 % above the height their recordings give)
MAX_STATURE_CHANGE = 0.10


def _hold_quality(rec: Recording, report: dict, camera: str | None) -> dict:
    """The calibration's quality figure from the hold: how still each sensor was
    (``hold_motion_deg``) and how well the camera's keypoints fit the pose held
    (``reprojection_rms_px``). FgposerError when it is bad; ``verdict`` "good" or a sentence
    saying what is doubtful."""
    motion = {s: v["hold_motion_deg"] for s, v in report["sensors"].items()}
    worst = max(motion, key=motion.get)
    if motion[worst] > MAX_HOLD_MOTION_REFUSE_DEG:
        raise FgposerError(
            f"calibration refused: sensor {worst} turned {motion[worst]:.1f} deg RMS during "
            f"the hold (at most {MAX_HOLD_MOTION_REFUSE_DEG:g} deg): the subject was not "
            f"standing still")
    out = {"hold_motion_deg_max": motion[worst], "reprojection_rms_px": None,
           "reprojection_share": None, "verdict": "good"}
    rms = report.get("reprojection_rms_px")
    doubts = []
    if camera is not None and report.get("body_stature_m") is not None:
        fitted, given = report["body_stature_m"], report["given_stature_m"]
        out["body_stature_ratio"] = fitted / given
        if abs(fitted / given - 1.0) > MAX_STATURE_CHANGE:
            doubts.append(
                f"the body fitted to camera {camera}'s view of the hold stands {fitted:.2f} m, "
                f"{fitted / given:.2f} times the subject's {given:.2f} m: the height given or "
                f"the camera's calibration (its focal length) is wrong")
    if camera is not None and rms is not None:
        height = rec.cameras[camera].height_px
        share = float(rms) / height
        out.update(reprojection_rms_px=float(rms), reprojection_share=share)
        if share > REFUSE_REPROJECTION_SHARE:
            raise FgposerError(
                f"calibration refused: camera {camera}'s keypoints fit the hold pose only to "
                f"{rms:.0f} px RMS ({100 * share:.1f}% of the image height; a good hold fits "
                f"to about 1%): the camera calibration, the detections or the pose held "
                f"(--pose) is wrong")
        if share > DOUBTFUL_REPROJECTION_SHARE:
            doubts.append(f"camera {camera}'s keypoints fit the hold pose to {rms:.0f} px "
                          f"RMS ({100 * share:.1f}% of the image height, a good hold ~1%); "
                          f"{_likely_reason(report)}")
    if doubts:
        out["verdict"] = "; and ".join(doubts)
    return out


# keypoints whose error names the likely reason of a doubtful hold fit
_ARM_KEYPOINTS = ("elbow", "wrist")
_LEG_KEYPOINTS = ("knee", "ankle", "heel", "toe")


def _likely_reason(report: dict) -> str:
    """A doubtful hold fit's likely reason, from where its error is: the arms (not in the
    pose held), the legs (feet off the floor, or the camera's floor), a body beyond the
    fit's bounds, or everywhere (the camera calibration or the detections)."""
    errors = report.get("reprojection_px") or {}
    worst = sorted(errors, key=errors.get, reverse=True)[:3]
    named = ", ".join(f"{n} {errors[n]:.0f} px" for n in worst)
    total = sum(e * e for e in errors.values()) or 1.0
    share = {kind: sum(e * e for n, e in errors.items() if any(k in n.lower() for k in parts))
             / total for kind, parts in (("arms", _ARM_KEYPOINTS), ("legs", _LEG_KEYPOINTS))}
    if share["arms"] > 0.6:
        return (f"the error is in the arms ({named}): were they held as in the pose "
                f"assumed (--pose tpose or npose)?")
    if share["legs"] > 0.6:
        return (f"the error is in the legs ({named}): the feet off the floor, or the "
                f"camera's floor (its extrinsics) off")
    bound = report.get("body_scales_at_bound") or []
    if bound:
        scales = report.get("body_scales", {})
        return (f"the body's proportions reach the fit's bounds ("
                f"{', '.join(f'{n} {scales.get(n, 1.0):.2f}' for n in bound)} of the "
                f"height's, bounds {BODY_SCALE_BOUNDS[0]:g}-{BODY_SCALE_BOUNDS[1]:g}): check "
                f"the subject's height; worst keypoints {named}")
    if "body_scales" not in report:
        return (f"worst keypoints {named}; the body's proportions were not fitted (a "
                f"skeleton given as it is): are they the subject's?")
    return f"the error is spread ({named}): check the camera calibration and the detections"


def _provisional_psi(reference: str, R_hold: dict[str, np.ndarray], axis_spec: str | None,
                     walk: gait.WalkingHeading | None) -> float:
    """psi from the sources other than the camera, for the first pass over the hold (the
    root pose and body fit do not depend on it); the reference's yaw when none is usable."""
    try:
        return choose_heading(reference, R_hold[reference], axis_spec, walk).psi_rad
    except FgposerError:
        return float(yaw_of(R_hold[reference]))


def _choose_heading(rec: Recording, skeleton: Skeleton, camera: str | None,
                    window_s: tuple[float, float], clock_offset_s: float, reference: str,
                    pose: str, axis_spec: str | None, walk: gait.WalkingHeading | None,
                    T0: np.ndarray) -> HeadingChoice:
    """psi from every source at hand (``heading.choose_heading``), the camera's heading
    (``camera_heading``) scored on the hold's root pose T0 (4, 4) and body ``skeleton``:
    R_world_imuworld = Rz(yaw(T0) - psi), so psi = yaw(T0) - Y."""
    R_hold = mean_orientations(rec, window_s, clock_offset_s)
    camera_psi, camera_report = None, None
    if camera is not None:
        found = camera_heading(rec.imus, rec.keypoints[camera], rec.cameras[camera], skeleton,
                               T0, pose_angles(skeleton, pose), R_hold, window_s,
                               clock_offset_s)
        if found is not None:
            camera_psi = float(yaw_of(T0[:3, :3])) - found.yaw_rad
            camera_report = found.report()
    return choose_heading(reference, R_hold[reference], axis_spec, walk, camera_psi,
                          camera_report)


def calibrate(
    rec: Recording,
    skeleton: Skeleton,
    layout_reference: str | None = "pelvis",
    camera: str | None = None,
    clock_offset_s: float | None = None,
    min_hold_s: float = 1.0,
    pose: str | None = None,
    heading_axis: str | None = None,
    fit_body: bool = True,
    heading_from_camera: bool = True,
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
            ``meta["reference_heading_axis"]``); a clear heading from the camera overrules
            it, walking and the layout's convention come after it
            (``fgposer.estimator.heading``).
        fit_body: with a camera, fit the body's proportions to the hold on top of
            ``skeleton``'s (``initial_root_pose``); the result carries that body
            (``Calibration.skeleton``), with which the root pose and the clock offset are
            found. False: ``skeleton`` is taken as it is (a body measured or known).
        heading_from_camera: with a camera, score the IMU world's heading by the motion it
            sees after the hold (``camera_heading``), which decides when it is clear
            (``heading.choose_heading``); False: the other sources only.
    """
    if not rec.imus:
        raise FgposerError(f"calibrate: recording {rec.name!r} has no IMU streams; the "
                         f"calibration needs them")
    _check_reference(layout_reference, rec.imus)
    if camera is not None and camera not in rec.keypoints:
        raise FgposerError(f"calibrate: no keypoint track for camera {camera!r}; tracks: "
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
    heading_axis = None if heading_axis is None else str(heading_axis)
    if heading_axis is not None:
        axis_heading(R_hold[layout_reference], heading_axis)  # near vertical: refused here
    walk = gait.walking_heading(rec.imus, layout_reference, R_hold[layout_reference],
                                window[1] + offset0, R_hold)
    walking = None if walk is None else walk.window_s
    pose, pose_report, pose_warnings = _resolve_pose(rec, skeleton, pose, camera, window,
                                                     layout_reference, R_hold, walking,
                                                     fit_body)
    # the root pose and body first (they do not depend on the heading), then the heading
    # with the camera's view of the motion, then the mountings
    psi = _provisional_psi(layout_reference, R_hold, heading_axis, walk)
    R_wi, R_bs, T0, report, body = _hold_calibration(rec, skeleton, window, offset0,
                                                     layout_reference, camera, psi, pose,
                                                     fit_body)
    scorer = camera if heading_from_camera else None
    heading = _choose_heading(rec, body or skeleton, scorer, window, offset0, layout_reference,
                              pose, heading_axis, walk, T0)
    if heading.psi_rad != psi:
        psi = heading.psi_rad
        R_wi, R_bs, T0, report, body = _hold_calibration(rec, skeleton, window, offset0,
                                                         layout_reference, camera, psi, pose,
                                                         fit_body)
    if clock_offset_s is not None:
        offset_s = offset0
        sync = {"sync_method": explicit, "clock_offset_ms": 1e3 * offset_s}
    else:
        offset_s, sync = estimate_clock_offset(rec, body or skeleton, R_wi, R_bs, T0, window,
                                               camera)
        if offset_s != offset0:
            # redo the hold with the offset found: a detected hold is fixed on the IMU clock,
            # one from meta on the camera clock
            if source == "detected":
                window = (window[0] + offset0 - offset_s, window[1] + offset0 - offset_s)
            else:
                window = tpose_hold(rec, min_hold_s, offset_s)[0]
            R_wi, R_bs, T0, report, body = _hold_calibration(
                rec, skeleton, window, offset_s, layout_reference, camera, psi, pose, fit_body)
            # the camera's heading again, the IMUs now on the camera's clock
            heading = _choose_heading(rec, body or skeleton, scorer, window, offset_s,
                                      layout_reference, pose, heading_axis, walk, T0)
            if heading.psi_rad != psi:
                psi = heading.psi_rad
                R_wi, R_bs, T0, report, body = _hold_calibration(
                    rec, skeleton, window, offset_s, layout_reference, camera, psi, pose,
                    fit_body)
    warnings = heading.warnings + pose_warnings
    if camera is None:
        warnings.append("no camera keypoints: the world frame is the subject's hold frame (x "
                        "forward, root above the origin), not a camera's")
    quality = check_hold(rec, window, offset_s, "meta['event_tpose_end_s']"
                         if source == "meta" else source)
    quality.update(_hold_quality(rec, report, camera))
    moved = [s for s, v in report["sensors"].items() if v["hold_motion_deg"] > MAX_HOLD_MOTION_DEG]
    if moved:
        warnings.append(f"the subject was not quite still in the hold: {', '.join(moved)} "
                        f"turned more than {MAX_HOLD_MOTION_DEG:g} deg (RMS)")
    if quality["verdict"] != "good":
        warnings.append(f"doubtful calibration: {quality['verdict']}")
    report["quality"] = quality
    warnings += sync.pop("warnings", [])
    report.update(sync)
    report.update(heading.report)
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
        pose=pose, report=report, skeleton=body)
