"""OpenSim OpenSense files: the IMU mapping XML and ``*_orientations.sto`` tables.

The mapping (``myIMUMappings.xml``) is the settings object of OpenSim's Xsens reader::

    <OpenSimDocument Version="40000">
      <XsensDataReaderSettings>
        <trial_prefix>MT_012005D6_009-001</trial_prefix>
        <ExperimentalSensors>
          <ExperimentalSensor name="_00B42268">
            <name_in_model>torso_imu</name_in_model>
          </ExperimentalSensor> ...

OpenSim finds an Xsens sensor's file as ``trial_prefix + name + ".txt"``, which is why the
name carries a leading ``_``: :func:`read_imu_mappings` strips it, leaving the device id.
``APDMDataReaderSettings`` has the same ``ExperimentalSensors`` list and no trial prefix;
there the name is the sensor's label in the APDM CSV and is kept as written.

The orientation table is what OpenSim's IMUDataReader writes through its STOFileAdapter: a
header block (``DataRate=100.000000``, ``DataType=Quaternion``, ``version=3``,
``OpenSimVersion=4.2``) ended by ``endheader``, a tab-separated row ``time<TAB>pelvis_imu
<TAB>...``, then one row per sample whose sensor cells are ``w,x,y,z``.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.body.segments import JOINT_NAMES, SEGMENT_ALIASES, canonical_segment
from fgposer.errors import FgposerError
from fgposer.geometry import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from fgposer.io.imu_files import (
    MATRIX_ORTHONORMAL_TOLERANCE,
    ImuFileError,
    SensorSamples,
    TextTable,
    check_increasing,
    read_text_table,
    unit_quaternions,
)
from fgposer.timing import sample_rate_hz

_SETTINGS = ("XsensDataReaderSettings", "APDMDataReaderSettings")

# OpenSim body / frame names (gait2392, Rajagopal, full-body models) -> fgposer segments.
OPENSIM_SEGMENTS: dict[str, str] = {
    "pelvis": "pelvis",
    "torso": "torso",
    "head": "head",
    **{f"{opensim}_{side}": f"{side}_{ours}" for side in ("r", "l") for opensim, ours in (
        ("femur", "thigh"), ("tibia", "shank"), ("calcn", "foot"), ("talus", "foot"),
        ("toes", "toes"), ("humerus", "upper_arm"), ("radius", "forearm"),
        ("ulna", "forearm"), ("hand", "hand"),
    )},
}


@dataclass(frozen=True)
class ImuMappings:
    """Which sensor is which OpenSim frame, from an OpenSense mapping XML.

    Attributes:
        trial_prefix: the common start of the trial's Xsens file names, or None (APDM, or
            no ``<trial_prefix>``).
        sensors: sensor id (``00B42268``; an APDM label as written) -> the OpenSim frame
            name as written (``torso_imu``); see :func:`opensim_segment`.
    """

    trial_prefix: str | None
    sensors: dict[str, str]


def read_imu_mappings(path: str | os.PathLike) -> ImuMappings:
    """Read an OpenSense ``XsensDataReaderSettings`` or ``APDMDataReaderSettings`` XML.

    Raises ImuFileError naming the file and the element for malformed XML, a missing
    settings, ``ExperimentalSensors``, ``name`` or ``name_in_model``, an empty list, or a
    sensor or frame named twice.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise ImuFileError(f"{path}: file not found") from None
    except (ET.ParseError, OSError, LookupError, ValueError) as exc:
        # LookupError, ValueError: an encoding declared that Python or expat cannot read
        raise ImuFileError(f"{path}: not well-formed XML ({exc})") from None
    settings = root if root.tag in _SETTINGS else next(
        (child for child in root if child.tag in _SETTINGS), None)
    if settings is None:
        raise ImuFileError(f"{path}: no <{_SETTINGS[0]}> or <{_SETTINGS[1]}> element under "
                           f"<{root.tag}>; expected an OpenSense IMU mapping file")
    xsens = settings.tag == "XsensDataReaderSettings"
    trial_prefix = ((settings.findtext("trial_prefix") or "").strip() or None) if xsens else None

    listing = settings.find("ExperimentalSensors")
    if listing is None:
        raise ImuFileError(f"{path}: <{settings.tag}> has no <ExperimentalSensors>; expected "
                           f"the list of sensors")
    sensors: dict[str, str] = {}
    frames: dict[str, str] = {}
    for k, element in enumerate(listing.findall("ExperimentalSensor"), start=1):
        name = (element.get("name") or "").strip()
        if not name:
            raise ImuFileError(f"{path}: <ExperimentalSensor> number {k} has no name "
                               f"attribute; expected e.g. name=\"_00B42268\"")
        in_model = (element.findtext("name_in_model") or "").strip()
        if not in_model:
            raise ImuFileError(f"{path}: <ExperimentalSensor name=\"{name}\"> has no "
                               f"<name_in_model>; expected the model frame, e.g. torso_imu")
        sensor_id = name[1:] if xsens and name.startswith("_") else name
        if sensor_id in sensors:
            raise ImuFileError(f"{path}: sensor {name!r} is listed twice; expected each once")
        if in_model in frames:
            raise ImuFileError(f"{path}: <name_in_model>{in_model}</name_in_model> is given "
                               f"to both {frames[in_model]!r} and {name!r}; expected one "
                               f"sensor per frame")
        sensors[sensor_id] = in_model
        frames[in_model] = name
    if not sensors:
        raise ImuFileError(f"{path}: <ExperimentalSensors> lists no <ExperimentalSensor>; "
                           f"expected at least one")
    return ImuMappings(trial_prefix=trial_prefix, sensors=sensors)


