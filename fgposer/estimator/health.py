"""A run's health, from what the estimator itself knows (no ground truth): does the estimate
agree with its own measurements, and if it does not, what is the likely cause?

A broken take (a sensor on the wrong segment, a mounting that slipped after the hold, the IMU
world's heading off, a wrong camera pose, motion the body model cannot follow) still gives an
estimate, and every run exits 0. :func:`assess` looks at

- the divergence guard's restarts (``Flag.RESTARTED``): their share of the frames;
- each IMU's orientation residual over time: the angle between its measured bone orientation
  and the estimate's (``orientation_residuals``), split into a turn about the vertical (yaw)
  and the rest (tilt);
- the range-of-motion violation of the estimate's joint angles, deg (``rom_violation_deg``),
  at the joints the IMUs hold, voted onto the sensors that hold them;
- each camera's keypoint reprojection residual, as a share of the subject's height in the
  image (``keypoint_residuals``), and when it is high, whether the body turned about the
  vertical fits the keypoints (``heading_refit``);
- whether the camera's left and right limbs fit the estimate's better crossed
  (``crossed_limbs``);
- the lower foot's height over the floor (``floor_heights_m``);
- the calibration's own quality verdict (``calibration.report["quality"]``; docs/design.md
  §2, "Checked, not trusted"),

and names the likely cause of what it finds, with the reason (:class:`HealthWarning`). The
rules and their thresholds were set from measured healthy runs and from broken takes made on
purpose (docs/estimator.md, "Run health"; tools/health_report.py measures them). A method
without the keypoint term is not held to the camera.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from fgposer.body import forward_kinematics
from fgposer.factors.joint_limits import rom_residual
from fgposer.flags import Flag

# ---------------------------------------------------------------- thresholds (measured)
# restarts: the limit
MAX_RESTART_SHARE = 0.02
# an IMU's orientation residual, deg: the median over the frames after the hold. Healthy runs
# (walks and bvh-train clips, 13 IMUs and sparse6, full and fixed-lag) stay below 6 deg on
# every sensor; a sensor on the wrong segment or a mounting turned after the hold gives 20-90
SENSOR_RESIDUAL_DEG = 12.0
# ... when most sensors are that far off at once, it is not one sensor's mounting
MANY_SENSORS_SHARE = 0.5
# the yaw part (a turn about the vertical) of a residual that is mostly heading
YAW_SHARE = 0.7
# the range-of-motion violation, deg: "pinned" when the estimate leaves the table by more than
# this in this share of the frames after the hold
ROM_VIOLATION_DEG = 20.0
ROM_PINNED_SHARE = 0.3
# ... and "out of the table" (with the IMUs agreeing: a mapping to look at) when it does so in
# more than this share of the frames. Healthy simulated walks (13 IMUs and sparse6, full and
# fixed-lag) never leave the table by 20 deg; the shanks' sensors swapped on a 6 s walk put
# the knees and ankles out in 4-10 % of the frames (tools/health_report.py)
ROM_OUT_SHARE = 0.02
# the heading test runs when a camera's keypoint residual (below) is above this share of the
# subject's image height: healthy walks give 1.0-1.5 %, the IMU world's heading turned 90 deg
# 5-7 % (tools/health_report.py)
HEADING_TEST_SHARE = 0.025
# keypoint residual: the median over frames of each frame's median reprojection error of the
# confident detections, as a share of the subject's height in the image
KEYPOINT_RESIDUAL_SHARE = 0.05
KEYPOINT_MIN_CONF = 0.5
# the heading test: on sampled frames, the estimate's body turned about the vertical through
# its pelvis (and moved) to fit the keypoints; a heading error is a turn of more than this
# that takes the keypoint residual down by this factor
HEADING_TURN_DEG = 20.0
HEADING_GAIN = 0.6
# ... on this many frames sampled evenly after the hold (24 gave the same turn within 3 deg
# on the 6 s heading90 walk, at twice the cost)
HEADING_FRAMES = 12
# the lower foot's lowest sole point, m: a wrong camera pose puts the feet above or below
# the floor by an amount that changes with the distance to the camera: both, by more than
# this (5 % and 95 % of the frames). The camera pitched 5 deg and 0.3 m off: -14..+18 cm
# (13 IMUs), -17..+16 (sparse6); healthy walks within +-3 cm; a leg the IMUs hold loosely
# (sparse6 per frame on a CMU walk) goes below it only, -18..+1 (tools/health_report.py)
FLOOR_OFF_M = 0.08
# crossed limbs: in a frame, the camera's left and right knee and ankle (elbow and wrist)
# detections fit the estimate's limbs crossed when the crossed pixel distance is below this
# share of the straight one; the limb is crossed when that holds in more than CROSSED_SHARE
# of the frames. Healthy walks: 0-1.1 % of the frames (13 IMUs and sparse6); sparse6 with its
# shank sensors swapped: 20 % (13 IMUs: the thighs' sensors keep the legs, 0.6 %; the range of
# motion catches that one) (tools/health_report.py)
CROSSED_GAIN = 0.7
CROSSED_SHARE = 0.10
# the limbs: their two keypoints, and the segments (joint names) whose sensors move them
LIMBS = {"legs": (("knee", "ankle"), ("hip", "knee", "ankle")),
         "arms": (("elbow", "wrist"), ("shoulder", "elbow", "wrist"))}
# a sensor is named alone when its residual is this many times the next one's
DOMINANT_RATIO = 1.5


@dataclass(frozen=True)
class HealthWarning:
    """One finding: ``cause`` (``mapping``, ``heading``, ``motion``, ``camera``,
    ``calibration``, ``divergence``), ``message`` (one line, for the printout and
    metrics.json) and the numbers behind it (``evidence``)."""

    cause: str
    message: str
    evidence: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"cause": self.cause, "message": self.message, "evidence": self.evidence}


@dataclass(frozen=True, eq=False)
class Health:
    """:func:`assess`'s result.

    Attributes:
        warnings: the findings, most likely cause first (empty for a healthy run).
        summary: the numbers looked at (metrics.json's ``health`` section, with the warnings).
        imu_residual_deg: (F,) the largest IMU orientation residual of each frame, deg (NaN
            where no sensor has a measurement); frames.csv ``imu_residual_deg``.
        keypoint_residual: (F,) each frame's median keypoint residual as a share of the
            subject's image height, the worst camera (NaN where nothing was detected);
            frames.csv ``keypoint_residual``.
    """

    warnings: list[HealthWarning]
    summary: dict
    imu_residual_deg: np.ndarray
    keypoint_residual: np.ndarray

    @property
    def ok(self) -> bool:
        return not self.warnings

    def to_dict(self) -> dict:
        return {**self.summary, "ok": self.ok,
                "warnings": [w.to_dict() for w in self.warnings]}


def _final(est):
    """The estimate that is written as the result: smoothed where there is one."""
    if est.T_smoothed is not None:
        return est.T_smoothed, est.q_smoothed
    return est.T_online, est.q_online


def _yaw_tilt_deg(E: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angle, its twist about world z (signed) and the remaining swing, deg, of world-frame
    rotations E (..., 3, 3) (swing-twist split of the unit quaternion)."""
    tr = np.trace(E, axis1=-2, axis2=-1)
    w = 0.5 * np.sqrt(np.clip(1.0 + tr, 0.0, None))
    z = (E[..., 1, 0] - E[..., 0, 1]) / np.maximum(4.0 * w, 1e-9)
    angle = np.degrees(np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0)))
    twist = np.degrees(2.0 * np.arctan2(z, w))
    twist = (twist + 180.0) % 360.0 - 180.0
    # the swing's angle: cos(swing / 2) = |q| / |(w, z)| with |q| = 1
    swing = np.degrees(2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0)))
    return angle, twist, swing


