"""The streaming estimator on replays: the same poses as `run`, a visible calibration state
machine on the buffered start, late samples and a sensor that stops survived."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from fgposer.errors import FgposerError
from fgposer.estimator.methods import load_method
from fgposer.estimator.run import Estimator
from fgposer.flags import Flag
from fgposer.imu import load_sensor_layout
from fgposer.live.online import LiveState
from fgposer.live.replay import online_estimator_for, replay, setup_of
from fgposer.recording import ImuStream, save_recording
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

DURATION_S = 12.0


@pytest.fixture(scope="module")
def rec():
    walk = make_walk(WalkParams(duration_s=DURATION_S))
    return simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                    load_noise_profile("realistic"), 3).recording


@pytest.fixture(scope="module")
def direct(rec):
    """``Estimator(rec, method).run()`` of each method, run once for the tests that compare a
    replay with it (the tests that use it share an xdist_group, so one worker runs it)."""
    runs = {}

    def get(name):
        if name not in runs:
            runs[name] = Estimator(rec, load_method(name)).run()
        return runs[name]
    return get


def _poses(poses, kind):
    by_frame = {p.frame: p for p in poses if p.kind == kind}
    return np.array([by_frame[f].T for f in range(len(by_frame))])


@pytest.mark.xdist_group("live_direct")
@pytest.mark.parametrize("name", ["fixed-lag", "full"])
def test_a_replay_gives_the_poses_of_run(rec, direct, name):
    method = load_method(name)
    online = online_estimator_for(rec, method)
    poses = replay(rec, online)
    assert [s for s, _, _ in online.state_changes] == [
        LiveState.HOLD_FOUND, LiveState.WAITING_FOR_STAMP, LiveState.RUNNING]
    calibrated_at = online.state_changes[-1][1]
    assert calibrated_at < DURATION_S - 4.0  # on the buffered start, not the whole take
    est = direct(name)  # run: calibrated on the start, as live
    assert est.calibration.report["calibrated_on_s"] == \
        online.calibration.report["calibrated_on_s"]
    T_on = _poses(poses, "online")
    assert T_on.shape == est.T_online.shape
    assert np.abs(T_on[:, :3, 3] - est.T_online[:, :3, 3]).max() < 1e-6
    if method.temporal:
        T_sm = _poses(poses, "smoothed")
        assert np.abs(T_sm[:, :3, 3] - est.T_smoothed[:, :3, 3]).max() < 1e-3
    # poses come out while the stream runs, not only at its end
    online_frames = [p for p in poses if p.kind == "online"]
    assert sum(not p.catch_up for p in online_frames) > 0.3 * len(online_frames)


def test_late_and_unknown_samples(rec):
    online = online_estimator_for(rec, load_method("full"))
    imu = rec.imus["pelvis"]
    online.push_imu("pelvis", imu.t_s[1], imu.quat_wxyz[1], imu.acc_m_s2[1])
    online.push_imu("pelvis", imu.t_s[0], imu.quat_wxyz[0], imu.acc_m_s2[0])  # out of order
    online.push_imu("pelvis", imu.t_s[1], imu.quat_wxyz[1], imu.acc_m_s2[1])  # repeated
    assert online.late_samples == 2
    assert online.poll() == []  # no hold yet: nothing, and no error
    with pytest.raises(FgposerError, match="unknown sensor 'nose'"):
        online.push_imu("nose", 0.0, [1, 0, 0, 0])


def test_a_sensor_that_stops_is_flagged_and_the_estimate_goes_on(rec):
    imu = rec.imus["l_forearm"]
    keep = imu.t_s < 8.0
    broken = replace(rec, imus={**rec.imus, "l_forearm": ImuStream(
        imu.segment, imu.t_s[keep], imu.quat_wxyz[keep], imu.acc_m_s2[keep])})
    online = online_estimator_for(broken, load_method("fixed-lag"))
    poses = replay(broken, online)
    est = online.to_estimate()
    assert np.isfinite(est.T_online).all()
    after = est.t_s > 8.2
    assert (est.flags[after] & Flag.SENSOR_MISSING).all()
    assert not (est.flags[(est.t_s > 3.0) & (est.t_s < 7.5)] & Flag.SENSOR_MISSING).any()
    # frames after the stop came out while the stream ran (the silent sensor was not
    # waited for), not only at its end
    live_after = [p for p in poses if p.kind == "online" and p.t_s > 8.2 and not p.catch_up]
    assert len(live_after) > 0


@pytest.mark.slow  # two 12 s takes through the command line (live, then run): ~45 s
def test_live_command_writes_what_run_writes(rec, tmp_path):
    save_recording(rec, tmp_path / "rec")
    done = subprocess.run(
        [sys.executable, "-m", "fgposer", "live", "--replay", str(tmp_path / "rec"),
         "--method", "full", "--no-rrd", "-o", str(tmp_path / "out"),
         "--report", str(tmp_path / "report.json")],
        capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for state in ("waiting_for_hold", "hold_found", "waiting_for_stamp", "running"):
        assert f"live: {state}" in done.stderr
    for name in ("poses.npz", "poses_online.csv", "frames.csv", "calibration.json"):
        assert (tmp_path / "out" / name).is_file()
    report = json.loads((tmp_path / "report.json").read_text())
    assert set(report) >= {"frames", "dropped_frames", "latency_ms_median", "latency_ms_p95",
                           "cpu_percent"}
    assert report["frames"] == len(rec.keypoints["cam0"].t_s) and report["dropped_frames"] == 0
    # `run` on the same take: the same calibration, the same online poses
    done = subprocess.run(
        [sys.executable, "-m", "fgposer", "run", str(tmp_path / "rec"), "--method", "full",
         "--no-rrd", "-o", str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    live_csv = np.genfromtxt(tmp_path / "out" / "poses_online.csv", delimiter=",", names=True)
    run_csv = np.genfromtxt(tmp_path / "run" / "poses_online.csv", delimiter=",", names=True)
    assert live_csv.dtype.names == run_csv.dtype.names and len(live_csv) == len(run_csv)
    for column in live_csv.dtype.names:
        if column.endswith(("_x", "_y", "_z")) or column.startswith("root"):
            assert np.nanmax(np.abs(live_csv[column] - run_csv[column])) < 1e-3, column
    bad = subprocess.run([sys.executable, "-m", "fgposer", "live"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "--replay" in bad.stderr


@pytest.mark.slow  # a 12 s take through `fgposer live` in a subprocess: ~25 s
def test_live_sends_every_pose_over_udp(rec, tmp_path):
    """A listener on 127.0.0.1 gets the hello, every state and every online pose, each valid
    against the schema (fgposer.live.udp)."""
    import time

    from fgposer.live.udp import UdpReceiver

    save_recording(rec, tmp_path / "rec")
    with UdpReceiver("127.0.0.1", 0) as rx:
        host, port = rx.address
        proc = subprocess.Popen(
            [sys.executable, "-m", "fgposer", "live", "--replay", str(tmp_path / "rec"),
             "--method", "full", "--udp", f"{host}:{port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        got, deadline = [], time.monotonic() + 300
        while time.monotonic() < deadline:
            got += rx.poll(timeout_s=0.05)
            if proc.poll() is not None:
                got += rx.poll(timeout_s=0.2)
                break
        assert proc.wait(timeout=10) == 0, proc.stderr.read()
        assert rx.rejected == 0, rx.last_error
    kinds = [m["type"] for m in got]
    assert kinds[0] == "hello"
    states = [m["state"] for m in got if m["type"] == "status"]
    assert states == ["hold_found", "waiting_for_stamp", "running"]
    frames = sorted(m["frame"] for m in got if m["type"] == "pose" and m["kind"] == "online")
    assert frames == list(range(len(rec.keypoints["cam0"].t_s)))


@pytest.mark.xdist_group("live_direct")
def test_the_camera_goes_out_and_comes_back(rec, direct):
    """While the camera is out the frames go on at its rate from the IMUs alone (flagged
    no_keypoints), and its frames are used again when it is back."""
    track = rec.keypoints["cam0"]
    out = (track.t_s > 7.0) & (track.t_s < 8.5)
    from fgposer.recording import KeypointTrack

    gappy = replace(rec, keypoints={"cam0": KeypointTrack(
        track.layout, track.names, track.t_s[~out], track.uv_px[~out], track.conf[~out])})
    online = online_estimator_for(gappy, load_method("fixed-lag"))
    poses = replay(gappy, online)
    est = online.to_estimate()
    assert online.synthetic_frames > 0.8 * out.sum()
    np.testing.assert_allclose(np.diff(est.t_s), np.diff(track.t_s).mean(), rtol=1e-6)
    blind = (est.t_s > 7.35) & (est.t_s < 8.5)
    assert (est.flags[blind] & Flag.NO_KEYPOINTS).all()
    assert np.isfinite(est.T_online).all()
    direct = direct("fixed-lag")
    np.testing.assert_allclose(est.t_s, direct.t_s, atol=1e-6)  # the same frames
    back = est.t_s > 9.0  # as often without detections as the camera was all along
    np.testing.assert_array_equal(est.flags[back] & Flag.NO_KEYPOINTS,
                                  direct.flags[back] & Flag.NO_KEYPOINTS)
    # the IMU-only stretch drifts a little, and the camera pulls it back
    after = (est.t_s > 10.0)
    err = np.linalg.norm(est.T_online[after, :3, 3] - direct.T_online[after, :3, 3], axis=1)
    assert np.median(err) < 0.05
    assert any(p.t_s > 7.5 and p.t_s < 8.4 and not p.catch_up for p in poses
               if p.kind == "online")  # estimated while the camera was out, not at the end


def test_a_sensor_gap_and_a_burst_of_late_packets(rec):
    imu = rec.imus["r_shank"]
    gap = (imu.t_s > 7.0) & (imu.t_s < 7.5)
    gappy = replace(rec, imus={**rec.imus, "r_shank": ImuStream(
        imu.segment, imu.t_s[~gap], imu.quat_wxyz[~gap], imu.acc_m_s2[~gap])})
    online = online_estimator_for(gappy, load_method("full"))
    late = {"sent": False}

    def burst(pose) -> None:  # at 9 s, a burst of 30 old pelvis packets arrives again
        if pose.kind == "online" and pose.t_s > 9.0 and not late["sent"]:
            late["sent"] = True
            pelvis = rec.imus["pelvis"]
            for i in range(100, 130):
                online.push_imu("pelvis", pelvis.t_s[i], pelvis.quat_wxyz[i],
                                pelvis.acc_m_s2[i])

    replay(gappy, online, on_pose=burst)
    est = online.to_estimate()
    assert online.late_samples == 30
    assert (est.flags & Flag.LATE_DATA).sum() >= 1
    missing = (est.flags & Flag.SENSOR_MISSING) != 0
    assert missing[(est.t_s > 7.1) & (est.t_s < 7.4)].all()
    assert not missing[(est.t_s > 8.0)].any()  # the sensor is back
    assert np.isfinite(est.T_online).all()


def _push_with_clock(rec, online, clock) -> None:
    """Push every sample in the order they were taken, each stamped ``clock(kind, t, name)``:
    a source's clock that steps while the samples keep coming at their rate."""
    from fgposer.live.replay import events

    for n, (t, kind, name, i) in enumerate(events(rec)):
        if kind == "imu":
            imu = rec.imus[name]
            online.push_imu(name, clock(kind, t, name), imu.quat_wxyz[i], imu.acc_m_s2[i])
        else:
            track = rec.keypoints[name]
            online.push_keypoints(name, clock(kind, t, name), track.uv_px[i],
                                  track.conf[i])
        if n % 14 == 0:
            online.poll()
    online.finish()


