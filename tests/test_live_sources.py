"""Live sources and what they leave behind: the loop over sources, the raw log (written as
samples arrive, surviving a kill -9, imported back into a recording that `run` gives the
live poses from), and the camera source (a video file detected in its own process)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import SHARED_DATA

from fgposer.cli import main
from fgposer.errors import FgposerError
from fgposer.estimator.methods import load_method
from fgposer.estimator.run import Estimator
from fgposer.imu import load_sensor_layout
from fgposer.live.rawlog import RawLog, read_raw_log
from fgposer.live.replay import ReplaySource, online_estimator_for, setup_of
from fgposer.live.sources import run_sources
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

MODELS = SHARED_DATA.parent / "models"
VIDEO = SHARED_DATA / "sports2d" / "demo.mp4"


@pytest.fixture(scope="module")
def rec():
    walk = make_walk(WalkParams(duration_s=10.0))
    return setup_of(simulate(walk, load_sensor_layout("totalcapture13"),
                             cameras_for_motion(walk, 1), load_noise_profile("realistic"),
                             4).recording)


def test_the_raw_log_gives_back_the_take_and_run_gives_the_live_poses(rec, tmp_path):
    method = load_method("fixed-lag")
    online = online_estimator_for(rec, method)
    with RawLog(tmp_path / "take.jsonl", online, name="take") as log:
        counts = run_sources(online, [ReplaySource(rec)], on_sample=log.sample, idle_s=1.0)
    assert counts["samples"] == log.lines - 1 and counts["unknown"] == 0
    live = online.to_estimate()
    back, report = read_raw_log(tmp_path / "take.jsonl")
    assert report["dropped_late"] == 0 and report["cut_off"] == 0
    assert back.sensor_segments() == rec.sensor_segments()
    for name, imu in rec.imus.items():
        np.testing.assert_array_equal(back.imus[name].t_s, imu.t_s)
        np.testing.assert_allclose(back.imus[name].quat_wxyz, imu.quat_wxyz, atol=1e-12)
    track = rec.keypoints["cam0"]
    np.testing.assert_array_equal(np.isnan(back.keypoints["cam0"].uv_px), np.isnan(track.uv_px))
    np.testing.assert_allclose(back.cameras["cam0"].K,
                               rec.cameras["cam0"].K)
    # offline, the same calibration and the same online poses
    offline = Estimator(back, method).run()
    assert offline.T_online.shape == live.T_online.shape
    assert np.abs(offline.T_online[:, :3, 3] - live.T_online[:, :3, 3]).max() < 1e-3
    # and through the command line
    assert main(["import", "--live-log", str(tmp_path / "take.jsonl"), "-o",
                 str(tmp_path / "rec")]) == 0
    assert main(["import", "--live-log", str(tmp_path / "take.jsonl"), "--height", "1.7",
                 "-o", str(tmp_path / "rec2")]) == 2  # the log's setup gives the height


_WRITER = """
import sys, time
from fgposer.live.rawlog import RawLog
from fgposer.live.replay import ReplaySource, online_estimator_for
from fgposer.estimator.methods import load_method
from fgposer.recording import load_recording
rec = load_recording(sys.argv[1])
online = online_estimator_for(rec, load_method("imu-only"))
log = RawLog(sys.argv[2], online)
source = ReplaySource(rec, batch=8)
while not source.done:
    for sample in source.poll():
        log.sample(sample)
    time.sleep(0.002)
