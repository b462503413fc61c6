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

A camera's table name and its ``name`` may differ: Pose2Sim before February 2024 wrote
``[cam_01] name = "cam01"`` (tables numbered, names as the calibration source gave them;
``toml_write`` in Pose2Sim/calibration.py), later versions ``[cam_01] name = "cam_01"``.
:func:`read_calibration_toml` keys cameras by ``name``; :func:`read_cameras` keys them by table
(and also reads fgposer's own rig files, see :mod:`fgposer.io.camera_rig`), so that
:func:`find_camera` can match a name the user types against both.
"""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from fgposer.camera import Camera
from fgposer.config import printable
from fgposer.errors import FgposerError
from fgposer.geometry import exp_so3
from fgposer.io.camera_rig import load_camera_rig

NON_CAMERA_TABLES = ("metadata",)


class CalibrationError(FgposerError):
    """A malformed calibration file; the message names the file, the camera and the key."""


def _array(where: str, table: dict[str, Any], key: str, shapes: tuple[tuple[int, ...], ...]):
    if key not in table:
        raise CalibrationError(f"{where}: missing key '{key}'")
    try:
        value = np.array(table[key], dtype=float)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an integer beyond floats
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


def _load(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read ({exc})") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise CalibrationError(f"{path}: invalid TOML: {exc}") from None


def _cameras_by_table(path: Path, doc: dict[str, Any]) -> dict[str, Camera]:
    """Table name -> Camera of a Pose2Sim-style document; camera names must be unique."""
    cameras: dict[str, Camera] = {}
    names: dict[str, str] = {}
    for key, table in doc.items():
        if key in NON_CAMERA_TABLES:
            continue
        camera = camera_from_table(table, key, f"{path} [{printable(key)}]")
        if camera.name in names:
            raise CalibrationError(
                f"{path} [{printable(key)}]: key 'name': camera {camera.name!r} appears twice "
                f"(also in [{printable(names[camera.name])}])"
            )
        cameras[key], names[camera.name] = camera, key
    if not cameras:
        raise CalibrationError(f"{path}: expected at least one camera table, found none")
    return cameras


def read_calibration_toml(path: str | os.PathLike) -> dict[str, Camera]:
    """Read a Pose2Sim-style TOML calibration: camera name -> Camera, in file order.

    Raises CalibrationError naming the file, the camera table and the key.
    """
    path = Path(path)
    cameras = _cameras_by_table(path, _load(path))
    return {camera.name: camera for camera in cameras.values()}


_CAMERA_KEYS = ("size", "matrix", "distortions", "rotation", "translation")


def read_cameras(path: str | os.PathLike) -> dict[str, Camera]:
    """Read the cameras of a calibration file of either kind, in file order.

    * A Pose2Sim / Qualisys / Sports2D TOML (top-level camera tables holding ``matrix``,
      ``size``, ...): keyed by table name (``cam_01``), each Camera named by its ``name``
      key (``cam01`` or ``cam_01``), see the module doc.
    * An fgposer rig file (``[camera.<name>]`` tables, written by
      :func:`fgposer.io.camera_rig.save_camera_rig` and ``fgposer calibrate``): keyed by name.

    Use :func:`find_camera` to look a camera up by what a user typed. Raises CalibrationError
    naming the file when it is neither kind or a camera is malformed.
    """
    path = Path(path)
    doc = _load(path)
    rig = doc.get("camera")
    if isinstance(rig, dict) and rig and all(isinstance(t, dict) for t in rig.values()):
        try:
            return {camera.name: camera for camera in load_camera_rig(path)}
        except ValueError as exc:
            raise CalibrationError(str(exc)) from None
    if any(isinstance(table, dict) and any(k in table for k in _CAMERA_KEYS)
           for key, table in doc.items() if key not in NON_CAMERA_TABLES):
        return _cameras_by_table(path, doc)
    raise CalibrationError(
        f"{path}: expected a camera calibration: Pose2Sim-style tables ([cam_01] with "
        f"{', '.join(_CAMERA_KEYS)}) or an fgposer rig ([camera.<name>] tables); found "
        f"top-level keys {sorted(doc)}"
    )


def _normalised(name: str) -> str:
    """Lower case, leading zeros of digit groups dropped, then no '_', '-' or spaces."""
    name = re.sub(r"\d+", lambda m: str(int(m.group())), name.lower())
    return re.sub(r"[_\-\s]", "", name)


def find_camera(cameras: dict[str, Camera], name: str, source: str) -> Camera:
    """The camera a user means by ``name`` (e.g. what follows ``@`` on the command line).

    ``cameras`` maps a key (the table name, from :func:`read_cameras`) to a Camera; both the
    key and ``Camera.name`` are matched. An exact match wins; otherwise a match after
    normalising (case ignored, leading zeros of digit groups dropped, ``_``, ``-`` and spaces
    removed: ``cam01``, ``cam_01`` and ``Cam-1`` all find ``cam_01``). Raises
    CalibrationError naming ``source`` (the calibration file, say) and listing the cameras
    when nothing or more than one camera matches.
    """
    for match in (lambda label: label == name,
                  lambda label: _normalised(label) == _normalised(name)):
        found = [key for key, camera in cameras.items()
                 if match(key) or match(camera.name)]
        if len(found) == 1:
            return cameras[found[0]]
        if found:
            raise CalibrationError(
                f"{source}: camera {name!r} is ambiguous: it matches {_listed(cameras, found)}"
            )
    raise CalibrationError(
        f"{source}: no camera {name!r}; the cameras are {_listed(cameras, list(cameras))}"
    )


def _listed(cameras: dict[str, Camera], keys: list[str]) -> str:
    return ", ".join(key if cameras[key].name == key else f"{key} (name {cameras[key].name!r})"
                     for key in keys)


__all__ = ["CalibrationError", "camera_from_table", "find_camera", "read_calibration_toml",
           "read_cameras"]


def write_calibration_toml(cameras: list[Camera] | tuple[Camera, ...],
                           path: str | os.PathLike) -> None:
    """Write cameras as a Pose2Sim calibration TOML (what Pose2Sim's ``calibration.py``
    writes and :func:`read_cameras` reads back): one ``[cam_NN]`` table per camera with
    ``name``, ``size`` [width, height], ``matrix``, ``distortions`` (k1 k2 p1 p2, and k3 when
    it is not 0), ``rotation`` (Rodrigues, world -> camera), ``translation`` (m) and
    ``fisheye = false``, then ``[metadata]``. Written whole or not at all."""
    import tomli_w

    from fgposer.geometry import log_so3
    from fgposer.io.atomic import write_text_atomic

    if not cameras:
        raise CalibrationError(f"{path}: no cameras to write")
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise CalibrationError(f"{path}: camera names must be unique, got {names}")
    doc: dict[str, Any] = {}
    for k, camera in enumerate(cameras, start=1):
        dist = [float(x) for x in camera.dist]
        doc[f"cam_{k:02d}"] = {
            "name": camera.name,
            "size": [float(camera.width_px), float(camera.height_px)],
            "matrix": [[float(x) for x in row] for row in camera.K],
            "distortions": dist if dist[4] != 0.0 else dist[:4],
            "rotation": [float(x) for x in log_so3(camera.R_cam_world)],
            "translation": [float(x) for x in camera.t_cam_world],
            "fisheye": False,
        }
    doc["metadata"] = {"adjusted": False, "error": 0.0}
    write_text_atomic(path, tomli_w.dumps(doc))
