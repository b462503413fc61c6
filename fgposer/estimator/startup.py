"""The calibration on a buffered start: one state machine for ``run`` and for live.

A stream is calibrated on its start, as it comes: the subject holds still in the
calibration pose, stamps a foot (when a camera and foot accelerometers need the clock
sync), and walks a few steps when the heading can only come from walking. :class:`Startup`
checks the buffer every ``CHECK_EVERY_S`` of IMU-clock time, on a fixed grid (multiples of
``CHECK_EVERY_S``), and each check sees exactly the samples up to its grid time. So the
calibration depends on the recording alone, never on when the samples arrived:
:func:`calibrate_causal` runs the same machine over a whole recording's prefixes and gives
``run`` the calibration that ``fgposer live`` finds on the same take (docs/design.md,
"Calibration").

States (:class:`LiveState`):

1. ``waiting_for_hold``: the subject should stand still in the calibration pose;
2. ``hold_found``: a still hold has been seen and has ended (``HOLD_END_MARGIN_S`` ago);
3. ``waiting_for_stamp``: with a camera and foot IMUs, the stream runs on for the stamp
   search after the hold (``STAMP_TAIL_S``); skipped otherwise;
4. ``waiting_for_steps``: with a camera, the stream runs on for the motion after the hold
   that gives the heading (``camera_heading``: ``CAMERA_TAIL_S``, as long as the stamp's
   wait, so that a take with a given clock offset sees the same motion as one synced by its
   stamp); then, while the heading could only be assumed (``heading.py``), on for up to
   ``camera_heading.WINDOW_S`` after the hold for the camera's heading to become clear and,
   without a camera, for the first ``HEADING_STEPS`` steps of walking;
5. ``running``: calibrated.

At the end of a stream that never got there (``final``), the whole buffer is calibrated on,
or the calibration's own error says why it cannot be.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from fgposer.body import Skeleton
from fgposer.errors import FgposerError
from fgposer.estimator import camera_heading
from fgposer.estimator.calibration import Calibration, calibrate, tpose_hold
from fgposer.estimator.sync import MAX_LAG_S, STAMP_SEARCH_S, SYNC_WINDOW_S
from fgposer.recording import ImuStream, KeypointTrack, Recording

HOLD_END_MARGIN_S = 0.5  # a hold counts as over once the stream runs this long past it
CHECK_EVERY_S = 0.5  # the grid of checks, IMU clock
# after the hold, the stamp search and the sync's window must be in the buffer
STAMP_TAIL_S = STAMP_SEARCH_S + MAX_LAG_S + SYNC_WINDOW_S[1] + 0.5
FOOT_SEGMENTS = ("l_ankle", "r_ankle", "l_foot", "r_foot")
# a heading from walking waits for this many steps: single steps spread about 10 deg, and
# the first three of the real OpenSense walk gave a heading 10 deg off its 22 steps' (six:
# within 2 deg)
HEADING_STEPS = 6
# with a camera, the calibration waits this long after the hold for motion in view (the
# camera's heading, fgposer.estimator.camera_heading): the stamp's wait, which the direct runs
# of our takes have, and whose ~4 s of walking give the camera a clear heading (margin 2.3x on
# the import round-trip take, tests/test_import_roundtrip.py, against 1.11x on 0.6 s)
CAMERA_TAIL_S = STAMP_TAIL_S


class LiveState(enum.StrEnum):
    WAITING_FOR_HOLD = "waiting_for_hold"
    HOLD_FOUND = "hold_found"
    WAITING_FOR_STAMP = "waiting_for_stamp"
    WAITING_FOR_STEPS = "waiting_for_steps"  # the heading needs the first steps of walking
    RUNNING = "running"


def default_reference(sensors: dict[str, str], meta: dict,
                      reference: str | None = None) -> str | None:
    """The sensor whose orientation carries the subject's heading: ``reference`` if given,
    else the recording's ``meta["sensor_reference"]``, else the first sensor on the pelvis."""
    if reference:
        return reference
    named = meta.get("sensor_reference")
    if named in sensors:
        return str(named)
    return next((name for name, segment in sensors.items() if segment == "pelvis"), None)


def needs_stamp(sensors: dict[str, str], has_acc: dict[str, bool], cameras: bool,
                clock_offset_s: float | None) -> bool:
    """Whether the start waits for a foot stamp: a camera, no given clock offset, and a foot
    sensor with an accelerometer."""
    return cameras and clock_offset_s is None and any(
        has_acc[name] for name, segment in sensors.items() if segment in FOOT_SEGMENTS)


