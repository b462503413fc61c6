"""The rerun timeline: every frame, every term, every failure, laid out to answer "why did this
second go wrong" at a glance. The only module that imports rerun. ``docs/timeline.md`` shows it.

Entity paths mirror the frame tree (``world`` is z up):

- ``world/floor``: a grid over where the subject goes (lines of constant on-screen width).
- ``world/<camera>``: its pose and pinhole; ``world/<camera>/video`` the video the detections
  come from (``AssetVideo`` with a ``VideoFrameReference`` per frame) or, for a container rerun
  cannot read, ``world/<camera>/image`` (reduced JPEG frames); ``world/<camera>/<method>/``
  ``detections``, ``outliers``, ``model`` (reprojected keypoints) and ``model_bones``.
- ``world/<method>/``: ``skeleton`` (bones) and ``joints``, ``smoothed`` (fixed-lag),
  ``pelvis`` (what the 3D view follows), ``imus``, ``contacts``, ``ankle_targets`` and
  ``ankle_rays``, ``root_uncertainty`` (``run --uncertainty``: the 2-sigma ellipsoid of the
  root position); ``world/truth/skeleton``.
- ``plots/error_cm/<method>`` (and ``<method>-smoothed``): the error against the truth, every
  method on one plot; ``plots/solve_ms/<method>``; ``plots/cost/<method>/<term>`` (log10);
  ``plots/contact/<method>/{left,right,lower_foot}``; ``plots/flags/<method>/<flag>`` (one
  lane per flag, a point where it is on); ``plots/root_sigma_cm/<method>``.
- ``log/<method>``: one text row per flag episode ("frames 91-140 (3.03-4.67 s):
  no_keypoints"); ``legend``: which colour is which method.

Each method has one colour (``COLORS``), the same in the 3D view, the 2D view and the plots.
Two timelines: ``frame`` (sequence) and ``time`` (duration, the recording's frame times). Long
series go in with ``send_columns``.

Sinks: every stream gets all of its sinks at once, before its first log call (rerun sends a
sink only what is logged after it is set): the ``.rrd`` file and, when asked, a live viewer,
spawned here (``spawn``) or already running at a gRPC URL (``connect``). ``write_timeline``
writes a whole take; :class:`TimelineStream` writes one frame at a time (the live estimator).
"""

from __future__ import annotations

import colorsys
import os
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
from fgposer.body.kinematics import lowest_point
from fgposer.camera import Camera, ray_plane_z
from fgposer.errors import FgposerError
from fgposer.estimator.results import root_sigma_cm, truth_frames
from fgposer.estimator.run import Estimate, FrameResult
from fgposer.factors import registry
from fgposer.flags import FLAG_NAMES
from fgposer.geometry import matrix_to_quat_wxyz
from fgposer.metrics import per_frame_mpjpe_cm
from fgposer.recording import KeypointTrack, Recording

# one colour per method, the same everywhere (Okabe-Ito's colour-blind-safe hues); the truth
# is thin and grey
COLORS = {"truth": (150, 150, 150), "imu-only": (0, 158, 115), "no-contact": (230, 159, 0),
          "full-w1": (204, 121, 167), "full": (213, 94, 0), "fixed-lag": (0, 114, 178)}
