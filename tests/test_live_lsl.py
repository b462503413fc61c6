"""LSL IMU input (fgposer.live.lsl): both stream layouts, the clock, rejections and errors,
over loopback.

Every test names its streams with a fresh prefix, so that it sees no other test's streams
(nor anyone else's on the machine); every wait has a deadline (connecting takes about
0.7 s: the first clock offset). Waits are bounded, never timed: the bounds below are an
order of magnitude above what is expected, so that a loaded machine cannot fail them.
"""

import gc
import math
import sys
import time
import uuid

import numpy as np
import pytest

from fgposer.errors import FgposerError

pylsl = pytest.importorskip("pylsl")

from fgposer.live.lsl import LslImuOutlet, LslImuSource  # noqa: E402

DEADLINE_S = 3.0
RECONNECT_DEADLINE_S = 6.0
NON_BLOCKING_S = 1.0  # a poll while reconnecting returns, not waits the 2-4 s it takes
CLOCK_TOLERANCE_S = 0.005


@pytest.fixture
def prefix() -> str:
    return f"fgp{uuid.uuid4().hex[:10]}_"


def _quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _outlet(name, channels, *, channel_format=None, source_id=None):
    """A plain pylsl outlet: ``channels`` a list of labels, or a count (no labels)."""
    n = channels if isinstance(channels, int) else len(channels)
    info = pylsl.StreamInfo(name, "IMU", n, pylsl.IRREGULAR_RATE,
                            channel_format or pylsl.cf_float32,
                            name if source_id is None else source_id)
    if not isinstance(channels, int):
        info.set_channel_labels(channels)
    return pylsl.StreamOutlet(info)


def _collect(source, n, deadline_s=DEADLINE_S):
    out = []
    end = time.monotonic() + deadline_s
    while len(out) < n and time.monotonic() < end:
        out += source.poll()
        time.sleep(0.002)
    return out


def test_per_sensor_streams_with_7_and_4_channels(prefix):
    rng = np.random.default_rng(0)
    n = 20
    qa, qb = _quats(rng, n), _quats(rng, n)
    acc = rng.normal(scale=5.0, size=(n, 3))
    with LslImuOutlet(["a"], stream_prefix=prefix, rate_hz=100.0) as out_a, \
            LslImuOutlet(["b"], stream_prefix=prefix, acc=False) as out_b:
        with LslImuSource(["a", "b"], stream_prefix=prefix, resolve_timeout_s=3.0) as source:
            assert source.streams == {"a": prefix + "a", "b": prefix + "b"}
            # a: regular 100 Hz timestamps in the recent past; b: stamped as it is pushed
            t_a = pylsl.local_clock() - 0.5 + 0.01 * np.arange(n)
            t_b = []
            for k in range(n):
                out_a.push(t_a[k], {"a": qa[k]}, {"a": acc[k]})
                t_b.append(pylsl.local_clock())
                out_b.push(t_b[-1], {"b": qb[k]})
                time.sleep(0.001)
            got = _collect(source, 2 * n)
            assert not source.done
            assert source.counts == {"received": 2 * n, "rejected": 0, "lost": 0}
    assert len(got) == 2 * n
    assert [s.t_s for s in got] == sorted(s.t_s for s in got)
    a = [s for s in got if s.name == "a"]
    b = [s for s in got if s.name == "b"]
    assert len(a) == len(b) == n and all(s.kind == "imu" for s in got)
    np.testing.assert_allclose([s.a for s in a], qa, atol=1e-6)
    np.testing.assert_allclose([s.b for s in a], acc, atol=1e-5)
    np.testing.assert_allclose([s.a for s in b], qb, atol=1e-6)
    assert all(s.b is None for s in b)
    # on this machine's local_clock (clocksync, dejitter): what was pushed, within a few ms
    np.testing.assert_allclose([s.t_s for s in a], t_a, atol=CLOCK_TOLERANCE_S)
    np.testing.assert_allclose([s.t_s for s in b], t_b, atol=CLOCK_TOLERANCE_S)
    # local_clock is the clock of time.perf_counter, the clock of arrival_s
    assert all(0.0 <= s.arrival_s - s.t_s < 1.0 for s in b)


