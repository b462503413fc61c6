"""Foot anchoring for the IMU-only reference method (the paper's reference [3]): a sole point
of the foot in contact is held where the previous frame left it, on the floor.

Residual p_k(X, Q) - target_k (N, 3) m, weighted by the contact confidence, Cauchy. Unlike
the window's stationary-contact term it needs no previous-frame variables: the target is the
previous estimate, so the per-frame solver can use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache, confident_points, custom_factor
from fgposer.factors.robust import robust_rows
from fgposer.factors.term import FrameContext, Term, one


@dataclass(frozen=True)
class AnchorWeights:
    """IMU-only reference: the contact foot's sole point held at the previous estimate."""

    enabled: bool = False
    sigma_m: float = 0.005
    cauchy_k: float = 3.0


def anchor_residual(points, target_world: np.ndarray):
    """r (N, 3) m = p - target, and [r_D_root (N, 3, 6), r_D_q (N, 3, D)]."""
    p, p_D_root, p_D_q = points
    return p - target_world, (None if p_D_root is None else [p_D_root, p_D_q])


def anchor_factor(cache: FrameCache, t: int, segments: np.ndarray, offsets: np.ndarray,
                  target_world: np.ndarray, confidence: np.ndarray,
                  weights: AnchorWeights) -> gtsam.CustomFactor | None:
    """A factor on frame t holding sole points (segments (N,), offsets (N, 3) m) at world
    targets (N, 3) m with confidences (N,); confidence 0 or a non-finite target drops a point."""
    if not weights.enabled or weights.sigma_m <= 0:
        return None
    target = np.asarray(target_world, dtype=float).reshape(-1, 3)
    finite = np.isfinite(target).all(axis=1)
    points = confident_points(cache, [t], segments, offsets, confidence, weights.sigma_m,
                              keep=finite)
    if points is None:
        return None
    segments, offsets, scale, name = points
    c = np.asarray(confidence, dtype=float)
    target = target[np.isfinite(c) & (c > 0) & finite]
    n, D = len(segments), cache.skeleton.n_dof

    def evaluate(values: gtsam.Values, linearize: bool):
        points = cache.points(values, t, name, segments, offsets, linearize)[1:]
        r, jac = anchor_residual(points, target)
        return robust_rows(r, jac, scale, weights.cauchy_k)

    return custom_factor([X(t), Q(t)], [6, D], 3 * n, evaluate, "foot anchor")


def _build(ctx: FrameContext) -> list:
    """The reference method [3]: the lower foot carries the body, held where it was,
    weighted by the paper's contact confidence c_g."""
    if not ctx.weights.anchor.enabled:
        return []
    side = "l" if ctx.lower_foot["l"] else "r"
    segment, offset, p_world = ctx.prev.lowest_point[side]
    return one(anchor_factor(ctx.cache, ctx.f, np.array([segment]), offset[None],
                             (p_world * [1.0, 1.0, 0.0])[None],
                             np.array([ctx.contact_confidence[side]]), ctx.weights.anchor))


TERM = Term("anchor", AnchorWeights, _build,
            "IMU-only reference [3]: the lower foot's sole point held in place")