SPARE_COLORS = [(86, 180, 233), (240, 228, 66), (120, 80, 40), (255, 255, 255)]
# the term costs' colours, the same for every method, by the term's place in the registry:
# these first (matplotlib's tab10, the first ten terms' colours as they always were), then
# term_color's generated hues for any further term
TERM_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
               (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
# beyond TERM_COLORS: hues a golden angle apart (no two of any number of them the same, and
# the next as far as it can be from the last), at tab10's typical saturation and value
GOLDEN_HUE_STEP = (5 ** 0.5 - 1) / 2  # of a turn
GENERATED_SATURATION, GENERATED_VALUE = 0.65, 0.8
BONE_RADIUS_M = {"online": 0.012, "smoothed": 0.008, "truth": 0.005}
JOINT_RADIUS_M = 0.018
GRID_STEP_M = 0.5
GRID_MARGIN_M = 2.0  # beyond the farthest the subject goes
GRID_MAX_HALF_M = 50.0  # a diverged estimate must not make the grid absurd
EYE_DISTANCE_M = 3.5  # the 3D view's eye from the pelvis, 30 deg up, 45 deg off the camera
RAY_BEFORE_M, RAY_AFTER_M = 0.6, 0.3  # the ankle rays drawn around their cut at ankle height
UI_THIN, UI_MEDIUM = rr.Radius.ui_points(0.6), rr.Radius.ui_points(1.2)
VIDEO_JPEG_WIDTH_PX = 640  # the fallback's frames (a container rerun's video asset cannot read)
VIDEO_JPEG_QUALITY = 70
# 2D bones between landmarks, drawn where the layout has both ends
LIMBS_2D = [("l_shoulder", "r_shoulder"), ("l_hip", "r_hip"), ("l_shoulder", "l_hip"),
            ("r_shoulder", "r_hip"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"),
            ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("l_hip", "l_knee"),
            ("l_knee", "l_ankle"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"),
            ("l_ankle", "l_heel"), ("l_ankle", "l_big_toe"), ("r_ankle", "r_heel"),
            ("r_ankle", "r_big_toe"), ("nose", "l_eye"), ("nose", "r_eye")]
VIEWER_PORT = 9876  # where a spawned viewer listens (rerun's default)
VIEWER_START_S = 20.0  # a spawned viewer must listen within this
LIVE_FLUSH_S = 60.0  # a live viewer must have taken everything within this at the end


def method_colors(methods: list[str]) -> dict[str, tuple[int, int, int]]:
    """Each method's colour: ``COLORS`` for ours, spare colours in turn for any other."""
    spare = iter(SPARE_COLORS * (1 + len(methods) // len(SPARE_COLORS)))
    return {m: COLORS[m] if m in COLORS else next(spare) for m in methods}


def _color(name: str) -> tuple[int, int, int]:
    return COLORS.get(name, SPARE_COLORS[0])


def _darker(color, factor: float = 0.6) -> tuple[int, int, int]:
    return tuple(int(factor * c) for c in color)


def _lighter(color, share: float = 0.5) -> tuple[int, int, int]:
    return tuple(int(c + share * (255 - c)) for c in color)


def _indexes(frames: np.ndarray, t_s: np.ndarray):
    return [rr.TimeColumn("frame", sequence=frames), rr.TimeColumn("time", duration=t_s)]


# ------------------------------------------------------------------ the static context


def _floor(stream, centre_xy: np.ndarray, half_m: float) -> None:
    """A floor grid of GRID_STEP_M squares around ``centre_xy`` (2,), ``half_m`` each way."""
    half = min(GRID_MAX_HALF_M, GRID_STEP_M * np.ceil(half_m / GRID_STEP_M))
    c = GRID_STEP_M * np.round(np.asarray(centre_xy, float) / GRID_STEP_M)
    ticks = np.arange(-half, half + 1e-9, GRID_STEP_M)
    lines = [[[c[0] + x, c[1] - half, 0.0], [c[0] + x, c[1] + half, 0.0]] for x in ticks]
    lines += [[[c[0] - half, c[1] + y, 0.0], [c[0] + half, c[1] + y, 0.0]] for y in ticks]
    stream.log("world/floor", rr.LineStrips3D(lines, colors=(80, 80, 80), radii=UI_THIN),
               static=True)


def _static_context(stream: rr.RecordingStream, cameras: dict[str, Camera],
                    centre_xy=(0.0, 0.0), half_m: float = 5.0) -> None:
    stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _floor(stream, np.asarray(centre_xy, float), half_m)
    for name, cam in cameras.items():
        stream.log(f"world/{name}", rr.Transform3D(translation=cam.position_world,
                                                   mat3x3=cam.R_cam_world.T), static=True)
        stream.log(f"world/{name}", rr.Pinhole(image_from_camera=cam.K,
                                               resolution=[cam.width_px, cam.height_px],
                                               camera_xyz=rr.ViewCoordinates.RDF,
                                               image_plane_distance=0.5),
                   static=True)


def _legend(stream, colors: dict[str, tuple[int, int, int]], smoothed: set[str],
            truth: bool) -> int:
    """The legend view's content: one labelled swatch per method (and its smoothed shade, and
    the truth); returns the number of rows."""
    rows = [(m, c) for m, c in colors.items()]
    rows += [(f"{m} smoothed", _darker(colors[m])) for m in colors if m in smoothed]
    if truth:
        rows.append(("truth", COLORS["truth"]))
    stream.log("legend", rr.Points2D([[0.0, float(i)] for i in range(len(rows))],
                                     colors=[c for _, c in rows], radii=0.3,
                                     labels=[n for n, _ in rows], show_labels=True),
               static=True)
    return len(rows)


def _series_style(stream, path: str, name: str, color, width: float = 1.5) -> None:
    stream.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def _lane_style(stream, path: str, name: str, color) -> None:
    stream.log(path, rr.SeriesPoints(colors=[color], names=[name], markers=["square"],
                                     marker_sizes=[2.5]), static=True)


# ------------------------------------------------------------------ 3D


def _bones(skel: Skeleton) -> np.ndarray:
    """(B, 2) joint indices of each bone (child, parent)."""
    return np.array([(j, int(p)) for j, p in enumerate(skel.parents) if p >= 0])


def _skeleton(stream, path: str, skel: Skeleton, joints: np.ndarray, t_s: np.ndarray, color,
              radius: float, frames: np.ndarray | None = None,
              joint_path: str | None = None) -> None:
    """Skeletons (F, J, 3) at ``frames`` (default 0..F-1) and their times ``t_s`` (F,): bones
    as line strips of ``radius`` m at ``path``, and joints as points at ``joint_path``."""
    F = joints.shape[0]
    frames = np.arange(F) if frames is None else frames
    bones = _bones(skel)
    B = len(bones)
    strips = joints[:, bones].reshape(F * B, 2, 3)  # (F*B, 2, 3)
    stream.send_columns(path, indexes=_indexes(frames, t_s), columns=rr.LineStrips3D.columns(
        strips=strips, radii=np.full(F * B, radius, np.float32),
        colors=np.tile(np.array(color, dtype=np.uint8), (F * B, 1))).partition([B] * F))
    if joint_path is not None:
        J = joints.shape[1]
        stream.send_columns(joint_path, indexes=_indexes(frames, t_s),
                            columns=rr.Points3D.columns(
                                positions=joints.reshape(-1, 3),
                                radii=np.full(F * J, JOINT_RADIUS_M, np.float32),
                                colors=np.tile(np.array(color, dtype=np.uint8), (F * J, 1)),
                            ).partition([J] * F))


def _pelvis(stream, path: str, p: np.ndarray, t_s: np.ndarray, color,
            frames: np.ndarray | None = None) -> None:
    """The root position (F, 3): what the 3D view follows."""
    frames = np.arange(len(p)) if frames is None else frames
    stream.send_columns(path, indexes=_indexes(frames, t_s), columns=rr.Points3D.columns(
        positions=p, radii=np.full(len(p), 0.03, np.float32),
        colors=np.tile(np.array(color, np.uint8), (len(p), 1))).partition([1] * len(p)))


def _log_skeletons(stream, est: Estimate, pose, smooth, color) -> None:
    """The online skeleton and its pelvis, and the smoothed one (darker, ``smooth``: its
    forward kinematics) when there is one."""
    name, skel, t_s = est.method, est.skeleton, est.t_s
    _skeleton(stream, f"world/{name}/skeleton", skel, pose.p_world_joint, t_s, color,
              BONE_RADIUS_M["online"], joint_path=f"world/{name}/joints")
    _pelvis(stream, f"world/{name}/pelvis", pose.p_world_joint[:, 0], t_s, color)
    if smooth is not None:
        _skeleton(stream, f"world/{name}/smoothed", skel, smooth.p_world_joint, t_s,
                  _darker(color), BONE_RADIUS_M["smoothed"])


def _log_imu_frames(stream, est: Estimate, pose, frames: np.ndarray) -> None:
    """Each IMU's measured frame (red x, green y, blue z), drawn on its bone at the assumed
    sensor position."""
    name, t_s, meas = est.method, est.t_s, est.measurements
    if meas is None or not len(meas.sensors):
        return
    p = pose.points_world(meas.imu_segments, meas.imu_offsets)[frames]  # (f, N, 3)
    R = np.nan_to_num(meas.R_world_bone[frames])  # (f, N, 3, 3), zeros where missing
    n = len(meas.sensors)
    vectors = 0.08 * np.swapaxes(R, -1, -2).reshape(len(frames), n * 3, 3)
    origins = np.repeat(p, 3, axis=1)
    colors = np.tile(np.array([[230, 60, 60], [60, 200, 60], [60, 90, 230]], np.uint8),
                     (len(frames) * n, 1))
    stream.send_columns(f"world/{name}/imus", indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Arrows3D.columns(
                            origins=origins.reshape(-1, 3), vectors=vectors.reshape(-1, 3),
                            colors=colors, radii=np.full(len(origins.reshape(-1, 3)), 0.004,
                                                         np.float32),
                        ).partition([3 * n] * len(frames)))


def _log_contacts(stream, est: Estimate, pose, frames: np.ndarray) -> None:
    """Contact points: each foot's lowest sole point, sized by the contact weight (confidence
    x lower foot); and the contact plot (both confidences and the lower-foot switch)."""
    name, skel, t_s = est.method, est.skeleton, est.t_s
    conf = est.diagnostics.get("contact_confidence")
    lower = est.diagnostics.get("lower_foot")
    if conf is None:
        return
    soles = np.stack([pose.points_world(*skel.sole_points(s)) for s in ("l", "r")], axis=1)
    low = lowest_point(soles)[1]
    weight = conf * lower
    stream.send_columns(f"world/{name}/contacts", indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Points3D.columns(
                            positions=low[frames].reshape(-1, 3),
                            radii=(0.012 + 0.04 * weight[frames]).reshape(-1),
                            colors=np.tile(np.array([250, 200, 40], np.uint8),
                                           (2 * len(frames), 1))).partition(
                            [2] * len(frames)))
    _log_contact_plots(stream, name, conf, lower, t_s)


def _log_contact_plots(stream, name: str, conf, lower, t_s, frames=None) -> None:
    base = f"plots/contact/{name}"
    for g, side in enumerate(("left", "right")):
        _scalars(stream, f"{base}/{side}", np.asarray(conf)[:, g], t_s, frames)
    # the lower foot as one series: 0 the left, 1 the right
    _scalars(stream, f"{base}/lower_foot", np.asarray(lower)[:, 1], t_s, frames)


def _log_ankle_targets(stream, rec: Recording, est: Estimate, pose, frames: np.ndarray,
                       cam_name: str, uv: np.ndarray, kp_conf: np.ndarray) -> None:
    """One camera's ankle rays, cut at the model's ankle height (the targets, sized by the
    contact weight) and drawn from RAY_BEFORE_M in front of the cut to RAY_AFTER_M behind it:
    the line along which one camera cannot tell depth."""
    name, skel, t_s, meas = est.method, est.skeleton, est.t_s, est.measurements
    cam = rec.cameras[cam_name]
    layout = LAYOUTS[meas.layout[cam_name]]
    conf = est.diagnostics.get("contact_confidence")
    lower = est.diagnostics.get("lower_foot")
    ankles = [layout.landmarks.index(f"{s}_ankle") for s in ("l", "r")]
    targets = np.zeros((len(frames), 2, 3))
    dirs_all = np.zeros((len(frames), 2, 3))
    for g, k in enumerate(ankles):
        ok = np.isfinite(uv[frames, k]).all(axis=1) & (kp_conf[frames, k] > 0)
        if ok.any():
            origin, dirs = cam.pixel_to_ray(uv[frames[ok], k])
            h = pose.p_world_joint[frames[ok], skel.joint_index(("l", "r")[g] + "_ankle"), 2]
            cut, _, valid = ray_plane_z(origin, dirs, h)
            rows = np.flatnonzero(ok)[valid]
            targets[rows, g] = cut[valid]
            dirs_all[rows, g] = np.asarray(dirs)[valid]
    weight = (conf * lower)[frames] if conf is not None else np.ones((len(frames), 2))
    hit = targets[..., 2] != 0
    stream.send_columns(f"world/{name}/ankle_targets",
                        indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Points3D.columns(
                            positions=targets.reshape(-1, 3),
                            radii=np.where(hit, 0.01 + 0.03 * weight, 0.0).reshape(-1),
                            colors=np.tile(np.array([255, 120, 0], np.uint8),
                                           (2 * len(frames), 1))).partition(
                            [2] * len(frames)))
    rays = np.stack([targets - RAY_BEFORE_M * dirs_all, targets + RAY_AFTER_M * dirs_all],
                    axis=2)  # (f, 2, 2, 3)
    n = hit.sum(axis=1)
    stream.send_columns(f"world/{name}/ankle_rays", indexes=_indexes(frames, t_s[frames]),
                        columns=rr.LineStrips3D.columns(
                            strips=rays[hit], radii=np.full(int(n.sum()), UI_MEDIUM,
                                                            np.float32),
                            colors=np.tile(np.array([255, 120, 0], np.uint8),
                                           (int(n.sum()), 1))).partition(n))


def _log_root_uncertainty(stream, est: Estimate, frames: np.ndarray, color) -> None:
    """The 2-sigma ellipsoid of the root position (``run --uncertainty``), at the smoothed
    root (the online one for a per-frame method), and its size as a plot, cm."""
    cov = est.root_cov
    if cov is None:
        return
    name, t_s = est.method, est.t_s
    T = est.T_smoothed if est.T_smoothed is not None else est.T_online
    cov = np.asarray(cov, float)
    _scalars(stream, f"plots/root_sigma_cm/{name}", root_sigma_cm(cov), t_s)
    sel = frames[np.isfinite(cov[frames]).all(axis=(1, 2))]
    if not len(sel):
        return
    w, R = np.linalg.eigh(0.5 * (cov[sel] + np.swapaxes(cov[sel], 1, 2)))
    evals = np.clip(w, 0.0, None)
    R[np.linalg.det(R) < 0, :, 2] *= -1.0  # a rotation, for the quaternion
    quats = _matrix_to_xyzw(R)
    stream.send_columns(f"world/{name}/root_uncertainty", indexes=_indexes(sel, t_s[sel]),
                        columns=rr.Ellipsoids3D.columns(
                            centers=T[sel, :3, 3], half_sizes=2.0 * np.sqrt(evals),
                            quaternions=quats,
                            colors=np.tile(np.array([*_lighter(color), 220], np.uint8),
                                           (len(sel), 1)),
                            line_radii=np.full(len(sel), rr.Radius.ui_points(1.0), np.float32),
                        ).partition([1] * len(sel)))


def _matrix_to_xyzw(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) quaternions (x, y, z, w), as rerun takes them."""
    q = matrix_to_quat_wxyz(R)
    return np.concatenate([q[:, 1:], q[:, :1]], axis=1)


# ------------------------------------------------------------------ 2D


def _limbs_2d(layout) -> np.ndarray:
    index = {name: k for k, name in enumerate(layout.landmarks)}
    return np.array([(index[a], index[b]) for a, b in LIMBS_2D if a in index and b in index],
                    dtype=int).reshape(-1, 2)


def _log_camera_2d(stream, rec: Recording, est: Estimate, pose, frames: np.ndarray,
                   cam_name: str, uv: np.ndarray, kp_conf: np.ndarray, color) -> None:
    """One camera's view: detections coloured by confidence x biweight (green trusted, red
    not), rejected outliers ringed in magenta, the model's reprojected keypoints and bones in
    the method's colour."""
    name, skel, t_s, meas = est.method, est.skeleton, est.t_s, est.measurements
    F = len(t_s)
    cam = rec.cameras[cam_name]
    layout = LAYOUTS[meas.layout[cam_name]]
    w = est.diagnostics.get(f"biweight/{cam_name}", np.ones_like(kp_conf))
    model = pose.points_world(*skel.keypoints(layout.name))  # (F, K, 3)
    uv_model, _ = cam.project(model.reshape(-1, 3))
    uv_model = uv_model.reshape(F, layout.n, 2)
    K = layout.n
    score = np.clip(kp_conf * w, 0.0, 1.0)
    colors = np.stack([255 * (1 - score), 255 * score, 60 + 0 * score], axis=-1)
    seen = np.isfinite(uv).all(axis=-1) & (kp_conf > 0)
    base = f"world/{cam_name}/{name}"
    sel = seen[frames]  # only what was detected (a placeholder far away would zoom out)
    idx = _indexes(frames, t_s[frames])
    stream.send_columns(f"{base}/detections", indexes=idx, columns=rr.Points2D.columns(
        positions=uv[frames][sel], colors=colors[frames][sel].astype(np.uint8),
        radii=np.full(int(sel.sum()), rr.Radius.ui_points(3.0), np.float32),
    ).partition(sel.sum(axis=1)))
    out = (seen & (w == 0))[frames]
    stream.send_columns(f"{base}/outliers", indexes=idx, columns=rr.Points2D.columns(
        positions=uv[frames][out], radii=np.full(int(out.sum()), rr.Radius.ui_points(6.0),
                                                 np.float32),
        colors=np.tile(np.array([255, 0, 255, 110], np.uint8), (int(out.sum()), 1)),
    ).partition(out.sum(axis=1)))
    stream.send_columns(f"{base}/model", indexes=idx, columns=rr.Points2D.columns(
        positions=uv_model[frames].reshape(-1, 2),
        colors=np.tile(np.array(color, np.uint8), (K * len(frames), 1)),
        radii=np.full(K * len(frames), rr.Radius.ui_points(2.0), np.float32),
    ).partition([K] * len(frames)))
    limbs = _limbs_2d(layout)
    if len(limbs):
        L = len(limbs)
        strips = uv_model[frames][:, limbs].reshape(-1, 2, 2)
        stream.send_columns(f"{base}/model_bones", indexes=idx, columns=rr.LineStrips2D.columns(
            strips=strips, radii=np.full(len(strips), rr.Radius.ui_points(1.0), np.float32),
            colors=np.tile(np.array(color, np.uint8), (len(strips), 1))).partition(
            [L] * len(frames)))


def _video_times_ns(track: KeypointTrack, t_s: np.ndarray, frame_ns: np.ndarray) -> np.ndarray:
    """For each frame time ``t_s`` (F,), the presentation time, ns, of the video frame taken
    then (the nearest of the video's ``frame_ns``), or -1 where the video has none within half
    a frame."""
    want = np.round((np.asarray(t_s, float) - track.video_offset_s) * 1e9).astype(np.int64)
    if not len(frame_ns):
        return np.full(len(want), -1, np.int64)
    i = np.clip(np.searchsorted(frame_ns, want), 1, len(frame_ns) - 1) if len(frame_ns) > 1 \
        else np.zeros(len(want), int)
    if len(frame_ns) > 1:
        i = np.where(np.abs(frame_ns[i - 1] - want) <= np.abs(frame_ns[i] - want), i - 1, i)
        half = 0.5 * float(np.median(np.diff(frame_ns)))
    else:
        half = 0.5e9 / 30.0
    pick = frame_ns[i]
    return np.where(np.abs(pick - want) <= half + 1, pick, -1)


def _log_video(stream, cam_name: str, track: KeypointTrack, t_s: np.ndarray,
               frames: np.ndarray) -> str | None:
    """The camera's video under its detections, at the frames ``frames`` of ``t_s``. Returns
    what was logged ("video", "jpeg") or None, with a warning saying why, when the video is
    gone or unreadable."""
    if track.video is None:
        return None
    path = Path(track.video)
    if not path.is_file():
        warnings.warn(f"camera {cam_name}: its video {path} is not there; the timeline's "
                      f"camera view shows the detections without it", RuntimeWarning,
                      stacklevel=3)
        return None
    try:
        asset = rr.AssetVideo(path=path)
        frame_ns = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
    except Exception:  # noqa: BLE001 - rerun raises plain errors for containers it cannot read
        return _log_video_jpeg(stream, cam_name, track, t_s, frames)
    entity = f"world/{cam_name}/video"
    stream.log(entity, asset, static=True)
    ns = _video_times_ns(track, t_s[frames], frame_ns)
    ok = ns >= 0
    if ok.any():
        stream.send_columns(entity, indexes=_indexes(frames[ok], t_s[frames][ok]),
                            columns=rr.VideoFrameReference.columns_nanos(ns[ok]))
    return "video"


def _log_video_jpeg(stream, cam_name: str, track: KeypointTrack, t_s: np.ndarray,
                    frames: np.ndarray) -> str | None:
    """The fallback: the video's frames reduced to VIDEO_JPEG_WIDTH_PX and logged as JPEG
    images, scaled back onto the camera's pixels."""
    import cv2

    cap = cv2.VideoCapture(str(track.video))
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        if not cap.isOpened() or not np.isfinite(fps) or fps <= 0:
            warnings.warn(f"camera {cam_name}: neither rerun nor OpenCV reads its video "
                          f"{track.video}; the camera view shows the detections without it",
                          RuntimeWarning, stacklevel=4)
            return None
        want = np.round((t_s[frames] - track.video_offset_s) * fps).astype(int)
        index, logged = 0, 0
        for f, n in zip(frames, want, strict=True):
            if n < index:
                continue
            while index <= n:
                ok, image = cap.read()
                index += 1
                if not ok:
                    return "jpeg" if logged else None
            h, w = image.shape[:2]
            scale = VIDEO_JPEG_WIDTH_PX / w
            small = cv2.resize(image, (VIDEO_JPEG_WIDTH_PX, max(1, round(h * scale))),
                               interpolation=cv2.INTER_AREA)
            ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY,
                                                    VIDEO_JPEG_QUALITY])
            stream.set_time("frame", sequence=int(f))
            stream.set_time("time", duration=float(t_s[f]))
            stream.log(f"world/{cam_name}/image", rr.Transform3D(scale=[1.0 / scale] * 3),
                       rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
            logged += 1
    finally:
        cap.release()
    return "jpeg" if logged else None


# ------------------------------------------------------------------ plots and flags


def _scalars(stream, path: str, values, t_s: np.ndarray,
             frames: np.ndarray | None = None) -> None:
    """The finite ``values`` (F,) at ``frames`` (default 0..F-1) and their times ``t_s``."""
    values = np.asarray(values, dtype=float)
    frames = np.arange(len(values)) if frames is None else np.asarray(frames)
    t_s = np.asarray(t_s, dtype=float)
    ok = np.isfinite(values)
    stream.send_columns(path, indexes=_indexes(frames[ok], t_s[ok]),
                        columns=rr.Scalars.columns(scalars=values[ok]))


def term_color(k: int) -> tuple[int, int, int]:
    """The colour of the k-th term (k >= 0): ``TERM_COLORS`` first, then a new hue for each
    further term."""
    if k < len(TERM_COLORS):
        return TERM_COLORS[k]
    hue = ((k - len(TERM_COLORS)) * GOLDEN_HUE_STEP) % 1.0
    rgb = colorsys.hsv_to_rgb(hue, GENERATED_SATURATION, GENERATED_VALUE)
    return tuple(int(round(255 * c)) for c in rgb)


def _term_color(term: str) -> tuple[int, int, int]:
    """A term's colour by its place in the registry; a term the registry does not have (a
    result written with a plug-in) gets one past the registry's, from its name."""
    names = list(registry.names())
    k = names.index(term) if term in names else len(names) + sum(map(ord, term))
    return term_color(k)


def _log_plots(stream, rec: Recording, est: Estimate, pose, smooth, color) -> None:
    """The method's series: the error against the truth (and smoothed), the solve time, the
    term costs (log10)."""
    name, t_s = est.method, est.t_s
    for term, cost in est.costs.items():
        if np.any(cost):
            path = f"plots/cost/{name}/{term}"
            _series_style(stream, path, term, _term_color(term))
            with np.errstate(divide="ignore"):
                _scalars(stream, path, np.log10(np.where(cost > 0, cost, np.nan)), t_s)
    _series_style(stream, f"plots/solve_ms/{name}", name, color)
    _scalars(stream, f"plots/solve_ms/{name}", est.solve_ms, t_s)
    if rec.truth is not None:
        idx = truth_frames(rec, t_s)
        truth = rec.truth.joint_positions_world[idx]
        _series_style(stream, f"plots/error_cm/{name}", name, color)
        _scalars(stream, f"plots/error_cm/{name}",
                 per_frame_mpjpe_cm(pose.p_world_joint, truth), t_s)
        if smooth is not None:
            path = f"plots/error_cm/{name}-smoothed"
            _series_style(stream, path, f"{name} smoothed", _darker(color), 1.0)
            _scalars(stream, path, per_frame_mpjpe_cm(smooth.p_world_joint, truth), t_s)
    if est.root_cov is not None:
        _series_style(stream, f"plots/root_sigma_cm/{name}", name, color)


def _contact_styles(stream, name: str) -> None:
    base = f"plots/contact/{name}"
    _series_style(stream, f"{base}/left", "left confidence", (60, 160, 255))
    _series_style(stream, f"{base}/right", "right confidence", (255, 90, 90))
    _series_style(stream, f"{base}/lower_foot", "lower foot (0 left, 1 right)",
                  (200, 200, 200), 1.0)


LANE_STEP = 0.15  # the methods' points on one flag's lane, side by side


def _flag_bits() -> list[tuple[int, str]]:
    return sorted(FLAG_NAMES.items())


def flag_episodes(flags: np.ndarray) -> list[tuple[int, int, str]]:
    """Each flag's episodes in a take's ``flags`` (F,): (first frame, last frame, name), in
    the order they start (one flag's bit on from the first to the last frame)."""
    flags = np.asarray(flags, dtype=np.int64)
    out = []
    for bit, label in _flag_bits():
        on = (flags & bit) != 0
        edges = np.diff(np.r_[0, on.astype(np.int8), 0])
        out += [(int(a), int(b) - 1, label) for a, b in
                zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)]
    return sorted(out)


def _episode_text(first: int, last: int, t_first: float, t_last: float, label: str) -> str:
    """A flag episode's row: its first and last frame, their times and its length."""
    if first == last:
        return f"frame {first} ({t_first:.2f} s): {label}"
    return f"frames {first}-{last} ({t_first:.2f}-{t_last:.2f} s, " \
           f"{last - first + 1} frames): {label}"


def flag_lanes() -> str:
    """The flags plot's key: lane n is the n-th flag ("1 no_keypoints, 2 sensor_missing, ...")."""
    return ", ".join(f"{n} {label}" for n, (_, label) in enumerate(_flag_bits(), 1))


def _log_flags(stream, est: Estimate, color, offset: float = 0.0) -> None:
    """Flags as state: one text row per episode of each flag (at its first frame), and on the
    flags plot a point wherever it is on, at the flag's lane (1, 2, ... in bit order, plus
    ``offset`` per method) in the method's colour."""
    name, t_s = est.method, np.asarray(est.t_s, float)
    for first, last, label in flag_episodes(est.flags):
        stream.set_time("frame", sequence=first)
        stream.set_time("time", duration=float(t_s[first]))
        text = _episode_text(first, last, t_s[first], t_s[last], label)
        stream.log(f"log/{name}", rr.TextLog(f"{name}: {text}", level=rr.TextLogLevel.WARN))
    for lane, (bit, label) in enumerate(_flag_bits(), 1):
        on = (np.asarray(est.flags) & bit) != 0
        if on.any():
            path = f"plots/flags/{name}/{label}"
            _lane_style(stream, path, f"{name}: {label}", color)
            _scalars(stream, path, np.where(on, lane + offset, np.nan), t_s)


def _log_estimate(stream, rec: Recording, est: Estimate, stride: int, color,
                  offset: float = 0.0) -> None:
    """One estimate on the timeline: skeletons, IMU frames, contacts, every camera's 2D view
    and ankle rays, plots, flags and uncertainty (every ``stride``-th frame for the 3D/2D
    drawings other than the skeletons)."""
    pose = forward_kinematics(est.skeleton, est.T_online, est.q_online)
    smooth = None if est.T_smoothed is None else forward_kinematics(
        est.skeleton, est.T_smoothed, est.q_smoothed)
    frames = np.arange(0, len(est.t_s), stride)
    _log_skeletons(stream, est, pose, smooth, color)
    _log_imu_frames(stream, est, pose, frames)
    _contact_styles(stream, est.method)
    _log_contacts(stream, est, pose, frames)
    if est.measurements is not None:
        F = len(est.t_s)  # a partial estimate (interrupted) covers the recording's first F
        for cam_name, (uv, kp_conf) in est.measurements.keypoints.items():
            uv, kp_conf = uv[:F], kp_conf[:F]
            _log_camera_2d(stream, rec, est, pose, frames, cam_name, uv, kp_conf, color)
            _log_ankle_targets(stream, rec, est, pose, frames, cam_name, uv, kp_conf)
    _log_plots(stream, rec, est, pose, smooth, color)
    _log_flags(stream, est, color, offset)
    _log_root_uncertainty(stream, est, frames, color)


# ------------------------------------------------------------------ the layout


def _eye(target: np.ndarray, camera: Camera | None) -> np.ndarray:
    """Where the 3D view's eye starts: EYE_DISTANCE_M from ``target``, 30 deg up, 45 deg round
    from the real camera's side (so that depth along its rays shows as a sideways offset)."""
    if camera is not None:
        d = np.asarray(camera.position_world, float) - target
        azimuth = np.arctan2(d[1], d[0]) + np.deg2rad(45.0)
    else:
        azimuth = np.deg2rad(-60.0)
    up = np.deg2rad(30.0)
    return target + EYE_DISTANCE_M * np.array([np.cos(up) * np.cos(azimuth),
                                               np.cos(up) * np.sin(azimuth), np.sin(up)])


def _image_bounds(cam: Camera, uv: np.ndarray | None, video: bool) -> rrb.VisualBounds2D:
    """The camera view's bounds: the whole image with a video under it; else the detections'
    box (with a margin), so that the dots are not lost in an empty image."""
    if not video and uv is not None and np.isfinite(uv).any():
        lo, hi = np.nanpercentile(uv.reshape(-1, 2), [1, 99], axis=0)
        c, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * 1.3 + 20.0
        half = np.maximum(half, [half[1] * 16 / 9 * 0.6, half[0] * 9 / 16 * 0.6])
        return rrb.VisualBounds2D(x_range=[c[0] - half[0], c[0] + half[0]],
                                  y_range=[c[1] - half[1], c[1] + half[1]])
    return rrb.VisualBounds2D(x_range=[0, cam.width_px], y_range=[0, cam.height_px])


def _headroom(lo: float, hi: float, rows: int) -> tuple[float, float]:
    """A y range over data in [lo, hi] with room above it for a legend of ``rows`` entries in
    the top-left corner, so that the legend does not cover the data."""
    span = max(hi - lo, 1e-6)
    return lo - 0.05 * span, hi + span * (0.25 + 0.3 * rows)


def _series_range(values: list[np.ndarray]) -> tuple[float, float]:
    v = np.concatenate([np.asarray(x, float).ravel() for x in values] or [np.zeros(1)])
    v = v[np.isfinite(v)]
    return (float(v.min()), float(v.max())) if len(v) else (0.0, 1.0)


def _blueprint(cameras: dict[str, Camera], methods: list[str], *, truth: bool = False,
               follow: str | None = None, eye=None, look=None, bounds=None,
               uncertainty: bool = False, live: bool = False,
               cost_ranges: dict | None = None, n_flags: int = len(FLAG_NAMES),
               legend_rows: int = 2) -> rrb.Blueprint:
    """The layout: the 3D view (following ``follow``'s pelvis) over the legend and the flag
    episodes; beside it the camera views, the error against the truth, the flag lanes, the
    term costs per method and the solve time (tabs), and the contact per method (tabs). Each
    plot holds one quantity, with its unit in its name; where a plot has a legend, its y range
    leaves room above the data for it (``_headroom``)."""
    corner = rrb.components.Corner2D.LeftTop
    eye_controls = None
    if follow is not None:
        eye_controls = rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital, position=None if eye is None else list(map(float, eye)),
            look_target=None if look is None else list(map(float, look)), eye_up=[0, 0, 1],
            tracking_entity=f"world/{follow}/pelvis")
    hide_cams = [f"- world/{c}/**" for c in cameras]  # the 2D content stays in its view
    view3d = rrb.Spatial3DView(
        origin="world", name="3D (follows the pelvis)" if follow else "3D",
        contents=["+ world/**", *hide_cams, *[f"+ world/{c}" for c in cameras]],
        eye_controls=eye_controls, line_grid=False)
    cams = [rrb.Spatial2DView(origin=f"world/{c}", name=f"camera {c}",
                              visual_bounds=(bounds or {}).get(c)) for c in cameras]
    legend_off = rrb.PlotLegend(visible=False)
    plots = []
    if truth:
        plots.append(rrb.TimeSeriesView(origin="plots/error_cm",
                                        name="error against the truth, cm (MPJPE, global)",
                                        plot_legend=legend_off))
    plots.append(rrb.TimeSeriesView(
        origin="plots/flags", name=f"flags by lane: {flag_lanes()}",
        axis_y=rrb.ScalarAxis(range=(0.4, n_flags + 0.6), zoom_lock=True),
        plot_legend=legend_off))
    tabs = []
    for m in methods:
        lo, hi, rows = (cost_ranges or {}).get(m, (-3.0, 3.0, 6))
        tabs.append(rrb.TimeSeriesView(
            origin=f"plots/cost/{m}", name=f"{m}: term costs, log10",
            axis_y=rrb.ScalarAxis(range=_headroom(lo, hi, rows)), plot_legend=rrb.PlotLegend(
                corner)))
    tabs.append(rrb.TimeSeriesView(origin="plots/solve_ms", name="solve time, ms per frame",
                                   plot_legend=legend_off))
    if live:
        tabs.append(rrb.TimeSeriesView(origin="plots/latency_ms",
                                       name="latency, ms (sample to pose)",
                                       plot_legend=legend_off))
    if uncertainty:
        tabs.insert(0, rrb.TimeSeriesView(origin="plots/root_sigma_cm",
                                          name="root position sigma, cm (largest axis)",
                                          plot_legend=legend_off))
    active = methods.index(follow) if follow in methods else 0  # the followed method's tab
    plots.append(rrb.Tabs(*tabs, active_tab=active + (1 if uncertainty else 0)))
    plots.append(rrb.Tabs(*[rrb.TimeSeriesView(
        origin=f"plots/contact/{m}", name=f"{m}: contact, 0-1",
        axis_y=rrb.ScalarAxis(range=_headroom(0.0, 1.0, 3), zoom_lock=True),
        plot_legend=rrb.PlotLegend(corner)) for m in methods], active_tab=active))
    legend = rrb.Spatial2DView(
        origin="legend", name="legend", background=(20, 20, 20),
        visual_bounds=rrb.VisualBounds2D(x_range=[-0.6, 4.4],
                                         y_range=[-0.6, max(legend_rows, 3) - 0.4]))
    left = rrb.Vertical(
        view3d,
        rrb.Horizontal(legend, rrb.TextLogView(origin="log", name="flag episodes"),
                       column_shares=[1, 3]),
        row_shares=[4, 1])
    shares = [3] * len(cams) + ([2] if truth else []) + [1.5, 2, 2]
    right = rrb.Vertical(*cams, *plots, row_shares=shares)
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                         rrb.TimePanel(timeline="time", state="collapsed"),
                         collapse_panels=True)


