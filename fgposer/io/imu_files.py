"""What every IMU vendor reader returns, and the checks the readers share.

A reader (:mod:`fgposer.io.xsens`, :mod:`fgposer.io.opensense`, :mod:`fgposer.io.dot`,
:mod:`fgposer.io.imu_csv`) turns one vendor file into one or more :class:`SensorSamples`:
one sensor's samples on the vendor's own clock, before the sensor is put on a body segment.
:mod:`fgposer.io.importer` then maps sensors to segments, puts every stream on one clock and
builds the :class:`~fgposer.recording.Recording`.

Conventions every reader keeps:

- ``quat_wxyz`` is ``R_imuworld_sensor`` (sensor frame -> the vendor's z-up world), w first;
  quaternions whose norm is within ``QUAT_RENORMALISE_TOLERANCE`` of 1 are renormalised (the
  count is reported), farther ones are refused with the line and column named.
- ``acc_m_s2`` is the specific force in the sensor frame with gravity included (a sensor at
  rest reads +9.81 m/s² along its own up axis), or None when the file has no accelerometer.
- ``t_s`` is strictly increasing. Packet gaps stay gaps: nothing is interpolated here.
- Errors are :class:`ImuFileError` and name the file, the line or column, and what was
  expected.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fgposer.constants import GRAVITY_M_S2
from fgposer.errors import FgposerError
from fgposer.geometry import (
    euler_to_matrix,
    matrix_to_quat_wxyz,
    project_to_so3,
    quat_wxyz_to_matrix,
)

# Quaternions or rotation matrices this close to unit norm / orthonormal are renormalised
# (six printed decimals leave ~1e-6; a sensor's own float32 arithmetic ~1e-5); beyond it the
# sample is corrupt and refused.
QUAT_RENORMALISE_TOLERANCE = 1e-2
MATRIX_ORTHONORMAL_TOLERANCE = 1e-2
# ... and a correction counts as one (in the reader's notes) beyond printing's rounding
ROUNDING_TOLERANCE = 1e-5


class ImuFileError(FgposerError):
    """A vendor IMU file is missing, malformed or inconsistent; the message names the file,
    the line or column, and what was expected."""


@dataclass(frozen=True, eq=False)
class SensorSamples:
    """One sensor's samples as a vendor file gives them, on the vendor's clock.

    Attributes:
        sensor_id: the sensor's name in its file: an Xsens device id (``00B42268``), a DOT
            tag or address, an OpenSense column (``pelvis_imu``), a CSV file's stem.
        path: the file read.
        t_s: (N,) s, the vendor clock (packet counter / rate, SampleTimeFine, a time column),
            unwrapped, strictly increasing; not shifted to start at 0.
        quat_wxyz: (N, 4) unit quaternions (w, x, y, z) of R_imuworld_sensor.
        acc_m_s2: (N, 3) specific force in the sensor frame, gravity included, m/s², or None.
        rate_hz: the nominal sample rate (from the header, else the median sample period).
        dropped_samples: samples missing from the counter (gaps), 0 without a counter.
        clock_wrap_s: the period after which the vendor's clock wraps around, s (the
            importer uses it to put sensors that started on either side of a wrap on one
            clock), or None for a clock that does not wrap.
        notes: what the reader did that the user should know, e.g. ``"renormalised 3
            quaternions"`` or ``"orientation from Euler angles"``.
    """

    sensor_id: str
    path: Path
    t_s: np.ndarray
    quat_wxyz: np.ndarray
    acc_m_s2: np.ndarray | None
    rate_hz: float
    dropped_samples: int = 0
    clock_wrap_s: float | None = None
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        n = len(t)
        where = f"{self.path}: sensor {self.sensor_id!r}"
        if t.ndim != 1 or n == 0:
            raise ImuFileError(f"{where}: expected at least one sample")
        if not np.isfinite(t).all():  # e.g. a counter over a rate too small for a float
            i = int(np.flatnonzero(~np.isfinite(t))[0])
            raise ImuFileError(f"{where}: sample {i} is at t = {float(t[i])!r} s; expected finite "
                               f"times (check the file's clock and rate)")
        check_increasing(t, where)
        quat = np.asarray(self.quat_wxyz, dtype=float)
        if quat.shape != (n, 4):
            raise ImuFileError(f"{where}: expected quat_wxyz of shape ({n}, 4), got "
                               f"{quat.shape}")
        acc = None if self.acc_m_s2 is None else np.asarray(self.acc_m_s2, dtype=float)
        if acc is not None and acc.shape != (n, 3):
            raise ImuFileError(f"{where}: expected acc_m_s2 of shape ({n}, 3), got {acc.shape}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ImuFileError(f"{where}: expected a positive sample rate, got {self.rate_hz!r}")
        for name, value in (("t_s", t), ("quat_wxyz", quat), ("acc_m_s2", acc)):
            if value is not None:
                value.flags.writeable = False
                object.__setattr__(self, name, value)
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "notes", tuple(self.notes))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


# --------------------------------------------------------------------------- text tables


@dataclass(frozen=True)
class TextTable:
    """A delimited text table: its header, its cells and where each row came from.

    Attributes:
        path: the file; header: column names; rows: one list of cell strings per data row;
        lines: (R,) 1-based line number of each row in the file; preamble: the lines before
        the header.
    """

    path: Path
    header: tuple[str, ...]
    rows: list[list[str]]
    lines: np.ndarray
    preamble: tuple[str, ...]

    def column(self, name: str) -> int:
        """Index of column ``name``; ImuFileError naming the file if it is absent."""
        try:
            return self.header.index(name)
        except ValueError:
            raise ImuFileError(f"{self.path}: no column {name!r}; the header has: "
                               f"{', '.join(self.header)}") from None

    def has(self, name: str) -> bool:
        return name in self.header

    def numbers(self, names: Sequence[str], *, allow_empty: bool = False) -> np.ndarray:
        """The columns ``names`` as floats (R, C). An empty cell is NaN when ``allow_empty``,
        else an error; a cell that is not a number is an error naming its line and column."""
        idx = [self.column(n) for n in names]
        out = np.empty((len(self.rows), len(idx)))
        for r, row in enumerate(self.rows):
            for c, i in enumerate(idx):
                cell = row[i].strip() if i < len(row) else ""
                if not cell:
                    if allow_empty:
                        out[r, c] = math.nan
                        continue
                    raise ImuFileError(f"{self.path}: line {int(self.lines[r])}, column "
                                       f"{names[c]!r}: empty; expected a number")
                try:
                    out[r, c] = float(cell)
                except ValueError:
                    raise ImuFileError(f"{self.path}: line {int(self.lines[r])}, column "
                                       f"{names[c]!r}: expected a number, got {cell!r}") from None
                if not math.isfinite(out[r, c]):
                    raise ImuFileError(f"{self.path}: line {int(self.lines[r])}, column "
                                       f"{names[c]!r}: expected a finite number, got {cell!r}")
        return out


def read_text_table(path: str | os.PathLike, delimiter: str | None, is_header,
                    max_preamble: int = 200) -> TextTable:
    """Read a delimited text file whose header is the first line for which ``is_header(cells)``
    is true; the lines before it are the preamble, blank lines after it are skipped.

    ``delimiter`` None picks tab, comma or semicolon, whichever splits the header line most.
    Raises ImuFileError for an unreadable file or a header not found within ``max_preamble``
    lines.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ImuFileError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ImuFileError(f"{path}: cannot read as UTF-8 text ({exc})") from None
    lines = text.splitlines()

    def split(line: str) -> tuple[str, list[str]]:
        sep = delimiter or max(("\t", ",", ";"), key=line.count)
        return sep, [c.strip() for c in line.split(sep)]

    h = next((i for i, line in enumerate(lines[:max_preamble]) if is_header(split(line)[1])),
             None)
    if h is None:
        raise ImuFileError(f"{path}: no header line found in the first "
                           f"{min(len(lines), max_preamble)} lines")
    sep, cells = split(lines[h])
    header = tuple(cells)
    rows, numbers = [], []
    for i in range(h + 1, len(lines)):
        if not lines[i].strip():
            continue
        rows.append(lines[i].split(sep))
        numbers.append(i + 1)
    if not rows:
        raise ImuFileError(f"{path}: the header on line {h + 1} is followed by no data rows")
    return TextTable(path, header, rows, np.array(numbers, dtype=int), tuple(lines[:h]))


