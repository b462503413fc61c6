"""Clock synchronisation from the foot stamp: the IMU clock minus the camera clock.

The offset (IMU time = camera time + offset) comes from the foot stamp after the calibration
hold: the foot IMU's acceleration spike finds it (:func:`find_stamp`), and the stamping leg's
keypoints, predicted from the leg's IMU orientations through the skeleton, are matched to the
detections over a range of lags (:func:`leg_reprojection_offset`); the foot's accelerations,
camera vs IMU (:func:`stamp_correlation`), cross-check it and stand in when the leg fails
(:func:`estimate_clock_offset`). Without a stamp the offset falls back to 0, i.e. the two
clocks as the recording put them; nothing in a take without a stamp pins it down better than
that.

Used by ``fgposer.estimator.calibration``, which needs the hold's mountings, heading
alignment and root pose first (roughly: a few degrees or centimetres off change the offset
little). Everything here is plain numpy / scipy, vectorised over samples and sensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter

from fgposer.body import LAYOUTS, Skeleton
from fgposer.constants import GRAVITY_M_S2
from fgposer.geometry import quat_wxyz_to_matrix
from fgposer.recording import ImuStream, KeypointTrack, Recording
from fgposer.timing import sample_period

# Cauchy scale: residuals beyond ~10 px weigh less and less (the leg reprojection here and
# the calibration's root-pose fit)
REPROJECTION_SCALE_PX = 10.0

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


def _free_acc_world(imu: ImuStream, R_world_imuworld: np.ndarray) -> np.ndarray:
    """(N, 3) m/s², the sensor's acceleration in the world: R_world_sensor f + g."""
    R_world_sensor = R_world_imuworld @ quat_wxyz_to_matrix(imu.quat_wxyz)
    return np.einsum("nij,nj->ni", R_world_sensor, imu.acc_m_s2) - [0.0, 0.0, GRAVITY_M_S2]


def smoothed_free_acc(imu: ImuStream, R_world_imuworld: np.ndarray) -> np.ndarray:
    """(N, 3) m/s², the sensor's world acceleration (``_free_acc_world``), smoothed by a
    Gaussian of ``SYNC_SMOOTH_S`` (1 sigma)."""
    return gaussian_filter1d(_free_acc_world(imu, R_world_imuworld),
                             SYNC_SMOOTH_S / sample_period(imu.t_s, fallback=math.nan), axis=0,
                             mode="nearest")


def keypoint_image_motion(track: KeypointTrack, frames: np.ndarray, k: int,
                          dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint ``k``'s smoothed pixels (T, 2) and image acceleration (T, 2) px/s² on
    ``frames`` (bool over the track): gaps interpolated, a ``SYNC_MEDIAN_FRAMES`` median
    filter against outliers, a Gaussian of ``SYNC_SMOOTH_S`` (and its second derivative)."""
    uv = median_filter(_filled_track(track, frames, [k])[:, 0], size=(SYNC_MEDIAN_FRAMES, 1),
                       mode="nearest")
    sigma = SYNC_SMOOTH_S / dt
    return (gaussian_filter1d(uv, sigma, axis=0, mode="nearest"),
            gaussian_filter1d(uv, sigma, axis=0, order=2, mode="nearest") / dt**2)


def world_to_image_acc(cam, uv_px: np.ndarray) -> np.ndarray:
    """(T, 2, 3): world accelerations to image accelerations at the pixels ``uv_px`` (T, 2),
    px/s² per (m/s² / m of depth). For normalised image coordinates (x, y) and camera-frame
    acceleration a_c, the image acceleration is about (fx (a_cx - x a_cz), fy (a_cy - y a_cz))
    / depth; the common 1 / depth drops out of a normalised correlation."""
    P = np.zeros((len(uv_px), 2, 3))
    P[:, 0, 0] = P[:, 1, 1] = 1.0
    P[:, :, 2] = -cam.undistort_normalised(uv_px)
    return np.array([cam.fx, cam.fy])[:, None] * (P @ cam.R_cam_world)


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
            acc = smoothed_free_acc(imu, R_world_imuworld)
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
    dt = sample_period(t, fallback=math.nan)
    uv_smooth, acc_px = keypoint_image_motion(track, pad, k, dt)
    inner = window[pad]
    tw = t[pad][inner]
    uv_smooth, acc_px = uv_smooth[inner], acc_px[inner]
    P = world_to_image_acc(cam, uv_smooth)  # (T, 2, 3)
    imu = rec.imus[stamp.sensor]
    acc = smoothed_free_acc(imu, R_world_imuworld)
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
