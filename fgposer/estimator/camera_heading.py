"""The IMU world's heading against the camera's world, from the motion the camera sees.

The hold fixes every mounting up to one rotation about vertical, which can move freely
between the IMU world's heading and the mountings (``fgposer.estimator.calibration``). The
camera's fit of the hold gives the subject's pose in its world, R_world_bone(hold); what
separates the two is motion. For a candidate yaw Y of the IMU world against the camera's
world (R_world_imuworld = Rz(Y)), each sensor's bone turns as

    R_world_bone(t) = Rz(Y) dR(t) Rz(Y)^T R_world_bone(hold),  dR(t) = R_imuworld_sensor(t)
                                                                        R_imuworld_sensor(hold)^T

(world-frame increments: the mounting drops out). Through the skeleton that gives every
keypoint's position relative to the root, q_k(t; Y); the root's translation r(t) per frame
then fits the detections (a linear least squares on the keypoints' rays, Cauchy-robust by
iterated reweighting), and the total robust reprojection cost over the first seconds of
motion after the hold scores Y. The right Y makes a forward leg swing look like one in the
image; a wrong one turns it sideways or backward.

Bones without a sensor keep their hold pose against the nearest bone above them that has
one (the spine between pelvis and sternum, the clavicles, hands and toes follow their
neighbour). A limb bone without a sensor (a thigh or upper arm in a sparse layout) cannot be
followed that way: a sensed bone below it (the shank, the forearm) then starts a *floating*
group whose origin gets its own translation d_g per frame, with a zero-mean prior of
``FLOATING_SIGMA_M``; keypoints that would depend on an unsensed limb bone's orientation are
not used.

Y is searched on a grid of ``GRID_STEP_DEG`` over the whole turn, then refined by a finer
grid and a parabola. The result carries the cost curve's margin, the cost of the best yaw
more than ``MARGIN_AWAY_DEG`` from the best over the best's (1: no preference), and the
heading's standard deviation from the curvature of the cost, taking the frames as
independent (a lower bound: the detector's errors are correlated over ~0.1 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.camera import Camera
from fgposer.estimator.sync import REPROJECTION_SCALE_PX
from fgposer.geometry import quat_wxyz_to_matrix, rotation_z
from fgposer.recording import ImuStream, KeypointTrack

WINDOW_S = 8.0  # the motion scored: this long after the hold (camera clock) ...
FRAME_STEP_S = 1.0 / 15.0  # ... on frames at least this far apart
MIN_CONF = 0.3  # a detection counts above this confidence
MIN_KEYPOINTS = 4  # a frame with fewer usable detections is not scored
MIN_FRAMES = 10  # fewer scored frames: no heading from the camera
GRID_STEP_DEG = 5.0
REFINE_STEP_DEG = 0.5
MARGIN_AWAY_DEG = 30.0
FLOATING_SIGMA_M = 0.2  # prior on a floating group's offset from its chained position
IRLS_ITERATIONS = 3
# limb bones whose orientation matters for the joints below them (a missing thigh sensor
# leaves the knee's position unknown by tens of cm while walking)
LIMB_JOINTS = frozenset({"l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
                         "l_hip", "r_hip", "l_knee", "r_knee"})


@dataclass(frozen=True)
class CameraHeading:
    """The IMU world's yaw against the camera's world, from motion in the image.

    Attributes:
        yaw_rad: Y, R_world_imuworld = Rz(Y), rad.
        margin: cost of the best yaw more than ``MARGIN_AWAY_DEG`` away over the best's.
        sigma_deg: the standard deviation of Y from the cost's curvature (frames taken as
            independent), deg; inf when the cost is flat at its minimum.
        frames: camera frames scored; keypoints: landmarks used.
        window_s: (first, last) scored frame, camera clock.
        grid_deg, cost: the coarse cost curve (for plots and the report).
        motion_deg: the median over frames of the largest sensor turn from the hold, deg
            (how much motion there was to see).
    """

    yaw_rad: float
    margin: float
    sigma_deg: float
    frames: int
    keypoints: tuple[str, ...]
    window_s: tuple[float, float]
    grid_deg: np.ndarray
    cost: np.ndarray
    motion_deg: float

    def report(self) -> dict:
        return {"camera_yaw_deg": float(np.rad2deg(self.yaw_rad)),
                "camera_margin": float(self.margin),
                # None: a flat cost curve at its minimum (no curvature, no uncertainty)
                "camera_sigma_deg": (float(self.sigma_deg) if np.isfinite(self.sigma_deg)
                                     else None),
                "camera_frames": int(self.frames),
                "camera_window_s": [float(self.window_s[0]), float(self.window_s[1])],
                "camera_motion_deg": float(self.motion_deg)}


def _interp_rotations(t_query: np.ndarray, t_s: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Element-wise linear interpolation of rotations R (N, 3, 3) at t_query (F,) (at 60+ Hz
    off SO(3) by < 1e-3, as in ``sync``)."""
    flat = R.reshape(len(t_s), 9)
    out = np.stack([np.interp(t_query, t_s, flat[:, i]) for i in range(9)], -1)
    return out.reshape(len(t_query), 3, 3)


