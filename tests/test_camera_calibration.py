"""Chessboard calibration (fgposer.camera_calibration) on synthetic images of known truth.

Boards are drawn as a texture (black and white squares in a white margin, on a grey floor)
and warped into virtual cameras: cv2.warpPerspective with the homography from the board plane
to the image when there is no distortion, cv2.remap along the distorted rays otherwise.
Images are rendered at 3x and averaged down (INTER_AREA) so that edges are anti-aliased.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fgposer.camera import Camera
from fgposer.camera_calibration import (
    board_points,
    calibrate_cli_floor,
    calibrate_cli_intrinsics,
    calibrate_floor,
    calibrate_intrinsics,
    load_intrinsics,
    parse_board,
    save_intrinsics,
)
from fgposer.geometry import euler_to_matrix, log_so3
from fgposer.io.camera_rig import load_camera_rig, save_camera_rig

WIDTH_PX, HEIGHT_PX = 1280, 720
K_TRUE = np.array([[900.0, 0.0, 652.0], [0.0, 905.0, 355.0], [0.0, 0.0, 1.0]])
COLS, ROWS = 9, 6
SQUARE_M = 0.04
FLOOR_SQUARE_M = 0.08
TEXTURE_PX_PER_SQUARE = 100
SUPERSAMPLE = 3
BOARD_GREY, FLOOR_GREY = 255, 110
MAP_STEP = 4
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


def board_texture(cols: int, rows: int, square_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(texture (h, w) uint8, A_board_texture (3, 3)): (cols + 1) x (rows + 1) squares with a
    one-square white margin; A maps texture pixel centres (a, b, 1) to board (X, Y, 1), m."""
    n = TEXTURE_PX_PER_SQUARE
    # black where (row + col) is even: the corner square beside the first corner is black
    squares = (np.add.outer(np.arange(rows + 3), np.arange(cols + 3)) % 2 == 0).astype(np.uint8)
    texture = np.where(np.kron(squares, np.ones((n, n), np.uint8)), 0, BOARD_GREY)
    texture = texture.astype(np.uint8)
    texture[:n], texture[-n:], texture[:, :n], texture[:, -n:] = (BOARD_GREY,) * 4
    px_m = square_m / n
    x0 = -2.0 * square_m  # the texture starts one margin square before the first square
    A = np.array([[px_m, 0.0, x0 + 0.5 * px_m], [0.0, px_m, x0 + 0.5 * px_m], [0, 0, 1.0]])
    return texture, A


