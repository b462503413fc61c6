"""Xsens MT Manager ASCII exports (``.txt``): one file per sensor (MTw, MTi).

A file is ``//`` header lines, then a header row and data rows, delimited by tabs (MT
Manager's default; commas and semicolons are read too)::

    // Start Time: Unknown
    // Update Rate: 100.0Hz
    // Filter Profile: human (46.1)
    PacketCounter<TAB>SampleTimeFine<TAB>...<TAB>Acc_X<TAB>Acc_Y<TAB>Acc_Z<TAB>Mat[1][1]<TAB>...
    00472<TAB><TAB>...<TAB>9.320494<TAB>0.810513<TAB>-3.077381<TAB>-0.060844<TAB>...

Columns are found by name, never by position; empty cells are common (MT Manager leaves
the UTC and SampleTimeFine columns empty when the device did not send them).

Time. Xsens documents two clocks:

- ``PacketCounter``: a 16-bit sample counter that wraps at 65535 -> 0 (MTw Awinda user
  manual, "Counter: sample counter, wraps at 65535"). MTw sensors of one Awinda master
  share it, which is how the importer aligns them. ``t_s = counter / update rate``.
- ``SampleTimeFine``: a 32-bit timestamp in ticks of a 10 kHz clock, i.e. 100 µs (MTi user
  manual: "a 0.1 ms resolution 4 byte time stamp"; Movella's low-level protocol, as the
  xsens-mti crate quotes it: "expressed in 10 kHz clock ticks"). The same text says
  it wraps at 2**32 ticks (~119.3 h) on the MTi 1- and 600-series, but "exactly after one
  day (864000000 ticks)" on the MTi 10- and 100-series; for the MTw it says nothing we
  found. We therefore unwrap at one day when the file's ``ProductCode`` names an MTi 10- or
  100-series device, or when the ticks step back while never reaching one day; otherwise
  at 2**32.

``SampleTimeFine`` is used when every row has it, else ``PacketCounter``. Either way
``dropped_samples`` counts the gaps in ``PacketCounter``, gaps stay gaps, and ``t_s`` keeps
the device's own origin (not shifted to 0).

Orientation, the first complete group of: ``Quat_q0..Quat_q3`` (w first), the nine
``Mat[r][c]`` (element (r, c) of R_imuworld_sensor; MT Manager lists them column by column,
``Mat[1][1] Mat[2][1] Mat[3][1] Mat[1][2] ...``), ``Roll, Pitch, Yaw`` in degrees with
R = Rz(yaw) Ry(pitch) Rx(roll). Checked on real exports: on the OpenSense example recording
R @ Acc over the first 0.5 s (standing) is within 0.1 m/s² of (0, 0, 9.81) for all eight
sensors (the transposed reading is not), and an MT Manager 2022 export listing all three
formats gives the same orientation from each to 1e-6. The world is the file's
``// Coordinate system:`` (ENU when absent, as in exports before MT Manager 2019); an NED
world is turned into NWU (x north, z up) so that every reader's world has z up.

Accelerations: ``Acc_X..Acc_Z`` (sensor frame, gravity included, m/s²); without them
``FreeAcc_*`` (world frame, gravity removed) converted back to specific force; without
either, None.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from fgposer.constants import GRAVITY_M_S2
from fgposer.geometry import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from fgposer.io.imu_files import (
    ImuFileError,
    SensorSamples,
    TextTable,
    check_increasing,
    counter_gaps,
    euler_deg_to_quaternions,
    free_acc_world_to_specific_force,
    integer_column,
    matrices_to_quaternions,
    read_text_table,
    unit_quaternions,
    unwrap_counter,
)
from fgposer.timing import sample_rate_hz

PACKET_COUNTER_MODULUS = 2**16
SAMPLE_TIME_FINE_HZ = 10_000
SAMPLE_TIME_FINE_MODULUS = 2**32
SAMPLE_TIME_FINE_DAY_TICKS = 86_400 * SAMPLE_TIME_FINE_HZ  # MTi 10-/100-series wrap
# MTi 10-series (MTi-10/20/30) and 100-series (MTi-100/200/300, MTi-G-7xx) product codes.
_DAY_WRAP_PRODUCT = re.compile(r"^MTi-(10|20|30|100|200|300|G-7\d\d)(\D|$)", re.IGNORECASE)

ACC_COLUMNS = ("Acc_X", "Acc_Y", "Acc_Z")
QUAT_COLUMNS = ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3")
EULER_COLUMNS = ("Roll", "Pitch", "Yaw")
# (row, column) of R_imuworld_sensor for each Mat column, in MT Manager's (column-major) order.
MAT_ELEMENTS = tuple((r, c) for c in (1, 2, 3) for r in (1, 2, 3))
MAT_COLUMNS = tuple(f"Mat[{r}][{c}]" for r, c in MAT_ELEMENTS)

# Xsens world conventions -> the rotation R_zup_file taking the file's world to one with z up.
_WORLD_TO_ZUP = {
    "ENU": np.eye(3),
    "NWU": np.eye(3),
    "NED": np.diag([1.0, -1.0, -1.0]),  # 180° about north: NED -> NWU
}
# FreeAcc columns, in the order of the world's x, y, z axes.
_FREE_ACC_COLUMNS = {
    "ENU": ("FreeAcc_E", "FreeAcc_N", "FreeAcc_U"),
    "NWU": ("FreeAcc_N", "FreeAcc_W", "FreeAcc_U"),
    "NED": ("FreeAcc_N", "FreeAcc_E", "FreeAcc_D"),
}
_FREE_ACC_XYZ = ("FreeAcc_X", "FreeAcc_Y", "FreeAcc_Z")

_UPDATE_RATE = re.compile(r"^([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*Hz$", re.IGNORECASE)


def read_xsens_txt(path: str | os.PathLike, rate_hz: float | None = None) -> SensorSamples:
    """Read one MT Manager ``.txt`` export.

    Args:
        path: the file; its stem ends with the device id (``MT_012005D6_009-001_00B42268``
            -> sensor_id ``00B42268``).
        rate_hz: the update rate, Hz, for exports whose header has no ``// Update Rate:``
            line (MT Manager 2019 and later); refused if the header gives another rate.

    Returns:
        SensorSamples with t_s (N,) s on the device clock, quat_wxyz (N, 4) R_zupworld_sensor,
        acc_m_s2 (N, 3) specific force in the sensor frame or None, and clock_wrap_s the
        period of the clock used.

    Raises:
        ImuFileError naming the file, and the line and column where one is at fault.
    """
    path = Path(path)
    table = read_text_table(path, None, _is_header_row)
    if len(table.header) == 1 and " " in table.header[0]:
        raise ImuFileError(f"{path}: line {len(table.preamble) + 1}: the column names are "
                           f"not delimited by tabs, commas or semicolons (space-delimited "
                           f"exports are not read); expected e.g. 'PacketCounter<TAB>Acc_X...'")
    header = _header_fields(table.preamble)
    table, skipped = _without_empty_rows(table)
    notes: list[str] = []
    if skipped:
        notes.append(f"skipped {skipped} empty rows")

    rate_hz = _update_rate(path, header, rate_hz)
    t_s, rate_hz, wrap_s, dropped, time_note = _times(table, header, rate_hz)
    notes.append(time_note)

    world = header.get("Coordinate system", "ENU").upper()
    if world not in _WORLD_TO_ZUP:
        raise ImuFileError(f"{path}: '// Coordinate system: {world}': expected one of "
                           f"{', '.join(_WORLD_TO_ZUP)}")
    R_zup_file = _WORLD_TO_ZUP[world]
    if world == "NED":
        notes.append("NED world turned into NWU (180° about north) so that z is up")

    quat_wxyz, orientation_note = _orientations(table, R_zup_file)
    notes.append(orientation_note)
    acc_m_s2, acc_note = _accelerations(table, world, R_zup_file, quat_wxyz)
    if acc_note:
        notes.append(acc_note)

    sensor_id = path.stem.rsplit("_", 1)[-1]
    device_id = header.get("DeviceId")
    if device_id and device_id != sensor_id:
        notes.append(f"the header's DeviceId {device_id} differs from the file name's "
                     f"{sensor_id}; the file name's is used")
    return SensorSamples(sensor_id=sensor_id, path=path, t_s=t_s, quat_wxyz=quat_wxyz,
                         acc_m_s2=acc_m_s2, rate_hz=rate_hz, dropped_samples=dropped,
                         clock_wrap_s=wrap_s, notes=tuple(notes))


def read_xsens_folder(folder: str | os.PathLike, trial_prefix: str | None = None,
                      rate_hz: float | None = None) -> dict[str, SensorSamples]:
    """Read every ``*.txt`` export in ``folder`` (only those whose name starts with
    ``trial_prefix`` when given), keyed by device id, in file-name order.

    ``rate_hz`` is passed to :func:`read_xsens_txt`. Raises ImuFileError for a missing
    folder, no matching file, or two files of the same device.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ImuFileError(f"{folder}: expected a folder of Xsens .txt exports")
    paths = sorted(p for p in folder.glob("*.txt")
                   if trial_prefix is None or p.name.startswith(trial_prefix))
    if not paths:
        which = f"starting with {trial_prefix!r}" if trial_prefix is not None else ""
        raise ImuFileError(f"{folder}: no .txt files {which}".rstrip() +
                           "; expected Xsens MT Manager exports")
    sensors: dict[str, SensorSamples] = {}
    for p in paths:
        samples = read_xsens_txt(p, rate_hz=rate_hz)
        if samples.sensor_id in sensors:
            raise ImuFileError(f"{folder}: device {samples.sensor_id} has two files, "
                               f"{sensors[samples.sensor_id].path.name} and {p.name}; "
                               f"expected one per device (pass trial_prefix to pick a trial)")
        sensors[samples.sensor_id] = samples
    return sensors