def opensim_segment(name: str) -> str:
    """An OpenSim body or IMU frame name -> the fgposer segment it is on.

    A trailing ``_imu`` is dropped (``femur_r_imu`` -> ``femur_r`` -> ``r_thigh``); a name
    that already is an fgposer joint or segment name (``r_thigh``, ``spine3``) is returned
    as it is. The result passes :func:`~fgposer.body.segments.canonical_segment`. Raises
    ValueError naming an unknown name and listing the known ones.
    """
    base = name.removesuffix("_imu")
    if base in OPENSIM_SEGMENTS:
        return OPENSIM_SEGMENTS[base]
    if base in JOINT_NAMES or base in SEGMENT_ALIASES:
        return base
    raise FgposerError(f"unknown OpenSim body or frame {name!r}; expected one of "
                     f"{', '.join(OPENSIM_SEGMENTS)} (optionally with '_imu'), or an fgposer "
                     f"segment: {', '.join(JOINT_NAMES + tuple(SEGMENT_ALIASES))}")


def read_orientations_sto(path: str | os.PathLike, R_zup_file: np.ndarray | None = None
                          ) -> dict[str, SensorSamples]:
    """Read an OpenSense orientation table, one SensorSamples per sensor column.

    Which world the quaternions are in: OpenSim's IMUDataReader (XsensDataReader,
    APDMDataReader) writes the vendor's orientations as they are, so a table it wrote for
    Xsens is in the Xsens world, z up. OpenSense turns it into OpenSim's Y-up ground only
    later, by ``sensor_to_opensim_rotations`` in the IMU placer and IK tool; a table saved
    after that step (or by other tools) is Y-up. A .sto has no accelerometer, so the world's
    up axis cannot be checked from the data: pass ``R_zup_file`` (3, 3), the rotation from
    the file's world to a z-up one, which left-multiplies every orientation
    (R_zupworld_sensor = R_zup_file @ R_fileworld_sensor). For a table rotated with the
    OpenSense tutorial's ``sensor_to_opensim_rotations = (-pi/2, 0, 0)``, R_zup_file is
    +90° about x. Default None: the file's world is taken as it is.

    Args:
        path: the ``.sto`` file.
        R_zup_file: (3, 3) rotation matrix, or None.

    Returns:
        column name (``pelvis_imu``) -> SensorSamples with t_s (N,) s from the time column,
        quat_wxyz (N, 4), acc_m_s2 None, rate_hz from ``DataRate`` (else the median
        period), no counter (dropped_samples 0, clock_wrap_s None).

    Raises:
        ImuFileError naming the file and line (and column) for a missing ``endheader``, a
        DataType other than Quaternion, a cell that is not ``w,x,y,z``, a quaternion far
        from unit norm, or time that does not increase; ValueError for a bad R_zup_file.
    """
    path = Path(path)
    R_zup = _check_rotation(R_zup_file)
    table = read_text_table(path, "\t", lambda cells: cells[0] == "time")
    keys = _header_keys(path, table.preamble)
    data_type = keys.get("DataType")
    if data_type is not None and data_type != "Quaternion":
        raise ImuFileError(f"{path}: DataType={data_type}; expected DataType=Quaternion (an "
                           f"orientation table such as *_orientations.sto)")
    names = table.header[1:]
    if not names or any(not n for n in names):
        raise ImuFileError(f"{path}: line {len(table.preamble) + 1}: expected 'time' then "
                           f"one named column per sensor, got {list(table.header)}")
    if len(set(names)) < len(names):
        raise ImuFileError(f"{path}: a sensor column is named twice in {list(names)}")

    t_s = table.numbers(["time"])[:, 0]
    check_increasing(t_s, f"{path}: column 'time'", table.lines)
    rate_hz = _data_rate(path, keys, t_s)
    quats = _quaternion_cells(table, names)

    sensors = {}
    for c, name in enumerate(names):
        quat, fixed = unit_quaternions(quats[:, c], path, table.lines, f"column {name!r}")
        notes = ["no accelerometer in a .sto: acc_m_s2 is None"]
        if fixed:
            notes.append(f"renormalised {fixed} quaternions")
        if R_zup is not None:
            quat = matrix_to_quat_wxyz(R_zup @ quat_wxyz_to_matrix(quat))
            notes.append("orientations left-multiplied by R_zup_file")
        sensors[name] = SensorSamples(sensor_id=name, path=path, t_s=t_s, quat_wxyz=quat,
                                      acc_m_s2=None, rate_hz=rate_hz, notes=tuple(notes))
    return sensors


