"""The rerun timeline: every frame, every term, every failure. The only module that imports
rerun.

Entity paths mirror the frame tree: ``world`` (z up), ``world/floor``, ``world/<camera>``
(its pose, pinhole and 2D view), ``world/<method>/skeleton`` (and ``/smoothed``),
``world/truth/skeleton``, ``world/<method>/imus``, ``world/<method>/contacts``,
``world/<method>/ankle_targets``; plots under ``plots/<method>/...``; flagged frames as text
under ``log/<method>``. Two timelines: ``frame`` (sequence) and ``time`` (duration, from the
recording's frame times). Long series go in with ``send_columns``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
from fgposer.body.kinematics import lowest_point
from fgposer.camera import ray_plane_z
from fgposer.estimator.problem import FLAG_NAMES
from fgposer.estimator.results import truth_frames
from fgposer.estimator.run import Estimate
from fgposer.metrics import per_frame_mpjpe_cm
from fgposer.recording import Recording

COLORS = {"truth": (160, 160, 160), "imu-only": (80, 170, 80), "no-contact": (200, 160, 60),
          "full-w1": (200, 90, 200), "full": (220, 70, 60), "fixed-lag": (60, 120, 230)}
SKELETON_CLASS = 1


def _color(name: str) -> tuple[int, int, int]:
    return COLORS.get(name, (230, 230, 230))


def _static_context(stream: rr.RecordingStream, rec: Recording, skel: Skeleton) -> None:
    stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    grid = np.arange(-5.0, 5.01, 0.5)
    lines = [[[x, grid[0], 0.0], [x, grid[-1], 0.0]] for x in grid]
    lines += [[[grid[0], y, 0.0], [grid[-1], y, 0.0]] for y in grid]
    stream.log("world/floor", rr.LineStrips3D(lines, colors=(90, 90, 90), radii=0.003),
               static=True)
    edges = [(j, int(p)) for j, p in enumerate(skel.parents) if p >= 0]
    stream.log("world", rr.AnnotationContext([rr.ClassDescription(
        info=rr.AnnotationInfo(id=SKELETON_CLASS, label="skeleton"),
        keypoint_annotations=[rr.AnnotationInfo(id=j, label=n)
                              for j, n in enumerate(skel.joint_names)],
        keypoint_connections=edges)]), static=True)
    for name, cam in rec.cameras.items():
        stream.log(f"world/{name}", rr.Transform3D(translation=cam.position_world,
                                                   mat3x3=cam.R_cam_world.T), static=True)
        stream.log(f"world/{name}", rr.Pinhole(image_from_camera=cam.K,
                                               resolution=[cam.width_px, cam.height_px],
                                               camera_xyz=rr.ViewCoordinates.RDF),
                   static=True)


def _indexes(frames: np.ndarray, t_s: np.ndarray):
    return [rr.TimeColumn("frame", sequence=frames), rr.TimeColumn("time", duration=t_s)]


def _skeleton(stream, path: str, joints: np.ndarray, t_s: np.ndarray, color) -> None:
    F, J = joints.shape[:2]
    stream.send_columns(path, indexes=_indexes(np.arange(F), t_s), columns=rr.Points3D.columns(
        positions=joints.reshape(-1, 3),
        keypoint_ids=np.tile(np.arange(J), F),
        class_ids=np.full(F * J, SKELETON_CLASS),
        colors=np.tile(np.array(color, dtype=np.uint8), (F * J, 1)),
        radii=np.full(F * J, 0.02), show_labels=np.zeros(F * J, dtype=bool)).partition([J] * F))


def _scalars(stream, path: str, values: np.ndarray, t_s: np.ndarray) -> None:
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(values)
    stream.send_columns(path, indexes=_indexes(np.flatnonzero(ok), t_s[ok]),
                        columns=rr.Scalars.columns(scalars=values[ok]))


def _log_skeletons(stream, est: Estimate, pose) -> None:
    """The online skeleton, and the smoothed one (darker) when the method has it."""
    name, skel, t_s = est.method, est.skeleton, est.t_s
    _skeleton(stream, f"world/{name}/skeleton", pose.p_world_joint, t_s, _color(name))
    if est.T_smoothed is not None:
        smooth = forward_kinematics(skel, est.T_smoothed, est.q_smoothed)
        _skeleton(stream, f"world/{name}/smoothed", smooth.p_world_joint, t_s,
                  tuple(int(0.6 * c) for c in _color(name)))


def _log_imu_frames(stream, est: Estimate, pose, frames: np.ndarray) -> None:
    """Each IMU's measured frame, drawn on its bone at the assumed sensor position."""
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
                            colors=colors).partition([3 * n] * len(frames)))


