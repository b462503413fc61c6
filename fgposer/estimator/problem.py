"""One frame's factors: what the method switches on, built from the frame's measurements and
what the previous estimate says (biweights, the lower foot, the contact points)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from fgposer.body import LAYOUTS, Pose
from fgposer.camera import Camera
from fgposer.estimator.measurements import Measurements
from fgposer.estimator.methods import MethodConfig
from fgposer.factors import registry
from fgposer.factors.contact import contact_confidence, lower_foot
from fgposer.factors.frame import FrameCache
from fgposer.factors.keypoints import adaptive_biweight
from fgposer.factors.term import FrameContext, Previous
from fgposer.flags import FLAG_NAMES, Flag
from fgposer.geometry import angle_between, log_so3
from fgposer.imu import sensor_position

CONTACT_HEIGHT_M = 0.03  # a still foot is down if its lowest sole point is this close to
# the lower foot's
REACQUIRE_FRACTION = 0.3  # take the detections back when fewer than this pass the biweight

# the flags by their old module-level names
NO_KEYPOINTS, SENSOR_MISSING, NO_CONTACT = Flag.NO_KEYPOINTS, Flag.SENSOR_MISSING, Flag.NO_CONTACT
RESTARTED, REACQUIRED = Flag.RESTARTED, Flag.REACQUIRED
__all__ = ["FLAG_NAMES", "Flag", "Previous", "frame_factors", "previous_from_pose"]


def previous_from_pose(pose: Pose, cameras: dict[str, Camera],
                       layouts: dict[str, str], q: np.ndarray | None = None) -> Previous:
    skel = pose.skeleton
    uv = {}
    for name, layout in layouts.items():
        uv[name], _ = cameras[name].project(pose.points_world(*skel.keypoints(layout)))
    lowest_z, lowest_point = {}, {}
    for side in ("l", "r"):
        segments, offsets = skel.sole_points(side)
        k, low = pose.lowest_sole_point(side)
        k = int(k)
        lowest_z[side] = float(low[2])
        lowest_point[side] = (int(segments[k]), offsets[k], low)
    return Previous(pose, uv, lowest_z, lowest_point, q)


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
    return float(angle_between(R0, R1) / dt_s)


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


SHANK_STILL_RATE_RAD_S = 4.0  # a shank turns about a planted ankle (1-3 rad/s in stance),
# a swinging one at 5-10 rad/s: the rate falls off to 0 here
SHANK_STILL_FRAMES = 5  # the ankle's acceleration stays low over this many frames ...
SHANK_STILL_ACC_M_S2 = 2.0  # ... below this (falling off linearly to 0). Tuned on bvh-train/
# with sparse6 (seed 1, 8 clips): against 3 m/s^2 over 3 frames and 5 rad/s, contact precision
# 0.84-1.00 -> 0.89-1.00 and the window's mean 18.0 -> 15.7 cm (before any shank contact 16.9)


def ankle_accelerations(meas: Measurements, f: int, i: int, r_bone: np.ndarray,
                        dt_s: float, n: int) -> np.ndarray:
    """|a| (n,) m/s^2 of the ankle in frames f-n+1..f, from the shank IMU i's gravity-free
    acceleration moved along the shank by ``r_bone`` (3,) m, bone frame, sensor to ankle:
    a + alpha x r + w x (w x r), w and alpha from the orientations of each frame and the two
    before it. NaN where unknown (a missing sample, or before the take's third frame)."""
    first = f - n + 1
    if first < 2:
        return np.full(n, np.nan)
    R = meas.R_world_bone[first - 2:f + 1, i]  # (n + 2, 3, 3)
    w = log_so3(R[1:] @ np.swapaxes(R[:-1], -1, -2)) / dt_s  # (n + 1, 3) world frame
    alpha = np.diff(w, axis=0) / dt_s
    w = w[1:]
    r = R[2:] @ r_bone
    a = meas.acc_world[first:f + 1, i] + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
    return np.linalg.norm(a, axis=-1)


def foot_stillness(meas: Measurements, f: int, dt_s: float,
                   shank_to_ankle: dict[str, np.ndarray] | None = None) -> dict[str, float]:
    """How still each foot is in [0, 1].

    A foot IMU: from its free acceleration and rate of turn (the rate alone for an IMU
    without accelerometer). A shank IMU (no foot IMU; ``shank_to_ankle``: side -> the sensor
    to the ankle (3,) m, shank frame): from the ankle's acceleration, the shank's moved to
    the ankle, over the last ``SHANK_STILL_FRAMES`` frames, and the shank's rate of turn.
    0 without either: then no foot is assumed planted."""
    out = {}
    for side in ("l", "r"):
        i = meas.foot_sensor(side)
        out[side] = 0.0
        if i is None:
            continue
        rate = _foot_rate(meas, f, i, dt_s)
        if meas.segment_names[i] == f"{side}_knee":
            if shank_to_ankle is None or side not in shank_to_ankle or \
                    not meas.has_acc[i] or not np.isfinite(rate):
                continue
            acc = ankle_accelerations(meas, f, i, shank_to_ankle[side], dt_s,
                                      SHANK_STILL_FRAMES).max()  # NaN if any is unknown
            if np.isfinite(acc):
                out[side] = float(max(0.0, 1.0 - acc / SHANK_STILL_ACC_M_S2)
                                  * max(0.0, 1.0 - rate / SHANK_STILL_RATE_RAD_S))
            continue
        if meas.segment_names[i] != f"{side}_ankle":
            continue
        acc = meas.acc_world[f, i]
        if not np.isfinite(rate) or (meas.has_acc[i] and not np.isfinite(acc).all()):
            continue
        still_acc = max(0.0, 1.0 - np.linalg.norm(acc) / STILL_ACC_M_S2) if meas.has_acc[i] \
            else 1.0
        out[side] = float(still_acc * max(0.0, 1.0 - rate / STILL_RATE_RAD_S))
    return out


@lru_cache(maxsize=8)  # per skeleton (hashed by identity), asked for every frame
def shank_to_ankle(skeleton) -> dict[str, np.ndarray]:
    """side -> the nominal shank sensor's place to the ankle (3,) m, shank frame
    (:func:`fgposer.imu.sensor_position`)."""
    out = {}
    for side in ("l", "r"):
        ankle = skeleton.joint_index(f"{side}_ankle")
        out[side] = skeleton.offsets[ankle] - sensor_position(skeleton, f"{side}_knee")
    return out


def _biweights(ctx: FrameContext) -> None:
    """Each camera's adaptive biweights (Eq. 7) against frame f-1's projection."""
    W = ctx.weights.keypoints
    for name, (uv_all, conf_all) in ctx.meas.keypoints.items():
        layout = LAYOUTS[ctx.meas.layout[name]]
        uv, conf = uv_all[ctx.f], conf_all[ctx.f]
        kappa = 2.0 * np.asarray(layout.oks_sigma)
        w = adaptive_biweight(uv, ctx.prev.uv_px[name], kappa, W.biweight_s_px,
                              W.biweight_beta) if W.adaptive else np.ones(layout.n)
        detected = conf >= W.min_conf
        if W.adaptive and detected.sum() >= 4 and (w[detected] > 0).mean() < REACQUIRE_FRACTION:
            # The biweight (Eq. 7) rejects detections far from the last estimate's
            # projection. When it rejects most of them the estimate, not the detector, has
            # gone astray, and rejecting them all would keep it astray for good: take the
            # detections back (w = 1, the Cauchy loss still bounds outliers).
            w = np.ones(layout.n)
            ctx.flags |= Flag.REACQUIRED
        ctx.biweights[name] = w


def frame_context(cache: FrameCache, f: int, meas: Measurements, method: MethodConfig,
                  cameras: dict[str, Camera], prev: Previous, window_start: int,
                  dt_s: float, diagnostics: dict | None = None) -> FrameContext:
    """Frame f's context, with what several terms share: the feet's contact confidence and
    the lower foot, the biweights, and the feet that are down (still, their IMU barely
    accelerating or turning, and nearly the lower one)."""
    ctx = FrameContext(f, cache, meas, method, cameras, prev, window_start, dt_s,
                       diagnostics=diagnostics)
    ctx.contact_confidence = foot_confidence(meas, f, method, dt_s)
    ctx.lower_foot = lower_foot(prev.lowest_z)
    _biweights(ctx)
    lowest = min(prev.lowest_z.values())
    still = foot_stillness(meas, f, dt_s, shank_to_ankle(cache.skeleton))
    ctx.feet_down = {side: still[side] for side in ("l", "r")
                     if still[side] > 0.0 and prev.lowest_z[side] < lowest + CONTACT_HEIGHT_M}
    if not ctx.feet_down:
        ctx.flags |= Flag.NO_CONTACT
    if diagnostics is not None:
        conf, lower = ctx.contact_confidence, ctx.lower_foot
        diagnostics["contact_confidence"] = np.array([conf["l"], conf["r"]])
        diagnostics["lower_foot"] = np.array([lower["l"], lower["r"]])
        # the feet the window's contact terms hold still on the floor
        diagnostics["feet_down"] = np.array([side in ctx.feet_down for side in ("l", "r")],
                                            dtype=float)
        for name, w in ctx.biweights.items():
            diagnostics[f"biweight/{name}"] = w
    return ctx


def frame_factors(cache: FrameCache, f: int, meas: Measurements, method: MethodConfig,
                  cameras: dict[str, Camera], prev: Previous, window_start: int,
                  dt_s: float, diagnostics: dict | None = None) -> tuple[dict[str, list], int]:
    """The factors of frame f by term (``fgposer.factors.registry`` order), and the frame's
    flags.

    ``diagnostics``, when given, receives what the timeline shows of the frame: each
    camera's biweights (K,), the contact confidence c_g and the lower-foot switch per foot.
    ``window_start``: the oldest frame whose variables exist (a term reaching back to f-k
    builds only when that frame is there).
    """
    ctx = frame_context(cache, f, meas, method, cameras, prev, window_start, dt_s,
                        diagnostics)
    factors = {term.name: term.build(ctx) for term in registry.terms()}
    return factors, int(ctx.flags)
