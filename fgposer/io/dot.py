"""Movella (Xsens) DOT CSV exports: one file per sensor, from the Movella DOT app or SDK.

What such a file looks like (the app's real-time-streaming export, 2021)::

    sep=,
    DeviceTag:,LFemur
    FirmwareVersion:,2.0.0
    AppVersion:,2021.0
    SyncStatus:,Synced
    OutputRate:,60Hz
    FilterProfile:,General
    Measurement Mode:,Sensor fusion Mode - Extended(Quaternion)
    StartTime: ,2021-08-20_20:21:13_829 GMT+8
    © Xsens Technologies B. V. 2005-2021

    PacketCounter,SampleTimeFine,Quat_W,Quat_X,Quat_Y,Quat_Z,FreeAcc_X,FreeAcc_Y,FreeAcc_Z,Status
    1,3343444552,0.411830,-0.431467,-0.561427,-0.573619,0.016456,0.019243,-0.046306,0

Other versions vary: recordings exported from the sensor's memory have no OutputRate line and
columns such as ``Euler_X..Z, Acc_X..Z, Gyr_X..Z``; the SDK's logger pads the metadata lines
with commas and writes ``", "`` between cells and a trailing comma. So the header is the first
line with a ``SampleTimeFine`` cell; the lines before it are ``key: value`` / ``key:,value`` /
``key,value`` metadata, of which the device tag (else a MAC address) names the sensor (else the
file stem does) and the output rate gives rate_hz.

- **Time.** ``SampleTimeFine`` counts µs of the sensor's clock and wraps at 2**32 µs (~71.6
  min); it is unwrapped, not shifted. ``PacketCounter`` counts the dropped packets. The DOT
  manual has it wrap at 2**32, Xsens' MT packet counters wrap at 2**16; both read right: a step
  back by more than 2**15 is taken as a 16-bit wrap (a 32-bit counter never makes one) and a gap
  long enough to hide whole 16-bit wraps is measured on the clock. Without a counter, dropped
  packets are estimated from steps longer than 1.5 nominal periods. Real-time streams drop many
  packets over Bluetooth; gaps stay gaps.
- **Orientation.** ``Quat_W..Z`` is R_earth_sensor, the DOT's earth frame being ENU (x to
  magnetic east, z up; a heading reset in the app turns it about z); else
  ``Euler_X, Euler_Y, Euler_Z`` are roll, pitch, yaw in degrees with
  R = Rz(yaw) Ry(pitch) Rx(roll) (the user manual: "ZYX Euler sequence, earth fixed type, also
  known as Cardan or aerospace sequence").
- **Acceleration.** ``Acc_X..Z`` is the calibrated accelerometer in the sensor frame (the
  specific force, gravity included), used as it is when present. Else ``FreeAcc_X..Z``, the
  acceleration in the earth frame with the local gravity deducted, is turned back into the
  specific force with g = 9.81 m/s², the estimator's own: f = R^T (a_free + g e_z). Whatever g
  the DOT deducted, the estimator, which predicts f = R^T (a + g e_z) with this same g, then
  recovers exactly the DOT's a_free (and any error of R cancels, since the DOT formed a_free
  with the same R it outputs); f differs from the raw accelerometer only by
  (9.81 - g_DOT) along the sensor's up axis: a few cm/s² at most, as local gravity is
  9.78-9.83 m/s² (which value the DOT deducts is not documented).
- Recordings start with a packet whose ``Acc`` (and ``Gyr``) is exactly zero (no increment
  integrated yet); such leading rows are dropped, with a note.

Sources: the Xsens DOT user manual (XD0502P, revisions B-E, 2020-2021: data outputs, Euler
convention, SampleTimeFine wrap, output rates), the Movella DOT Android SDK example's
``XsensDotLogger`` (metadata lines and column sets per payload mode), and exported files in
github.com/Allwillcome/XsensDot2Mtw4OpenSense (app versions 2021.0, firmware 1.6.0 and 2.0.0).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from fgposer.constants import GRAVITY_M_S2
from fgposer.io.imu_files import (
    ImuFileError,
    SensorSamples,
    check_increasing,
    counter_gaps,
    euler_deg_to_quaternions,
    free_acc_world_to_specific_force,
    integer_column,
    read_text_table,
    time_gaps,
    unit_quaternions,
    unwrap_counter,
)

TIME_COLUMN = "SampleTimeFine"
COUNTER_COLUMN = "PacketCounter"
QUAT_COLUMNS = ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z")
EULER_COLUMNS = ("Euler_X", "Euler_Y", "Euler_Z")  # roll, pitch, yaw, degrees
ACC_COLUMNS = ("Acc_X", "Acc_Y", "Acc_Z")
FREE_ACC_COLUMNS = ("FreeAcc_X", "FreeAcc_Y", "FreeAcc_Z")
SAMPLE_TIME_FINE_MODULUS = 2**32  # µs
COUNTER_MODULUS = 2**16
CLOCK_WRAP_S = SAMPLE_TIME_FINE_MODULUS / 1e6
# The output rates the DOT offers (user manual, "Output rates"); a rate measured from the
# clock within RATE_SNAP of one of them is taken as that one (16667 µs steps are 60 Hz).
DOT_OUTPUT_RATES_HZ = (1.0, 4.0, 10.0, 12.0, 15.0, 20.0, 30.0, 60.0, 120.0)
RATE_SNAP = 0.01
RATE_DISAGREEMENT = 0.05  # a header rate this far from the clock's gets a note
MAX_RATE_HZ = 1e6  # SampleTimeFine counts µs: it cannot time samples any faster

# Normalised metadata keys (lower case, letters and digits only) -> what they give.
TAG_KEYS = ("devicetag", "tag")
ADDRESS_KEYS = ("macaddress", "mac", "address", "deviceaddress", "bluetoothaddress")
RATE_KEYS = ("outputrate", "updaterate", "samplerate")


def read_dot_metadata(preamble: tuple[str, ...]) -> dict[str, str]:
    """The ``key: value`` / ``key:,value`` / ``key,value`` lines before the header, keyed by
    the normalised key (``"Output rate:"`` -> ``"outputrate"``); lines without a value (the
    ``sep=,`` and copyright lines) are left out."""
    metadata = {}
    for line in preamble:
        key, colon, rest = line.partition(":")
        if not colon:
            key, _, rest = line.partition(",")
        value = next((cell.strip() for cell in rest.split(",") if cell.strip()), "")
        key = re.sub(r"[^a-z0-9]", "", key.lower())
        if key and value:
            metadata.setdefault(key, value)
    return metadata


def _first(metadata: dict[str, str], keys: tuple[str, ...]) -> str | None:
    return next((metadata[k] for k in keys if k in metadata), None)


def _header_rate_hz(metadata: dict[str, str], path: Path) -> float | None:
    text = _first(metadata, RATE_KEYS)
    if text is None:
        return None
    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*(?:hz)?\s*", text, re.IGNORECASE)
    if match is None or not 0 < float(match.group(1)) <= MAX_RATE_HZ:
        raise ImuFileError(f"{path}: metadata output rate: expected a rate such as '60Hz' "
                           f"(at most {MAX_RATE_HZ:g} Hz, the µs clock's), got {text!r}")
    return float(match.group(1))


def _snap_rate(rate_hz: float) -> float:
    nearest = min(DOT_OUTPUT_RATES_HZ, key=lambda r: abs(r - rate_hz))
    return nearest if abs(nearest - rate_hz) <= RATE_SNAP * nearest else rate_hz


def _clock_rate_hz(t_s: np.ndarray, counter: np.ndarray | None) -> float | None:
    """The rate from the median period, per counter step when there is a counter (so that
    dropped packets do not lengthen it), snapped to a DOT output rate; None for one sample."""
    steps = (np.ones(len(t_s) - 1) if counter is None
             else np.diff(unwrap_counter(counter, COUNTER_MODULUS)))
    good = steps > 0
    if not good.any():
        return None
    return _snap_rate(1.0 / float(np.median(np.diff(t_s)[good] / steps[good])))


def _unwrapped_counter(counter: np.ndarray, t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """The unwrapped counter, with the 16-bit wraps a long gap hides taken from the clock: a
    step whose length in periods differs from the counter's by more than half the modulus."""
    step = np.diff(unwrap_counter(counter, COUNTER_MODULUS))
    hidden = np.rint((np.rint(np.diff(t_s) * rate_hz) - step) / COUNTER_MODULUS)
    step = step + hidden.astype(np.int64) * COUNTER_MODULUS
    return np.concatenate([[0], np.cumsum(step)]) + counter[0]


