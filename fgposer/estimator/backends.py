"""The two backends that share every factor, behind one stepwise interface (:class:`Backend`).

- :class:`PerFrame` (the paper): frame t alone, warm-started from frame t-1, solved to
  convergence by GTSAM's Levenberg-Marquardt, or by scipy's L-BFGS (the paper's
  quasi-Newton) on the same cost and gradient.
- :class:`FixedLag` (ours): GTSAM's IncrementalFixedLagSmoother (or BatchFixedLagSmoother as
  a reference) over a window of ``lag`` frames; each new frame gives an online estimate of
  itself and a smoothed estimate of the frame ``lag`` frames back.

The estimator drives either one frame at a time: ``initial_guess`` -> ``step`` (the frame's
solution) -> ``smoothed`` (the frames whose smoothed value is final now); ``restart`` starts
afresh from a pose (the divergence guard), ``window`` gives the frames still in the window
(their best values so far, at a restart and at the end). ``root_covariance`` gives the
marginal covariance of the root position of frames just returned (``fgposer run
--uncertainty``): of the frame's own graph per frame, of the window fixed-lag.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import gtsam
import numpy as np
from scipy.optimize import minimize

from fgposer.estimator.methods import MethodConfig
from fgposer.factors import Q, X, Y

# the sigma scale of the priors that seed a window on a known pose (the calibration's, or the
# last good frame's after a restart)
SEED_SIGMA_SCALE = 0.05
Poses = list[tuple[int, np.ndarray, np.ndarray]]  # (frame, T (4, 4), q (D,)) each
# what GTSAM raises when a marginal cannot be had: an indeterminate (numerically singular)
# system (RuntimeError), a key no longer (or never) in the graph (IndexError, ValueError)
_MARGINAL_ERRORS = (RuntimeError, IndexError, ValueError)


def root_position_cov_world(cov6: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The world-frame covariance (..., 3, 3), m², of the root position, from GTSAM's Pose3
    marginal covariance ``cov6`` (..., 6, 6) in its tangent order [omega, v] (rotation first,
    body frame) at the pose's rotation ``R`` (..., 3, 3) R_world_pelvis.

    Pose3's retract is T * Exp(xi) (docs/design.md §4): to first order the position moves by
    R v, so Sigma_world = R Sigma_vv R^T (tests/test_uncertainty.py checks it numerically).
    """
    cov6, R = np.asarray(cov6, dtype=float), np.asarray(R, dtype=float)
    return R @ cov6[..., 3:, 3:] @ np.swapaxes(R, -1, -2)


def _marginal_or_nan(marginal, key: int) -> np.ndarray:
    """``marginal(key)`` (6, 6), or NaN where GTSAM cannot give it (or gives non-finite)."""
    try:
        cov = np.asarray(marginal(key), dtype=float)
    except _MARGINAL_ERRORS:
        return np.full((6, 6), np.nan)
    return cov if cov.shape == (6, 6) and np.isfinite(cov).all() else np.full((6, 6), np.nan)


def _world_covs(poses: Poses, cov6: list[np.ndarray]) -> np.ndarray:
    """(n, 3, 3) world-frame root position covariances of ``poses`` from their (6, 6)."""
    if not poses:
        return np.zeros((0, 3, 3))
    R = np.stack([T[:3, :3] for _, T, _ in poses])
    return root_position_cov_world(np.stack(cov6), R)


@dataclass(frozen=True, eq=False)
class FrameSolution:
    """A frame's solution: T (4, 4) T_world_pelvis, q (D,) joint angles, and the solver's
    values (to evaluate the frame's factors at, and for the window's other frames)."""

    T: np.ndarray
    q: np.ndarray
    values: gtsam.Values