# --------------------------------------------------------------------------- helpers


def _check_rotation(R: np.ndarray | None) -> np.ndarray | None:
    if R is None:
        return None
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise FgposerError(f"R_zup_file: expected a finite (3, 3) rotation matrix, got shape "
                         f"{R.shape}")
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > MATRIX_ORTHONORMAL_TOLERANCE or np.linalg.det(R) <= 0:
        raise FgposerError(f"R_zup_file: expected a rotation matrix, got |R^T R - I| = "
                         f"{err:.3g} and det = {np.linalg.det(R):.4f}")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def _header_keys(path: Path, preamble: tuple[str, ...]) -> dict[str, str]:
    stripped = [line.strip() for line in preamble]
    if "endheader" not in stripped:
        raise ImuFileError(f"{path}: no 'endheader' line before the 'time' column row; "
                           f"expected an OpenSim .sto header block")
    keys = {}
    for line in stripped[:stripped.index("endheader")]:
        key, sep, value = line.partition("=")
        if sep:
            keys[key.strip()] = value.strip()
    return keys


def _data_rate(path: Path, keys: dict[str, str], t_s: np.ndarray) -> float:
    text = keys.get("DataRate")
    if text is not None:
        try:
            rate = float(text)
        except ValueError:
            rate = math.nan
        if not (math.isfinite(rate) and rate > 0):
            raise ImuFileError(f"{path}: DataRate={text}; expected a positive rate in Hz")
        return rate
    if len(t_s) < 2:
        raise ImuFileError(f"{path}: one row and no DataRate; expected DataRate=... or two "
                           f"rows")
    return sample_rate_hz(t_s)