def read_dot_csv(path: str | os.PathLike) -> SensorSamples:
    """One Movella DOT CSV export (module docstring) as one sensor's samples.

    Raises ImuFileError naming the file, the line and the column for: no ``SampleTimeFine``
    header, neither quaternion nor Euler columns (the header's columns are listed), a cell
    that is not a number, time not increasing, a quaternion off unit norm beyond tolerance.
    """
    path = Path(path)
    table = read_text_table(path, None, lambda cells: TIME_COLUMN in cells)
    metadata = read_dot_metadata(table.preamble)
    notes = []
    lines = table.lines

    if any(table.has(c) for c in QUAT_COLUMNS):
        quat_wxyz, renormalised = unit_quaternions(table.numbers(QUAT_COLUMNS), path, lines,
                                                   "Quat_W..Quat_Z")
        if renormalised:
            notes.append(f"renormalised {renormalised} quaternions")
    elif any(table.has(c) for c in EULER_COLUMNS):
        quat_wxyz = euler_deg_to_quaternions(table.numbers(EULER_COLUMNS))
        notes.append("orientation from Euler angles (roll, pitch, yaw; R = Rz Ry Rx)")
    else:
        raise ImuFileError(f"{path}: no orientation: expected columns "
                           f"{', '.join(QUAT_COLUMNS)} or {', '.join(EULER_COLUMNS)}; the "
                           f"header has: {', '.join(c for c in table.header if c)}")

    keep = np.ones(len(lines), dtype=bool)
    if any(table.has(c) for c in ACC_COLUMNS):
        acc = table.numbers(ACC_COLUMNS)
        zero = np.all(acc == 0.0, axis=1)
        leading = int(np.argmin(zero)) if not zero.all() else len(zero)
        if leading:
            keep[:leading] = False
            notes.append(f"dropped {leading} leading sample(s) whose Acc is exactly zero (the "
                         f"first packet of a recording carries no measurement)")
    elif any(table.has(c) for c in FREE_ACC_COLUMNS):
        acc = free_acc_world_to_specific_force(quat_wxyz, table.numbers(FREE_ACC_COLUMNS),
                                               GRAVITY_M_S2)
        notes.append(f"acceleration from FreeAcc (earth frame, gravity removed) turned back "
                     f"into the sensor-frame specific force with g = {GRAVITY_M_S2} m/s²")
    else:
        acc = None
        notes.append("no Acc or FreeAcc columns: no accelerometer data")
    if not keep.any():
        raise ImuFileError(f"{path}: every sample's Acc is exactly zero; expected measurements")

    lines = lines[keep]
    quat_wxyz = quat_wxyz[keep]
    acc = None if acc is None else acc[keep]
    raw_us = integer_column(table.numbers([TIME_COLUMN])[keep, 0], SAMPLE_TIME_FINE_MODULUS, path,
                       lines, TIME_COLUMN)
    t_s = unwrap_counter(raw_us, SAMPLE_TIME_FINE_MODULUS) / 1e6
    check_increasing(t_s, f"{path}: column {TIME_COLUMN!r}", lines)

    counter = None
    if table.has(COUNTER_COLUMN):
        counter = integer_column(table.numbers([COUNTER_COLUMN])[keep, 0], 2**32, path, lines,
                            COUNTER_COLUMN)
    rate_hz = _header_rate_hz(metadata, path)
    clock_rate_hz = _clock_rate_hz(t_s, counter)
    if rate_hz is None:
        rate_hz = clock_rate_hz
    elif clock_rate_hz and abs(clock_rate_hz - rate_hz) > RATE_DISAGREEMENT * rate_hz:
        notes.append(f"the header's output rate {rate_hz:g} Hz disagrees with the clock's "
                     f"{clock_rate_hz:.4g} Hz; kept the header's")
    if rate_hz is None:
        raise ImuFileError(f"{path}: cannot tell the sample rate: no output rate in the "
                           f"metadata and fewer than two samples")

    if counter is not None:
        dropped, gaps = counter_gaps(_unwrapped_counter(counter, t_s, rate_hz))
        how = "PacketCounter"
    else:
        dropped, gaps = time_gaps(t_s, 1.0 / rate_hz)
        how = "time gaps, no PacketCounter"
    if dropped:
        notes.append(f"{dropped} samples missing in {gaps} gaps ({how}); left as gaps")

    sensor_id = _first(metadata, TAG_KEYS) or _first(metadata, ADDRESS_KEYS) or path.stem
    return SensorSamples(sensor_id=sensor_id, path=path, t_s=t_s, quat_wxyz=quat_wxyz,
                         acc_m_s2=acc, rate_hz=rate_hz, dropped_samples=dropped,
                         clock_wrap_s=CLOCK_WRAP_S, notes=tuple(notes))


def read_dot_folder(folder: str | os.PathLike) -> dict[str, SensorSamples]:
    """Every ``*.csv`` in ``folder`` as a DOT export, keyed by sensor id; ImuFileError for no
    CSV file or two files with the same id (give each DOT its own tag in the app)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ImuFileError(f"{folder}: not a folder")
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise ImuFileError(f"{folder}: no *.csv files (one Movella DOT export per sensor "
                           f"expected)")
    sensors: dict[str, SensorSamples] = {}
    for file in files:
        samples = read_dot_csv(file)
        if samples.sensor_id in sensors:
            raise ImuFileError(f"{folder}: {sensors[samples.sensor_id].path.name} and "
                               f"{file.name} both have sensor id {samples.sensor_id!r}; "
                               f"expected one file per sensor (give each DOT its own tag)")
        sensors[samples.sensor_id] = samples
    return sensors
