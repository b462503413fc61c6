"""The IMU world's heading from the camera's view of the motion (fgposer.estimator.
camera_heading), and the choice between heading sources (fgposer.estimator.heading): a
clear camera decides, a wrong axis is overruled with the reason stated, walking that spreads
or looks backward is never used, and backward walking does not turn the subject round."""

import re
from dataclasses import replace

import numpy as np
import pytest

from fgposer.errors import FgposerError
from fgposer.estimator import heading
from fgposer.estimator.calibration import calibrate
from fgposer.estimator.gait import WalkingHeading
from fgposer.estimator.startup import CAMERA_TAIL_S, calibrate_causal
from fgposer.geometry import matrix_to_quat_wxyz, quat_wxyz_to_matrix, rotation_z, yaw_of
from fgposer.imu import load_sensor_layout
from fgposer.recording import ImuStream, KeypointTrack
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

SEED = 1
# A pelvis sensor strapped on its side: x up, y left, z backward (z 90 deg from vertical, so
# no "x forward, z up" convention can be assumed, and the +x axis points up)
R_BONE_SENSOR_SIDEWAYS = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def _wrap_deg(a: float) -> float:
    return float((a + 180.0) % 360.0 - 180.0)


def _yaw_error_deg(cal, sim) -> float:
    """The calibrated IMU world's yaw against the camera's, less the truth's, deg."""
    return _wrap_deg(float(np.rad2deg(yaw_of(cal.R_world_imuworld)
                                      - yaw_of(sim.imu_truth.R_world_imuworld))))


def _hold_yaw_error_deg(cal, walk) -> float:
    """The camera's fit of the hold: its yaw less the truth's, deg."""
    return _wrap_deg(cal.report["heading_deg"]
                     - float(np.rad2deg(yaw_of(walk.T_world_pelvis[0][:3, :3]))))


def _assert_heading_right(cal, sim, walk) -> None:
    """The IMU world's yaw is right to about the camera's fit of the hold: the camera sees
    the body's yaw and the IMUs' increments, and the hold's yaw error (1-3 deg with the body
    fitted to the hold) carries into the heading."""
    error = _yaw_error_deg(cal, sim)
    assert abs(error - _hold_yaw_error_deg(cal, walk)) < 1.5, error
    assert abs(error) < 5.0


def _without_axis(rec):
    return replace(rec, meta={k: v for k, v in rec.meta.items() if k != "reference_heading_axis"})


def _strapped(rec, sensor: str, R_mount: np.ndarray):
    """The take with ``sensor`` strapped R_mount (3, 3) further: R_imuworld_sensor R_mount,
    its specific force R_mount^T f."""
    imu = rec.imus[sensor]
    R = quat_wxyz_to_matrix(imu.quat_wxyz) @ R_mount
    turned = ImuStream(imu.segment, imu.t_s, matrix_to_quat_wxyz(R), imu.acc_m_s2 @ R_mount)
    return replace(rec, imus={**rec.imus, sensor: turned})


def _played_backward_after(rec, t_cam_s: float, offset_s: float):
    """The take with everything after camera time ``t_cam_s`` played backward (the IMU
    samples after t_cam_s + offset_s, the camera frames after t_cam_s): backward walking is
    close to forward walking played backward, and the IMUs and the camera still agree (the
    specific force of a reversed motion is the reversed specific force). No stamp time (it
    is now at the end): the clock offset is given."""
    imus = {}
    for name, imu in rec.imus.items():
        a = int(np.searchsorted(imu.t_s, t_cam_s + offset_s))
        q, f = imu.quat_wxyz.copy(), imu.acc_m_s2.copy()
        q[a:], f[a:] = q[a:][::-1], f[a:][::-1]
        imus[name] = ImuStream(imu.segment, imu.t_s, q, f)
    tracks = {}
    for camera, k in rec.keypoints.items():
        a = int(np.searchsorted(k.t_s, t_cam_s))
        uv, conf = k.uv_px.copy(), k.conf.copy()
        uv[a:], conf[a:] = uv[a:][::-1], conf[a:][::-1]
        tracks[camera] = KeypointTrack(k.layout, k.names, k.t_s, uv, conf)
    meta = {k: v for k, v in rec.meta.items() if k != "event_stamp_s"}
    return replace(rec, imus=imus, keypoints=tracks, meta=meta, truth=None)


@pytest.fixture(scope="module")
def walk():
    return make_walk(WalkParams(duration_s=9.0, heading_deg=35.0, path="straight"))


