"""TRC (OpenSim marker file): header lines, then rows of Frame#, Time, X1 Y1 Z1, ...

Pose2Sim writes its triangulated keypoints as TRC (``pose-3d/*.trc``). :func:`read_trc` reads
the markers, converting the positions to m (``Units`` mm, cm or m in the header), and
:attr:`TrcMarkers.p_world_m` turns the file's Y-up axes into our Z-up world; :func:`write_trc`
writes markers the same way back. A malformed file
raises :class:`~fgposer.io.openpose.OpenPoseError`, as the OpenPose JSON readers do.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.errors import FgposerError
from fgposer.io.bvh import M_OURS_BVH
from fgposer.io.openpose import OpenPoseError
from fgposer.timing import sample_rate_hz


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
    rows, line_numbers = [], []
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
        line_numbers.append(i)
    if not rows:
        raise OpenPoseError(f"{path}: expected rows of Frame#, Time, X1, Y1, Z1, ...; none")
    data = np.array(rows)
    _check_columns(path, data, line_numbers)
    return TrcMarkers(
        marker_names=names,
        frame_numbers=data[:, 0].astype(int),
        t_s=data[:, 1],
        p_trc_m=data[:, 2:].reshape(len(data), len(names), 3) * _TRC_UNITS_M[units],
    )


def _check_columns(path: Path, data: np.ndarray, line_numbers: list[int]) -> None:
    """OpenPoseError naming the line unless Frame# holds whole numbers >= 0, Time finite
    increasing times and the markers finite coordinates or empty cells (NaN)."""
    frame, t_s = data[:, 0], data[:, 1]
    bad = np.flatnonzero((frame != np.rint(frame)) | (frame < 0) | (frame > 2**53))
    if bad.size:
        raise OpenPoseError(f"{path}: line {line_numbers[bad[0]]}: Frame#: expected a whole "
                            f"number >= 0, got {frame[bad[0]]!r}")
    bad = np.flatnonzero(~np.isfinite(t_s))
    if bad.size:
        raise OpenPoseError(f"{path}: line {line_numbers[bad[0]]}: Time: expected a finite "
                            f"time in s, got {t_s[bad[0]]!r}")
    bad = np.flatnonzero(np.diff(t_s) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise OpenPoseError(f"{path}: line {line_numbers[i]}: Time: expected times that "
                            f"increase, got {t_s[i]!r} after {t_s[i - 1]!r}")
    bad = np.flatnonzero(np.isinf(data[:, 2:]).any(axis=1))
    if bad.size:
        raise OpenPoseError(f"{path}: line {line_numbers[bad[0]]}: expected finite marker "
                            f"coordinates (an empty cell for a missing marker), got inf")


def write_trc(path: str | os.PathLike, marker_names: list[str] | tuple[str, ...],
              t_s: np.ndarray, p_world_m: np.ndarray, units: str = "m") -> None:
    """Write markers as an OpenSim TRC file (the layout Pose2Sim and OpenSim write).

    ``p_world_m`` (F, M, 3) m in our Z-up world is written Y up as Pose2Sim writes its
    triangulations from a Z-up calibration world ((x', y', z') = (y, z, x) of ours: the
    inverse of :attr:`TrcMarkers.p_world_m`), in ``units`` (m, cm or mm). OpenSim needs only
    Y up; the heading is the pelvis's free joint's to find. Frame# counts from 1, Time
    is ``t_s``. Finite positions only (FgposerError otherwise); written whole or not at all.
    """
    from fgposer.io.atomic import write_text_atomic

    if units not in _TRC_UNITS_M:
        raise FgposerError(f"units: expected one of {', '.join(_TRC_UNITS_M)}, got {units!r}")
    p = np.asarray(p_world_m, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    names = [str(n) for n in marker_names]
    if p.ndim != 3 or p.shape[1:] != (len(names), 3) or t_s.shape != (len(p),) or not len(p):
        raise FgposerError(f"write_trc: expected t_s (F,) and p_world_m (F, {len(names)}, 3) "
                           f"with F > 0, got {t_s.shape} and {p.shape}")
    if not (np.isfinite(p).all() and np.isfinite(t_s).all()):
        raise FgposerError("write_trc: expected finite positions and times")
    if any("\t" in n or not n for n in names):
        raise FgposerError("write_trc: marker names must be non-empty and hold no tab")
    rate = sample_rate_hz(t_s, fallback=1.0)
    p_trc = (p @ M_OURS_BVH) / _TRC_UNITS_M[units]  # rows of M.T @ v
    F, n = len(p), len(names)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{F}\t{n}\t{units}\t{rate:g}\t1\t{F}",
        "Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in names),
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, n + 1)),
        "",
    ]
    for f in range(F):
        lines.append(f"{f + 1}\t{t_s[f]:.6f}\t" + "\t".join(f"{x:.6f}" for x in p_trc[f].ravel()))
    write_text_atomic(path, "\n".join(lines) + "\n")
