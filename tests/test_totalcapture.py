"""The TotalCapture readers (fgposer.io.totalcapture) on small synthetic files written in the
published layout: a simulated take's 13 IMUs, the dataset's IMU calibration, two cameras and
the Vicon truth, then ``fgposer import --imu totalcapture:DIR``."""

import subprocess
import sys

import numpy as np
import pytest
from totalcapture_files import (
    TC_NAMES,
    write_calibration_cal,
    write_quaternion_table,
    write_sensors,
    write_vicon,
)

from fgposer.geometry import exp_so3, quat_wxyz_to_matrix
from fgposer.imu import load_sensor_layout
from fgposer.io.bvh import M_OURS_BVH
from fgposer.io.totalcapture import (
    VICON_JOINTS,
    TotalCaptureError,
    find_sequence,
    read_calibration_cal,
    read_imu_calibration,
    read_sensors,
    read_vicon,
)
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """A 7 s simulated walk written as a TotalCapture sequence folder S1/walking2/."""
    root = tmp_path_factory.mktemp("tc")
    folder = root / "S1" / "walking2"
    folder.mkdir(parents=True)
    walk = make_walk(WalkParams(duration_s=7.0))
    layout = load_sensor_layout("totalcapture13")
    sim = simulate(walk, layout, cameras_for_motion(walk, 2), load_noise_profile("realistic"), 4)
    imus = sim.recording.imus
    names = [TC_NAMES[sensor] for sensor in imus]
    streams = list(imus.values())
    F = min(len(s.t_s) for s in streams)
    write_sensors(folder / "Walking2_Xsens_AuxFields.sensors", names,
                  np.stack([s.quat_wxyz[:F] for s in streams]),
                  np.stack([s.acc_m_s2[:F] for s in streams]))
    rng = np.random.default_rng(0)
    R_ref = {n: exp_so3(rng.normal(0, 1, 3)) for n in names}
    R_bone = {n: exp_so3(rng.normal(0, 1, 3)) for n in names}
    write_quaternion_table(folder / "s1_walking2_calib_imu_ref.txt", R_ref)
    write_quaternion_table(folder / "s1_walking2_calib_imu_bone.txt", R_bone)
    cams = list(sim.recording.cameras.values())
    write_calibration_cal(root / "calibration.cal", cams)
    p = rng.normal(0, 1.0, (5, len(VICON_JOINTS), 3))  # metres, our world
    R = exp_so3(rng.normal(0, 1, (5, len(VICON_JOINTS), 3)))
    write_vicon(folder, VICON_JOINTS, p, M_OURS_BVH.T @ R)
    (folder / "TC_S1_walking2_cam1.mp4").write_bytes(b"")
    return {"root": root, "folder": folder, "names": names, "streams": streams, "F": F,
            "R_ref": R_ref, "R_bone": R_bone, "cams": cams, "p": p, "R": R}


def test_sensors_file_reads_back(take):
    sensors = read_sensors(take["folder"] / "Walking2_Xsens_AuxFields.sensors")
    assert list(sensors) == take["names"]
    for name, s in zip(take["names"], take["streams"], strict=True):
        got = sensors[name]
        assert got.rate_hz == 60.0 and len(got.t_s) == take["F"]
        np.testing.assert_allclose(got.quat_wxyz, s.quat_wxyz[:take["F"]], atol=1e-8)
        np.testing.assert_allclose(got.acc_m_s2, s.acc_m_s2[:take["F"]], atol=1e-8)
        np.testing.assert_allclose(got.t_s, np.arange(take["F"]) / 60.0)