def _extent(poses: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """The floor's centre (2,) and half size, m, to cover the roots in ``poses`` (F, 3) each."""
    p = np.concatenate([x[np.isfinite(x).all(axis=1)] for x in poses] or [np.zeros((1, 3))])
    if not len(p):
        return np.zeros(2), 5.0
    lo, hi = np.percentile(p[:, :2], [0.5, 99.5], axis=0)
    return 0.5 * (lo + hi), float(np.max(hi - lo) / 2 + GRID_MARGIN_M)


# ------------------------------------------------------------------ sinks and the live viewer


def _viewer_command() -> list[str]:
    """The rerun viewer installed with this rerun-sdk, found without PATH (``.venv/bin/fgposer``
    runs without the venv activated): the binary in the ``rerun_cli`` package (or
    ``RERUN_CLI_PATH``), else ``rerun`` beside ``sys.executable``, else on PATH, else
    ``python -m rerun``."""
    import importlib.util
    import shutil

    exe = "rerun.exe" if sys.platform == "win32" else "rerun"
    candidates = [Path(os.environ["RERUN_CLI_PATH"])] if os.environ.get("RERUN_CLI_PATH") else []
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        candidates.append(Path(spec.origin).parent / exe)
    candidates.append(Path(sys.executable).parent / exe)
    on_path = shutil.which("rerun")
    candidates += [Path(on_path)] if on_path else []
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    return [sys.executable, "-m", "rerun"]


def _listening(host: str, port: int, timeout_s: float = 1.0) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def start_viewer(port: int | None = None, timeout_s: float = VIEWER_START_S) -> str:
    """Spawn the rerun viewer listening on 127.0.0.1:``port`` (default ``VIEWER_PORT``), or
    reuse the one already there, and return its gRPC URL. It outlives this process. Raises
    FgposerError (one line) when it cannot start: no display, no executable, it exits or does
    not listen within ``timeout_s``."""
    port = VIEWER_PORT if port is None else int(port)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    if _listening("127.0.0.1", port):
        return url
    if sys.platform.startswith("linux") and not any(
            os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise FgposerError("cannot spawn the rerun viewer: no display (DISPLAY and "
                           "WAYLAND_DISPLAY are unset); run a viewer where there is one and "
                           "pass its URL to --connect, or open the .rrd later")
    cmd = [*_viewer_command(), "--port", str(port), "--bind", "127.0.0.1", "--expect-data-soon"]
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True,
                                env={**os.environ, "RERUN_APP_ONLY": "true"})
    except OSError as err:
        raise FgposerError(f"cannot spawn the rerun viewer {cmd[0]}: "
                           f"{err.strerror or err}") from None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is None and _listening("127.0.0.1", port, 0.2):
            time.sleep(0.5)  # it serves gRPC before it opens its window, which may still fail
        if proc.poll() is not None:
            raise FgposerError(f"the rerun viewer {cmd[0]} exited (code {proc.returncode}) "
                               f"as it started, see its message above; open the .rrd later, "
                               f"or connect to a viewer that runs (--connect)")
        if _listening("127.0.0.1", port, 0.2):
            return url
        time.sleep(0.1)
    proc.kill()
    raise FgposerError(f"the rerun viewer {cmd[0]} did not listen on 127.0.0.1:{port} within "
                       f"{timeout_s:g} s")


def viewer_url(spawn: bool = False, connect: str | None = None) -> str | None:
    """Where a live timeline goes: a viewer spawned now (``spawn``, see ``start_viewer``), or
    the running one at ``connect`` (a rerun gRPC URL such as
    ``rerun+http://127.0.0.1:9876/proxy``, or just a port on 127.0.0.1), checked to be
    listening; None for neither. Raises FgposerError (one line) when neither works. Call it
    before the work to fail early, then pass the URL on as ``connect``."""
    if spawn and connect:
        raise FgposerError("spawn a rerun viewer or connect to a running one, not both")
    if spawn:
        return start_viewer()
    if connect is None:
        return None
    url = str(connect).strip()
    if url.isdigit():
        url = f"rerun+http://127.0.0.1:{url}/proxy"
    try:
        rr.GrpcSink(url)  # rerun's own check of the URL
    except (RuntimeError, ValueError) as err:
        raise FgposerError(f"rerun viewer URL {connect!r}: {err}") from None
    parts = urlsplit(url)
    host = parts.hostname or "127.0.0.1"
    port = parts.port or (80 if parts.scheme == "rerun+http" else 443)
    if not _listening(host, port, 2.0):
        raise FgposerError(f"rerun viewer URL {url}: nothing listens on {host}:{port}; start "
                           f"a viewer there first (rerun), or spawn one (--spawn)")
    return url


def _open_stream(recording_id: str | None, path: Path | None,
                 url: str | None) -> rr.RecordingStream:
    """A recording stream with all of its sinks set at once, before anything is logged: the
    file at ``path`` and the live viewer at ``url`` get the same stream."""
    if path is None and url is None:
        raise FgposerError("the timeline goes nowhere: expected a .rrd path, spawn or connect")
    sinks = []
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(path))
    if url is not None:
        sinks.append(rr.GrpcSink(url))
    stream = rr.RecordingStream("fgposer", recording_id=recording_id)
    stream.set_sinks(*sinks)
    return stream


