"""The streaming estimator: push samples as they arrive, poll for the poses that are ready.

:class:`OnlineEstimator` buffers every IMU sample and keypoint frame, calibrates on the
buffered start of the stream as a visible state machine (:class:`LiveState`), then estimates
each frame as soon as every IMU has a sample past it (or has been silent for ``max_wait_s``,
and is then missing for that frame):

(``fgposer.estimator.startup``: waiting for the hold, hold found, waiting for the stamp, or
for the first steps when the heading needs them, then running), then estimates every frame
since the start in order, and then each new one as it becomes ready. The calibration checks
the buffer on a fixed grid of stream times and sees exactly the samples up to each, so it is
the one ``run`` finds (``calibrate_causal``), whenever the samples arrived.

Per frame, the measurements are exactly what ``build_measurements`` gives on the whole take
(the same interpolation of the same samples), and the frame is solved by the same
``Estimator.step``: a replay gives the online poses of ``Estimator.run`` with the same
calibration (tests/test_live.py). Samples older than their stream's last one are dropped and
counted (``late_samples``), never fatal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from fgposer.body import Skeleton
from fgposer.camera import Camera
from fgposer.errors import FgposerError
from fgposer.estimator.calibration import Calibration
from fgposer.estimator.measurements import (
    GRAVITY_WORLD_M_S2,
    Measurements,
    bracket,
    hold_orientations,
)
from fgposer.estimator.methods import MethodConfig
from fgposer.estimator.run import Estimator
from fgposer.estimator.startup import LiveState, Startup, default_reference, needs_stamp
from fgposer.flags import Flag
from fgposer.geometry import quat_wxyz_to_matrix, slerp_wxyz
from fgposer.imu import nominal_sensor_position
from fgposer.recording import ImuStream, KeypointTrack, Recording, Subject

# a poll that finds at most this many frames ready is caught up with the stream: the burst
# after the calibration (every frame since the start, and those that came meanwhile) is over
CAUGHT_UP_FRAMES = 2
# a sample that jumps this far (s) from its stream's last and from the other streams' newest,
# once running, is held: a step of its clock (re-timed) or stray packets (dropped as late)
CLOCK_STEP_S = 0.5
CLOCK_STEP_CONFIRM_S = 1.0  # ... once the stream has gone on from the jump this long
# a camera silent this long (stream time) while the IMUs go on is out: frames go on at its
# rate, from the IMUs alone (flagged no_keypoints), until it is back
CAMERA_TIMEOUT_S = 0.25


@dataclass(frozen=True, eq=False)
class LivePose:
    """A pose that is ready: ``kind`` "online" (the frame's estimate as it arrived) or
    "smoothed" (after the window); T (4, 4) T_world_pelvis, q (D,) rad; flags the frame's
    ``Flag`` bits (online only); latency_ms from the frame's last sample's arrival (push)
    to the pose being ready (None for a replay that pushes faster than real time)."""

    kind: str
    frame: int
    t_s: float
    T: np.ndarray
    q: np.ndarray
    flags: int = 0
    latency_ms: float | None = None
    # estimated in the burst after the calibration, before the estimate first caught up
    # with the stream (it then waits for a frame's samples): not live
    catch_up: bool = False
    camera_latency_ms: float | None = None  # from the frame's camera image coming in


class _Growing:
    """Rows appended one at a time into arrays that double (amortised O(1))."""

    def __init__(self, shape: tuple[int, ...], fill: float = np.nan):
        self.data = np.full((64,) + shape, fill)
        self.n = 0
        self.fill = fill

    def append(self, row) -> None:
        if self.n == len(self.data):
            grown = np.full((2 * len(self.data),) + self.data.shape[1:], self.fill)
            grown[: self.n] = self.data
            self.data = grown
        self.data[self.n] = row
        self.n += 1

    def view(self) -> np.ndarray:
        return self.data[: self.n]


class _LiveMeasurements:
    """The estimator's per-frame measurements, growing frame by frame (the attributes of
    ``fgposer.estimator.measurements.Measurements``)."""

    def __init__(self, sensors, imu_segments, imu_offsets, segment_names, has_acc, layouts,
                 n_keypoints, R_world_bone_hold=None):
        self.sensors = sensors
        self.R_world_bone_hold = R_world_bone_hold  # for the window's heading correction
        self.imu_segments = imu_segments
        self.imu_offsets = imu_offsets
        self.segment_names = segment_names
        self.has_acc = has_acc
        self.layout = layouts
        N = len(sensors)
        self._t = _Growing(())
        self._R = _Growing((N, 3, 3))
        self._acc = _Growing((N, 3))
        self._kp = {c: (_Growing((k, 2)), _Growing((k,), 0.0)) for c, k in n_keypoints.items()}

    def append(self, t_s: float, R_wb, acc, keypoints) -> None:
        self._t.append(t_s)
        self._R.append(R_wb)
        self._acc.append(acc)
        for camera, (uv, conf) in keypoints.items():
            self._kp[camera][0].append(uv)
            self._kp[camera][1].append(conf)

    @property
    def t_s(self) -> np.ndarray:
        return self._t.view()

    @property
    def n_frames(self) -> int:
        return self._t.n

    @property
    def R_world_bone(self) -> np.ndarray:
        return self._R.data

    @property
    def acc_world(self) -> np.ndarray:
        return self._acc.data

    @property
    def keypoints(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {c: (uv.data, conf.data) for c, (uv, conf) in self._kp.items()}

    def foot_sensor(self, side: str) -> int | None:
        return Measurements.foot_sensor(self, side)


@dataclass
class _ImuBuffer:
    segment: str
    t: _Growing = field(default_factory=lambda: _Growing(()))
    quat: _Growing = field(default_factory=lambda: _Growing((4,)))
    acc: _Growing | None = None
    arrival: _Growing = field(default_factory=lambda: _Growing(()))  # wall time of each sample


class OnlineEstimator:
    """Push samples, poll poses (module docstring).

    Args:
        method: the method (``fgposer.estimator.methods.load_method``).
        subject: the subject (its height scales the body model).
        sensors: sensor name -> segment (as in a Recording).
        cameras: camera name -> calibrated camera; layouts: camera -> keypoint layout.
        clock_offset_s, pose, heading_axis, reference: as for ``calibrate``.
        meta: the recording's meta, if any (e.g. a replay's hold and stamp events).
        max_wait_s: a sensor silent for this long (stream time) past a frame is missing for it.
        on_state: called with (state, message) at every change of state (to tell the user
            what to do: hold still, stamp a foot).
    """

    def __init__(self, method: MethodConfig, subject: Subject, sensors: dict[str, str],
                 cameras: dict[str, Camera] | None = None, layouts: dict[str, str] | None = None,
                 *, skeleton: Skeleton | None = None, clock_offset_s: float | None = None,
                 pose: str | None = None, heading_axis: str | None = None,
                 reference: str | None = None, meta: dict | None = None,
                 max_wait_s: float = 0.1, on_state=None):
        if not sensors:
            raise FgposerError("live: expected at least one IMU sensor")
        self.method = method
        self.subject = subject
        self.skeleton = skeleton or Skeleton.from_height(subject.height_m)
        self._fit_body = skeleton is None  # else the body given is used as it is
        self.cameras = dict(cameras or {})
        self.layouts = dict(layouts or {})
        missing = set(self.cameras) - set(self.layouts)
        if missing:
            raise FgposerError(f"live: no keypoint layout for camera(s) {sorted(missing)}")
        self._imu = {name: _ImuBuffer(segment) for name, segment in sensors.items()}
        self._kp: dict[str, tuple[_Growing, _Growing, _Growing]] = {}
        self._options = dict(clock_offset_s=clock_offset_s, pose=pose,
                             heading_axis=heading_axis, reference=reference)
        self.meta = dict(meta or {})
        self.max_wait_s = max_wait_s
        self._on_state = on_state
        self._startup: Startup | None = None  # made once every sensor has sent a sample
        self.calibration: Calibration | None = None
        self.late_samples = 0
        self.clock_steps: list[tuple[str, float, float]] = []  # (stream, its time, step s)
        self._steps: dict[str, float] = {}
        self._held: dict[str, list[tuple[float, tuple]]] = {}  # a jump, until confirmed
        self._step_pending = False
        self.synthetic_frames = 0  # frames made while the camera was out
        self._clock = _Growing(())
        self._periods: dict[str, tuple[float | None, int]] = {}
        self._late_pending = False
        self._estimator: Estimator | None = None
        self._next_frame = 0
        self._kp_arrival: dict[str, _Growing] = {}
        self._caught_up = False  # since the calibration (CAUGHT_UP_FRAMES)
        self.running_at_s: float | None = None  # perf_counter time of the calibration
        self.caught_up_at_s: float | None = None  # and of the end of the burst after it
        self._results: list = []  # every frame's FrameResult, for to_estimate()
        self._settled: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    # ------------------------------------------------------------------ input

    def push_imu(self, sensor: str, t_s: float, quat_wxyz, acc_m_s2=None, *,
                 arrival_s: float | None = None) -> None:
        """One IMU sample (t_s on the IMU clock; quat R_imuworld_sensor; acc the specific force
        in the sensor frame, or None without accelerometer); ``arrival_s``: when it came in,
        ``time.perf_counter()`` clock (default now), for the latency."""
        buf = self._imu.get(sensor)
        if buf is None:
            raise FgposerError(f"live: unknown sensor {sensor!r}; the sensors are "
                               f"{', '.join(self._imu)}")
        sample = (np.asarray(quat_wxyz, dtype=float),
                  None if acc_m_s2 is None else np.asarray(acc_m_s2, dtype=float),
                  time.perf_counter() if arrival_s is None else arrival_s)
        for t, payload in self._accept(sensor, float(t_s), 0.0, buf.t, sample):
            self._append_imu(buf, t, *payload)

    def _append_imu(self, buf: _ImuBuffer, t_s: float, quat, acc, arrival_s: float) -> None:
        if buf.t.n and t_s <= buf.t.data[buf.t.n - 1]:
            self._late(t_s)
            return
        if acc is not None and buf.acc is None:
            if buf.t.n:
                self.late_samples += 1  # an accelerometer that appears mid-stream: ignored
                return
            buf.acc = _Growing((3,))
        buf.t.append(t_s)
        buf.quat.append(quat)
        if buf.acc is not None:
            buf.acc.append(acc if acc is not None else np.nan)
        buf.arrival.append(arrival_s)

    def push_keypoints(self, camera: str, t_s: float, uv_px, conf, *,
                       arrival_s: float | None = None) -> None:
        """One camera frame's detections of the subject (camera clock); ``arrival_s``: when
        the frame came in (for a camera: when it was grabbed, before the detection),
        ``time.perf_counter()`` clock, default now."""
        if camera not in self.cameras:
            raise FgposerError(f"live: unknown camera {camera!r}; the cameras are "
                               f"{', '.join(self.cameras) or 'none'}")
        uv = np.asarray(uv_px, dtype=float)
        if camera not in self._kp:
            self._kp[camera] = (_Growing(()), _Growing(uv.shape), _Growing(uv.shape[:1], 0.0))
            self._kp_arrival[camera] = _Growing(())
        offset = self.calibration.clock_offset_s if self.calibration is not None else 0.0
        sample = (uv, np.asarray(conf, dtype=float),
                  time.perf_counter() if arrival_s is None else arrival_s)
        for t, payload in self._accept(camera, float(t_s), offset, self._kp[camera][0],
                                       sample):
            self._append_keypoints(camera, t, *payload)

    def _append_keypoints(self, camera: str, t_s: float, uv, conf, arrival_s: float) -> None:
        t, uvs, confs = self._kp[camera]
        if t.n and t_s <= t.data[t.n - 1]:
            self._late(t_s)
            return
        t.append(t_s)
        uvs.append(uv)
        confs.append(conf)
        self._kp_arrival[camera].append(arrival_s)

    def _accept(self, stream: str, t_s: float, offset_s: float, times: _Growing,
                sample: tuple) -> list[tuple[float, tuple]]:
        """The samples to append now, re-timed: ``[(t_s, sample)]`` as a rule; ``[]`` while
        a jump of the stream's clock waits to be confirmed; the held run once it is.

        Once running, a sample that jumps more than ``CLOCK_STEP_S`` from its stream's last
        one, forward or back, and lands more than that from the median of the other
        streams' newest times (on the IMU clock: a camera's plus ``offset_s``), may be a
        step of its source's clock (an NTP step, a device reset) or stray packets (a late
        burst, a corrupt timestamp). It is held. When the stream goes on from where it was,
        the held samples were stray: they are dropped as late. When it goes on from the
        jump for ``CLOCK_STEP_CONFIRM_S``, the clock stepped: the stream is re-timed by the
        step (the jump less one sample period) from then on, the step is recorded
        (``clock_steps``) and the next frame flagged CLOCK_STEP. While it is held the stream
        is silent (its frames wait ``max_wait_s``, then go on without it). A stream back
        after a gap lands where the others are, and one delayed in transit keeps its own
        order: neither is a jump.
        """
        t_s -= self._steps.get(stream, 0.0)
        held = self._held.get(stream)
        last = times.data[times.n - 1] if times.n else None
        if held:
            t_held = held[-1][0]
            if t_held < t_s <= t_held + CLOCK_STEP_S:  # the jumped timeline goes on
                held.append((t_s, sample))
                if t_s - held[0][0] < CLOCK_STEP_CONFIRM_S:
                    return []
                step = held[0][0] - last - self._period(stream, times)
                self._steps[stream] = self._steps.get(stream, 0.0) + step
                self.clock_steps.append((stream, held[0][0] - step, step))
                self._step_pending = True
                del self._held[stream]
                return [(t - step, x) for t, x in held]
            for _ in held:  # the old timeline goes on: the held samples were stray
                self._late(t_held)
            del self._held[stream]
        if self.calibration is None or last is None or times.n < 2 \
                or abs(t_s - last) <= CLOCK_STEP_S:
            return [(t_s, sample)]
        newest = [buf.t.data[buf.t.n - 1] for name, buf in self._imu.items()
                  if name != stream and buf.t.n]
        newest += [t.data[t.n - 1] + self.calibration.clock_offset_s
                   for name, (t, _, _) in self._kp.items() if name != stream and t.n]
        if not newest or abs(t_s + offset_s - float(np.median(newest))) <= CLOCK_STEP_S:
            return [(t_s, sample)]
        self._held[stream] = [(t_s, sample)]
        return []

    def _late(self, t_s: float) -> None:
        """A sample older than its stream's last one: dropped, counted, and the next frame
        estimated is flagged LATE_DATA."""
        self.late_samples += 1
        self._late_pending = True

    # ------------------------------------------------------------------ output

    def poll(self, final: bool = False) -> list[LivePose]:
        """The poses that are ready now; ``final`` (the stream has ended) also estimates the
        frames still waiting and settles the window."""
        self._extend_clock(final)
        if self.state != LiveState.RUNNING and not self._calibrate(final):
            return []
        out: list[LivePose] = []
        stepped = 0
        while self._frame_ready(self._next_frame, final):
            out += self._step()
            stepped += 1
        if not final and stepped <= CAUGHT_UP_FRAMES and not self._caught_up:
            self._caught_up = True
            self.caught_up_at_s = time.perf_counter()
        if final and self._estimator is not None:
            for g, T, q in self._estimator.finish():
                self._settled[g] = (T, q)
                out.append(LivePose("smoothed", g, float(self._estimator.meas.t_s[g]), T, q))
        return out

    def to_estimate(self):
        """Everything estimated so far as an ``Estimate`` (what ``run`` writes), the frames a
        restart left without a smoothed value keeping the online one."""
        from fgposer.estimator.run import Estimate

        if self._estimator is None:
            raise FgposerError(f"live: nothing was estimated ({self.state.value}: "
                               f"{self.message})")
        rs = self._results
        F = len(rs)
        T_on = np.array([r.T for r in rs]).reshape(F, 4, 4)
        q_on = np.array([r.q for r in rs]).reshape(F, -1)
        T_sm = q_sm = None
        if self.method.temporal:
            T_sm, q_sm = T_on.copy(), q_on.copy()
            for g, (T, q) in self._settled.items():
                if g < F:
                    T_sm[g], q_sm[g] = T, q
        costs = {t: np.array([r.costs.get(t, 0.0) for r in rs]) for t in (rs[0].costs if rs
                                                                          else {})}
        diagnostics = {}
        for key in (rs[0].diagnostics if rs else {}):
            diagnostics[key] = np.array([r.diagnostics[key] for r in rs])
        m = self._estimator.meas
        meas = Measurements(
            t_s=m.t_s.copy(), sensors=m.sensors, imu_segments=m.imu_segments,
            imu_offsets=m.imu_offsets, R_world_bone=m.R_world_bone[:F].copy(),
            acc_world=m.acc_world[:F].copy(),
            keypoints={c: (uv[:F].copy(), conf[:F].copy()) for c, (uv, conf)
                       in m.keypoints.items()},
            layout=dict(m.layout), segment_names=m.segment_names, has_acc=m.has_acc,
            R_world_bone_hold=m.R_world_bone_hold)
        return Estimate(self.method.name, meas.t_s, T_on, q_on, T_sm, q_sm,
                        np.array([r.flags for r in rs], dtype=np.int64), costs,
                        np.array([r.solve_ms for r in rs]), self.calibration, self.skeleton,
                        diagnostics, meas)

    def finish(self) -> list[LivePose]:
        """The end of the stream: every remaining frame, then the window's smoothed poses."""
        return self.poll(final=True)

    # ------------------------------------------------------------------ internals

    @property
    def _frame_camera(self) -> str | None:
        return next(iter(self.cameras), None)

    def _frame_times(self) -> np.ndarray:
        """The frames (camera clock): the first camera's frames and, while that camera is out,
        frames at its rate so that the estimate goes on from the IMUs (``_extend_clock``)."""
        camera = self._frame_camera
        if camera is not None:
            return self._clock.view()
        return next(iter(self._imu.values())).t.view()

    def _extend_clock(self, final: bool) -> None:
        """Add the camera frames that came in; if the camera has been silent for
        ``CAMERA_TIMEOUT_S`` while the IMUs went on, frames at its rate instead."""
        camera = self._frame_camera
        if camera is None or camera not in self._kp:
            return
        times = self._kp[camera][0].view()
        last = self._clock.data[self._clock.n - 1] if self._clock.n else -np.inf
        new = times[np.searchsorted(times, last, side="right"):]
        period = self._period(camera, self._kp[camera][0]) if len(times) > 1 else np.inf
        if len(new) and self.synthetic_frames and new[0] - last > 1.5 * period:
            t = last + period  # the camera is back: the rest of its outage at its rate first
            while t < new[0] - 0.5 * period:
                self._clock.append(t)
                self.synthetic_frames += 1
                t += period
        for t in new:
            self._clock.append(t)
        if len(new) or final or len(times) < 2:
            return
        offset = self.calibration.clock_offset_s if self.calibration is not None else 0.0
        newest = max(b.t.data[b.t.n - 1] for b in self._imu.values()) - offset
        t = self._clock.data[self._clock.n - 1] + period
        while t < newest - CAMERA_TIMEOUT_S:
            self._clock.append(t)
            self.synthetic_frames += 1
            t += period

    @property
    def sensors(self) -> dict[str, str]:
        """Sensor name -> segment."""
        return {name: buf.segment for name, buf in self._imu.items()}

    # the calibration's state (fgposer.estimator.startup.Startup)

    @property
    def state(self) -> LiveState:
        return self._startup.state if self._startup else LiveState.WAITING_FOR_HOLD

    @property
    def message(self) -> str:
        return self._startup.message if self._startup else \
            "stand still in the calibration pose (T-pose or N-pose)"

    @property
    def state_changes(self) -> list[tuple[LiveState, float, str]]:
        return self._startup.state_changes if self._startup else []

    @property
    def hold_window_s(self) -> tuple[float, float] | None:
        return self._startup.hold_window_s if self._startup else None

    def buffered_recording(self, until_s: float | None = None) -> Recording | None:
        """What was pushed so far (up to ``until_s``, IMU and camera samples on their own
        clocks), as a Recording: what the calibration reads. None while a sensor has no
        sample up to ``until_s``."""
        imus = {}
        for name, buf in self._imu.items():
            t = buf.t.view()
            n = len(t) if until_s is None else int(np.searchsorted(t, until_s, side="right"))
            if n == 0:
                if until_s is None:
                    raise FgposerError(f"live: no sample from sensor {name!r} yet")
                return None
            imus[name] = ImuStream(buf.segment, t[:n], buf.quat.view()[:n],
                                   None if buf.acc is None else buf.acc.view()[:n])
        keypoints = {}
        for camera, (t, uv, conf) in self._kp.items():
            from fgposer.body.keypoints import LAYOUTS

            t = t.view()
            n = len(t) if until_s is None else int(np.searchsorted(t, until_s, side="right"))
            if n:
                layout = LAYOUTS[self.layouts[camera]]
                keypoints[camera] = KeypointTrack(layout.name, layout.names, t[:n],
                                                  uv.view()[:n], conf.view()[:n])
        cameras = {c: self.cameras[c] for c in keypoints}
        return Recording("live", self.subject, imus, cameras, keypoints, meta=self.meta)

    def _latest_s(self) -> float:
        ends = [b.t.data[b.t.n - 1] for b in self._imu.values() if b.t.n]
        return min(ends) if len(ends) == len(self._imu) else -np.inf

    def _calibrate(self, final: bool) -> bool:
        """Advance the calibration's state machine; True once running."""
        latest = self._latest_s()
        if not np.isfinite(latest):
            if final:
                silent = [n for n, b in self._imu.items() if b.t.n == 0]
                raise FgposerError(f"live: the stream ended without a sample from sensor(s) "
                                   f"{', '.join(silent)}")
            return False
        if self._startup is None:
            sensors = {n: b.segment for n, b in self._imu.items()}
            self._startup = Startup(
                self.skeleton, reference=default_reference(sensors, self.meta,
                                                           self._options["reference"]),
                stamp=needs_stamp(sensors, {n: b.acc is not None for n, b in self._imu.items()},
                                  bool(self.cameras), self._options["clock_offset_s"]),
                clock_offset_s=self._options["clock_offset_s"], pose=self._options["pose"],
                heading_axis=self._options["heading_axis"], on_state=self._on_state,
                fit_body=self._fit_body)
        first = min(b.t.data[0] for b in self._imu.values())
        calib = self._startup.advance(self.buffered_recording, first, latest, final)
        if calib is None:
            return False
        self.calibration = calib
        if self._fit_body and calib.skeleton is not None:  # fitted to the hold
            self.skeleton = calib.skeleton
        self._start(self.buffered_recording())
        self.running_at_s = time.perf_counter()
        return True

    def _start(self, rec: Recording) -> None:
        skel, calib = self.skeleton, self.calibration
        sensors = tuple(s for s in rec.imus if s in calib.R_bone_sensor)
        segments = np.array([skel.joint_index(rec.imus[s].segment) for s in sensors], dtype=int)
        offsets = np.array([nominal_sensor_position(skel, rec.imus[s].segment)
                            for s in sensors]).reshape(-1, 3)
        self._sensors = sensors
        self._R_sensor_bone = np.array([calib.R_bone_sensor[s].T for s in sensors]
                                       ).reshape(-1, 3, 3)
        meas = _LiveMeasurements(
            sensors, segments, offsets, tuple(skel.joint_names[j] for j in segments),
            np.array([rec.imus[s].acc_m_s2 is not None for s in sensors], dtype=bool),
            {c: self.layouts[c] for c in self.cameras if c in rec.keypoints},
            {c: len(rec.keypoints[c].names) for c in self.cameras if c in rec.keypoints},
            hold_orientations(skel, calib, segments))
        t = self._frame_times()
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 60.0
        self._estimator = Estimator.from_measurements(self.method, skel, calib, meas,
                                                      {c: self.cameras[c] for c in meas.layout},
                                                      dt, rec)
        self._estimator.reset()

    def _frame_time(self, f: int) -> float:
        """Frame f's time on the camera clock (without a camera the frames are the first
        IMU's samples, moved to the camera clock as build_measurements does)."""
        t = float(self._frame_times()[f])
        return t if self._frame_camera else t - self.calibration.clock_offset_s

    def _frame_ready(self, f: int, final: bool) -> bool:
        t = self._frame_times()
        if f >= len(t):
            return False
        if final:
            return True
        need = self._frame_time(f) + self.calibration.clock_offset_s
        newest = max(b.t.data[b.t.n - 1] for b in self._imu.values())
        for buf in self._imu.values():
            last = buf.t.data[buf.t.n - 1]
            if last < need and newest < need + self.max_wait_s:
                return False  # wait for this sensor (unless it has gone silent)
        for camera, (tk, _, _) in self._kp.items():
            if camera != self._frame_camera and tk.data[tk.n - 1] < self._frame_time(f) \
                    and newest < need + self.max_wait_s:
                return False
        return True

    def _period(self, stream: str, t: _Growing) -> float:
        """A stream's sample period: the median spacing of its samples, as build_measurements
        takes it, recomputed only when the stream has doubled in length since the last time
        (a median over the whole stream at every frame would grow with the take)."""
        n, (period, at) = t.n, self._periods.get(stream, (None, 0))
        if period is None or n >= 2 * at:
            period = float(np.median(np.diff(t.view())))
            self._periods[stream] = (period, n)
        return period

    def _rows(self, t_f: float):
        """Frame t_f's measurements, as ``build_measurements`` computes them (the same
        ``bracket`` of each sensor's samples, then SLERP), every sensor at once."""
        calib, N = self.calibration, len(self._sensors)
        tq = t_f + calib.clock_offset_s
        q0, q1 = np.ones((N, 4)), np.ones((N, 4))
        a0, a1 = np.full((N, 3), np.nan), np.full((N, 3), np.nan)
        u, ok = np.zeros(N), np.zeros(N, dtype=bool)
        for n, sensor in enumerate(self._sensors):
            buf = self._imu[sensor]
            t = buf.t.view()
            if len(t) < 2:
                continue
            (i,), (u[n],), (ok[n],) = bracket(np.array([tq]), t, self._period(sensor, buf.t))
            q0[n], q1[n] = buf.quat.data[i], buf.quat.data[i + 1]
            if buf.acc is not None:
                a0[n], a1[n] = buf.acc.data[i], buf.acc.data[i + 1]
        R_wb = np.full((N, 3, 3), np.nan)
        acc = np.full((N, 3), np.nan)
        if ok.any():
            q = slerp_wxyz(q0[ok], q1[ok], u[ok])
            R_ws = calib.R_world_imuworld @ quat_wxyz_to_matrix(q)
            R_wb[ok] = R_ws @ self._R_sensor_bone[ok]
            f = (1.0 - u[ok])[:, None] * a0[ok] + u[ok][:, None] * a1[ok]
            acc[ok] = (R_ws @ f[..., None])[..., 0] + GRAVITY_WORLD_M_S2
        keypoints = {}
        for camera in self._estimator.meas.layout:
            tk, uv, conf = self._kp[camera]
            times = tk.view()
            j = int(np.clip(np.searchsorted(times, t_f), 0, len(times) - 1))
            j_prev = max(j - 1, 0)
            if abs(times[j_prev] - t_f) < abs(times[j] - t_f):
                j = j_prev
            period = self._period(camera, tk) if len(times) > 1 else np.inf
            if abs(times[j] - t_f) <= 0.5 * period + 1e-9:
                keypoints[camera] = (uv.data[j], conf.data[j])
            else:
                keypoints[camera] = (np.full(uv.data.shape[1:], np.nan),
                                     np.zeros(conf.data.shape[1:]))
        return R_wb, acc, keypoints

    def _arrivals(self, f: int, t_f: float) -> tuple[float | None, float | None]:
        """Wall times at which the samples frame f needs arrived: the last of them (its
        camera frame and, per IMU, the first sample past it, which the interpolation waits
        for), and its camera frame's (None for a frame made while the camera was out)."""
        times, frame = [], None
        camera = self._frame_camera
        if camera is not None and camera in self._kp:
            frames = self._kp[camera][0].view()
            j = int(np.searchsorted(frames, t_f))
            if j < len(frames) and frames[j] == t_f:  # a camera frame (not one made without it)
                frame = self._kp_arrival[camera].data[j]
                times.append(frame)
        need = t_f + self.calibration.clock_offset_s
        for buf in self._imu.values():
            i = int(np.searchsorted(buf.t.view(), need))
            if i < buf.arrival.n:
                times.append(buf.arrival.data[i])
        return (max(times) if times else None), frame

    def _step(self) -> list[LivePose]:
        f = self._next_frame
        t_f = self._frame_time(f)
        self._estimator.meas.append(t_f, *self._rows(t_f))
        r = self._estimator.step()
        if self._late_pending:
            r = replace(r, flags=r.flags | Flag.LATE_DATA)
            self._late_pending = False
        if self._step_pending:
            r = replace(r, flags=r.flags | Flag.CLOCK_STEP)
            self._step_pending = False
        self._results.append(r)
        for g, T, q in r.smoothed:
            self._settled[g] = (T, q)
        self._next_frame += 1
        arrival, frame = self._arrivals(f, t_f)
        now = time.perf_counter()
        meas = self._estimator.meas
        out = [LivePose("online", f, t_f, r.T, r.q, r.flags,
                        None if arrival is None else 1e3 * (now - arrival),
                        catch_up=not self._caught_up,
                        camera_latency_ms=None if frame is None else 1e3 * (now - frame))]
        out += [LivePose("smoothed", g, float(meas.t_s[g]), T, q) for g, T, q in r.smoothed]
        return out


__all__ = ["LivePose", "LiveState", "OnlineEstimator"]
