"""One frame's factors: what the method switches on, built from the frame's measurements and
what the previous estimate says (biweights, the lower foot, the contact points)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import LAYOUTS, Pose, Skeleton
from fgposer.camera import Camera
from fgposer.estimator.measurements import Measurements
from fgposer.estimator.methods import MethodConfig
from fgposer.factors.anchor import anchor_factor
from fgposer.factors.contact import contact_confidence, contact_factor, lower_foot
from fgposer.factors.floor import floor_factor
from fgposer.factors.frame import FrameCache
from fgposer.factors.imu_acceleration import imu_acceleration_factor
from fgposer.factors.imu_orientation import orientation_factor
from fgposer.factors.joint_limits import rom_factor
from fgposer.factors.keypoints import adaptive_biweight, keypoint_factor
from fgposer.factors.smoothness import smoothness_factor
from fgposer.factors.stationary_contact import stationary_contact_factor

TERMS = ("orientation", "rom", "keypoints", "contact", "smoothness", "imu_acceleration",
         "stationary_contact", "floor", "anchor")
CONTACT_HEIGHT_M = 0.03  # a still foot is down if its lowest sole point is this close to
# the lower foot's
# sensors whose acceleration enters the window: on the trunk the assumed mid-bone position is
# close to the sensor's; on a limb a few cm off the axis adds omega^2 r + alpha x r, several
# m/s^2 in a swing
TRUNK_SEGMENTS = ("pelvis", "spine1", "spine2", "spine3")

# frame flags (bits)
NO_KEYPOINTS = 1  # no usable detection in any camera
SENSOR_MISSING = 2  # an IMU had no sample for this frame
NO_CONTACT = 4  # neither foot is down (both feet off the ground, or no foot sensors)
RESTARTED = 8  # the divergence guard restarted the estimator at this frame
REACQUIRED = 16  # the biweight rejected most detections, so they were all taken back
FLAG_NAMES = {NO_KEYPOINTS: "no_keypoints", SENSOR_MISSING: "sensor_missing",
              NO_CONTACT: "no_contact", RESTARTED: "restarted", REACQUIRED: "reacquired"}
REACQUIRE_FRACTION = 0.3  # take the detections back when fewer than this pass the biweight


@dataclass(frozen=True, eq=False)
class Previous:
    """What the last estimate (frame f-1) tells frame f."""

    pose: Pose
    uv_px: dict[str, np.ndarray]  # camera -> (K, 2) the layout's points projected
    lowest_z: dict[str, float]  # side -> lowest sole point height, m
    lowest_point: dict[str, tuple[int, np.ndarray, np.ndarray]]  # side -> (segment,
    # offset (3,), world position (3,)) of the foot's lowest sole point


def previous_from_pose(pose: Pose, cameras: dict[str, Camera],
                       layouts: dict[str, str]) -> Previous:
    skel = pose.skeleton
    uv = {}
    for name, layout in layouts.items():
        uv[name], _ = cameras[name].project(pose.points_world(*skel.keypoints(layout)))
    lowest_z, lowest_point = {}, {}
    for side in ("l", "r"):
        segments, offsets = skel.sole_points(side)
        p = pose.points_world(segments, offsets)
        k = int(np.argmin(p[:, 2]))
        lowest_z[side] = float(p[k, 2])
        lowest_point[side] = (int(segments[k]), offsets[k], p[k])
    return Previous(pose, uv, lowest_z, lowest_point)


# without an accelerometer (an orientation-only stream) the gate reads the foot's rate of
# turn instead: a planted foot barely turns, a swinging one turns at 5-10 rad/s
BETA_RATE_RAD_S = 2.0  # c_g = min(1, BETA_RATE / |w|), the analogue of beta_G / |a|
STILL_ACC_M_S2 = 3.0  # a foot counts as still below this gravity-free acceleration ...
STILL_RATE_RAD_S = 1.5  # ... and below this rate of turn (both fall off linearly to 0)


def _foot_rate(meas: Measurements, f: int, i: int, dt_s: float) -> float:
    """The foot IMU's rate of turn (rad/s) from frame f-1 to f; NaN where unknown."""
    if f == 0:
        return float("nan")
    R0, R1 = meas.R_world_bone[f - 1, i], meas.R_world_bone[f, i]
    if not (np.isfinite(R0).all() and np.isfinite(R1).all()):
        return float("nan")
    cos = np.clip(0.5 * (np.trace(R0.T @ R1) - 1.0), -1.0, 1.0)
    return float(np.arccos(cos) / dt_s)