class Backend(Protocol):
    """What the estimator calls, frame by frame (both backends implement it)."""

    def initial_guess(self, f: int, history: Poses) -> tuple[np.ndarray, np.ndarray]:
        """Frame f's starting point from the last frames' online estimates (oldest first;
        since the last restart)."""

    def step(self, f: int, factors: list, T_init: np.ndarray,
             q_init: np.ndarray) -> FrameSolution:
        """Add frame f with its factors and solve; RuntimeError when GTSAM finds the system
        indeterminate."""

    def smoothed(self, f: int, solution: FrameSolution) -> Poses:
        """The frames whose smoothed value is final after frame f (none per frame)."""

    def window(self, solution: FrameSolution | None = None,
               before: int | None = None) -> Poses:
        """The frames still in the window (before frame ``before`` only, if given) with their
        current values (from ``solution``, or the smoother's own estimate), for a restart's
        flush and the end of the take."""

    def restart(self, f: int, T: np.ndarray, q: np.ndarray) -> FrameSolution | None:
        """Start afresh at frame f from the pose (T, q): a new window seeded on it."""

    def root_covariance(self, poses: Poses) -> np.ndarray:
        """(n, 3, 3) world-frame marginal covariances, m², of the root position of ``poses``
        (frames just returned by ``step``/``smoothed``/``window``, before the next ``step``
        or ``restart``), NaN for a frame whose marginal GTSAM cannot give."""


def _prior_noises(method: MethodConfig, scale: float = 1.0):
    p = method.weights.prior
    pose = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, p.root_sigma_rad),
                                                  np.full(3, p.root_sigma_m)] * scale)
    return pose, p.angles_sigma_rad * scale


class PerFrame:
    """Solve each frame on its own (with a weak prior at the warm start for conditioning)."""

    def __init__(self, method: MethodConfig, n_dof: int):
        self.method = method
        self.n_dof = n_dof
        self.pose_noise, angle_sigma = _prior_noises(method)
        self.angle_noise = gtsam.noiseModel.Isotropic.Sigma(n_dof, angle_sigma)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(method.max_iterations)
        # converged when an iteration lowers the cost by less than 0.1%: on the paper's cost
        # the further iterations move the pose by well under a millimetre (bench_speed.py)
        params.setRelativeErrorTol(method.relative_tolerance)
        params.setAbsoluteErrorTol(1e-10)
        params.setlambdaInitial(1e-4)
        self.params = params
        self._last = None  # (frame, graph, solution) of the last solve, for root_covariance

    def initial_guess(self, f: int, history: Poses) -> tuple[np.ndarray, np.ndarray]:
        """The paper's warm start: frame f-1 itself."""
        _, T, q = history[-1]
        return T, q

    def step(self, f: int, factors: list, T_init: np.ndarray,
             q_init: np.ndarray) -> FrameSolution:
        """Frame f from its factors, starting at the warm start (with weak priors there)."""
        graph = gtsam.NonlinearFactorGraph()
        for factor in factors:
            graph.add(factor)
        start = gtsam.Pose3(T_init)
        graph.add(gtsam.PriorFactorPose3(X(f), start, self.pose_noise))
        graph.add(gtsam.PriorFactorVector(Q(f), q_init, self.angle_noise))
        values = gtsam.Values()
        values.insert(X(f), start)
        values.insert(Q(f), np.asarray(q_init, dtype=float))
        self._last = None
        if self.method.solver == "lbfgs":
            result = self._lbfgs(f, graph, values)
        else:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, self.params).optimize()
        self._last = (f, graph, result)
        return FrameSolution(result.atPose3(X(f)).matrix(), result.atVector(Q(f)), result)

    def smoothed(self, f: int, solution: FrameSolution) -> Poses:
        return []

    def window(self, solution: FrameSolution | None = None,
               before: int | None = None) -> Poses:
        return []

    def restart(self, f: int, T: np.ndarray, q: np.ndarray) -> FrameSolution | None:
        """Nothing to reset: each frame is solved on its own."""
        self._last = None
        return None

    def root_covariance(self, poses: Poses) -> np.ndarray:
        """The last solved frame's marginal (``gtsam.Marginals`` of its own graph, its weak
        warm-start priors included, linearised at the solution); NaN for any other frame."""
        last, marginals = self._last, None
        cov6 = []
        for g, _, _ in poses:
            if last is None or last[0] != g:
                cov6.append(np.full((6, 6), np.nan))
                continue
            if marginals is None:
                try:
                    marginals = gtsam.Marginals(last[1], last[2])
                except _MARGINAL_ERRORS:
                    cov6.append(np.full((6, 6), np.nan))
                    continue
            cov6.append(_marginal_or_nan(marginals.marginalCovariance, X(g)))
        return _world_covs(poses, cov6)

    def _lbfgs(self, f: int, graph, values):
        """The paper's quasi-Newton: L-BFGS on the tangent space at the warm start, with the
        exact gradient from the linearised (robust-reweighted) system."""
        n = 6 + self.n_dof

        def at(x: np.ndarray) -> gtsam.Values:
            delta = gtsam.VectorValues()
            delta.insert(X(f), x[:6])
            delta.insert(Q(f), x[6:])
            return values.retract(delta)

        def cost(x: np.ndarray):
            v = at(x)
            grad = graph.linearize(v).gradientAtZero()
            # the gradient is in the tangent at v; near the solution the tangent spaces at
            # v and at the start agree to first order (an exact chart would need J_r^-1)
            return graph.error(v), np.r_[grad.at(X(f)), grad.at(Q(f))]

        res = minimize(cost, np.zeros(n), jac=True, method="L-BFGS-B",
                       options={"maxiter": 10 * self.method.max_iterations, "gtol": 1e-9})
        return at(res.x)


