"""The two backends that share every factor.

- :class:`PerFrame` (the paper): frame t alone, warm-started from frame t-1, solved to
  convergence by GTSAM's Levenberg-Marquardt, or by scipy's L-BFGS (the paper's
  quasi-Newton) on the same cost and gradient.
- :class:`FixedLag` (ours): GTSAM's IncrementalFixedLagSmoother (or BatchFixedLagSmoother as
  a reference) over a window of ``lag`` frames; each new frame gives an online estimate of
  itself and a smoothed estimate of the frame ``lag`` frames back.
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.optimize import minimize

from fgposer.estimator.methods import MethodConfig
from fgposer.factors import Q, X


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

    def solve(self, f: int, factors: list, T_init: np.ndarray, q_init: np.ndarray):
        """(T (4, 4), q (D,), Values) of frame f from its factors, starting at the warm start."""
        graph = gtsam.NonlinearFactorGraph()
        for factor in factors:
            graph.add(factor)
        start = gtsam.Pose3(T_init)
        graph.add(gtsam.PriorFactorPose3(X(f), start, self.pose_noise))
        graph.add(gtsam.PriorFactorVector(Q(f), q_init, self.angle_noise))
        values = gtsam.Values()
        values.insert(X(f), start)
        values.insert(Q(f), np.asarray(q_init, dtype=float))
        if self.method.solver == "lbfgs":
            result = self._lbfgs(f, graph, values)
        else:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, self.params).optimize()
        return result.atPose3(X(f)).matrix(), result.atVector(Q(f)), result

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

    def __init__(self, method: MethodConfig, dt_s: float):
        self.method = method
        self.dt_s = dt_s
        self.lag = method.lag
        lag_s = (method.lag + 0.5) * dt_s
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
        self.between_noise, self._angle_sigma = _prior_noises(method)
        self.frames: list[int] = []

    def add(self, f: int, factors: list, T_init: np.ndarray, q_init: np.ndarray,
            anchor: tuple[np.ndarray, np.ndarray, float] | None = None) -> gtsam.Values:
        """Add frame f (its factors and initial guess) and return the window's estimate.

        ``anchor`` = (T, q, sigma scale) puts priors on this frame (the first frame of a
        window: the calibration, or the last good estimate after a restart); otherwise a
        weak between-factor ties X(f) to X(f-1).
        """
        graph = gtsam.NonlinearFactorGraph()
        for factor in factors:
            graph.add(factor)
        if anchor is not None:
            T, q, scale = anchor
            pose_noise, angle_sigma = _prior_noises(self.method, scale)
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
        self.smoother.update(graph, values, {X(f): stamp, Q(f): stamp})
        for _ in range(self.method.updates_per_frame - 1):
            self.smoother.update()
        self.frames.append(f)
        return self.smoother.calculateEstimate()
