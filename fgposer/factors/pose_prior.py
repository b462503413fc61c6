"""A learned pose prior on the joint angles (beyond the paper), from real motion.

Residual: U_k^T (q - mu_k) / scale, the whitened distance of the pose to the most likely
component k of a Gaussian mixture fitted on ``bvh-train/`` (``fgposer.body.pose_prior``). The
component is chosen at frame f-1's estimate when the frame's factors are built, so the factor
is linear in q: GTSAM's LinearContainerFactor, exact and without a Python callback.

It acts on the mixture's marginal over the DoFs of the joints whose bone or parent bone
carries no IMU (:func:`unmeasured_dofs`; with 13 IMUs the spine, neck, clavicles, shoulders,
wrists and toes, with the sparse 6 nearly every joint): a joint between two IMUs is measured,
and a prior there only pulls it off its sensors.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import gtsam
import numpy as np

from fgposer.body.pose_prior import PosePrior, load_pose_prior, pose_prior_residual
from fgposer.factors import Q
from fgposer.factors.term import FrameContext, Term, Tuned, one


@dataclass(frozen=True)
class PosePriorWeights:
    """lam/2 |U_k^T (q - mu_k) / scale|^2, the mixture's most likely component k (see
    fgposer.body.pose_prior); ``file`` a prior file, empty for the shipped one."""

    enabled: bool = False
    lam: float = 1.0
    scale: float = 1.0
    file: str = ""

    def __post_init__(self) -> None:
        if self.file and not Path(self.file).is_file():
            raise ValueError(f"file: no pose prior file {self.file!r} (expected a .npz "
                             f"written by tools/fit_pose_prior.py, or \"\" for the shipped one)")
        if self.scale <= 0:
            raise ValueError(f"scale: expected a factor > 0, got {self.scale}")


def pose_prior_factor(t: int, prior: PosePrior, k: int, weights: PosePriorWeights,
                      dofs: np.ndarray | None = None, n_dof: int | None = None
                      ) -> gtsam.NonlinearFactor | None:
    """A factor on Q(t) (``n_dof`` angles) pulling it to component ``k``; None when switched
    off. ``prior`` is over the DoFs ``dofs`` of Q (default: all of them, in order)."""
    if not weights.enabled or weights.lam <= 0:
        return None
    d = len(prior.dof_names)
    dofs = np.arange(d) if dofs is None else np.asarray(dofs, dtype=int)
    n_dof = d if n_dof is None else int(n_dof)
    r0, J = pose_prior_residual(np.zeros(d), prior, np.asarray(k), weights.scale)
    w = np.sqrt(weights.lam)
    return _linear(t, w * J, -w * r0, dofs, n_dof)


def _linear(t: int, J: np.ndarray, b: np.ndarray, dofs: np.ndarray, n_dof: int):
    A = np.zeros((len(b), n_dof))
    A[:, dofs] = J
    # A q - b = U_k^T (q_sub - mu_k) / scale; GTSAM's JacobianFactor error is |A x - b|^2 / 2
    linear = gtsam.JacobianFactor(Q(t), A, b, gtsam.noiseModel.Unit.Create(len(b)))
    origin = gtsam.Values()
    origin.insert(Q(t), np.zeros(n_dof))
    return gtsam.LinearContainerFactor(linear, origin)


def unmeasured_dofs(skeleton, sensor_bones) -> np.ndarray:
    """(D,) bool: the DoFs of the joints whose bone or parent bone carries no IMU."""
    carried = np.zeros(skeleton.n_joints, dtype=bool)
    carried[np.asarray(sensor_bones, dtype=int)] = True
    parent = skeleton.parents
    measured = carried & np.where(parent >= 0, carried[np.maximum(parent, 0)], False)
    return ~measured[skeleton.dof_joint]


@lru_cache(maxsize=16)
def _prior(path: str, dof_names: tuple[str, ...], free: tuple[bool, ...]) -> PosePrior:
    return load_pose_prior(path or None, dof_names).marginal(np.array(free))


def _build(ctx: FrameContext) -> list:
    W = ctx.weights.pose_prior
    if not W.enabled or ctx.prev.q is None:
        return []
    skel = ctx.cache.skeleton
    free = unmeasured_dofs(skel, ctx.meas.imu_segments)
    if not free.any():
        return []
    prior = _prior(W.file, tuple(skel.dof_names), tuple(bool(x) for x in free))
    k = int(prior.best_component(ctx.prev.q[free]))
    return one(pose_prior_factor(ctx.f, prior, k, W, np.flatnonzero(free), skel.n_dof))


TERM = Term("pose_prior", PosePriorWeights, _build,
            "a Gaussian-mixture prior over the joint angles, fitted on real motion",
            tuned=(Tuned("lam", 1e-3, 1e-1, window=True),))