# --------------------------------------------------------------------------- clocks


def unwrap_counter(raw: np.ndarray, modulus: int) -> np.ndarray:
    """Unwrap a counter that wraps around at ``modulus`` (2**16 for Xsens' PacketCounter, 2**32
    for Movella DOT's µs SampleTimeFine; see each reader for its clock): a step back by more
    than half the modulus is a wrap.

    Returns int64 values starting at raw[0]; repeated or backward values stay as they are,
    for :func:`check_increasing` to report.
    """
    raw = np.asarray(raw, dtype=np.int64)
    step = np.diff(raw)
    wraps = np.concatenate([[0], np.cumsum(step < -(modulus // 2))])
    return raw + wraps * np.int64(modulus)


def check_increasing(t_s: np.ndarray, where: str, lines: np.ndarray | None = None) -> None:
    """ImuFileError unless ``t_s`` strictly increases; names the rows (or file lines)."""
    bad = np.flatnonzero(np.diff(t_s) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        at = (f"lines {int(lines[i - 1])} and {int(lines[i])}" if lines is not None
              else f"samples {i - 1} and {i}")
        raise ImuFileError(f"{where}: time does not increase between {at} ({t_s[i - 1]!r} "
                           f"then {t_s[i]!r}); expected strictly increasing samples "
                           f"({bad.size} such steps in all)")


def integer_column(values: np.ndarray, modulus: int, path: Path, lines: np.ndarray,
                   column: str) -> np.ndarray:
    """Counter values (R,) as int64, each a whole number in [0, modulus); ImuFileError naming
    the line and ``column`` otherwise."""
    values = np.asarray(values, dtype=float)
    bad = np.flatnonzero((values != np.rint(values)) | (values < 0) | (values >= modulus))
    if bad.size:
        i = int(bad[0])
        raise ImuFileError(f"{path}: line {int(lines[i])}, column {column!r}: expected a whole "
                           f"number in [0, {modulus}), got {values[i]!r}")
    return values.astype(np.int64)


GAP_PERIODS = 1.5  # a time step longer than this many sample periods is a gap


def time_gaps(t_s: np.ndarray, period_s: float) -> tuple[int, int]:
    """(samples missing, number of gaps) in times ``t_s`` (N,) s sampled every ``period_s``:
    a step longer than ``GAP_PERIODS`` periods is a gap missing round(step / period) - 1."""
    step = np.diff(np.asarray(t_s, dtype=float))
    gaps = step > GAP_PERIODS * period_s
    return int((np.rint(step[gaps] / period_s) - 1).sum()), int(gaps.sum())


def counter_gaps(counter: np.ndarray) -> tuple[int, int]:
    """(samples dropped, number of gaps) in an unwrapped counter that should step by 1."""
    step = np.diff(np.asarray(counter, dtype=np.int64))
    gaps = step > 1
    return int((step[gaps] - 1).sum()), int(gaps.sum())


# --------------------------------------------------------------------------- orientations


def _refuse(path: Path, lines: np.ndarray | None, row: int, what: str) -> ImuFileError:
    at = f"line {int(lines[row])}" if lines is not None else f"sample {row}"
    return ImuFileError(f"{path}: {at}: {what}")


def unit_quaternions(quat_wxyz: np.ndarray, path: Path, lines: np.ndarray | None = None,
                     columns: str = "quaternion") -> tuple[np.ndarray, int]:
    """Quaternions (N, 4) w first, renormalised within ``QUAT_RENORMALISE_TOLERANCE``.

    Returns (unit quaternions, how many needed renormalising beyond ``ROUNDING_TOLERANCE``);
    ImuFileError naming the line and ``columns`` for a non-finite quaternion or one farther
    off.
    """
    q = np.asarray(quat_wxyz, dtype=float)
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise _refuse(path, lines, int(np.flatnonzero(bad)[0]),
                      f"{columns}: expected four finite numbers")
    norm = np.linalg.norm(q, axis=1)
    off = np.abs(norm - 1.0) > QUAT_RENORMALISE_TOLERANCE
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise _refuse(path, lines, i, f"{columns}: expected a unit quaternion, its norm is "
                      f"{norm[i]:.4f} (beyond {QUAT_RENORMALISE_TOLERANCE} of 1: not "
                      f"renormalised; {int(off.sum())} such rows in all)")
    return q / norm[:, None], int((np.abs(norm - 1.0) > ROUNDING_TOLERANCE).sum())


def matrices_to_quaternions(R: np.ndarray, path: Path, lines: np.ndarray | None = None,
                            columns: str = "Mat[r][c]") -> tuple[np.ndarray, int]:
    """Rotation matrices (N, 3, 3) -> unit quaternions (N, 4), w first.

    Matrices within ``MATRIX_ORTHONORMAL_TOLERANCE`` (max |R^T R - I|) of a rotation are
    projected onto SO(3) by SVD; farther ones, or reflections, are refused naming the line.
    Returns (quaternions, how many needed projecting beyond ``ROUNDING_TOLERANCE``).
    """
    R = np.asarray(R, dtype=float)
    bad = ~np.isfinite(R).all(axis=(1, 2))
    if bad.any():
        raise _refuse(path, lines, int(np.flatnonzero(bad)[0]),
                      f"{columns}: expected nine finite numbers")
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    off = (err > MATRIX_ORTHONORMAL_TOLERANCE) | (det <= 0)
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise _refuse(path, lines, i, f"{columns}: expected a rotation matrix, got "
                      f"|R^T R - I| = {err[i]:.3g} and det = {det[i]:.4f} (beyond "
                      f"{MATRIX_ORTHONORMAL_TOLERANCE}: not corrected; {int(off.sum())} such "
                      f"rows in all)")
    return matrix_to_quat_wxyz(project_to_so3(R)), int((err > ROUNDING_TOLERANCE).sum())


def euler_deg_to_quaternions(roll_pitch_yaw_deg: np.ndarray) -> np.ndarray:
    """Xsens / Movella Euler angles (N, 3) (roll, pitch, yaw) in degrees -> quaternions (N, 4).

    Both vendors define R_imuworld_sensor = Rz(yaw) Ry(pitch) Rx(roll) (aerospace z-y-x).
    """
    a = np.deg2rad(np.asarray(roll_pitch_yaw_deg, dtype=float))
    return matrix_to_quat_wxyz(euler_to_matrix(a[:, ::-1], "ZYX"))


def free_acc_world_to_specific_force(quat_wxyz: np.ndarray, free_acc_world_m_s2: np.ndarray,
                                     gravity_m_s2: float = GRAVITY_M_S2) -> np.ndarray:
    """Specific force in the sensor frame (N, 3) from an acceleration in the z-up world frame
    with gravity removed (Movella's FreeAcc): f_sensor = R_imuworld_sensor^T (a + g_up)."""
    R = quat_wxyz_to_matrix(quat_wxyz)
    a = np.asarray(free_acc_world_m_s2, dtype=float) + [0.0, 0.0, gravity_m_s2]
    return np.einsum("nji,nj->ni", R, a)
