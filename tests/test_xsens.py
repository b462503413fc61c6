"""Xsens MT Manager .txt reader: round trips through write_xsens, the clocks (16-bit wrap,
lost packets, SampleTimeFine), the three orientation formats, errors, and the OpenSense
example recording."""

import re

import numpy as np
import pytest
from conftest import SHARED_DATA
from write_xsens import (
    quat_to_matrix,
    random_quaternions,
    same_up_to_sign,
    write_xsens_txt,
)

from fgposer.constants import GRAVITY_M_S2
from fgposer.io.imu_files import ImuFileError
from fgposer.io.xsens import read_xsens_folder, read_xsens_txt

IMU_DATA = SHARED_DATA / "opensense" / "IMUData"
RATE_HZ = 100.0
FIRST_LINE = 7  # five '//' lines and the column names come first
STEM = "MT_012005D6_009-001_00B42268"


def _take(seed: int, n: int = 30):
    """(t_s, quat_wxyz, acc_m_s2) of n random samples at RATE_HZ."""
    rng = np.random.default_rng(seed)
    return np.arange(n) / RATE_HZ, random_quaternions(rng, n), rng.normal(0.0, 5.0, (n, 3))


def _edit_cell(path, line: int, column: str, value: str) -> None:
    """Set one cell (1-based file line, column by name) of a written export."""
    lines = path.read_text().split("\n")
    col = lines[FIRST_LINE - 2].split("\t").index(column)
    cells = lines[line - 1].split("\t")
    cells[col] = value
    lines[line - 1] = "\t".join(cells)
    path.write_text("\n".join(lines))


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("orientation", ["matrix", "quat", "euler"])
def test_round_trip(tmp_path, orientation):
    t, q, acc = _take(0)
    path = write_xsens_txt(tmp_path / f"{STEM}.txt", t, q, acc, RATE_HZ, first_packet=472,
                           orientation=orientation)
    s = read_xsens_txt(path)
    assert s.sensor_id == "00B42268" and s.path == path
    np.testing.assert_allclose(s.t_s, (472 + np.arange(len(t))) / RATE_HZ, atol=1e-12)
    assert same_up_to_sign(s.quat_wxyz, q) < 1e-5
    np.testing.assert_allclose(s.acc_m_s2, acc, atol=5.1e-7)  # six decimals
    assert s.rate_hz == RATE_HZ and s.dropped_samples == 0
    assert s.clock_wrap_s == pytest.approx(65536 / RATE_HZ)


def test_matrix_quat_euler_agree(tmp_path):
    t, q, acc = _take(1, n=200)
    read = {}
    for orientation in ("matrix", "quat", "euler"):
        path = write_xsens_txt(tmp_path / f"{orientation}_0001.txt", t, q, acc, RATE_HZ,
                               orientation=orientation)
        read[orientation] = read_xsens_txt(path).quat_wxyz
    assert same_up_to_sign(read["matrix"], read["quat"]) < 1e-5
    assert same_up_to_sign(read["euler"], read["quat"]) < 1e-5


# Two rows of a real MT Manager 2022.2 export that lists all three orientation formats
# (OpenSim's test file MT2022_ACC_GYRO_ROT_ALL_TAB_NAN_00B42D4B.txt, Apache-2.0; gyroscope
# columns left out). The yaw is -116°, so Mat[2][1] = sin(yaw) and Mat[1][2] = -sin(yaw).
MT2022_COLUMNS = ("PacketCounter Acc_X Acc_Y Acc_Z Quat_q0 Quat_q1 Quat_q2 Quat_q3 Roll Pitch "
                  "Yaw Mat[1][1] Mat[2][1] Mat[3][1] Mat[1][2] Mat[2][2] Mat[3][2] Mat[1][3] "
                  "Mat[2][3] Mat[3][3]").split()
