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

from fgposer.body.skeleton import Skeleton
from fgposer.geometry import exp_so3_and_left_jacobian, hat

_I3 = np.eye(3)


@dataclass(frozen=True)
class _Plan:
    """Index arrays that turn the tree walk into a few batched numpy operations."""

    euler_dof: np.ndarray  # DoF indices of Euler joints
    euler_slot: np.ndarray  # (E, 3) DoF index per slot of each Euler joint, -1 = identity
    euler_joint: np.ndarray  # (E,) joint index of each Euler joint
    euler_K: np.ndarray  # (nE, 3, 3) [a]x of each Euler DoF's axis
    euler_K2: np.ndarray  # (nE, 3, 3) [a]x^2
    euler_used: tuple[np.ndarray, ...]  # per slot k: (E,) bool, joint has a DoF in slot k
    euler_dof_by_slot: tuple[np.ndarray, ...]  # per slot k: DoF indices in that slot
    exp_joint: np.ndarray  # (M,) joint index of each rotation-vector joint
    exp_dof: np.ndarray  # (M, 3) DoF indices of each rotation-vector joint
    exp_axes: np.ndarray  # (M, 3, 3) their component axes as columns
    jumps: tuple[np.ndarray, ...]  # (J + 1,) ancestor pointers per pointer-jumping round
    dof_parent: np.ndarray  # (D,) parent joint of each DoF's joint
    moves: np.ndarray  # (J, D) float: 1 where DoF d moves bone j


def _plan(skel: Skeleton) -> _Plan:
    cached = getattr(skel, "_fk_plan", None)
    if cached is not None:
        return cached
    euler_joint, euler_slot, exp_joint, exp_dof = [], [], [], []
    for j, kind in enumerate(skel.joint_kind):
        dofs = list(range(skel.dof_slices[j].start, skel.dof_slices[j].stop))
        if kind == "euler":
            euler_joint.append(j)
            euler_slot.append(dofs + [-1] * (3 - len(dofs)))
        elif kind == "expmap":
            if len(dofs) != 3:
                raise ValueError(f"expmap joint {skel.joint_names[j]} needs 3 DoF")
            exp_joint.append(j)
            exp_dof.append(dofs)
    J = skel.n_joints
    pointer = np.append(np.where(skel.parents < 0, J, skel.parents), J)
    jumps = []
    while (1 << len(jumps)) < skel.depth.max() + 1:
        jumps.append(pointer)
        pointer = pointer[pointer]
    euler_dof = np.array([d for s in euler_slot for d in s if d >= 0], dtype=int)
    K = hat(skel.dof_axes[euler_dof])
    slot_table = np.array(euler_slot, dtype=int).reshape(-1, 3)
    plan = _Plan(
        euler_dof=euler_dof,
        euler_slot=slot_table,
        euler_joint=np.array(euler_joint, dtype=int),
        euler_K=K,
        euler_K2=K @ K,
        euler_used=tuple(slot_table[:, k] >= 0 for k in range(3)),
        euler_dof_by_slot=tuple(slot_table[slot_table[:, k] >= 0, k] for k in range(3)),
        exp_joint=np.array(exp_joint, dtype=int),
        exp_dof=np.array(exp_dof, dtype=int).reshape(-1, 3),
        exp_axes=np.swapaxes(skel.dof_axes[np.array(exp_dof, dtype=int).reshape(-1, 3)], -1, -2),
        jumps=tuple(jumps),
        dof_parent=skel.parents[skel.dof_joint],
        moves=skel.ancestor[:, skel.dof_joint].astype(float),
    )
    object.__setattr__(skel, "_fk_plan", plan)
    return plan


@dataclass(frozen=True, eq=False)
class Pose:  # frozen, but cached_property may fill its __dict__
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
        R_root = self.T_world_pelvis[:3, :3]
        t_root = self.T_world_pelvis[:3, 3]
        p_D_root = np.empty((len(p), 3, 6))
        p_D_root[:, :, :3] = -hat(p - t_root) @ R_root
        p_D_root[:, :, 3:] = R_root
        # omega_d x (p - p_j(d)) = -[p]_x omega_d - omega_d x p_j(d): one matrix product
        p_D_q = -(hat(p) @ self._axes_T) - self._axis_moment_T
        p_D_q *= self._moves[segments][:, None, :]
        return p_D_root, p_D_q

    @cached_property
    def _axes_T(self) -> np.ndarray:
        return np.ascontiguousarray(self.dof_axis_world.T)  # (3, D)

    @cached_property
    def _axis_moment_T(self) -> np.ndarray:
        """(3, D): omega_d x p_joint(d), the moment part of each DoF's screw."""
        p_joint = self.p_world_joint[self.skeleton.dof_joint]
        return -(hat(p_joint) @ self.dof_axis_world[:, :, None])[:, :, 0].T

    @property
    def _moves(self) -> np.ndarray:
        return _plan(self.skeleton).moves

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
        theta_D_q = Rt @ self._axes_T
        theta_D_q *= self._moves[segments][:, None, :]
        return R, theta_D_root, theta_D_q

    @cached_property
    def lowest_sole_z(self) -> dict[str, float]:
        """Height (m) of the lowest sole point of each foot, {"l": z, "r": z}."""
        out = {}
        for side in ("l", "r"):
            segments, offsets = self.skeleton.sole_points(side)
            out[side] = float(self.points_world(segments, offsets)[..., 2].min())
        return out