@pytest.fixture(scope="module", params=["totalcapture13", "sparse6"])
def take(request, walk):
    return simulate(walk, load_sensor_layout(request.param), cameras_for_motion(walk, 1),
                    load_noise_profile("realistic"), seed=SEED)


# --------------------------------------------------------------------------- the camera


def test_the_camera_recovers_the_heading_with_the_pelvis_sensor_strapped_sideways(take, walk):
    """No axis given, the pelvis sensor on its side (the layout's convention cannot be
    assumed): the heading comes from the camera, to the accuracy of its fit of the hold."""
    rec = _strapped(_without_axis(take.recording), "pelvis", R_BONE_SENSOR_SIDEWAYS)
    cal = calibrate(rec, walk.skeleton)
    report = cal.report
    assert report["heading_source"] == "camera"
    _assert_heading_right(cal, take, walk)
    assert report["camera_margin"] >= heading.MIN_CAMERA_MARGIN
    assert 0.0 < report["camera_sigma_deg"] < heading.MAX_CAMERA_SIGMA_DEG
    assert report["heading_reason"].startswith("camera (motion in the image, margin ")
    # (the strap's jitter adds to the 90 deg)
    assert re.match(r"the pelvis sensor's z axis is \d+ deg from vertical",
                    report["heading_candidates"]["assumed x forward"]["not_used"])
    # the pelvis mounting comes out sideways, as strapped
    R = take.imu_truth.R_bone_sensor["pelvis"] @ R_BONE_SENSOR_SIDEWAYS
    angle = np.rad2deg(np.arccos(np.clip((np.trace(R.T @ cal.R_bone_sensor["pelvis"]) - 1) / 2,
                                         -1, 1)))
    assert angle < 3.5


def test_a_wrong_axis_is_overruled_by_the_camera_with_the_reason(take, walk):
    cal = calibrate(take.recording, walk.skeleton, heading_axis="-y")
    report = cal.report
    assert report["heading_source"] == "camera"
    _assert_heading_right(cal, take, walk)
    axis = report["heading_candidates"]["axis -y of pelvis"]
    assert axis["deg_from_choice"] == pytest.approx(90.0, abs=15.0)
    assert "axis -y of pelvis" in report["heading_reason"]
    assert any("the given heading axis (axis -y of pelvis) points" in w
               and "probably wrong; the camera's heading is used" in w
               for w in report["warnings"])
    # the right axis agrees with the camera, and is not a warning
    cal = calibrate(take.recording, walk.skeleton, heading_axis="+x")
    assert cal.report["heading_source"] == "camera"
    assert cal.report["heading_candidates"]["axis +x of pelvis"]["deg_from_choice"] < 15.0
    assert not any("heading" in w for w in cal.report["warnings"])


def test_backward_walking_does_not_turn_the_subject_round(take, walk):
    rec = _without_axis(take.recording)
    offset_s = take.imu_truth.clock_offset_s
    backward = _played_backward_after(rec, rec.meta["event_tpose_end_s"] + 0.3, offset_s)
    cal = calibrate(backward, walk.skeleton, clock_offset_s=offset_s)
    report = cal.report
    assert report["walking_forward_share"] == 0.0
    assert report["heading_source"] == "camera"
    _assert_heading_right(cal, take, walk)
    walking = report["heading_candidates"]["walking"]
    assert walking["deg_from_choice"] > 150.0
    assert "backward-looking pattern" in walking["not_used"]
    # without the camera: the walking is still refused, the layout's convention is used
    blind = calibrate(replace(backward, cameras={}, keypoints={}), walk.skeleton,
                      clock_offset_s=offset_s)
    assert blind.report["heading_source"] == "assumed x forward"
    R_imuworld_pelvis0 = (take.imu_truth.R_world_imuworld.T
                          @ walk.T_world_pelvis[0][:3, :3])
    psi_true = np.rad2deg(yaw_of(R_imuworld_pelvis0))
    assert abs(_wrap_deg(blind.report["heading_imuworld_deg"] - psi_true)) < 20.0
    # the same take played forward: walking agrees, and is what the blind calibration uses
    forward = calibrate(replace(rec, cameras={}, keypoints={}), walk.skeleton,
                        clock_offset_s=offset_s)
    assert forward.report["walking_forward_share"] == 1.0
    assert forward.report["heading_source"] == "walking"
    assert abs(_wrap_deg(forward.report["heading_imuworld_deg"] - psi_true)) < 10.0