MT2022_ROWS = (
    "51401 0.057993 0.007234 9.938693 -0.529132 0.004542 0.002450 0.848524 -0.037216 "
    "-0.590159 -116.105209 -0.439997 -0.897940 0.010300 0.897984 -0.440027 -0.000650 "
    "0.005116 0.008963 0.999947",
    "51402 0.040451 0.014429 9.928879 -0.529135 0.004544 0.002463 0.848522 -0.036075 "
    "-0.591142 -116.104805 -0.439991 -0.897943 0.010317 0.897988 -0.440020 -0.000630 "
    "0.005105 0.008988 0.999947",
)


@pytest.mark.parametrize("group", ["Quat", "Mat", "Roll Pitch Yaw"])
def test_real_export_formats_agree(tmp_path, group):
    """Each format alone, read from a real export, gives its Quat_q* (independent of our
    writer: checks the Mat layout and the Euler order)."""
    keep = [i for i, c in enumerate(MT2022_COLUMNS)
            if not c.startswith(("Quat", "Mat", "Roll", "Pitch", "Yaw"))
            or c.startswith(tuple(group.split()))]
    rows = [r.split() for r in MT2022_ROWS]
    text = ["// Update Rate: 100.0Hz", "\t".join(MT2022_COLUMNS[i] for i in keep)]
    text += ["\t".join(r[i] for i in keep) for r in rows]
    path = tmp_path / "MT2022_00B42D4B.txt"
    path.write_text("\n".join(text) + "\n")
    s = read_xsens_txt(path)
    quat_in_file = np.array([[float(v) for v in r[4:8]] for r in rows])
    assert same_up_to_sign(s.quat_wxyz, quat_in_file) < 2e-6
    up = np.einsum("nij,nj->ni", quat_to_matrix(s.quat_wxyz), s.acc_m_s2)
    np.testing.assert_allclose(up, [[0, 0, 9.939], [0, 0, 9.929]], atol=0.06)


def test_columns_read_by_name(tmp_path):
    """Shuffled columns (a Mat column moved to the front) read the same."""
    t, q, acc = _take(2)
    path = write_xsens_txt(tmp_path / "a_0001.txt", t, q, acc, RATE_HZ)
    lines = path.read_text().splitlines()
    for i in range(5, len(lines)):
        cells = lines[i].split("\t")
        lines[i] = "\t".join([cells[-4], *cells[:-4], *cells[-3:]])
    shuffled = tmp_path / "b_0001.txt"
    shuffled.write_text("\n".join(lines) + "\n")
    assert shuffled.read_text().splitlines()[5].startswith("Mat[3][2]\tPacketCounter")
    np.testing.assert_array_equal(read_xsens_txt(shuffled).quat_wxyz,
                                  read_xsens_txt(path).quat_wxyz)


def test_free_acc_becomes_specific_force(tmp_path):
    t, q, acc = _take(3)
    path = write_xsens_txt(tmp_path / "free_0001.txt", t, q, acc, RATE_HZ, free_acc=True)
    s = read_xsens_txt(path)
    np.testing.assert_allclose(s.acc_m_s2, acc, atol=3e-5)  # rounded matrix x |a + g|
    assert any("FreeAcc_E" in n for n in s.notes)


def test_ned_world_is_turned_z_up(tmp_path):
    """A sensor lying flat in an NED export (R_ned_sensor = I, z down) reads +g along its own
    -z; in our z-up world that must point up."""
    n = 5
    q_ned = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    acc = np.tile([0.0, 0.0, -GRAVITY_M_S2], (n, 1))
    path = write_xsens_txt(tmp_path / "ned_0001.txt", np.arange(n) / RATE_HZ, q_ned, acc,
                           RATE_HZ)
    path.write_text("// Coordinate system: NED\n" + path.read_text())
    s = read_xsens_txt(path)
    up = np.einsum("nij,nj->ni", quat_to_matrix(s.quat_wxyz), s.acc_m_s2)
    np.testing.assert_allclose(up, np.tile([0, 0, GRAVITY_M_S2], (n, 1)), atol=1e-6)
    plain = path.read_text().replace("// Coordinate system: NED\n", "")
    path.write_text(plain)
    up_unturned = np.einsum("nij,nj->ni", quat_to_matrix(read_xsens_txt(path).quat_wxyz),
                            acc)
    assert up_unturned[0, 2] < 0  # the same file read as ENU has gravity pointing down


