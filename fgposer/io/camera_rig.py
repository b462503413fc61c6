"""Camera rig files: the cameras of a capture setup, read and written as TOML.

A rig file has one ``[camera.<name>]`` table per camera, holding :meth:`Camera.to_dict` keys
(``rvec_cam_world`` may replace ``R_cam_world``, see :meth:`Camera.from_dict`), and
optionally a top-level ``name`` and ``description``; ``configs/cameras/lab4.toml`` is
``fgposer.sim.cameras.ring_cameras(4)``. ``fgposer simulate --cameras FILE`` reads one and
``fgposer calibrate floor|import`` writes one.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import tomli_w

from fgposer.camera import Camera
from fgposer.config import ConfigError, load_config
from fgposer.errors import FgposerError

# The keys of a rig file's [camera.<name>] table and their shapes (Camera.from_dict).
_CAMERA_ARRAYS = {"K": (3, 3), "dist": (5,), "R_cam_world": (3, 3), "rvec_cam_world": (3,),
                  "t_cam_world": (3,)}


def load_camera_rig(path: str | Path) -> list[Camera]:
    """Read a rig file: cameras in the file's order, from its ``[camera.<name>]`` tables.

    A table's ``name`` key may be left out (the table name is used); if given it must equal
    the table name. Errors are ConfigError naming the file, the camera table and the key: an
    unknown key, a wrong kind (``width_px = 640.0``, ``K`` not 3 rows of 3 numbers) or a value
    :class:`~fgposer.camera.Camera` refuses.
    """
    top = load_config(path)
    top.get("name", str, None)
    top.get("description", str, None)
    top.expect("camera")
    top.finish()
    cameras = []
    for name, table in top.subtables("camera", required=True).items():
        if table.get("name", str, name) != name:
            table.fail("name", f"expected the table's name {name!r}, got {table.data['name']!r}")
        for key in ("width_px", "height_px"):
            table.get(key, int, None)
        for key, shape in _CAMERA_ARRAYS.items():
            table.numbers(key, shape, None)
        table.finish()  # missing keys and R_cam_world vs rvec_cam_world: Camera.from_dict
        try:
            cameras.append(Camera.from_dict({**table.data, "name": name},
                                            where=table.where()))
        except ValueError as err:
            raise ConfigError(str(err)) from None
    return cameras


def save_camera_rig(
    cameras: Sequence[Camera], path: str | Path, description: str | None = None
) -> None:
    """Write cameras to a rig file readable by :func:`load_camera_rig` (floats round-trip
    exactly). Raises ValueError for no cameras or duplicate names."""
    names = [camera.name for camera in cameras]
    if not names:
        raise FgposerError("save_camera_rig: expected at least one camera")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise FgposerError(f"save_camera_rig: duplicate camera name(s) {duplicates}")
    doc: dict = {}
    if description is not None:
        doc["description"] = description
    doc["camera"] = {camera.name: camera.to_dict() for camera in cameras}
    Path(path).write_bytes(tomli_w.dumps(doc).encode())
