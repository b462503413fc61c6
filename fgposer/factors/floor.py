"""The floor over the window (beyond the paper): a sole point in contact is at z = 0, and no
sole point is below it.

- Contact: residual p_k,z (N,) m for the lowest sole point of each foot that is down,
  weighted by the contact confidence, Cauchy.
- Clearance: residual min(p_k,z, 0) (6,) m for every sole point (heel, ball and toe of both
  feet) in every frame, whether a foot is down or not, plain least squares: a hard physical
  bound, so its pull must not fade the deeper a foot goes (a Cauchy's does). Without a foot
  IMU (the sparse layouts) nothing tells a foot is down when the ankle's motion is doubtful,
  and then nothing but this keeps the legs out of the floor: on a squat of bvh/ 13_29 with
  sparse6 the window's toes went 75 cm below it as the depth ran off along the camera's ray.
"""

from __future__ import annotations

import gtsam
import numpy as np

from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache, confident_points, custom_factor
from fgposer.factors.robust import robust_rows
from fgposer.factors.term import FrameContext, Term, one
from fgposer.factors.weights import FloorWeights


def floor_residual(points):
    """r (N, 1) m = p_z, and [r_D_root (N, 1, 6), r_D_q (N, 1, D)]."""
    p, p_D_root, p_D_q = points
    if p_D_root is None:
        return p[:, 2:3], None
    return p[:, 2:3], [p_D_root[:, 2:3], p_D_q[:, 2:3]]


def clearance_residual(points):
    """r (N, 1) m = min(p_z, 0), and [r_D_root (N, 1, 6), r_D_q (N, 1, D)] (zero rows for
    the points above the floor)."""
    p, p_D_root, p_D_q = points
    below = (p[:, 2:3] < 0.0)
    r = np.where(below, p[:, 2:3], 0.0)
    if p_D_root is None:
        return r, None
    return r, [p_D_root[:, 2:3] * below[:, :, None], p_D_q[:, 2:3] * below[:, :, None]]


def clearance_factor(cache: FrameCache, t: int, weights: FloorWeights
                     ) -> gtsam.CustomFactor | None:
    """A factor on frame t that keeps every sole point at or above z = 0."""
    if not weights.enabled or weights.sigma_m <= 0:
        return None
    skel = cache.skeleton
    sides = [skel.sole_points(side) for side in ("l", "r")]
    segments = np.concatenate([s for s, _ in sides])
    offsets = np.concatenate([o for _, o in sides])
    points = confident_points(cache, [t], segments, offsets, np.ones(len(segments)),
                              weights.sigma_m)
    segments, offsets, scale, name = points
    n, D = len(segments), skel.n_dof

    def evaluate(values: gtsam.Values, linearize: bool):
        r, jac = clearance_residual(cache.points(values, t, name, segments, offsets,
                                                 linearize)[1:])
        rows = (r * scale).ravel()
        if jac is None:
            return rows, None
        return rows, [(j * scale[..., None]).reshape(-1, j.shape[-1]) for j in jac]

    return custom_factor([X(t), Q(t)], [6, D], n, evaluate, "floor")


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
    if not ctx.temporal:
        return []
    factors = one(clearance_factor(ctx.cache, ctx.f, ctx.weights.floor))
    if ctx.feet_down:
        segments, offsets, confidence = ctx.prev.down_points(ctx.feet_down)
        factors += one(floor_factor(ctx.cache, ctx.f, segments, offsets, confidence,
                                    ctx.weights.floor))
    return factors


TERM = Term("floor", FloorWeights, _build,
            "the window's planted sole points at z = 0, and no sole point below it")
