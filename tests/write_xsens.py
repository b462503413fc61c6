"""Test-only writers of Xsens MT Manager ``.txt`` exports, OpenSense mapping XML and
orientation ``.sto`` tables, laid out as the real files are.

numpy and the standard library only, with their own rotation formulas, so that the readers
are checked against code that shares nothing with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

XSENS_PREAMBLE = (
    "// Start Time: Unknown",
    "// Update Rate: {rate:.1f}Hz",
    "// Filter Profile: human (46.1)",
    "// Option Flags: AHS Disabled ICC Disabled ",
    "// Firmware Version: 4.0.2",
)
TIME_COLUMNS = ("PacketCounter", "SampleTimeFine", "Year", "Month", "Day", "Second",
                "UTC_Nano", "UTC_Year", "UTC_Month", "UTC_Day", "UTC_Hour", "UTC_Minute",
                "UTC_Second", "UTC_Valid")
MAT_ORDER = tuple((r, c) for c in (1, 2, 3) for r in (1, 2, 3))  # as MT Manager lists them
G_M_S2 = 9.81


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices."""
    q = np.asarray(q_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], 1),
        np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], 1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], 1),
    ], 1)


def matrix_to_roll_pitch_yaw_deg(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll) -> (N, 3) (roll, pitch, yaw) in degrees."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.degrees(np.stack([roll, pitch, yaw], 1))


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4) uniformly random unit quaternions, w first."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def write_xsens_txt(path: str | Path, t_s: np.ndarray, quat_wxyz: np.ndarray,
                    acc_m_s2: np.ndarray | None, rate_hz: float, first_packet: int = 0, *,
                    orientation: str = "matrix", drop: Sequence[int] = (),
                    sample_time_fine_start: int | None = None, free_acc: bool = False,
                    update_rate_header: bool = True) -> Path:
    """Write one sensor's MT Manager export, as the OpenSense example files look.

    Args:
        t_s: (N,) s, on the rate_hz grid: sample k gets PacketCounter
            (first_packet + round((t_s[k] - t_s[0]) * rate_hz)) mod 2**16, zero-padded.
        quat_wxyz: (N, 4) R_world_sensor, w first.
        acc_m_s2: (N, 3) specific force in the sensor frame, or None for no Acc columns.
        orientation: "matrix" (Mat[r][c], column by column), "quat" (Quat_q0..q3) or
            "euler" (Roll, Pitch, Yaw in degrees, R = Rz Ry Rx).
        drop: indices of samples not written (lost packets: the counter skips them).
        sample_time_fine_start: when given, SampleTimeFine is filled with
            (start + round((t_s - t_s[0]) * 1e4)) mod 2**32; else left empty.
        free_acc: write FreeAcc_E/N/U (world frame, gravity removed) instead of Acc_*.
        update_rate_header: False leaves out the '// Update Rate:' line.
    """
    path = Path(path)
    t = np.asarray(t_s, dtype=float)
    steps = (t - t[0]) * rate_hz
    if not np.allclose(steps, np.round(steps), atol=1e-6):
        raise ValueError("t_s: expected samples on the rate_hz grid")
    packets = (first_packet + np.round(steps).astype(np.int64)) % 2**16
    stf = None
    if sample_time_fine_start is not None:
        stf = (sample_time_fine_start + np.round((t - t[0]) * 1e4).astype(np.int64)) % 2**32
    R = quat_to_matrix(quat_wxyz)

    if orientation == "matrix":
        ori_names = [f"Mat[{r}][{c}]" for r, c in MAT_ORDER]
        ori = np.stack([R[:, r - 1, c - 1] for r, c in MAT_ORDER], 1)
    elif orientation == "quat":
        ori_names = ["Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3"]
        ori = np.asarray(quat_wxyz, dtype=float)
    elif orientation == "euler":
        ori_names = ["Roll", "Pitch", "Yaw"]
        ori = matrix_to_roll_pitch_yaw_deg(R)
    else:
        raise ValueError(f"orientation: expected 'matrix', 'quat' or 'euler', got "
                         f"{orientation!r}")
    acc_names: list[str] = []
    acc = np.zeros((len(t), 0))
    if acc_m_s2 is not None:
        acc = np.asarray(acc_m_s2, dtype=float)
        acc_names = ["Acc_X", "Acc_Y", "Acc_Z"]
        if free_acc:  # a_world = R f - g_up
            acc = np.einsum("nij,nj->ni", R, acc) - [0.0, 0.0, G_M_S2]
            acc_names = ["FreeAcc_E", "FreeAcc_N", "FreeAcc_U"]

    preamble = [line.format(rate=rate_hz) for line in XSENS_PREAMBLE
                if update_rate_header or "Update Rate" not in line]
    lines = preamble + ["\t".join([*TIME_COLUMNS, *acc_names, *ori_names])]
    dropped = set(drop)
    for k in range(len(t)):
        if k in dropped:
            continue
        cells = [f"{packets[k]:05d}", "" if stf is None else str(stf[k])]
        cells += [""] * (len(TIME_COLUMNS) - 2)
        cells += [f"{v:.6f}" for v in acc[k]] + [f"{v:.6f}" for v in ori[k]]
        lines.append("\t".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_imu_mappings_xml(path: str | Path, trial_prefix: str | None,
                           sensors: dict[str, str],
                           settings: str = "XsensDataReaderSettings") -> Path:
    """Write an OpenSense mapping: {sensor id: name_in_model}. For Xsens settings the name
    gets OpenSim's leading '_'; APDM names are written as given."""
    path = Path(path)
    prefix = "_" if settings == "XsensDataReaderSettings" else ""
    out = ['<?xml version="1.0" encoding="UTF-8" ?>', '<OpenSimDocument Version="40000">',
           f"\t<{settings}>"]
    if trial_prefix is not None:
        out.append("\t\t<!--Name of trial (Common prefix of txt files representing trial).-->")
        out.append(f"\t\t<trial_prefix>{escape(trial_prefix)}</trial_prefix>")
    out.append("\t\t<ExperimentalSensors>")
    for sensor_id, name_in_model in sensors.items():
        out += [f"\t\t\t<ExperimentalSensor name={quoteattr(prefix + sensor_id)}>",
                f"\t\t\t\t<name_in_model>{escape(name_in_model)}</name_in_model>",
                "\t\t\t</ExperimentalSensor>"]
    out += ["\t\t</ExperimentalSensors>", f"\t</{settings}>", "</OpenSimDocument>"]
    path.write_text("\n".join(out) + "\n")
    return path


def write_orientations_sto(path: str | Path, t_s: np.ndarray,
                           columns: dict[str, np.ndarray], data_rate_hz: float | None = 100.0,
                           data_type: str = "Quaternion") -> Path:
    """Write an OpenSense orientation table: {column: (N, 4) quat_wxyz}, as OpenSim's
    STOFileAdapter does (``DataRate=``, ``DataType=``, ``endheader``, ``w,x,y,z`` cells)."""
    path = Path(path)
    out = [] if data_rate_hz is None else [f"DataRate={data_rate_hz:.6f}"]
    out += [f"DataType={data_type}", "version=3", "OpenSimVersion=4.2", "endheader",
            "\t".join(["time", *columns])]
    quats = [np.asarray(q, dtype=float) for q in columns.values()]
    for k, t in enumerate(np.asarray(t_s, dtype=float)):
        cells = [repr(float(t))] + [",".join(repr(float(v)) for v in q[k]) for q in quats]
        out.append("\t".join(cells))
    path.write_text("\n".join(out) + "\n")
    return path


def same_up_to_sign(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """Largest |q_a - s q_b| over rows, s = ±1 chosen per row."""
    q_a, q_b = np.asarray(q_a), np.asarray(q_b)
    return float(np.minimum(np.abs(q_a - q_b).max(1), np.abs(q_a + q_b).max(1)).max())