class Startup:
    """The calibration state machine (module docstring).

    Args:
        skeleton: the subject's body model.
        reference: the heading reference sensor (``default_reference``).
        stamp: whether to wait for the foot stamp (``needs_stamp``).
        clock_offset_s, pose, heading_axis: as for ``calibrate``.
        on_state: called with (state, message) at every change of state.
    """

    def __init__(self, skeleton: Skeleton, *, reference: str | None, stamp: bool,
                 clock_offset_s: float | None = None, pose: str | None = None,
                 heading_axis: str | None = None,
                 on_state: Callable[[LiveState, str], None] | None = None,
                 fit_body: bool = True):
        self.skeleton = skeleton
        self.reference = reference
        self.stamp = stamp
        # fit_body: the body's proportions fitted to the hold (calibration.calibrate)
        self.options = dict(clock_offset_s=clock_offset_s, pose=pose, heading_axis=heading_axis,
                            fit_body=fit_body)
        self.on_state = on_state
        self.state = LiveState.WAITING_FOR_HOLD
        self.message = "stand still in the calibration pose (T-pose or N-pose)"
        self.state_changes: list[tuple[LiveState, float, str]] = []
        self.hold_window_s: tuple[float, float] | None = None
        self.calibration: Calibration | None = None
        self.calibrated_on_s: float | None = None  # the buffer's end when calibrated
        self._next_check: float | None = None

    def advance(self, prefix: Callable[[float | None], Recording | None], first_s: float,
                latest_s: float, final: bool = False) -> Calibration | None:
        """Check every grid time from ``first_s`` (the IMUs' earliest sample) up to
        ``latest_s`` (the IMU-clock time up to which every sensor has arrived);
        ``prefix(t)`` gives the samples up to t (None while a sensor has none yet),
        ``prefix(None)`` all of them. The calibration once running, else None."""
        if self.calibration is not None:
            return self.calibration
        if np.isfinite(latest_s):
            if self._next_check is None:
                self._next_check = CHECK_EVERY_S * math.ceil(first_s / CHECK_EVERY_S)
            while self._next_check <= latest_s:
                t = self._next_check
                self._next_check = t + CHECK_EVERY_S
                rec = prefix(t)
                if rec is not None and self._check(rec, t, final=False):
                    return self.calibration
        if final:
            rec = prefix(None)
            if rec is None:
                raise FgposerError("live: the stream ended before every sensor sent a sample")
            self._check(rec, latest_s, final=True)
        return self.calibration

    def _check(self, rec: Recording, t: float, final: bool) -> bool:
        offset = self.options["clock_offset_s"] or 0.0
        if self.state == LiveState.WAITING_FOR_HOLD:
            try:
                window, _ = tpose_hold(rec, 1.0, offset)
            except ValueError:
                if final:
                    raise
                return False
            if window[1] > t - offset - HOLD_END_MARGIN_S and not final:
                return False  # still holding
            self.hold_window_s = window
            self._set(LiveState.HOLD_FOUND, t, f"hold found ({window[0]:.1f}-{window[1]:.1f} s)")
        if self.state == LiveState.HOLD_FOUND and self.stamp:
            self._set(LiveState.WAITING_FOR_STAMP, t,
                      "stamp a foot once, then walk (the camera-IMU sync is taken from it)")
        if self.state == LiveState.WAITING_FOR_STAMP and not final \
                and t - offset < self.hold_window_s[1] + STAMP_TAIL_S:
            return False
        after_hold_s = t - offset - self.hold_window_s[1]  # camera clock
        if rec.keypoints and not final and after_hold_s < CAMERA_TAIL_S:
            if self.state != LiveState.WAITING_FOR_STEPS:
                self._set(LiveState.WAITING_FOR_STEPS, t,
                          "walk a few steps in view of the camera: the heading comes from "
                          "them")
            return False
        try:
            calib = calibrate(rec, self.skeleton, layout_reference=self.reference,
                              **self.options)
        except FgposerError as err:
            if final or "which way the subject faces" not in str(err):
                raise
            if self.state != LiveState.WAITING_FOR_STEPS:
                self._set(LiveState.WAITING_FOR_STEPS, t,
                          "walk a few steps straight ahead: the heading comes from them")
            return False
        if calib.report.get("heading_source") == "assumed x forward" and rec.keypoints \
                and not final and after_hold_s < camera_heading.WINDOW_S:
            # only the layout's convention so far: the camera may see enough motion yet
            margin = calib.report.get("camera_margin")
            message = ("walk on in view of the camera: its heading is not clear yet"
                       + ("" if margin is None else f" (margin {margin:.2f}x)"))
            if self.message != message:
                self._set(LiveState.WAITING_FOR_STEPS, t, message)
            return False
        steps = calib.report.get("walking_steps", 0)
        if calib.report.get("heading_source") == "walking" and steps < HEADING_STEPS \
                and not final:
            message = (f"walk on straight ahead: {steps} of {HEADING_STEPS} steps for the "
                       f"heading")
            if self.message != message:
                self._set(LiveState.WAITING_FOR_STEPS, t, message)
            return False
        calib.report["calibrated_on_s"] = [float(t_) for t_ in _span(rec)]
        self.calibration, self.calibrated_on_s = calib, float(t)
        self._set(LiveState.RUNNING, t,
                  f"calibrated on the first {_span(rec)[1] - _span(rec)[0]:.1f} s; clock "
                  f"offset {1e3 * calib.clock_offset_s:.0f} ms "
                  f"({calib.report.get('sync_method')})")
        return True

    def _set(self, state: LiveState, t_s: float, message: str) -> None:
        self.state, self.message = state, message
        self.state_changes.append((state, float(t_s), message))
        if self.on_state is not None:
            self.on_state(state, message)


