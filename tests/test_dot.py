"""Movella DOT CSV exports: round trips through the test writer, clocks, gaps, errors."""

import numpy as np
import pytest
from write_dot import (
    GRAVITY_M_S2,
    random_quaternions,
    rotation_matrices,
    write_dot_csv,
)

from fgposer.io.dot import CLOCK_WRAP_S, read_dot_csv, read_dot_folder
from fgposer.io.imu_files import ImuFileError

RATE_HZ = 60.0


def motion(seed: int, n: int = 120):
    """n samples at 60 Hz: random orientations and specific forces around 1 g."""
    rng = np.random.default_rng(seed)
    t_s = np.arange(n) / RATE_HZ
    acc = rng.normal(scale=3.0, size=(n, 3)) + [0.0, 0.0, GRAVITY_M_S2]
    return t_s, random_quaternions(rng, n), acc


def same_rotation(q_read, q_true, tol=1e-5):
    """Quaternions equal up to sign."""
    err = np.minimum(np.linalg.norm(q_read - q_true, axis=1),
                     np.linalg.norm(q_read + q_true, axis=1))
    assert err.max() < tol, err.max()


@pytest.mark.parametrize("style", ["app", "sdk", "plain"])
def test_quaternion_free_acc_round_trip(tmp_path, style):
    t_s, q, acc = motion(0)
    path = write_dot_csv(tmp_path / "s.csv", t_s, q, acc, device_tag="LFemur",
                         first_time_us=1_000_000, style=style)
    s = read_dot_csv(path)
    assert s.sensor_id == "LFemur"
    assert s.rate_hz == RATE_HZ
    assert s.clock_wrap_s == CLOCK_WRAP_S == 2**32 / 1e6
    assert s.dropped_samples == 0
    np.testing.assert_allclose(s.t_s, 1.0 + t_s, atol=1e-6)  # not shifted to 0
    same_rotation(s.quat_wxyz, q)
    np.testing.assert_allclose(s.acc_m_s2, acc, atol=1e-4)
    assert any("FreeAcc" in note for note in s.notes)


def test_euler_round_trip(tmp_path):
    t_s, q, acc = motion(1)
    s = read_dot_csv(write_dot_csv(tmp_path / "s.csv", t_s, q, acc, euler=True))
    same_rotation(s.quat_wxyz, q)
    np.testing.assert_allclose(s.acc_m_s2, acc, atol=1e-4)
    assert any("Euler" in note for note in s.notes)


