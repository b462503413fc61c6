"""Real video frames through the whole pipeline: ONNX keypoints -> Recording -> estimator.

The Pose2Sim balancing trial's camera 1 with its imported calibration gives real detections;
the IMUs are simulated (no IMU recording of that subject exists here), so the test checks
that the pipeline runs and degrades cleanly, not its accuracy.
"""

from dataclasses import replace

import numpy as np
import pytest
from conftest import SHARED_DATA

from fgposer.body import Skeleton
from fgposer.errors import FgposerError
from fgposer.estimator.methods import load_method
from fgposer.estimator.results import write_estimate
from fgposer.estimator.run import Estimator
from fgposer.estimator.startup import calibrate_causal
from fgposer.imu import load_sensor_layout
from fgposer.recording import Recording, Subject, load_recording, save_recording
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

SESSION = SHARED_DATA / "pose2sim/S00_Demo_Session"
TRIAL = SESSION / "S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial"
CALIB = SESSION / "S00_Calibration/Calib_qualisys.toml"


def test_video_and_imus_to_poses(tmp_path):
    if not TRIAL.is_dir():
        pytest.skip(f"real video not found at {TRIAL} (../shared/data beside the repository)")
    from fgposer.detect import MoveNet, detect_video
    from fgposer.detect.models import find_models_dir
    from fgposer.io.calibration_toml import read_calibration_toml

    try:
        find_models_dir()
    except FileNotFoundError as err:
        pytest.skip(f"ONNX models not found: {err}")
    camera = next(iter(read_calibration_toml(CALIB).values()))
    # all of the clip (1.65 s): the camera must see most of the calibration hold (0.2-1.8 s)
    track = detect_video(TRIAL / "videos/cam01.mp4", MoveNet("lightning"), max_frames=120)
    assert (track.conf > 0.3).mean() > 0.8
    walk = make_walk(WalkParams(duration_s=6.0))
    imus = simulate(walk, load_sensor_layout("totalcapture13"), [],
                    load_noise_profile("realistic"), seed=0).recording.imus
    rec = Recording(name="pose2sim-cam01", subject=Subject(height_m=1.75), imus=imus,
                    cameras={camera.name: camera}, keypoints={camera.name: track},
                    meta={"event_tpose_end_s": 2.0})
    root = save_recording(rec, tmp_path / "rec")
    rec = load_recording(root)
    # the balancing subject does not hold the walk's T-pose: the camera's view of the hold
    # does not fit it, and the calibration says so rather than go on
    with pytest.raises(FgposerError, match="calibration refused: camera cam_01's keypoints fit "
                                           "the hold pose only to"):
        Estimator(rec, load_method("full"), clock_offset_s=0.0)
    # calibrated on the IMUs alone, the real detections still run through the estimator
    skeleton = Skeleton.from_height(1.75)
    calib = calibrate_causal(replace(rec, cameras={}, keypoints={}), skeleton,
                             clock_offset_s=0.0)
    est = Estimator(rec, load_method("full"), skeleton, calib).run()
    assert len(est.t_s) == len(track.t_s)  # the whole clip (100 frames)
    assert np.isfinite(est.T_online).all() and np.isfinite(est.q_online).all()
    doc = write_estimate(est, rec, tmp_path / "out")
    assert doc["frames"] == len(track.t_s) and "online" not in doc  # no ground truth, no accuracy
    assert (tmp_path / "out" / "poses_online.csv").is_file()