# --------------------------------------------------------------------------- clocks


def test_packet_counter_wraps_at_16_bits(tmp_path):
    t, q, acc = _take(4, n=20)
    path = write_xsens_txt(tmp_path / "wrap_0001.txt", t, q, acc, RATE_HZ, first_packet=65530)
    assert "\n00000\t" in path.read_text()  # the counter did wrap in the file
    s = read_xsens_txt(path)
    np.testing.assert_allclose(s.t_s, (65530 + np.arange(20)) / RATE_HZ, atol=1e-12)
    assert s.dropped_samples == 0


@pytest.mark.parametrize("first_packet, drop, dropped", [
    (472, (3, 4, 10), 3),
    (65530, (5, 6), 2),  # packets 65535 and 0: lost right across the wrap
])
def test_lost_packets_stay_gaps(tmp_path, first_packet, drop, dropped):
    t, q, acc = _take(5, n=20)
    path = write_xsens_txt(tmp_path / "gaps_0001.txt", t, q, acc, RATE_HZ,
                           first_packet=first_packet, drop=drop)
    s = read_xsens_txt(path)
    kept = np.setdiff1d(np.arange(20), drop)
    assert len(s.t_s) == len(kept) and s.dropped_samples == dropped
    np.testing.assert_allclose(s.t_s, (first_packet + kept) / RATE_HZ, atol=1e-12)
    assert same_up_to_sign(s.quat_wxyz, q[kept]) < 1e-5
    np.testing.assert_allclose(s.acc_m_s2, acc[kept], atol=5.1e-7)


def test_sample_time_fine_is_10khz_and_wraps_at_32_bits(tmp_path):
    t, q, acc = _take(6, n=10)
    start = 2**32 - 250  # wraps between the third and fourth samples
    path = write_xsens_txt(tmp_path / "stf_0001.txt", t, q, acc, RATE_HZ, first_packet=7,
                           sample_time_fine_start=start, update_rate_header=False)
    s = read_xsens_txt(path)
    np.testing.assert_allclose(s.t_s, (start + 100 * np.arange(10)) / 1e4, atol=1e-9)
    assert s.rate_hz == pytest.approx(RATE_HZ)  # from the median period: no header
    assert s.clock_wrap_s == pytest.approx(2**32 / 1e4)


DAY_TICKS = 864_000_000
MTI_300 = "//  ProductCode: MTi-300-2A8G4\n"


@pytest.mark.parametrize("product_line, start, wrap_s", [
    (MTI_300, DAY_TICKS - 250, 86_400.0),  # an MTi 100-series: known from the product code
    ("", DAY_TICKS - 250, 86_400.0),  # seen: the ticks step back without reaching a day
    (MTI_300, 1000, 86_400.0),
    ("", 1000, 2**32 / 1e4),  # neither: the 32-bit wrap
])
def test_sample_time_fine_of_an_mti_100_wraps_at_one_day(tmp_path, product_line, start,
                                                           wrap_s):
    t, q, acc = _take(7, n=10)
    path = write_xsens_txt(tmp_path / "day_0001.txt", t, q, acc, RATE_HZ)
    ticks = (start + 100 * np.arange(10)) % DAY_TICKS
    for k in range(10):
        _edit_cell(path, FIRST_LINE + k, "SampleTimeFine", str(ticks[k]))
    path.write_text(product_line + path.read_text())
    s = read_xsens_txt(path)
    np.testing.assert_allclose(s.t_s - s.t_s[0], np.arange(10) / RATE_HZ, atol=1e-9)
    assert s.clock_wrap_s == pytest.approx(wrap_s)


