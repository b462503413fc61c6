"""The real Xsens MTw walk of the OpenSense example, imported and run IMU-only.

No truth here: the checks are what a gait lab would look at first. The estimator must not
restart, every pose must be finite, and over the OpenSense tutorial's window (7.25-15 s) each
knee must flex through 40-85 deg and each hip through 20-60 deg, as in normal gait (docs/
real-data.md shows the curves).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA

from fgposer.cli import main

OPENSENSE = SHARED_DATA / "opensense"
WINDOW_S = (7.25, 15.0)


# one worker runs this module (--dist loadgroup): its module fixture (the import and the
# imu-only run of the real take)
# is computed once, not once a worker
pytestmark = pytest.mark.xdist_group("test_real_opensense")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    if not (OPENSENSE / "IMUData").is_dir():
        pytest.skip(f"the OpenSense Xsens recording is not at {OPENSENSE} (../shared/data "
                    f"beside the repository); this test needs it")
    root = tmp_path_factory.mktemp("opensense")
    assert main(["import", "-o", str(root / "rec"), "--height", "1.75",
                 "--imu", f"xsens:{OPENSENSE / 'IMUData'}",
                 "--imu-mapping", str(OPENSENSE / "myIMUMappings.xml")]) == 0
    assert main(["run", str(root / "rec"), "--method", "imu-only", "--no-rrd",
                 "-o", str(root / "out")]) == 0
    return root


def test_import_finds_eight_sensors_on_their_segments(run_dir):
    from fgposer.recording import load_recording

    rec = load_recording(run_dir / "rec")
    assert rec.sensor_segments() == {
        "pelvis": "pelvis", "torso": "spine3", "l_thigh": "l_hip", "l_shank": "l_knee",
        "l_foot": "l_ankle", "r_thigh": "r_hip", "r_shank": "r_knee", "r_foot": "r_ankle"}
    assert all(imu.acc_m_s2 is not None for imu in rec.imus.values())


def test_calibration_finds_the_hold_and_the_walking_heading(run_dir):
    import json

    report = json.loads((run_dir / "out" / "calibration.json").read_text())
    report = report.get("report", report)
    hold = report["hold_window_s"]
    assert hold[0] < 1.0 and 4.0 < hold[1] < 5.5  # the subject stands still for ~5 s
    assert report["heading_source"] == "walking"
    # the pelvis sensor is strapped x up, z forward: its tilt is ~106 deg, and the walking
    # heading agrees with its +z axis (measured -114.5 deg in the Xsens world)
    assert report["reference_tilt_deg"] > 90
    assert report["heading_imuworld_deg"] == pytest.approx(-114.5, abs=10.0)


def test_imu_only_walk_is_stable_and_flexes_like_gait(run_dir):
    poses = np.load(run_dir / "out" / "poses.npz")
    flags = poses["flags"]
    restarted = (flags & 8) != 0
    assert restarted.mean() < 0.01
    for key in ("T_world_pelvis_online", "joint_angles_online", "joint_positions_world_online"):
        assert np.isfinite(poses[key]).all(), key
    t = poses["t_s"]
    names = list(poses["dof_names"])
    q = np.rad2deg(poses["joint_angles_online"])
    inside = (t >= WINDOW_S[0]) & (t <= WINDOW_S[1])
    for side in ("l", "r"):
        knee = np.ptp(q[inside, names.index(f"{side}_knee_flexion")])
        hip = np.ptp(q[inside, names.index(f"{side}_hip_flexion")])
        assert 40.0 <= knee <= 85.0, (side, knee)
        assert 20.0 <= hip <= 60.0, (side, hip)


def test_live_replay_gives_the_online_poses_of_run(run_dir):
    """Calibrated on the start as live is (the heading from the first steps, not from the
    whole walk), run and a replay give the same online poses on a real recording."""
    assert main(["live", "--replay", str(run_dir / "rec"), "--method", "imu-only",
                 "--no-rrd", "-o", str(run_dir / "live")]) == 0
    run = np.load(run_dir / "out" / "poses.npz")
    live = np.load(run_dir / "live" / "poses.npz")
    key = "joint_positions_world_online"
    assert run[key].shape == live[key].shape
    assert np.abs(run[key] - live[key]).max() < 1e-3