def orientation_residuals(est) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each IMU's orientation residual against the estimate, (F, N) deg each: the angle
    between its measured bone orientation and the estimate's, the signed part of it about the
    world vertical (yaw) and the rest (tilt); NaN where the sensor has no measurement."""
    meas = est.measurements
    T, q = _final(est)
    n = len(T)
    R_meas = meas.R_world_bone[:n]
    out = [np.full(R_meas.shape[:2], np.nan) for _ in range(3)]
    if R_meas.shape[1] == 0:
        return tuple(out)
    R_est = forward_kinematics(est.skeleton, T, q).R_world_joint[:, np.asarray(meas.imu_segments)]
    ok = np.isfinite(R_meas).all(axis=(-2, -1))
    E = np.einsum("fnij,fnkj->fnik", np.where(ok[..., None, None], R_meas, np.eye(3)), R_est)
    for o, value in zip(out, _yaw_tilt_deg(E), strict=True):
        o[ok] = value[ok]
    return tuple(out)


def keypoint_residuals(est, cameras: dict) -> dict[str, np.ndarray]:
    """camera -> (F,) each frame's median reprojection error of the estimate's keypoints
    against the confident detections, as a share of the detections' height in the image
    (NaN where fewer than four keypoints are detected)."""
    meas = est.measurements
    T, q = _final(est)
    n = len(T)
    out = {}
    if not meas.keypoints:
        return out
    pose = forward_kinematics(est.skeleton, T, q)
    for name, (uv_all, conf_all) in meas.keypoints.items():
        if name not in cameras:
            continue
        segments, offsets = est.skeleton.keypoints(meas.layout[name])
        p = pose.points_world(segments, offsets)  # (F, K, 3)
        uv, _ = cameras[name].project(p.reshape(-1, 3))
        uv = uv.reshape(p.shape[0], p.shape[1], 2)
        det, conf = uv_all[:n], conf_all[:n]
        use = (conf >= KEYPOINT_MIN_CONF) & np.isfinite(det).all(axis=-1)
        err = np.where(use, np.linalg.norm(det - uv, axis=-1), np.nan)
        v = np.where(use, det[..., 1], np.nan)
        enough = use.sum(axis=1) >= 4
        res = np.full(n, np.nan)
        with np.errstate(invalid="ignore"), _quiet():
            height = np.nanmax(v, axis=1) - np.nanmin(v, axis=1)
            med = np.nanmedian(err, axis=1)
        good = enough & (height > 0)
        res[good] = med[good] / height[good]
        out[name] = res
    return out


def crossed_limbs(est, cameras: dict, after: np.ndarray) -> dict[str, float]:
    """limb (``LIMBS``) -> the share of the frames after the hold (``after``, bool (F,))
    where a camera's left and right detections of the limb fit the estimate's limbs better
    crossed (``CROSSED_GAIN``), the worst camera; limbs its layout lacks or never detects
    confidently in both sides are left out."""
    from fgposer.body.keypoints import LAYOUTS

    meas = est.measurements
    T, q = _final(est)
    n = len(T)
    out: dict[str, float] = {}
    if not meas.keypoints:
        return out
    pose = forward_kinematics(est.skeleton, T, q)
    for name, (uv_all, conf_all) in meas.keypoints.items():
        if name not in cameras or meas.layout[name] not in LAYOUTS:
            continue
        marks = LAYOUTS[meas.layout[name]].landmarks
        segments, offsets = est.skeleton.keypoints(meas.layout[name])
        for limb, (points, _) in LIMBS.items():
            if not all(f"{side}_{p}" in marks for side in "lr" for p in points):
                continue
            L = [marks.index(f"l_{p}") for p in points]
            R = [marks.index(f"r_{p}") for p in points]
            p3 = pose.points_world(segments[L + R], offsets[L + R])
            uv, _ = cameras[name].project(p3.reshape(-1, 3))
            uv = uv.reshape(n, len(L + R), 2)
            det = uv_all[:n][:, L + R]
            ok = (conf_all[:n][:, L + R] >= KEYPOINT_MIN_CONF).all(axis=1) \
                & np.isfinite(det).all(axis=(1, 2)) & after

            def dist(a, b, uv=uv, det=det):
                return np.linalg.norm(uv[:, a] - det[:, b], axis=-1).sum(axis=1)

            k = len(L)
            own, other = list(range(k)), list(range(k, 2 * k))
            straight = dist(own, own) + dist(other, other)
            crossed = dist(own, other) + dist(other, own)
            if ok.sum() >= 10:
                share = float((crossed[ok] < CROSSED_GAIN * straight[ok]).mean())
                out[limb] = max(out.get(limb, 0.0), share)
    return out


@contextmanager
def _quiet():
    """numpy's all-NaN slice warnings off (frames without detections give NaN, by design)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def rom_violation_deg(est) -> np.ndarray:
    """(F, D) each joint angle's range-of-motion violation in each frame, deg (0 inside the
    table)."""
    _, q = _final(est)
    return np.degrees(np.abs(rom_residual(q, np.asarray(est.skeleton.rom_rad, dtype=float))[0]))