def test_multi_sensor_stream_with_shuffled_labels(prefix):
    rng = np.random.default_rng(1)
    quat_labels = {"a": ["a_qw", "a_qx", "a_qy", "a_qz"],
                   "b": ["b_QUAT_W", "b_quat_x", "b_quat_y", "b_quat_z"],
                   "c": ["c_qw", "c_qx", "c_qy", "c_qz"]}  # c: not asked for
    acc_labels = ["a_ax", "a_ay", "a_az"]
    labels = [*quat_labels["a"], *quat_labels["b"], *quat_labels["c"], *acc_labels, "battery"]
    labels = [labels[i] for i in rng.permutation(len(labels))]
    n = 10
    quats = {sensor: _quats(rng, n) for sensor in quat_labels}
    acc = rng.normal(size=(n, 3))
    outlet = _outlet(prefix + "all", labels, channel_format=pylsl.cf_double64)
    with LslImuSource(["a", "b"], stream_prefix=prefix, resolve_timeout_s=3.0) as source:
        assert source.streams == {"a": prefix + "all", "b": prefix + "all"}
        for k in range(n):
            value = {"battery": 0.5} | dict(zip(acc_labels, acc[k], strict=True))
            for sensor, names in quat_labels.items():
                value |= dict(zip(names, quats[sensor][k], strict=True))
            outlet.push_sample([value[label] for label in labels], pylsl.local_clock())
        got = _collect(source, 2 * n)
    del outlet
    assert sorted({s.name for s in got}) == ["a", "b"] and len(got) == 2 * n
    np.testing.assert_allclose([s.a for s in got if s.name == "a"], quats["a"], atol=1e-12)
    np.testing.assert_allclose([s.b for s in got if s.name == "a"], acc, atol=1e-12)
    np.testing.assert_allclose([s.a for s in got if s.name == "b"], quats["b"], atol=1e-12)
    assert all(s.b is None for s in got if s.name == "b")


def test_outlet_multi_sensor_stream_round_trip(prefix):
    rng = np.random.default_rng(2)
    sensors = ["L_foot", "R_foot"]
    q = _quats(rng, 4)
    with LslImuOutlet(sensors, stream_prefix=prefix, stream_name="imu") as outlet, \
            LslImuSource(sensors, stream_prefix=prefix, resolve_timeout_s=3.0) as source:
        t = pylsl.local_clock()
        outlet.push(t, {"L_foot": q[0], "R_foot": q[1]},
                    {"L_foot": [0.0, 0.0, 9.81], "R_foot": [1.0, 2.0, 3.0]})
        outlet.push(t + 0.01, {"L_foot": q[2], "R_foot": q[3]})  # no acc: NaN sent
        got = _collect(source, 4)
        with pytest.raises(FgposerError, match="needs every sensor"):
            outlet.push(t, {"L_foot": q[0]})
    assert [(s.name, s.b is None) for s in got] == [
        ("L_foot", False), ("R_foot", False), ("L_foot", True), ("R_foot", True)]
    np.testing.assert_allclose(np.array([s.a for s in got]), q, atol=1e-6)
    np.testing.assert_allclose(got[1].b, [1.0, 2.0, 3.0], atol=1e-6)


def test_missing_sensor_is_named_within_the_timeout(prefix):
    with LslImuOutlet(["a"], stream_prefix=prefix):
        start = time.monotonic()
        with pytest.raises(FgposerError) as err:
            LslImuSource(["a", "zz"], stream_prefix=prefix, resolve_timeout_s=1.0)
        assert time.monotonic() - start < 10.0  # the timeout holds (not a speed claim)
    text = str(err.value)
    assert "\n" not in text
    assert "sensor(s) zz within 1 s" in text
    assert f"'{prefix}<sensor>'" in text and "qw qx qy qz" in text
    assert f"'{prefix}a' (IMU, 7 ch)" in text


