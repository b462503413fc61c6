"""Wrong calibrations are refused or flagged, never silently accepted: the hold is checked
against the IMUs themselves, against the recording's extent and against the camera,
whatever the meta says, and the calibration reports a quality figure."""

from dataclasses import replace

import numpy as np
import pytest

from fgposer.camera import Camera
from fgposer.errors import FgposerError
from fgposer.estimator.calibration import calibrate, check_hold, tpose_hold
from fgposer.estimator.startup import calibrate_causal
from fgposer.imu import load_sensor_layout
from fgposer.recording import ImuStream, KeypointTrack
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk


@pytest.fixture(scope="module")
def walk():
    return make_walk(WalkParams(duration_s=9.0))


@pytest.fixture(scope="module")
def good(walk):
    """A take that starts with a still T-pose (meta event_tpose_end_s) and a foot stamp."""
    return simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                    load_noise_profile("realistic"), seed=6).recording


@pytest.fixture(scope="module")
def no_hold(walk):
    """The same walk without its hold: it starts walking."""
    start = int(np.searchsorted(walk.t_s, walk.events["stamp"] + 0.5))
    moving = walk.frames(start, walk.n_frames)
    rec = simulate(moving, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=6).recording
    return replace(rec, meta={k: v for k, v in rec.meta.items()
                              if not k.startswith("event_")})


def test_a_good_hold_passes_with_its_quality(good, walk):
    calib = calibrate(good, walk.skeleton)
    quality = calib.report["quality"]
    assert quality["verdict"] == "good"
    assert quality["hold_still_fraction"] >= 0.9
    assert quality["hold_motion_deg_max"] < 3.0
    assert quality["reprojection_share"] < 0.025
    assert set(quality["hold_camera_cover"]) == set(good.keypoints)


def test_no_hold_is_refused(no_hold, walk):
    with pytest.raises(FgposerError, match="no still hold to calibrate on"):
        calibrate(no_hold, walk.skeleton)
    with pytest.raises(FgposerError, match="no still hold"):
        calibrate_causal(no_hold, walk.skeleton)


def test_walking_mislabelled_as_a_hold_is_refused(no_hold, walk):
    start = min(float(imu.t_s[0]) for imu in no_hold.imus.values())
    lying = replace(no_hold, meta={**no_hold.meta, "event_tpose_end_s": start + 2.5})
    with pytest.raises(FgposerError, match=r"is not a still hold: every IMU is still in only "
                                           r"\d+% of it .*remove meta\['event_tpose_end_s'\]"):
        calibrate(lying, walk.skeleton)
    with pytest.raises(FgposerError, match="is not a still hold"):
        calibrate_causal(lying, walk.skeleton)


def _first_seconds(rec, seconds):
    imus = {n: ImuStream(i.segment, i.t_s[i.t_s < seconds], i.quat_wxyz[i.t_s < seconds],
                         i.acc_m_s2[i.t_s < seconds]) for n, i in rec.imus.items()}
    tracks = {}
    for c, k in rec.keypoints.items():
        keep = k.t_s < seconds
        tracks[c] = KeypointTrack(k.layout, k.names, k.t_s[keep], k.uv_px[keep], k.conf[keep])
    return replace(rec, imus=imus, keypoints=tracks, truth=None)


def test_a_take_shorter_than_its_hold_is_refused(good, walk):
    short = _first_seconds(good, 0.5)
    with pytest.raises(FgposerError, match=r"the calibration hold would end after the IMU "
                                           r"recording does .*the take lasts 0\.\d+ s"):
        tpose_hold(short)
    with pytest.raises(FgposerError, match="after the IMU recording"):
        calibrate_causal(short, walk.skeleton)


def _camera_shifted(rec, dt_s):
    tracks = {c: replace(k, t_s=k.t_s + dt_s) for c, k in rec.keypoints.items()}
    return replace(rec, keypoints=tracks)


def test_a_camera_100_s_late_says_so(good, walk):
    late = _camera_shifted(good, 100.0)
    with pytest.raises(FgposerError, match=r"camera \w+ starts 100\.\d s after the IMUs .*the "
                                           r"camera must see the hold"):
        calibrate(late, walk.skeleton, clock_offset_s=0.0)


def test_a_camera_that_misses_the_hold_is_refused(good, walk):
    end = good.meta["event_tpose_end_s"]
    tracks = {}
    for c, k in good.keypoints.items():  # the camera was started after the hold
        keep = k.t_s > end + 0.1
        tracks[c] = KeypointTrack(k.layout, k.names, k.t_s[keep], k.uv_px[keep], k.conf[keep])
    missed = replace(good, keypoints=tracks, meta={k: v for k, v in good.meta.items()
                                                    if k != "event_tpose_end_s"})
    with pytest.raises(FgposerError, match=r"camera \w+ starts .* after the calibration hold "
                                           r"ends"):
        calibrate(missed, walk.skeleton, clock_offset_s=0.0)
    blind = {c: replace(k, conf=np.where((k.t_s < end)[:, None], 0.0, k.conf))
             for c, k in good.keypoints.items()}  # running, but the subject is not in view
    with pytest.raises(FgposerError, match=r"sees the subject in only 0% of the calibration "
                                           r"hold"):
        calibrate(replace(good, keypoints=blind), walk.skeleton, clock_offset_s=0.0)


def test_a_nan_clock_offset_is_refused(good, walk):
    with pytest.raises(FgposerError, match="clock offset nan s: expected a finite number"):
        calibrate(good, walk.skeleton, clock_offset_s=float("nan"))


def test_a_wrong_camera_calibration_is_flagged_or_refused(good, walk):
    (name, cam), = good.cameras.items()
    K = cam.K.copy()
    K[1, 1] *= 0.6  # a focal length 40 % off in y: the T-pose no longer fits the detections
    wrong = replace(good, cameras={name: Camera(name, cam.width_px, cam.height_px, K, cam.dist,
                                                cam.R_cam_world, cam.t_cam_world)})
    try:
        calib = calibrate(wrong, walk.skeleton)
    except FgposerError as err:
        assert "calibration refused" in str(err)
    else:
        assert calib.report["quality"]["verdict"] != "good"
        assert any("doubtful calibration" in w for w in calib.report["warnings"])


def test_a_hold_before_the_recording_starts_says_so(no_hold, walk):
    early = replace(no_hold, meta={**no_hold.meta, "event_tpose_end_s": 1.0})
    with pytest.raises(FgposerError, match=r"ends at 1\.00 s, before the IMU recording starts"):
        calibrate(early, walk.skeleton, clock_offset_s=0.0)


def test_check_hold_directly(good):
    end = good.meta["event_tpose_end_s"]
    assert check_hold(good, (0.3, end - 0.3), 0.0, "test")["hold_still_fraction"] > 0.9
    with pytest.raises(FgposerError, match="is not inside the IMU recording"):
        check_hold(good, (-5.0, 1.0), 0.0, "test")