# --------------------------------------------------------------------------- header


def _is_header_row(cells: list[str]) -> bool:
    return any(cells) and not cells[0].startswith("//")


def _header_fields(preamble: tuple[str, ...]) -> dict[str, str]:
    """``// Key: value`` lines (the preamble is ``//`` and blank lines) -> {key: value}."""
    fields = {}
    for line in preamble:
        key, sep, value = line.removeprefix("//").partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


def _update_rate(path: Path, header: dict[str, str], rate_hz: float | None) -> float | None:
    text = header.get("Update Rate")
    if text is None:
        return rate_hz
    m = _UPDATE_RATE.match(text)
    if not m or not float(m.group(1)) > 0:
        raise ImuFileError(f"{path}: '// Update Rate: {text}': expected a positive rate such "
                           f"as '// Update Rate: 100.0Hz'")
    file_rate = float(m.group(1))
    if rate_hz is not None and not math.isclose(rate_hz, file_rate, rel_tol=1e-9):
        raise ImuFileError(f"{path}: the header gives '// Update Rate: {text}' but rate_hz "
                           f"= {rate_hz} was passed; expected them to agree")
    return file_rate


def _is_empty(cell: str) -> bool:
    cell = cell.strip()
    return not cell or cell.lower() == "nan"


def _without_empty_rows(table: TextTable) -> tuple[TextTable, int]:
    keep = [r for r, row in enumerate(table.rows) if not all(_is_empty(c) for c in row)]
    if len(keep) == len(table.rows):
        return table, 0
    if not keep:
        raise ImuFileError(f"{table.path}: every data row is empty; expected samples")
    rows = [table.rows[r] for r in keep]
    return (TextTable(table.path, table.header, rows, table.lines[keep], table.preamble),
            len(table.rows) - len(keep))


