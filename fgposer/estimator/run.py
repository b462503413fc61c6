"""The estimator, stepwise: one frame at a time over either backend (``Estimator.step``), with
degradation flags and a divergence guard; ``Estimator.run`` is the loop over a whole take."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.estimator.backends import Backend, FixedLag, FrameSolution, PerFrame, Poses
from fgposer.estimator.calibration import Calibration
from fgposer.estimator.clock_steps import find_clock_steps, retime
from fgposer.estimator.measurements import Measurements, build_measurements
from fgposer.estimator.methods import MethodConfig
from fgposer.estimator.poses import pose_angles
from fgposer.estimator.problem import frame_factors, previous_from_pose
from fgposer.estimator.startup import calibrate_causal
from fgposer.factors import registry
from fgposer.factors.frame import FrameCache
from fgposer.factors.term import Previous
from fgposer.flags import Flag
from fgposer.geometry import angle_between
from fgposer.recording import Recording
from fgposer.timing import sample_period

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
# the running median is over this many recent good frames (10 s at 60 Hz): O(1) per frame
# however long the take, and it follows a take whose costs change from one activity to the next
COST_HISTORY_FRAMES = 600


@dataclass(frozen=True, eq=False)
class FrameResult:
    """What one step gives: frame f's online estimate, and the frames whose smoothed value
    became final with it.

    Attributes:
        f: the frame; T (4, 4) T_world_pelvis and q (D,) joint angles, online.
        flags: the frame's ``Flag`` bits; costs: term -> cost at the online estimate.
        solve_ms: wall time to build and solve the frame.
        diagnostics: what the timeline shows of the frame (``Estimate.diagnostics``).
        smoothed: [(frame, T, q)] final smoothed values (fixed-lag only; a restart also
            settles the frames its window held).
        root_cov: with ``uncertainty``, frame -> (3, 3) world-frame marginal covariance of
            the root position, m²: of the frames in ``smoothed`` (fixed-lag), of frame f
            (per frame; none for a restarted frame); frames GTSAM gave none for are NaN.
        uncertainty_ms: the wall time spent on ``root_cov`` (None without ``uncertainty``).
    """

    f: int
    T: np.ndarray
    q: np.ndarray
    flags: int
    costs: dict[str, float]
    solve_ms: float
    diagnostics: dict = field(repr=False, default_factory=dict)
    smoothed: Poses = field(repr=False, default_factory=list)
    root_cov: dict[int, np.ndarray] = field(repr=False, default_factory=dict)
    uncertainty_ms: float | None = None


@dataclass(frozen=True, eq=False)
class Estimate:
    """The estimator's output for F frames (D joint DoF).

    Attributes:
        method: the method's name; t_s (F,) frame times (camera clock).
        T_online, q_online: (F, 4, 4), (F, D) the estimate of each frame when it arrived.
        T_smoothed, q_smoothed: the same after the window (fixed-lag only, else None).
        flags: (F,) int bit field of ``fgposer.flags.Flag``: NO_KEYPOINTS,
            SENSOR_MISSING, NO_CONTACT, RESTARTED, REACQUIRED.
        costs: term -> (F,) cost of that term at the online estimate.
        solve_ms: (F,) wall time to build and solve each frame's graph, ms.
        frame_ms: (F,) wall time of each frame, ms, everything included (the solve, the term
            costs, the divergence check, the bookkeeping, storing the result); None where
            not measured.
        calibration: the calibration used.
        diagnostics: per frame, what the timeline shows: "biweight/<camera>" (F, K),
            "contact_confidence" and "lower_foot" (F, 2) for the left and right foot.
        measurements: the per-frame measurements the estimate was made from.
        root_cov: (F, 3, 3) world-frame covariance of the root (pelvis) position, m², from
            the solver's marginal (``Estimator(..., uncertainty=True)``, else None): of the
            smoothed frame for fixed-lag (the window's marginal as the frame leaves it), of
            the online frame per frame; NaN where unavailable (an indeterminate system, a
            per-frame solution the divergence guard replaced, a frame a restart left without
            a smoothed value, the last window of an interrupted run). docs/estimator.md,
            "Uncertainty".
        uncertainty_ms: (F,) wall time spent computing ``root_cov`` in each frame's step, ms
            (included in ``frame_ms``; fixed-lag: the covariance of the frame leaving the
            window then, and the last frame carries the end-of-take window's); None when off.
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
    frame_ms: np.ndarray | None = field(repr=False, default=None)
    frames_total: int | None = None  # the take's frames; more than len(t_s) when partial
    root_cov: np.ndarray | None = field(repr=False, default=None)
    uncertainty_ms: np.ndarray | None = field(repr=False, default=None)

    @property
    def partial(self) -> bool:
        """Whether the estimate stopped before the end of the take (interrupted)."""
        return self.frames_total is not None and self.frames_total > len(self.t_s)

    def first(self, n: int) -> Estimate:
        """The estimate of the first ``n`` frames (an interrupted run's), views not copies;
        ``frames_total`` keeps the take's length."""
        def cut(a):
            return None if a is None else a[:n]

        return replace(self, t_s=self.t_s[:n], T_online=self.T_online[:n],
                       q_online=self.q_online[:n], T_smoothed=cut(self.T_smoothed),
                       q_smoothed=cut(self.q_smoothed), flags=self.flags[:n],
                       costs={k: v[:n] for k, v in self.costs.items()},
                       solve_ms=self.solve_ms[:n], frame_ms=cut(self.frame_ms),
                       root_cov=cut(self.root_cov), uncertainty_ms=cut(self.uncertainty_ms),
                       diagnostics={k: v[:n] for k, v in self.diagnostics.items()},
                       frames_total=self.frames_total or len(self.t_s))


def _jumped(T_a: np.ndarray, T_b: np.ndarray, frames: int = 1) -> bool:
    """Whether the root moved or turned implausibly far in ``frames`` frames from T_a to T_b
    (the limits grow with ``frames``: after restarts the subject has moved on meanwhile)."""
    if not np.isfinite(T_b).all():
        return True
    move = np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])
    turn = float(angle_between(T_a[:3, :3], T_b[:3, :3]))
    return bool(move > MAX_JUMP_M * frames or turn > min(np.pi, MAX_TURN_RAD * frames))


