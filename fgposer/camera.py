"""Pinhole camera with OpenCV's five-coefficient distortion, and ray casting onto z-planes.

Frames (docs/design.md §2): the camera frame is OpenCV's (x right, y down, z forward), the world
frame is z up with the floor at z = 0, and the extrinsics ``T_cam_world`` map world points into
the camera: ``p_cam = R_cam_world @ p_world + t_cam_world``. Pixels are (u, v) = (column, row)
in px, measured as OpenCV does (pixel centres at integer coordinates); the image is taken to
cover [0, width_px) x [0, height_px).

Distortion (OpenCV, ``dist = (k1, k2, p1, p2, k3)``) acts on normalised coordinates
(x, y) = (X / Z, Y / Z):

    r2 = x^2 + y^2,   radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x_d + cx,  v = fy y_d + cy

Everything is plain numpy, vectorised over N points.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fgposer.errors import FgposerError
from fgposer.geometry import check_finite, check_rotation_matrix, check_shape, exp_so3

# Depth (m) below which a point counts as not in front of the camera; projections clamp the
# depth to this value so that they stay finite (see Camera.project).
MIN_DEPTH = 1e-6
# Default threshold on |dir_z| / |dir| in ray_plane_z: sin(1 deg), i.e. rays within about one
# degree of horizontal are treated as parallel to the plane.
MIN_ABS_DIR_Z = float(np.sin(np.deg2rad(1.0)))
# Undistortion (Newton's method on normalised coordinates): stopping tolerance and cap.
UNDISTORT_TOL = 1e-14
UNDISTORT_MAX_ITERATIONS = 50
# Largest image side, px: OpenCV holds sizes in a C int.
MAX_SIZE_PX = 2**31 - 1


def _distort(xy: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distort normalised coordinates (N, 2) -> (xy_d (N, 2), xyd_D_xy (N, 2, 2))."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    xx, yy, xy_ = x * x, y * y, x * y
    r2 = xx + yy
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    radial_D_r2 = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))
    out = np.empty((len(xy), 2))
    out[:, 0] = x * radial + 2.0 * p1 * xy_ + p2 * (r2 + 2.0 * xx)
    out[:, 1] = y * radial + p1 * (r2 + 2.0 * yy) + 2.0 * p2 * xy_
    J = np.empty((len(xy), 2, 2))
    cross = xy_ * radial_D_r2 + 2.0 * (p1 * x + p2 * y)
    J[:, 0, 0] = radial + xx * radial_D_r2 + 2.0 * p1 * y + 6.0 * p2 * x
    J[:, 0, 1] = cross
    J[:, 1, 0] = cross
    J[:, 1, 1] = radial + yy * radial_D_r2 + 6.0 * p1 * y + 2.0 * p2 * x
    return out, J


def _check_positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or not 0 < value <= MAX_SIZE_PX:
        raise FgposerError(f"{name}: expected a positive integer up to {MAX_SIZE_PX}, got "
                           f"{value!r}")
    return int(value)


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera: intrinsics, distortion and extrinsics.

    Attributes:
        name: identifier used in manifests and logs.
        width_px, height_px: image size in px.
        K: (3, 3) intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px, zero skew.
        dist: (5,) OpenCV distortion (k1, k2, p1, p2, k3), dimensionless; zeros for none.
        R_cam_world: (3, 3) rotation taking world vectors into the camera frame.
        t_cam_world: (3,) world origin in the camera frame, m.

    Arrays are stored as read-only float64 copies. Cameras compare by identity (``eq=False``)
    because numpy arrays have no single truth value.
    """

    name: str
    width_px: int
    height_px: int
    K: np.ndarray
    dist: np.ndarray
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise FgposerError(f"name: expected a non-empty string, got {self.name!r}")
        _check_positive_int(self.width_px, "width_px")
        _check_positive_int(self.height_px, "height_px")
        K = check_finite(check_shape(self.K, (3, 3), "K"), "K")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise FgposerError(
                f"K: expected positive focal lengths, got fx = {K[0, 0]}, fy = {K[1, 1]}"
            )
        expected_zeros = K[[0, 1, 2, 2], [1, 0, 0, 1]]
        if np.any(expected_zeros != 0.0) or K[2, 2] != 1.0:
            raise FgposerError(
                f"K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (zero skew), got {K.tolist()}"
            )
        dist = check_finite(check_shape(self.dist, (5,), "dist (k1, k2, p1, p2, k3)"), "dist")
        R = check_rotation_matrix(self.R_cam_world, "R_cam_world")
        t = check_finite(check_shape(self.t_cam_world, (3,), "t_cam_world"), "t_cam_world")
        for field, value in (("K", K), ("dist", dist), ("R_cam_world", R), ("t_cam_world", t)):
            value = np.array(value, dtype=float)
            value.flags.writeable = False
            object.__setattr__(self, field, value)
        object.__setattr__(self, "width_px", int(self.width_px))
        object.__setattr__(self, "height_px", int(self.height_px))

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_intrinsics(
        cls,
        name: str,
        width_px: int,
        height_px: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        dist: np.ndarray | None = None,
        R_cam_world: np.ndarray | None = None,
        t_cam_world: np.ndarray | None = None,
    ) -> Camera:
        """Build a camera from focal lengths and principal point (px).

        ``dist`` (5,) defaults to no distortion; ``R_cam_world`` (3, 3) to the identity and
        ``t_cam_world`` (3,) in m to zero (camera at the world origin).
        """
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=float)
        return cls(
            name=name,
            width_px=width_px,
            height_px=height_px,
            K=K,
            dist=np.zeros(5) if dist is None else dist,
            R_cam_world=np.eye(3) if R_cam_world is None else R_cam_world,
            t_cam_world=np.zeros(3) if t_cam_world is None else t_cam_world,
        )

    @classmethod
    def look_at(
        cls,
        name: str,
        width_px: int,
        height_px: int,
        fx: float,
        position_world: ArrayLike,
        target_world: ArrayLike,
        up_world: ArrayLike = (0.0, 0.0, 1.0),
        fy: float | None = None,
        cx: float | None = None,
        cy: float | None = None,
        dist: ArrayLike | None = None,
    ) -> Camera:
        """A camera at ``position_world`` (3,) m whose optical axis passes through
        ``target_world`` (3,) m, without roll: image up (-y_cam) lies in the plane of the
        optical axis and ``up_world`` (3,), on its side.

        ``fy`` defaults to ``fx``; (cx, cy) to the image centre (width_px / 2, height_px / 2).
        Raises ValueError if target and position coincide or the axis is parallel to up.
        """
        position = check_finite(
            check_shape(position_world, (3,), "position_world"), "position_world"
        )
        target = check_finite(check_shape(target_world, (3,), "target_world"), "target_world")
        up = check_finite(check_shape(up_world, (3,), "up_world"), "up_world")
        forward = target - position
        if np.linalg.norm(forward) < 1e-9:
            raise FgposerError(
                "look_at: expected target_world away from position_world, "
                f"both are {position.tolist()}"
            )
        z_cam = forward / np.linalg.norm(forward)
        x_cam = np.cross(z_cam, up)
        if np.linalg.norm(x_cam) < 1e-9 * max(np.linalg.norm(up), 1e-300):
            raise FgposerError(
                f"look_at: the optical axis {z_cam.tolist()} is parallel to "
                f"up_world {up.tolist()}; choose another up_world"
            )
        x_cam /= np.linalg.norm(x_cam)
        y_cam = np.cross(z_cam, x_cam)
        R_world_cam = np.stack([x_cam, y_cam, z_cam], axis=-1)
        R_cam_world = R_world_cam.T
        return cls.from_intrinsics(
            name,
            width_px,
            height_px,
            fx=fx,
            fy=fx if fy is None else fy,
            cx=width_px / 2.0 if cx is None else cx,
            cy=height_px / 2.0 if cy is None else cy,
            dist=dist,
            R_cam_world=R_cam_world,
            t_cam_world=-R_cam_world @ position,
        )

    # ------------------------------------------------------------------ manifests

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form for a TOML manifest (see :meth:`from_dict`)."""
        return {
            "name": self.name,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "R_cam_world": self.R_cam_world.tolist(),
            "t_cam_world": self.t_cam_world.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str) -> Camera:
        """Read a camera from a manifest table; ``where`` (e.g. "cams.toml [camera.left]")
        prefixes every error.

        Keys: name, width_px, height_px, K (3 rows of 3, px), dist (5 numbers), t_cam_world
        (3 numbers, m), and exactly one of R_cam_world (3 rows of 3) or rvec_cam_world
        (3 numbers, Rodrigues vector in rad). Other keys are ignored.
        """
        if not isinstance(d, Mapping):
            raise FgposerError(f"{where}: expected a table of camera keys, got {type(d).__name__}")
        required = ("name", "width_px", "height_px", "K", "dist", "t_cam_world")
        for key in required:
            if key not in d:
                raise FgposerError(f"{where}: missing camera key '{key}'")
        has_R, has_rvec = "R_cam_world" in d, "rvec_cam_world" in d
        if has_R == has_rvec:
            raise FgposerError(
                f"{where}: expected exactly one of the camera keys 'R_cam_world' "
                f"or 'rvec_cam_world', got {'both' if has_R else 'neither'}"
            )

        def array(key: str, shape: tuple[int, ...]) -> np.ndarray:
            try:
                value = np.array(d[key], dtype=float)
            except (TypeError, ValueError, OverflowError) as err:
                raise FgposerError(
                    f"{where}: camera key '{key}': expected numbers of shape "
                    f"{shape}, got {d[key]!r}"
                ) from err
            if value.shape != shape:
                raise FgposerError(
                    f"{where}: camera key '{key}': expected shape {shape}, got {value.shape}"
                )
            return value

        if has_rvec:
            R = exp_so3(check_finite(array("rvec_cam_world", (3,)), "rvec_cam_world"))
        else:
            R = array("R_cam_world", (3, 3))
        fields = dict(
            name=d["name"],
            width_px=d["width_px"],
            height_px=d["height_px"],
            K=array("K", (3, 3)),
            dist=array("dist", (5,)),
            R_cam_world=R,
            t_cam_world=array("t_cam_world", (3,)),
        )
        try:
            return cls(**fields)
        except ValueError as err:  # a field-level check in __post_init__
            raise FgposerError(f"{where}: camera key {err}") from err

    # ------------------------------------------------------------------ pose

    @property
    def T_cam_world(self) -> np.ndarray:
        """(4, 4) homogeneous transform taking world points (m) into the camera frame."""
        T = np.eye(4)
        T[:3, :3] = self.R_cam_world
        T[:3, 3] = self.t_cam_world
        return T

    @property
    def T_world_cam(self) -> np.ndarray:
        """(4, 4) camera pose in the world: takes camera-frame points (m) into the world."""
        T = np.eye(4)
        T[:3, :3] = self.R_cam_world.T
        T[:3, 3] = self.position_world
        return T

    @property
    def position_world(self) -> np.ndarray:
        """(3,) optical centre in the world frame, m."""
        return -self.R_cam_world.T @ self.t_cam_world

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    # ------------------------------------------------------------------ projection

    def project(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) m -> (uv_px (N, 2) px, depth (N,) m).

        ``depth`` is the camera-frame z of each point, unclamped (negative behind the camera).
        For depth <= MIN_DEPTH the projection is computed with the depth clamped to MIN_DEPTH,
        so ``uv_px`` is always finite but meaningless there: check ``depth`` or :meth:`visible`.
        """
        uv_px, depth, _ = self._project(p_world, with_jacobian=False)
        return uv_px, depth

    def project_with_jacobian(
        self, p_world: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`project`, plus uv_D_p_world (N, 2, 3) in px/m.

        The Jacobian is that of the clamped model: for depth <= MIN_DEPTH it ignores the
        depth component (the clamp is flat), which is as meaningless as uv_px there.
        """
        return self._project(p_world, with_jacobian=True)

    def _project(self, p_world: np.ndarray, with_jacobian: bool):
        p_world = np.asarray(p_world, dtype=float)
        if p_world.ndim != 2 or p_world.shape[1] != 3:
            check_shape(p_world, (None, 3), "p_world")  # raises with a clear message
        p_cam = p_world @ self.R_cam_world.T + self.t_cam_world
        depth = p_cam[:, 2]
        z = np.maximum(depth, MIN_DEPTH)
        inv_z = 1.0 / z
        xy = p_cam[:, :2] * inv_z[:, None]
        focal, centre = self._focal_centre
        if not self._distorted:
            uv_px = xy * focal + centre
            if not with_jacobian:
                return uv_px, depth, None
            xyd_D_xy = None
        else:
            xy_d, xyd_D_xy = _distort(xy, self.dist)
            uv_px = xy_d * focal + centre
            if not with_jacobian:
                return uv_px, depth, None
        xy_D_pcam = np.zeros((len(p_world), 2, 3))
        xy_D_pcam[:, 0, 0] = inv_z
        xy_D_pcam[:, 1, 1] = inv_z
        xy_D_pcam[:, :, 2] = -xy * (inv_z * (depth > MIN_DEPTH))[:, None]
        uv_D_pcam = xy_D_pcam if xyd_D_xy is None else xyd_D_xy @ xy_D_pcam
        return uv_px, depth, (focal[:, None] * uv_D_pcam) @ self.R_cam_world

    @cached_property
    def _focal_centre(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.fx, self.fy]), np.array([self.cx, self.cy])

    @cached_property
    def _distorted(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    def undistort_normalised(self, uv_px: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) px -> undistorted normalised coordinates (N, 2) = (X / Z, Y / Z).

        Inverts the distortion by Newton's method from the distorted point (OpenCV iterates a
        fixed point instead; both converge to the same answer inside the image). Stops when the
        step is below UNDISTORT_TOL or after UNDISTORT_MAX_ITERATIONS; where the distortion's
        Jacobian is singular (beyond its fold, outside any sane image) a plain fixed-point step
        is taken, so the result stays finite.
        """
        uv_px = check_shape(uv_px, (None, 2), "uv_px")
        xy_d = (uv_px - np.array([self.cx, self.cy])) / np.array([self.fx, self.fy])
        xy = xy_d.copy()
        if not np.any(self.dist):
            return xy
        for _ in range(UNDISTORT_MAX_ITERATIONS):
            f, J = _distort(xy, self.dist)
            residual = f - xy_d
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            ok = np.abs(det) > 1e-12
            safe_det = np.where(ok, det, 1.0)
            step = (
                np.stack(
                    [
                        J[:, 1, 1] * residual[:, 0] - J[:, 0, 1] * residual[:, 1],
                        J[:, 0, 0] * residual[:, 1] - J[:, 1, 0] * residual[:, 0],
                    ],
                    axis=-1,
                )
                / safe_det[:, None]
            )
            step = np.where(ok[:, None], step, residual)
            step = np.nan_to_num(step, nan=0.0, posinf=0.0, neginf=0.0)
            xy = xy - step
            if np.max(np.abs(step)) < UNDISTORT_TOL:
                break
        return xy

    def pixel_to_ray(self, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project pixels (N, 2) px -> (origin_world (3,) m, dir_world (N, 3) unit).

        The ray is origin_world + lambda * dir_world with lambda > 0 in front of the camera.
        """
        xy = self.undistort_normalised(uv_px)
        dir_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=-1)
        dir_cam /= np.linalg.norm(dir_cam, axis=-1, keepdims=True)
        return self.position_world, dir_cam @ self.R_cam_world

    @cached_property
    def _max_r2_in_image(self) -> float:
        """Largest undistorted r2 = x^2 + y^2 over the image corners (dimensionless)."""
        w, h = self.width_px, self.height_px
        corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
        return float(np.max(np.sum(self.undistort_normalised(corners) ** 2, axis=-1)))

    def visible(self, p_world: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """(N,) bool: world points (N, 3) m in front of the camera (depth > MIN_DEPTH) that
        project inside [margin, width_px - margin) x [margin, height_px - margin) px.

        Points far outside the field of view can fold back into the image under strong
        distortion; they are rejected by also requiring the undistorted radius to be at most
        (1.1 times) the largest one found at the image corners.
        """
        if not isinstance(margin_px, Real):
            raise FgposerError(f"margin_px: expected a number of px, got {margin_px!r}")
        uv_px, depth = self.project(p_world)
        u, v = uv_px[:, 0], uv_px[:, 1]
        inside = (
            (u >= margin_px)
            & (u < self.width_px - margin_px)
            & (v >= margin_px)
            & (v < self.height_px - margin_px)
        )
        in_front = depth > MIN_DEPTH
        p_cam = np.asarray(p_world, dtype=float) @ self.R_cam_world.T + self.t_cam_world
        r2 = np.sum((p_cam[:, :2] / np.maximum(depth, MIN_DEPTH)[:, None]) ** 2, axis=-1)
        unfolded = r2 <= 1.1**2 * self._max_r2_in_image
        return in_front & inside & unfolded


def ray_plane_z(
    origin_world: np.ndarray,
    dir_world: np.ndarray,
    h: float | np.ndarray,
    min_abs_dir_z: float = MIN_ABS_DIR_Z,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut rays with the horizontal planes z = h.

    Args:
        origin_world: (3,) or (N, 3) ray origins in the world frame, m.
        dir_world: (N, 3) ray directions in the world frame (need not be unit).
        h: plane height, m, scalar or (N,).
        min_abs_dir_z: rays with |dir_z| / |dir| below this (the sine of the angle between
            ray and plane) count as parallel. The default, sin(1 deg), rejects rays within
            about a degree of horizontal, where a small error in h moves the cut far.

    Returns:
        point_world: (N, 3) cuts origin + lambda * dir, m, on z = h.
        point_D_h: (N, 3) derivative of the cut with respect to h, dir / dir_z (dimensionless).
        valid: (N,) bool, False where the ray is near-parallel to the plane or the cut lies
            behind the origin (lambda <= 0); point_world and point_D_h are zeros there.
    """
    dir_world = check_shape(dir_world, (None, 3), "dir_world")
    n = len(dir_world)
    origin_world = np.broadcast_to(np.asarray(origin_world, dtype=float), (n, 3))
    h = np.broadcast_to(np.asarray(h, dtype=float), (n,))
    dir_z = dir_world[:, 2]
    norm = np.linalg.norm(dir_world, axis=-1)
    not_parallel = np.abs(dir_z) >= min_abs_dir_z * norm
    not_parallel &= norm > 0.0
    safe_dir_z = np.where(not_parallel, dir_z, 1.0)
    lam = (h - origin_world[:, 2]) / safe_dir_z
    valid = not_parallel & (lam > 0.0)
    point_world = np.where(valid[:, None], origin_world + lam[:, None] * dir_world, 0.0)
    point_world[:, 2] = np.where(valid, h, 0.0)  # exactly on the plane, not up to rounding
    point_D_h = np.where(valid[:, None], dir_world / safe_dir_z[:, None], 0.0)
    return point_world, point_D_h, valid