def floor_heights_m(est) -> np.ndarray:
    """(F,) the height of the lower foot's lowest sole point, m (0 for a foot on the floor)."""
    T, q = _final(est)
    pose = forward_kinematics(est.skeleton, T, q)
    return np.minimum(*(pose.lowest_sole_point(side)[1][..., 2] for side in ("l", "r")))


def heading_refit(est, cameras: dict, frames: np.ndarray) -> dict | None:
    """Does turning the estimate about the vertical fit the keypoints better?

    On ``frames`` (indices), the estimate's keypoints are turned about the vertical through
    the pelvis by an angle and moved (4 parameters per frame, robust least squares, started
    at four turns) to fit the first camera's confident detections; against the same fit with
    the turn held at 0. Returns the median turn (deg, signed), the median residuals (share of
    the subject's image height) without and with the turn, and the frames used; None when
    no frame has enough detections.
    """
    meas = est.measurements
    name = next((c for c in meas.keypoints if c in cameras), None)
    if name is None:
        return None
    T, q = _final(est)
    cam = cameras[name]
    uv_all, conf_all = meas.keypoints[name]
    segments, offsets = est.skeleton.keypoints(meas.layout[name])
    turns, fixed, free = [], [], []
    for f in frames:
        use = (conf_all[f] >= KEYPOINT_MIN_CONF) & np.isfinite(uv_all[f]).all(axis=-1)
        if use.sum() < 8:
            continue
        det = uv_all[f][use]
        height = float(det[:, 1].max() - det[:, 1].min())
        if height <= 0:
            continue
        pose = forward_kinematics(est.skeleton, T[f], q[f])
        p = pose.points_world(segments, offsets)[use] - T[f][:3, 3]
        centre = T[f][:3, 3]

        def residual(x, p=p, det=det, centre=centre, height=height):
            c, s_ = np.cos(x[0]), np.sin(x[0])
            R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
            uv, depth = cam.project(p @ R.T + centre + x[1:])
            r = (uv - det) / height
            return np.where(depth[:, None] > 0, r, 1.0).ravel()

        def fit(starts, free_turn, residual=residual):
            def fun(params):
                return residual(params if free_turn else np.r_[0.0, params[1:]])

            best = None
            for a in starts:
                sol = least_squares(fun, np.array([a, 0.0, 0.0, 0.0]), loss="soft_l1",
                                    f_scale=0.02, max_nfev=60)
                if best is None or sol.cost < best.cost:
                    best = sol
            return best.x, float(np.median(np.linalg.norm(fun(best.x).reshape(-1, 2), axis=1)))

        _, e0 = fit([0.0], False)
        best, e1 = fit([0.0, np.pi / 2, np.pi, -np.pi / 2], True)
        turns.append((np.degrees(best[0]) + 180.0) % 360.0 - 180.0)
        fixed.append(e0)
        free.append(e1)
    if not turns:
        return None
    return {"camera": name, "turn_deg": float(np.median(turns)),
            "residual_fixed": float(np.median(fixed)), "residual_turned": float(np.median(free)),
            "frames": len(turns)}


