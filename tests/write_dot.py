"""Test-only writers of the IMU files fgposer reads: Movella DOT CSV exports and generic IMU CSVs
with their column-mapping TOML.

numpy and the standard library only, with their own rotation code, so that a round trip through
a writer and a reader checks the reader against an independent implementation. Every writer
takes the sensor-frame specific force ``acc_m_s2`` (N, 3) m/s² (gravity included: +g up at
rest) and R_world_sensor as ``quat_wxyz`` (N, 4), and writes what the file would hold.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

GRAVITY_M_S2 = 9.81
STANDARD_GRAVITY_M_S2 = 9.80665
TIME_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


def rotation_matrices(quat_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (w, x, y, z), any norm -> (N, 3, 3) rotation matrices."""
    q = np.asarray(quat_wxyz, dtype=float)
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([
        np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], 1),
        np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], 1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], 1),
    ], 1)


def roll_pitch_yaw_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions of R = Rz(yaw) Ry(pitch) Rx(roll) -> (N, 3) roll, pitch, yaw in deg."""
    R = rotation_matrices(quat_wxyz)
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.rad2deg(np.stack([roll, pitch, yaw], 1))


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _cells(values: np.ndarray, decimals: int) -> list[str]:
    return [f"{v:.{decimals}f}" for v in values]


# --------------------------------------------------------------------------- Movella DOT


def write_dot_csv(path, t_s, quat_wxyz, acc_m_s2, *, device_tag: str | None = "DOT_Pelvis",
                  mac_address: str | None = None, first_time_us: int = 3_343_444_552,
                  first_counter: int = 1, rate_hz: float = 60.0, packet_counter: bool = True,
                  euler: bool = False, acc_kind: str | None = "free",
                  dot_gravity_m_s2: float = GRAVITY_M_S2, style: str = "app",
                  output_rate: bool = True, decimals: int = 6) -> Path:
    """Write a DOT export of samples at ``t_s`` (N,) s.

    SampleTimeFine = first_time_us + µs since t_s[0], modulo 2**32; PacketCounter =
    first_counter + periods since t_s[0] at ``rate_hz``, modulo 2**16 (so gaps in t_s are
    dropped packets). Orientation as Quat_W..Z, or Euler_X..Z (roll, pitch, yaw in degrees)
    when ``euler``. ``acc_kind``: "free" writes FreeAcc = R f - (0, 0, dot_gravity_m_s2) (earth
    frame, gravity removed), "sensor" writes Acc = f, "both" both, None neither.
    ``style``: "app" (``Key:,value`` lines after ``sep=,``, as the Movella DOT app writes),
    "sdk" (the SDK logger: metadata padded with commas, ``", "`` between cells, a trailing
    comma), "plain" (``Key: value`` lines), "none" (the header only).
    """
    path = Path(path)
    t_s = np.asarray(t_s, dtype=float)
    quat_wxyz = np.asarray(quat_wxyz, dtype=float)
    since_s = t_s - t_s[0]
    time_us = (first_time_us + np.rint(since_s * 1e6).astype(np.int64)) % 2**32
    counter = (first_counter + np.rint(since_s * rate_hz).astype(np.int64)) % 2**16

    header, columns = [], []
    if packet_counter:
        header.append("PacketCounter")
        columns.append([str(c) for c in counter])
    header.append("SampleTimeFine")
    columns.append([str(t) for t in time_us])
    if euler:
        header += ["Euler_X", "Euler_Y", "Euler_Z"]
        columns += [_cells(c, decimals) for c in roll_pitch_yaw_deg(quat_wxyz).T]
    else:
        header += ["Quat_W", "Quat_X", "Quat_Y", "Quat_Z"]
        columns += [_cells(c, decimals) for c in quat_wxyz.T]
    if acc_kind in ("free", "both"):
        free = np.einsum("nij,nj->ni", rotation_matrices(quat_wxyz), acc_m_s2)
        free[:, 2] -= dot_gravity_m_s2
        header += ["FreeAcc_X", "FreeAcc_Y", "FreeAcc_Z"]
        columns += [_cells(c, decimals) for c in free.T]
    if acc_kind in ("sensor", "both"):
        header += ["Acc_X", "Acc_Y", "Acc_Z"]
        columns += [_cells(c, decimals) for c in np.asarray(acc_m_s2, dtype=float).T]
    header.append("Status")
    columns.append(["0"] * len(t_s))

    metadata = []
    if device_tag is not None:
        metadata.append(("DeviceTag", device_tag))
    if mac_address is not None:
        metadata.append(("MAC Address", mac_address))
    metadata += [("FirmwareVersion", "2.0.0"), ("AppVersion", "2021.0"),
                 ("SyncStatus", "Synced")]
    if output_rate:
        metadata.append(("OutputRate", f"{rate_hz:g}Hz"))
    metadata += [("FilterProfile", "General"),
                 ("Measurement Mode", "Sensor fusion Mode - Extended(Quaternion)"),
                 ("StartTime", "2021-08-20_20:21:13_829 GMT+8")]
    rows = list(zip(*columns, strict=True))
    if style == "app":
        lines = ["sep=,", *(f"{k}:,{v}" for k, v in metadata),
                 "© Movella Technologies B. V. 2005-2024", "", ",".join(header),
                 *(",".join(r) for r in rows)]
    elif style == "sdk":
        pad = "," * 17
        lines = ["sep=,", *(f"{k}:,{v}{pad}" for k, v in metadata),
                 f"Movella Technologies B. V. 2005-2024,,{pad}", "", ",".join(header) + ",",
                 *(", ".join(r) + ", " for r in rows)]
    elif style == "plain":
        plain = {"FirmwareVersion": "Firmware Version", "FilterProfile": "Filter profile",
                 "OutputRate": "Output rate"}
        lines = [*(f"{plain.get(k, k)}: {v}" for k, v in metadata), ",".join(header),
                 *(",".join(r) for r in rows)]
    elif style == "none":
        lines = [",".join(header), *(",".join(r) for r in rows)]
    else:
        raise ValueError(f"style: expected 'app', 'sdk', 'plain' or 'none', got {style!r}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------- generic CSV


def file_acceleration(quat_wxyz: np.ndarray, acc_m_s2: np.ndarray, frame: str,
                      gravity: str) -> np.ndarray:
    """The sensor-frame specific force f (N, 3) as a file in ``frame`` ("sensor", "world")
    with gravity "included" or "removed" holds it, m/s²."""
    R = rotation_matrices(quat_wxyz)
    f = np.asarray(acc_m_s2, dtype=float)
    a = f if frame == "sensor" else np.einsum("nij,nj->ni", R, f)
    if gravity == "removed":
        up = R[:, 2, :] if frame == "sensor" else np.array([0.0, 0.0, 1.0])
        a = a - GRAVITY_M_S2 * up
    return a


def write_imu_csv(path, t_s, quat_wxyz, acc_m_s2, *, time_column: str = "timestamp",
                  time_unit: str = "s", time_wraps_at: int | None = None,
                  quat_columns=("qw", "qx", "qy", "qz"), order: str = "wxyz",
                  maps: str = "sensor_to_world", acc_columns=("ax", "ay", "az"),
                  acc_unit: str = "m/s^2", acc_frame: str = "sensor", gravity: str = "included",
                  delimiter: str | None = ",", preamble=(), id_regex: str | None = None,
                  decimals: int = 7) -> Path:
    """Write a generic IMU CSV: ``preamble`` lines, a header, one row per sample.

    The time column holds t_s in ``time_unit`` (integers, modulo ``time_wraps_at`` when set);
    ``quat_columns`` hold the quaternion's components in ``order`` ("wxyz" or "xyzw"), of
    R_world_sensor or, with ``maps="world_to_sensor"``, of its inverse; ``acc_columns`` (None:
    no acceleration) hold the acceleration in ``acc_frame`` with ``gravity`` "included" or
    "removed", in ``acc_unit`` ("m/s^2" or "g"). A column ``temp_c`` the reader must ignore
    comes between them. ``id_regex`` is not used here (it is for :func:`write_csv_columns`).
    """
    path = Path(path)
    t_s = np.asarray(t_s, dtype=float)
    q = np.asarray(quat_wxyz, dtype=float)
    value = t_s / TIME_UNITS_S[time_unit]
    if time_wraps_at is not None:
        time_cells = [str(v) for v in np.rint(value).astype(np.int64) % time_wraps_at]
    elif time_unit in ("us", "ns"):
        time_cells = [str(v) for v in np.rint(value).astype(np.int64)]
    else:
        time_cells = _cells(value, 9 if time_unit == "s" else 6)
    if maps == "world_to_sensor":
        q = q * [1.0, -1.0, -1.0, -1.0]
    components = q if order == "wxyz" else q[:, [1, 2, 3, 0]]
    header = [time_column, *quat_columns, "temp_c"]
    columns = [time_cells, *(_cells(c, decimals) for c in components.T),
               ["21.5"] * len(t_s)]
    if acc_columns is not None:
        a = file_acceleration(quat_wxyz, acc_m_s2, acc_frame, gravity)
        if acc_unit == "g":
            a = a / STANDARD_GRAVITY_M_S2
        header += list(acc_columns)
        columns += [_cells(c, decimals) for c in a.T]
    sep = delimiter or ","
    lines = [*preamble, sep.join(header), *(sep.join(r) for r in zip(*columns, strict=True))]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_csv_columns(path, *, time_column: str = "timestamp", time_unit: str = "s",
                      time_wraps_at: int | None = None, quat_columns=("qw", "qx", "qy", "qz"),
                      order: str = "wxyz", maps: str = "sensor_to_world",
                      acc_columns=("ax", "ay", "az"), acc_unit: str = "m/s^2",
                      acc_frame: str = "sensor", gravity: str = "included",
                      delimiter: str | None = None, id_regex: str | None = None,
                      **_csv_only) -> Path:
    """Write the column-mapping TOML describing what :func:`write_imu_csv` writes with the
    same keyword arguments (``delimiter`` None: left for the reader to detect; keywords that
    only concern the CSV, such as ``preamble``, are ignored)."""
    path = Path(path)

    def s(value) -> str:
        return json.dumps(value)  # a JSON string is a TOML basic string

    lines = [] if delimiter is None else [f"delimiter = {s(delimiter)}"]
    lines += ["[time]", f"column = {s(time_column)}", f"unit = {s(time_unit)}"]
    if time_wraps_at is not None:
        lines.append(f"wraps_at = {time_wraps_at}")
    lines += ["[orientation]", f"columns = {s(list(quat_columns))}", f"order = {s(order)}",
              f"maps = {s(maps)}"]
    if acc_columns is not None:
        lines += ["[acceleration]", f"columns = {s(list(acc_columns))}",
                  f"unit = {s(acc_unit)}", f"frame = {s(acc_frame)}",
                  f"gravity = {s(gravity)}"]
    if id_regex is not None:
        lines += ["[sensor]", f"id_regex = {s(id_regex)}"]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