def render(R_cam_board: np.ndarray, t_cam_board: np.ndarray, square_m: float = SQUARE_M,
           K: np.ndarray = K_TRUE, dist: np.ndarray | None = None) -> np.ndarray:
    """A grey (HEIGHT_PX, WIDTH_PX) uint8 image of the board seen from T_cam_board."""
    texture, A = board_texture(COLS, ROWS, square_m)
    s = SUPERSAMPLE
    S = np.array([[s, 0.0, (s - 1) / 2], [0.0, s, (s - 1) / 2], [0.0, 0.0, 1.0]])
    H_cam_board = np.column_stack([R_cam_board[:, 0], R_cam_board[:, 1], t_cam_board])
    size = (WIDTH_PX * s, HEIGHT_PX * s)
    if dist is None:
        M = S @ K @ H_cam_board @ A
        big = cv2.warpPerspective(texture.astype(np.float32), M, size, flags=cv2.INTER_LINEAR,
                                  borderValue=FLOOR_GREY)
    else:
        # texture coordinates along the distorted rays, computed every MAP_STEP supersampled
        # px and interpolated (bicubic) in between: the map is smooth
        step = MAP_STEP
        n_u, n_v = -(-(size[0] - 1) // step) + 1, -(-(size[1] - 1) // step) + 1
        u, v = np.meshgrid((np.arange(n_u) * step - (s - 1) / 2) / s,
                           (np.arange(n_v) * step - (s - 1) / 2) / s)
        uv = np.stack([u.ravel(), v.ravel()], axis=-1)[:, None]
        xy = cv2.undistortPoints(uv, K, dist, None, np.eye(3), None, UNDISTORT_CRITERIA)[:, 0]
        ab = np.linalg.inv(H_cam_board @ A) @ np.column_stack([xy, np.ones(len(xy))]).T
        coarse = (ab[:2] / ab[2]).T.reshape(n_v, n_u, 2).astype(np.float32)
        fine_u, fine_v = np.meshgrid(np.arange(size[0], dtype=np.float32) / step,
                                     np.arange(size[1], dtype=np.float32) / step)
        ab_map = cv2.remap(coarse, fine_u, fine_v, cv2.INTER_CUBIC)
        big = cv2.remap(texture.astype(np.float32), ab_map[..., 0], ab_map[..., 1],
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=FLOOR_GREY)
    small = cv2.resize(big, (WIDTH_PX, HEIGHT_PX), interpolation=cv2.INTER_AREA)
    return np.clip(np.round(small), 0, 255).astype(np.uint8)


def tilted_views(n_offsets: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """T_cam_board (R, t) for boards 0.8 m away tilted by up to 40 deg about both axes and
    spread over the image."""
    centre_board = np.array([(COLS - 1) / 2, (ROWS - 1) / 2, 0.0]) * SQUARE_M
    tilts_deg = [(0, 0, 0), (35, 0, 5), (-35, 0, -5), (0, 35, 0), (0, -35, 10),
                 (25, 25, -10), (-25, 25, 0), (25, -30, 5), (-30, -25, 0)]
    offsets = [(0.0, 0.0), (0.2, 0.1), (-0.2, -0.1), (0.2, -0.1), (-0.2, 0.1)]
    views = []
    for k, (a, b, c) in enumerate(tilts_deg):
        R = euler_to_matrix(np.deg2rad([a, b, c]), "XYZ")
        dx, dy = offsets[k % len(offsets)]
        t = np.array([dx, dy, 0.8]) - R @ centre_board
        views.append((R, t))
    return views


@pytest.fixture(scope="module")
def tilted_images() -> list[np.ndarray]:
    return [render(R, t) for R, t in tilted_views()]


def test_board_points_grid_order_and_shape():
    p = board_points(3, 2, 0.5)
    assert p.shape == (6, 3)
    np.testing.assert_allclose(p[1], [0.5, 0.0, 0.0])
    np.testing.assert_allclose(p[3], [0.0, 0.5, 0.0])
    assert np.all(p[:, 2] == 0.0)
    assert parse_board("9x6") == (9, 6)
    with pytest.raises(ValueError, match="COLSxROWS"):
        parse_board("9by6")
    with pytest.raises(ValueError, match="square_m"):
        board_points(9, 6, -1.0)


def test_intrinsics_recovered_within_half_percent(tilted_images):
    K, dist, rms_px, per_image = calibrate_intrinsics(tilted_images, COLS, ROWS, SQUARE_M)
    assert per_image.shape == (len(tilted_images),)
    assert rms_px < 0.1
    relative = np.abs(K[[0, 1, 0, 1], [0, 1, 2, 2]] / K_TRUE[[0, 1, 0, 1], [0, 1, 2, 2]] - 1)
    assert np.all(relative < 0.005), (K, relative)
    assert np.all(np.abs(dist[:2]) < 0.05), dist


def test_distorted_intrinsics_recovered():
    dist_true = np.array([-0.12, 0.05, 0.0, 0.0, 0.0])
    images = [render(R, t, dist=dist_true) for R, t in tilted_views()]
    K, dist, rms_px, _ = calibrate_intrinsics(images, COLS, ROWS, SQUARE_M,
                                              flags=cv2.CALIB_FIX_K3)
    relative = np.abs(K[[0, 1, 0, 1], [0, 1, 2, 2]] / K_TRUE[[0, 1, 0, 1], [0, 1, 2, 2]] - 1)
    assert np.all(relative < 0.005), (K, relative)
    np.testing.assert_allclose(dist[:2], dist_true[:2], atol=0.01)
    assert rms_px < 0.1


def test_intrinsics_errors_name_the_images(tilted_images):
    blank = np.full((HEIGHT_PX, WIDTH_PX), 200, np.uint8)
    images = [tilted_images[0], blank, tilted_images[1], blank]
    with pytest.raises(ValueError, match=r"image 1, image 3"):
        calibrate_intrinsics(images, COLS, ROWS, SQUARE_M)
    with pytest.raises(ValueError, match="at least 3 views"):
        calibrate_intrinsics(tilted_images[:2], COLS, ROWS, SQUARE_M)


def floor_truth(azimuth_deg: float = -90.0) -> tuple[Camera, np.ndarray]:
    """(camera 2 m above the floor looking down 35 deg at the board's centre, board centre
    (3,) m). The board's first inner corner is at the world origin and its x along world x;
    its y runs along world -y (so its z points down into the floor)."""
    centre = np.array([(COLS - 1) / 2, -(ROWS - 1) / 2, 0.0]) * FLOOR_SQUARE_M
    horizontal = 2.0 / np.tan(np.deg2rad(35.0))
    az = np.deg2rad(azimuth_deg)
    position = centre + np.array([horizontal * np.cos(az), horizontal * np.sin(az), 2.0])
    camera = Camera.look_at("truth", WIDTH_PX, HEIGHT_PX, K_TRUE[0, 0], position, centre,
                            fy=K_TRUE[1, 1], cx=K_TRUE[0, 2], cy=K_TRUE[1, 2])
    return camera, centre


def render_floor(camera: Camera) -> np.ndarray:
    R_world_board = np.diag([1.0, -1.0, -1.0])
    return render(camera.R_cam_world @ R_world_board, camera.t_cam_world, FLOOR_SQUARE_M)


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.rad2deg(np.linalg.norm(log_so3(R_a.T @ R_b))))


def test_floor_pose_recovered():
    truth, _ = floor_truth()
    camera = calibrate_floor(render_floor(truth), K_TRUE, np.zeros(5), COLS, ROWS,
                             FLOOR_SQUARE_M, name="left")
    assert (camera.name, camera.width_px, camera.height_px) == ("left", WIDTH_PX, HEIGHT_PX)
    assert camera.position_world[2] > 0
    assert np.linalg.norm(camera.position_world - truth.position_world) < 0.01
    assert rotation_error_deg(camera.R_cam_world, truth.R_cam_world) < 0.2


@pytest.mark.parametrize("azimuth_deg", [0.0, 90.0, 180.0, 225.0])
def test_floor_pose_from_any_side(azimuth_deg):
    """From every side the first corner is the one beside the black corner square, so the
    world is the same and z points up: 2 m high, looking down 35 deg."""
    truth, _ = floor_truth(azimuth_deg)
    camera = calibrate_floor(render_floor(truth), K_TRUE, np.zeros(5), COLS, ROWS,
                             FLOOR_SQUARE_M)
    assert camera.position_world[2] == pytest.approx(2.0, abs=0.01)
    assert np.rad2deg(np.arcsin(-camera.R_cam_world[2, 2])) == pytest.approx(35.0, abs=0.2)
    assert np.linalg.norm(camera.position_world - truth.position_world) < 0.01
    assert rotation_error_deg(camera.R_cam_world, truth.R_cam_world) < 0.2


def test_floor_origin_offset_and_yaw():
    truth, _ = floor_truth()
    image = render_floor(truth)
    offset, yaw_deg = np.array([0.3, -0.2, -0.005]), 30.0
    camera = calibrate_floor(image, K_TRUE, np.zeros(5), COLS, ROWS, FLOOR_SQUARE_M,
                             origin_offset_m=offset, yaw_deg=yaw_deg)
    R_z = euler_to_matrix(np.deg2rad([0.0, 0.0, yaw_deg]), "XYZ")
    expected_position = R_z.T @ (truth.position_world - offset)
    assert np.linalg.norm(camera.position_world - expected_position) < 0.01
    assert rotation_error_deg(camera.R_cam_world, truth.R_cam_world @ R_z) < 0.2


def test_floor_blank_image_raises():
    blank = np.full((HEIGHT_PX, WIDTH_PX), 200, np.uint8)
    with pytest.raises(ValueError, match="no 9x6 chessboard found in image"):
        calibrate_floor(blank, K_TRUE, np.zeros(5), COLS, ROWS, FLOOR_SQUARE_M)


def test_cli_functions_round_trip(tmp_path, tilted_images):
    paths = []
    for k, image in enumerate(tilted_images):
        paths.append(tmp_path / f"view{k}.png")
        cv2.imwrite(str(paths[-1]), image)
    intrinsics = calibrate_cli_intrinsics(paths, "9x6", SQUARE_M)
    assert (intrinsics["width_px"], intrinsics["height_px"]) == (WIDTH_PX, HEIGHT_PX)
    toml_path = tmp_path / "intrinsics.toml"
    save_intrinsics(intrinsics, toml_path)
    K, dist, width_px, height_px = load_intrinsics(toml_path)
    np.testing.assert_allclose(K, K_TRUE, rtol=0.005)

    truth, _ = floor_truth()
    floor_path = tmp_path / "floor.png"
    cv2.imwrite(str(floor_path), render_floor(truth))
    camera = calibrate_cli_floor(floor_path, toml_path, "9x6", FLOOR_SQUARE_M)
    assert np.linalg.norm(camera.position_world - truth.position_world) < 0.02
    save_camera_rig([camera], tmp_path / "camera.toml")
    (loaded,) = load_camera_rig(tmp_path / "camera.toml")
    np.testing.assert_array_equal(loaded.R_cam_world, camera.R_cam_world)

    missing = tmp_path / "missing.png"
    with pytest.raises(ValueError, match="missing.png: cannot read"):
        calibrate_cli_intrinsics([*paths[:3], missing], "9x6", SQUARE_M)
    blank_path = tmp_path / "blank.png"
    cv2.imwrite(str(blank_path), np.full((HEIGHT_PX, WIDTH_PX), 200, np.uint8))
    with pytest.raises(ValueError, match=r"image 3 \(.*blank.png\)"):
        calibrate_cli_intrinsics([*paths[:3], blank_path], "9x6", SQUARE_M)
    with pytest.raises(ValueError, match="blank.png"):
        calibrate_cli_floor(blank_path, toml_path, "9x6", FLOOR_SQUARE_M)
