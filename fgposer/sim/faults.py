"""Faults injected into a take: each function returns a new :class:`Recording` with one fault
and everything else as it was; :data:`FAULTS` names the five of the reliability report
(``tools/reliability.py``, ``docs/reliability.md``) with their default parameters; and
:func:`recovery_time_s` is what "recovered" means there.

Times are seconds on each stream's own timestamps (a simulated IMU clock reads 40 ms ahead
of the camera's under the realistic profile; a fault's window is not shifted for that). A
window is half open, ``start_s <= t < start_s + duration_s``. Every fault is written in the
recording format as a real device would show it:

- sensor out: the stream has no samples in the window (a gap in ``t_s``; the estimator reads
  a frame in a gap of more than 2.5 periods as missing and flags it ``sensor_missing``);
- camera blind: the track keeps its frames, with ``conf = 0`` and ``uv_px = NaN``
  (the format's missing detection);
- outlier burst: a share of each frame's detected keypoints moved by a random offset, their
  confidence kept (a detector that is confidently wrong);
- clock step: the camera's timestamps from ``start_s`` on shifted by ``step_s`` against the
  IMUs (a frame then shows the body ``step_s`` before its stamp's time);
- magnetic disturbance: one sensor's orientation output turned about the IMU world's
  vertical (z) by up to ``heading_deg``, smootherstep ramps in and out; its accelerometer
  is untouched (a disturbed magnetometer misleads the AHRS's heading only).

Each fault also records itself in ``meta["fault_<name>"]`` (a one-line description).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from fgposer.errors import FgposerError
from fgposer.geometry import matrix_to_quat_wxyz, quat_wxyz_multiply, rotation_z
from fgposer.recording import ImuStream, KeypointTrack, Recording
from fgposer.sim.motion import smootherstep

if TYPE_CHECKING:
    from fgposer.body import Skeleton

# --------------------------------------------------------------------------- helpers


def _window(t_s: np.ndarray, start_s: float, duration_s: float) -> np.ndarray:
    """(N,) bool: the samples of ``t_s`` with start_s <= t < start_s + duration_s."""
    if not (np.isfinite(start_s) and np.isfinite(duration_s) and duration_s > 0):
        raise FgposerError(f"fault window: expected a finite start and a positive duration, "
                           f"got start {start_s!r} s, duration {duration_s!r} s")
    return (t_s >= start_s) & (t_s < start_s + duration_s)


def _pick(names: Mapping[str, Any], name: str | None, what: str) -> str:
    """``name``, checked against ``names``; None: the first one."""
    if not names:
        raise FgposerError(f"fault: the recording has no {what}")
    if name is None:
        return next(iter(names))
    if name not in names:
        raise FgposerError(f"fault: no {what} {name!r} in the recording "
                           f"(has {', '.join(names)})")
    return name


def _noted(rec: Recording, fault: str, text: str, **changes: Any) -> Recording:
    return replace(rec, **changes, meta={**rec.meta, f"fault_{fault}": text})


def _with_track(rec: Recording, camera: str, fault: str, text: str,
                **fields: np.ndarray) -> Recording:
    old = rec.keypoints[camera]
    track = KeypointTrack(old.layout, old.names, fields.get("t_s", old.t_s),
                          fields.get("uv_px", old.uv_px), fields.get("conf", old.conf),
                          old.video, old.video_offset_s)
    return _noted(rec, fault, text, keypoints={**rec.keypoints, camera: track})


# --------------------------------------------------------------------------- the faults


def sensor_out(rec: Recording, start_s: float, duration_s: float = 1.0,
               sensor: str | None = None) -> Recording:
    """IMU ``sensor`` (default: the first) delivers no sample in the window: its samples
    there are dropped (orientation and specific force alike)."""
    sensor = _pick(rec.imus, sensor, "IMU")
    imu = rec.imus[sensor]
    keep = ~_window(imu.t_s, start_s, duration_s)
    if keep.all():
        raise FgposerError(f"sensor_out: {sensor!r} has no sample in "
                           f"[{start_s}, {start_s + duration_s}) s")
    if keep.sum() < 2:
        raise FgposerError(f"sensor_out: the window would leave {sensor!r} without samples")
    stream = ImuStream(imu.segment, imu.t_s[keep], imu.quat_wxyz[keep],
                       None if imu.acc_m_s2 is None else imu.acc_m_s2[keep], imu.acc_frame)
    return _noted(rec, "sensor_out",
                  f"{sensor}: no samples {start_s:.3f}-{start_s + duration_s:.3f} s",
                  imus={**rec.imus, sensor: stream})


def camera_blind(rec: Recording, start_s: float, duration_s: float = 2.0,
                 camera: str | None = None) -> Recording:
    """Camera ``camera`` (default: the first track) detects nothing in the window: its
    frames there keep their times, with conf 0 and NaN pixels."""
    camera = _pick(rec.keypoints, camera, "keypoint track")
    track = rec.keypoints[camera]
    blind = _window(track.t_s, start_s, duration_s)
    uv, conf = track.uv_px.copy(), track.conf.copy()
    uv[blind], conf[blind] = np.nan, 0.0
    return _with_track(rec, camera, "camera_blind",
                       f"{camera}: conf 0 {start_s:.3f}-{start_s + duration_s:.3f} s",
                       uv_px=uv, conf=conf)


def outlier_burst(rec: Recording, start_s: float, duration_s: float = 1.0,
                  camera: str | None = None, fraction: float = 0.5,
                  offset_px: tuple[float, float] = (50.0, 200.0), seed: int = 0) -> Recording:
    """In every frame of the window, ``fraction`` of the detected keypoints (conf > 0,
    rounded to the nearest count) of ``camera`` move by an offset of uniform random
    direction and a length uniform in ``offset_px`` (px); their conf is kept. The draws
    come from ``np.random.default_rng(seed)``, frame by frame in time order."""
    camera = _pick(rec.keypoints, camera, "keypoint track")
    lo, hi = offset_px
    if not (0.0 <= fraction <= 1.0 and 0.0 <= lo <= hi):
        raise FgposerError(f"outlier_burst: expected fraction in [0, 1] and 0 <= offset_px[0] "
                           f"<= offset_px[1], got {fraction!r}, {offset_px!r}")
    rng = np.random.default_rng(seed)
    track = rec.keypoints[camera]
    uv = track.uv_px.copy()
    for f in np.flatnonzero(_window(track.t_s, start_s, duration_s)):
        detected = np.flatnonzero(track.conf[f] > 0)
        moved = rng.choice(detected, size=int(round(fraction * len(detected))), replace=False)
        angle = rng.uniform(0.0, 2.0 * np.pi, len(moved))
        length = rng.uniform(lo, hi, len(moved))
        uv[f, moved] += length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return _with_track(rec, camera, "outlier_burst",
                       f"{camera}: {fraction:.0%} of detections moved {lo:g}-{hi:g} px "
                       f"{start_s:.3f}-{start_s + duration_s:.3f} s (seed {seed})", uv_px=uv)


def clock_step(rec: Recording, start_s: float, step_s: float = 0.1,
               camera: str | None = None) -> Recording:
    """The clock of ``camera`` steps by ``step_s`` (s) at ``start_s``: every frame stamped
    at or after ``start_s`` is stamped ``step_s`` later, the IMUs unchanged. A step back
    (``step_s < 0``) drops the frames that would not come after the last one before the step
    (a receiver keeps timestamps increasing)."""
    camera = _pick(rec.keypoints, camera, "keypoint track")
    if not (np.isfinite(step_s) and step_s != 0.0):
        raise FgposerError(f"clock_step: expected a finite non-zero step, got {step_s!r} s")
    track = rec.keypoints[camera]
    after = track.t_s >= start_s
    if not after.any():
        raise FgposerError(f"clock_step: {camera!r} has no frame at or after {start_s} s")
    t_s = np.where(after, track.t_s + step_s, track.t_s)
    before = track.t_s[~after]
    # strictly after, beyond float round-off: a frame re-stamped onto an old time is dropped
    keep = ~after | (t_s > (before[-1] if before.size else -np.inf) + 1e-9)
    return _with_track(rec, camera, "clock_step",
                       f"{camera}: clock {1e3 * step_s:+.0f} ms from {start_s:.3f} s",
                       t_s=t_s[keep], uv_px=track.uv_px[keep], conf=track.conf[keep])


def heading_weight(t_s: np.ndarray, start_s: float, duration_s: float,
                   ramp_s: float) -> np.ndarray:
    """(N,) in [0, 1]: 0 outside the window, smootherstep ramps of ``ramp_s`` at both of its
    ends (inside it), 1 in between."""
    _window(t_s, start_s, duration_s)
    if not 0.0 <= ramp_s <= 0.5 * duration_s:
        raise FgposerError(f"heading ramp: expected 0 <= ramp_s <= duration_s / 2, got "
                           f"{ramp_s!r} s for {duration_s!r} s")
    if ramp_s == 0.0:
        return _window(t_s, start_s, duration_s).astype(float)
    end = start_s + duration_s
    return smootherstep((t_s - start_s) / ramp_s) * smootherstep((end - t_s) / ramp_s)


def magnetic_disturbance(rec: Recording, start_s: float, duration_s: float = 5.0,
                         sensor: str | None = None, heading_deg: float = 30.0,
                         ramp_s: float = 0.5) -> Recording:
    """The orientation output of ``sensor`` (default: the first) turned about the IMU
    world's z axis by ``heading_deg`` · :func:`heading_weight` (ramps of ``ramp_s`` inside
    the window): R_imuworld_sensor' = Rz(angle(t)) · R_imuworld_sensor."""
    sensor = _pick(rec.imus, sensor, "IMU")
    imu = rec.imus[sensor]
    angle_rad = np.deg2rad(heading_deg) * heading_weight(imu.t_s, start_s, duration_s, ramp_s)
    quat = quat_wxyz_multiply(matrix_to_quat_wxyz(rotation_z(angle_rad)), imu.quat_wxyz)
    stream = ImuStream(imu.segment, imu.t_s, quat, imu.acc_m_s2, imu.acc_frame)
    return _noted(rec, "magnetic_disturbance",
                  f"{sensor}: heading {heading_deg:+g} deg {start_s:.3f}-"
                  f"{start_s + duration_s:.3f} s (ramps {ramp_s:g} s)",
                  imus={**rec.imus, sensor: stream})