time.sleep(60)
"""


def test_the_raw_log_survives_a_kill_9(rec, tmp_path):
    from fgposer.recording import save_recording

    save_recording(rec, tmp_path / "setup")
    log = tmp_path / "killed.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path / "setup"), str(log)])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or
                                               log.stat().st_size < 400_000):
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        proc.kill()
    with log.open("a") as fh:  # a line cut mid-write, as a kill can leave it
        fh.write('{"v":1,"type":"imu","sensor":"pel')
    back, report = read_raw_log(log)
    assert report["cut_off"] == 1 and report["samples"] > 1000
    assert set(back.imus) == set(rec.imus)


def test_a_malformed_raw_log_names_the_line(rec, tmp_path):
    online = online_estimator_for(rec, load_method("imu-only"))
    path = tmp_path / "bad.jsonl"
    with RawLog(path, online) as log:
        for sample in ReplaySource(rec, batch=200).poll():
            log.sample(sample)
    lines = path.read_text().splitlines()
    lines[5] = json.dumps({**json.loads(lines[5]), "quat_wxyz": [1, 0, 0]})
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FgposerError, match=r"bad\.jsonl:6: .*quat_wxyz"):
        read_raw_log(path)
    path.write_text('{"type": "imu"}\n')
    with pytest.raises(FgposerError, match=r"bad\.jsonl:1: expected the setup line"):
        read_raw_log(path)
    with pytest.raises(FgposerError, match="exists"):
        RawLog(path, online)


@pytest.mark.parametrize("argv, says", [
    (["--replay", "REC", "--camera", "0"], "--replay plays a recording"),
    (["--lsl"], "needs --setup"),
    (["--camera", "0", "--setup", "REC"], "expected a source"),
    (["--udp-in", "127.0.0.1:0", "--setup", "REC", "--speed", "2"], "--speed: only for"),
])
def test_live_source_mistakes_are_one_line(argv, says, capsys):
    assert main(["live", *argv]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err


def test_camera_specs():
    from fgposer.errors import MissingFileError
    from fgposer.live.camera import parse_camera_spec

    assert parse_camera_spec("0") == 0
    assert parse_camera_spec("rtsp://10.0.0.2:554/stream") == "rtsp://10.0.0.2:554/stream"
    with pytest.raises(MissingFileError, match="no such video file"):
        parse_camera_spec("nothing.mp4")


@pytest.fixture(scope="module")
def small_video(tmp_path_factory):
    if not VIDEO.is_file() or not (MODELS / "movenet_lightning.onnx").is_file():
        pytest.skip(f"the Sports2D video ({VIDEO}) or the MoveNet model ({MODELS}) is not "
                    f"there (../shared beside the repository); this test needs both")
    import cv2

    path = tmp_path_factory.mktemp("video") / "walk.mp4"
    cap = cv2.VideoCapture(str(VIDEO))
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (320, 180))
    for _ in range(45):
        ok, frame = cap.read()
        out.write(cv2.resize(frame, (320, 180)))
    out.release()
    return path


def _camera(width, height):
    from fgposer.camera import Camera

    K = np.array([[300.0, 0, width / 2], [0, 300.0, height / 2], [0, 0, 1]])
    return Camera("cam0", width, height, K, np.zeros(5), np.eye(3), np.array([0, 0, 4.0]))


def test_a_video_file_as_a_camera(small_video):
    from fgposer.live.camera import CameraSource

    frames = []
    with CameraSource(str(small_video), _camera(320, 180), models_dir=MODELS) as source:
        deadline = time.monotonic() + 60
        while not source.done and time.monotonic() < deadline:
            frames += source.poll()
            time.sleep(0.01)
    assert source.error is None and len(frames) == 45
    t = np.array([f.t_s for f in frames])
    np.testing.assert_allclose(np.diff(t), 1 / 30.0, atol=1e-9)  # the file's own times
    arrival = np.array([f.arrival_s for f in frames])
    # played at its rate, not as fast as it goes: no frame is read before its time (a loaded
    # machine may read one late, and the next ones catch up)
    assert (arrival >= t - 1e-3).all() and arrival[-1] - arrival[0] > 0.9 * 44 / 30
    assert abs(arrival[0] - t[0]) < 0.1  # on this process's perf_counter clock
    assert all(f.kind == "keypoints" and f.a.shape == (17, 2) for f in frames)
    assert sum((f.b > 0).any() for f in frames) > 40  # the person is found


def test_a_camera_that_does_not_fit_its_calibration(small_video):
    from fgposer.live.camera import CameraSource

    with pytest.raises(FgposerError, match="320x180 frames.*calibrated for 640x360"):
        CameraSource(str(small_video), _camera(640, 360), models_dir=MODELS)
    with pytest.raises(FgposerError, match="OpenCV cannot open it"):
        CameraSource(97, _camera(640, 360), models_dir=MODELS)
