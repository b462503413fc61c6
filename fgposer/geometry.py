"""Rotation helpers on SO(3): exp/log, Jacobians, quaternions, Euler angles, angles between
rotations, SLERP, validators.

Conventions (docs/design.md §2): rotation matrices map child-frame vectors into the parent frame
(``R_a_b @ v_b = v_a``); quaternions are stored (w, x, y, z) and named ``quat_wxyz``; a tangent
vector ``omega`` (rad) perturbs a rotation on the right, ``R · Exp(omega)``, as GTSAM does.

Every function is vectorised over leading axes: ``omega`` of shape (..., 3) gives rotations of
shape (..., 3, 3).

Everything here is our own: it is faster than ``scipy.spatial.transform`` (log, matrix ->
quaternion, Euler angles of a whole BVH clip, angles between and SLERP of rotation pairs), or
scipy has no such thing (the Jacobians, validators, yaw, SO(3) projection), or, for
:func:`exp_so3` and :func:`quat_wxyz_to_matrix` (where scipy is faster), switching would move
every estimate in its last bits. tests/test_geometry.py checks all of it against scipy.
"""

from __future__ import annotations

import numpy as np

from fgposer.errors import FgposerError

# Below this angle (rad) the closed forms lose precision and their Taylor series are used.
_SMALL_ANGLE = 1e-6
# A quaternion whose norm is farther than this from 1 is rejected as not normalised.
QUAT_NORM_TOLERANCE = 1e-3


# --------------------------------------------------------------------------- validators


def check_finite(array: np.ndarray, name: str) -> np.ndarray:
    """Return ``array`` as float64, or raise ValueError naming ``name`` if it holds NaN/inf."""
    array = np.asarray(array, dtype=float)
    bad = ~np.isfinite(array)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise FgposerError(
            f"{name}: expected finite numbers, found {array[first]} at index {first} "
            f"({int(bad.sum())} non-finite values in all)"
        )
    return array


def check_shape(array: np.ndarray, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    """Check the trailing axes of ``array`` against ``shape`` (None matches any length).

    ``shape`` describes the whole array: ``(None, 3)`` means "N rows of 3".
    """
    array = np.asarray(array, dtype=float)
    ok = array.ndim == len(shape) and all(
        want is None or want == got for want, got in zip(shape, array.shape, strict=False)
    )
    if not ok:
        expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise FgposerError(f"{name}: expected shape {expected}, got {array.shape}")
    return array


def check_quat_wxyz(quat_wxyz: np.ndarray, name: str = "quat_wxyz") -> np.ndarray:
    """Validate unit quaternions (w, x, y, z), shape (..., 4); return them as float64.

    Raises ValueError for a wrong last axis, NaN/inf, a zero quaternion, or a norm farther
    than ``QUAT_NORM_TOLERANCE`` from 1 (we never silently renormalise a corrupt sample).
    """
    quat_wxyz = np.asarray(quat_wxyz, dtype=float)
    if quat_wxyz.ndim == 0 or quat_wxyz.shape[-1] != 4:
        raise FgposerError(f"{name}: expected shape (..., 4) quaternions (w, x, y, z), "
                         f"got {quat_wxyz.shape}")
    check_finite(quat_wxyz, name)
    norm = np.linalg.norm(quat_wxyz, axis=-1)
    if (norm < 1e-12).any():
        first = tuple(int(i) for i in np.argwhere(norm < 1e-12)[0])
        raise FgposerError(f"{name}: zero quaternion at index {first}")
    off = np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE
    if off.any():
        first = tuple(int(i) for i in np.argwhere(off)[0])
        raise FgposerError(
            f"{name}: expected unit quaternions, norm is {norm[first]:.6f} at index {first}"
        )
    return quat_wxyz


def check_rotation_matrix(R: np.ndarray, name: str = "R", tol: float = 1e-6) -> np.ndarray:
    """Validate rotation matrices of shape (..., 3, 3): finite, orthonormal, det +1."""
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise FgposerError(f"{name}: expected shape (..., 3, 3) rotation matrices, got {R.shape}")
    check_finite(R, name)
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
    det = np.linalg.det(R)
    bad = (err > tol) | (det < 0)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(np.atleast_1d(bad))[0])
        raise FgposerError(
            f"{name}: expected a rotation matrix (orthonormal, det +1) at index {first}, "
            f"got |R^T R - I| = {np.atleast_1d(err)[first]:.2e}, "
            f"det = {np.atleast_1d(det)[first]:.4f}"
        )
    return R