def test_imu_calibration_composes_as_the_loaders_do(take):
    cal = read_imu_calibration(take["folder"] / "s1_walking2_calib_imu_ref.txt",
                               take["folder"] / "s1_walking2_calib_imu_bone.txt")
    name = take["names"][0]
    np.testing.assert_allclose(cal.R_vicon_imuworld[name], take["R_ref"][name], atol=1e-9)
    np.testing.assert_allclose(cal.R_bone_sensor[name], take["R_bone"][name], atol=1e-9)
    q = take["streams"][0].quat_wxyz[:3]
    expected = take["R_ref"][name] @ quat_wxyz_to_matrix(q) @ take["R_bone"][name].T
    np.testing.assert_allclose(cal.bone_in_vicon(name, q), expected, atol=1e-9)


def test_cameras_project_as_the_originals(take):
    cams = read_calibration_cal(take["root"] / "calibration.cal")
    assert list(cams) == ["cam1", "cam2"]
    points = np.random.default_rng(1).normal([0, 0, 1], 0.5, (50, 3))
    for ours, theirs in zip(take["cams"], cams.values(), strict=True):
        assert (theirs.width_px, theirs.height_px) == (ours.width_px, ours.height_px)
        np.testing.assert_allclose(theirs.project(points)[0], ours.project(points)[0],
                                   atol=1e-6)


def test_vicon_truth_in_our_world_and_metres(take):
    vicon = read_vicon(take["folder"] / "gt_skel_gbl_pos.txt",
                       take["folder"] / "gt_skel_gbl_ori.txt")
    assert vicon.joint_names == VICON_JOINTS
    np.testing.assert_allclose(vicon.p_world_m, take["p"], atol=1e-8)
    np.testing.assert_allclose(vicon.R_world_joint, take["R"], atol=1e-9)
    np.testing.assert_allclose(vicon.t_s, np.arange(5) / 60.0)


def test_find_sequence(take):
    files = find_sequence(take["folder"])
    assert files.sensors.name == "Walking2_Xsens_AuxFields.sensors"
    assert files.calib_ref.name.endswith("calib_imu_ref.txt")
    assert files.cameras == take["root"] / "calibration.cal"
    assert files.gt_pos.name == "gt_skel_gbl_pos.txt" and list(files.videos) == ["cam1"]


def test_malformed_files_name_the_line(tmp_path):
    bad = tmp_path / "x_Xsens.sensors"
    bad.write_text("2\t2\n1\nHead\t1 0 0 0 0 0 9.8\nPelvis\t1 0 0 0 0 0 9.8\n3\n")
    with pytest.raises(TotalCaptureError, match=r"x_Xsens.sensors:5: expected frame number 2"):
        read_sensors(bad)
    bad.write_text("1\t1\n1\nHead\t1 0 0 0 0 9.8\n")
    with pytest.raises(TotalCaptureError, match=r":3: expected 7 values"):
        read_sensors(bad)
    ref = tmp_path / "ref.txt"
    ref.write_text("2\nHead\t0 0 0 1\n")
    with pytest.raises(TotalCaptureError, match="line 1 says 2 sensors"):
        read_imu_calibration(ref, ref)
    (tmp_path / "empty").mkdir()
    with pytest.raises(TotalCaptureError, match="no \\*_Xsens_AuxFields.sensors"):
        find_sequence(tmp_path / "empty")


def test_import_a_totalcapture_sequence(take, tmp_path):
    done = subprocess.run([sys.executable, "-m", "fgposer", "import", "--imu",
                           f"totalcapture:{take['folder']}", "--height", "1.75", "-o",
                           str(tmp_path / "rec")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    from fgposer.recording import load_recording

    rec = load_recording(tmp_path / "rec")
    assert len(rec.imus) == 13
    assert {s.segment for s in rec.imus.values()} >= {"pelvis", "head", "l_ankle", "r_knee"}
    done = subprocess.run([sys.executable, "-m", "fgposer", "import", "--imu",
                           f"totalcapture:{tmp_path}", "--height", "1.75", "-o",
                           str(tmp_path / "rec2")], capture_output=True, text=True)
    assert done.returncode == 2 and "TotalCapture sequence folder" in done.stderr
