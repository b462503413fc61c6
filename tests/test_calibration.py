"""T-pose calibration against the simulator's truth (fgposer.sim): mountings, heading
alignment, initial root pose, clock offset, hold detection and the errors it raises."""

from dataclasses import replace

import numpy as np
import pytest

from fgposer.body import LAYOUTS, forward_kinematics
from fgposer.estimator.calibration import (
    calibrate,
    calibrate_mountings,
    detect_tpose_hold,
    initial_root_pose,
)
from fgposer.estimator.sync import estimate_clock_offset, find_stamp, stamp_correlation
from fgposer.geometry import (
    chordal_mean,
    exp_so3,
    log_so3,
    project_to_so3,
    quat_wxyz_to_matrix,
    rotation_z,
    yaw_of,
)
from fgposer.imu import load_sensor_layout
from fgposer.recording import ImuStream, KeypointTrack, Recording
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.imu import random_rotation
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

HEADING_DEG = 35.0  # the subject faces away from world +x, so psi0 is really estimated
SEED = 0
WALKING_FROM_S = 4.5  # true time after which the subject walks (stamp at 3.6 s)
TRUE_HOLD_S = (0.0, 2.0)  # the walk's T-pose hold, true (camera) time


def angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Angles (...,) deg between rotations A and B (..., 3, 3)."""
    return np.rad2deg(np.linalg.norm(log_so3(np.swapaxes(A, -1, -2) @ B), axis=-1))


@pytest.fixture(scope="module")
def motion():
    return make_walk(WalkParams(duration_s=8, heading_deg=HEADING_DEG))


@pytest.fixture(scope="module")
def layout():
    return load_sensor_layout("totalcapture13")


def run_sim(motion, layout, profile: str, seed: int = SEED):
    return simulate(motion, layout, cameras_for_motion(motion, 1), load_noise_profile(profile),
                    seed)


@pytest.fixture(scope="module")
def clean(motion, layout):
    sim = run_sim(motion, layout, "clean")
    return sim, calibrate(sim.recording, motion.skeleton, layout.reference)


@pytest.fixture(scope="module")
def realistic(motion, layout):
    sim = run_sim(motion, layout, "realistic")
    return sim, calibrate(sim.recording, motion.skeleton, layout.reference)


def bone_errors_deg(cal, sim, motion, conjugate_yaw_rad: float = 0.0) -> np.ndarray:
    """Angles (deg) between the calibrated bone orientations R_world_imuworld
    R_imuworld_sensor R_bone_sensor^T and the truth Rz(-e) R_world_bone Rz(e), for every
    sensor at every IMU sample while walking (e = ``conjugate_yaw_rad``)."""
    pose, Z = motion.pose, rotation_z(conjugate_yaw_rad)
    errors = []
    for sensor, imu in sim.recording.imus.items():
        t_true = imu.t_s - sim.imu_truth.clock_offset_s
        rows = np.flatnonzero(t_true >= WALKING_FROM_S)
        frames = np.round(t_true[rows] * motion.rate_hz).astype(int)
        measured = cal.R_world_bone(sensor, quat_wxyz_to_matrix(imu.quat_wxyz[rows]))
        truth = Z.T @ pose.R_world_joint[frames, motion.skeleton.joint_index(imu.segment)] @ Z
        errors.append(angle_deg(truth, measured))
    return np.concatenate(errors)


def root_errors(cal, motion) -> tuple[float, float]:
    """Root position (m) and orientation (deg) error of T_world_pelvis0."""
    T = motion.T_world_pelvis[0]
    return (float(np.linalg.norm(cal.T_world_pelvis0[:3, 3] - T[:3, 3])),
            float(angle_deg(T[:3, :3], cal.T_world_pelvis0[:3, :3])))


# --------------------------------------------------------------------------- rotations


def test_yaw_projection_and_chordal_mean():
    rng = np.random.default_rng(1)
    for _ in range(20):
        psi = rng.uniform(-np.pi, np.pi)
        assert yaw_of(rotation_z(psi)) == pytest.approx(psi, abs=1e-12)
        R = random_rotation(rng)
        # the z-rotation closest to R beats nearby ones
        best = np.trace(rotation_z(yaw_of(R)).T @ R)
        assert all(np.trace(rotation_z(yaw_of(R) + d).T @ R) <= best for d in (-1e-3, 1e-3))
        # symmetric perturbations average out exactly
        v = rng.normal(scale=0.2, size=(5, 3))
        samples = np.concatenate([R @ exp_so3(v), R @ exp_so3(-v)])
        np.testing.assert_allclose(chordal_mean(samples), R, atol=1e-12)
    P = project_to_so3(1.3 * R + 0.01 * rng.normal(size=(3, 3)))
    np.testing.assert_allclose(P.T @ P, np.eye(3), atol=1e-12)
    assert np.linalg.det(P) == pytest.approx(1.0)


def test_calibrate_mountings_synthetic():
    """R_imuworld_sensor(T) = R_imuworld_world Rz(psi0) R_bone_sensor, reference mounting I."""
    rng = np.random.default_rng(2)
    R_imuworld_world, R_world_pelvis0 = rotation_z(2.1), rotation_z(np.deg2rad(HEADING_DEG))
    mountings = {f"s{i}": random_rotation(rng) for i in range(5)}
    mountings["ref"] = np.eye(3)
    tpose = {s: R_imuworld_world @ R_world_pelvis0 @ M for s, M in mountings.items()}
    R_imuworld_pelvis0, R_bone_sensor = calibrate_mountings(tpose, "ref")
    np.testing.assert_allclose(R_imuworld_pelvis0, R_imuworld_world @ R_world_pelvis0,
                               atol=1e-12)
    for s, M in mountings.items():
        np.testing.assert_allclose(R_bone_sensor[s], M, atol=1e-12)
    # a strap misaligned by a yaw e: every mounting comes out as Rz(-e) M, its tilt is absorbed
    e, tilt = 0.1, exp_so3(np.array([0.05, -0.03, 0.0]))
    mountings["ref"] = rotation_z(e) @ tilt
    tpose = {s: R_imuworld_world @ R_world_pelvis0 @ M for s, M in mountings.items()}
    _, R_bone_sensor = calibrate_mountings(tpose, "ref")
    for s, M in mountings.items():
        expected = rotation_z(-yaw_of(mountings["ref"])) @ M
        np.testing.assert_allclose(R_bone_sensor[s], expected, atol=1e-12)


@pytest.mark.parametrize("reference", [None, "sacrum"])
def test_calibrate_mountings_without_reference_raises(reference):
    with pytest.raises(ValueError, match="heading in the IMU world is unobservable"):
        calibrate_mountings({"pelvis": np.eye(3)}, reference)


# --------------------------------------------------------------------------- root pose


def test_initial_root_pose_synthetic(motion):
    """Exact detections of a T-pose facing away from the camera, one confident outlier and
    one unconfident keypoint: the pose comes back, the outlier barely matters."""
    skel = motion.skeleton
    camera = cameras_for_motion(motion, 1)[0]
    T = np.eye(4)
    T[:3, :3] = rotation_z(np.deg2rad(200.0))
    T[:3, 3] = (0.3, -0.2, skel.standing_root_height())
    points = forward_kinematics(skel, T, skel.zero_pose()).points_world(
        *skel.keypoints("coco17"))
    uv = camera.project(points)[0]
    names = LAYOUTS["coco17"].names
    uv[names.index("left_wrist")] += (60.0, -40.0)  # confidently wrong
    conf = np.full(len(names), 0.9)
    conf[names.index("nose")] = 0.1  # not used
    frames = 10
    track = KeypointTrack("coco17", names, np.arange(frames) / 60.0,
                          np.broadcast_to(uv, (frames, *uv.shape)),
                          np.broadcast_to(conf, (frames, len(names))))
    T_est, report = initial_root_pose(track, camera, skel, (0.0, 1.0))
    assert report["keypoints_used"] == len(names) - 1
    assert np.linalg.norm(T_est[:3, 3] - T[:3, 3]) < 0.01
    assert angle_deg(T[:3, :3], T_est[:3, :3]) < 0.5
    assert report["reprojection_max_px"] > 50.0  # the outlier stays an outlier

    track = replace(track, conf=np.full((frames, len(names)), 0.2))
    with pytest.raises(ValueError, match="only 0 keypoints"):
        initial_root_pose(track, camera, skel, (0.0, 1.0))


# --------------------------------------------------------------------------- calibrate


def test_clean_calibration_is_exact(clean, motion):
    """Without noise: the heading from the camera's view of the motion to a few hundredths
    of a degree (the body fitted to the hold is not quite the truth's), and then everything
    else; with the camera's heading left out (the pelvis axis +x, exact on a clean take),
    exact."""
    sim, cal = clean
    truth = sim.imu_truth
    assert cal.report["heading_source"] == "camera"
    for sensor, R in truth.R_bone_sensor.items():
        assert angle_deg(R, cal.R_bone_sensor[sensor]) < 0.05, sensor
    assert angle_deg(truth.R_world_imuworld, cal.R_world_imuworld) < 0.05
    assert bone_errors_deg(cal, sim, motion).max() < 0.05
    no_camera_heading = calibrate(sim.recording, motion.skeleton, heading_from_camera=False)
    assert no_camera_heading.report["heading_source"] == "axis +x of pelvis"
    for sensor, R in truth.R_bone_sensor.items():
        assert angle_deg(R, no_camera_heading.R_bone_sensor[sensor]) < np.rad2deg(1e-6), sensor
    assert angle_deg(truth.R_world_imuworld, no_camera_heading.R_world_imuworld) \
        < np.rad2deg(1e-6)
    position_m, rotation_deg = root_errors(cal, motion)
    assert position_m < 0.01 and rotation_deg < 0.5
    assert cal.report["heading_deg"] == pytest.approx(HEADING_DEG, abs=0.5)
    assert cal.report["reprojection_rms_px"] < 0.1
    assert abs(cal.clock_offset_s - truth.clock_offset_s) < 3e-3
    assert cal.report["sync_method"] == "leg reprojection"
    assert cal.report["hold_source"] == "meta"
    assert cal.report["warnings"] == []
    assert TRUE_HOLD_S[0] <= cal.hold_window_s[0] < cal.hold_window_s[1] <= TRUE_HOLD_S[1]


def test_realistic_calibration(realistic, motion):
    """AHRS noise, a 40 ms clock offset, OpenPose-like keypoints and a pelvis strap off by
    a few degrees. The strap's yaw e is unobservable from a T-pose; the pelvis axis (+x,
    given by the simulator) is off by e, the camera's view of the motion is not: the heading
    comes from the camera, and the alignment and mountings come out right to about the
    camera's fit of the hold (its yaw is good to ~1 deg) and the AHRS error."""
    sim, cal = realistic
    truth = sim.imu_truth
    e = float(yaw_of(truth.R_bone_sensor["pelvis"]))
    assert abs(np.rad2deg(e)) < 15.0  # the strap jitter is 5 deg (1 sigma per axis)
    assert cal.report["heading_source"] == "camera"
    assert angle_deg(truth.R_world_imuworld, cal.R_world_imuworld) < 2.5
    for sensor, R in truth.R_bone_sensor.items():
        assert angle_deg(R, cal.R_bone_sensor[sensor]) < 3.0, sensor
    errors = bone_errors_deg(cal, sim, motion)
    assert np.median(errors) < 2.5
    assert np.percentile(errors, 95) < 3.5
    # without the camera's heading, the axis: off by the strap's yaw, bones come out as
    # Rz(-e) R_world_bone Rz(e) (the AHRS error is slow, 0.25 s: a 1 s hold averages only a
    # few independent samples of its 0.3-0.5 deg, so the alignment keeps about that much)
    # (and the body taken as it is, fit_body=False: see the root below)
    by_axis = calibrate(sim.recording, motion.skeleton, heading_from_camera=False,
                        fit_body=False)
    assert angle_deg(rotation_z(-e) @ truth.R_world_imuworld, by_axis.R_world_imuworld) < 1.5
    errors = bone_errors_deg(by_axis, sim, motion, conjugate_yaw_rad=e)
    assert np.median(errors) < 1.5
    assert np.percentile(errors, 95) < 2.5
    # the root: the body's proportions fitted on top of the true ones are free parameters
    # that cost some depth along the camera's ray (measured on seeds 0, 1, 2: 5.1, 2.2, 3.5
    # cm fitted against 3.6, 0.5, 1.9 cm with the true body taken as it is)
    position_m, rotation_deg = root_errors(cal, motion)
    assert position_m < 0.07 and rotation_deg < 3.0
    position_m, rotation_deg = root_errors(by_axis, motion)
    assert position_m < 0.05 and rotation_deg < 3.0
    assert abs(cal.clock_offset_s - truth.clock_offset_s) < 3e-3
    assert truth.clock_offset_s == pytest.approx(0.040)
    assert cal.report["sync_method"] == "leg reprojection"
    assert cal.report["clock_offset_ms"] == pytest.approx(1e3 * cal.clock_offset_s)