# --------------------------------------------------------------------------- SO(3)


# hat(omega).ravel() = omega @ _HAT_BASIS: one matrix product instead of nine stacks
_HAT_BASIS = np.array([
    [0, 0, 0, 0, 0, -1, 0, 1, 0],
    [0, 0, 1, 0, 0, 0, -1, 0, 0],
    [0, -1, 0, 1, 0, 0, 0, 0, 0],
], dtype=float)


def hat(omega: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices [omega]x, shape (..., 3) -> (..., 3, 3)."""
    omega = np.asarray(omega, dtype=float)
    return (omega @ _HAT_BASIS).reshape(omega.shape[:-1] + (3, 3))


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat`: (..., 3, 3) -> (..., 3) (uses the antisymmetric part)."""
    S = np.asarray(S, dtype=float)
    return 0.5 * np.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]],
        axis=-1,
    )


def _angle_coefficients(theta: np.ndarray):
    """Return (a, b, c) = (sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3), safe near 0.

    Below 1e-6 rad the angle is clamped: the coefficients are then their limits (1, 1/2,
    1/6) to within 1e-13, and they multiply powers of [omega]x that are below 1e-6 anyway.
    (1 - cos t) is computed as 2 sin^2(t / 2), without cancellation.
    """
    t = np.maximum(theta, _SMALL_ANGLE)
    sin_t = np.sin(t)
    half = np.sin(0.5 * t) / t
    return sin_t / t, 2.0 * half * half, (t - sin_t) / (t * t * t)


def exp_so3(omega: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation vectors (..., 3) in rad -> rotation matrices (..., 3, 3)."""
    omega = np.asarray(omega, dtype=float)
    theta = np.linalg.norm(omega, axis=-1)
    a, b, _ = _angle_coefficients(theta)
    W = hat(omega)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3), angle in [0, pi].

    Accurate near the identity and near pi (where the antisymmetric part vanishes and the
    axis is read from the symmetric part instead).
    """
    R = np.asarray(R, dtype=float)
    cos_theta = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) * 0.5, -1.0, 1.0)
    theta = np.arccos(cos_theta)
    v = vee(R)  # = sin(theta) * axis
    sin_theta = np.linalg.norm(v, axis=-1)
    # Regular case: theta / sin(theta) * v, with the series near 0.
    small = theta < 1e-4
    scale = np.where(small, 1.0 + theta**2 / 6.0, theta / np.where(small, 1.0, np.sin(theta)))
    omega = scale[..., None] * v
    # Near pi: axis from the diagonal of (R + I) / 2 = axis axis^T (for theta = pi).
    near_pi = (theta > np.pi - 1e-3) & (sin_theta < 1e-2)
    if np.any(near_pi):
        Rp = R[near_pi]
        # Symmetric part: cos(t) I + (1 - cos(t)) a a^T, so a a^T is exact for any t near pi.
        c = cos_theta[near_pi][:, None, None]
        B = (0.5 * (Rp + np.swapaxes(Rp, -1, -2)) - c * np.eye(3)) / (1.0 - c)
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        idx = np.arange(len(Rp))
        axis = B[idx, :, k] / np.sqrt(np.maximum(B[idx, k, k], 1e-300))[:, None]
        # Fix the sign with the (small) antisymmetric part so that the result is continuous.
        sign = np.where(np.sum(axis * v[near_pi], axis=-1) < 0, -1.0, 1.0)
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        omega[near_pi] = (sign * theta[near_pi])[:, None] * axis
    return omega


def right_jacobian_so3(omega: np.ndarray) -> np.ndarray:
    """Right Jacobian J_r(omega): Exp(omega + d) ~= Exp(omega) Exp(J_r(omega) d). (..., 3, 3)."""
    omega = np.asarray(omega, dtype=float)
    theta = np.linalg.norm(omega, axis=-1)
    _, b, c = _angle_coefficients(theta)
    W = hat(omega)
    return np.eye(3) - b[..., None, None] * W + c[..., None, None] * (W @ W)