def foot_confidence(meas: Measurements, f: int, method: MethodConfig,
                    dt_s: float) -> dict[str, float]:
    """c_g per foot from its IMU's gravity-free acceleration, or its rate of turn when the
    IMU has no accelerometer (1 if the foot has no IMU, 0 where its IMU has no sample)."""
    w = method.weights.contact
    out = {}
    for side in ("l", "r"):
        i = meas.foot_sensor(side)
        if i is None:
            out[side] = 1.0
            continue
        acc = meas.acc_world[f, i]
        if np.isfinite(acc).all():
            out[side] = float(contact_confidence(acc, w.beta_g_m_s2, w.epsilon_m_s2))
            continue
        rate = _foot_rate(meas, f, i, dt_s) if not meas.has_acc[i] else float("nan")
        out[side] = float(min(1.0, BETA_RATE_RAD_S / (rate + 1e-6))) if np.isfinite(rate) \
            else 0.0
    return out


def foot_stillness(meas: Measurements, f: int, dt_s: float) -> dict[str, float]:
    """How still each foot is in [0, 1], from its IMU's free acceleration and rate of turn
    (the rate alone for an IMU without accelerometer; 0 without a foot IMU: then no foot is
    assumed planted)."""
    out = {}
    for side in ("l", "r"):
        i = meas.foot_sensor(side)
        if i is None or meas.segment_names[i] != f"{side}_ankle":
            out[side] = 0.0
            continue
        rate = _foot_rate(meas, f, i, dt_s)
        acc = meas.acc_world[f, i]
        if not np.isfinite(rate) or (meas.has_acc[i] and not np.isfinite(acc).all()):
            out[side] = 0.0
            continue
        still_acc = max(0.0, 1.0 - np.linalg.norm(acc) / STILL_ACC_M_S2) if meas.has_acc[i] \
            else 1.0
        out[side] = float(still_acc * max(0.0, 1.0 - rate / STILL_RATE_RAD_S))
    return out


