"""The rerun timeline: every frame, every term, every failure. The only module that imports
rerun.

Entity paths mirror the frame tree: ``world`` (z up), ``world/floor``, ``world/<camera>``
(its pose, pinhole and 2D view), ``world/<method>/skeleton`` (and ``/smoothed``),
``world/truth/skeleton``, ``world/<method>/imus``, ``world/<method>/contacts``,
``world/<method>/ankle_targets``; plots under ``plots/<method>/...``; flagged frames as text
under ``log/<method>``. Two timelines: ``frame`` (sequence) and ``time`` (duration, from the
recording's frame times). Long series go in with ``send_columns``.

Sinks: every stream gets all of its sinks at once, before its first log call (rerun sends a
sink only what is logged after it is set): the ``.rrd`` file and, when asked, a live viewer,
spawned here (``spawn``) or already running at a gRPC URL (``connect``). ``write_timeline``
writes a whole take; :class:`TimelineStream` writes one frame at a time (the live estimator).
"""

from __future__ import annotations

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
from fgposer.estimator.problem import FLAG_NAMES
from fgposer.estimator.results import truth_frames
from fgposer.estimator.run import Estimate, FrameResult
from fgposer.metrics import per_frame_mpjpe_cm
from fgposer.recording import Recording

COLORS = {"truth": (160, 160, 160), "imu-only": (80, 170, 80), "no-contact": (200, 160, 60),
          "full-w1": (200, 90, 200), "full": (220, 70, 60), "fixed-lag": (60, 120, 230)}
SKELETON_CLASS = 1
VIEWER_PORT = 9876  # where a spawned viewer listens (rerun's default)
VIEWER_START_S = 20.0  # a spawned viewer must listen within this
LIVE_FLUSH_S = 60.0  # a live viewer must have taken everything within this at the end


def _color(name: str) -> tuple[int, int, int]:
    return COLORS.get(name, (230, 230, 230))


def _static_context(stream: rr.RecordingStream, cameras: dict[str, Camera],
                    skel: Skeleton) -> None:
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
    for name, cam in cameras.items():
        stream.log(f"world/{name}", rr.Transform3D(translation=cam.position_world,
                                                   mat3x3=cam.R_cam_world.T), static=True)
        stream.log(f"world/{name}", rr.Pinhole(image_from_camera=cam.K,
                                               resolution=[cam.width_px, cam.height_px],
                                               camera_xyz=rr.ViewCoordinates.RDF),
                   static=True)


def _indexes(frames: np.ndarray, t_s: np.ndarray):
    return [rr.TimeColumn("frame", sequence=frames), rr.TimeColumn("time", duration=t_s)]


def _skeleton(stream, path: str, joints: np.ndarray, t_s: np.ndarray, color,
              frames: np.ndarray | None = None) -> None:
    """Skeletons (F, J, 3) at ``frames`` (default 0..F-1) and their times ``t_s`` (F,)."""
    F, J = joints.shape[:2]
    frames = np.arange(F) if frames is None else frames
    stream.send_columns(path, indexes=_indexes(frames, t_s), columns=rr.Points3D.columns(
        positions=joints.reshape(-1, 3),
        keypoint_ids=np.tile(np.arange(J), F),
        class_ids=np.full(F * J, SKELETON_CLASS),
        colors=np.tile(np.array(color, dtype=np.uint8), (F * J, 1)),
        radii=np.full(F * J, 0.02), show_labels=np.zeros(F * J, dtype=bool)).partition([J] * F))


def _scalars(stream, path: str, values: np.ndarray, t_s: np.ndarray,
             frames: np.ndarray | None = None) -> None:
    """The finite ``values`` (F,) at ``frames`` (default 0..F-1) and their times ``t_s``."""
    values = np.asarray(values, dtype=float)
    frames = np.arange(len(values)) if frames is None else np.asarray(frames)
    ok = np.isfinite(values)
    stream.send_columns(path, indexes=_indexes(frames[ok], t_s[ok]),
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
        _log_flag(stream, name, int(f), float(t_s[f]), int(est.flags[f]))


def _log_flag(stream, name: str, f: int, t_s: float, flags: int) -> None:
    """One text entry: frame f's flags (or that they are gone)."""
    names = [label for bit, label in FLAG_NAMES.items() if flags & bit]
    stream.set_time("frame", sequence=f)
    stream.set_time("time", duration=t_s)
    level = rr.TextLogLevel.WARN if flags else rr.TextLogLevel.INFO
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


def _blueprint(camera_names, methods: list[str]) -> rrb.Blueprint:
    cameras = [rrb.Spatial2DView(origin=f"world/{name}", name=name) for name in camera_names]
    plots = [rrb.TimeSeriesView(origin=f"plots/{m}", name=f"{m}: costs, contact, error")
             for m in methods]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="world", name="3D"),
        rrb.Vertical(*cameras, *plots, rrb.TextLogView(origin="log", name="flags")),
        column_shares=[3, 2]), collapse_panels=True)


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