def test_rate_needed_without_update_rate_or_sample_time_fine(tmp_path):
    t, q, acc = _take(8, n=5)
    path = write_xsens_txt(tmp_path / "norate_0001.txt", t, q, acc, RATE_HZ,
                           update_rate_header=False)
    with pytest.raises(ImuFileError, match=r"norate_0001\.txt: expected '// Update Rate: "):
        read_xsens_txt(path)
    s = read_xsens_txt(path, rate_hz=50.0)
    np.testing.assert_allclose(np.diff(s.t_s), 0.02)
    with_header = write_xsens_txt(tmp_path / "rate_0001.txt", t, q, acc, RATE_HZ)
    with pytest.raises(ImuFileError, match="Update Rate: 100.0Hz' but rate_hz = 50.0"):
        read_xsens_txt(with_header, rate_hz=50.0)


# --------------------------------------------------------------------------- bad cells


@pytest.mark.parametrize("orientation, factor, columns", [
    ("quat", 1.005, "Quat_q0..Quat_q3"),
    ("matrix", 1.004, "Mat[1][1]..Mat[3][3]"),
])
def test_renormalised_within_tolerance(tmp_path, orientation, factor, columns):
    t, q, acc = _take(9, n=8)
    path = write_xsens_txt(tmp_path / "scaled_0001.txt", t, q, acc, RATE_HZ,
                           orientation=orientation)
    lines = path.read_text().split("\n")
    k = 3
    cells = lines[FIRST_LINE - 1 + k].split("\t")
    n_ori = 4 if orientation == "quat" else 9
    cells[-n_ori:] = [f"{float(v) * factor:.6f}" for v in cells[-n_ori:]]
    lines[FIRST_LINE - 1 + k] = "\t".join(cells)
    path.write_text("\n".join(lines))
    s = read_xsens_txt(path)
    assert same_up_to_sign(s.quat_wxyz, q) < 1e-5
    assert any(re.search(r"(renormalised|projected) [1-9]", n) for n in s.notes)

    cells[-n_ori:] = [f"{float(v) * 1.05:.6f}" for v in cells[-n_ori:]]
    lines[FIRST_LINE - 1 + k] = "\t".join(cells)
    path.write_text("\n".join(lines))
    with pytest.raises(ImuFileError, match=rf"scaled_0001\.txt: line {FIRST_LINE + k}: "
                                           rf"{re.escape(columns)}: expected a "):
        read_xsens_txt(path)


def test_non_numeric_cell_names_line_and_column(tmp_path):
    t, q, acc = _take(10, n=8)
    path = write_xsens_txt(tmp_path / "text_0001.txt", t, q, acc, RATE_HZ)
    _edit_cell(path, FIRST_LINE + 2, "Acc_Y", "abc")
    with pytest.raises(ImuFileError, match=rf"line {FIRST_LINE + 2}, column 'Acc_Y': "
                                           r"expected a number, got 'abc'"):
        read_xsens_txt(path)


@pytest.mark.parametrize("column", ["PacketCounter", "Mat[2][3]"])
def test_empty_counter_or_orientation_cell_refused(tmp_path, column):
    t, q, acc = _take(11, n=8)
    path = write_xsens_txt(tmp_path / "hole_0001.txt", t, q, acc, RATE_HZ)
    _edit_cell(path, FIRST_LINE + 4, column, "")
    with pytest.raises(ImuFileError, match=rf"line {FIRST_LINE + 4}, column "
                                           rf"{re.escape(repr(column))}: empty"):
        read_xsens_txt(path)


def test_whole_empty_row_skipped(tmp_path):
    t, q, acc = _take(12, n=8)
    path = write_xsens_txt(tmp_path / "blank_0001.txt", t, q, acc, RATE_HZ, drop=(4,))
    lines = path.read_text().split("\n")
    n_cells = len(lines[FIRST_LINE - 2].split("\t"))
    lines.insert(FIRST_LINE - 1 + 4, "\t".join(["NaN"] * n_cells))
    lines.insert(FIRST_LINE - 1 + 4, "\t" * (n_cells - 1))
    path.write_text("\n".join(lines))
    s = read_xsens_txt(path)
    assert len(s.t_s) == 7 and s.dropped_samples == 1
    assert "skipped 1 empty rows" in s.notes  # the all-tab line is skipped as blank