@pytest.mark.xdist_group("live_direct")
@pytest.mark.parametrize("stream, step_s, at_s", [("keypoints", 1.0, 8.0),
                                                  ("imu", -3.0, 7.0)])
def test_a_clock_step_is_found_flagged_and_re_timed(rec, direct, stream, step_s, at_s):
    """The camera's clock jumps 1 s ahead, or the IMU system's 3 s back (an NTP step, a
    device reset): each stream is re-timed by the step, the frame after it is flagged
    clock_step, and the poses go on as without it."""
    online = online_estimator_for(rec, load_method("fixed-lag"))
    _push_with_clock(rec, online,
                     lambda kind, t, _: t + step_s if kind == stream and t >= at_s else t)
    steps = online.clock_steps
    streams = set(rec.keypoints) if stream == "keypoints" else set(rec.imus)
    assert {name for name, _, _ in steps} == streams  # each stream once
    assert len(steps) == len(streams)
    np.testing.assert_allclose([s for _, _, s in steps], step_s, atol=0.05)
    est = online.to_estimate()
    assert (est.flags & Flag.CLOCK_STEP).sum() >= 1
    assert np.isfinite(est.T_online).all()
    assert not (est.flags[est.t_s > at_s + 1.0] & Flag.SENSOR_MISSING).any()
    direct = direct("fixed-lag")
    # while a jump waits to be confirmed the stream is out (a camera's frames go on at its
    # rate from the IMUs): about the same frames, and the same poses after it
    assert abs(len(est.t_s) - len(direct.t_s)) <= 1
    after = est.t_s > at_s + 1.5
    j = np.searchsorted(direct.t_s, est.t_s[after] - 1e-6)
    np.testing.assert_allclose(direct.t_s[j], est.t_s[after], atol=1e-6)
    err = np.linalg.norm(est.T_online[after, :3, 3] - direct.T_online[j, :3, 3], axis=1)
    assert np.median(err) < 0.02