def _log_contacts(stream, est: Estimate, pose, frames: np.ndarray) -> None:
    """Contact points: each foot's lowest sole point, sized by the contact confidence; and
    the contact confidence and lower-foot plots."""
    name, skel, t_s = est.method, est.skeleton, est.t_s
    conf = est.diagnostics.get("contact_confidence")
    lower = est.diagnostics.get("lower_foot")
    soles = np.stack([pose.points_world(*skel.sole_points(s)) for s in ("l", "r")], axis=1)
    low = lowest_point(soles)[1]
    if conf is not None:
        weight = conf * lower
        stream.send_columns(f"world/{name}/contacts", indexes=_indexes(frames, t_s[frames]),
                            columns=rr.Points3D.columns(
                                positions=low[frames].reshape(-1, 3),
                                radii=(0.01 + 0.04 * weight[frames]).reshape(-1),
                                colors=np.tile(np.array([250, 200, 40], np.uint8),
                                               (2 * len(frames), 1))).partition(
                                [2] * len(frames)))
        for g, side in enumerate(("left", "right")):
            _scalars(stream, f"plots/{name}/contact_confidence/{side}", conf[:, g], t_s)
            _scalars(stream, f"plots/{name}/lower_foot/{side}", lower[:, g], t_s)


def _log_camera_2d(stream, rec: Recording, est: Estimate, pose, frames: np.ndarray,
                   cam_name: str, uv: np.ndarray, kp_conf: np.ndarray) -> None:
    """One camera's view: detections coloured by confidence x biweight, outliers marked,
    the model's reprojected keypoints."""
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
    # only what was detected (a placeholder far away would zoom the view out)
    sel = seen[frames]
    stream.send_columns(f"{base}/detections", indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Points2D.columns(
                            positions=uv[frames][sel],
                            colors=colors[frames][sel].astype(np.uint8),
                            radii=np.full(int(sel.sum()), 4.0),
                        ).partition(sel.sum(axis=1)))
    out = (seen & (w == 0))[frames]
    stream.send_columns(f"{base}/outliers", indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Points2D.columns(
                            positions=uv[frames][out],
                            radii=np.full(int(out.sum()), 9.0),
                            colors=np.tile(np.array([255, 0, 255], np.uint8),
                                           (int(out.sum()), 1)),
                        ).partition(out.sum(axis=1)))
    stream.send_columns(f"{base}/model", indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Points2D.columns(
                            positions=uv_model[frames].reshape(-1, 2),
                            colors=np.tile(np.array(_color(name), np.uint8),
                                           (K * len(frames), 1)),
                            radii=np.full(K * len(frames), 2.5),
                        ).partition([K] * len(frames)))


def _log_ankle_targets(stream, rec: Recording, est: Estimate, pose, frames: np.ndarray,
                       cam_name: str, uv: np.ndarray, kp_conf: np.ndarray) -> None:
    """One camera's ankle rays cut at the model's ankle height, sized by the contact weight."""
    name, skel, t_s, meas = est.method, est.skeleton, est.t_s, est.measurements
    cam = rec.cameras[cam_name]
    layout = LAYOUTS[meas.layout[cam_name]]
    conf = est.diagnostics.get("contact_confidence")
    lower = est.diagnostics.get("lower_foot")
    ankles = [layout.landmarks.index(f"{s}_ankle") for s in ("l", "r")]
    targets = np.zeros((len(frames), 2, 3))
    for g, k in enumerate(ankles):
        ok = np.isfinite(uv[frames, k]).all(axis=1) & (kp_conf[frames, k] > 0)
        if ok.any():
            origin, dirs = cam.pixel_to_ray(uv[frames[ok], k])
            h = pose.p_world_joint[frames[ok], skel.joint_index(
                ("l", "r")[g] + "_ankle"), 2]
            cut, _, valid = ray_plane_z(origin, dirs, h)
            targets[np.flatnonzero(ok)[valid], g] = cut[valid]
    weight = (conf * lower)[frames] if conf is not None else np.ones((len(frames), 2))
    stream.send_columns(f"world/{name}/ankle_targets",
                        indexes=_indexes(frames, t_s[frames]),
                        columns=rr.Points3D.columns(
                            positions=targets.reshape(-1, 3),
                            radii=np.where(targets[..., 2] != 0,
                                           0.01 + 0.03 * weight, 0.0).reshape(-1),
                            colors=np.tile(np.array([255, 120, 0], np.uint8),
                                           (2 * len(frames), 1))).partition(
                            [2] * len(frames)))


