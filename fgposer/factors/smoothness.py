"""Joint-angle smoothness over the window (beyond the paper): a constant-velocity prior.

Residual: (q[t+1] - 2 q[t] + q[t-1]) / dt^2 (rad/s^2), Gaussian with sigma per DoF.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.factors import Q
from fgposer.factors.term import FrameContext, Term, Tuned, one


@dataclass(frozen=True)
class SmoothnessWeights:
    """Joint-angle second difference (q[t+1] - 2 q[t] + q[t-1]) / dt^2 ~ N(0, sigma^2)."""

    enabled: bool = True
    sigma_rad_s2: float = 400.0


def smoothness_residual(q_prev: np.ndarray, q: np.ndarray, q_next: np.ndarray, dt_s: float):
    """Second difference (D,) rad/s^2 and its Jacobians' scalar factors (1, -2, 1) / dt^2."""
    inv = 1.0 / (dt_s * dt_s)
    return (q_next - 2.0 * q + q_prev) * inv, (inv, -2.0 * inv, inv)


def smoothness_factor(t: int, n_dof: int, dt_s: float,
                      weights: SmoothnessWeights) -> gtsam.NonlinearFactor | None:
    """A factor on Q(t-1), Q(t), Q(t+1); None when switched off.

    The residual is linear in q, so the factor is GTSAM's LinearContainerFactor around
    q = 0 (exact, and no Python callback on the solver's hot path).
    """
    if not weights.enabled or weights.sigma_rad_s2 <= 0:
        return None
    inv_sigma = 1.0 / weights.sigma_rad_s2
    _, scales = smoothness_residual(np.zeros(n_dof), np.zeros(n_dof), np.zeros(n_dof), dt_s)
    blocks = [inv_sigma * s * np.eye(n_dof) for s in scales]
    linear = gtsam.JacobianFactor(Q(t - 1), blocks[0], Q(t), blocks[1], Q(t + 1), blocks[2],
                                  np.zeros(n_dof), gtsam.noiseModel.Unit.Create(n_dof))
    origin = gtsam.Values()
    for f in (t - 1, t, t + 1):
        origin.insert(Q(f), np.zeros(n_dof))
    return gtsam.LinearContainerFactor(linear, origin)


def _build(ctx: FrameContext) -> list:
    # a three-frame term: frame f-2 must still be in the window (a lag of 2 or more)
    if not (ctx.temporal and ctx.reaches(2) and ctx.method.lag >= 2):
        return []
    return one(smoothness_factor(ctx.f - 1, ctx.cache.skeleton.n_dof, ctx.dt_s,
                                 ctx.weights.smoothness))


TERM = Term("smoothness", SmoothnessWeights, _build,
            "the window's joint-angle second differences",
            tuned=(Tuned("sigma_rad_s2", 100.0, 2000.0, window=True),))