def test_the_causal_start_waits_for_the_motion_the_camera_needs(take, walk):
    """With the clock offset given there is no stamp to wait for; the start still waits,
    with a camera, for the motion after the hold that gives the heading (as long as a
    stamp's wait), so that the heading is the camera's and not the layout's convention."""
    rec = _without_axis(take.recording)
    offset_s = take.imu_truth.clock_offset_s
    cal = calibrate_causal(rec, walk.skeleton, clock_offset_s=offset_s)
    assert cal.report["heading_source"] == "camera"
    _assert_heading_right(cal, take, walk)
    after_hold_s = cal.report["calibrated_on_s"][1] - offset_s - cal.hold_window_s[1]
    assert CAMERA_TAIL_S <= after_hold_s < CAMERA_TAIL_S + 1.0


# --------------------------------------------------------------------------- the choice


def _walking(psi_deg: float, spread_deg: float = 3.0, share: float | None = 1.0):
    return WalkingHeading(np.deg2rad(psi_deg), 8, spread_deg, "foot strides", (3.0, 7.0),
                          ("l_foot", "r_foot"), share)


def _camera(margin: float, sigma_deg: float = 0.5) -> dict:
    return {"camera_yaw_deg": 0.0, "camera_margin": margin, "camera_sigma_deg": sigma_deg,
            "camera_frames": 100, "camera_window_s": [2.0, 9.0], "camera_motion_deg": 90.0}


UPRIGHT = rotation_z(np.deg2rad(10.0))  # the reference strapped z up, x 10 deg off forward


def test_the_order_camera_axis_walking_assumed():
    cam = np.deg2rad(40.0)
    choice = heading.choose_heading("pelvis", UPRIGHT, "+x", _walking(30.0), cam, _camera(2.0))
    assert choice.source == "camera" and choice.psi_rad == cam
    choice = heading.choose_heading("pelvis", UPRIGHT, "+x", _walking(30.0), cam, _camera(1.02))
    assert choice.source == "axis +x of pelvis"
    assert choice.psi_rad == pytest.approx(np.deg2rad(10.0))
    assert "no clear minimum" in choice.report["heading_candidates"]["camera"]["not_used"]
    # a cost flat at its minimum (no uncertainty to give) is not clear either
    choice = heading.choose_heading("pelvis", UPRIGHT, "+x", _walking(30.0), cam,
                                    _camera(2.0, sigma_deg=None))
    assert choice.source == "axis +x of pelvis"
    assert "no curvature" in choice.report["heading_candidates"]["camera"]["not_used"]
    choice = heading.choose_heading("pelvis", UPRIGHT, None, _walking(30.0), cam, _camera(1.02))
    assert choice.source == "walking"
    choice = heading.choose_heading("pelvis", UPRIGHT, None, None)
    assert choice.source == "assumed x forward"
    assert any("assumes the pelvis sensor is strapped x forward" in w for w in choice.warnings)


def test_walking_that_spreads_or_looks_backward_is_refused():
    choice = heading.choose_heading("pelvis", UPRIGHT, None, _walking(100.0, spread_deg=40.0))
    assert choice.source == "assumed x forward"
    refused = choice.report["heading_candidates"]["walking"]["not_used"]
    assert refused.startswith("its 8 steps spread 40 deg")
    assert any("walking is 90 deg off and not used" in w for w in choice.warnings)
    choice = heading.choose_heading("pelvis", UPRIGHT, None, _walking(190.0, share=0.0))
    assert choice.source == "assumed x forward"
    assert "backward-looking pattern" in choice.report["heading_candidates"]["walking"][
        "not_used"]
    choice = heading.choose_heading("pelvis", UPRIGHT, None, _walking(20.0, share=0.5))
    assert "mixed pattern" in choice.report["heading_candidates"]["walking"]["not_used"]
    # a walk whose direction cannot be checked (no shank IMU) is used
    choice = heading.choose_heading("pelvis", UPRIGHT, None, _walking(20.0, share=None))
    assert choice.source == "walking"


def test_no_usable_source_is_refused_with_every_reason():
    tilted = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # z 90 deg off
    with pytest.raises(FgposerError, match=r"cannot tell which way the subject faces.*"
                                           r"walking: its 8 steps spread 40 deg"):
        heading.choose_heading("pelvis", tilted, None, _walking(0.0, spread_deg=40.0),
                               0.3, _camera(1.01))