def _close_stream(stream: rr.RecordingStream, url: str | None) -> None:
    """Flush every sink and close them (the .rrd gets its footer). A live viewer that does not
    take everything within ``LIVE_FLUSH_S`` is a warning: the file is complete anyway."""
    try:
        if url is None:
            stream.flush()
        else:
            stream.flush(timeout_sec=LIVE_FLUSH_S)
    except RuntimeError as err:
        if url is None:
            raise
        warnings.warn(f"the rerun viewer at {url} did not get the whole timeline: {err}",
                      RuntimeWarning, stacklevel=3)
    stream.disconnect()


def _followed(methods: list[str]) -> str | None:
    """The method the 3D view follows: fixed-lag if it is there, else the first that uses the
    camera (imu-only drifts away), else the first."""
    if "fixed-lag" in methods:
        return "fixed-lag"
    return next((m for m in methods if m != "imu-only"), methods[0] if methods else None)


def write_timeline(path: str | Path | None, rec: Recording, estimates: list[Estimate],
                   stride: int = 1, spawn: bool = False,
                   connect: str | None = None) -> Path | None:
    """Write one .rrd with the recording's context (floor, cameras, their videos), the truth
    when it has one, and every estimate side by side on one timeline, in the layout of
    ``_blueprint``.

    With ``spawn`` or ``connect`` (see ``viewer_url``) a live viewer gets the same stream at the
    same time: its sink and the file's are set together before the first log call. ``path``
    None: the viewer only. Returns ``path``."""
    path = None if path is None else Path(path)
    url = viewer_url(spawn, connect)
    stream = _open_stream(f"{rec.name}", path, url)
    methods = [e.method for e in estimates]
    colors = method_colors(methods)
    t_s = np.asarray(estimates[0].t_s, float)
    truth = None
    if rec.truth is not None:
        truth = rec.truth.joint_positions_world[truth_frames(rec, t_s)]
    roots = [e.T_online[:, :3, 3] for e in estimates if e.method != "imu-only"] or \
        [e.T_online[:, :3, 3] for e in estimates]
    centre, half = _extent(roots + ([truth[:, 0]] if truth is not None else []))
    _static_context(stream, rec.cameras, centre, half)
    legend_rows = _legend(stream, colors,
                          {e.method for e in estimates if e.T_smoothed is not None},
                          truth is not None)
    if truth is not None:
        _skeleton(stream, "world/truth/skeleton", estimates[0].skeleton, truth, t_s,
                  COLORS["truth"], BONE_RADIUS_M["truth"])
    frames = np.arange(0, len(t_s), stride)
    videos = {}
    for cam_name, track in rec.keypoints.items():
        if cam_name in rec.cameras:
            videos[cam_name] = _log_video(stream, cam_name, track, t_s, frames)
    for k, est in enumerate(estimates):
        _log_estimate(stream, rec, est, stride, colors[est.method],
                      LANE_STEP * (k - 0.5 * (len(estimates) - 1)))
    follow = _followed(methods)
    est = estimates[methods.index(follow)]
    look = est.T_online[0, :3, 3] if len(est.t_s) else np.zeros(3)
    camera = next(iter(rec.cameras.values()), None)
    bounds = {}
    for cam_name, cam in rec.cameras.items():
        uv = None
        if est.measurements is not None and cam_name in est.measurements.keypoints:
            uv = est.measurements.keypoints[cam_name][0]
        bounds[cam_name] = _image_bounds(cam, uv, bool(videos.get(cam_name)))
    cost_ranges = {}
    for e in estimates:
        plotted = [c[c > 0] for c in e.costs.values() if np.any(c)]
        if plotted:
            logs = np.log10(np.concatenate(plotted))
            lo, hi = np.percentile(logs, [0.5, 99.5])
            cost_ranges[e.method] = (float(lo), float(hi), len(plotted))
    stream.send_blueprint(_blueprint(
        rec.cameras, methods, truth=truth is not None, follow=follow,
        eye=_eye(look, camera), look=look, bounds=bounds,
        uncertainty=any(e.root_cov is not None for e in estimates),
        cost_ranges=cost_ranges, legend_rows=legend_rows))
    _close_stream(stream, url)
    return path