def _nanmedian(x: np.ndarray, axis=None):
    with _quiet():
        return np.nanmedian(x, axis=axis)


def assess(est, cameras: dict | None = None) -> Health:
    """The run's health (module docstring): what was looked at and the warnings."""
    calib = est.calibration
    meas = est.measurements
    skel = est.skeleton
    F = len(_final(est)[0])  # the frames estimated (a live take's times may run on)
    if F == 0:  # interrupted before the first frame: nothing to look at
        return Health([], {"frames_looked_at": 0}, np.empty(0), np.empty(0))
    t_s = np.asarray(est.t_s[:F])
    after = t_s > calib.hold_window_s[1]  # the hold fits its sensors by construction
    if after.sum() < 10:
        after = np.ones(F, dtype=bool)
    summary: dict = {"frames_looked_at": int(after.sum())}
    # a method without the keypoint term (imu-only) is not held to the camera: its root
    # drifts by design, so neither the keypoints nor the floor say anything about the take
    used_camera = bool(np.any(np.asarray(est.costs.get("keypoints", ())) > 0))
    summary["camera_used"] = used_camera
    if not used_camera:
        cameras = None

    # restarts
    restarts = int(((est.flags[:F] & Flag.RESTARTED) != 0).sum())
    summary["restarts"] = restarts
    summary["restart_share"] = float(restarts / max(F, 1))

    # IMU orientation residuals
    sensors = list(meas.sensors) if meas is not None else []
    imu_frame = np.full(F, np.nan)
    per_sensor: dict[str, dict] = {}
    if sensors:
        angle, yaw, tilt = orientation_residuals(est)
        with _quiet():
            imu_frame = np.nanmax(angle, axis=1)
        for i, name in enumerate(sensors):
            a = angle[after, i]
            if not np.isfinite(a).any():
                continue
            per_sensor[name] = {
                "segment": meas.segment_names[i] if meas.segment_names else str(i),
                "median_deg": float(_nanmedian(a)),
                "p90_deg": float(np.nanpercentile(a, 90)),
                "yaw_median_deg": float(_nanmedian(yaw[after, i])),
                "tilt_median_deg": float(_nanmedian(tilt[after, i])),
            }
    summary["imu_residual_deg"] = per_sensor

    # range of motion, per joint
    rom = rom_violation_deg(est)[after]
    out_of_table = rom > ROM_VIOLATION_DEG
    summary["rom_violation_share"] = float(out_of_table.any(axis=1).mean())
    shares = {skel.joint_names[j]: float(out_of_table[:, skel.dof_joint == j].any(axis=1).mean())
              for j in np.unique(skel.dof_joint)}
    worst = sorted(((v, k) for k, v in shares.items() if v > 0), reverse=True)[:5]
    summary["rom_joints_out_of_table"] = {k: round(v, 3) for v, k in worst}
    summary["rom_pinned_joints"] = {k: round(v, 3) for v, k in worst if v > ROM_PINNED_SHARE}
    # ... of the joints whose angles the IMUs measure (a sensor up the chain and one down it):
    # a toe (no sensor below it) is set by the priors and the camera alone
    measured = {skel.joint_names[j] for j, (up, down) in _holders(skel, meas).items()
                if up and down}
    summary["rom_out_joints"] = {k: round(v, 3) for v, k in sorted(
        ((v, k) for k, v in shares.items() if v > ROM_OUT_SHARE and k in measured),
        reverse=True)}

    # the floor
    z = floor_heights_m(est)[after]
    summary["floor_height_m"] = {"median": float(np.median(z)),
                                 "p5": float(np.percentile(z, 5)),
                                 "p95": float(np.percentile(z, 95))}

    # keypoints
    kp_frame = np.full(F, np.nan)
    kp_summary: dict[str, float | None] = {}
    if cameras and meas is not None:
        res = keypoint_residuals(est, cameras)
        if res:
            with _quiet():
                kp_frame = np.nanmax(np.stack(list(res.values())), axis=0)
        for name, r in res.items():
            m = _nanmedian(r[after])
            kp_summary[name] = None if not np.isfinite(m) else float(m)
    summary["keypoint_residual"] = kp_summary
    summary["crossed_limbs"] = crossed_limbs(est, cameras, after) \
        if cameras and meas is not None else {}
    if any(v is not None and v > HEADING_TEST_SHARE for v in kp_summary.values()):
        idx = np.flatnonzero(after)
        pick = idx[np.linspace(0, len(idx) - 1, min(HEADING_FRAMES, len(idx))).astype(int)]
        summary["heading_refit"] = heading_refit(est, cameras, pick)

    quality = calib.report.get("quality") or {}
    summary["calibration_verdict"] = quality.get("verdict")
    warnings_ = _diagnose(summary, quality, skel, meas, F)
    return Health(warnings_, summary, imu_frame, kp_frame)