# --------------------------------------------------------------------------- the registry


@dataclass(frozen=True)
class Fault:
    """A fault of the report with its default parameters.

    Attributes:
        name: the registry key; summary: one line for the report.
        inject: ``inject(rec, start_s, **params)`` -> the faulted Recording.
        duration_s: how long the fault lasts, s (0: a step that stays, the clock step).
        params: the defaults passed to ``inject`` besides ``start_s`` and ``duration_s``.
    """

    name: str
    summary: str
    inject: Callable[..., Recording]
    duration_s: float
    params: Mapping[str, Any] = field(default_factory=dict)

    def apply(self, rec: Recording, start_s: float, **overrides: Any) -> Recording:
        """The fault injected at ``start_s`` with the defaults, ``overrides`` replacing them."""
        params = dict(self.params, **overrides)
        if self.duration_s > 0:
            params.setdefault("duration_s", self.duration_s)
        return self.inject(rec, start_s, **params)


FAULTS: Mapping[str, Fault] = MappingProxyType({f.name: f for f in (
    Fault("sensor_out", "right-foot IMU out for 1 s", sensor_out, 1.0, {"sensor": "r_foot"}),
    Fault("camera_blind", "camera blind (conf 0) for 2 s", camera_blind, 2.0),
    Fault("outlier_burst", "50 % of keypoints moved 50-200 px for 1 s", outlier_burst, 1.0,
          {"fraction": 0.5, "offset_px": (50.0, 200.0), "seed": 0}),
    Fault("clock_step", "camera clock steps +100 ms against the IMUs", clock_step, 0.0,
          {"step_s": 0.1}),
    Fault("magnetic_disturbance", "pelvis IMU heading +30 deg for 5 s (0.5 s ramps)",
          magnetic_disturbance, 5.0, {"sensor": "pelvis", "heading_deg": 30.0,
                                      "ramp_s": 0.5}),
)})
"""The five faults of the report, by name, with their default parameters."""