def test_bad_quaternions_are_counted_not_raised(prefix):
    good = np.array([1.0, 0.0, 0.0, 0.0])
    pushes = [
        (good, [0.0, 0.0, 9.81], True),
        ([math.nan, 0.0, 0.0, 0.0], None, False),
        ([0.0, 0.0, 0.0, 0.0], None, False),
        ([1.5, 0.0, 0.0, 0.0], None, False),  # norm beyond the tolerance
        ([math.inf, 0.0, 0.0, 0.0], None, False),
        ([1.005, 0.0, 0.0, 0.0], None, True),  # within: normalised; NaN acc: acc None
        (good, [math.nan, 0.0, 9.81], False),  # part of the acceleration
    ]
    with LslImuOutlet(["a"], stream_prefix=prefix) as outlet, \
            LslImuSource(["a"], stream_prefix=prefix, resolve_timeout_s=3.0) as source:
        t0 = pylsl.local_clock()
        for k, (quat, acc, _) in enumerate(pushes):
            outlet.push(t0 + 0.01 * k, {"a": quat}, None if acc is None else {"a": acc})
        got = []
        end = time.monotonic() + DEADLINE_S
        while sum(source.counts.values()) < len(pushes) and time.monotonic() < end:
            got += source.poll()
            time.sleep(0.002)
    kept = sum(ok for _, _, ok in pushes)
    assert source.counts == {"received": kept, "rejected": len(pushes) - kept, "lost": 0}
    assert len(got) == kept
    np.testing.assert_allclose(got[0].b, [0.0, 0.0, 9.81], atol=1e-6)
    np.testing.assert_allclose(got[1].a, good, atol=1e-12)
    assert got[1].b is None
    assert source.last_error.startswith("sensor a: ")


@pytest.mark.parametrize(("channels", "channel_format", "match"), [
    (5, None, r"'{p}a' \(IMU, 5 ch\): 5 channels; expected 4 channels qw qx qy qz, or 7"),
    (3, None, "3 channels"),
    (["x1", "x2", "x3", "x4"], None, "channel labels x1 x2 x3 x4; expected 4 channels"),
    (["qw", "qw", "qy", "qz"], None, "two channels for qw"),
    (["qw", "qx", "qy", "qz", "ax", "ay", ""], None, "6 channel labels for 7 channels"),
    (["qw", "qx", "qy", "qz", "ax", "ay", "qz"], None, "two channels for qz"),
    (4, pylsl.cf_string, "not float32 or double64"),
])
def test_a_stream_named_for_a_sensor_must_fit(prefix, channels, channel_format, match):
    outlet = _outlet(prefix + "a", channels, channel_format=channel_format)
    with pytest.raises(FgposerError, match=match.replace("{p}", prefix)):
        LslImuSource(["a"], stream_prefix=prefix, resolve_timeout_s=1.0)
    del outlet


def test_multi_sensor_stream_with_an_incomplete_sensor(prefix):
    outlet = _outlet(prefix + "all", ["a_qw", "a_qx", "a_qy", "a_ax", "b_qw"])
    with pytest.raises(FgposerError, match="sensor a: no channel for qz"):
        LslImuSource(["a"], stream_prefix=prefix, resolve_timeout_s=1.0)
    del outlet


def test_a_sensor_in_two_streams(prefix):
    with LslImuOutlet(["a"], stream_prefix=prefix), \
            LslImuOutlet(["a", "b"], stream_prefix=prefix, stream_name="all"):
        with pytest.raises(FgposerError, match="sensor a is in two streams"):
            LslImuSource(["a", "b"], stream_prefix=prefix, resolve_timeout_s=1.0)


def test_stream_type_filters(prefix):
    with LslImuOutlet(["a"], stream_prefix=prefix, stream_type="Orientation"):
        with pytest.raises(FgposerError, match=rf"of type IMU .*'{prefix}a' \(Orientation"):
            LslImuSource(["a"], stream_prefix=prefix, stream_type="IMU",
                         resolve_timeout_s=0.5)


def test_a_sender_that_restarts_is_reconnected(prefix):
    outlet = LslImuOutlet(["a"], stream_prefix=prefix)
    with LslImuSource(["a"], stream_prefix=prefix, resolve_timeout_s=3.0) as source:
        outlet.push(pylsl.local_clock(), {"a": [1.0, 0.0, 0.0, 0.0]})
        assert len(_collect(source, 1)) == 1
        outlet.close()
        gc.collect()
        outlet = LslImuOutlet(["a"], stream_prefix=prefix)  # the same source_id
        got = []
        end = time.monotonic() + RECONNECT_DEADLINE_S
        while not got and time.monotonic() < end:
            outlet.push(pylsl.local_clock(), {"a": [0.0, 1.0, 0.0, 0.0]})
            time.sleep(0.02)
            start = time.monotonic()
            got = source.poll()
            assert time.monotonic() - start < NON_BLOCKING_S  # while reconnecting, too
        assert got and not source.done and source.counts["lost"] == 0
        np.testing.assert_allclose(got[0].a, [0.0, 1.0, 0.0, 0.0])
    outlet.close()