def _holders(skel, meas) -> dict[int, tuple[set[str], set[str]]]:
    """joint (with DoF) -> the sensors that hold its angles: the nearest up the chain (on the
    parent's segment, else its parent's, ...) and the nearest down it (on the joint's own
    segment, else its children's); empty sets without a mapping."""
    on: dict[int, list[str]] = {}
    if meas is not None and meas.segment_names:
        for n, seg in zip(meas.sensors, meas.segment_names, strict=True):
            on.setdefault(skel.joint_index(seg), []).append(n)
    children: dict[int, list[int]] = {}
    for k, parent in enumerate(skel.parents):
        children.setdefault(int(parent), []).append(k)
    out = {}
    for j in sorted({int(j) for j in skel.dof_joint}):
        up, p = set(), int(skel.parents[j])
        while p >= 0 and not up:
            up, p = set(on.get(p, ())), int(skel.parents[p])
        down, todo = set(), [j]
        while todo:
            k = todo.pop()
            if k in on:
                down |= set(on[k])
            else:
                todo += children.get(k, [])
        out[j] = (up, down)
    return out


def _rom_suspects(out_joints: dict[str, float], skel, meas) -> list[tuple[str, str, float, int]]:
    """The sensors a range-of-motion violation points at, most likely first: (sensor, segment,
    score, joints). A joint's angles lie between the sensors that hold it (:func:`_holders`):
    a joint out of the table votes its share of frames for those. A sensor's score is its
    votes over the joints it holds (the pelvis holds many, so one hip out does not blame it);
    a sensor on the wrong segment puts out both a joint above it and one below (``joints``:
    how many voted for it)."""
    if meas is None or not meas.segment_names:
        return []
    held = {j: up | down for j, (up, down) in _holders(skel, meas).items()}
    reach = {n: sum(n in h for h in held.values()) for n in meas.sensors}
    votes: dict[str, list] = {}
    for joint, share in out_joints.items():
        for n in held.get(skel.joint_index(joint), ()):
            v = votes.setdefault(n, [0.0, 0])
            v[0] += share
            v[1] += 1
    segment = dict(zip(meas.sensors, meas.segment_names, strict=True))
    return sorted(((n, segment[n], score / max(reach[n], 1), k)
                   for n, (score, k) in votes.items()), key=lambda x: -x[2])


