"""Stationary contact over the window (beyond the paper): a sole point in contact does not
slide. Residual p_k[t] - p_k[t-1] (N, 3) m, weighted by the contact confidence, Cauchy."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache, confident_points, custom_factor
from fgposer.factors.robust import robust_rows
from fgposer.factors.term import FrameContext, Term, Tuned, one


@dataclass(frozen=True)
class StationaryContactWeights:
    """A sole point in contact does not move between frames (sigma per frame), Cauchy."""

    enabled: bool = True
    sigma_m: float = 0.003
    cauchy_k: float = 3.0


def stationary_residual(points_prev, points):
    """r (N, 3) m = p[t] - p[t-1], and [r_D_root(t-1), r_D_q(t-1), r_D_root(t), r_D_q(t)]
    (None when the points come without Jacobians)."""
    if points[1] is None:
        return points[0] - points_prev[0], None
    return points[0] - points_prev[0], [-points_prev[1], -points_prev[2], points[1], points[2]]


def stationary_contact_factor(cache: FrameCache, t: int, segments: np.ndarray,
                              offsets: np.ndarray, confidence: np.ndarray,
                              weights: StationaryContactWeights) -> gtsam.CustomFactor | None:
    """A factor on frames t-1 and t for sole points (segments (N,), offsets (N, 3) m) in
    contact with confidences (N,) in [0, 1]; points with confidence 0 are dropped."""
    if not weights.enabled or weights.sigma_m <= 0:
        return None
    points = confident_points(cache, [t - 1, t], segments, offsets, confidence,
                              weights.sigma_m)
    if points is None:
        return None
    segments, offsets, scale, name = points
    n, D = len(segments), cache.skeleton.n_dof

    def evaluate(values: gtsam.Values, linearize: bool):
        pts = [cache.points(values, f, name, segments, offsets, linearize)[1:]
               for f in (t - 1, t)]
        r, jac = stationary_residual(*pts)
        return robust_rows(r, jac, scale, weights.cauchy_k)

    return custom_factor([X(t - 1), Q(t - 1), X(t), Q(t)], [6, D, 6, D], 3 * n, evaluate,
                         "stationary contact")


def _build(ctx: FrameContext) -> list:
    if not (ctx.temporal and ctx.feet_down and ctx.reaches(1)):
        return []
    segments, offsets, confidence = ctx.prev.down_points(ctx.feet_down)
    return one(stationary_contact_factor(ctx.cache, ctx.f, segments, offsets, confidence,
                                         ctx.weights.stationary_contact))


TERM = Term("stationary_contact", StationaryContactWeights, _build,
            "the window's planted sole points do not slide",
            tuned=(Tuned("sigma_m", 0.001, 0.02, window=True),))
