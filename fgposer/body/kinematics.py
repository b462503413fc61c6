"""Forward kinematics of the Skeleton, vectorised over joints, with analytic Jacobians.

Inputs: the root pose ``T_world_pelvis`` (4, 4) and joint angles ``q`` (D,) rad. Leading
batch axes are allowed for the positions and orientations (``T`` (..., 4, 4), ``q`` (..., D)),
e.g. to evaluate a whole motion at once; Jacobians are for one frame.

Jacobians follow GTSAM: the root's Pose3 tangent is xi = [omega, v] (rotation first, body
frame), perturbed on the right, T · Exp(xi); a bone orientation R_world_bone is perturbed on
the right too, R · Exp(theta). So

- ``p_D_root`` (N, 3, 6): d p_world / d xi = [-[p - t]_x R, R]
- ``p_D_q`` (N, 3, D): column d = omega_d x (p - p_joint(d)) where DoF d moves the point
- ``theta_D_root`` (N, 3, 6): [R_world_bone^T R_world_pelvis, 0]
- ``theta_D_q`` (N, 3, D): column d = R_world_bone^T omega_d where DoF d moves the bone

with omega_d the world axis of DoF d at the current pose (``Pose.dof_axis_world``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fgposer.body import _kernels
from fgposer.body.skeleton import Skeleton
from fgposer.errors import FgposerError


@dataclass(frozen=True)
class _Plan:
    """The Skeleton as flat arrays for the compiled kernels."""

    parents: np.ndarray  # (J,) int64
    offsets: np.ndarray  # (J, 3)
    kinds: np.ndarray  # (J,) int64: 0 root, 1 Euler, 2 rotation vector
    dof_start: np.ndarray  # (J,) int64
    dof_count: np.ndarray  # (J,) int64
    dof_axes: np.ndarray  # (D, 3)
    dof_joint: np.ndarray  # (D,) int64
    moves: np.ndarray  # (J, D) float: 1 where DoF d moves bone j


_KINDS = {"root": 0, "euler": 1, "expmap": 2}


def _plan(skel: Skeleton) -> _Plan:
    cached = getattr(skel, "_fk_plan", None)
    if cached is not None:
        return cached
    plan = _Plan(
        parents=np.ascontiguousarray(skel.parents, dtype=np.int64),
        offsets=np.ascontiguousarray(skel.offsets, dtype=float),
        kinds=np.array([_KINDS[k] for k in skel.joint_kind], dtype=np.int64),
        dof_start=np.array([s.start for s in skel.dof_slices], dtype=np.int64),
        dof_count=np.array([s.stop - s.start for s in skel.dof_slices], dtype=np.int64),
        dof_axes=np.ascontiguousarray(skel.dof_axes, dtype=float),
        dof_joint=np.ascontiguousarray(skel.dof_joint, dtype=np.int64),
        moves=np.ascontiguousarray(skel.ancestor[:, skel.dof_joint], dtype=float),
    )
    object.__setattr__(skel, "_fk_plan", plan)
    return plan


@dataclass(frozen=True, eq=False)
class Pose:
    """The result of forward kinematics for one frame (or a batch).

    Attributes:
        skeleton: the model.
        T_world_pelvis: (..., 4, 4) root pose.
        R_world_joint: (..., J, 3, 3) bone orientations.
        p_world_joint: (..., J, 3) m, joint positions.
        dof_axis_world: (..., D, 3) world axis of each DoF at this pose (unit).
    """

    skeleton: Skeleton
    T_world_pelvis: np.ndarray
    R_world_joint: np.ndarray
    p_world_joint: np.ndarray
    dof_axis_world: np.ndarray

    # ------------------------------------------------------------------ points

    def points_world(self, segments: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """World positions (..., N, 3) m of points fixed on bones: ``segments`` (N,) joint
        indices, ``offsets`` (N, 3) m in those bone frames."""
        R = self.R_world_joint[..., segments, :, :]
        return self.p_world_joint[..., segments, :] + np.einsum("...nij,nj->...ni", R, offsets)

    def point_jacobians(
        self, segments: np.ndarray, offsets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points and their Jacobians, for a single frame.

        Returns:
            p_world (N, 3) m; p_D_root (N, 3, 6) for xi = [omega, v]; p_D_q (N, 3, D).
        """
        p = self.points_world(segments, offsets)
        return p, *self._point_jacobians(p, np.asarray(segments, dtype=int))

    def _point_jacobians(self, p: np.ndarray, segments: np.ndarray):
        plan = _plan(self.skeleton)
        n, D = len(p), self.skeleton.n_dof
        p_D_root, p_D_q = np.empty((n, 3, 6)), np.empty((n, 3, D))
        _kernels.point_jacobians(np.ascontiguousarray(p),
                                 np.ascontiguousarray(segments, dtype=np.int64),
                                 np.ascontiguousarray(self.T_world_pelvis), self.dof_axis_world,
                                 self.p_world_joint[plan.dof_joint], plan.moves, p_D_root, p_D_q)
        return p_D_root, p_D_q

    def joint_jacobians(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions (J, 3) and their Jacobians (J, 3, 6), (J, 3, D)."""
        segments = np.arange(self.skeleton.n_joints)
        return self.p_world_joint, *self._point_jacobians(self.p_world_joint, segments)

    # ------------------------------------------------------------------ orientations

    def rotation_jacobians(self, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
        """Bone orientations and their right-perturbation Jacobians, for a single frame.

        Returns:
            R_world_bone (N, 3, 3); theta_D_root (N, 3, 6); theta_D_q (N, 3, D).
        """
        segments = np.asarray(segments, dtype=int)
        R = self.R_world_joint[segments]
        Rt = np.swapaxes(R, -1, -2)
        theta_D_root = np.zeros((len(segments), 3, 6))
        theta_D_root[:, :, :3] = Rt @ self.T_world_pelvis[:3, :3]
        theta_D_q = Rt @ self.dof_axis_world.T
        theta_D_q *= _plan(self.skeleton).moves[segments][:, None, :]
        return R, theta_D_root, theta_D_q

    def lowest_sole_point(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """The lowest of the sole points (``Skeleton.sole_points``) of the ``"l"`` or ``"r"``
        foot: its index (...,) among them (0 heel, 1 ball, 2 toe) and its world position
        (..., 3) m, over the pose's batch axes (:func:`lowest_point`)."""
        return lowest_point(self.points_world(*self.skeleton.sole_points(side)))

    @cached_property
    def lowest_sole_z(self) -> dict[str, float]:
        """Height (m) of the lowest sole point of each foot, {"l": z, "r": z} (over all
        frames of a batched pose)."""
        return {side: float(self.lowest_sole_point(side)[1][..., 2].min()) for side in ("l", "r")}


def lowest_point(points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lowest (least world z) of each set of points (..., S, 3) m: its index (...,) among
    the S and its position (..., 3). For a foot's sole points (heel, ball, toe), the point a
    foot in contact stands on; the first of equally low points."""
    p = np.asarray(points_world, dtype=float)
    k = np.argmin(p[..., 2], axis=-1)
    return k, np.take_along_axis(p, k[..., None, None], axis=-2)[..., 0, :]


def forward_kinematics(skel: Skeleton, T_world_pelvis: np.ndarray, q: np.ndarray) -> Pose:
    """Bone orientations, joint positions and DoF world axes for a pose.

    Args:
        T_world_pelvis: (..., 4, 4) root pose (a gtsam.Pose3's ``matrix()``).
        q: (..., D) joint angles, rad, in ``skel.dof_names`` order.
    """
    T = np.asarray(T_world_pelvis, dtype=float)
    q = np.asarray(q, dtype=float)
    if T.shape[-2:] != (4, 4) or q.shape[-1:] != (skel.n_dof,):
        raise FgposerError(f"forward_kinematics: expected T_world_pelvis (..., 4, 4) and q "
                         f"(..., {skel.n_dof}), got {T.shape} and {q.shape}")
    plan = _plan(skel)
    J, D = skel.n_joints, skel.n_dof
    batch = np.broadcast_shapes(T.shape[:-2], q.shape[:-1])
    args = (plan.parents, plan.offsets, plan.kinds, plan.dof_start, plan.dof_count,
            plan.dof_axes)
    if not batch:  # one frame: the solver's case
        R, p, axes = np.empty((J, 3, 3)), np.empty((J, 3)), np.empty((D, 3))
        _kernels.fk_frame(np.ascontiguousarray(T), np.ascontiguousarray(q), *args, R, p, axes)
        return Pose(skel, T, R, p, axes)
    F = int(np.prod(batch))
    Tf = np.ascontiguousarray(np.broadcast_to(T, batch + (4, 4)).reshape(F, 4, 4))
    qf = np.ascontiguousarray(np.broadcast_to(q, batch + (D,)).reshape(F, D))
    R, p, axes = np.empty((F, J, 3, 3)), np.empty((F, J, 3)), np.empty((F, D, 3))
    _kernels.fk_batch(Tf, qf, *args, R, p, axes)
    return Pose(skel, Tf.reshape(batch + (4, 4)), R.reshape(batch + (J, 3, 3)),
                p.reshape(batch + (J, 3)), axes.reshape(batch + (D, 3)))