def write_timeline(path: str | Path | None, rec: Recording, estimates: list[Estimate],
                   stride: int = 1, spawn: bool = False,
                   connect: str | None = None) -> Path | None:
    """Write one .rrd with the recording's context, the truth when it has one, and every
    estimate (side by side on one timeline when there are several).

    With ``spawn`` or ``connect`` (see ``viewer_url``) a live viewer gets the same stream at the
    same time: its sink and the file's are set together before the first log call. ``path``
    None: the viewer only. Returns ``path``."""
    path = None if path is None else Path(path)
    url = viewer_url(spawn, connect)
    stream = _open_stream(f"{rec.name}", path, url)
    skel = estimates[0].skeleton
    _static_context(stream, rec.cameras, skel)
    if rec.truth is not None:
        t_s = estimates[0].t_s
        idx = truth_frames(rec, t_s)
        _skeleton(stream, "world/truth/skeleton", rec.truth.joint_positions_world[idx], t_s,
                  COLORS["truth"])
    for est in estimates:
        _log_estimate(stream, rec, est, stride)
    stream.send_blueprint(_blueprint(rec.cameras, [e.method for e in estimates]))
    _close_stream(stream, url)
    return path


class TimelineStream:
    """One method's timeline written as the estimate comes, frame by frame (the live
    estimator), to a .rrd and/or a live viewer.

    Opening it sets all sinks at once (``path``, and ``spawn`` or ``connect`` as for
    ``viewer_url``), then logs the static context (floor, the skeleton's joints and bones,
    the cameras) and the layout. Entity paths are ``write_timeline``'s:
    ``world/<method>/skeleton`` and ``/smoothed``, ``plots/<method>/cost/<term>``,
    ``solve_ms``, ``contact_confidence/<side>``, ``lower_foot/<side>`` (plus ``latency_ms``),
    and a text entry under ``log/<method>`` wherever the flags change. ``close`` flushes and
    closes every sink; as a context manager it closes on exit::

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
        self.frames = 0  # online frames logged
        self._flags = 0
        self._t_s: dict[int, float] = {}
        self._stream: rr.RecordingStream | None = _open_stream(recording_id, self.path, self.url)
        _static_context(self._stream, cameras, skeleton)
        self._stream.send_blueprint(_blueprint(cameras, [method]))

    def log_frame(self, frame: int, t_s: float, T: np.ndarray, q: np.ndarray, flags: int = 0,
                  *, costs: dict[str, float] | None = None, solve_ms: float | None = None,
                  diagnostics: dict | None = None, latency_ms: float | None = None) -> None:
        """Frame ``frame``'s online estimate at time ``t_s``: T (4, 4) T_world_pelvis, q (D,);
        its ``Flag`` bits, and what is known of it (``FrameResult``'s costs, solve_ms,
        diagnostics; the live latency)."""
        s, name = self._live(), self.method
        f, t = np.array([int(frame)]), np.array([float(t_s)])
        pose = forward_kinematics(self.skeleton, T, q)
        _skeleton(s, f"world/{name}/skeleton", pose.p_world_joint[None], t, _color(name), f)
        for term, cost in (costs or {}).items():
            if cost:
                _scalars(s, f"plots/{name}/cost/{term}", [cost], t, f)
        for key, value in (("solve_ms", solve_ms), ("latency_ms", latency_ms)):
            if value is not None:
                _scalars(s, f"plots/{name}/{key}", [value], t, f)
        for key in ("contact_confidence", "lower_foot"):
            if key in (diagnostics or {}):
                for g, side in enumerate(("left", "right")):
                    _scalars(s, f"plots/{name}/{key}/{side}", [diagnostics[key][g]], t, f)
        if int(flags) != self._flags:
            _log_flag(s, name, int(frame), float(t_s), int(flags))
            self._flags = int(flags)
        self._t_s[int(frame)] = float(t_s)
        self.frames += 1

    def log_smoothed(self, frame: int, T: np.ndarray, q: np.ndarray,
                     t_s: float | None = None) -> None:
        """Frame ``frame``'s final smoothed estimate (default time: the one its
        ``log_frame`` had)."""
        t_s = self._t_s[int(frame)] if t_s is None else float(t_s)
        pose = forward_kinematics(self.skeleton, T, q)
        _skeleton(self._live(), f"world/{self.method}/smoothed", pose.p_world_joint[None],
                  np.array([t_s]), tuple(int(0.6 * c) for c in _color(self.method)),
                  np.array([int(frame)]))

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
        """Flush and close every sink (again: nothing)."""
        if self._stream is not None:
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
