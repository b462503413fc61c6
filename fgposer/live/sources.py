"""Live sources beyond a replay: samples arriving as JSON lines over UDP
(``fgposer.live.udp``'s ``imu`` and ``keypoints`` messages), fed into an
:class:`~fgposer.live.online.OnlineEstimator` as they come."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from fgposer.errors import FgposerError
from fgposer.live.online import LivePose, OnlineEstimator
from fgposer.live.udp import INPUT_TYPES, UdpReceiver


def run_udp_source(online: OnlineEstimator, host: str, port: int, *,
                   on_pose: Callable[[LivePose], None] | None = None,
                   idle_s: float = 2.0, duration_s: float | None = None,
                   on_ready: Callable[[tuple[str, int]], None] | None = None) -> dict:
    """Receive samples on host:port and estimate them until no message has come for
    ``idle_s`` after the first one (or ``duration_s`` of wall time has passed).

    Messages for sensors or cameras the estimator does not know, and malformed datagrams,
    are counted, not fatal. Returns counts: received, rejected, unknown.
    """
    counts = {"received": 0, "rejected": 0, "unknown": 0}
    with UdpReceiver(host, port, timeout_s=0.05, types=INPUT_TYPES) as rx:
        if on_ready is not None:
            on_ready(rx.address)
        start = time.monotonic()
        last = None
        while True:
            if duration_s is not None and time.monotonic() - start > duration_s:
                break
            msgs = rx.poll()
            # idle: nothing queued now, and nothing came for idle_s (a long solve, such as
            # the catch-up after the calibration, leaves messages queued: those count)
            if not msgs and last is not None and time.monotonic() - last > idle_s:
                break
            for msg in msgs:
                last = time.monotonic()
                counts["received"] += 1
                try:
                    if msg["type"] == "imu":
                        acc = msg["acc_m_s2"]
                        online.push_imu(msg["sensor"], msg["t_s"], msg["quat_wxyz"],
                                        None if acc is None else acc)
                    else:
                        uv = np.array([p if p is not None else [np.nan, np.nan]
                                       for p in msg["uv_px"]], dtype=float)
                        online.push_keypoints(msg["camera"], msg["t_s"], uv, msg["conf"])
                except FgposerError:
                    counts["unknown"] += 1
            for pose in online.poll():
                if on_pose is not None:
                    on_pose(pose)
        counts["rejected"] = rx.rejected
    if counts["received"] == 0:
        raise FgposerError(f"live: no sample arrived on {host}:{port}")
    for pose in online.finish():
        if on_pose is not None:
            on_pose(pose)
    return counts


__all__ = ["run_udp_source"]
