"""Camera calibration from chessboard images: intrinsics from several views, then the pose
of the camera from one view of a board lying on the floor.

Frames (docs/design.md §2): the camera frame is OpenCV's (x right, y down, z forward); the world is
z up with the floor at z = 0. The *board frame* is OpenCV's: the inner corners of a board of
``cols x rows`` inner corners (a "9x6" board has 10 x 7 squares) sit at
(i * square_m, j * square_m, 0), i = 0..cols-1 along the board's first axis (x), j = 0..rows-1
along its second (y), in the order cv2.findChessboardCorners returns them (row by row, i
fastest); its z axis is x cross y. Corner 0 is the inner corner next to the board's black
corner square (see :func:`find_corners`; use a board with cols + rows odd, such as 9x6, so that
this is unambiguous), and the world x axis follows the first row from it.

Pixels are (u, v) = (column, row) px, pixel centres at integer coordinates (as OpenCV).
Distortion is OpenCV's five coefficients (k1, k2, p1, p2, k3), see :mod:`fgposer.camera`.

The library functions take arrays; the ``calibrate_cli_*`` functions read image files and the
intrinsics TOML (keys K, dist, width_px, height_px, rms_px) for the command line.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tomli_w
from numpy.typing import ArrayLike

from fgposer.camera import MAX_SIZE_PX, Camera
from fgposer.config import load_toml
from fgposer.errors import FgposerError
from fgposer.geometry import check_finite, check_shape, rotation_z

# Fewest board views calibrate_intrinsics accepts: each view gives 8 constraints on the
# homography, and two are needed for four intrinsics; a third makes distortion observable.
MIN_INTRINSIC_VIEWS = 3
_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
# cornerSubPix: stop after 100 iterations or a step below 1e-4 px.
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
# cornerSubPix half-window, px: about 40% of the corner spacing (so the window never reaches
# the neighbouring corners), between 2 and 11 px.
_SUBPIX_WINDOW_OF_SPACING = 0.4
_SUBPIX_MIN_HALF_WINDOW_PX = 2
_SUBPIX_MAX_HALF_WINDOW_PX = 11
# R_board_world for a board whose z axis points down into the floor: 180 deg about board x.
_R_FLIP_ABOUT_X = np.diag([1.0, -1.0, -1.0])

ImageLike = np.ndarray | str | Path


# --------------------------------------------------------------------------- board


def parse_board(board: str) -> tuple[int, int]:
    """"9x6" -> (cols, rows) inner corners; ValueError for anything else."""
    parts = board.lower().replace(" ", "").split("x") if isinstance(board, str) else []
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise FgposerError(f"board: expected inner corners as 'COLSxROWS' (e.g. '9x6'), "
                         f"got {board!r}")
    cols, rows = int(parts[0]), int(parts[1])
    _check_board(cols, rows, 1.0)
    return cols, rows


def _check_board(cols: int, rows: int, square_m: float) -> None:
    for name, value in (("cols", cols), ("rows", rows)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
            raise FgposerError(f"{name}: expected at least 2 inner corners, got {value!r}")
    if not np.isfinite(square_m) or square_m <= 0:
        raise FgposerError(f"square_m: expected a positive square size in m, got {square_m!r}")


def board_points(cols: int, rows: int, square_m: float) -> np.ndarray:
    """(cols * rows, 3) inner corners in the board frame, m, z = 0, in OpenCV's order
    (row by row: point j * cols + i is (i * square_m, j * square_m, 0))."""
    _check_board(cols, rows, square_m)
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.stack([i.ravel(), j.ravel(), np.zeros(cols * rows)], axis=-1) * float(square_m)


def _gray(image: np.ndarray, where: str) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(image, code)
    if image.ndim != 2 or image.size == 0:
        raise FgposerError(f"{where}: expected a grey (H, W) or BGR (H, W, 3) image, "
                         f"got shape {image.shape}")
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image


def _load(image: ImageLike, where: str) -> np.ndarray:
    if isinstance(image, str | Path):
        return read_image(image)
    return _gray(image, where)


def find_corners(image: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """Inner corners of a ``cols x rows`` board in a grey (H, W) uint8 image:
    (cols * rows, 2) px in board order, refined with cornerSubPix; None if not found.

    The first corner is the one whose outer diagonal square (a corner square of the board) is
    black, as in OpenCV's pattern.png, when cols + rows is odd ("9x6": 10 x 7 squares);
    symmetric boards (cols + rows even) keep the detector's choice of end."""
    found, corners = cv2.findChessboardCorners(image, (cols, rows), flags=_FIND_FLAGS)
    if not found:
        return None
    grid = corners.reshape(rows, cols, 2)
    spacing_px = min(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
                     np.linalg.norm(np.diff(grid, axis=1), axis=-1).min())
    half = int(np.clip(_SUBPIX_WINDOW_OF_SPACING * spacing_px, _SUBPIX_MIN_HALF_WINDOW_PX,
                       _SUBPIX_MAX_HALF_WINDOW_PX))
    corners = cv2.cornerSubPix(image, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return _first_corner_at_black(image, corners.reshape(-1, 2).astype(float), cols, rows)


def _first_corner_at_black(image: np.ndarray, corners_px: np.ndarray, cols: int,
                           rows: int) -> np.ndarray:
    """Reverse the (cols * rows, 2) corner order (a 180 deg turn of the board frame) if the
    squares of the first corner's colour class are the lighter ones.

    cv2.findChessboardCorners may start at either end of the grid. Square (i, j) between
    corners (i, j) and (i + 1, j + 1) has the colour of the board's corner square outside
    corner 0 when i + j is even; its centre is the mean of its four corners, which holds under
    lens distortion too. With cols + rows odd the two ends differ in colour, so the order is
    made canonical; otherwise both ends look alike and the detector's order is kept.
    """
    if (cols + rows) % 2 == 0:
        return corners_px
    grid = corners_px.reshape(rows, cols, 2)
    centres = 0.25 * (grid[:-1, :-1] + grid[1:, :-1] + grid[:-1, 1:] + grid[1:, 1:])
    uv = np.round(centres).astype(int)
    u = np.clip(uv[..., 0], 0, image.shape[1] - 1)
    v = np.clip(uv[..., 1], 0, image.shape[0] - 1)
    grey = image[v, u].astype(float)
    same_as_first = (np.add.outer(np.arange(rows - 1), np.arange(cols - 1)) % 2) == 0
    if grey[same_as_first].mean() > grey[~same_as_first].mean():
        return corners_px[::-1].copy()
    return corners_px


# --------------------------------------------------------------------------- intrinsics


def calibrate_intrinsics(
    images: Sequence[ImageLike],
    cols: int,
    rows: int,
    square_m: float,
    flags: int = 0,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Intrinsics and distortion from several views of a flat chessboard.

    Args:
        images: grey (H, W) or BGR (H, W, 3) uint8 arrays, or image paths, all the same size.
            Tilt the board in different directions across views: fronto-parallel views alone
            leave the focal length unobservable.
        cols, rows: inner corners per row and per column of the board ("9x6": 9, 6).
        square_m: side of a square, m.
        flags: cv2.calibrateCamera flags (e.g. cv2.CALIB_FIX_K3 for a mild lens).

    Returns:
        K: (3, 3) [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px.
        dist: (5,) (k1, k2, p1, p2, k3), dimensionless.
        rms_px: RMS reprojection error over all corners of all views, px.
        per_image_rms_px: (n_images,) RMS reprojection error of each view, px.

    Raises ValueError naming the images (index, and path if given) where the board was not
    found, for images of different sizes, and for fewer than 3 views.
    """
    _check_board(cols, rows, square_m)
    if len(images) < MIN_INTRINSIC_VIEWS:
        raise FgposerError(f"calibrate_intrinsics: expected at least {MIN_INTRINSIC_VIEWS} "
                         f"views of the board, got {len(images)}")
    names = [f"image {k}" + (f" ({im})" if isinstance(im, str | Path) else "")
             for k, im in enumerate(images)]
    object_points = board_points(cols, rows, square_m).astype(np.float32)
    image_points, missing, size = [], [], None
    for name, image in zip(names, images, strict=True):
        gray = _load(image, name)
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            raise FgposerError(f"calibrate_intrinsics: {name} is {gray.shape[1]} x "
                             f"{gray.shape[0]} px, expected {size[0]} x {size[1]} px as the "
                             f"first image")
        corners = find_corners(gray, cols, rows)
        if corners is None:
            missing.append(name)
        else:
            image_points.append(corners.astype(np.float32))
    if missing:
        raise FgposerError(f"calibrate_intrinsics: no {cols}x{rows} chessboard found in "
                         f"{', '.join(missing)}; remove these images or check --board "
                         f"(inner corners, not squares)")
    rms_px, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        [object_points] * len(image_points), image_points, size, None, None, flags=flags
    )
    per_image = []
    for corners, rvec, tvec in zip(image_points, rvecs, tvecs, strict=True):
        uv, _ = cv2.projectPoints(object_points, rvec, tvec, K, dist)
        per_image.append(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - corners) ** 2, -1))))
    return K.astype(float), dist.ravel()[:5].astype(float), float(rms_px), np.array(per_image)


# --------------------------------------------------------------------------- floor


def calibrate_floor(
    image: ImageLike,
    K: ArrayLike,
    dist: ArrayLike,
    cols: int,
    rows: int,
    square_m: float,
    name: str = "cam0",
    origin_offset_m: ArrayLike = (0.0, 0.0, 0.0),
    yaw_deg: float = 0.0,
) -> Camera:
    """Camera extrinsics from one view of a chessboard lying flat on the floor.

    cv2.solvePnP (IPPE for the planar board, then Levenberg-Marquardt) gives T_cam_board.
    The world frame is built from the board frame so that z points up out of the floor:

    * The board frame's z axis is x cross y. Seen from above with x to the right in the image
      and y down it (the usual case), it points away from the camera, *down into the floor*.
      That is detected from the camera's position in the board frame, p_board_cam =
      -R_cam_board^T t_cam_board: a camera above the floor must have positive height.
    * If p_board_cam's z is negative, the board frame is rotated 180 deg about its x axis,
      R_board_board_up = diag(1, -1, -1): x is kept (along the board's first row), y and z
      flip, the frame stays right-handed and z now points up at the camera. Otherwise the
      board frame is used as is.

    The world is then this board-up frame moved by ``origin_offset_m`` and turned by
    ``yaw_deg``: p_board_up = R_z(yaw_deg) p_world + origin_offset_m. So the world origin sits
    at ``origin_offset_m`` (3,) m in the board-up frame (first inner corner at 0, z up) and
    world x points at ``yaw_deg`` deg (counter-clockwise seen from above) from the board's x.
    A z offset of -thickness puts the floor, rather than the top of a thick board, at z = 0.

    Args:
        image: grey (H, W) or BGR (H, W, 3) uint8 array, or an image path.
        K: (3, 3) intrinsics, px; dist: (5,) (k1, k2, p1, p2, k3), from calibrate_intrinsics.
        cols, rows, square_m: the board, as in calibrate_intrinsics.
        name: the camera's name.

    Returns a Camera with width/height from the image and R_cam_world, t_cam_world (m).
    Raises ValueError if the board is not found.
    """
    _check_board(cols, rows, square_m)
    where = f"image ({image})" if isinstance(image, str | Path) else "image"
    K = check_finite(check_shape(K, (3, 3), "K"), "K")
    dist = check_finite(check_shape(dist, (5,), "dist (k1, k2, p1, p2, k3)"), "dist")
    offset = check_finite(check_shape(origin_offset_m, (3,), "origin_offset_m"),
                          "origin_offset_m")
    gray = _load(image, where)
    corners = find_corners(gray, cols, rows)
    if corners is None:
        raise FgposerError(f"calibrate_floor: no {cols}x{rows} chessboard found in {where}")
    object_points = board_points(cols, rows, square_m)
    ok, rvec, tvec = cv2.solvePnP(object_points, corners, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise FgposerError(f"calibrate_floor: cv2.solvePnP failed on {where}")
    rvec, tvec = cv2.solvePnPRefineLM(object_points, corners, K, dist, rvec, tvec)
    R_cam_board = cv2.Rodrigues(rvec)[0]
    t_cam_board = tvec.ravel()
    p_board_cam = -R_cam_board.T @ t_cam_board
    R_board_up = _R_FLIP_ABOUT_X if p_board_cam[2] < 0 else np.eye(3)
    R_up_world = rotation_z(np.deg2rad(yaw_deg))
    # T_cam_world = T_cam_board T_board_up T_up_world, with T_up_world = (R_z(yaw), offset).
    R_cam_up = R_cam_board @ R_board_up
    R_cam_world = R_cam_up @ R_up_world
    t_cam_world = R_cam_up @ offset + t_cam_board
    return Camera(name=name, width_px=gray.shape[1], height_px=gray.shape[0], K=K, dist=dist,
                  R_cam_world=R_cam_world, t_cam_world=t_cam_world)


# --------------------------------------------------------------------------- files and CLI


def read_image(path: str | Path) -> np.ndarray:
    """A grey (H, W) uint8 image from a file; ValueError naming the path if unreadable."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise FgposerError(f"{path}: cannot read the image (missing file or unknown format)")
    return image


def save_intrinsics(intrinsics: dict[str, Any], path: str | Path) -> None:
    """Write the dict of :func:`calibrate_cli_intrinsics` to a TOML file."""
    Path(path).write_bytes(tomli_w.dumps(intrinsics).encode())


def load_intrinsics(path: str | Path) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Read an intrinsics TOML -> (K (3, 3) px, dist (5,), width_px, height_px);
    ValueError naming the file and the key."""
    doc = load_toml(path)
    out = []
    for key, shape in (("K", (3, 3)), ("dist", (5,))):
        if key not in doc:
            raise FgposerError(f"{path}: missing key '{key}'")
        try:
            value = np.array(doc[key], dtype=float)
        except (TypeError, ValueError, OverflowError) as err:
            raise FgposerError(f"{path}: key '{key}': expected numbers of shape {shape}") from err
        if value.shape != shape or not np.all(np.isfinite(value)):
            raise FgposerError(f"{path}: key '{key}': expected finite numbers of shape {shape}, "
                             f"got {doc[key]!r}")
        out.append(value)
    size = []
    for key in ("width_px", "height_px"):
        value = doc.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= MAX_SIZE_PX:
            raise FgposerError(f"{path}: key '{key}': expected a positive integer up to "
                               f"{MAX_SIZE_PX}, got {value!r}")
        size.append(value)
    return out[0], out[1], size[0], size[1]


def calibrate_cli_intrinsics(
    paths: Sequence[str | Path], board: str, square_m: float
) -> dict[str, Any]:
    """Calibrate from image files; ``board`` is "COLSxROWS" inner corners ("9x6").

    Returns the intrinsics TOML table: K (3 rows of 3, px), dist (5), width_px, height_px,
    rms_px, per_image_rms_px (one per path) and board, square_m; write with save_intrinsics.
    """
    cols, rows = parse_board(board)
    paths = [Path(path) for path in paths]
    K, dist, rms_px, per_image = calibrate_intrinsics(paths, cols, rows, square_m)
    height_px, width_px = read_image(paths[0]).shape
    return {
        "K": K.tolist(),
        "dist": dist.tolist(),
        "width_px": int(width_px),
        "height_px": int(height_px),
        "rms_px": rms_px,
        "per_image_rms_px": per_image.tolist(),
        "board": f"{cols}x{rows}",
        "square_m": float(square_m),
    }


def calibrate_cli_floor(
    path: str | Path,
    intrinsics_toml: str | Path,
    board: str,
    square_m: float,
    name: str = "cam0",
    origin_offset_m: ArrayLike = (0.0, 0.0, 0.0),
    yaw_deg: float = 0.0,
) -> Camera:
    """Floor calibration of an image file with intrinsics from a TOML file (see
    :func:`calibrate_floor`); write the camera with fgposer.io.camera_rig.save_camera_rig.
    ValueError if the image size differs from the one the intrinsics were calibrated at."""
    cols, rows = parse_board(board)
    K, dist, width_px, height_px = load_intrinsics(intrinsics_toml)
    image_height_px, image_width_px = read_image(path).shape
    if (image_width_px, image_height_px) != (width_px, height_px):
        raise FgposerError(f"{path}: image is {image_width_px} x {image_height_px} px, but "
                         f"{intrinsics_toml} was calibrated at {width_px} x {height_px} px")
    return calibrate_floor(Path(path), K, dist, cols, rows, square_m, name=name,
                           origin_offset_m=origin_offset_m, yaw_deg=yaw_deg)