def _quaternion_cells(table: TextTable, names: tuple[str, ...]) -> np.ndarray:
    """(R, S, 4) quaternions from the ``w,x,y,z`` cells; errors name the line and column."""
    out = np.empty((len(table.rows), len(names), 4))
    for r, row in enumerate(table.rows):
        if len(row) != len(names) + 1:
            raise ImuFileError(f"{table.path}: line {int(table.lines[r])}: {len(row)} cells; "
                               f"expected {len(names) + 1} (time and {len(names)} sensors)")
        for c, name in enumerate(names):
            cell = row[c + 1].strip()
            parts = cell.split(",")
            try:
                if len(parts) != 4:
                    raise ValueError
                out[r, c] = [float(p) for p in parts]
            except ValueError:
                raise ImuFileError(f"{table.path}: line {int(table.lines[r])}, column "
                                   f"{name!r}: expected a quaternion 'w,x,y,z', got "
                                   f"{cell!r}") from None
    return out


# fgposer segment -> the OpenSim body of the Rajagopal / gait2392 models it is (the first
# of OPENSIM_SEGMENTS' names for it: radius for the forearm, calcn for the foot)
OPENSIM_BODIES: dict[str, str] = {}
for _opensim, _ours in OPENSIM_SEGMENTS.items():
    OPENSIM_BODIES.setdefault(canonical_segment(_ours), _opensim)


def write_orientations_sto(path: str | os.PathLike, t_s: np.ndarray,
                           quat_wxyz: dict[str, np.ndarray], rate_hz: float | None = None,
                           opensim_version: str = "4.2") -> None:
    """Write an OpenSense orientation table, the file :func:`read_orientations_sto` reads.

    ``quat_wxyz``: column name (``pelvis_imu``) -> (F, 4) unit quaternions w, x, y, z, at the
    times ``t_s`` (F,) s. The header is what OpenSim's STOFileAdapter writes (``DataRate``,
    ``DataType=Quaternion``, ``version=3``, ``OpenSimVersion``, ``endheader``), the cells
    ``w,x,y,z``. Written whole or not at all; FgposerError for non-finite or non-unit
    quaternions, a shape that is not (F, 4) or times that do not increase.
    """
    from fgposer.io.atomic import write_text_atomic

    t_s = np.asarray(t_s, dtype=float)
    if t_s.ndim != 1 or not len(t_s) or not np.isfinite(t_s).all() or np.any(np.diff(t_s) <= 0):
        raise FgposerError("write_orientations_sto: expected increasing finite times (F,)")
    columns = {}
    for name, q in quat_wxyz.items():
        q = np.asarray(q, dtype=float)
        if q.shape != (len(t_s), 4) or not np.isfinite(q).all() or np.any(
                np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-6):
            raise FgposerError(f"write_orientations_sto: column {name!r}: expected "
                               f"({len(t_s)}, 4) finite unit quaternions, got {q.shape}")
        if not name or any(c in name for c in "\t,"):
            raise FgposerError(f"write_orientations_sto: bad column name {name!r}")
        columns[name] = q
    rate = rate_hz if rate_hz is not None else sample_rate_hz(t_s, fallback=1.0)
    lines = [f"DataRate={rate:.6f}", "DataType=Quaternion", "version=3",
             f"OpenSimVersion={opensim_version}", "endheader",
             "\t".join(["time", *columns])]
    for f in range(len(t_s)):
        cells = [f"{t_s[f]:.6f}"] + [",".join(f"{x:.9f}" for x in q[f]) for q in columns.values()]
        lines.append("\t".join(cells))
    write_text_atomic(path, "\n".join(lines) + "\n")