# --------------------------------------------------------------------------- time


def _sample_time_fine_modulus(ticks: np.ndarray, product_code: str) -> int:
    if _DAY_WRAP_PRODUCT.match(product_code):
        return SAMPLE_TIME_FINE_DAY_TICKS
    steps_back = np.diff(ticks) < -SAMPLE_TIME_FINE_DAY_TICKS // 2
    if steps_back.any() and ticks.max() < SAMPLE_TIME_FINE_DAY_TICKS:
        return SAMPLE_TIME_FINE_DAY_TICKS
    return SAMPLE_TIME_FINE_MODULUS


def _times(table: TextTable, header: dict[str, str], rate_hz: float | None
           ) -> tuple[np.ndarray, float, float, int, str]:
    """(t_s, rate_hz, clock_wrap_s, dropped_samples, note) from the file's clocks."""
    path = table.path
    counter = None
    if table.has("PacketCounter"):
        raw_counter = integer_column(table.numbers(["PacketCounter"])[:, 0],
                                     PACKET_COUNTER_MODULUS, table.path, table.lines,
                                     "PacketCounter")
        counter = unwrap_counter(raw_counter, PACKET_COUNTER_MODULUS)
        check_increasing(counter.astype(float), f"{path}: column 'PacketCounter'", table.lines)
    dropped = counter_gaps(counter)[0] if counter is not None else 0

    stf_note = ""
    if table.has("SampleTimeFine"):
        i = table.column("SampleTimeFine")
        empty = [r for r, row in enumerate(table.rows) if i >= len(row) or _is_empty(row[i])]
        if not empty:
            raw = integer_column(table.numbers(["SampleTimeFine"])[:, 0], SAMPLE_TIME_FINE_MODULUS,
                                 table.path, table.lines, "SampleTimeFine")
            modulus = _sample_time_fine_modulus(raw, header.get("ProductCode", ""))
            t_s = unwrap_counter(raw, modulus) / SAMPLE_TIME_FINE_HZ
            check_increasing(t_s, f"{path}: column 'SampleTimeFine'", table.lines)
            if rate_hz is None:
                if len(t_s) < 2:
                    raise ImuFileError(f"{path}: one sample and no '// Update Rate: ...Hz' "
                                       f"line; expected the rate or two samples")
                rate_hz = sample_rate_hz(t_s)
            return (t_s, rate_hz, modulus / SAMPLE_TIME_FINE_HZ, dropped,
                    f"time from SampleTimeFine (10 kHz ticks, wrapping at {modulus})")
        if len(empty) < len(table.rows):
            stf_note = (f"; SampleTimeFine is empty on {len(empty)} rows (first on line "
                        f"{int(table.lines[empty[0]])}), so it is not used")

    if counter is None:
        raise ImuFileError(f"{path}: no 'PacketCounter' column and no filled "
                           f"'SampleTimeFine'; expected one of them for the time")
    if rate_hz is None:
        raise ImuFileError(f"{path}: expected '// Update Rate: ...Hz' in the header (or pass "
                           f"rate_hz): the time comes from PacketCounter, as SampleTimeFine "
                           f"is absent or empty")
    with np.errstate(over="ignore"):  # a tiny rate overflows to inf, refused by the caller
        t_s = counter / rate_hz
    return (t_s, rate_hz, PACKET_COUNTER_MODULUS / rate_hz, dropped,
            f"time from PacketCounter / {rate_hz:g} Hz{stf_note}")