PROTOCOL_CLEARANCE_S = 1.0  # a fault starts at least this long after the foot stamp lands


def mid_take_start_s(rec: Recording, duration_s: float) -> float:
    """Where a fault of ``duration_s`` starts by default: centred on the take's middle (its
    first camera track's, else its first IMU's, time span), but never before the
    calibration protocol is over (``PROTOCOL_CLEARANCE_S`` after ``meta["event_stamp_s"]``,
    else after ``meta["event_tpose_end_s"]``)."""
    stream = next(iter(rec.keypoints.values()), None) or next(iter(rec.imus.values()))
    t0, t1 = float(stream.t_s[0]), float(stream.t_s[-1])
    protocol = rec.meta.get("event_stamp_s", rec.meta.get("event_tpose_end_s", t0))
    start = max(0.5 * (t0 + t1) - 0.5 * duration_s, float(protocol) + PROTOCOL_CLEARANCE_S)
    if start + duration_s > t1:
        raise FgposerError(f"recording {rec.name!r}: a {duration_s:g} s fault does not fit "
                           f"between the protocol's end ({start:.2f} s) and the take's "
                           f"({t1:.2f} s)")
    return start


# --------------------------------------------------------------------------- recovery


def frame_errors_cm(rec: Recording, skeleton: Skeleton, t_s: np.ndarray,
                    T_world_pelvis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(F,) per-frame global MPJPE, cm, over ``fgposer.metrics.EVAL_JOINTS``: estimated
    poses (``T_world_pelvis`` (F, 4, 4), joint angles ``q`` (F, D) rad, of ``skeleton``) at
    frame times ``t_s`` (F,) s against the truth frames of ``rec`` nearest those times."""
    from fgposer.body import forward_kinematics
    from fgposer.estimator.results import truth_frames
    from fgposer.metrics import eval_joint_indices, per_frame_mpjpe_cm

    if rec.truth is None:
        raise FgposerError(f"recording {rec.name!r}: no ground truth to score against")
    idx = truth_frames(rec, np.asarray(t_s, dtype=float))
    joints = eval_joint_indices(skeleton)
    p_est = forward_kinematics(skeleton, T_world_pelvis, q).p_world_joint[:, joints]
    p_true = forward_kinematics(skeleton, rec.truth.T_world_pelvis[idx],
                                rec.truth.joint_angles[idx]).p_world_joint[:, joints]
    return per_frame_mpjpe_cm(p_est, p_true)


def recovery_time_s(t_s: np.ndarray, error_cm: np.ndarray, baseline_cm: np.ndarray,
                    end_s: float, rel: float = 0.2, slack_cm: float = 1.0,
                    hold_s: float = 0.5) -> float:
    """Seconds from ``end_s`` (the fault's end) until the per-frame error is back within the
    undisturbed run's and stays there for ``hold_s``; NaN if it never is (for ``hold_s``
    before the take ends).

    Args:
        t_s: (F,) frame times, s, increasing.
        error_cm: (F,) per-frame error of the faulted run, cm.
        baseline_cm: (F,) the undisturbed run's per-frame error at the same times, cm.
        end_s: s, the fault's end (a step's time for a fault that stays).
        rel, slack_cm: "within" is error <= baseline + max(rel · baseline, slack_cm).
        hold_s: s, how long it must stay within.
    """
    t_s, error_cm, baseline_cm = (np.asarray(a, dtype=float) for a in (t_s, error_cm,
                                                                       baseline_cm))
    if not (t_s.shape == error_cm.shape == baseline_cm.shape and t_s.ndim == 1):
        raise FgposerError(f"recovery_time_s: expected three (F,) arrays, got shapes "
                           f"{t_s.shape}, {error_cm.shape}, {baseline_cm.shape}")
    bad = np.concatenate([[0], np.cumsum(error_cm > baseline_cm
                                         + np.maximum(rel * baseline_cm, slack_cm))])
    first = np.searchsorted(t_s, end_s)  # candidate starts: the frames from the end on
    last = np.searchsorted(t_s, t_s + hold_s + 1e-9)  # each one's hold: frames [i, last)
    for i in range(first, len(t_s)):
        if t_s[-1] - t_s[i] < hold_s - 1e-9:
            break
        if bad[last[i]] == bad[i]:
            return float(max(0.0, t_s[i] - end_s))
    return float("nan")


__all__ = ["FAULTS", "Fault", "camera_blind", "clock_step", "frame_errors_cm",
           "heading_weight",
           "magnetic_disturbance", "mid_take_start_s", "outlier_burst", "recovery_time_s",
           "sensor_out"]