def local_rotations(skel: Skeleton, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint rotations parent -> bone and each DoF's axis in the parent bone frame.

    Args:
        q: (..., D) joint angles, rad.
    Returns:
        R_parent_joint (..., J, 3, 3) (identity for the root) and axis_parent (..., D, 3).
    """
    plan = _plan(skel)
    q = np.asarray(q, dtype=float)
    batch = q.shape[:-1]
    J, D = skel.n_joints, skel.n_dof
    R_local = np.empty(batch + (J, 3, 3))
    R_local[..., 0, :, :] = _I3
    axis_parent = np.empty(batch + (D, 3))

    if len(plan.euler_joint):
        # one elementary rotation per Euler DoF (Rodrigues with the precomputed [a]x and
        # [a]x^2), padded to 3 slots per joint with identities
        angle = q[..., plan.euler_dof, None, None]
        slots = np.empty(batch + (D + 1, 3, 3))
        slots[..., -1, :, :] = _I3
        slots[..., plan.euler_dof, :, :] = (
            _I3 + np.sin(angle) * plan.euler_K + (1.0 - np.cos(angle)) * plan.euler_K2
        )
        S = slots[..., plan.euler_slot, :, :]  # (..., E, 3, 3, 3); slot -1 reads the identity
        P1 = S[..., 0, :, :]
        P2 = P1 @ S[..., 1, :, :]
        R_local[..., plan.euler_joint, :, :] = P2 @ S[..., 2, :, :]
        # the axis of slot k turns with the slots before it
        axis_parent[..., plan.euler_dof_by_slot[0], :] = skel.dof_axes[plan.euler_dof_by_slot[0]]
        for k, prefix in ((1, P1), (2, P2)):
            used = plan.euler_used[k]
            axis_parent[..., plan.euler_dof_by_slot[k], :] = (
                prefix[..., used, :, :] @ skel.dof_axes[plan.euler_dof_by_slot[k], :, None]
            )[..., 0]
    if len(plan.exp_joint):
        A = plan.exp_axes  # (M, 3, 3), columns = the components' axes
        rotvec = (A @ q[..., plan.exp_dof, None])[..., 0]
        R_exp, J_left = exp_so3_and_left_jacobian(rotvec)
        R_local[..., plan.exp_joint, :, :] = R_exp
        # Exp(r + dr) = Exp(J_l(r) dr) Exp(r): DoF k turns the bone about J_l(r) A e_k
        axis_parent[..., plan.exp_dof, :] = np.swapaxes(J_left @ A, -1, -2)
    return R_local, axis_parent


def forward_kinematics(skel: Skeleton, T_world_pelvis: np.ndarray, q: np.ndarray) -> Pose:
    """Bone orientations, joint positions and DoF world axes for a pose.

    Args:
        T_world_pelvis: (..., 4, 4) root pose (a gtsam.Pose3's ``matrix()``).
        q: (..., D) joint angles, rad, in ``skel.dof_names`` order.
    """
    T = np.asarray(T_world_pelvis, dtype=float)
    q = np.asarray(q, dtype=float)
    if T.shape[-2:] != (4, 4) or q.shape[-1:] != (skel.n_dof,):
        raise ValueError(f"forward_kinematics: expected T_world_pelvis (..., 4, 4) and q "
                         f"(..., {skel.n_dof}), got {T.shape} and {q.shape}")
    batch = np.broadcast_shapes(T.shape[:-2], q.shape[:-1])
    if batch:  # one frame (the solver's case) needs no broadcasting
        T = np.broadcast_to(T, batch + (4, 4))
        q = np.broadcast_to(q, batch + (skel.n_dof,))
    R_local, axis_parent = local_rotations(skel, q)

    # Chain the transforms T_parent_joint = [R_local, offset] by pointer jumping: after k
    # rounds every joint holds the product over its 2^k nearest ancestors, so
    # ceil(log2(depth + 1)) batched matrix products give every T_world_joint.
    plan = _plan(skel)
    J = skel.n_joints
    chain = np.zeros(batch + (J + 1, 4, 4))  # index J is an identity the root points to
    chain[..., :J, :3, :3] = R_local
    chain[..., :J, :3, 3] = skel.offsets
    chain[..., :, 3, 3] = 1.0
    chain[..., J, :3, :3] = _I3
    chain[..., 0, :, :] = T @ chain[..., 0, :, :]
    for pointer in plan.jumps:
        chain = chain[..., pointer, :, :] @ chain
    R = chain[..., :J, :3, :3]
    p = chain[..., :J, :3, 3]
    # DoF d's axis lives in the parent bone frame of its joint
    dof_axis_world = (R[..., plan.dof_parent, :, :] @ axis_parent[..., None])[..., 0]
    return Pose(skel, T, R, p, dof_axis_world)