def _log_plots(stream, rec: Recording, est: Estimate, pose) -> None:
    """Plots: cost terms, error against the truth, solve time."""
    name, t_s = est.method, est.t_s
    for term, cost in est.costs.items():
        if np.any(cost):
            _scalars(stream, f"plots/{name}/cost/{term}", cost, t_s)
    _scalars(stream, f"plots/{name}/solve_ms", est.solve_ms, t_s)
    if rec.truth is not None:
        idx = truth_frames(rec, t_s)
        error = per_frame_mpjpe_cm(pose.p_world_joint, rec.truth.joint_positions_world[idx])
        _scalars(stream, f"plots/{name}/global_error_cm", error, t_s)


def _log_flags(stream, est: Estimate) -> None:
    """Degraded or restarted frames: a text entry wherever the flags change."""
    name, t_s = est.method, est.t_s
    changed = np.flatnonzero(np.diff(np.r_[0, est.flags]) != 0)
    for f in changed:
        names = [label for bit, label in FLAG_NAMES.items() if est.flags[f] & bit]
        stream.set_time("frame", sequence=int(f))
        stream.set_time("time", duration=float(t_s[f]))
        level = rr.TextLogLevel.WARN if est.flags[f] else rr.TextLogLevel.INFO
        stream.log(f"log/{name}", rr.TextLog(
            f"frame {f}: " + (", ".join(names) if names else "back to normal"), level=level))


def _log_estimate(stream, rec: Recording, est: Estimate, stride: int) -> None:
    """One estimate on the timeline: skeletons, IMU frames, contacts, every camera's 2D view
    and ankle targets, plots and flags (every ``stride``-th frame for the 3D/2D drawings)."""
    pose = forward_kinematics(est.skeleton, est.T_online, est.q_online)
    frames = np.arange(0, len(est.t_s), stride)
    _log_skeletons(stream, est, pose)
    _log_imu_frames(stream, est, pose, frames)
    _log_contacts(stream, est, pose, frames)
    if est.measurements is not None:
        for cam_name, (uv, kp_conf) in est.measurements.keypoints.items():
            _log_camera_2d(stream, rec, est, pose, frames, cam_name, uv, kp_conf)
            _log_ankle_targets(stream, rec, est, pose, frames, cam_name, uv, kp_conf)
    _log_plots(stream, rec, est, pose)
    _log_flags(stream, est)


def _blueprint(rec: Recording, methods: list[str]) -> rrb.Blueprint:
    cameras = [rrb.Spatial2DView(origin=f"world/{name}", name=name) for name in rec.cameras]
    plots = [rrb.TimeSeriesView(origin=f"plots/{m}", name=f"{m}: costs, contact, error")
             for m in methods]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="world", name="3D"),
        rrb.Vertical(*cameras, *plots, rrb.TextLogView(origin="log", name="flags")),
        column_shares=[3, 2]), collapse_panels=True)


def write_timeline(path: str | Path, rec: Recording, estimates: list[Estimate],
                   stride: int = 1, spawn: bool = False) -> Path:
    """Write one .rrd with the recording's context, the truth when it has one, and every
    estimate (side by side on one timeline when there are several)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stream = rr.RecordingStream("fgposer", recording_id=f"{rec.name}")
    stream.save(path)
    skel = estimates[0].skeleton
    _static_context(stream, rec, skel)
    if rec.truth is not None:
        t_s = estimates[0].t_s
        idx = truth_frames(rec, t_s)
        _skeleton(stream, "world/truth/skeleton", rec.truth.joint_positions_world[idx], t_s,
                  COLORS["truth"])
    for est in estimates:
        _log_estimate(stream, rec, est, stride)
    stream.send_blueprint(_blueprint(rec, [e.method for e in estimates]))
    stream.flush()
    if spawn:
        stream.spawn()
    return path


def spawn_viewer(path: str | Path) -> None:
    """Open a saved timeline in the rerun viewer without waiting for it to close."""
    import subprocess
    import sys

    subprocess.Popen([sys.executable, "-m", "rerun", str(path)])


def view(path: str | Path) -> None:
    """Open a saved timeline in the rerun viewer."""
    import subprocess
    import sys

    subprocess.run([sys.executable, "-m", "rerun", str(path)], check=False)
