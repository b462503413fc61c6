"""The estimator loop: one Estimator interface over both backends, with degradation flags and
a divergence guard."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.estimator.backends import FixedLag, PerFrame
from fgposer.estimator.calibration import Calibration, calibrate
from fgposer.estimator.measurements import Measurements, build_measurements
from fgposer.estimator.methods import MethodConfig
from fgposer.estimator.poses import pose_angles
from fgposer.estimator.problem import RESTARTED, TERMS, frame_factors, previous_from_pose
from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache
from fgposer.geometry import log_so3
from fgposer.recording import Recording

# divergence guard: a frame whose root jumps farther than this from the last good frame (per
# frame since it), or whose cost exceeds the running median by this factor, restarts the
# estimator from the last good frame
MAX_JUMP_M = 0.25  # in one frame (15 m/s at 60 Hz)
MAX_TURN_RAD = np.deg2rad(45.0)
MAX_COST_RATIO = 1e3
# ... the median taken no lower than this: a still hold fits its orientations almost exactly
# (costs ~1e-4 on real Xsens data), and the first steps after it must not look like a
# divergence; a frame's cost is about half its residual count when the noise models are right
MIN_COST_SCALE = 1.0


@dataclass(frozen=True, eq=False)
class Estimate:
    """The estimator's output for F frames (D joint DoF).

    Attributes:
        method: the method's name; t_s (F,) frame times (camera clock).
        T_online, q_online: (F, 4, 4), (F, D) the estimate of each frame when it arrived.
        T_smoothed, q_smoothed: the same after the window (fixed-lag only, else None).
        flags: (F,) int bit field (fgposer.estimator.problem: NO_KEYPOINTS, SENSOR_MISSING,
            NO_CONTACT, RESTARTED).
        costs: term -> (F,) cost of that term at the online estimate.
        solve_ms: (F,) wall time to build and solve each frame.
        calibration: the calibration used.
        diagnostics: per frame, what the timeline shows: "biweight/<camera>" (F, K),
            "contact_confidence" and "lower_foot" (F, 2) for the left and right foot.
        measurements: the per-frame measurements the estimate was made from.
    """

    method: str
    t_s: np.ndarray
    T_online: np.ndarray
    q_online: np.ndarray
    T_smoothed: np.ndarray | None
    q_smoothed: np.ndarray | None
    flags: np.ndarray
    costs: dict[str, np.ndarray]
    solve_ms: np.ndarray
    calibration: Calibration
    skeleton: Skeleton = field(repr=False, default=None)
    diagnostics: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    measurements: Measurements | None = field(repr=False, default=None)


def _jumped(T_a: np.ndarray, T_b: np.ndarray, frames: int = 1) -> bool:
    """Whether the root moved or turned implausibly far in ``frames`` frames from T_a to T_b
    (the limits grow with ``frames``: after restarts the subject has moved on meanwhile)."""
    if not np.isfinite(T_b).all():
        return True
    move = np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])
    turn = np.linalg.norm(log_so3(T_a[:3, :3].T @ T_b[:3, :3]))
    return bool(move > MAX_JUMP_M * frames or turn > min(np.pi, MAX_TURN_RAD * frames))


class Estimator:
    """Online estimation of a recording, frame by frame, with either backend."""

    def __init__(self, rec: Recording, method: MethodConfig, skeleton: Skeleton | None = None,
                 calibration: Calibration | None = None, clock_offset_s: float | None = None,
                 reference: str | None = None, pose: str | None = None,
                 heading_axis: str | None = None):
        """``reference``: the sensor on the pelvis that carries the subject's heading
        (default: the recording's ``meta["sensor_reference"]``, else the sensor on the
        pelvis); ``pose`` and ``heading_axis``: see ``calibration.calibrate``."""
        self.rec = rec
        self.method = method
        self.skeleton = skeleton or Skeleton.from_height(rec.subject.height_m)
        on_pelvis = [name for name, imu in rec.imus.items() if imu.segment == "pelvis"]
        named = rec.meta.get("sensor_reference")
        reference = reference or (named if named in rec.imus else None) or (
            on_pelvis[0] if on_pelvis else None)
        self.calibration = calibration or calibrate(
            rec, self.skeleton, layout_reference=reference, clock_offset_s=clock_offset_s,
            pose=pose, heading_axis=heading_axis)
        self.meas: Measurements = build_measurements(rec, self.skeleton, self.calibration)
        self.cameras = {name: rec.cameras[name] for name in self.meas.keypoints}
        t = self.meas.t_s
        self.dt_s = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 60.0

    def run(self, progress: Callable[[int, int], None] | None = None) -> Estimate:
        skel, meas, method = self.skeleton, self.meas, self.method
        F, D = meas.n_frames, skel.n_dof
        cache = FrameCache(skel, maxsize=8 * (method.lag + 3))
        T_on = np.zeros((F, 4, 4))
        q_on = np.zeros((F, D))
        T_sm = np.zeros((F, 4, 4)) if method.temporal else None
        q_sm = np.zeros((F, D)) if method.temporal else None
        flags = np.zeros(F, dtype=np.int64)
        costs = {term: np.zeros(F) for term in TERMS}
        solve_ms = np.zeros(F)
        diagnostics: dict[str, np.ndarray] = {}
        T_prev = self.calibration.T_world_pelvis0
        q_prev = pose_angles(skel, self.calibration.pose)
        prev = previous_from_pose(forward_kinematics(skel, T_prev, q_prev), self.cameras,
                                  meas.layout)
        backend = PerFrame(method, D) if not method.temporal else FixedLag(method, self.dt_s)
        window_start, anchor = 0, (T_prev, q_prev, 0.05)
        cost_history: list[float] = []
        last_good, f_good = (T_prev, q_prev), -1
        for f in range(F):
            start = time.perf_counter()
            diag: dict = {}
            factors, frame_flags = frame_factors(cache, f, meas, method, self.cameras, prev,
                                                 window_start, self.dt_s, diag)
            all_factors = [x for term in TERMS for x in factors[term]]
            # the window starts a new frame at frame f-1 moved on at its velocity; the
            # per-frame solve (the paper) warm-starts at frame f-1 itself
            if method.temporal and f >= 2 and window_start <= f - 2 \
                    and not flags[f - 1] & RESTARTED:
                step = np.linalg.inv(T_on[f - 2]) @ T_on[f - 1]
                T_init, q_init = T_on[f - 1] @ step, 2.0 * q_on[f - 1] - q_on[f - 2]
            else:
                T_init, q_init = T_prev, q_prev
            failed = False
            try:
                if method.temporal:
                    estimate = backend.add(f, all_factors, T_init, q_init, anchor)
                    anchor = None
                    T_f, q_f = estimate.atPose3(X(f)).matrix(), estimate.atVector(Q(f))
                else:
                    T_f, q_f, estimate = backend.solve(f, all_factors, T_init, q_init)
            except RuntimeError:  # GTSAM: an indeterminate (numerically singular) system
                failed = True
                T_f, q_f = last_good
                estimate = None
            solve_ms[f] = 1e3 * (time.perf_counter() - start)

            total = 0.0
            for term in TERMS if estimate is not None else ():
                c = float(sum(x.error(estimate) for x in factors[term]))
                costs[term][f] = c
                total += c
            diverged = failed or _jumped(last_good[0], T_f, max(1, f - f_good)) \
                or not np.isfinite(q_f).all() or (
                    len(cost_history) > 30
                    and total > MAX_COST_RATIO * max(MIN_COST_SCALE, np.median(cost_history)))
            if diverged:
                # restart from the last good frame: its estimate becomes this frame's start
                frame_flags |= RESTARTED
                T_f, q_f = last_good
                if method.temporal:
                    self._smoothed_flush(backend, T_sm, q_sm, f)
                    backend = FixedLag(method, self.dt_s)
                    estimate = backend.add(f, [], T_f, q_f, (T_f, q_f, 0.05))
                    window_start = f
                else:
                    estimate = None
            else:
                cost_history.append(total)
                last_good, f_good = (T_f, q_f), f
            T_on[f], q_on[f], flags[f] = T_f, q_f, frame_flags
            if method.temporal and estimate is not None:
                back = f - method.lag
                if back >= window_start:
                    T_sm[back] = estimate.atPose3(X(back)).matrix()
                    q_sm[back] = estimate.atVector(Q(back))
                if f == F - 1:  # the end: the window's frames are as smooth as they get
                    for g in range(max(window_start, F - method.lag), F):
                        T_sm[g] = estimate.atPose3(X(g)).matrix()
                        q_sm[g] = estimate.atVector(Q(g))
                for g in range(window_start, f - method.lag - 1):
                    cache.forget(g)
            for key, value in diag.items():
                if key not in diagnostics:
                    diagnostics[key] = np.zeros((F,) + np.shape(value))
                diagnostics[key][f] = value
            T_prev, q_prev = T_f, q_f
            prev = previous_from_pose(forward_kinematics(skel, T_f, q_f), self.cameras,
                                      meas.layout)
            if progress is not None:
                progress(f + 1, F)
        if T_sm is not None:  # frames a restart left without a smoothed value keep the online
            missing = T_sm[:, 3, 3] == 0.0
            T_sm[missing], q_sm[missing] = T_on[missing], q_on[missing]
        return Estimate(method.name, meas.t_s, T_on, q_on, T_sm, q_sm, flags, costs,
                        solve_ms, self.calibration, skel, diagnostics, meas)

    @staticmethod
    def _smoothed_flush(backend: FixedLag, T_sm, q_sm, f: int) -> None:
        """Before a restart: keep the window's current values as its frames' smoothed ones."""
        try:
            estimate = backend.smoother.calculateEstimate()
        except RuntimeError:  # the smoother that failed may have nothing left to give
            return
        for g in backend.frames:
            if g < f and estimate.exists(X(g)):
                T_sm[g] = estimate.atPose3(X(g)).matrix()
                q_sm[g] = estimate.atVector(Q(g))


def estimate(rec: Recording, method: MethodConfig, skeleton: Skeleton | None = None,
             calibration: Calibration | None = None, clock_offset_s: float | None = None,
             progress: Callable[[int, int], None] | None = None) -> Estimate:
    """Run ``method`` over the whole recording."""
    return Estimator(rec, method, skeleton, calibration, clock_offset_s).run(progress)