def _sensor_of_bone(skeleton: Skeleton, imus: dict[str, ImuStream],
                    sensors: set[str]) -> dict[int, str]:
    out: dict[int, str] = {}
    for name in sorted(sensors):
        out.setdefault(skeleton.joint_index(imus[name].segment), name)
    return out


def _structure(skeleton: Skeleton, sensor_of: dict[int, str]):
    """For every joint: the sensed bone whose increment it follows (-1: none, the root's
    hold), and its floating group (the joint index that starts it, -1: the root's)."""
    J = skeleton.n_joints
    names = skeleton.joint_names
    follows = np.full(J, -1)
    group = np.full(J, -1)
    unsensed_limb = np.zeros(J, bool)  # a limb bone above (or at) j, unsensed, not absorbed
    for j in range(J):
        p = int(skeleton.parents[j])
        if j in sensor_of:
            follows[j] = j
        elif p >= 0:
            follows[j] = follows[p]
        elif 0 in sensor_of:
            follows[j] = 0
        if p < 0:
            continue
        # joint j's origin depends on the parent bone's orientation
        parent_unsensed_limb = unsensed_limb[p] or (p not in sensor_of and names[p] in LIMB_JOINTS)
        if j in sensor_of and parent_unsensed_limb:
            group[j], unsensed_limb[j] = j, False  # a sensed bone below: a floating group
        else:
            group[j], unsensed_limb[j] = group[p], parent_unsensed_limb
    return follows, group, unsensed_limb