def frame_factors(cache: FrameCache, f: int, meas: Measurements, method: MethodConfig,
                  cameras: dict[str, Camera], prev: Previous, window_start: int,
                  dt_s: float, diagnostics: dict | None = None) -> tuple[dict[str, list], int]:
    """The factors of frame f by term, and the frame's flags.

    ``diagnostics``, when given, receives what the timeline shows of the frame: each
    camera's biweights (K,), the contact confidence c_g and the lower-foot switch per foot.

    ``window_start``: the oldest frame whose variables exist (temporal terms reach back to
    f-2 only when that frame is there).
    """
    skel: Skeleton = cache.skeleton
    W = method.weights
    out: dict[str, list] = {term: [] for term in TERMS}
    flags = 0

    def add(term: str, factor) -> None:
        if factor is not None:
            out[term].append(factor)

    R_meas = meas.R_world_bone[f]
    if not np.isfinite(R_meas).all():
        flags |= SENSOR_MISSING
    add("orientation", orientation_factor(cache, f, meas.imu_segments, R_meas, W.orientation))
    add("rom", rom_factor(f, skel.rom_rad, W.rom))

    confidence = foot_confidence(meas, f, method, dt_s)
    lower = lower_foot(prev.lowest_z)
    if diagnostics is not None:
        diagnostics["contact_confidence"] = np.array([confidence["l"], confidence["r"]])
        diagnostics["lower_foot"] = np.array([lower["l"], lower["r"]])
    usable_keypoints = 0
    for name, (uv_all, conf_all) in meas.keypoints.items():
        layout = LAYOUTS[meas.layout[name]]
        uv, conf = uv_all[f], conf_all[f]
        kappa = 2.0 * np.asarray(layout.oks_sigma)
        w = adaptive_biweight(uv, prev.uv_px[name], kappa, W.keypoints.biweight_s_px,
                              W.keypoints.biweight_beta) if W.keypoints.adaptive \
            else np.ones(layout.n)
        detected = conf >= W.keypoints.min_conf
        if W.keypoints.adaptive and detected.sum() >= 4 \
                and (w[detected] > 0).mean() < REACQUIRE_FRACTION:
            # The biweight (Eq. 7) rejects detections far from the last estimate's
            # projection. When it rejects most of them the estimate, not the detector, has
            # gone astray, and rejecting them all would keep it astray for good: take the
            # detections back (w = 1, the Cauchy loss still bounds outliers).
            w = np.ones(layout.n)
            flags |= REACQUIRED
        if diagnostics is not None:
            diagnostics[f"biweight/{name}"] = w
        kp = keypoint_factor(cache, f, cameras[name], layout.name, uv, conf, w, W.keypoints)
        if kp is not None:
            usable_keypoints += 1
            add("keypoints", kp)
        feet = {}
        for side in ("l", "r"):
            k = layout.landmarks.index(f"{side}_ankle")
            if conf[k] < W.keypoints.min_conf or not np.isfinite(uv[k]).all():
                continue
            origin, direction = cameras[name].pixel_to_ray(uv[k][None])
            weight = confidence[side] * w[k] * lower[side]
            feet[side] = (direction[0], weight)
        if feet:
            add("contact", contact_factor(cache, f, origin, feet, W.contact))
    if usable_keypoints == 0 and W.keypoints.enabled and meas.keypoints:
        flags |= NO_KEYPOINTS

    # the feet that are down: still (their IMU barely accelerates or turns) and (nearly)
    # the lower one
    lowest = min(prev.lowest_z.values())
    still = foot_stillness(meas, f, dt_s)
    down = {side: still[side] for side in ("l", "r")
            if still[side] > 0.0 and prev.lowest_z[side] < lowest + CONTACT_HEIGHT_M}
    if not down:
        flags |= NO_CONTACT
    if down:
        segs = np.array([prev.lowest_point[s][0] for s in down])
        offs = np.array([prev.lowest_point[s][1] for s in down])
        conf_down = np.array(list(down.values()))
        if method.temporal:
            add("floor", floor_factor(cache, f, segs, offs, conf_down, W.floor))
            if f - 1 >= window_start:
                add("stationary_contact", stationary_contact_factor(
                    cache, f, segs, offs, conf_down, W.stationary_contact))
    if W.anchor.enabled:
        # the reference method [3]: the lower foot carries the body, held where it was,
        # weighted by the paper's contact confidence c_g
        side = "l" if lower["l"] else "r"
        segment, offset, p_world = prev.lowest_point[side]
        add("anchor", anchor_factor(cache, f, np.array([segment]), offset[None],
                                    (p_world * [1.0, 1.0, 0.0])[None],
                                    np.array([confidence[side]]), W.anchor))
    # three-frame terms need frame f-2 still in the window (a lag of 2 or more)
    if method.temporal and f - 2 >= window_start and method.lag >= 2:
        add("smoothness", smoothness_factor(f - 1, skel.n_dof, dt_s, W.smoothness))
        use = np.ones(len(meas.imu_segments), dtype=bool)
        if W.imu_acceleration.trunk_only:
            use = np.array([name in TRUNK_SEGMENTS for name in meas.segment_names], dtype=bool)
        if use.any():
            add("imu_acceleration", imu_acceleration_factor(
                cache, f - 1, meas.imu_segments[use], meas.imu_offsets[use],
                meas.acc_world[f - 1][use], dt_s, W.imu_acceleration))
    return out, flags