class FixedLag:
    """A sliding window of ``method.lag`` frames in a fixed-lag smoother."""

    def __init__(self, method: MethodConfig, dt_s: float, f0: int = 0,
                 T0: np.ndarray | None = None, q0: np.ndarray | None = None):
        """A window whose first frame ``f0`` is seeded on (T0, q0) (priors of
        ``SEED_SIGMA_SCALE`` times the usual sigmas) when it is added."""
        self.method = method
        self.dt_s = dt_s
        self.lag = method.lag
        self.between_noise, self._angle_sigma = _prior_noises(method)
        # the correction of the IMU world's heading, Y(f) (fgposer.factors.imu_world_yaw):
        # seeded at 0 with the calibration's heading sigma, a random walk from frame to frame;
        # a restart seeds the new window on the last estimate with the same sigma
        self.yaw = method.imu_world_yaw_sigma_deg > 0
        self.yaw_prior = gtsam.noiseModel.Isotropic.Sigma(
            1, np.deg2rad(max(method.imu_world_yaw_sigma_deg, 1e-9)))
        walk = np.deg2rad(method.imu_world_yaw_drift_deg_per_sqrt_s) * np.sqrt(dt_s)
        self.yaw_walk = gtsam.noiseModel.Isotropic.Sigma(1, max(walk, 1e-9))
        self.h = 0.0  # the last frame's estimate, rad
        self._new_smoother()
        self._seed = None if T0 is None else (f0, T0, q0)

    def _new_smoother(self) -> None:
        method = self.method
        lag_s = (method.lag + 0.5) * self.dt_s
        if method.solver == "batch":
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(method.max_iterations)
            self.smoother = gtsam.BatchFixedLagSmoother(lag_s, params)
        else:
            params = gtsam.ISAM2Params()
            params.setRelinearizeThreshold(method.relinearize_threshold)
            params.relinearizeSkip = 1
            params.findUnusedFactorSlots = True
            self.smoother = gtsam.IncrementalFixedLagSmoother(lag_s, params)
        self.frames: list[int] = []

    def initial_guess(self, f: int, history: Poses) -> tuple[np.ndarray, np.ndarray]:
        """Frame f-1 moved on at its velocity, once two frames of this window exist."""
        if len(history) >= 2 and history[-2][0] == f - 2 and history[-2][0] >= self.start:
            (_, T2, q2), (_, T1, q1) = history[-2], history[-1]
            return T1 @ (np.linalg.inv(T2) @ T1), 2.0 * q1 - q2
        _, T, q = history[-1]
        return T, q

    @property
    def start(self) -> int:
        """The window's first frame (since the last restart)."""
        return self.frames[0] if self.frames else (self._seed[0] if self._seed else 0)

    def step(self, f: int, factors: list, T_init: np.ndarray,
             q_init: np.ndarray) -> FrameSolution:
        """Add frame f (its factors and initial guess) and solve the window.

        The window's first frame gets priors on its seed; each later one a weak
        between-factor tying X(f) to X(f-1). With ``imu_world_yaw_sigma_deg``, Y(f) too:
        a prior on the first, a random walk from Y(f-1) for the later ones.
        """
        graph = gtsam.NonlinearFactorGraph()
        for factor in factors:
            graph.add(factor)
        first = self._seed is not None and self._seed[0] == f
        if first:
            _, T, q = self._seed
            self._seed = None
            pose_noise, angle_sigma = _prior_noises(self.method, SEED_SIGMA_SCALE)
            graph.add(gtsam.PriorFactorPose3(X(f), gtsam.Pose3(T), pose_noise))
            graph.add(gtsam.PriorFactorVector(
                Q(f), np.asarray(q, dtype=float),
                gtsam.noiseModel.Isotropic.Sigma(len(q), angle_sigma)))
        else:
            graph.add(gtsam.BetweenFactorPose3(X(f - 1), X(f), gtsam.Pose3(),
                                               self.between_noise))
            # joint angles no sensor sees (the toes, the spine between its IMUs) need a
            # reference before the smoothness terms reach them: a weak pull to the guess
            graph.add(gtsam.PriorFactorVector(
                Q(f), np.asarray(q_init, dtype=float),
                gtsam.noiseModel.Isotropic.Sigma(len(q_init), self._angle_sigma)))
        values = gtsam.Values()
        values.insert(X(f), gtsam.Pose3(T_init))
        values.insert(Q(f), np.asarray(q_init, dtype=float))
        stamp = f * self.dt_s
        stamps = {X(f): stamp, Q(f): stamp}
        if self.yaw:
            h = np.array([self.h])
            graph.add(gtsam.PriorFactorVector(Y(f), h, self.yaw_prior) if first
                      else gtsam.BetweenFactorVector(Y(f - 1), Y(f), np.zeros(1),
                                                     self.yaw_walk))
            values.insert(Y(f), h)
            stamps[Y(f)] = stamp
        self.smoother.update(graph, values, stamps)
        for _ in range(self.method.updates_per_frame - 1):
            self.smoother.update()
        self.frames.append(f)
        result = self.smoother.calculateEstimate()
        if self.yaw:
            self.h = float(result.atVector(Y(f))[0])
        return FrameSolution(result.atPose3(X(f)).matrix(), result.atVector(Q(f)), result)

    def smoothed(self, f: int, solution: FrameSolution) -> Poses:
        """Frame f - lag, which leaves the window now."""
        back = f - self.lag
        if back < self.start:
            return []
        return [(back, solution.values.atPose3(X(back)).matrix(),
                 solution.values.atVector(Q(back)))]

    def window(self, solution: FrameSolution | None = None,
               before: int | None = None) -> Poses:
        """The frames still in the window (the last ``lag + 1``; those before ``before``
        only), at ``solution`` or at the smoother's current estimate (none if the smoother
        that failed has none to give)."""
        if solution is not None:
            values = solution.values
        else:
            try:
                values = self.smoother.calculateEstimate()
            except RuntimeError:
                return []
        last = self.frames[-1] if self.frames else self.start
        stop = last + 1 if before is None else min(last + 1, before)
        return [(g, values.atPose3(X(g)).matrix(), values.atVector(Q(g)))
                for g in range(max(self.start, last - self.lag), stop) if values.exists(X(g))]

    def restart(self, f: int, T: np.ndarray, q: np.ndarray) -> FrameSolution:
        """A new window whose first frame f is seeded on (T, q), added now without factors."""
        self._new_smoother()
        self._seed = (f, T, q)
        return self.step(f, [], T, q)

    def root_covariance(self, poses: Poses) -> np.ndarray:
        """The window's marginals of frames still in it: iSAM2's ``marginalCovariance`` (of
        the Bayes tree, i.e. the window's system linearised at iSAM2's linearisation point,
        the marginal factor of the frames already gone included); for the batch smoother
        ``gtsam.Marginals`` of its graph at its estimate (slow: every factor relinearised)."""
        if not poses:
            return np.zeros((0, 3, 3))
        if self.method.solver == "batch":
            try:
                graph = self.smoother.getFactors()
                marginal = gtsam.Marginals(graph, self.smoother.calculateEstimate()) \
                    .marginalCovariance
            except _MARGINAL_ERRORS:
                return np.full((len(poses), 3, 3), np.nan)
        else:
            marginal = self.smoother.marginalCovariance
        return _world_covs(poses, [_marginal_or_nan(marginal, X(g)) for g, _, _ in poses])
