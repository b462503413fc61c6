"""Pose2Sim / Qualisys / Sports2D TOML camera calibrations.

One table per camera, e.g.::

    [cam_01]
    name = "cam_01"
    size = [ 1088.0, 1920.0]            # [width, height] px
    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [k1, k2, p1, p2]      # OpenCV; k3 = 0 (a 5th value is taken as k3)
    rotation = [rx, ry, rz]             # Rodrigues vector of world -> camera, rad
    translation = [tx, ty, tz]          # world origin in the camera frame, m
    fisheye = false

so that ``p_cam = R(rotation) @ p_world + translation``, which is our ``R_cam_world`` and
``t_cam_world``. The world is the calibration's (Z up for the Pose2Sim demo). ``size`` is
[width, height]: the Pose2Sim demo's portrait videos are 1088 x 1920 and its cx is about 540.
The ``[metadata]`` table (``adjusted``, ``error``) is skipped. Fisheye cameras are refused:
the Camera model is OpenCV's pinhole one.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from fgposer.camera import Camera
from fgposer.geometry import exp_so3

NON_CAMERA_TABLES = ("metadata",)


class CalibrationError(ValueError):
    """A malformed calibration file; the message names the file, the camera and the key."""


def _array(where: str, table: dict[str, Any], key: str, shapes: tuple[tuple[int, ...], ...]):
    if key not in table:
        raise CalibrationError(f"{where}: missing key '{key}'")
    try:
        value = np.array(table[key], dtype=float)
    except (TypeError, ValueError):
        value = None
    if value is None or value.shape not in shapes or not np.all(np.isfinite(value)):
        expected = " or ".join(str(list(s)) for s in shapes)
        raise CalibrationError(
            f"{where}: key '{key}': expected finite numbers of shape {expected}, "
            f"got {table[key]!r}"
        )
    return value


def camera_from_table(table: dict[str, Any], key: str, where: str) -> Camera:
    """One camera from its TOML table ``[key]``; ``where`` (e.g. "calib.toml [cam_01]")
    prefixes every error. The camera is named by the table's ``name``, else by ``key``."""
    if not isinstance(table, dict):
        raise CalibrationError(f"{where}: expected a camera table, got {table!r:.60}")
    name = table.get("name", key)
    if not isinstance(name, str) or not name:
        raise CalibrationError(f"{where}: key 'name': expected a non-empty string, got {name!r}")
    if table.get("fisheye", False) is not False:
        raise CalibrationError(
            f"{where}: key 'fisheye': fisheye cameras are not supported (expected false)"
        )
    size = _array(where, table, "size", ((2,),))
    if np.any(size <= 0) or np.any(size != np.round(size)):
        raise CalibrationError(
            f"{where}: key 'size': expected [width, height] as positive whole px, "
            f"got {table['size']!r}"
        )
    K = _array(where, table, "matrix", ((3, 3),))
    dist = _array(where, table, "distortions", ((4,), (5,)))
    rotation = _array(where, table, "rotation", ((3,), (3, 3)))
    t = _array(where, table, "translation", ((3,),))
    R = exp_so3(rotation) if rotation.shape == (3,) else rotation
    try:
        return Camera(
            name=name,
            width_px=int(size[0]),
            height_px=int(size[1]),
            K=K,
            dist=np.r_[dist, 0.0] if dist.size == 4 else dist,
            R_cam_world=R,
            t_cam_world=t,
        )
    except ValueError as exc:  # a field check of Camera (skew, rotation matrix, ...)
        raise CalibrationError(f"{where}: {exc}") from None


def read_calibration_toml(path: str | os.PathLike) -> dict[str, Camera]:
    """Read a Pose2Sim-style TOML calibration: camera name -> Camera, in file order.

    Raises CalibrationError naming the file, the camera table and the key.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{path}: invalid TOML: {exc}") from None
    cameras: dict[str, Camera] = {}
    for key, table in doc.items():
        if key in NON_CAMERA_TABLES:
            continue
        camera = camera_from_table(table, key, f"{path} [{key}]")
        if camera.name in cameras:
            raise CalibrationError(
                f"{path} [{key}]: key 'name': camera {camera.name!r} appears twice"
            )
        cameras[camera.name] = camera
    if not cameras:
        raise CalibrationError(f"{path}: expected at least one camera table, found none")
    return cameras


__all__ = ["CalibrationError", "camera_from_table", "read_calibration_toml"]
