"""The floor over the window (beyond the paper): a sole point in contact is at z = 0.
Residual p_k,z (N,) m, weighted by the contact confidence, Cauchy."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache, confident_points, custom_factor
from fgposer.factors.robust import robust_rows
from fgposer.factors.term import FrameContext, Term, one


@dataclass(frozen=True)
class FloorWeights:
    """A sole point in contact is at z = 0 (sigma), Cauchy."""

    enabled: bool = True
    sigma_m: float = 0.01
    cauchy_k: float = 3.0


def floor_residual(points):
    """r (N, 1) m = p_z, and [r_D_root (N, 1, 6), r_D_q (N, 1, D)]."""
    p, p_D_root, p_D_q = points
    if p_D_root is None:
        return p[:, 2:3], None
    return p[:, 2:3], [p_D_root[:, 2:3], p_D_q[:, 2:3]]


def floor_factor(cache: FrameCache, t: int, segments: np.ndarray, offsets: np.ndarray,
                 confidence: np.ndarray, weights: FloorWeights) -> gtsam.CustomFactor | None:
    """A factor on frame t for sole points in contact (confidence 0 drops a point)."""
    if not weights.enabled or weights.sigma_m <= 0:
        return None
    points = confident_points(cache, [t], segments, offsets, confidence, weights.sigma_m)
    if points is None:
        return None
    segments, offsets, scale, name = points
    n, D = len(segments), cache.skeleton.n_dof

    def evaluate(values: gtsam.Values, linearize: bool):
        r, jac = floor_residual(cache.points(values, t, name, segments, offsets, linearize)[1:])
        return robust_rows(r, jac, scale, weights.cauchy_k)

    return custom_factor([X(t), Q(t)], [6, D], n, evaluate, "floor")


def _build(ctx: FrameContext) -> list:
    if not (ctx.temporal and ctx.feet_down):
        return []
    segments, offsets, confidence = ctx.prev.down_points(ctx.feet_down)
    return one(floor_factor(ctx.cache, ctx.f, segments, offsets, confidence,
                            ctx.weights.floor))


TERM = Term("floor", FloorWeights, _build, "the window's planted sole points at z = 0")