# --------------------------------------------------------------------------- orientation


def _complete(table: TextTable, names: tuple[str, ...]) -> bool:
    """True if all of ``names`` are columns, False if none is; an error for some."""
    present = [n for n in names if table.has(n)]
    if present and len(present) < len(names):
        missing = [n for n in names if not table.has(n)]
        raise ImuFileError(f"{table.path}: columns {', '.join(present)} without "
                           f"{', '.join(missing)}; expected the whole group")
    return bool(present)


def _orientations(table: TextTable, R_zup_file: np.ndarray) -> tuple[np.ndarray, str]:
    """(quat_wxyz (N, 4) of R_zupworld_sensor, note) from the first complete group."""
    path, lines = table.path, table.lines
    if _complete(table, QUAT_COLUMNS):
        quat, fixed = unit_quaternions(table.numbers(QUAT_COLUMNS), path, lines,
                                       "Quat_q0..Quat_q3")
        note = "orientation from Quat_q0..Quat_q3" + (
            f"; renormalised {fixed} quaternions" if fixed else "")
    elif _complete(table, MAT_COLUMNS):
        values = table.numbers(MAT_COLUMNS)
        R = np.empty((len(values), 3, 3))
        for k, (r, c) in enumerate(MAT_ELEMENTS):
            R[:, r - 1, c - 1] = values[:, k]
        quat, fixed = matrices_to_quaternions(R, path, lines, "Mat[1][1]..Mat[3][3]")
        note = "orientation from Mat[r][c]" + (
            f"; projected {fixed} matrices onto SO(3)" if fixed else "")
    elif _complete(table, EULER_COLUMNS):
        quat = euler_deg_to_quaternions(table.numbers(EULER_COLUMNS))
        note = "orientation from Euler angles Roll, Pitch, Yaw (R = Rz Ry Rx, degrees)"
    else:
        raise ImuFileError(f"{path}: no orientation columns; expected Quat_q0..Quat_q3, "
                           f"Mat[1][1]..Mat[3][3] or Roll, Pitch, Yaw; the header has: "
                           f"{', '.join(table.header)}")
    if not np.array_equal(R_zup_file, np.eye(3)):
        quat = _rotate_world(quat, R_zup_file)
    return quat, note


def _rotate_world(quat_wxyz: np.ndarray, R_new_old: np.ndarray) -> np.ndarray:
    return matrix_to_quat_wxyz(R_new_old @ quat_wxyz_to_matrix(quat_wxyz))


def _accelerations(table: TextTable, world: str, R_zup_file: np.ndarray,
                   quat_wxyz: np.ndarray) -> tuple[np.ndarray | None, str]:
    if _complete(table, ACC_COLUMNS):
        return table.numbers(ACC_COLUMNS), ""
    for names in (_FREE_ACC_XYZ, _FREE_ACC_COLUMNS[world]):
        if _complete(table, names):
            free_world = table.numbers(names) @ R_zup_file.T
            acc = free_acc_world_to_specific_force(quat_wxyz, free_world)
            return acc, (f"acceleration from {', '.join(names)} (world frame, gravity "
                         f"removed) with g = {GRAVITY_M_S2} m/s² added back")
    return None, "no accelerometer columns (Acc_X..Acc_Z or FreeAcc_*): acc_m_s2 is None"
