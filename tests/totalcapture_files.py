"""Writers of small TotalCapture files in the published layout (fgposer.io.totalcapture's
docstring), for the reader's and the benchmark's tests. Inputs are in our Z-up world, metres."""

from pathlib import Path

import numpy as np

from fgposer.geometry import matrix_to_quat_wxyz
from fgposer.io.bvh import M_OURS_BVH
from fgposer.io.totalcapture import INCH_M

# the simulator's totalcapture13 sensor names -> TotalCapture's
TC_NAMES = {"head": "Head", "sternum": "Sternum", "pelvis": "Pelvis",
            "l_upper_arm": "L_UpArm", "r_upper_arm": "R_UpArm", "l_forearm": "L_LowArm",
            "r_forearm": "R_LowArm", "l_thigh": "L_UpLeg", "r_thigh": "R_UpLeg",
            "l_shank": "L_LowLeg", "r_shank": "R_LowLeg", "l_foot": "L_Foot", "r_foot": "R_Foot"}


def xyzw(R: np.ndarray) -> np.ndarray:
    q = matrix_to_quat_wxyz(R)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def write_sensors(path: Path, names: list[str], quat_wxyz: np.ndarray, acc: np.ndarray) -> None:
    """A ``*_Xsens_AuxFields.sensors`` file: quat_wxyz (S, F, 4), acc (S, F, 3) m/s²."""
    S, F = quat_wxyz.shape[:2]
    lines = [f"{S}\t{F}"]
    for f in range(F):
        lines.append(str(f + 1))
        for s, name in enumerate(names):
            values = [*quat_wxyz[s, f], *acc[s, f], 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
            lines.append(name + "\t" + "\t".join(f"{v:.9f}" for v in values))
    path.write_text("\n".join(lines) + "\n")


def write_quaternion_table(path: Path, table: dict[str, np.ndarray]) -> None:
    """A ``calib_imu_ref`` / ``calib_imu_bone`` file: name -> (3, 3) rotation."""
    text = [str(len(table))] + [f"{n}\t" + " ".join(f"{v:.12f}" for v in xyzw(R))
                                for n, R in table.items()]
    path.write_text("\n".join(text) + "\n")


def write_calibration_cal(path: Path, cameras) -> None:
    """``calibration.cal`` of fgposer Cameras (p_cam = R_vicon p_vicon + t)."""
    cal = [f"{len(cameras)} 1"]
    for c in cameras:
        R_vicon = c.R_cam_world @ M_OURS_BVH
        cal += [f"0 {c.height_px - 1} 0 {c.width_px - 1}",
                f"{c.K[0, 0]} {c.K[1, 1]} {c.K[0, 2]} {c.K[1, 2]}", f"{c.dist[0]}",
                *(" ".join(f"{v:.15f}" for v in row) for row in R_vicon),
                " ".join(f"{v:.15f}" for v in c.t_cam_world)]
    path.write_text("\n".join(cal) + "\n")


def write_vicon(folder: Path, names, p_world_m: np.ndarray, R_world_vicon: np.ndarray) -> None:
    """``gt_skel_gbl_pos.txt`` and ``gt_skel_gbl_ori.txt``: p (F, J, 3) m in our world,
    written in inches in Vicon's Y-up world; R (F, J, 3, 3) the bone orientations already in
    Vicon's world (R_vicon_bone)."""
    pos, ori = ["\t".join(names)], ["\t".join(names)]
    p_vicon = p_world_m @ M_OURS_BVH / INCH_M  # M^T p, row vectors
    q = xyzw(R_world_vicon)
    for f in range(len(p_world_m)):
        pos.append("".join(" ".join(f"{v:.10f}" for v in p_vicon[f, j]) + "\t"
                           for j in range(len(names))))
        ori.append("".join(" ".join(f"{v:.12f}" for v in q[f, j]) + "\t"
                           for j in range(len(names))))
    (folder / "gt_skel_gbl_pos.txt").write_text("\n".join(pos) + "\n")
    (folder / "gt_skel_gbl_ori.txt").write_text("\n".join(ori) + "\n")