def _mirror(name: str) -> str:
    for a, b in (("l_", "r_"), ("r_", "l_")):
        if name.startswith(a):
            return b + name[len(a):]
    return name


def _diagnose(summary: dict, quality: dict, skel, meas, frames: int) -> list[HealthWarning]:
    """The likely causes, from the summary numbers (module docstring)."""
    out: list[HealthWarning] = []
    per_sensor = summary["imu_residual_deg"]
    ranked = sorted(per_sensor.items(), key=lambda x: -x[1]["median_deg"])
    bad = [(n, s) for n, s in ranked if s["median_deg"] > SENSOR_RESIDUAL_DEG]
    kp_bad = {c: v for c, v in summary["keypoint_residual"].items()
              if v is not None and v > KEYPOINT_RESIDUAL_SHARE}
    pinned = summary["rom_pinned_joints"]
    rom_out = summary["rom_out_joints"]
    refit = summary.get("heading_refit")
    floor = summary["floor_height_m"]
    many = bool(per_sensor) and len(bad) >= MANY_SENSORS_SHARE * len(per_sensor)

    def listing(items):
        return ", ".join(f"{n} on {s['segment']} {s['median_deg']:.0f} deg" for n, s in items)

    if many:
        yaw = np.median([abs(s["yaw_median_deg"]) / s["median_deg"] for _, s in bad])
        evidence = {"sensors": {n: round(s["median_deg"], 1) for n, s in bad}}
        if yaw > YAW_SHARE:
            out.append(HealthWarning(
                "heading", f"{len(bad)} of {len(per_sensor)} IMUs disagree with the estimate, "
                f"mostly about the vertical ({listing(bad)}): the IMU world's heading is likely "
                f"wrong (the calibration's heading source; --heading-axis)", evidence))
        elif pinned:
            out.append(HealthWarning(
                "motion", f"the estimate leaves the range-of-motion table by more than "
                f"{ROM_VIOLATION_DEG:.0f} deg at {', '.join(pinned)} and {len(bad)} of "
                f"{len(per_sensor)} IMUs disagree with it ({listing(bad)}): the motion is "
                f"likely not one the body model can follow (a retargeting or joint-mapping "
                f"error)", {**evidence, "rom_pinned_joints": pinned}))
        else:
            out.append(HealthWarning(
                "calibration", f"{len(bad)} of {len(per_sensor)} IMUs disagree with the "
                f"estimate ({listing(bad)}): the calibration (the hold, its pose, the "
                f"mountings) is likely wrong", evidence))
    elif bad:
        top = bad[0]
        second = ranked[1][1]["median_deg"] if len(ranked) > 1 else 0.0
        named = [top] if top[1]["median_deg"] >= DOMINANT_RATIO * second else bad
        pulled = [b for b in bad if b not in named]
        also = f"; {listing(pulled)} pulled along with it" if pulled else ""
        who = " and ".join(f"sensor {n} on segment {s['segment']}" for n, s in named)
        degrees = ", ".join(f"{s['median_deg']:.0f}" for _, s in named)
        out.append(HealthWarning(
            "mapping", f"IMU {', '.join(n for n, _ in named)} disagree"
            f"{'s' if len(named) == 1 else ''} with the estimate by {degrees} deg (median "
            f"after the hold){also}: the mounting or mapping is likely wrong ({who}: is it on that "
            f"segment, and did it move after the hold?)",
            {"sensors": {n: {"segment": s["segment"], "median_deg": round(s["median_deg"], 1)}
                         for n, s in named}}))
    elif rom_out:
        suspects = _rom_suspects(rom_out, skel, meas)
        where = ", ".join(f"{j} ({v:.0%} of the frames)" for j, v in rom_out.items())
        top = suspects[:2]
        if len(top) == 2 and _mirror(top[0][0]) == top[1][0] != top[0][0] \
                and all(k >= 2 for *_, k in top):
            why = (f"sensors {top[0][0]} and {top[1][0]} look swapped (each on the other's "
                   f"segment: the joints above and below both leave the table)")
            named = [n for n, *_ in top]
        elif suspects:
            named = [n for n, _, score, _ in suspects if score >= suspects[0][2] / DOMINANT_RATIO]
            listed = ", ".join(f"sensor {n} on segment {seg}" for n, seg, *_ in suspects
                               if n in named)
            if len(named) > 1 and all(_mirror(n) in named and _mirror(n) != n for n in named):
                # the joints out on both sides alike: one of the mirrored pairs swapped
                why = f"a left-right pair of {listed} swapped (each on the other's segment)"
            else:
                why = f"the mapping or mounting of {listed}"
        else:
            named, why = [], "motion beyond the table the sensors cannot show"
        out.append(HealthWarning(
            "mapping" if named else "motion",
            f"the estimate leaves the range-of-motion table by more than "
            f"{ROM_VIOLATION_DEG:.0f} deg at {where} while the IMUs agree with it: likely "
            f"{why}; or motion really beyond the table",
            {"rom_out_joints": rom_out, "sensors": named}))
    heading_turned = refit is not None and abs(refit["turn_deg"]) > HEADING_TURN_DEG \
        and refit["residual_turned"] < HEADING_GAIN * refit["residual_fixed"]
    # a body turned about the vertical shows its legs crossed in some frames: the heading
    # test, which turns it back, is the more telling one
    crossed = {} if heading_turned else \
        {limb: v for limb, v in summary["crossed_limbs"].items() if v > CROSSED_SHARE}
    if crossed and not bad and not rom_out:
        for limb, v in crossed.items():
            segs = {f"{side}_{j}" for side in "lr" for j in LIMBS[limb][1]}
            on = [(n, seg) for n, seg in zip(meas.sensors, meas.segment_names or (),
                                             strict=False) if seg in segs]
            pair = [n for n, _ in on if _mirror(n) in dict(on) and _mirror(n) != n]
            pair = sorted(pair)
            who = (f"sensors {pair[0]} and {pair[1]} are likely swapped (each on the other "
                   f"side)" if len(pair) == 2 else f"a pair of the sensors {', '.join(pair)} is "
                   f"likely swapped (each on the other side)" if pair else
                   "the sensors on them are likely on the wrong side")
            out.append(HealthWarning(
                "mapping", f"the camera's left and right {limb} fit the estimate's better "
                f"crossed in {v:.0%} of the frames while the IMUs agree with it: {who}, or "
                f"the keypoint detector's left and right are", {"limb": limb, "share": v,
                                                                "sensors": pair}))
    if heading_turned and not bad and not rom_out and not crossed:
        cam = refit["camera"]
        v = summary["keypoint_residual"][cam]
        out.append(HealthWarning(
            "heading", f"camera {cam}'s keypoints stay {100 * v:.0f}% of the subject's "
            f"height from the estimate's while the IMUs agree with it, and the body "
            f"turned {refit['turn_deg']:+.0f} deg about the vertical fits them "
            f"({100 * refit['residual_fixed']:.1f}% -> "
            f"{100 * refit['residual_turned']:.1f}%): the IMU world's heading against "
            f"the camera is likely wrong (the calibration's heading source; "
            f"--heading-axis)", {"camera": cam, "keypoint_residual": round(v, 4),
                                 "heading_refit": refit}))
    if kp_bad and not bad and not rom_out and not crossed:
        for cam, v in kp_bad.items():
            if heading_turned and cam == refit["camera"]:
                continue
            out.append(HealthWarning(
                "camera", f"camera {cam}'s keypoints stay {100 * v:.0f}% of the subject's "
                f"height from the estimate's (median) while the IMUs agree with it: the "
                f"camera's calibration (its pose or intrinsics) or the IMU-camera clock "
                f"offset is likely wrong", {"camera": cam, "keypoint_residual": round(v, 4)}))
    both_ways = floor["p5"] < -FLOOR_OFF_M and floor["p95"] > FLOOR_OFF_M
    if summary["camera_used"] and both_ways and not bad and not rom_out \
            and not kp_bad and not heading_turned and not crossed:
        out.append(HealthWarning(
            "camera", f"the estimate's lower foot runs from {100 * floor['p5']:+.0f} to "
            f"{100 * floor['p95']:+.0f} cm about the floor (5-95%): the camera's pose (its "
            f"height or tilt over the floor) is likely wrong", {"floor_height_m": floor}))
    if quality.get("verdict") not in (None, "good"):
        out.append(HealthWarning(
            "calibration", f"the calibration's own quality check says "
            f"{quality.get('verdict')!r} (calibration.json report.quality): the hold or its "
            f"camera fit is doubtful", {"quality": quality}))
    share, restarts = summary["restart_share"], summary["restarts"]
    if share > MAX_RESTART_SHARE:
        cause = out[0].cause if out else "divergence"
        why = f"; likely cause: {out[0].cause} (below)" if out else \
            " with no other finding: the solve itself diverges (frames.csv restarted)"
        out.insert(0, HealthWarning(
            cause, f"the divergence guard restarted the estimator on {restarts} of {frames} "
            f"frames ({100 * share:.1f}%, more than {100 * MAX_RESTART_SHARE:.0f}%){why}",
            {"restarts": restarts, "restart_share": round(share, 4)}))
    return out