def test_stamp_correlation_alone(clean, realistic):
    """The foot's accelerations alone: exact without noise, tens of ms with realistic noise
    (hence the leg reprojection)."""
    for (sim, cal), tolerance_s, min_corr in ((clean, 2e-3, 0.95), (realistic, 0.03, 0.5)):
        rec = sim.recording
        stamp_s = rec.meta["event_stamp_s"]
        stamp = find_stamp(rec, cal.R_world_imuworld, (stamp_s - 1.0, stamp_s + 1.0))
        assert stamp.sensor == "r_foot" and stamp.side == "r"
        offset_s, corr = stamp_correlation(rec, cal.R_world_imuworld, stamp, "cam0")
        assert abs(offset_s - sim.imu_truth.clock_offset_s) < tolerance_s
        assert corr > min_corr


def test_explicit_clock_offset_is_used(clean, motion):
    sim, _ = clean
    cal = calibrate(sim.recording, motion.skeleton, clock_offset_s=0.025)
    assert cal.clock_offset_s == 0.025
    assert cal.report["sync_method"] == "given"
    assert cal.report["clock_offset_ms"] == pytest.approx(25.0)


def test_tpose_hold_detected_without_meta(realistic, motion):
    sim, cal = realistic
    rec = sim.recording
    meta = {k: v for k, v in rec.meta.items() if k not in ("event_tpose_end_s", "event_stamp_s")}
    rec = replace(rec, meta=meta)
    start, end = detect_tpose_hold(rec)
    assert TRUE_HOLD_S[0] <= start and end <= TRUE_HOLD_S[1]
    assert end - start >= 1.0
    # calibrating on it, the stamp also found without its time
    cal_detected = calibrate(rec, motion.skeleton)
    assert cal_detected.report["hold_source"] == "detected"
    assert TRUE_HOLD_S[0] <= cal_detected.hold_window_s[0]
    assert cal_detected.hold_window_s[1] <= TRUE_HOLD_S[1]
    assert abs(cal_detected.clock_offset_s - sim.imu_truth.clock_offset_s) < 3e-3
    assert angle_deg(cal.R_world_imuworld, cal_detected.R_world_imuworld) < 0.5


