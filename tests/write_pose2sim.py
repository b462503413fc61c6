"""Test-only writer of Pose2Sim TOML calibrations (numpy and the standard library only).

The layout is that of ``toml_write`` in perfanalytics/pose2sim Pose2Sim/calibration.py: one
table per camera with ``name``, ``size = [w, h]``, ``matrix`` (K), ``distortions`` (k1 k2 p1
p2), ``rotation`` (Rodrigues vector of world -> camera, rad), ``translation`` (world origin in
the camera frame, m), ``fisheye = false``, then a ``[metadata]`` table. Floats are written with
``repr`` so that they read back exactly.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

KEY_STYLES = ("cam_01", "name")


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Rodrigues vector (3,) rad of a rotation matrix (3, 3), angle in [0, pi]."""
    R = np.asarray(R, dtype=float)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin, cos = 0.5 * np.linalg.norm(w), 0.5 * (np.trace(R) - 1.0)
    angle = np.arctan2(sin, cos)
    if sin > 1e-6:
        return angle / (2.0 * sin) * w
    if cos > 0.0:  # angle near 0: R = I + [r]x to second order
        return 0.5 * w
    # angle near pi: R + I = 2 a a^T; take the largest column, sign from w
    column = int(np.argmax(np.diag(R)))
    axis = (R + np.eye(3))[:, column]
    axis /= np.linalg.norm(axis)
    return angle * (axis if axis @ w >= 0.0 else -axis)


def _numbers(values) -> str:
    return "[ " + ", ".join(repr(float(v)) for v in values) + "]"


def write_pose2sim_calibration(
    path: str | os.PathLike, cameras: Sequence, key_style: str = "cam_01"
) -> Path:
    """Write ``cameras`` (fgposer Cameras) as a Pose2Sim TOML calibration at ``path``.

    ``key_style`` "cam_01" names the tables ``[cam_01]``, ``[cam_02]``, ... (older Pose2Sim,
    each table's ``name`` the camera's name); "name" names each table after its camera (newer
    Pose2Sim). Pose2Sim has no k3: a camera with ``dist[4] != 0`` raises ValueError.
    """
    if key_style not in KEY_STYLES:
        raise ValueError(f"key_style: expected one of {KEY_STYLES}, got {key_style!r}")
    lines = []
    for i, camera in enumerate(cameras, start=1):
        if camera.dist[4] != 0.0:
            raise ValueError(f"camera {camera.name!r}: Pose2Sim files have no k3, got "
                             f"{camera.dist[4]!r}")
        key = f"cam_{i:02d}" if key_style == "cam_01" else camera.name
        lines += [
            f"[{key}]",
            f'name = "{camera.name}"',
            f"size = {_numbers([camera.width_px, camera.height_px])}",
            "matrix = [ " + ", ".join(_numbers(row) for row in camera.K) + "]",
            f"distortions = {_numbers(camera.dist[:4])}",
            f"rotation = {_numbers(rotation_vector(camera.R_cam_world))}",
            f"translation = {_numbers(camera.t_cam_world)}",
            "fisheye = false",
            "",
        ]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    path = Path(path)
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
