"""TRC (OpenSim marker file) reading: header lines, then rows of Frame#, Time, X1 Y1 Z1, ...

Pose2Sim writes its triangulated keypoints as TRC (``pose-3d/*.trc``). :func:`read_trc` reads
the markers, converting the positions to m (``Units`` mm, cm or m in the header), and
:attr:`TrcMarkers.p_world_m` turns the file's Y-up axes into our Z-up world. A malformed file
raises :class:`~fgposer.io.openpose.OpenPoseError`, as the OpenPose JSON readers do.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.io.bvh import M_OURS_BVH
from fgposer.io.openpose import OpenPoseError


@dataclass(frozen=True, eq=False)
class TrcMarkers:
    """Markers of a TRC file.

    Attributes:
        marker_names: (M,) names from the header's Frame# line.
        frame_numbers: (F,) the Frame# column (Pose2Sim's start at 1).
        t_s: (F,) the Time column, s.
        p_trc_m: (F, M, 3) positions in the file's axes (Y up for OpenSim), m; NaN if empty.
    """

    marker_names: tuple[str, ...]
    frame_numbers: np.ndarray
    t_s: np.ndarray
    p_trc_m: np.ndarray

    @property
    def p_world_m(self) -> np.ndarray:
        """(F, M, 3) positions in our Z-up world, m: (x, y, z) = (z', x', y') of the file's
        Y-up axes, the same map as :data:`fgposer.io.bvh.M_OURS_BVH`."""
        return self.p_trc_m @ M_OURS_BVH.T


_TRC_UNITS_M = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}


def read_trc(path: str | os.PathLike) -> TrcMarkers:
    """Read a TRC marker file: positions converted to m (units mm, cm or m in the header)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise OpenPoseError(f"{path}: cannot read as text ({exc})") from None
    if len(lines) < 5 or not lines[3].startswith("Frame#"):
        raise OpenPoseError(
            f"{path}: expected a TRC header of 5 lines, the 4th starting 'Frame#'"
        )
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=False))
    units = header.get("Units", "m").strip()
    if units not in _TRC_UNITS_M:
        raise OpenPoseError(
            f"{path}: Units {units!r}; expected one of {', '.join(_TRC_UNITS_M)}"
        )
    names = tuple(n.strip() for n in lines[3].split("\t")[2:] if n.strip())
    rows = []
    for i, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) < 2 + 3 * len(names):
            cells += [""] * (2 + 3 * len(names) - len(cells))
        try:
            rows.append([float(c) if c.strip() else math.nan for c in cells[: 2 + 3 * len(names)]])
        except ValueError:
            raise OpenPoseError(f"{path}: line {i}: expected numbers") from None
    if not rows:
        raise OpenPoseError(f"{path}: expected rows of Frame#, Time, X1, Y1, Z1, ...; none")
    data = np.array(rows)
    return TrcMarkers(
        marker_names=names,
        frame_numbers=data[:, 0].astype(int),
        t_s=data[:, 1],
        p_trc_m=data[:, 2:].reshape(len(data), len(names), 3) * _TRC_UNITS_M[units],
    )
