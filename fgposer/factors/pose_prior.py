"""A learned pose prior on the joint angles (beyond the paper), from real motion.

Residual: U_k^T (q - mu_k) / scale, the whitened distance of the pose to the most likely
component k of a Gaussian mixture fitted on ``bvh-train/`` (``fgposer.body.pose_prior``). The
component is chosen at frame f-1's estimate when the frame's factors are built, so the factor
is linear in q: GTSAM's LinearContainerFactor, exact and without a Python callback. It matters
where no sensor sees a joint: the spine between its IMUs, the clavicles, and, with sparse IMUs
(6 of them), the thighs and upper arms.
"""

from __future__ import annotations

from functools import lru_cache

import gtsam
import numpy as np

from fgposer.body.pose_prior import PosePrior, load_pose_prior, pose_prior_residual
from fgposer.factors import Q
from fgposer.factors.term import FrameContext, Term, one
from fgposer.factors.weights import PosePriorWeights


def pose_prior_factor(t: int, prior: PosePrior, k: int,
                      weights: PosePriorWeights) -> gtsam.NonlinearFactor | None:
    """A factor on Q(t) pulling it to component ``k``; None when switched off."""
    if not weights.enabled or weights.lam <= 0:
        return None
    D = len(prior.dof_names)
    r0, J = pose_prior_residual(np.zeros(D), prior, np.asarray(k), weights.scale)
    w = np.sqrt(weights.lam)
    # A q + r0 = U_k^T (q - mu_k) / scale; GTSAM's JacobianFactor error is |A x - b|^2 / 2
    linear = gtsam.JacobianFactor(Q(t), w * J, -w * r0, gtsam.noiseModel.Unit.Create(D))
    origin = gtsam.Values()
    origin.insert(Q(t), np.zeros(D))
    return gtsam.LinearContainerFactor(linear, origin)


@lru_cache(maxsize=4)
def _prior(path: str, dof_names: tuple[str, ...]) -> PosePrior:
    return load_pose_prior(path or None, dof_names)


def _build(ctx: FrameContext) -> list:
    W = ctx.weights.pose_prior
    if not W.enabled or ctx.prev.q is None:
        return []
    skel = ctx.cache.skeleton
    prior = _prior(W.file, tuple(skel.dof_names))
    k = int(prior.best_component(ctx.prev.q))
    return one(pose_prior_factor(ctx.f, prior, k, W))


TERM = Term("pose_prior", PosePriorWeights, _build,
            "a Gaussian-mixture prior over the joint angles, fitted on real motion")