def camera_heading(imus: dict[str, ImuStream], track: KeypointTrack, camera: Camera,
                   skeleton: Skeleton, T_world_pelvis0: np.ndarray, q_hold: np.ndarray,
                   R_imuworld_hold: dict[str, np.ndarray], hold_window_s: tuple[float, float],
                   clock_offset_s: float) -> CameraHeading | None:
    """Y from the camera (module docstring); None when too little is seen to score it.

    Args:
        imus: the streams (IMU clock); track, camera: the detections (camera clock) and
            their camera (world frame).
        skeleton: the body model; T_world_pelvis0 (4, 4), q_hold (D,) rad: the hold's root
            pose (the camera's fit) and joint angles (the pose held).
        R_imuworld_hold: sensor -> (3, 3) its mean orientation over the hold.
        hold_window_s: the hold, camera clock, s; clock_offset_s: IMU clock minus camera.
    """
    sensors = {s for s in R_imuworld_hold if s in imus}
    sensor_of = _sensor_of_bone(skeleton, imus, sensors)
    if not sensor_of:
        return None
    follows, group, unsensed_limb = _structure(skeleton, sensor_of)
    hold = forward_kinematics(skeleton, T_world_pelvis0, q_hold)
    R_hold = hold.R_world_joint  # (J, 3, 3)
    segments, offsets = skeleton.keypoints(track.layout)
    names = list(track.names)
    # which keypoints: not on (or below) an unsensed limb bone's orientation, and on a bone
    # that follows a sensor
    usable = []
    for k, (j, o) in enumerate(zip(segments, offsets, strict=True)):
        j = int(j)
        depends_on_self = bool(np.any(o != 0.0))
        bad = unsensed_limb[j] or (depends_on_self and j not in sensor_of
                                   and skeleton.joint_names[j] in LIMB_JOINTS)
        if not bad and follows[j] >= 0:
            usable.append(k)
    if len(usable) < MIN_KEYPOINTS:
        return None
    usable = np.array(usable)

    # frames: after the hold, inside every stream
    lo = hold_window_s[1]
    t_cam = track.t_s
    imu_lo = max(imus[s].t_s[0] for s in sensors) - clock_offset_s
    imu_hi = min(imus[s].t_s[-1] for s in sensors) - clock_offset_s
    inside = np.flatnonzero((t_cam > lo) & (t_cam <= lo + WINDOW_S) & (t_cam >= imu_lo)
                            & (t_cam <= imu_hi))
    picked, last = [], -np.inf
    for i in inside:
        if t_cam[i] - last >= FRAME_STEP_S - 1e-9:
            picked.append(i)
            last = t_cam[i]
    frames = np.array(picked, dtype=int)
    if len(frames) == 0:
        return None
    conf = track.conf[frames][:, usable]
    w_conf = np.where(conf > MIN_CONF, conf, 0.0)
    w_conf[~np.isfinite(track.uv_px[frames][:, usable]).all(axis=-1)] = 0.0
    enough = (w_conf > 0).sum(axis=1) >= MIN_KEYPOINTS
    frames, w_conf = frames[enough], w_conf[enough]
    if len(frames) < MIN_FRAMES:
        return None
    uv = np.nan_to_num(track.uv_px[frames][:, usable])
    F, K = w_conf.shape
    origin, ray = camera.pixel_to_ray(uv.reshape(-1, 2))
    ray = ray.reshape(F, K, 3) / np.linalg.norm(ray.reshape(F, K, 3), axis=-1, keepdims=True)
    # two unit vectors across each ray: residual = B (P - origin), m
    e1 = np.cross(ray, [0.0, 0.0, 1.0])
    e1 /= np.maximum(np.linalg.norm(e1, axis=-1, keepdims=True), 1e-9)
    e2 = np.cross(ray, e1)
    B = np.stack([e1, e2], axis=-2)  # (F, K, 2, 3)

    # the sensors' world-frame increments from the hold at each frame's IMU time
    t_imu = t_cam[frames] + clock_offset_s
    bones = sorted(sensor_of)
    dR = np.stack([_interp_rotations(t_imu, imus[sensor_of[b]].t_s,
                                     quat_wxyz_to_matrix(imus[sensor_of[b]].quat_wxyz))
                   @ R_imuworld_hold[sensor_of[b]].T for b in bones], axis=1)  # (F, S, 3, 3)
    turn = np.rad2deg(np.arccos(np.clip((np.trace(dR, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    motion_deg = float(np.median(turn.max(axis=1)))
    bone_slot = {b: i for i, b in enumerate(bones)}
    groups = sorted({int(group[int(segments[k])]) for k in usable} - {-1})
    G = len(groups)
    g_of_k = np.array([groups.index(int(group[int(segments[k])])) if group[int(segments[k])] >= 0
                       else -1 for k in usable])
    n_x = 3 + 3 * G
    # P_k = r + d_g(k) + q_k: the unknowns' Jacobian E_k (3, n_x)
    E = np.zeros((K, 3, n_x))
    E[:, :, :3] = np.eye(3)
    for k in range(K):
        if g_of_k[k] >= 0:
            E[k, :, 3 + 3 * g_of_k[k]:6 + 3 * g_of_k[k]] = np.eye(3)
    J_k = np.einsum("fkab,kbn->fkan", B, E)  # (F, K, 2, n_x)
    origin_res = -np.einsum("fkab,b->fka", B, origin)  # B (0 - origin)
    focal = 0.5 * (camera.K[0, 0] + camera.K[1, 1])  # px
    depth0 = float(np.linalg.norm(T_world_pelvis0[:3, 3] - origin))  # m, in the hold

    p_rel_hold = hold.p_world_joint - T_world_pelvis0[:3, 3]
    R_follow_hold = {j: R_hold[follows[j]].T @ R_hold[j] for j in range(skeleton.n_joints)
                     if follows[j] >= 0}

    def keypoints_rel(yaws: np.ndarray) -> np.ndarray:
        """q_k (Y, F, K, 3): keypoints relative to the root for each yaw."""
        Z = rotation_z(yaws)  # (Y, 3, 3)
        inc = Z[:, None, None] @ dR[None] @ np.swapaxes(Z, -1, -2)[:, None, None]
        R_bone = {}
        p_joint = {0: np.zeros((len(yaws), F, 3))}
        for j in range(skeleton.n_joints):
            if follows[j] < 0:
                continue
            b = follows[j]
            R_bone[j] = inc[:, :, bone_slot[b]] @ (R_hold[b] @ R_follow_hold[j])
            p = int(skeleton.parents[j])
            if p >= 0 and p in R_bone:
                p_joint[j] = p_joint[p] + R_bone[p] @ skeleton.offsets[j]
            elif p >= 0:
                p_joint[j] = np.broadcast_to(p_rel_hold[j], (len(yaws), F, 3))
        out = np.empty((len(yaws), F, K, 3))
        for i, k in enumerate(usable):
            j = int(segments[k])
            out[:, :, i] = p_joint[j] + (R_bone[j] @ offsets[k] if np.any(offsets[k]) else 0.0)
        return out

    def cost(yaws: np.ndarray) -> np.ndarray:
        """The robust cost (Y,) of each yaw: sum of conf log(1 + (e / s)^2) over the
        detections, e the reprojection error across the ray in px (s the Cauchy scale),
        plus |d_g|^2 / FLOATING_SIGMA_M^2 for the floating groups."""
        yaws = np.atleast_1d(yaws)
        q = keypoints_rel(yaws)  # (Y, F, K, 3)
        c = np.einsum("fkab,yfkb->yfka", B, q) + origin_res  # residual at x = 0 (m)
        Y = len(q)
        scale2 = np.full((Y, F), (focal / depth0 / REPROJECTION_SCALE_PX) ** 2)  # 1 / m^2
        w = w_conf[None] * scale2[..., None]
        prior = np.zeros((n_x, n_x))
        prior[3:, 3:] = np.eye(3 * G) / FLOATING_SIGMA_M**2
        prior[:3, :3] = 1e-9 * np.eye(3)
        J = J_k.reshape(F, 2 * K, n_x)
        c = c.reshape(Y, F, 2 * K)
        for _ in range(IRLS_ITERATIONS):
            JTw = np.swapaxes(J, -1, -2)[None] * np.repeat(w, 2, axis=-1)[:, :, None, :]
            H = JTw @ J + prior  # (Y, F, n_x, n_x)
            g = -(JTw @ c[..., None])
            x = np.linalg.solve(H, g)[..., 0]  # (Y, F, n_x)
            r = (c + (J @ x[..., None])[..., 0]).reshape(Y, F, K, 2)  # m
            depth = np.maximum(np.linalg.norm(x[..., :3] - origin, axis=-1), 0.5)
            scale2 = (focal / depth / REPROJECTION_SCALE_PX) ** 2
            e2 = np.sum(r * r, axis=-1) * scale2[..., None]
            w = w_conf[None] * scale2[..., None] / (1.0 + e2)
        floating = np.sum(x[..., 3:] ** 2, axis=(-1, -2)) / FLOATING_SIGMA_M**2
        return np.einsum("fk,yfk->y", w_conf, np.log1p(e2)) + floating

    grid = np.deg2rad(np.arange(0.0, 360.0, GRID_STEP_DEG))
    curve = cost(grid)
    yaw, curvature, best = _refine(cost, float(grid[np.argmin(curve)]), GRID_STEP_DEG,
                                   REFINE_STEP_DEG)
    away = np.abs(np.angle(np.exp(1j * (grid - yaw)))) > np.deg2rad(MARGIN_AWAY_DEG)
    margin = float(curve[away].min() / max(best, 1e-12)) if away.any() else 1.0
    sigma = float(np.rad2deg(1.0 / np.sqrt(curvature))) if curvature > 0 else float("inf")
    return CameraHeading(yaw, margin, sigma, int(F), tuple(names[k] for k in usable),
                         (float(t_cam[frames[0]]), float(t_cam[frames[-1]])),
                         np.rad2deg(grid), curve, motion_deg)


def _refine(cost, x0: float, half_deg: float, step_deg: float) -> tuple[float, float, float]:
    """The minimum of cost (a function of an array of angles, rad) on a grid of ``step_deg``
    within ``half_deg`` of x0, refined by a parabola: (x rad wrapped, curvature per rad^2
    (0 if none), cost there)."""
    xs = x0 + np.deg2rad(np.arange(-half_deg, half_deg + 1e-9, step_deg))
    c = cost(xs)
    j = int(np.clip(np.argmin(c), 1, len(xs) - 2))
    c0, c1, c2 = c[j - 1:j + 2]
    h = np.deg2rad(step_deg)
    curvature = (c0 - 2.0 * c1 + c2) / h**2
    shift = float(np.clip(0.5 * (c0 - c2) / (c0 - 2.0 * c1 + c2), -1.0, 1.0)) if curvature > 0 \
        else 0.0
    return (float(np.angle(np.exp(1j * (xs[j] + shift * h)))), float(max(curvature, 0.0)),
            float(c1 - 0.25 * (c0 - c2) * shift))