def test_a_lost_stream_is_dropped_and_counted(prefix):
    outlet = _outlet(prefix + "a", 4, source_id="")  # no source_id: cannot be found again
    with LslImuSource(["a"], stream_prefix=prefix, resolve_timeout_s=3.0) as source:
        outlet.push_sample([1.0, 0.0, 0.0, 0.0], pylsl.local_clock())
        assert len(_collect(source, 1)) == 1
        del outlet
        gc.collect()
        end = time.monotonic() + DEADLINE_S
        while not source.counts["lost"] and time.monotonic() < end:
            assert source.poll() == []
            time.sleep(0.01)
        assert source.counts["lost"] == 1 and not source.done
        assert f"stream '{prefix}a' lost" in source.last_error
        assert source.poll() == []


def test_without_pylsl(monkeypatch):
    monkeypatch.setitem(sys.modules, "pylsl", None)
    with pytest.raises(FgposerError, match=r"--lsl: needs pylsl \(pip install 'fgposer\[lsl\]'\)"):
        LslImuSource(["a"])
    with pytest.raises(FgposerError, match="needs pylsl"):
        LslImuOutlet(["a"])


def test_fgposer_live_over_lsl_gives_the_poses_of_run(prefix, tmp_path):
    """A take's IMUs published as one LSL stream at 4x real time: `fgposer live --lsl`
    calibrates and estimates them as `run` does (imu-only; float32 channels)."""
    import subprocess

    from fgposer.estimator.methods import load_method
    from fgposer.estimator.run import Estimator
    from fgposer.imu import load_sensor_layout
    from fgposer.live.replay import setup_of
    from fgposer.recording import save_recording
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk

    walk = make_walk(WalkParams(duration_s=8.0))
    from fgposer.sim.noise import load_noise_profile

    rec = setup_of(simulate(walk, load_sensor_layout("sparse6"), [],
                            load_noise_profile("realistic"), 1).recording)
    save_recording(rec, tmp_path / "setup")
    sensors = list(rec.imus)
    t = rec.imus[sensors[0]].t_s
    # on a grid phase of the calibration's checks (every 0.5 s), as the take's own times
    t0 = 0.5 * math.ceil(pylsl.local_clock() / 0.5) + 1.0
    with LslImuOutlet(sensors, stream_name=prefix + "all") as outlet:
        proc = subprocess.Popen(
            [sys.executable, "-m", "fgposer", "live", "--lsl", prefix, "--setup",
             str(tmp_path / "setup"), "--method", "imu-only", "--idle-s", "1", "--no-rrd",
             "-o", str(tmp_path / "out")], stderr=subprocess.PIPE, text=True)
        try:
            line, end = "", time.monotonic() + 60
            while "LSL streams" not in line and time.monotonic() < end and proc.poll() is None:
                line = proc.stderr.readline()
            assert "LSL streams" in line, proc.stderr.read()
            start = time.monotonic()
            for i, t_i in enumerate(t):
                ahead = (t_i - t[0]) / 4.0 - (time.monotonic() - start)
                if ahead > 0:
                    time.sleep(ahead)
                outlet.push(t0 + t_i, {s: rec.imus[s].quat_wxyz[i] for s in sensors},
                            {s: rec.imus[s].acc_m_s2[i] for s in sensors})
            err = proc.communicate(timeout=120)[1]
        finally:
            proc.kill()
    assert proc.returncode == 0, err
    live = np.load(tmp_path / "out" / "poses.npz")
    direct = Estimator(rec, load_method("imu-only")).run()
    # liblsl's clock correction on loopback is tens of microseconds
    np.testing.assert_allclose(live["t_s"] - t0, direct.t_s, atol=1e-3)
    joints = live["joint_positions_world_online"]
    from fgposer.body import forward_kinematics

    truth = np.array([forward_kinematics(direct.skeleton, T, q).p_world_joint
                      for T, q in zip(direct.T_online, direct.q_online, strict=True)])
    # float32 channels and liblsl's clock correction move the samples a little; imu-only
    # dead reckoning carries that into the root (1-2 cm after 8 s), not into the pose
    local, local_run = joints - joints[:, :1], truth - truth[:, :1]
    assert np.abs(local - local_run).max() < 0.01
    assert np.abs(joints - truth).max() < 0.05