def _span(rec: Recording) -> tuple[float, float]:
    streams = [*rec.imus.values(), *rec.keypoints.values()]
    return min(s.t_s[0] for s in streams), max(s.t_s[-1] for s in streams)


def recording_until(rec: Recording, t_s: float | None) -> Recording | None:
    """The samples of ``rec`` up to ``t_s`` (each stream on its own clock, as they would have
    arrived live), without the truth; None while a sensor has no sample yet."""
    if t_s is None:
        return replace(rec, truth=None)
    imus = {}
    for name, imu in rec.imus.items():
        n = int(np.searchsorted(imu.t_s, t_s, side="right"))
        if n == 0:
            return None
        imus[name] = ImuStream(imu.segment, imu.t_s[:n], imu.quat_wxyz[:n],
                               None if imu.acc_m_s2 is None else imu.acc_m_s2[:n])
    keypoints = {}
    for camera, track in rec.keypoints.items():
        n = int(np.searchsorted(track.t_s, t_s, side="right"))
        if n:
            keypoints[camera] = KeypointTrack(track.layout, track.names, track.t_s[:n],
                                              track.uv_px[:n], track.conf[:n], track.video,
                                              track.video_offset_s)
    return Recording(rec.name, rec.subject, imus, {c: rec.cameras[c] for c in keypoints},
                     keypoints, meta=rec.meta)


def calibrate_causal(rec: Recording, skeleton: Skeleton, *, reference: str | None = None,
                     clock_offset_s: float | None = None, pose: str | None = None,
                     heading_axis: str | None = None, fit_body: bool = True) -> Calibration:
    """The calibration that ``fgposer live`` finds on this recording: :class:`Startup` over
    its prefixes, the whole take only if the start never calibrates (``fit_body``: see
    ``calibration.calibrate``)."""
    sensors = rec.sensor_segments()
    startup = Startup(
        skeleton, reference=default_reference(sensors, rec.meta, reference),
        stamp=needs_stamp(sensors, {n: i.acc_m_s2 is not None for n, i in rec.imus.items()},
                          bool(rec.keypoints), clock_offset_s),
        clock_offset_s=clock_offset_s, pose=pose, heading_axis=heading_axis, fit_body=fit_body)
    if not rec.imus:
        raise FgposerError(f"calibrate: recording {rec.name!r} has no IMU streams; the "
                           f"calibration needs them")
    first = min(imu.t_s[0] for imu in rec.imus.values())
    end = min(imu.t_s[-1] for imu in rec.imus.values())
    calib = startup.advance(lambda t: recording_until(rec, t), first, end)
    if calib is None:
        calib = startup.advance(lambda t: recording_until(rec, t), first, end, final=True)
    calib.report["startup"] = [[s.value, t, m] for s, t, m in startup.state_changes]
    return calib


__all__ = ["CHECK_EVERY_S", "HOLD_END_MARGIN_S", "LiveState", "STAMP_TAIL_S", "Startup",
           "calibrate_causal", "default_reference", "needs_stamp", "recording_until"]