def test_euler_is_roll_pitch_yaw_about_fixed_axes(tmp_path):
    """Euler (90, 0, 0): the sensor rolled about x, its y axis now points up."""
    path = tmp_path / "s.csv"
    path.write_text("PacketCounter,SampleTimeFine,Euler_X,Euler_Y,Euler_Z\n"
                    "1,100,90.0,0.0,0.0\n2,16767,0.0,0.0,90.0\n")
    R = rotation_matrices(read_dot_csv(path).quat_wxyz)
    np.testing.assert_allclose(R[0] @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # roll: y -> up
    np.testing.assert_allclose(R[1] @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # yaw: x -> north


def test_acc_preferred_over_free_acc(tmp_path):
    """With both, Acc is used: FreeAcc written with a wrong gravity would be 0.81 m/s² off."""
    t_s, q, acc = motion(2)
    path = write_dot_csv(tmp_path / "s.csv", t_s, q, acc, acc_kind="both",
                         dot_gravity_m_s2=9.0)
    np.testing.assert_allclose(read_dot_csv(path).acc_m_s2, acc, atol=1e-5)


def test_no_acceleration(tmp_path):
    t_s, q, acc = motion(3)
    s = read_dot_csv(write_dot_csv(tmp_path / "s.csv", t_s, q, acc, acc_kind=None))
    assert s.acc_m_s2 is None
    assert any("no Acc" in note for note in s.notes)


@pytest.mark.parametrize("acc_kind", ["free", "sensor"])
@pytest.mark.parametrize("euler", [False, True])
def test_at_rest_reads_g_up(tmp_path, acc_kind, euler):
    """A sensor at rest: f = R^T (0, 0, g), i.e. +9.81 along whichever of its axes is up."""
    rng = np.random.default_rng(4)
    q = np.vstack([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],  # level; upside down (x by pi)
                   random_quaternions(rng, 4)])
    f = np.einsum("nji,j->ni", rotation_matrices(q), [0.0, 0.0, GRAVITY_M_S2])
    s = read_dot_csv(write_dot_csv(tmp_path / "s.csv", np.arange(6) / RATE_HZ, q, f,
                                   acc_kind=acc_kind, euler=euler))
    np.testing.assert_allclose(s.acc_m_s2[0], [0, 0, 9.81], atol=1e-5)
    np.testing.assert_allclose(s.acc_m_s2[1], [0, 0, -9.81], atol=1e-5)
    world = np.einsum("nij,nj->ni", rotation_matrices(s.quat_wxyz), s.acc_m_s2)
    np.testing.assert_allclose(world, np.tile([0, 0, 9.81], (6, 1)), atol=1e-4)


def test_free_acc_round_trips_whatever_gravity_the_dot_removed(tmp_path):
    """FreeAcc written with g_DOT = 9.8127: the estimator's 9.81 gives back FreeAcc exactly, and
    the specific force differs from the true one by (9.81 - g_DOT) along up."""
    t_s, q, acc = motion(5)
    g_dot = 9.8127
    s = read_dot_csv(write_dot_csv(tmp_path / "s.csv", t_s, q, acc, dot_gravity_m_s2=g_dot))
    R = rotation_matrices(q)
    free_written = np.einsum("nij,nj->ni", R, acc) - [0, 0, g_dot]
    free_estimator = np.einsum("nij,nj->ni", R, s.acc_m_s2) - [0, 0, GRAVITY_M_S2]
    np.testing.assert_allclose(free_estimator, free_written, atol=1e-4)
    np.testing.assert_allclose(s.acc_m_s2 - acc, (GRAVITY_M_S2 - g_dot) * R[:, 2, :],
                               atol=1e-4)


def test_sample_time_fine_wraps_at_2_32_us(tmp_path):
    t_s, q, acc = motion(6, n=300)  # 5 s, starting 1 s before the wrap
    first = 2**32 - 1_000_000
    path = write_dot_csv(tmp_path / "s.csv", t_s, q, acc, first_time_us=first)
    raw = [int(line.split(",")[1]) for line in path.read_text().splitlines()[12:]]
    assert max(raw) > 2**32 - 20_000 and min(raw) < 20_000  # the file did wrap
    s = read_dot_csv(path)
    np.testing.assert_allclose(s.t_s, first / 1e6 + t_s, atol=1e-6)
    np.testing.assert_allclose(np.diff(s.t_s), 1 / RATE_HZ, atol=1e-6)
    assert s.dropped_samples == 0


@pytest.mark.parametrize("packet_counter", [True, False])
def test_dropped_packets_stay_gaps(tmp_path, packet_counter):
    t_s, q, acc = motion(7, n=200)
    drop = np.r_[10, 50:53, 120:127]  # 11 dropped in 3 gaps
    keep = np.setdiff1d(np.arange(200), drop)
    path = write_dot_csv(tmp_path / "s.csv", t_s[keep], q[keep], acc[keep],
                         packet_counter=packet_counter, output_rate=False)
    s = read_dot_csv(path)
    assert s.dropped_samples == 11
    assert len(s.t_s) == len(keep)  # nothing filled in
    np.testing.assert_allclose(s.t_s - s.t_s[0], t_s[keep], atol=1e-6)
    assert s.rate_hz == RATE_HZ  # from the clock, not lengthened by the gaps
    same_rotation(s.quat_wxyz, q[keep])


def test_packet_counter_16_bit_wrap_and_a_long_gap(tmp_path):
    """The counter wraps at 2**16 inside a gap; a gap of 70000 packets (19.4 min) hides a whole
    wrap of the counter, which the clock reveals."""
    k = np.r_[0:40, 45:70, 70_070:70_105]  # 5 then 70000 packets missing
    t_s = k / RATE_HZ
    rng = np.random.default_rng(8)
    q, acc = random_quaternions(rng, len(k)), rng.normal(size=(len(k), 3))
    path = write_dot_csv(tmp_path / "s.csv", t_s, q, acc, first_counter=65_500)
    s = read_dot_csv(path)
    assert s.dropped_samples == 5 + 70_000
    np.testing.assert_allclose(s.t_s - s.t_s[0], t_s, atol=1e-6)


def test_renormalises_within_tolerance_refuses_beyond(tmp_path):
    t_s, q, acc = motion(9, n=20)
    q_off = q.copy()
    q_off[3] *= 1.005
    s = read_dot_csv(write_dot_csv(tmp_path / "a.csv", t_s, q_off, acc, decimals=8))
    np.testing.assert_allclose(np.linalg.norm(s.quat_wxyz, axis=1), 1.0, atol=1e-12)
    same_rotation(s.quat_wxyz, q)
    assert any("renormalised 1 quaternions" in note for note in s.notes)
    q_off[3] *= 1.05
    path = write_dot_csv(tmp_path / "b.csv", t_s, q_off, acc)
    with pytest.raises(ImuFileError, match=r"b\.csv: line 16: Quat_W\.\.Quat_Z: expected a unit"):
        read_dot_csv(path)


def test_bad_cell_names_line_and_column(tmp_path):
    t_s, q, acc = motion(10, n=10)
    path = write_dot_csv(tmp_path / "s.csv", t_s, q, acc)
    lines = path.read_text().splitlines()
    cells = lines[15].split(",")
    cells[3] = "n/a"  # Quat_X
    lines[15] = ",".join(cells)
    path.write_text("\n".join(lines))
    with pytest.raises(ImuFileError, match=r"s\.csv: line 16, column 'Quat_X': expected a "
                                           r"number, got 'n/a'"):
        read_dot_csv(path)


def test_missing_orientation_lists_the_header(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("PacketCounter,SampleTimeFine,FreeAcc_X,FreeAcc_Y,FreeAcc_Z\n1,0,0,0,0\n")
    with pytest.raises(ImuFileError, match=r"s\.csv: no orientation: .*Euler_Z; the header "
                                           r"has: PacketCounter, SampleTimeFine, FreeAcc_X"):
        read_dot_csv(path)


def test_no_header(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("DeviceTag:,x\nPacketCounter,Quat_W\n1,1\n")
    with pytest.raises(ImuFileError, match="no header line"):
        read_dot_csv(path)


def test_time_not_increasing(tmp_path):
    t_s, q, acc = motion(11, n=10)
    t_s[5] = t_s[4]
    path = write_dot_csv(tmp_path / "s.csv", t_s, q, acc, packet_counter=False)
    with pytest.raises(ImuFileError, match=r"column 'SampleTimeFine': time does not increase "
                                           r"between lines 17 and 18"):
        read_dot_csv(path)


def test_sensor_id_tag_then_mac_then_stem(tmp_path):
    t_s, q, acc = motion(12, n=5)
    both = write_dot_csv(tmp_path / "a.csv", t_s, q, acc, device_tag="Pelvis",
                         mac_address="D4:CA:6E:F1:78:60")
    mac = write_dot_csv(tmp_path / "b.csv", t_s, q, acc, device_tag=None,
                        mac_address="D4:CA:6E:F1:78:60", style="plain")
    neither = write_dot_csv(tmp_path / "c_D4CA6EF17860.csv", t_s, q, acc, device_tag=None,
                            style="none")
    assert read_dot_csv(both).sensor_id == "Pelvis"
    assert read_dot_csv(mac).sensor_id == "D4:CA:6E:F1:78:60"
    s = read_dot_csv(neither)
    assert s.sensor_id == "c_D4CA6EF17860"
    assert s.rate_hz == RATE_HZ  # no metadata: from the clock (16667 µs steps -> 60 Hz)


def test_header_rate_kept_and_disagreement_noted(tmp_path):
    t_s, q, acc = motion(13, n=30)
    s = read_dot_csv(write_dot_csv(tmp_path / "s.csv", 2 * t_s, q, acc, packet_counter=False))
    assert s.rate_hz == RATE_HZ
    assert any("disagrees" in note for note in s.notes)


def test_recording_export_drops_the_leading_zero_acc_packet(tmp_path):
    """As the DOT's recording exports (firmware 1.6) start: packet 0 has Acc = Gyr = 0."""
    path = tmp_path / "bei_D4CA6EF17860_20210830_170505.csv"
    path.write_text(
        "sep=,\nDeviceTag:,bei\nFirmwareVersion:,1.6.0\nAppVersion:,2021.0\n"
        "StartTime: ,2021-08-30_17:05:05_000 GMT+8\n© Xsens Technologies B. V. 2005-2021\n\n"
        "PacketCounter,SampleTimeFine,Euler_X,Euler_Y,Euler_Z,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,"
        "Gyr_Z\n"
        "0,2974023062,-179.98,-0.25,-136.18,0.000,0.000,0.000,0.000,0.000,0.000\n"
        "1,2974031395,-179.99,-0.24,-136.18,0.060,0.016,-9.653,0.022,0.240,0.049\n"
        "2,2974039728,-179.99,-0.24,-136.18,0.053,0.018,-9.634,0.247,0.174,0.161\n"
        "3,2974048061,-179.99,-0.26,-136.16,0.046,0.026,-9.652,0.205,0.198,0.173\n")
    s = read_dot_csv(path)
    assert s.sensor_id == "bei"
    assert len(s.t_s) == 3 and s.t_s[0] == 2974031395 / 1e6
    assert s.rate_hz == 120.0  # 8333 µs steps
    np.testing.assert_allclose(s.acc_m_s2[0], [0.060, 0.016, -9.653])
    assert any("leading" in note for note in s.notes)
    world = rotation_matrices(s.quat_wxyz[:1]) @ s.acc_m_s2[0]  # upside down: +g up
    assert world[0, 2] > 9.6


def test_folder(tmp_path):
    t_s, q, acc = motion(14, n=10)
    write_dot_csv(tmp_path / "x.csv", t_s, q, acc, device_tag="Pelvis")
    write_dot_csv(tmp_path / "y.csv", t_s, q, acc, device_tag="LFemur")
    (tmp_path / "notes.txt").write_text("not a sensor")
    sensors = read_dot_folder(tmp_path)
    assert sorted(sensors) == ["LFemur", "Pelvis"]
    assert sensors["Pelvis"].path.name == "x.csv"
    write_dot_csv(tmp_path / "z.csv", t_s, q, acc, device_tag="Pelvis")
    with pytest.raises(ImuFileError, match=r"x\.csv and z\.csv both have sensor id 'Pelvis'"):
        read_dot_folder(tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImuFileError, match=r"no \*\.csv files"):
        read_dot_folder(tmp_path / "empty")
