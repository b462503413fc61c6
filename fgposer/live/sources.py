"""Live sources and the loop that feeds them into an :class:`OnlineEstimator`.

A source is anything with ``poll() -> list[Sample]`` (never blocking for long),
``close()`` and a ``counts`` dict: :class:`UdpSource` (JSON lines, ``fgposer.live.udp``),
``fgposer.live.lsl.LslImuSource`` (Lab Streaming Layer inlets) and
``fgposer.live.camera.CameraSource`` (cv2.VideoCapture with the detector in its own
process). :func:`run_sources` polls them all, pushes every sample into the estimator (and
into the raw log, ``fgposer.live.rawlog``, as it arrives), and hands on the poses that are
ready, until every source is done or idle, the time is up, or the user presses Ctrl-C.

Clocks: a sample's ``t_s`` is its stream's clock (the sensor's, or the sender's). The
``arrival_s`` of a sample is when it came in, on ``time.perf_counter()`` (CLOCK_MONOTONIC on
Linux, the clock of ``pylsl.local_clock()`` and of the camera process's frames): the
latency of a pose is measured from it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fgposer.errors import FgposerError
from fgposer.live.online import LivePose, OnlineEstimator
from fgposer.live.udp import INPUT_TYPES, UdpReceiver


@dataclass(frozen=True, eq=False)
class Sample:
    """One sample from a source: ``kind`` "imu" (``a`` the quaternion wxyz (4,) of
    R_imuworld_sensor, ``b`` the specific force (3,) in the sensor frame or None) or
    "keypoints" (``a`` uv_px (K, 2) with NaN where undetected, ``b`` conf (K,))."""

    kind: str
    name: str
    t_s: float
    a: np.ndarray
    b: np.ndarray | None
    arrival_s: float | None = None  # time.perf_counter() clock; None: when pushed


class Source(Protocol):
    counts: dict[str, int]

    def poll(self) -> list[Sample]: ...

    def close(self) -> None: ...


class UdpSource:
    """imu and keypoints JSON lines (schema v1, docs/live.md) on host:port. Malformed
    datagrams are counted (``counts["rejected"]``), never raised."""

    def __init__(self, host: str, port: int):
        self._rx = UdpReceiver(host, port, timeout_s=0.0, types=INPUT_TYPES)
        self.address = self._rx.address
        self.counts = {"received": 0, "rejected": 0}
        self.done = False  # a UDP stream has no end: it goes idle

    def poll(self) -> list[Sample]:
        out = []
        for msg in self._rx.poll():
            self.counts["received"] += 1
            if msg["type"] == "imu":
                acc = msg["acc_m_s2"]
                out.append(Sample("imu", msg["sensor"], msg["t_s"],
                                  np.asarray(msg["quat_wxyz"], float),
                                  None if acc is None else np.asarray(acc, float)))
            else:
                uv = np.array([p if p is not None else [np.nan, np.nan]
                               for p in msg["uv_px"]], dtype=float)
                out.append(Sample("keypoints", msg["camera"], msg["t_s"], uv,
                                  np.asarray(msg["conf"], float)))
        self.counts["rejected"] = self._rx.rejected
        return out

    def close(self) -> None:
        self._rx.close()


def push(online: OnlineEstimator, sample: Sample) -> None:
    """Push one sample (FgposerError for a sensor or camera the estimator does not know)."""
    if sample.kind == "imu":
        online.push_imu(sample.name, sample.t_s, sample.a, sample.b,
                        arrival_s=sample.arrival_s)
    else:
        online.push_keypoints(sample.name, sample.t_s, sample.a, sample.b,
                              arrival_s=sample.arrival_s)


def run_sources(online: OnlineEstimator, sources: Sequence[Source], *,
                on_pose: Callable[[LivePose], None] | None = None,
                on_sample: Callable[[Sample], None] | None = None,
                idle_s: float = 2.0, duration_s: float | None = None,
                sleep_s: float = 0.001) -> dict:
    """Feed the sources into ``online`` until they are all done (a source with ``done``
    True, such as a video file played to its end), nothing came for ``idle_s`` after the
    first sample, ``duration_s`` of wall time has passed, or Ctrl-C; then finish the stream.

    ``on_sample`` sees every sample as it arrives (the raw log); samples for sensors or
    cameras the estimator does not know are counted (``unknown``), not fatal. Returns the
    counts: samples, unknown, interrupted (1 after a Ctrl-C), and each source's own.
    """
    counts = {"samples": 0, "unknown": 0, "interrupted": 0}
    start = time.monotonic()
    last = None
    try:
        while True:
            if duration_s is not None and time.monotonic() - start > duration_s:
                break
            got = 0
            for source in sources:
                for sample in source.poll():
                    got += 1
                    counts["samples"] += 1
                    if on_sample is not None:
                        on_sample(sample)
                    try:
                        push(online, sample)
                    except FgposerError:
                        counts["unknown"] += 1
            if got:
                last = time.monotonic()
            for pose in online.poll():
                if on_pose is not None:
                    on_pose(pose)
            if all(getattr(s, "done", False) for s in sources) and not got:
                break
            # idle: nothing queued now, and nothing came for idle_s (a long solve, such as
            # the catch-up after the calibration, leaves samples queued: those count)
            if not got:
                if last is not None and time.monotonic() - last > idle_s:
                    break
                time.sleep(sleep_s)
    except KeyboardInterrupt:
        counts["interrupted"] = 1  # the user stopped the stream: finish what came
    for source in sources:
        for key, value in getattr(source, "counts", {}).items():
            counts[f"{type(source).__name__}.{key}"] = value
    if counts["samples"] == 0:
        raise FgposerError("live: no sample arrived from "
                           + ", ".join(type(s).__name__ for s in sources))
    for pose in online.finish():
        if on_pose is not None:
            on_pose(pose)
    return counts


def run_udp_source(online: OnlineEstimator, host: str, port: int, *,
                   on_pose: Callable[[LivePose], None] | None = None,
                   idle_s: float = 2.0, duration_s: float | None = None,
                   on_ready: Callable[[tuple[str, int]], None] | None = None) -> dict:
    """Receive samples on host:port (:class:`UdpSource`) and estimate them
    (:func:`run_sources`). Returns counts: received, rejected, unknown."""
    source = UdpSource(host, port)
    try:
        if on_ready is not None:
            on_ready(source.address)
        counts = run_sources(online, [source], on_pose=on_pose, idle_s=idle_s,
                             duration_s=duration_s)
    finally:
        source.close()
    return {"received": source.counts["received"], "rejected": source.counts["rejected"],
            "unknown": counts["unknown"]}


__all__ = ["Sample", "Source", "UdpSource", "push", "run_sources", "run_udp_source"]