def test_missing_columns(tmp_path):
    t, q, acc = _take(13, n=6)
    no_acc = read_xsens_txt(write_xsens_txt(tmp_path / "noacc_0001.txt", t, q, None, RATE_HZ))
    assert no_acc.acc_m_s2 is None and any("no accelerometer" in n for n in no_acc.notes)

    path = write_xsens_txt(tmp_path / "cut_0001.txt", t, q, acc, RATE_HZ)
    lines = [line.rsplit("\t", 9)[0] for line in path.read_text().splitlines()[5:]]
    path.write_text("// Update Rate: 100.0Hz\n" + "\n".join(lines))
    with pytest.raises(ImuFileError, match=r"no orientation columns; expected Quat_q0"):
        read_xsens_txt(path)

    write_xsens_txt(path, t, q, acc, RATE_HZ)
    path.write_text(path.read_text().replace("\tMat[1][1]", "\tMat_11"))
    with pytest.raises(ImuFileError, match=r"without Mat\[1\]\[1\]; expected the whole"):
        read_xsens_txt(path)

    write_xsens_txt(path, t, q, acc, RATE_HZ)
    path.write_text(path.read_text().replace("PacketCounter\t", "Counter\t"))
    with pytest.raises(ImuFileError, match=r"no 'PacketCounter' column"):
        read_xsens_txt(path)


# --------------------------------------------------------------------------- folders


def test_folder(tmp_path):
    t, q, acc = _take(14, n=5)
    for name in ("trialA_00B42268", "trialA_00B42279", "trialB_00B42268"):
        write_xsens_txt(tmp_path / f"{name}.txt", t, q, acc, RATE_HZ)
    assert list(read_xsens_folder(tmp_path, "trialA")) == ["00B42268", "00B42279"]
    assert list(read_xsens_folder(tmp_path, "trialB")) == ["00B42268"]
    with pytest.raises(ImuFileError, match=r"device 00B42268 has two files, "
                                           r"trialA_00B42268\.txt and trialB_00B42268\.txt"):
        read_xsens_folder(tmp_path)
    with pytest.raises(ImuFileError, match=r"no \.txt files starting with 'trialC'"):
        read_xsens_folder(tmp_path, "trialC")
    with pytest.raises(ImuFileError, match=r"trialA_00B42268\.txt: expected a folder"):
        read_xsens_folder(tmp_path / "trialA_00B42268.txt")


# --------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def opensense_sensors():
    if not IMU_DATA.is_dir():
        pytest.skip(f"OpenSense example data not found at {IMU_DATA} (../shared/data beside "
                    f"the repository); this test needs it")
    return read_xsens_folder(IMU_DATA, "MT_012005D6_009-001")


def test_opensense_recording(opensense_sensors):
    sensors = opensense_sensors
    assert sorted(sensors) == ["00B421E6", "00B421ED", "00B421EE", "00B421EF",
                               "00B42268", "00B42279", "00B4227C", "00B4227D"]
    for s in sensors.values():
        assert s.rate_hz == 100.0 and s.dropped_samples == 0
        assert s.t_s[0] == pytest.approx(4.72)  # PacketCounter 00472 / 100 Hz
        np.testing.assert_allclose(np.diff(s.t_s), 0.01, atol=1e-9)
        assert 2400 < len(s.t_s) < 2520 and s.acc_m_s2 is not None


def test_opensense_gravity_is_up_at_rest(opensense_sensors):
    """The subject stands still for the first 0.5 s: R_world_sensor @ acc is +g along z."""
    for sensor_id, s in opensense_sensors.items():
        up = np.einsum("nij,nj->ni", quat_to_matrix(s.quat_wxyz[:50]), s.acc_m_s2[:50])
        mean = up.mean(axis=0)
        assert np.hypot(mean[0], mean[1]) < 0.15, sensor_id
        assert mean[2] == pytest.approx(GRAVITY_M_S2, abs=0.1), sensor_id
