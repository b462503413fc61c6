"""A recording played as a stream: every IMU sample and keypoint frame pushed into an
:class:`~fgposer.live.online.OnlineEstimator` in the order of their times, at the recording's
own rate (``speed`` 1), faster, or as fast as possible (``speed`` None)."""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Iterator
from dataclasses import replace

from fgposer.live.online import LivePose, OnlineEstimator
from fgposer.recording import Recording

# what a setup recording tells a new session: where the sensors sit and how to calibrate;
# not its own events (hold, stamp) or clock offset, which belong to that take's times
SETUP_META_KEYS = ("calibration_pose", "reference_heading_axis", "sensor_reference",
                   "camera_calibrated", "camera_calibration", "imu_mapping")


def setup_of(rec: Recording) -> Recording:
    """``rec`` as the setup of a new live session: its meta without the take's own events
    and clock offset (``SETUP_META_KEYS``), without its truth."""
    return replace(rec, truth=None,
                   meta={k: v for k, v in rec.meta.items() if k in SETUP_META_KEYS})


def events(rec: Recording) -> Iterator[tuple[float, str, str, int]]:
    """(time, "imu" | "keypoints", stream name, index) of every sample, in time order (the
    IMU clock and the camera clock are taken as they are: the estimator's calibration finds
    the offset, as it would live)."""
    def stream(t_s, kind: int, name: str):
        return ((t_s[i], kind, name, i) for i in range(len(t_s)))

    streams = [stream(imu.t_s, 0, name) for name, imu in rec.imus.items()]
    streams += [stream(track.t_s, 1, name) for name, track in rec.keypoints.items()]
    for t, kind, name, i in heapq.merge(*streams):
        yield float(t), ("imu" if kind == 0 else "keypoints"), name, i


def online_estimator_for(rec: Recording, method, cameras: dict | None = None,
                         layouts: dict | None = None, **options) -> OnlineEstimator:
    """An OnlineEstimator set up with the recording's sensors and meta, and its cameras with
    keypoints (or ``cameras`` and their ``layouts``, e.g. a live camera's detector's)."""
    if cameras is None:
        cameras = {c: rec.cameras[c] for c in rec.keypoints}
        layouts = {c: track.layout for c, track in rec.keypoints.items()}
    return OnlineEstimator(method, rec.subject, rec.sensor_segments(), cameras, layouts,
                           meta=rec.meta, **options)


def replay(rec: Recording, online: OnlineEstimator, speed: float | None = None,
           on_pose: Callable[[LivePose], None] | None = None,
           poll_every_s: float = 1.0 / 60.0) -> list[LivePose]:
    """Push the whole recording into ``online`` and return every pose it gave (also passed
    to ``on_pose`` as they come). With ``speed`` the pushes wait for the recording's clock
    (speed 2: twice as fast), and the estimator is polled whenever they wait, as a live
    loop polls when no sample is queued; without, they go as fast as possible and it is
    polled every ``poll_every_s`` of stream time."""
    out: list[LivePose] = []
    start_wall, start_t = time.perf_counter(), None
    next_poll = None

    def emit(poses: list[LivePose]) -> None:
        for pose in poses:
            out.append(pose)
            if on_pose is not None:
                on_pose(pose)

    for t, kind, name, i in events(rec):
        if start_t is None:
            start_t, next_poll = t, t
        if speed is not None:
            delay = (t - start_t) / speed - (time.perf_counter() - start_wall)
            if delay > 0:  # caught up with the recording's clock: the poses ready go out
                emit(online.poll())
                next_poll = t + poll_every_s
                delay = (t - start_t) / speed - (time.perf_counter() - start_wall)
            if delay > 0:
                time.sleep(delay)
        if kind == "imu":
            imu = rec.imus[name]
            online.push_imu(name, t, imu.quat_wxyz[i],
                            None if imu.acc_m_s2 is None else imu.acc_m_s2[i])
        else:
            track = rec.keypoints[name]
            online.push_keypoints(name, t, track.uv_px[i], track.conf[i])
        if t >= next_poll:
            emit(online.poll())
            next_poll = t + poll_every_s
    emit(online.finish())
    return out


class ReplaySource:
    """A recording as a live source (``fgposer.live.sources``): its samples in time order,
    each stamped ``arrival_s`` as it is handed out; with ``speed`` only those whose time has
    come (speed 1: real time), else ``batch`` per poll. ``done`` once all are out."""

    def __init__(self, rec: Recording, speed: float | None = None, batch: int = 64):
        self.rec, self.speed, self.batch = rec, speed, batch
        self._events = list(events(rec))
        self._next = 0
        self._start: float | None = None
        self.counts = {"sent": 0}
        self.done = not self._events

    def poll(self) -> list:
        from fgposer.live.sources import Sample

        if self._start is None:
            self._start = time.perf_counter()
        t0 = self._events[0][0] if self._events else 0.0
        now = time.perf_counter()
        out = []
        while self._next < len(self._events) and (len(out) < self.batch if self.speed is None
                                                  else True):
            t, kind, name, i = self._events[self._next]
            if self.speed is not None and (t - t0) / self.speed > now - self._start:
                break
            if kind == "imu":
                imu = self.rec.imus[name]
                out.append(Sample("imu", name, t, imu.quat_wxyz[i],
                                  None if imu.acc_m_s2 is None else imu.acc_m_s2[i], now))
            else:
                track = self.rec.keypoints[name]
                out.append(Sample("keypoints", name, t, track.uv_px[i], track.conf[i], now))
            self._next += 1
        self.counts["sent"] += len(out)
        self.done = self._next == len(self._events)
        return out

    def close(self) -> None:
        pass


__all__ = ["ReplaySource", "SETUP_META_KEYS", "events", "online_estimator_for", "replay",
           "setup_of"]
