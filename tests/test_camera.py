"""Tests of fgposer.camera against OpenCV (projectPoints, undistortPoints) and numeric Jacobians."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fgposer.camera import MIN_DEPTH, Camera, ray_plane_z
from fgposer.geometry import exp_so3, log_so3

WIDTH_PX, HEIGHT_PX = 1280, 720


def random_camera(rng: np.random.Generator, name: str = "cam") -> Camera:
    """A camera with random pose and realistic non-zero distortion."""
    dist = np.array(
        [
            rng.uniform(-0.2, 0.2),
            rng.uniform(-0.05, 0.05),
            rng.uniform(-1e-3, 1e-3),
            rng.uniform(-1e-3, 1e-3),
            rng.uniform(-1e-3, 1e-3),
        ]
    )
    return Camera.from_intrinsics(
        name,
        WIDTH_PX,
        HEIGHT_PX,
        fx=rng.uniform(800.0, 1200.0),
        fy=rng.uniform(800.0, 1200.0),
        cx=rng.uniform(600.0, 680.0),
        cy=rng.uniform(330.0, 390.0),
        dist=dist,
        R_cam_world=exp_so3(rng.normal(size=3)),
        t_cam_world=rng.uniform(-3.0, 3.0, size=3),
    )


def points_in_view(rng: np.random.Generator, camera: Camera, n: int) -> np.ndarray:
    """(n, 3) world points in front of ``camera`` whose normalised coordinates lie in the image."""
    z = rng.uniform(0.5, 10.0, size=n)
    x = rng.uniform(-0.6, 0.6, size=n) * z
    y = rng.uniform(-0.35, 0.35, size=n) * z
    p_cam = np.stack([x, y, z], axis=-1)
    return (p_cam - camera.t_cam_world) @ camera.R_cam_world


def cv2_project(camera: Camera, p_world: np.ndarray) -> np.ndarray:
    rvec = log_so3(camera.R_cam_world)
    uv, _ = cv2.projectPoints(
        p_world.reshape(-1, 1, 3), rvec, camera.t_cam_world, camera.K, camera.dist
    )
    return uv.reshape(-1, 2)


# --------------------------------------------------------------------------- projection


def test_project_matches_opencv():
    rng = np.random.default_rng(0)
    for _ in range(20):
        camera = random_camera(rng)
        p_world = points_in_view(rng, camera, 50)
        uv_px, depth = camera.project(p_world)
        np.testing.assert_allclose(uv_px, cv2_project(camera, p_world), rtol=0, atol=1e-9)
        p_cam = p_world @ camera.R_cam_world.T + camera.t_cam_world
        np.testing.assert_allclose(depth, p_cam[:, 2], rtol=0, atol=1e-12)


def test_project_with_jacobian_matches_central_differences():
    rng = np.random.default_rng(1)
    step = 1e-6
    for _ in range(20):
        camera = random_camera(rng)
        p_world = points_in_view(rng, camera, 20)
        uv_px, depth, uv_D_p_world = camera.project_with_jacobian(p_world)
        uv_plain, depth_plain = camera.project(p_world)
        np.testing.assert_array_equal(uv_px, uv_plain)
        np.testing.assert_array_equal(depth, depth_plain)
        numeric = np.empty_like(uv_D_p_world)
        for k in range(3):
            delta = np.zeros(3)
            delta[k] = step
            plus, _ = camera.project(p_world + delta)
            minus, _ = camera.project(p_world - delta)
            numeric[:, :, k] = (plus - minus) / (2.0 * step)
        scale = np.abs(numeric).max(axis=(1, 2), keepdims=True)
        assert np.all(np.abs(uv_D_p_world - numeric) <= 1e-6 * scale)


def test_project_behind_camera_is_finite():
    camera = Camera.from_intrinsics(
        "c",
        WIDTH_PX,
        HEIGHT_PX,
        1000.0,
        1000.0,
        640.0,
        360.0,
        dist=np.array([-0.2, 0.05, 1e-3, -1e-3, 1e-3]),
    )
    p_world = np.array([[0.3, -0.2, -2.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.1, 0.1, 1e-9]])
    uv_px, depth, uv_D_p_world = camera.project_with_jacobian(p_world)
    assert np.all(np.isfinite(uv_px)) and np.all(np.isfinite(uv_D_p_world))
    np.testing.assert_array_equal(depth, p_world[:, 2])
    assert np.all(depth <= MIN_DEPTH)
    assert not camera.visible(p_world).any()


# --------------------------------------------------------------------------- back-projection


def test_pixel_to_ray_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(20):
        camera = random_camera(rng)
        p_world = points_in_view(rng, camera, 50)
        uv_px, _ = camera.project(p_world)
        origin_world, dir_world = camera.pixel_to_ray(uv_px)
        np.testing.assert_allclose(origin_world, camera.position_world, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(dir_world, axis=-1), 1.0, atol=1e-12)
        offset = p_world - origin_world
        along = np.sum(offset * dir_world, axis=-1)
        assert np.all(along > 0.0)
        distance = np.linalg.norm(offset - along[:, None] * dir_world, axis=-1)
        assert distance.max() < 1e-6


def test_undistortion_matches_opencv():
    rng = np.random.default_rng(3)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    for _ in range(20):
        camera = random_camera(rng)
        # Pixels of points in view: the random distortions are invertible there (a strong
        # barrel with k1, k2 < 0 has no preimage for pixels beyond its fold radius).
        uv_px, _ = camera.project(points_in_view(rng, camera, 50))
        ours = camera.undistort_normalised(uv_px)
        theirs = cv2.undistortPoints(
            uv_px.reshape(-1, 1, 2), camera.K, camera.dist, criteria=criteria
        ).reshape(-1, 2)
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)


def test_undistortion_without_distortion_is_exact():
    camera = Camera.from_intrinsics("c", 640, 480, 500.0, 400.0, 320.0, 240.0)
    xy = camera.undistort_normalised(np.array([[320.0, 240.0], [820.0, 640.0]]))
    np.testing.assert_allclose(xy, [[0.0, 0.0], [1.0, 1.0]])


# --------------------------------------------------------------------------- ray_plane_z


def test_ray_plane_z_cut_lies_on_plane_and_ray():
    rng = np.random.default_rng(4)
    n = 100
    origin_world = np.array([0.5, -1.0, 2.5])
    dir_world = rng.normal(size=(n, 3))
    dir_world[:, 2] = -np.abs(dir_world[:, 2]) - 0.1  # all pointing down
    h = rng.uniform(0.0, 1.5, size=n)
    point_world, point_D_h, valid = ray_plane_z(origin_world, dir_world, h)
    assert valid.all()
    np.testing.assert_array_equal(point_world[:, 2], h)
    offset = point_world - origin_world
    cross = np.cross(offset, dir_world)
    assert np.abs(cross).max() < 1e-9
    assert np.all(np.sum(offset * dir_world, axis=-1) > 0.0)
    step = 1e-6
    plus, _, _ = ray_plane_z(origin_world, dir_world, h + step)
    minus, _, _ = ray_plane_z(origin_world, dir_world, h - step)
    np.testing.assert_allclose(point_D_h, (plus - minus) / (2.0 * step), rtol=1e-6, atol=1e-8)


def test_ray_plane_z_per_row_origins_and_scalar_h():
    origin_world = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 3.0]])
    dir_world = np.array([[1.0, 0.0, -1.0], [0.0, 0.0, -2.0]])
    point_world, point_D_h, valid = ray_plane_z(origin_world, dir_world, 0.0)
    assert valid.all()
    np.testing.assert_allclose(point_world, [[1.0, 0.0, 0.0], [1.0, 2.0, 0.0]])
    np.testing.assert_allclose(point_D_h, [[-1.0, 0.0, 1.0], [0.0, 0.0, 1.0]])


def test_ray_plane_z_invalid_rows_are_finite_zeros():
    origin_world = np.array([0.0, 0.0, 2.0])
    dir_world = np.array(
        [
            [1.0, 0.0, 0.0],  # parallel to the plane
            [1.0, 0.0, -1e-3],  # within a degree of horizontal
            [0.0, 0.0, 1.0],  # plane z = 0 is behind (below) the camera
            [0.0, 0.0, 0.0],  # degenerate direction
            [0.0, 1.0, -1.0],  # fine
        ]
    )
    point_world, point_D_h, valid = ray_plane_z(origin_world, dir_world, 0.0)
    np.testing.assert_array_equal(valid, [False, False, False, False, True])
    assert np.all(np.isfinite(point_world)) and np.all(np.isfinite(point_D_h))
    np.testing.assert_array_equal(point_world[:4], 0.0)
    np.testing.assert_array_equal(point_D_h[:4], 0.0)
    # A looser threshold accepts the shallow ray.
    _, _, valid_loose = ray_plane_z(origin_world, dir_world, 0.0, min_abs_dir_z=1e-4)
    assert valid_loose[1]


# --------------------------------------------------------------------------- visible


def test_visible():
    # Strong barrel: r (1 - 0.2 r^2) folds back at r = 1.29; the image corners are at r = 1.
    camera = Camera.from_intrinsics(
        "c", 640, 480, 500.0, 500.0, 320.0, 240.0, dist=np.array([-0.2, 0.0, 0.0, 0.0, 0.0])
    )
    z = 2.0

    # Pixel -> camera point at depth z (identity pose, so camera frame = world frame).
    def at(u: float, v: float) -> np.ndarray:
        _, dir_world = camera.pixel_to_ray(np.array([[u, v]]))
        return dir_world[0] * z / dir_world[0, 2]

    p_world = np.stack(
        [
            at(320.0, 240.0),  # centre: inside
            np.array([0.0, 0.0, -2.0]),  # behind
            at(-5.0, 240.0),  # left of the image
            at(645.0, 240.0),  # right
            at(320.0, -5.0),  # above the top
            at(320.0, 485.0),  # below the bottom
            at(5.0, 5.0),  # inside, near the corner
            np.array([2.2, 0.0, 1.0]),  # far outside, folds back into the image
        ]
    )
    np.testing.assert_array_equal(
        camera.visible(p_world), [True, False, False, False, False, False, True, False]
    )
    # The folded point really does land in the image: only the fold check rejects it.
    uv_px, _ = camera.project(p_world[-1:])
    assert 0.0 <= uv_px[0, 0] < 640.0 and 0.0 <= uv_px[0, 1] < 480.0
    # A margin of 10 px rejects the point 5 px from the corner.
    np.testing.assert_array_equal(camera.visible(p_world[[0, 6]], margin_px=10.0), [True, False])


# --------------------------------------------------------------------------- validation


def valid_fields() -> dict:
    return dict(
        name="c",
        width_px=640,
        height_px=480,
        K=np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]),
        dist=np.zeros(5),
        R_cam_world=np.eye(3),
        t_cam_world=np.zeros(3),
    )


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("K", np.eye(2), r"K: expected shape \(3, 3\)"),
        ("K", np.diag([-500.0, 500.0, 1.0]), "K: expected positive focal lengths"),
        ("K", np.array([[500.0, 1.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]), "zero skew"),
        ("R_cam_world", np.diag([1.0, 1.0, -1.0]), "R_cam_world: expected a rotation matrix"),
        ("R_cam_world", 2.0 * np.eye(3), "R_cam_world: expected a rotation matrix"),
        ("dist", np.array([0.1, np.nan, 0.0, 0.0, 0.0]), "dist: expected finite numbers"),
        ("dist", np.zeros(4), r"dist \(k1, k2, p1, p2, k3\): expected shape \(5\)"),
        ("t_cam_world", np.zeros(2), r"t_cam_world: expected shape \(3\)"),
        ("width_px", 0, "width_px: expected a positive integer"),
        ("height_px", 480.5, "height_px: expected a positive integer"),
        ("name", "", "name: expected a non-empty string"),
    ],
)
def test_validation_errors(field, value, message):
    fields = valid_fields()
    fields[field] = value
    with pytest.raises(ValueError, match=message):
        Camera(**fields)


def test_arrays_are_read_only_copies():
    fields = valid_fields()
    camera = Camera(**fields)
    fields["K"][0, 0] = 1.0
    assert camera.fx == 500.0
    with pytest.raises(ValueError):
        camera.K[0, 0] = 1.0


# --------------------------------------------------------------------------- manifests


def test_dict_round_trip():
    rng = np.random.default_rng(5)
    camera = random_camera(rng, name="left")
    d = camera.to_dict()
    assert set(d) == {"name", "width_px", "height_px", "K", "dist", "R_cam_world", "t_cam_world"}
    assert all(isinstance(row, list) and len(row) == 3 for row in d["K"] + d["R_cam_world"])
    back = Camera.from_dict(d, where="cams.toml")
    assert (back.name, back.width_px, back.height_px) == ("left", WIDTH_PX, HEIGHT_PX)
    for field in ("K", "dist", "R_cam_world", "t_cam_world"):
        np.testing.assert_array_equal(getattr(back, field), getattr(camera, field))


def test_from_dict_accepts_rvec():
    rng = np.random.default_rng(6)
    camera = random_camera(rng)
    d = camera.to_dict()
    del d["R_cam_world"]
    d["rvec_cam_world"] = log_so3(camera.R_cam_world).tolist()
    back = Camera.from_dict(d, where="cams.toml")
    np.testing.assert_allclose(back.R_cam_world, camera.R_cam_world, atol=1e-12)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("K"), r"cams.toml \[camera.left\]: missing camera key 'K'"),
        (lambda d: d.pop("t_cam_world"), "cams.toml .*missing camera key 't_cam_world'"),
        (lambda d: d.pop("R_cam_world"), "cams.toml .*exactly one of .*got neither"),
        (lambda d: d.update(rvec_cam_world=[0.0, 0.0, 0.0]), "cams.toml .*got both"),
        (
            lambda d: d.update(dist=[0.0, 0.0, 0.0]),
            r"cams.toml .*camera key 'dist': expected shape \(5,\)",
        ),
        (lambda d: d.update(K=[[1.0, 0.0], "x"]), "cams.toml .*camera key 'K': expected numbers"),
        (
            lambda d: d.update(R_cam_world=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
            "cams.toml .*R_cam_world: expected a rotation matrix",
        ),
        (lambda d: d.update(width_px="640"), "cams.toml .*width_px: expected a positive integer"),
    ],
)
def test_from_dict_errors_name_where_and_key(edit, message):
    d = Camera.from_intrinsics("left", 640, 480, 500.0, 500.0, 320.0, 240.0).to_dict()
    edit(d)
    with pytest.raises(ValueError, match=message):
        Camera.from_dict(d, where="cams.toml [camera.left]")


# --------------------------------------------------------------------------- pose and look_at


def test_pose_properties_are_consistent():
    rng = np.random.default_rng(7)
    camera = random_camera(rng)
    np.testing.assert_allclose(camera.T_cam_world @ camera.T_world_cam, np.eye(4), atol=1e-12)
    origin_cam = camera.T_cam_world @ np.append(camera.position_world, 1.0)
    np.testing.assert_allclose(origin_cam, [0.0, 0.0, 0.0, 1.0], atol=1e-12)


def test_look_at():
    rng = np.random.default_rng(8)
    for _ in range(20):
        target_world = rng.uniform(-1.0, 1.0, size=3)
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        offset = np.array([np.cos(azimuth), np.sin(azimuth), rng.uniform(-0.5, 1.0)])
        position_world = target_world + rng.uniform(2.0, 5.0) * offset
        camera = Camera.look_at("c", 640, 480, 500.0, position_world, target_world)
        np.testing.assert_allclose(camera.position_world, position_world, atol=1e-12)
        forward_world = camera.R_cam_world[2]
        to_target = (target_world - position_world) / np.linalg.norm(target_world - position_world)
        np.testing.assert_allclose(forward_world, to_target, atol=1e-12)
        above = target_world + np.array([0.0, 0.0, 0.3])
        uv_px, depth = camera.project(np.stack([target_world, above]))
        np.testing.assert_allclose(uv_px[0], [camera.cx, camera.cy], atol=1e-9)
        assert np.all(depth > 0.0)
        assert uv_px[1, 1] < uv_px[0, 1]  # world up is image up
        np.testing.assert_allclose(uv_px[1, 0], uv_px[0, 0], atol=1e-9)  # no roll


def test_look_at_rejects_degenerate_axes():
    with pytest.raises(ValueError, match="target_world away from position_world"):
        Camera.look_at("c", 640, 480, 500.0, [1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="parallel to up_world"):
        Camera.look_at("c", 640, 480, 500.0, [0.0, 0.0, 3.0], [0.0, 0.0, 0.0])