def health_lines(health: dict, method: str | None = None) -> list[str]:
    """What ``fgposer run``, ``compare``, ``demo`` and ``live`` print at the end from a
    metrics document's ``"health"`` (:meth:`Health.to_dict`): one line per warning with its
    cause, or one line saying the run looks healthy and the numbers behind that."""
    who = f" ({method})" if method else ""
    if not health or not health.get("frames_looked_at"):
        return []
    if health.get("warnings"):
        return [f"warning: run health{who}: {w['cause']}: {w['message']}"
                for w in health["warnings"]]
    sensors = health.get("imu_residual_deg") or {}
    worst = max(sensors.items(), key=lambda x: x[1]["median_deg"], default=None)
    imu = "" if worst is None else \
        f", worst IMU residual {worst[1]['median_deg']:.1f} deg ({worst[0]})"
    kp = [v for v in (health.get("keypoint_residual") or {}).values() if v is not None]
    cam = f", keypoint residual {100 * max(kp):.1f}% of the height" if kp else ""
    return [f"run health{who}: no warning (restarts {100 * health['restart_share']:.1f}%"
            f"{imu}{cam})"]


__all__ = ["Health", "HealthWarning", "assess", "crossed_limbs", "floor_heights_m",
           "heading_refit", "health_lines", "keypoint_residuals", "orientation_residuals",
           "rom_violation_deg"]
