"""A live session's own computing, for ``fgposer live``: the UDP sender's hello and each
pose's joints (forward kinematics), the session's clock (wall and CPU time), and the
end-of-session report (frames, catch-up, latency statistics, CPU use). The CLI parses and
prints; this computes (docs/design.md, "Code layout"; docs/live.md)."""

from __future__ import annotations

import resource
import time
from dataclasses import dataclass

import numpy as np

# the pose rate the UDP hello announces when the setup has no camera to take it from: a
# convention, not a measurement; the same 1/60 s frame step live/online.py assumes when a
# stream is too short to measure one
DEFAULT_RATE_HZ = 60.0


def udp_sender(host: str, port: int, rec, method_name: str):
    """A UdpSender to HOST:PORT, its hello naming the joints and angles of the poses (the
    subject's skeleton) and the frame rate (the first camera's, else DEFAULT_RATE_HZ)."""
    from fgposer.body import Skeleton
    from fgposer.live.udp import UdpSender, hello_message

    skel = Skeleton.from_height(rec.subject.height_m)
    rate = 1.0 / float(np.median(np.diff(next(iter(rec.keypoints.values())).t_s))) \
        if rec.keypoints else DEFAULT_RATE_HZ
    return UdpSender(host, port, hello=hello_message(skel.joint_names, skel.dof_names,
                                                     method_name, rate))


def pose_message_for(skeleton, pose) -> dict:
    """The UDP pose message of a LivePose, with its joints' world positions (FK)."""
    from fgposer.body import forward_kinematics
    from fgposer.live.udp import pose_message

    joints = forward_kinematics(skeleton, pose.T, pose.q).p_world_joint
    return pose_message(pose.kind, pose.frame, pose.t_s, pose.T, pose.q, joints, pose.flags,
                        latency_ms=pose.latency_ms)


@dataclass
class SessionClock:
    """Wall and CPU time (this process's, user + system) since ``start()``."""

    wall0: float
    cpu0: resource.struct_rusage

    @classmethod
    def start(cls) -> SessionClock:
        return cls(time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF))

    def stop(self) -> tuple[float, float]:
        """(wall_s, cpu_s) since the start."""
        wall = time.perf_counter() - self.wall0
        used = resource.getrusage(resource.RUSAGE_SELF)
        cpu_s = (used.ru_utime - self.cpu0.ru_utime) + (used.ru_stime - self.cpu0.ru_stime)
        return wall, cpu_s


def percentiles(values: list) -> tuple[float | None, float | None]:
    """(median, p95) of ``values``, or (None, None) when there are none."""
    return (float(np.median(values)), float(np.percentile(values, 95))) if values else \
        (None, None)


def session_report(poses: list, online, wall_s: float, cpu_s: float, speed: float | None,
                   counts: dict) -> dict:
    """The end-of-session report (``fgposer live --report``): frames, the catch-up burst,
    late samples, camera-out frames, clock steps, latency (median, p95) of the frames
    estimated live (not in the catch-up), the camera's frame-to-pose latency and rate, and
    CPU use. ``poses`` are the LivePoses the session gave, ``online`` its OnlineEstimator."""
    online_poses = [p for p in poses if p.kind == "online"]
    live_poses = [p for p in online_poses if not p.catch_up]
    latency = [p.latency_ms for p in live_poses if p.latency_ms is not None]
    camera_latency = [p.camera_latency_ms for p in live_poses
                      if p.camera_latency_ms is not None]
    lat_median, lat_p95 = percentiles(latency)
    cam_median, cam_p95 = percentiles(camera_latency)
    span = (live_poses[-1].t_s - live_poses[0].t_s) if len(live_poses) > 1 else 0.0
    return {
        "frames": len(online_poses),
        "dropped_frames": 0,  # every frame is estimated, late ones flagged, none skipped
        # the burst after the calibration: every frame since the start, solved at once
        "catch_up_frames": len(online_poses) - len(live_poses),
        "catch_up_s": None if online.caught_up_at_s is None
        else online.caught_up_at_s - online.running_at_s,
        "late_samples": online.late_samples,
        "camera_out_frames": online.synthetic_frames,
        "clock_steps": [{"stream": name, "at_s": at, "step_s": step}
                        for name, at, step in online.clock_steps],
        "latency_ms_median": lat_median, "latency_ms_p95": lat_p95,
        "camera_latency_ms_median": cam_median, "camera_latency_ms_p95": cam_p95,
        "camera_fps": (len(camera_latency) - 1) / span if span > 0 and camera_latency
        else None,
        "cpu_percent": 100.0 * cpu_s / wall_s if wall_s > 0 else None,
        "wall_s": wall_s, "speed": speed, "counts": counts,
    }
