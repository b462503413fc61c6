"""Compiled kernels (numba) for forward kinematics and point Jacobians.

Python-level numpy spends about a microsecond per small array operation, and forward
kinematics of a 22-joint tree is a few hundred of them; the solver calls it at every
linearisation point of every frame. These loops do the same arithmetic in compiled code.
They are the only implementation: ``fgposer.body.kinematics`` calls them and the tests check
them against central differences and the T-pose.

Joint kinds: 0 root (no DoF), 1 Euler (R = Exp(a_0 q_0) Exp(a_1 q_1) ..., about the moving
axes), 2 rotation vector (R = Exp(sum_k a_k q_k)), see skeleton.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit

SMALL_ANGLE = 1e-6


@njit(cache=True, inline="always")
def _mm3(A, B, out):
    """out = A @ B for 3x3 (no BLAS call: these are tiny)."""
    for i in range(3):
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        for j in range(3):
            out[i, j] = a0 * B[0, j] + a1 * B[1, j] + a2 * B[2, j]


@njit(cache=True, inline="always")
def _mv3(A, v, out):
    """out = A @ v for 3x3 and 3."""
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]


@njit(cache=True)
def _axis_rotation(a0, a1, a2, angle, out):
    """Rodrigues for a unit axis, into out (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    v = 1.0 - c
    out[0, 0] = c + a0 * a0 * v
    out[0, 1] = a0 * a1 * v - a2 * s
    out[0, 2] = a0 * a2 * v + a1 * s
    out[1, 0] = a1 * a0 * v + a2 * s
    out[1, 1] = c + a1 * a1 * v
    out[1, 2] = a1 * a2 * v - a0 * s
    out[2, 0] = a2 * a0 * v - a1 * s
    out[2, 1] = a2 * a1 * v + a0 * s
    out[2, 2] = c + a2 * a2 * v


@njit(cache=True)
def _exp_and_left_jacobian(w, R, Jl):
    """Exp(w) and J_l(w) for a rotation vector w (3,), into R and Jl (3, 3)."""
    theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    t = max(theta, SMALL_ANGLE)
    sin_t = np.sin(t)
    half = np.sin(0.5 * t) / t
    a = sin_t / t
    b = 2.0 * half * half
    c = (t - sin_t) / (t * t * t)
    W = np.zeros((3, 3))
    W[0, 1], W[0, 2] = -w[2], w[1]
    W[1, 0], W[1, 2] = w[2], -w[0]
    W[2, 0], W[2, 1] = -w[1], w[0]
    W2 = np.empty((3, 3))
    _mm3(W, W, W2)
    for i in range(3):
        for j in range(3):
            e = 1.0 if i == j else 0.0
            R[i, j] = e + a * W[i, j] + b * W2[i, j]
            Jl[i, j] = e + b * W[i, j] + c * W2[i, j]


@njit(cache=True)
def fk_frame(T, q, parents, offsets, kinds, dof_start, dof_count, dof_axes, R, p, axis_world):
    """One frame: bone orientations R (J, 3, 3), joint positions p (J, 3) and the world axis
    of every DoF axis_world (D, 3), from T_world_pelvis (4, 4) and q (D,)."""
    J = parents.shape[0]
    local = np.empty((3, 3))
    tmp = np.empty((3, 3))
    elem = np.empty((3, 3))
    Jl = np.empty((3, 3))
    w = np.empty(3)
    v = np.empty(3)
    for j in range(J):
        if parents[j] < 0:
            for a in range(3):
                for b in range(3):
                    R[j, a, b] = T[a, b]
                p[j, a] = T[a, 3]
            continue
        Rp = R[parents[j]]
        _mv3(Rp, offsets[j], v)
        for i in range(3):
            p[j, i] = p[parents[j], i] + v[i]
        start, count = dof_start[j], dof_count[j]
        if kinds[j] == 2:  # rotation vector
            w[:] = 0.0
            for k in range(count):
                for i in range(3):
                    w[i] += dof_axes[start + k, i] * q[start + k]
            _exp_and_left_jacobian(w, local, Jl)
            _mm3(Rp, Jl, tmp)
            for k in range(count):
                _mv3(tmp, dof_axes[start + k], axis_world[start + k])
        else:  # Euler sequence about the moving axes
            for a in range(3):
                for b in range(3):
                    local[a, b] = 1.0 if a == b else 0.0
            for k in range(count):
                d = start + k
                axis = dof_axes[d]
                _mv3(local, axis, v)
                _mv3(Rp, v, axis_world[d])
                _axis_rotation(axis[0], axis[1], axis[2], q[d], elem)
                _mm3(local, elem, tmp)
                local[:, :] = tmp
        _mm3(Rp, local, R[j])


@njit(cache=True)
def fk_batch(T, q, parents, offsets, kinds, dof_start, dof_count, dof_axes, R, p, axis_world):
    """fk_frame over frames: T (F, 4, 4), q (F, D) -> R (F, J, 3, 3), p (F, J, 3),
    axis_world (F, D, 3)."""
    for f in range(T.shape[0]):
        fk_frame(T[f], q[f], parents, offsets, kinds, dof_start, dof_count, dof_axes, R[f],
                 p[f], axis_world[f])


@njit(cache=True)
def point_jacobians(pts, segments, T, axis_world, p_dof_joint, moves, p_D_root, p_D_q):
    """Jacobians of world points pts (N, 3) on bones ``segments`` (N,):
    p_D_root (N, 3, 6) for the root's right perturbation [omega, v] and p_D_q (N, 3, D),
    column d = omega_d x (p - p_joint(d)) where DoF d moves the point's bone."""
    N, D = pts.shape[0], axis_world.shape[0]
    for n in range(N):
        rx = pts[n, 0] - T[0, 3]
        ry = pts[n, 1] - T[1, 3]
        rz = pts[n, 2] - T[2, 3]
        for c in range(3):  # -[p - t]_x R, then R
            R0, R1, R2 = T[0, c], T[1, c], T[2, c]
            p_D_root[n, 0, c] = -(-rz * R1 + ry * R2)
            p_D_root[n, 1, c] = -(rz * R0 - rx * R2)
            p_D_root[n, 2, c] = -(-ry * R0 + rx * R1)
            p_D_root[n, 0, 3 + c] = R0
            p_D_root[n, 1, 3 + c] = R1
            p_D_root[n, 2, 3 + c] = R2
        s = segments[n]
        for d in range(D):
            if moves[s, d] == 0.0:
                p_D_q[n, 0, d] = 0.0
                p_D_q[n, 1, d] = 0.0
                p_D_q[n, 2, d] = 0.0
                continue
            lx = pts[n, 0] - p_dof_joint[d, 0]
            ly = pts[n, 1] - p_dof_joint[d, 1]
            lz = pts[n, 2] - p_dof_joint[d, 2]
            wx, wy, wz = axis_world[d, 0], axis_world[d, 1], axis_world[d, 2]
            p_D_q[n, 0, d] = wy * lz - wz * ly
            p_D_q[n, 1, d] = wz * lx - wx * lz
            p_D_q[n, 2, d] = wx * ly - wy * lx