def test_no_tpose_hold_raises(realistic):
    sim, _ = realistic
    rec = sim.recording
    walking = {
        name: ImuStream(imu.segment, imu.t_s[keep], imu.quat_wxyz[keep], imu.acc_m_s2[keep])
        for name, imu in rec.imus.items()
        for keep in [imu.t_s > WALKING_FROM_S]
    }
    rec = Recording("walking", rec.subject, imus=walking)
    with pytest.raises(ValueError, match="no still hold to calibrate on"):
        detect_tpose_hold(rec)


def test_layout_without_reference_raises(motion, layout):
    no_reference = layout.without("pelvis")
    assert no_reference.reference is None
    sim = run_sim(motion, no_reference, "clean")
    for reference in (no_reference.reference, "pelvis"):
        with pytest.raises(ValueError, match="unobservable from a still pose"):
            calibrate(sim.recording, motion.skeleton, layout_reference=reference)


def test_imu_only_recording(clean, motion):
    """Without a camera the world is the subject's T-pose frame and the offset is 0 (there is
    nothing to sync the IMUs to, so no warning about it)."""
    sim, _ = clean
    rec = replace(sim.recording, cameras={}, keypoints={})
    cal = calibrate(rec, motion.skeleton)
    skel = motion.skeleton
    np.testing.assert_allclose(cal.T_world_pelvis0[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cal.T_world_pelvis0[:3, 3], [0, 0, skel.standing_root_height()])
    assert cal.clock_offset_s == 0.0 and cal.report["sync_method"] == "not needed (no camera)"
    assert any("no camera" in w for w in cal.report["warnings"])
    assert not any("clock offset" in w for w in cal.report["warnings"])
    # bones are right up to the world's heading
    psi0 = np.deg2rad(HEADING_DEG)
    errors = bone_errors_deg(replace(cal, R_world_imuworld=rotation_z(psi0)
                                     @ cal.R_world_imuworld), sim, motion)
    assert errors.max() < 1e-4


def test_clock_offset_without_foot_imus(motion, layout):
    """Shank IMUs stand in for the feet; without feet and shanks the offset falls back."""
    skel = motion.skeleton
    sim = run_sim(motion, layout.without("l_foot", "r_foot"), "clean")
    cal = calibrate(sim.recording, skel)
    assert cal.report["stamp_sensor"] == "r_shank"
    assert cal.report["sync_method"] == "leg reprojection"
    assert abs(cal.clock_offset_s) < 1e-3

    sim = run_sim(motion, layout.without("l_foot", "r_foot", "l_shank", "r_shank"), "clean")
    offset_s, report = estimate_clock_offset(
        sim.recording, skel, cal.R_world_imuworld, cal.R_bone_sensor, cal.T_world_pelvis0,
        cal.hold_window_s)
    assert offset_s == 0.0 and report["sync_method"] == "none"
    assert "no foot IMU" in report["warnings"][0]
