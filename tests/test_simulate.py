"""End to end: simulate -> save -> load, deterministic, physically consistent, summarised."""

import numpy as np
import pytest

from fgposer.body import forward_kinematics
from fgposer.constants import GRAVITY_WORLD_M_S2
from fgposer.geometry import quat_wxyz_to_matrix
from fgposer.imu import load_sensor_layout
from fgposer.recording import load_recording
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import load_sim_truth, save_simulation, simulate, summarize
from fgposer.sim.walk import WalkParams, make_walk


@pytest.fixture(scope="module")
def walk():
    return make_walk(WalkParams(duration_s=8.0))


@pytest.fixture(scope="module")
def clean(walk, tmp_path_factory):
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 2),
                   load_noise_profile("clean"), seed=3)
    root = save_simulation(sim, tmp_path_factory.mktemp("clean") / "rec")
    return walk, load_recording(root), load_sim_truth(root)


def test_noiseless_orientations_are_truth_with_mounting(clean):
    walk, rec, extra = clean
    R_world_imuworld = extra["R_world_imuworld"]
    for sensor, imu in rec.imus.items():
        R_bone_sensor = extra[f"imu/{sensor}/R_bone_sensor"]
        j = walk.skeleton.joint_index(imu.segment)
        expected = R_world_imuworld.T @ walk.pose.R_world_joint[:, j] @ R_bone_sensor
        np.testing.assert_allclose(quat_wxyz_to_matrix(imu.quat_wxyz), expected, atol=1e-9)


def test_noiseless_accelerations_integrate_to_the_sensor_path(clean):
    walk, rec, extra = clean
    dt = 1.0 / 60.0
    for sensor, imu in rec.imus.items():
        j = walk.skeleton.joint_index(imu.segment)
        p_true = walk.pose.points_world(np.array([j]), extra[f"imu/{sensor}/p_bone_sensor"][None])
        p_true = p_true[:, 0]
        R_world_sensor = extra["R_world_imuworld"] @ quat_wxyz_to_matrix(imu.quat_wxyz)
        a_world = (R_world_sensor @ imu.acc_m_s2[..., None])[..., 0] + GRAVITY_WORLD_M_S2
        start = 300  # 1 s of walking, from two true positions
        p = [p_true[start], p_true[start + 1]]
        for f in range(start + 1, start + 60):
            p.append(2 * p[-1] - p[-2] + a_world[f] * dt * dt)
        assert np.abs(np.array(p) - p_true[start:start + 61]).max() < 1e-3


def test_noiseless_keypoints_reproject_exactly(clean):
    walk, rec, _ = clean
    for name, track in rec.keypoints.items():
        camera = rec.cameras[name]
        frames = np.rint(track.t_s * 60.0).astype(int)
        segments, offsets = walk.skeleton.keypoints(track.layout)
        p = forward_kinematics(walk.skeleton, walk.T_world_pelvis[frames],
                               walk.q[frames]).points_world(segments, offsets)
        uv, _ = camera.project(p.reshape(-1, 3))
        uv = uv.reshape(p.shape[:2] + (2,))
        seen = track.conf > 0
        assert seen.mean() > 0.9
        np.testing.assert_allclose(track.uv_px[seen], uv[seen], atol=1e-6)


def test_ground_truth_is_the_motion(clean):
    walk, rec, _ = clean
    np.testing.assert_allclose(rec.truth.joint_angles, walk.q)
    np.testing.assert_allclose(rec.truth.joint_positions_world, walk.pose.p_world_joint)
    assert rec.meta["event_stamp_s"] == pytest.approx(walk.events["stamp"])


def test_same_seed_same_recording_and_cameras_do_not_change_imu_noise(walk):
    sensors, noise = load_sensor_layout("sparse6"), load_noise_profile("realistic")
    one = simulate(walk, sensors, cameras_for_motion(walk, 1), noise, seed=5).recording
    again = simulate(walk, sensors, cameras_for_motion(walk, 1), noise, seed=5).recording
    more = simulate(walk, sensors, cameras_for_motion(walk, 3), noise, seed=5).recording
    other = simulate(walk, sensors, cameras_for_motion(walk, 1), noise, seed=6).recording
    for sensor in one.imus:
        np.testing.assert_array_equal(one.imus[sensor].acc_m_s2, again.imus[sensor].acc_m_s2)
        np.testing.assert_array_equal(one.imus[sensor].acc_m_s2, more.imus[sensor].acc_m_s2)
        assert not np.array_equal(one.imus[sensor].acc_m_s2, other.imus[sensor].acc_m_s2)
    np.testing.assert_array_equal(one.keypoints["cam0"].uv_px, again.keypoints["cam0"].uv_px)


def test_summary_reports_rates(walk, tmp_path):
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("harsh"), seed=1)
    summary = summarize(save_simulation(sim, tmp_path / "rec"))
    assert len(summary["imus"]) == 13
    assert summary["imus"]["l_foot"]["rate_hz"] == pytest.approx(60.0)
    cam = summary["cameras"]["cam0"]
    assert 0.7 < cam["detection_rate"] < 0.95
    assert cam["outlier_rate"] == pytest.approx(0.08, abs=0.02)
    assert summary["simulated"] and summary["ground_truth"]
