"""Generic IMU CSV files, one per sensor, read through a column-mapping TOML.

For sensors whose own software writes a CSV. A folder holds one CSV per sensor and a
``columns.toml`` that says how to read them all::

    # columns.toml
    delimiter = ","             # optional: "," ";" "\\t"; default: detected from the header line
    [time]
    column = "timestamp"        # the header line is the first line that has this column
    unit = "s"                  # "s" | "ms" | "us" | "ns"
    wraps_at = 4294967296       # optional: the column is an integer counter that wraps here
    [orientation]
    columns = ["qw", "qx", "qy", "qz"]  # the four quaternion columns ...
    order = "wxyz"              # ... and what they hold, in that order: "wxyz" or "xyzw"
    maps = "sensor_to_world"    # optional: "sensor_to_world" (default) or "world_to_sensor"
    [acceleration]              # optional; without it acc is None
    columns = ["ax", "ay", "az"]
    unit = "m/s^2"              # or "g" (1 g = 9.80665 m/s²)
    frame = "sensor"            # or "world": the orientation's z-up world
    gravity = "included"        # or "removed"
    [sensor]                    # optional
    id_regex = "^([^_]+)"       # the sensor id is the regex's first group (else its match)
                                # searched in the file stem; default: the whole stem

Every key but the optional ones is required (a wrong guess of the quaternion order or of the
acceleration frame gives plausible-looking garbage, so nothing is assumed); unknown tables or
keys, wrong types and values outside the lists above are errors naming the file and the key.

"gravity included" means the accelerometer convention (the specific force): a sensor at rest
reads +g along the axis pointing up. Every acceleration form becomes the sensor-frame specific
force the estimator expects, with R = R_world_sensor from the orientation and g = 9.81 m/s²
(:data:`~fgposer.constants.GRAVITY_M_S2`):

- sensor, included: f = a
- sensor, removed:  f = a + R^T (0, 0, g)
- world, included:  f = R^T a
- world, removed:   f = R^T (a + (0, 0, g))   (:func:`free_acc_world_to_specific_force`)

Times are the file's, unwrapped, not shifted to start at 0; rate_hz is 1 / the median sample
period and dropped_samples counts the samples missing in steps longer than 1.5 median periods
(left as gaps).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgposer.config import load_toml
from fgposer.constants import GRAVITY_M_S2, STANDARD_GRAVITY_M_S2
from fgposer.errors import FgposerError
from fgposer.geometry import quat_wxyz_to_matrix
from fgposer.io.imu_files import (
    ImuFileError,
    SensorSamples,
    check_increasing,
    free_acc_world_to_specific_force,
    read_text_table,
    time_gaps,
    unit_quaternions,
    unwrap_counter,
)
from fgposer.timing import sample_period

DEFAULT_COLUMNS_FILE = "columns.toml"
DELIMITERS = (",", ";", "\t")
TIME_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
QUAT_ORDERS = ("wxyz", "xyzw")
QUAT_MAPS = ("sensor_to_world", "world_to_sensor")
ACC_UNITS_M_S2 = {"m/s^2": 1.0, "g": STANDARD_GRAVITY_M_S2}
ACC_FRAMES = ("sensor", "world")
ACC_GRAVITY = ("included", "removed")
MAX_WRAPS_AT = 2**53  # the largest counter modulus whose values a float holds exactly


@dataclass(frozen=True)
class CsvColumns:
    """How to read a sensor's CSV (see the module docstring for the TOML that gives it).

    Attributes:
        time_column, time_unit: the time column and its unit ("s", "ms", "us", "ns").
        quat_columns: the four quaternion columns, holding the components in ``quat_order``
            ("wxyz" or "xyzw"); ``quat_maps`` "sensor_to_world" (R_world_sensor, our
            convention) or "world_to_sensor" (the inverse, conjugated on reading).
        acc_columns: the three acceleration columns, or None for no accelerometer;
            ``acc_unit`` "m/s^2" or "g", ``acc_frame`` "sensor" or "world", ``acc_gravity``
            "included" (specific force) or "removed".
        time_wraps_at: the time column is an integer counter wrapping at this value (in
            ``time_unit``), or None.
        delimiter: ",", ";" or "\\t", or None to detect it from the header line.
        id_regex: searched in the file stem, its first group (else its match) is the sensor
            id; None: the stem.
        source: the TOML file this came from (for messages), or None.
    """

    time_column: str
    time_unit: str
    quat_columns: tuple[str, str, str, str]
    quat_order: str
    quat_maps: str = "sensor_to_world"
    acc_columns: tuple[str, str, str] | None = None
    acc_unit: str = "m/s^2"
    acc_frame: str = "sensor"
    acc_gravity: str = "included"
    time_wraps_at: int | None = None
    delimiter: str | None = None
    id_regex: str | None = None
    source: Path | None = None

    def __post_init__(self) -> None:
        choices = {"time_unit": TIME_UNITS_S, "quat_order": QUAT_ORDERS, "quat_maps": QUAT_MAPS,
                   "acc_unit": ACC_UNITS_M_S2, "acc_frame": ACC_FRAMES,
                   "acc_gravity": ACC_GRAVITY, "delimiter": (None, *DELIMITERS)}
        for name, allowed in choices.items():
            value = getattr(self, name)
            if not (value is None or isinstance(value, str)) or value not in allowed:
                raise FgposerError(f"CsvColumns.{name}: expected one of {_listing(allowed)}, got "
                                 f"{value!r}")
        if len(self.quat_columns) != 4:
            raise FgposerError(f"CsvColumns.quat_columns: expected 4 names, got "
                             f"{self.quat_columns!r}")
        if self.acc_columns is not None and len(self.acc_columns) != 3:
            raise FgposerError(f"CsvColumns.acc_columns: expected 3 names, got "
                             f"{self.acc_columns!r}")
        if self.time_wraps_at is not None and self.time_wraps_at <= 0:
            raise FgposerError(f"CsvColumns.time_wraps_at: expected a positive integer, got "
                             f"{self.time_wraps_at!r}")
        object.__setattr__(self, "quat_columns", tuple(self.quat_columns))
        if self.acc_columns is not None:
            object.__setattr__(self, "acc_columns", tuple(self.acc_columns))


# --------------------------------------------------------------------------- the TOML


def _listing(allowed) -> str:
    return ", ".join(repr(a) for a in allowed)


def _keys(table: dict[str, Any], where: str, required: tuple[str, ...],
          optional: tuple[str, ...]) -> None:
    unknown = [k for k in table if k not in required + optional]
    if unknown:
        raise ImuFileError(f"{where}: unknown key {unknown[0]!r}; expected "
                           f"{_listing(required + optional)}")
    missing = [k for k in required if k not in table]
    if missing:
        raise ImuFileError(f"{where}: missing key {missing[0]!r}")


def _choice(table: dict[str, Any], key: str, where: str, allowed, default=None):
    value = table.get(key, default)
    if not isinstance(value, str) or value not in allowed:
        raise ImuFileError(f"{where} {key}: expected one of {_listing(allowed)}, got "
                           f"{value!r}")
    return value


def _name(table: dict[str, Any], key: str, where: str) -> str:
    value = table[key]
    if not isinstance(value, str) or not value.strip():
        raise ImuFileError(f"{where} {key}: expected a non-empty string, got {value!r}")
    return value.strip()


def _names(table: dict[str, Any], key: str, where: str, n: int) -> tuple[str, ...]:
    value = table[key]
    if (not isinstance(value, list) or len(value) != n
            or not all(isinstance(v, str) and v.strip() for v in value)):
        raise ImuFileError(f"{where} {key}: expected a list of {n} column names, got {value!r}")
    if len(set(value)) != n:
        raise ImuFileError(f"{where} {key}: expected {n} different column names, got {value!r}")
    return tuple(v.strip() for v in value)


def _table(doc: dict[str, Any], key: str, path: Path) -> dict[str, Any] | None:
    value = doc.get(key)
    if value is not None and not isinstance(value, dict):
        raise ImuFileError(f"{path}: {key}: expected a table [{key}], got {value!r}")
    return value


def load_csv_columns(path: str | os.PathLike) -> CsvColumns:
    """Read and validate a column-mapping TOML (module docstring); ImuFileError naming the
    file and the key for an unknown key, a missing one, a wrong type or value."""
    path = Path(path)
    try:
        doc = load_toml(path)
    except ValueError as err:
        raise ImuFileError(str(err)) from None
    _keys(doc, str(path), ("time", "orientation"),
          ("delimiter", "acceleration", "sensor"))
    delimiter = None
    if "delimiter" in doc:
        delimiter = _choice(doc, "delimiter", f"{path}:", DELIMITERS)

    time = _table(doc, "time", path)
    where = f"{path}: [time]"
    _keys(time, where, ("column", "unit"), ("wraps_at",))
    time_column = _name(time, "column", where)
    time_unit = _choice(time, "unit", where, TIME_UNITS_S)
    wraps_at = time.get("wraps_at")
    if wraps_at is not None and (isinstance(wraps_at, bool) or not isinstance(wraps_at, int)
                                 or not 0 < wraps_at <= MAX_WRAPS_AT):
        raise ImuFileError(f"{where} wraps_at: expected a positive integer up to 2**53 (the "
                           f"counter's modulus in {time_unit}), got {wraps_at!r}")

    orientation = _table(doc, "orientation", path)
    where = f"{path}: [orientation]"
    _keys(orientation, where, ("columns", "order"), ("maps",))
    quat_columns = _names(orientation, "columns", where, 4)
    quat_order = _choice(orientation, "order", where, QUAT_ORDERS)
    quat_maps = _choice(orientation, "maps", where, QUAT_MAPS, "sensor_to_world")

    acc = {}
    acceleration = _table(doc, "acceleration", path)
    if acceleration is not None:
        where = f"{path}: [acceleration]"
        _keys(acceleration, where, ("columns", "unit", "frame", "gravity"), ())
        acc = dict(acc_columns=_names(acceleration, "columns", where, 3),
                   acc_unit=_choice(acceleration, "unit", where, ACC_UNITS_M_S2),
                   acc_frame=_choice(acceleration, "frame", where, ACC_FRAMES),
                   acc_gravity=_choice(acceleration, "gravity", where, ACC_GRAVITY))

    id_regex = None
    sensor = _table(doc, "sensor", path)
    if sensor is not None:
        where = f"{path}: [sensor]"
        _keys(sensor, where, (), ("id_regex",))
        if "id_regex" in sensor:
            id_regex = _name(sensor, "id_regex", where)
            try:
                re.compile(id_regex)
            except re.error as err:
                raise ImuFileError(f"{where} id_regex: expected a regular expression, got "
                                   f"{id_regex!r} ({err})") from None

    return CsvColumns(time_column=time_column, time_unit=time_unit, quat_columns=quat_columns,
                      quat_order=quat_order, quat_maps=quat_maps, time_wraps_at=wraps_at,
                      delimiter=delimiter, id_regex=id_regex, source=path, **acc)


# --------------------------------------------------------------------------- reading


def specific_force_sensor(quat_wxyz: np.ndarray, acc_m_s2: np.ndarray, frame: str,
                          gravity: str, gravity_m_s2: float = GRAVITY_M_S2) -> np.ndarray:
    """The specific force in the sensor frame (N, 3) m/s² from an acceleration (N, 3) m/s² in
    ``frame`` ("sensor" or "world", the z-up world of ``quat_wxyz`` = R_world_sensor (N, 4)),
    with gravity "included" (the specific force, +g up at rest) or "removed"."""
    a = np.asarray(acc_m_s2, dtype=float)
    if frame == "world" and gravity == "removed":
        return free_acc_world_to_specific_force(quat_wxyz, a, gravity_m_s2)
    if frame == "sensor" and gravity == "included":
        return a
    R_world_sensor = quat_wxyz_to_matrix(quat_wxyz)
    if frame == "world":  # gravity included: only the frame changes, f = R^T a
        return np.einsum("nji,nj->ni", R_world_sensor, a)
    # sensor frame, gravity removed: put back g up, seen from the sensor: f = a + R^T (0, 0, g)
    return a + gravity_m_s2 * R_world_sensor[:, 2, :]


def read_imu_csv(path: str | os.PathLike, columns: CsvColumns) -> SensorSamples:
    """One sensor's CSV read as ``columns`` says: times in s (unwrapped when the column is a
    wrapping counter), unit quaternions R_world_sensor, the sensor-frame specific force.

    Raises ImuFileError naming the file, the line and the column for a missing column (the
    header's columns are listed), a cell that is not a number, time not increasing, or a
    quaternion farther than the tolerance from unit norm.
    """
    path = Path(path)
    table = read_text_table(path, columns.delimiter, lambda cells: columns.time_column in cells)
    notes = []
    raw_t = table.numbers([columns.time_column])[:, 0]
    scale_s = TIME_UNITS_S[columns.time_unit]
    clock_wrap_s = None
    if columns.time_wraps_at is None:
        t_s = raw_t * scale_s
    else:
        modulus = columns.time_wraps_at
        bad = np.flatnonzero((raw_t != np.rint(raw_t)) | (raw_t < 0) | (raw_t >= modulus))
        if bad.size:
            i = int(bad[0])
            raise ImuFileError(f"{path}: line {int(table.lines[i])}, column "
                               f"{columns.time_column!r}: expected an integer counter in "
                               f"[0, {modulus}) (wraps_at), got {raw_t[i]!r}")
        t_s = unwrap_counter(raw_t.astype(np.int64), modulus) * scale_s
        clock_wrap_s = modulus * scale_s
    check_increasing(t_s, f"{path}: column {columns.time_column!r}", table.lines)
    if len(t_s) < 2:
        raise ImuFileError(f"{path}: expected at least two samples to tell the sample rate, "
                           f"got {len(t_s)}")

    q = table.numbers(columns.quat_columns)
    if columns.quat_order == "xyzw":
        q = q[:, [3, 0, 1, 2]]
    quat_wxyz, renormalised = unit_quaternions(q, path, table.lines,
                                               ", ".join(columns.quat_columns))
    if renormalised:
        notes.append(f"renormalised {renormalised} quaternions")
    if columns.quat_maps == "world_to_sensor":
        quat_wxyz = quat_wxyz * [1.0, -1.0, -1.0, -1.0]  # the conjugate: R_world_sensor

    acc = None
    if columns.acc_columns is None:
        notes.append("no [acceleration] in the column mapping: no accelerometer data")
    else:
        a = table.numbers(columns.acc_columns) * ACC_UNITS_M_S2[columns.acc_unit]
        acc = specific_force_sensor(quat_wxyz, a, columns.acc_frame, columns.acc_gravity)
        if (columns.acc_frame, columns.acc_gravity) != ("sensor", "included"):
            notes.append(f"acceleration in the {columns.acc_frame} frame with gravity "
                         f"{columns.acc_gravity} converted to the sensor-frame specific force "
                         f"(g = {GRAVITY_M_S2} m/s²)")

    period_s = sample_period(t_s)
    dropped, gaps = time_gaps(t_s, period_s)
    if dropped:
        notes.append(f"{dropped} samples missing in {gaps} time gaps (left as gaps)")
    return SensorSamples(sensor_id=_sensor_id(path, columns), path=path, t_s=t_s,
                         quat_wxyz=quat_wxyz, acc_m_s2=acc, rate_hz=1.0 / period_s,
                         dropped_samples=dropped, clock_wrap_s=clock_wrap_s, notes=tuple(notes))


def _sensor_id(path: Path, columns: CsvColumns) -> str:
    if columns.id_regex is None:
        return path.stem
    match = re.search(columns.id_regex, path.stem)
    if match is None or not (match.group(1) if match.groups() else match.group(0)):
        raise ImuFileError(f"{path}: the file stem {path.stem!r} does not give a sensor id "
                           f"through id_regex {columns.id_regex!r}"
                           + (f" ({columns.source})" if columns.source else ""))
    return match.group(1) if match.groups() else match.group(0)


def read_imu_csv_folder(folder: str | os.PathLike,
                        columns_path: str | os.PathLike | None = None
                        ) -> dict[str, SensorSamples]:
    """Every ``*.csv`` in ``folder`` read with the mapping ``columns_path`` (default
    ``folder/columns.toml``), keyed by sensor id; ImuFileError for no CSV file or two files
    giving the same sensor id."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ImuFileError(f"{folder}: not a folder")
    columns = load_csv_columns(folder / DEFAULT_COLUMNS_FILE if columns_path is None
                               else columns_path)
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise ImuFileError(f"{folder}: no *.csv files (one per sensor expected)")
    sensors: dict[str, SensorSamples] = {}
    for file in files:
        samples = read_imu_csv(file, columns)
        if samples.sensor_id in sensors:
            raise ImuFileError(f"{folder}: {sensors[samples.sensor_id].path.name} and "
                               f"{file.name} both give sensor id {samples.sensor_id!r}; "
                               f"expected one file per sensor")
        sensors[samples.sensor_id] = samples
    return sensors