class Estimator:
    """Online estimation of a recording, frame by frame, with either backend."""

    def __init__(self, rec: Recording, method: MethodConfig, skeleton: Skeleton | None = None,
                 calibration: Calibration | None = None, clock_offset_s: float | None = None,
                 reference: str | None = None, pose: str | None = None,
                 heading_axis: str | None = None, *, uncertainty: bool = False):
        """``skeleton``: the body to estimate with, as it is (default: the calibration's
        ``Calibration.skeleton``, the height's proportions fitted to the hold, or the
        height's); ``reference``: the sensor on the pelvis that carries the subject's heading
        (default: the recording's ``meta["sensor_reference"]``, else the sensor on the
        pelvis); ``pose`` and ``heading_axis``: see ``calibration.calibrate``. Without a
        ``calibration``, the take is calibrated on its start as live does
        (``startup.calibrate_causal``). ``uncertainty``: also compute each frame's marginal
        covariance of the root position (``Estimate.root_cov``; it costs time per frame and
        never changes the estimate)."""
        self.method = method
        self.uncertainty = bool(uncertainty)
        # the body: the one given, else the calibration's, fitted to the camera's view of
        # the hold on top of the height's proportions (issue 24), else the height's
        self.skeleton = skeleton or Skeleton.from_height(rec.subject.height_m)
        self.calibration = calibration or calibrate_causal(
            rec, self.skeleton, reference=reference, clock_offset_s=clock_offset_s, pose=pose,
            heading_axis=heading_axis, fit_body=skeleton is None)
        if skeleton is None and self.calibration.skeleton is not None:
            self.skeleton = self.calibration.skeleton
        # a camera clock that steps partway through: found from its stamps and the feet's
        # motion, its later frames re-timed, and the step said and flagged (clock_steps.py)
        steps = find_clock_steps(rec, self.calibration)
        if steps:
            rec = retime(rec, steps)
            report = dict(self.calibration.report)
            report["clock_steps"] = [
                {"camera": s.camera, "at_s": s.at_s, "step_ms": 1e3 * s.step_s,
                 "lag_before_ms": 1e3 * s.lag_before_s, "lag_after_ms": 1e3 * s.lag_after_s,
                 "correlation": s.correlation} for s in steps]
            report["warnings"] = list(report.get("warnings", [])) + [s.describe()
                                                                     for s in steps]
            self.calibration = replace(self.calibration, report=report)
        self.rec = rec
        self.meas: Measurements = build_measurements(rec, self.skeleton, self.calibration)
        # the first frame (re-timed) after each step carries CLOCK_STEP
        self._clock_step_frames = {int(np.searchsorted(self.meas.t_s, s.at_s - s.step_s - 1e-9))
                                   for s in steps}
        self.cameras = {name: rec.cameras[name] for name in self.meas.keypoints}
        t = self.meas.t_s
        self.dt_s = sample_period(t, fallback=1.0 / 60.0)

    @classmethod
    def from_measurements(cls, method: MethodConfig, skeleton: Skeleton,
                          calibration: Calibration, meas, cameras: dict, dt_s: float,
                          rec: Recording | None = None, *,
                          uncertainty: bool = False) -> Estimator:
        """An estimator over measurements that may still grow (the live estimator appends
        frames to ``meas`` before each ``step``); ``uncertainty`` as for the constructor."""
        self = cls.__new__(cls)
        self.rec, self.method, self.skeleton = rec, method, skeleton
        self.uncertainty = bool(uncertainty)
        self.calibration, self.meas, self.cameras, self.dt_s = calibration, meas, cameras, dt_s
        self._clock_step_frames = set()  # live finds its clock steps from the arrivals
        return self

    # ------------------------------------------------------------------ stepwise

    def _new_backend(self) -> Backend:
        method, calib = self.method, self.calibration
        if method.temporal:
            return FixedLag(method, self.dt_s, 0, calib.T_world_pelvis0, self._q0)
        return PerFrame(method, self.skeleton.n_dof)

    def reset(self) -> None:
        """Start from the calibration's pose at frame 0 (``step`` then goes frame by frame)."""
        skel = self.skeleton
        self._q0 = pose_angles(skel, self.calibration.pose)
        T0 = self.calibration.T_world_pelvis0
        self.f = 0
        self.cache = FrameCache(skel, maxsize=8 * (self.method.lag + 3))
        self.backend = self._new_backend()
        self.window_start = 0
        self.history: Poses = [(-1, T0, self._q0)]  # online estimates since the last restart
        self.prev: Previous = previous_from_pose(forward_kinematics(skel, T0, self._q0),
                                                 self.cameras, self.meas.layout, self._q0)
        # the recent frames' total costs (bounded: the check is O(1) in the take's length)
        self.cost_history: deque[float] = deque(maxlen=COST_HISTORY_FRAMES)
        self.last_good, self.f_good = (T0, self._q0), -1
        self.solution: FrameSolution | None = None

    @property
    def done(self) -> bool:
        return self.f >= self.meas.n_frames

    def step(self) -> FrameResult:
        """Estimate the next frame: build its factors, solve, guard against divergence."""
        f, meas, method = self.f, self.meas, self.method
        start = time.perf_counter()
        diag: dict = {}
        factors, flags = frame_factors(self.cache, f, meas, method, self.cameras, self.prev,
                                       self.window_start, self.dt_s, diag)
        if f in self._clock_step_frames:
            flags |= Flag.CLOCK_STEP
        T_init, q_init = self.backend.initial_guess(f, self.history)
        try:
            solution = self.backend.step(f, [x for t in factors for x in factors[t]],
                                         T_init, q_init)
            T_f, q_f = solution.T, solution.q
        except RuntimeError:  # GTSAM: an indeterminate (numerically singular) system
            solution = None
            T_f, q_f = self.last_good
        solve_ms = 1e3 * (time.perf_counter() - start)

        costs = {t: 0.0 for t in factors}
        if solution is not None:
            for t in factors:
                costs[t] = float(sum(x.error(solution.values) for x in factors[t]))
        total = sum(costs.values())
        diverged = solution is None or _jumped(self.last_good[0], T_f, max(1, f - self.f_good)) \
            or not np.isfinite(q_f).all() or (
                len(self.cost_history) > 30
                and total > MAX_COST_RATIO * max(MIN_COST_SCALE, np.median(self.cost_history)))
        smoothed: Poses = []
        root_cov: dict[int, np.ndarray] = {}
        uncertainty_s = 0.0
        if diverged:
            # restart from the last good frame: its estimate becomes this frame's start
            flags |= Flag.RESTARTED
            T_f, q_f = self.last_good
            smoothed = self.backend.window(before=f)  # the old window's frames, as they are
            if self.uncertainty and method.temporal:  # from the old window, before it goes
                tic = time.perf_counter()
                root_cov.update(zip([g for g, _, _ in smoothed],
                                    self.root_covariance(smoothed), strict=True))
                uncertainty_s += time.perf_counter() - tic
            solution = self.backend.restart(f, T_f, q_f)
            self.window_start = f
            self.history = []
        else:
            self.cost_history.append(total)
            self.last_good, self.f_good = (T_f, q_f), f
        settled: Poses = []
        if solution is not None:
            settled = self.backend.smoothed(f, solution)
            smoothed += settled
        if self.uncertainty:
            tic = time.perf_counter()
            # fixed-lag: the frame leaving the window; per frame: this frame, unless the
            # guard replaced its solution with the last good frame's
            mine = settled if method.temporal else ([] if diverged else [(f, T_f, q_f)])
            root_cov.update(zip([g for g, _, _ in mine], self.root_covariance(mine),
                                strict=True))
            uncertainty_s += time.perf_counter() - tic
        # frames that left the window leave the forward-kinematics cache too
        if f - method.lag - 2 >= self.window_start:
            self.cache.forget(f - method.lag - 2)
        self.history = (self.history + [(f, T_f, q_f)])[-2:]
        self.prev = previous_from_pose(forward_kinematics(self.skeleton, T_f, q_f),
                                       self.cameras, meas.layout, q_f)
        self.solution = solution
        self.f = f + 1
        return FrameResult(f, T_f, q_f, int(flags), costs, solve_ms, diag, smoothed, root_cov,
                           1e3 * uncertainty_s if self.uncertainty else None)

    def finish(self) -> Poses:
        """At the end of the take: the window's frames, as smooth as they get."""
        return self.backend.window(self.solution) if self.solution is not None else []

    def root_covariance(self, poses: Poses) -> np.ndarray:
        """(n, 3, 3) world-frame marginal covariances of the root position, m², of frames
        the last ``step`` or ``finish`` just returned (call it before the next ``step``: a
        frame that has left the window has no marginal to give), each at its pose's
        rotation; NaN where the solver cannot give one (an indeterminate system)."""
        return self.backend.root_covariance(poses)

    def run(self, progress: Callable[[int, int], None] | None = None) -> Estimate:
        """The whole take, frame by frame (``step``), into an Estimate."""
        skel, meas, method = self.skeleton, self.meas, self.method
        F, D = meas.n_frames, skel.n_dof
        T_on, q_on = np.zeros((F, 4, 4)), np.zeros((F, D))
        T_sm = np.zeros((F, 4, 4)) if method.temporal else None
        q_sm = np.zeros((F, D)) if method.temporal else None
        flags = np.zeros(F, dtype=np.int64)
        costs = {t: np.zeros(F) for t in registry.names()}
        solve_ms, frame_ms = np.zeros(F), np.zeros(F)
        diagnostics: dict[str, np.ndarray] = {}
        root_cov = np.full((F, 3, 3), np.nan) if self.uncertainty else None
        uncertainty_ms = np.zeros(F) if self.uncertainty else None

        def settle(poses: Poses) -> None:
            for g, T, q in poses:
                T_sm[g], q_sm[g] = T, q

        self.reset()
        done = 0  # frames whose results are all stored
        try:
            while not self.done:
                start = time.perf_counter()
                r = self.step()
                T_on[r.f], q_on[r.f], flags[r.f], solve_ms[r.f] = r.T, r.q, r.flags, r.solve_ms
                for t, c in r.costs.items():
                    costs[t][r.f] = c
                for key, value in r.diagnostics.items():
                    if key not in diagnostics:
                        diagnostics[key] = np.zeros((F,) + np.shape(value))
                    diagnostics[key][r.f] = value
                if method.temporal:
                    settle(r.smoothed)
                if root_cov is not None:
                    for g, cov in r.root_cov.items():
                        root_cov[g] = cov
                    uncertainty_ms[r.f] = r.uncertainty_ms
                frame_ms[r.f] = 1e3 * (time.perf_counter() - start)
                done = r.f + 1
                if progress is not None:
                    progress(done, F)
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM as the CLI raises it: keep the work
            if done == 0:
                raise
        partial = done < F
        if method.temporal:
            if not partial:
                last = self.finish()
                settle(last)
                if root_cov is not None and last:
                    tic = time.perf_counter()
                    root_cov[[g for g, _, _ in last]] = self.root_covariance(last)
                    spent = 1e3 * (time.perf_counter() - tic)  # on the last frame's account
                    uncertainty_ms[done - 1] += spent
                    frame_ms[done - 1] += spent
            # frames a restart (or the interrupt) left without a smoothed value keep the
            # online one
            missing = T_sm[:, 3, 3] == 0.0
            T_sm[missing], q_sm[missing] = T_on[missing], q_on[missing]
        est = Estimate(method.name, meas.t_s, T_on, q_on, T_sm, q_sm, flags, costs,
                       solve_ms, self.calibration, skel, diagnostics, meas, frame_ms,
                       frames_total=F, root_cov=root_cov, uncertainty_ms=uncertainty_ms)
        return est.first(done) if partial else est