def test_a_stray_timestamp_is_not_a_clock_step(rec):
    """One packet stamped 100 s ahead (a corrupt timestamp): held, then dropped as late when
    its stream goes on from where it was; no step, nothing missing."""
    online = online_estimator_for(rec, load_method("full"))
    pelvis = rec.imus["pelvis"]
    stray = pelvis.t_s[np.searchsorted(pelvis.t_s, 8.0)]
    _push_with_clock(rec, online,
                     lambda kind, t, name: t + 100.0 if (name, t) == ("pelvis", stray) else t)
    assert online.clock_steps == [] and online.late_samples == 1
    est = online.to_estimate()
    assert not (est.flags[est.t_s > 8.2] & Flag.SENSOR_MISSING).any()


@pytest.mark.slow  # a 12 s take sent over UDP at 4x real time to `fgposer live`: ~40 s
def test_samples_over_udp_give_the_poses_of_run(rec, tmp_path):
    """`fgposer live --udp-in`: the take sent as imu/keypoints JSON lines over 127.0.0.1
    (paced at 4x real time) gives the poses a replay gives."""
    import time

    from fgposer.live.replay import events
    from fgposer.live.udp import UdpSender, imu_message, keypoints_message

    save_recording(rec, tmp_path / "rec")
    proc = subprocess.Popen(
        [sys.executable, "-m", "fgposer", "live", "--udp-in", "127.0.0.1:0", "--setup",
         str(tmp_path / "rec"), "--method", "full", "--idle-s", "1", "--no-rrd",
         "-o", str(tmp_path / "out")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        line = ""
        deadline = time.monotonic() + 60
        while "listening on" not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        port = int(line.rsplit(":", 1)[1])
        start = time.monotonic()
        with UdpSender("127.0.0.1", port) as tx:
            for t, kind, name, i in events(rec):
                ahead = (t - rec.keypoints["cam0"].t_s[0]) / 4.0 - (time.monotonic() - start)
                if ahead > 0:
                    time.sleep(ahead)
                if kind == "imu":
                    imu = rec.imus[name]
                    tx.send(imu_message(name, t, imu.quat_wxyz[i], imu.acc_m_s2[i]))
                else:
                    track = rec.keypoints[name]
                    tx.send(keypoints_message(name, t, track.uv_px[i], track.conf[i],
                                              track.layout))
        out, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "unknown 0" in err and "UdpSource.rejected 0" in err
    poses = np.load(tmp_path / "out" / "poses.npz")
    # the setup's own events (hold, stamp) are not this take's: the hold is detected
    direct = Estimator(setup_of(rec), load_method("full")).run()
    assert len(poses["t_s"]) == len(direct.t_s)
    assert np.abs(poses["T_world_pelvis_online"][:, :3, 3] - direct.T_online[:, :3, 3]).max() \
        < 1e-3