def left_jacobian_so3(omega: np.ndarray) -> np.ndarray:
    """Left Jacobian J_l(omega) = J_r(-omega): Exp(omega + d) ~= Exp(J_l(omega) d) Exp(omega)."""
    return right_jacobian_so3(-np.asarray(omega, dtype=float))


def right_jacobian_inverse_so3(omega: np.ndarray) -> np.ndarray:
    """Inverse of the right Jacobian: Log(Exp(omega) Exp(d)) ~= omega + J_r^-1(omega) d."""
    omega = np.asarray(omega, dtype=float)
    theta = np.linalg.norm(omega, axis=-1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    # (1/t^2 - (1 + cos t) / (2 t sin t)); series 1/12 + t^2/720 near 0.
    d = np.where(
        small,
        1.0 / 12.0 + theta**2 / 720.0,
        1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(np.where(small, 1.0, t))),
    )
    W = hat(omega)
    return np.eye(3) + 0.5 * W + d[..., None, None] * (W @ W)


# --------------------------------------------------------------------------- quaternions


def quat_wxyz_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (w, x, y, z) -> rotation matrices (..., 3, 3).

    The quaternion is validated (unit norm, finite); q and -q give the same matrix.
    """
    q = check_quat_wxyz(quat_wxyz)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) (w, x, y, z) with w >= 0.

    Shepperd's method: the largest of the four diagonal combinations is used as the pivot,
    so the result is accurate for every rotation.
    """
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=-2, axis2=-1)
    diag = np.diagonal(m, axis1=-2, axis2=-1)
    pivots = np.concatenate([tr[:, None], diag], axis=-1)  # candidates for 4w^2-1, 4x^2-1, ...
    k = np.argmax(pivots, axis=-1)
    q = np.empty((len(m), 4))
    for case in range(4):
        sel = k == case
        if not sel.any():
            continue
        r = m[sel]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + tr[sel])
            q[sel] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s,
                               (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s], -1)
        else:
            i = case - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, l, l], 1e-300))
            out = np.empty((len(r), 4))
            out[:, 0] = (r[:, l, j] - r[:, j, l]) / s
            out[:, 1 + i] = 0.25 * s
            out[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / s
            out[:, 1 + l] = (r[:, l, i] + r[:, i, l]) / s
            q[sel] = out
    q = np.where(q[:, :1] < 0, -q, q)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.reshape(R.shape[:-2] + (4,))


def quat_wxyz_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (..., 4) (w, x, y, z); matches R(a) @ R(b)."""
    a = np.asarray(a_wxyz, dtype=float)
    b = np.asarray(b_wxyz, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


# --------------------------------------------------------------------------- Euler angles


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    rows = {
        0: [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        1: [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        2: [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def euler_to_matrix(angles: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """Intrinsic Euler angles (..., 3) in rad -> rotation matrices (..., 3, 3).

    ``order`` names the axes in the order they are applied about the moving frame, so "XYZ"
    gives R = Rx(a0) @ Ry(a1) @ Rz(a2) (BVH's CHANNELS convention). Repeated axes ("ZXZ")
    are allowed.
    """
    angles = np.asarray(angles, dtype=float)
    order = order.upper()
    if len(order) != 3 or any(ch not in "XYZ" for ch in order):
        raise FgposerError(f"euler order: expected three of X, Y, Z such as 'XYZ', got {order!r}")
    if angles.shape[-1:] != (3,):
        raise FgposerError(f"euler angles: expected shape (..., 3), got {angles.shape}")
    R = _axis_rotation("XYZ".index(order[0]), angles[..., 0])
    for k in (1, 2):
        R = R @ _axis_rotation("XYZ".index(order[k]), angles[..., k])
    return R


def matrix_to_euler(R: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` for Tait-Bryan orders (three distinct axes).

    Returns angles (..., 3) in rad with the middle angle in [-pi/2, pi/2]. At the gimbal
    lock (middle angle +-pi/2) the third angle is set to 0.
    """
    R = np.asarray(R, dtype=float)
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise FgposerError(f"euler order: expected a permutation of 'XYZ', got {order!r}")
    i, j, k = ("XYZ".index(ch) for ch in order)
    # For R = R_i(a) R_j(b) R_k(c) with (i, j, k) cyclic, R[i, k] = sign * sin(b).
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_b = np.clip(sign * R[..., i, k], -1.0, 1.0)
    b = np.arcsin(sin_b)
    locked = np.abs(sin_b) > 1.0 - 1e-12
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    # Gimbal lock: only a + c (or a - c) is defined; put it all in a.
    a_locked = np.arctan2(sign * R[..., k, j], R[..., j, j])
    a = np.where(locked, a_locked, a)
    c = np.where(locked, 0.0, c)
    return np.stack([a, b, c], axis=-1)


# --------------------------------------------------------------------------- about vertical


def rotation_z(angle_rad: np.ndarray | float) -> np.ndarray:
    """Rotations (..., 3, 3) about z by ``angle_rad`` (...,) rad (exactly I for angle 0)."""
    angle_rad = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros(angle_rad.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = 1.0
    return R


def yaw_of(R: np.ndarray) -> np.ndarray:
    """Angle (...,) rad of the rotation about z closest (Frobenius) to R (..., 3, 3).

    It maximises tr(Rz(psi)^T R) = cos(psi) (R00 + R11) + sin(psi) (R10 - R01).
    """
    R = np.asarray(R, dtype=float)
    return np.arctan2(R[..., 1, 0] - R[..., 0, 1], R[..., 0, 0] + R[..., 1, 1])


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """The rotation (..., 3, 3) closest (Frobenius) to each matrix M (..., 3, 3), by SVD."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def chordal_mean(R: np.ndarray, axis: int = 0) -> np.ndarray:
    """Chordal L2 mean of rotations R (..., 3, 3) along ``axis``: the average matrix projected
    back onto SO(3). Sign-free, unlike averaging quaternions."""
    R = np.asarray(R, dtype=float)
    return project_to_so3(R.mean(axis=axis))


def angle_between(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Geodesic angles (...,) rad, in [0, pi], between rotations A and B (..., 3, 3): the
    angle of A^T B, i.e. |Log(A^T B)|.

    atan2(|sin|, cos), with cos from the trace of A^T B and |sin| from its antisymmetric
    part, is accurate to ~1e-16 rad everywhere; arccos of the trace alone is not near 0 and
    180 deg (1e-8 rad for two equal rotations, as cos is flat there).
    """
    R = np.swapaxes(np.asarray(A, dtype=float), -1, -2) @ np.asarray(B, dtype=float)
    cos = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    sin = np.linalg.norm(vee(R), axis=-1)
    return np.arctan2(sin, cos)


# --------------------------------------------------------------------------- interpolation


def slerp_wxyz(q0_wxyz: np.ndarray, q1_wxyz: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Shortest-arc SLERP between unit quaternions (..., 4) (w, x, y, z) at fractions u (...)
    (0 gives q0, 1 gives q1 or -q1, the same rotation); the result is renormalised.

    Below 1e-6 rad between q0 and q1 the weights are linear (their limit), without 0 / 0.
    """
    q0 = np.asarray(q0_wxyz, dtype=float)
    q1 = np.asarray(q1_wxyz, dtype=float)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0.0, -q1, q1)  # q and -q are the same rotation
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    u = np.broadcast_to(np.asarray(u, dtype=float), theta.shape)
    small = theta < 1e-6
    sin_t = np.sin(np.where(small, 1.0, theta))
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / sin_t)
    w1 = np.where(small, u, np.sin(u * theta) / sin_t)
    q = w0[..., None] * q0 + w1[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def slerp_so3(R0: np.ndarray, R1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Geodesic interpolation R0 · Exp(u · Log(R0^T R1)) between rotation matrices R0 and R1
    (..., 3, 3) at fractions u (...): the matrix form of :func:`slerp_wxyz` (R0 at u = 0, R1
    at u = 1; the shorter way round, either way at exactly 180 deg)."""
    R0 = np.asarray(R0, dtype=float)
    step = log_so3(np.swapaxes(R0, -1, -2) @ np.asarray(R1, dtype=float))
    return R0 @ exp_so3(np.asarray(u, dtype=float)[..., None] * step)