class TimelineStream:
    """One method's timeline written as the estimate comes, frame by frame (the live
    estimator), to a .rrd and/or a live viewer.

    Opening it sets all sinks at once (``path``, and ``spawn`` or ``connect`` as for
    ``viewer_url``), then logs the static context (floor, cameras, legend) and the layout,
    whose 3D view follows this method's pelvis. Entity paths are ``write_timeline``'s:
    ``world/<method>/skeleton``, ``joints``, ``pelvis`` and ``smoothed``,
    ``plots/cost/<method>/<term>`` (log10), ``plots/solve_ms/<method>``,
    ``plots/latency_ms/<method>``, ``plots/contact/<method>/{left,right,lower_foot}``, the flag
    lanes ``plots/flags/<method>/<flag>``, and under ``log/<method>`` a row when a flag comes
    on and one for the whole episode when it goes off. ``close`` flushes and closes every
    sink; as a context manager it closes on exit::

        with viz.TimelineStream("live.rrd", cameras, skeleton, "full", spawn=True) as tl:
            for pose in online.poll():      # fgposer.live.LivePose
                tl.log_pose(pose)
    """

    def __init__(self, path: str | Path | None, cameras: dict[str, Camera], skeleton: Skeleton,
                 method: str, *, spawn: bool = False, connect: str | None = None,
                 recording_id: str | None = None):
        self.path = None if path is None else Path(path)
        self.url = viewer_url(spawn, connect)
        self.skeleton, self.method = skeleton, method
        self.color = _color(method)
        self.frames = 0  # online frames logged
        self._flags = 0
        self._since: dict[int, tuple[int, float]] = {}  # flag bit -> (first frame, its time)
        self._t_s: dict[int, float] = {}
        self._styled: set[str] = set()
        self._stream: rr.RecordingStream | None = _open_stream(recording_id, self.path, self.url)
        _static_context(self._stream, cameras)
        _legend(self._stream, {method: self.color}, {method}, False)
        _contact_styles(self._stream, method)
        for key in ("solve_ms", "latency_ms"):
            _series_style(self._stream, f"plots/{key}/{method}", method, self.color)
        look = np.array([0.0, 0.0, 1.0])
        self._stream.send_blueprint(_blueprint(
            cameras, [method], follow=method, eye=_eye(look, next(iter(cameras.values()), None)),
            look=look, live=True))

    def log_frame(self, frame: int, t_s: float, T: np.ndarray, q: np.ndarray, flags: int = 0,
                  *, costs: dict[str, float] | None = None, solve_ms: float | None = None,
                  diagnostics: dict | None = None, latency_ms: float | None = None) -> None:
        """Frame ``frame``'s online estimate at time ``t_s``: T (4, 4) T_world_pelvis, q (D,);
        its ``Flag`` bits, and what is known of it (``FrameResult``'s costs, solve_ms,
        diagnostics; the live latency)."""
        s, name = self._live(), self.method
        f, t = np.array([int(frame)]), np.array([float(t_s)])
        pose = forward_kinematics(self.skeleton, T, q)
        _skeleton(s, f"world/{name}/skeleton", self.skeleton, pose.p_world_joint[None], t,
                  self.color, BONE_RADIUS_M["online"], f, joint_path=f"world/{name}/joints")
        _pelvis(s, f"world/{name}/pelvis", pose.p_world_joint[None, 0], t, self.color, f)
        for term, cost in (costs or {}).items():
            if cost and cost > 0:
                path = f"plots/cost/{name}/{term}"
                if path not in self._styled:
                    _series_style(s, path, term, _term_color(term))
                    self._styled.add(path)
                _scalars(s, path, [np.log10(cost)], t, f)
        for key, value in (("solve_ms", solve_ms), ("latency_ms", latency_ms)):
            if value is not None:
                _scalars(s, f"plots/{key}/{name}", [value], t, f)
        diagnostics = diagnostics or {}
        if "contact_confidence" in diagnostics and "lower_foot" in diagnostics:
            _log_contact_plots(s, name, np.asarray(diagnostics["contact_confidence"])[None],
                               np.asarray(diagnostics["lower_foot"])[None], t, f)
        self._log_flags(int(frame), float(t_s), int(flags))
        self._t_s[int(frame)] = float(t_s)
        self.frames += 1

    def _log_flags(self, frame: int, t_s: float, flags: int) -> None:
        """A row when a flag comes on, the episode's row when it goes off, and its lane."""
        s, name = self._live(), self.method
        for lane, (bit, label) in enumerate(_flag_bits(), 1):
            on, was = bool(flags & bit), bit in self._since
            if on and not was:
                self._since[bit] = (frame, t_s)
                s.set_time("frame", sequence=frame)
                s.set_time("time", duration=t_s)
                s.log(f"log/{name}", rr.TextLog(f"{name}: frame {frame} ({t_s:.2f} s): {label} on",
                                                level=rr.TextLogLevel.WARN))
                path = f"plots/flags/{name}/{label}"
                if path not in self._styled:
                    _lane_style(s, path, f"{name}: {label}", self.color)
                    self._styled.add(path)
            elif was and not on:
                self._end_episode(bit, label, frame - 1)
            if on:
                _scalars(s, f"plots/flags/{name}/{label}", [float(lane)], np.array([t_s]),
                         np.array([frame]))
        self._flags = flags

    def _end_episode(self, bit: int, label: str, last: int) -> None:
        s = self._live()
        first, t_first = self._since.pop(bit)
        t_last = self._t_s.get(last, t_first)
        s.set_time("frame", sequence=last)
        s.set_time("time", duration=t_last)
        text = _episode_text(first, last, t_first, t_last, label)
        s.log(f"log/{self.method}", rr.TextLog(f"{self.method}: {text}",
                                               level=rr.TextLogLevel.WARN))

    def log_smoothed(self, frame: int, T: np.ndarray, q: np.ndarray,
                     t_s: float | None = None) -> None:
        """Frame ``frame``'s final smoothed estimate (default time: the one its
        ``log_frame`` had)."""
        t_s = self._t_s[int(frame)] if t_s is None else float(t_s)
        pose = forward_kinematics(self.skeleton, T, q)
        _skeleton(self._live(), f"world/{self.method}/smoothed", self.skeleton,
                  pose.p_world_joint[None], np.array([t_s]), _darker(self.color),
                  BONE_RADIUS_M["smoothed"], np.array([int(frame)]))

    def log_result(self, result: FrameResult, t_s: float,
                   latency_ms: float | None = None) -> None:
        """An ``Estimator.step`` result: its online frame and the smoothed frames it settled
        (log ``Estimator.finish()``'s with ``log_smoothed``)."""
        self.log_frame(result.f, t_s, result.T, result.q, result.flags, costs=result.costs,
                       solve_ms=result.solve_ms, diagnostics=result.diagnostics,
                       latency_ms=latency_ms)
        for g, T, q in result.smoothed:
            self.log_smoothed(g, T, q)

    def log_pose(self, pose) -> None:
        """A ``fgposer.live.LivePose``: "online" to ``log_frame``, "smoothed" to
        ``log_smoothed``."""
        if pose.kind == "smoothed":
            self.log_smoothed(pose.frame, pose.T, pose.q, pose.t_s)
        else:
            self.log_frame(pose.frame, pose.t_s, pose.T, pose.q, pose.flags,
                           latency_ms=pose.latency_ms)

    def close(self) -> None:
        """End the flag episodes still open, flush and close every sink (again: nothing)."""
        if self._stream is not None:
            last = max(self._t_s) if self._t_s else 0
            for bit, label in _flag_bits():
                if bit in self._since:
                    self._end_episode(bit, label, last)
            stream, self._stream = self._stream, None
            _close_stream(stream, self.url)

    def _live(self) -> rr.RecordingStream:
        if self._stream is None:
            raise FgposerError("the timeline stream is closed")
        return self._stream

    def __enter__(self) -> TimelineStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def view(path: str | Path) -> None:
    """Open a saved timeline in the rerun viewer; FgposerError (one line) when the viewer
    cannot start or exits with an error, so that the command says so instead of exiting 0."""
    if sys.platform.startswith("linux") and not any(
            os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        raise FgposerError(f"cannot open the rerun viewer: no display (DISPLAY and "
                           f"WAYLAND_DISPLAY are unset); copy {path} to a machine with one and "
                           f"open it there (rerun {Path(path).name})")
    cmd = [*_viewer_command(), str(path)]
    try:
        done = subprocess.run(cmd, check=False)
    except OSError as err:
        raise FgposerError(f"cannot start the rerun viewer {cmd[0]}: "
                           f"{err.strerror or err}") from None
    if done.returncode != 0:
        raise FgposerError(f"the rerun viewer {cmd[0]} exited with code {done.returncode} "
                           f"(its message is above); the timeline {path} is as it was")
